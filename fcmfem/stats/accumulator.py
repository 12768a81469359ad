"""Streaming statistics of a time-stepping loop: ``SuspensionStatistics`` accumulates, one
sample at a time and in bounded memory, the estimators of ``estimators``, ``pairs``,
``diffusion`` and ``viscosity`` (eqs 2-31 to 2-56); ``Unwrapper`` gives the unwrapped
displacements its MSD needs.  The accumulated sums (``sums``) serialise to numpy arrays so that
a resumed run continues identically.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..output import jsonable
from .diffusion import diffusivity, integral_time
from .estimators import VelocityPDF, covariance, granular_temperature, pdf_from_histogram
from .pairs import PairDistribution, max_pair_radius, pair_counts, pair_distribution_from_counts, species_pairs
from .sums import (
    add_lag_sums,
    add_moments,
    add_pdf_counts,
    covariance_from_sums,
    empty_state,
    optional_array,
    optional_float,
    species_slice,
    state_arrays,
    state_from_arrays,
)
from .viscosity import particle_shear_stress


# --------------------------------------------------------------------------------------------
# Unwrapping trajectories


@dataclass
class Unwrapper:
    """Accumulates true displacements of particles from successive wrapped positions.

    Each update adds the minimum-image displacement ``domain.displacement(new, old)``
    (Lees-Edwards aware), so a particle must move less than half a period between updates.

    Attributes:
        last: (N,3) last wrapped positions; displacement: (N,3) total displacement since start.
    """

    last: np.ndarray
    displacement: np.ndarray

    @classmethod
    def start(cls, positions: np.ndarray) -> "Unwrapper":
        p = np.array(positions, dtype=float)
        return cls(p.copy(), np.zeros_like(p))

    def update(self, domain, positions: np.ndarray) -> np.ndarray:
        """Add the step to ``positions`` (N,3); returns the total displacement (N,3)."""
        p = np.asarray(positions, dtype=float)
        self.displacement = self.displacement + np.asarray(domain.displacement(p, self.last), dtype=float)
        self.last = p.copy()
        return self.displacement.copy()

    def unwrapped(self, origin: np.ndarray) -> np.ndarray:
        """origin (N,3) + displacement: positions as if no boundary had been crossed."""
        return np.asarray(origin, dtype=float) + self.displacement

    def to_dict(self) -> dict:
        return {"last": self.last.copy(), "displacement": self.displacement.copy()}

    @classmethod
    def from_dict(cls, d: dict) -> "Unwrapper":
        return cls(np.array(d["last"], dtype=float), np.array(d["displacement"], dtype=float))


# --------------------------------------------------------------------------------------------
# Streaming accumulator


@dataclass
class SuspensionStatistics:
    """Running statistics of a dynamic simulation, fed one sample at a time.

    Configuration:
        radii: (N,) radii (N is taken from it; the mean radius scales the normalised output
            and the default g(r) range).
        species: (N,) integer labels (None: monodisperse).
        viscosity: mu (for mu_eff).
        volume, shear_rate: of the domain; None takes them from the domain given to ``add``.
        domain: the ``particles`` domain for g(r) (periodicity, walls, Lees-Edwards offset at
            the time of each sample); also accepted per ``add``.  Without one, g(r) is not
            accumulated.  Not serialised.
        max_lag: samples kept for the autocorrelation and the MSD (ring buffers).
        msd_stride: every msd_stride-th sample enters the MSD buffer (longer MSD lags).
        r_edges: g(r) bin edges (default: 0 to 5 mean radii, below half a period).
        pdf_bins, pdf_width: PDF bins over +-pdf_width standard deviations of the first
            sample with fluctuations in every component.
        pair_search: (domain, positions, cutoff) -> (i, j, d); default
            ``particles.neighbour_pairs``.  Not serialised.

    Feed ``add`` with samples at a constant time interval; ``results`` returns the
    results.json ``statistics`` dict.  ``to_dict``/``from_dict`` (alias ``arrays``/
    ``from_arrays``) round-trip every accumulated sum exactly.
    """

    radii: np.ndarray
    species: np.ndarray | None = None
    viscosity: float = 1.0
    volume: float | None = None
    shear_rate: float | None = None
    domain: object | None = field(default=None, repr=False)
    max_lag: int = 256
    msd_stride: int = 1
    r_edges: np.ndarray | None = None
    pdf_bins: int = 60
    pdf_width: float = 8.0
    pair_search: Callable | None = field(default=None, repr=False)
    # accumulated sums (serialised)
    state: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        self.radii = np.asarray(self.radii, dtype=float).reshape(-1).copy()
        self.n = self.radii.size
        self.species = np.zeros(self.n, int) if self.species is None else np.asarray(self.species, dtype=int)
        self.nspecies = int(self.species.max()) + 1 if self.n else 1
        if not self.state:
            self.state = empty_state(self.max_lag, self.n, self.nspecies)

    # ---------------------------------------------------------------- state
    def to_dict(self) -> dict[str, np.ndarray]:
        """Everything needed to resume: configuration and accumulated sums, as numpy arrays."""
        out = state_arrays(self.state)
        out.update({"species": self.species.copy(), "radii": self.radii.copy(),
                    "viscosity": np.array(self.viscosity), "volume": optional_array(self.volume),
                    "shear_rate": optional_array(self.shear_rate), "max_lag": np.array(self.max_lag),
                    "msd_stride": np.array(self.msd_stride), "pdf_bins": np.array(self.pdf_bins),
                    "pdf_width": np.array(self.pdf_width),
                    "r_edges": np.zeros(0) if self.r_edges is None else np.asarray(self.r_edges, dtype=float)})
        return out

    @classmethod
    def from_dict(cls, d: dict, domain=None, pair_search: Callable | None = None) -> "SuspensionStatistics":
        """Rebuild from ``to_dict``; the domain and pair search are not serialised: pass them again."""
        state = state_from_arrays(d)
        r_edges = np.asarray(d["r_edges"], dtype=float)
        return cls(np.asarray(d["radii"], dtype=float), np.asarray(d["species"], dtype=int),
                   float(d["viscosity"]), optional_float(d["volume"]), optional_float(d["shear_rate"]), domain,
                   int(d["max_lag"]), int(d["msd_stride"]), r_edges if r_edges.size else None,
                   int(d["pdf_bins"]), float(d["pdf_width"]), pair_search, state)

    def arrays(self) -> dict[str, np.ndarray]:
        """Alias of ``to_dict`` (checkpoint interface)."""
        return self.to_dict()

    @classmethod
    def from_arrays(cls, d: dict, domain=None, pair_search: Callable | None = None) -> "SuspensionStatistics":
        """Alias of ``from_dict``."""
        return cls.from_dict(d, domain, pair_search)

    # ---------------------------------------------------------------- feeding
    def add(
        self,
        t: float,
        positions: np.ndarray,
        displacement: np.ndarray,
        velocity: np.ndarray,
        angular_velocity: np.ndarray | None = None,
        stresslet: np.ndarray | None = None,
        pair_dipole: np.ndarray | None = None,
        domain=None,
        wall_stress: np.ndarray | None = None,
    ) -> None:
        """Add one sample.

        Args:
            t: sample time (samples must be equally spaced).
            positions: (N,3) wrapped positions (for g(r)).
            displacement: (N,3) unwrapped displacement since the start (``Unwrapper``).
            velocity: (N,3) fluctuations v'' about the background (``velocity_fluctuations``).
            angular_velocity: (N,3) fluctuations Gamma'' (``rotation_fluctuations``), every
                sample or never.
            stresslet: (N,3,3) (FCM) or None.
            pair_dipole: (3,3) sum d (x) F of the pair forces (repulsion, lubrication,
                collisions) or None.
            domain: the domain now (Lees-Edwards offset); default the one given at construction.
            wall_stress: (2,) shear stress sigma_xy of the total flow on the walls y = 0 and
                y = Ly (wall-bounded FE runs), or None.
        """
        st = self.state
        domain = self.domain if domain is None else domain
        ts = st["t"]
        if ts.size >= 2:
            dt = ts[1] - ts[0]
            if abs((t - ts[-1]) - dt) > 1e-6 * abs(dt):
                raise ValueError(f"samples must be equally spaced: got interval {t - ts[-1]}, expected {dt}")
        st["t"] = np.append(ts, float(t))
        st["samples"] = np.array(int(st["samples"]) + 1)
        if domain is not None:
            st["last_shear_rate"] = np.array(float(getattr(domain, "shear_rate", 0.0)))
            st["last_volume"] = np.array(float(domain.volume()))
        v = np.asarray(velocity, dtype=float)
        labels, ns = self.species, self.nspecies
        add_moments(st, labels, ns, "sum_v", "sum_vv", "count", v)
        st["temperature_series"] = np.append(st["temperature_series"], granular_temperature(covariance(v)))
        if angular_velocity is not None:
            add_moments(st, labels, ns, "sum_w", "sum_ww", "count_w", np.asarray(angular_velocity, dtype=float))
        add_lag_sums(st, labels, ns, self.max_lag, "vel_buffer", "vel_filled", "acf_sum", "acf_count", v,
                     product=True)
        if (int(st["samples"]) - 1) % self.msd_stride == 0:
            add_lag_sums(st, labels, ns, self.max_lag, "pos_buffer", "pos_filled", "msd_sum", "msd_count",
                         np.asarray(displacement, dtype=float), product=False)
        if stresslet is not None or pair_dipole is not None:
            ssum = np.zeros((3, 3)) if stresslet is None else np.asarray(stresslet, dtype=float).sum(axis=0)
            volume = self._volume()
            if volume is None:
                raise ValueError("the stress needs the domain volume: pass volume= or a domain")
            st["stress_sum"] = st["stress_sum"] + particle_shear_stress(ssum, pair_dipole, volume)
            st["stress_samples"] = np.array(int(st["stress_samples"]) + 1)
        if wall_stress is not None:
            st.setdefault("wall_stress_sum", np.zeros(2))
            st["wall_stress_sum"] = st["wall_stress_sum"] + np.asarray(wall_stress, dtype=float)
            st["wall_samples"] = np.array(int(st.get("wall_samples", 0)) + 1)
        if domain is not None:
            self._add_pairs(domain, positions)
        add_pdf_counts(st, labels, ns, v, self.pdf_bins, self.pdf_width)

    def _volume(self) -> float | None:
        if self.volume is not None:
            return float(self.volume)
        v = float(self.state["last_volume"])
        return v if v > 0 else None

    def _shear_rate(self) -> float:
        return float(self.shear_rate) if self.shear_rate is not None else float(self.state["last_shear_rate"])

    def _default_edges(self, domain) -> np.ndarray:
        # the cell-list search needs a cutoff strictly below half a period
        rmax = min(5.0 * float(self.radii.mean()), (1.0 - 1e-9) * max_pair_radius(domain))
        return np.linspace(0.0, rmax, 101)

    def _add_pairs(self, domain, positions: np.ndarray) -> None:
        st = self.state
        if st["r_edges"].size == 0:
            edges = self._default_edges(domain) if self.r_edges is None else np.asarray(self.r_edges, dtype=float)
            st["r_edges"] = edges
            st["g_counts"] = np.zeros((len(species_pairs(self.nspecies)), edges.size - 1))
            st["g_expected"] = np.zeros_like(st["g_counts"])
        edges = st["r_edges"]
        search = self.pair_search
        if search is None:
            from ..particles import neighbour_pairs as search
        pairs = search(domain, np.asarray(positions, dtype=float), float(edges[-1]))
        c, e = pair_counts(domain, positions, edges, self.species, self.nspecies, pairs)
        st["g_counts"] = st["g_counts"] + c
        st["g_expected"] = st["g_expected"] + e

    # ---------------------------------------------------------------- results
    def sample_interval(self) -> float | None:
        ts = self.state["t"]
        return float(ts[1] - ts[0]) if ts.size >= 2 else None

    def autocorrelation(self, species: int | None = None) -> np.ndarray | None:
        """R_aa(k dt), (K,3), for lags with data (eq 2-39), about the mean fluctuation."""
        st = self.state
        sel = species_slice(species)
        cnt = st["acf_count"][sel].sum(axis=0)
        valid = cnt > 0
        if not np.any(valid) or st["count"][sel].sum() == 0:
            return None
        mean = st["sum_v"][sel].sum(axis=0) / st["count"][sel].sum()
        c = st["acf_sum"][sel].sum(axis=0)[valid] / cnt[valid, None] - mean**2
        if np.any(c[0] <= 0.0):  # no fluctuation (e.g. a single particle): nothing to correlate
            return None
        return c / c[0]

    def _msd_counts(self, species: int | None) -> np.ndarray:
        """(max_lag,) number of (origin, particle) terms summed into each MSD lag."""
        return self.state["msd_count"][species_slice(species)].sum(axis=0)

    def msd(self, species: int | None = None) -> tuple[np.ndarray, np.ndarray] | None:
        """Lag times (K,) and mean-square displacements (K,3) (eq 2-42)."""
        dt = self.sample_interval()
        if dt is None:
            return None
        cnt = self._msd_counts(species)
        valid = cnt > 0
        lags = np.arange(self.max_lag)[valid] * dt * self.msd_stride
        return lags, self.state["msd_sum"][species_slice(species)].sum(axis=0)[valid] / cnt[valid, None]

    def msd_reliable(self, species: int | None = None) -> np.ndarray | None:
        """(K,) mask of the lags of :meth:`msd` averaged over at least half as many time origins
        as lag 0, i.e. lags up to half the sampled duration: beyond, a handful of origins leave
        the MSD too noisy to decide whether it grows linearly."""
        cnt = self._msd_counts(species)
        cnt = cnt[cnt > 0]
        return cnt >= 0.5 * cnt[0] if cnt.size else None

    def pair_distribution(self) -> PairDistribution | None:
        st = self.state
        if st["r_edges"].size == 0:
            return None
        return pair_distribution_from_counts(st["r_edges"], st["g_counts"], st["g_expected"], self.nspecies)

    def velocity_pdfs(self, species: int | None = None) -> list[VelocityPDF] | None:
        st = self.state
        cov = covariance_from_sums(st, "sum_v", "sum_vv", "count", species)
        if st["pdf_edges"].shape[0] == 0 or cov is None:
            return None
        sel = species_slice(species)
        counts = st["pdf_counts"][sel].sum(axis=0)
        total = int(st["pdf_total"][sel].sum())
        return [pdf_from_histogram(st["pdf_edges"][:, c], counts[:, c], total, float(np.sqrt(cov[c, c])))
                for c in range(3)]

    def _species_results(self, species: int | None) -> dict:
        T = covariance_from_sums(self.state, "sum_v", "sum_vv", "count", species)
        w = covariance_from_sums(self.state, "sum_w", "sum_ww", "count_w", species)
        out = {"T": None if T is None else T.tolist(),
               "granular_temperature": None if T is None else granular_temperature(T),
               "w": None if w is None else w.tolist(), "D22": None, "D33": None}
        m = self.msd(species)
        if m is not None:
            lag, msd = m
            keep = self.msd_reliable(species)
            out["D22"] = diffusivity(lag[keep], msd[keep, 1])
            out["D33"] = diffusivity(lag[keep], msd[keep, 2])
            out["msd_reliable_lag"] = float(lag[keep][-1])
            out["msd"] = {"t": lag.tolist(), "y": msd[:, 1].tolist(), "z": msd[:, 2].tolist()}
        r = self.autocorrelation(species)
        dt = self.sample_interval()
        if r is not None and dt is not None and T is not None:
            tl = integral_time(r, dt)
            out["autocorrelation"] = {"t": (np.arange(r.shape[0]) * dt).tolist(), "R22": r[:, 1].tolist(),
                                      "R33": r[:, 2].tolist()}
            out["integral_time"] = {"T_L2": float(tl[1]), "T_L3": float(tl[2])}
            out["D22_autocorrelation"] = float(T[1, 1] * tl[1])
            out["D33_autocorrelation"] = float(T[2, 2] * tl[2])
        pdfs = self.velocity_pdfs(species)
        if pdfs is not None:
            out["velocity_pdf"] = {ax: p.as_dict() for ax, p in zip("xyz", pdfs)}
        return out

    def results(self) -> dict:
        """The results.json ``statistics`` dict (docs/contract.md keys plus g(r), PDFs, per species)."""
        st = self.state
        out = self._species_results(None)
        out["samples"] = int(st["samples"])
        out["effective_viscosity"] = None
        gamma = self._shear_rate()
        if int(st["stress_samples"]) > 0 and gamma != 0.0:
            mean_stress = float(st["stress_sum"]) / int(st["stress_samples"])
            out["effective_viscosity"] = 1.0 + mean_stress / (self.viscosity * gamma)
        if int(st.get("wall_samples", 0)) > 0:
            walls = st["wall_stress_sum"] / int(st["wall_samples"])
            # the walls as a rheometer: the mean of both walls' shear stress over mu gamma
            out["wall_shear_stress"] = {"bottom": float(walls[0]), "top": float(walls[1]),
                                        "mean": float(walls.mean()), "samples": int(st["wall_samples"])}
            out["wall_viscosity"] = float(walls.mean()) / (self.viscosity * gamma) if gamma != 0.0 else None
        out["time_series"] = {"t": st["t"].tolist(), "granular_temperature": st["temperature_series"].tolist()}
        g = self.pair_distribution()
        if g is not None:
            out["pair_distribution"] = g.as_dict()
        if self.nspecies > 1:
            out["species"] = {str(s): self._species_results(s) for s in range(self.nspecies)}
        if gamma != 0.0 and self.nspecies == 1 and out["T"] is not None:
            a = float(self.radii.mean())
            norm = {"T": (np.asarray(out["T"]) / (gamma * a) ** 2).tolist()}
            if out["w"] is not None:
                norm["w"] = (np.asarray(out["w"]) / gamma**2).tolist()
            for key in ("D22", "D33"):
                norm[key] = None if out[key] is None else out[key] / (abs(gamma) * a**2)
            out["normalised"] = norm
        return jsonable(out)

