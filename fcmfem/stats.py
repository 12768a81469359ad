"""Statistics of sheared suspensions (thesis chapter 2 section 3, chapter 3), for FCM and DPS.

All quantities are in the scene's own units; the thesis's normalisations (by gamma a, gamma,
gamma a^2) are left to the caller (``normalised`` in ``SuspensionStatistics.results`` gives
them for a monodisperse suspension).

Fluctuations are taken about the local background flow, eq 2-31/2-32:

    v'' = V - u_inf(Y),      Gamma'' = Omega - (1/2) curl u_inf = Omega + (gamma/2) e_z,

for u_inf = gamma (y - y0) e_x, and then

    T_ij = <v''_i v''_j> - <v''_i><v''_j>                (eq 2-33, times (gamma a)^2)
    w_ij = <Gamma''_i Gamma''_j> - <Gamma''_i><Gamma''_j> (eq 2-34, times gamma^2)
    R_aa(t) = <v''_a(tau) v''_a(tau + t)> / T_aa       (eq 2-39)
    T_L = int_0^inf R_aa dt (eq 2-40),  D_aa = T_aa T_L (eq 2-41, times gamma a^2)
    D_aa = (1/2) d/dt <(x_a(t) - x_a(0))^2>, t -> inf  (eq 2-42, times gamma a^2)
    g(r) = V / (N (N - 1) dV(r)) sum_i n_i(r)          (eq 2-36 with N^2 -> N(N - 1))
    mu_eff/mu = 1 + (<sum_n S_xy^n> - <sum_pairs sym(d F)_xy>) / (V mu gamma)   (eq 2-56)

In the last line S are the stresslets (S = (20/3) pi mu a^3 E for a rigid sphere, which gives
Einstein's 1 + 5 phi / 2) and sum_pairs d (x) F the pair-force dipole (d = x_i - x_j, F the
force on i), whose particle stress is -d F / V (eqs 2-55, 2-61); its symmetric part enters
the shear stress.

``SuspensionStatistics`` accumulates all of these from the samples of a time-stepping loop
with bounded memory (ring buffers of ``max_lag`` samples for the correlations), and
serialises to a dict of numpy arrays so that a resumed run continues identically.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

log = logging.getLogger(__name__)

# --------------------------------------------------------------------------------------------
# Fluctuations and covariances, eqs 2-31 to 2-34


def background_rotation(shear_rate: float) -> np.ndarray:
    """Rotation rate (1/2) curl u_inf = -(gamma/2) e_z of the shear u_inf = gamma y e_x, (3,)."""
    return np.array([0.0, 0.0, -0.5 * float(shear_rate)])


def velocity_fluctuations(domain, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
    """v'' = V - u_inf(Y) (eq 2-32 with <V> = u_inf, eq 2-31). (N,3) -> (N,3)."""
    return np.asarray(velocities, dtype=float) - np.asarray(domain.background_velocity(positions), dtype=float)


def rotation_fluctuations(domain, angular_velocities: np.ndarray) -> np.ndarray:
    """Gamma'' = Omega - (1/2) curl u_inf (eq 2-32). (N,3) -> (N,3)."""
    return np.asarray(angular_velocities, dtype=float) - background_rotation(getattr(domain, "shear_rate", 0.0))


def covariance(samples: np.ndarray) -> np.ndarray:
    """<v_i v_j> - <v_i><v_j> over every sample and particle (eqs 2-33, 2-34). (...,3) -> (3,3)."""
    v = np.asarray(samples, dtype=float).reshape(-1, 3)
    mean = v.mean(axis=0)
    return v.T @ v / v.shape[0] - np.outer(mean, mean)


def granular_temperature(cov: np.ndarray) -> float:
    """Trace / 3 of a velocity covariance (3,3)."""
    return float(np.trace(cov) / 3.0)


# --------------------------------------------------------------------------------------------
# Pair distribution, eq 2-36


def ball_volume_in_domain(domain, positions: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Volume of balls of given radii (R,) centred at positions (N,3) inside the domain, (N,R).

    Periodic boxes: the whole ball (radius up to half the smallest period).  Couette slabs:
    the two caps beyond the walls y = 0, Ly are cut off (cap of height R - t: pi (R - t)^2
    (2R + t) / 3 at distance t from the centre).
    """
    radius = np.atleast_1d(np.asarray(radius, dtype=float))
    full = 4.0 / 3.0 * np.pi * radius**3
    out = np.broadcast_to(full, (np.asarray(positions).shape[0], radius.size)).copy()
    if getattr(domain, "walls", False):
        y = np.asarray(positions, dtype=float)[:, 1:2]
        for t in (y, float(domain.size[1]) - y):
            h = np.clip(radius[None, :] - t, 0.0, None)
            tt = np.minimum(t, radius[None, :])
            out -= np.pi * h**2 * (2.0 * radius[None, :] + tt) / 3.0
    return out


def _max_pair_radius(domain) -> float:
    """Largest r for which minimum-image separations give every pair once."""
    size = np.asarray(domain.size, dtype=float)
    periodic = [0, 2] if getattr(domain, "walls", False) else [0, 1, 2]
    return 0.5 * float(np.min(size[periodic]))


def species_pairs(nspecies: int) -> list[tuple[int, int]]:
    """Unordered species pairs (a, b), a <= b, in a fixed order."""
    return [(a, b) for a in range(nspecies) for b in range(a, nspecies)]


def pair_counts(
    domain,
    positions: np.ndarray,
    r_edges: np.ndarray,
    species: np.ndarray | None = None,
    nspecies: int = 1,
    pairs=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Pair counts per distance bin and their ideal-gas expectation (one configuration).

    Args:
        domain: a ``particles`` domain (``volume()``, ``size``, ``walls``).
        positions: (N,3).
        r_edges: (B+1,) increasing bin edges, r_edges[-1] at most half the smallest period.
        species: (N,) integer labels 0..nspecies-1 (None: one species).
        pairs: optional (i, j, d) pairs i<j covering every pair closer than r_edges[-1];
            by default ``particles.neighbour_pairs``.

    Returns:
        counts (K,B) of unordered pairs per species pair (``species_pairs`` order) and the
        expected counts (K,B) for uncorrelated uniform positions, such that g = counts /
        expected.
    """
    positions = np.asarray(positions, dtype=float)
    n = positions.shape[0]
    r_edges = np.asarray(r_edges, dtype=float)
    if r_edges[-1] > _max_pair_radius(domain) * (1.0 + 1e-12):
        raise ValueError(f"g(r) range {r_edges[-1]} exceeds half the period {_max_pair_radius(domain)}")
    labels = np.zeros(n, int) if species is None else np.asarray(species, dtype=int)
    if pairs is None:
        from .particles import neighbour_pairs

        pairs = neighbour_pairs(domain, positions, r_edges[-1])
    i, j, d = (np.asarray(p) for p in pairs)
    i = i.astype(int).reshape(-1)
    j = j.astype(int).reshape(-1)
    r = np.linalg.norm(np.asarray(d, dtype=float).reshape(-1, 3), axis=1)
    combos = species_pairs(nspecies)
    lo = np.minimum(labels[i], labels[j])
    hi = np.maximum(labels[i], labels[j])
    counts = np.zeros((len(combos), r_edges.size - 1))
    shell = np.diff(ball_volume_in_domain(domain, positions, r_edges), axis=1)  # (N,B)
    volume = float(domain.volume())
    expected = np.zeros_like(counts)
    sizes = np.bincount(labels, minlength=nspecies)
    for k, (a, b) in enumerate(combos):
        sel = (lo == a) & (hi == b)
        counts[k] = np.histogram(r[sel], bins=r_edges)[0]
        shell_a = shell[labels == a].sum(axis=0)
        if a == b:
            # unordered pairs: half of the ordered count, partner drawn from the other N_a - 1
            expected[k] = 0.5 * (sizes[a] - 1) * shell_a / volume
        else:
            shell_b = shell[labels == b].sum(axis=0)
            expected[k] = 0.5 * (sizes[b] * shell_a + sizes[a] * shell_b) / volume
    return counts, expected


@dataclass
class PairDistribution:
    """g(r) of eq 2-36.

    Attributes:
        r_edges: (B+1,); r: (B,) bin centres.
        g: (K,B) per species pair (``pairs`` order); ``total``: (B,) of all particles.
        pairs: list of species pairs (a, b).
    """

    r_edges: np.ndarray
    r: np.ndarray
    g: np.ndarray
    total: np.ndarray
    pairs: list

    def as_dict(self) -> dict:
        return {"r": self.r.tolist(), "g": self.total.tolist(),
                "species": {f"{a}-{b}": gk.tolist() for (a, b), gk in zip(self.pairs, self.g)}}


def pair_distribution_from_counts(r_edges: np.ndarray, counts: np.ndarray, expected: np.ndarray,
                                  nspecies: int = 1) -> PairDistribution:
    """g = counts / expected (zero where nothing is expected), per species pair and in total."""
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.where(expected > 0, counts / np.where(expected > 0, expected, 1.0), 0.0)
        tot_e = expected.sum(axis=0)
        total = np.where(tot_e > 0, counts.sum(axis=0) / np.where(tot_e > 0, tot_e, 1.0), 0.0)
    r_edges = np.asarray(r_edges, dtype=float)
    return PairDistribution(r_edges, 0.5 * (r_edges[1:] + r_edges[:-1]), g, total, species_pairs(nspecies))


def pair_distribution(
    domain,
    positions: np.ndarray,
    r_edges: np.ndarray,
    species: np.ndarray | None = None,
    nspecies: int = 1,
    pairs=None,
) -> PairDistribution:
    """g(r) (eq 2-36) of one configuration (N,3) or of several (S,N,3) (pairs=None then).

    The total over species pairs is sum(counts) / sum(expected), i.e. the g(r) of all
    particles regardless of size, as in fig 2-24.
    """
    positions = np.asarray(positions, dtype=float)
    configs = positions[None] if positions.ndim == 2 else positions
    counts = expected = 0.0
    for x in configs:
        c, e = pair_counts(domain, x, r_edges, species, nspecies, pairs if positions.ndim == 2 else None)
        counts = counts + c
        expected = expected + e
    return pair_distribution_from_counts(r_edges, counts, expected, nspecies)


def shear_plane_angles(separations: np.ndarray) -> np.ndarray:
    """Angle theta = atan2(d_y, d_x) in [0, 2 pi) of pair separations projected on the shear
    plane (fig 2-10), both orientations of each pair. (P,3) -> (2P,)."""
    d = np.asarray(separations, dtype=float).reshape(-1, 3)
    d = np.concatenate([d, -d])
    return np.mod(np.arctan2(d[:, 1], d[:, 0]), 2.0 * np.pi)


def angular_distribution(separations: np.ndarray, bins: int = 36) -> tuple[np.ndarray, np.ndarray]:
    """Distribution of the shear-plane angle of close pairs relative to isotropy (1 everywhere
    for an isotropic microstructure). Returns bin centres (bins,) and the ratio (bins,)."""
    theta = shear_plane_angles(separations)
    edges = np.linspace(0.0, 2.0 * np.pi, bins + 1)
    counts = np.histogram(theta, bins=edges)[0]
    ratio = counts * bins / max(theta.size, 1)
    return 0.5 * (edges[1:] + edges[:-1]), ratio


# --------------------------------------------------------------------------------------------
# Velocity PDFs, eq 2-37


@dataclass
class VelocityPDF:
    """Normalised histogram of one velocity-fluctuation component.

    Attributes:
        x: (B,) bin centres in units of the standard deviation, v'' / sqrt(T_aa).
        density: (B,) probability density of v'' / sqrt(T_aa) (integrates to the fraction of
            samples inside the range).
        gaussian: (B,) unit normal density at x, the comparison of eq 2-37.
        std: sqrt(T_aa) used for the scaling.
    """

    x: np.ndarray
    density: np.ndarray
    gaussian: np.ndarray
    std: float

    def as_dict(self) -> dict:
        return {"x": self.x.tolist(), "density": self.density.tolist(), "gaussian": self.gaussian.tolist(),
                "std": self.std}


def gaussian_density(x: np.ndarray) -> np.ndarray:
    """Unit normal density (eq 2-37 in the variable v''/sqrt(T_aa))."""
    return np.exp(-0.5 * np.asarray(x) ** 2) / np.sqrt(2.0 * np.pi)


def pdf_from_histogram(edges: np.ndarray, counts: np.ndarray, total: int, std: float) -> VelocityPDF:
    """Density of v/std from counts (B,) on velocity bin edges (B+1,) out of ``total`` samples."""
    edges = np.asarray(edges, dtype=float)
    x_edges = edges / std if std > 0 else edges
    width = np.diff(x_edges)
    density = np.asarray(counts, dtype=float) / (max(total, 1) * width)
    x = 0.5 * (x_edges[1:] + x_edges[:-1])
    return VelocityPDF(x, density, gaussian_density(x), float(std))


def velocity_pdf(samples: np.ndarray, bins: int = 60, width: float = 6.0) -> VelocityPDF:
    """PDF of fluctuations (M,) over +-width standard deviations (eq 2-37 comparison)."""
    v = np.asarray(samples, dtype=float).reshape(-1)
    std = float(v.std())
    edges = np.linspace(-width * std, width * std, bins + 1)
    counts = np.histogram(v - v.mean(), bins=edges)[0]
    return pdf_from_histogram(edges, counts, v.size, std)


# --------------------------------------------------------------------------------------------
# Lagrangian autocorrelation, eqs 2-39 to 2-41


def autocorrelation(fluctuations: np.ndarray, max_lag: int) -> np.ndarray:
    """R(k dt) of eq 2-39 for k = 0..max_lag-1, averaged over particles and time origins.

    Args:
        fluctuations: (S,N) or (S,N,C) samples at a fixed interval.
        max_lag: number of lags (at most S).

    Returns:
        (max_lag,) or (max_lag,C): covariance at lag k over its variance (lag 0).
    """
    v = np.asarray(fluctuations, dtype=float)
    squeeze = v.ndim == 2
    if squeeze:
        v = v[..., None]
    mean = v.reshape(-1, v.shape[-1]).mean(axis=0)
    s = v.shape[0]
    max_lag = min(max_lag, s)
    # <v(tau) v(tau + t)> over the origins available at that lag, minus the overall mean^2
    c = np.array([np.einsum("snc,snc->c", v[: s - k], v[k:]) / ((s - k) * v.shape[1]) for k in range(max_lag)])
    c = c - mean**2
    r = c / c[0]
    return r[:, 0] if squeeze else r


def integral_time(correlation: np.ndarray, dt: float) -> np.ndarray:
    """T_L = int_0^{t_max} R dt (eq 2-40) by the trapezoidal rule over every lag given.

    R must have decayed within the lags given; negative loops (fig 2-14) are included.
    (K,) or (K,C) -> scalar or (C,).
    """
    r = np.asarray(correlation, dtype=float)
    return dt * (r.sum(axis=0) - 0.5 * (r[0] + r[-1]))


def autocorrelation_diffusivity(variance: np.ndarray, correlation: np.ndarray, dt: float) -> np.ndarray:
    """D_aa = T_aa T_L (eq 2-41, dimensional)."""
    return np.asarray(variance) * integral_time(correlation, dt)


# --------------------------------------------------------------------------------------------
# Mean-square displacement and diffusivity, eq 2-42


def mean_square_displacement(displacements: np.ndarray, max_lag: int) -> np.ndarray:
    """<(x(t + k dt) - x(t))^2> for k = 0..max_lag-1 over particles and origins t.

    Args:
        displacements: (S,N,C) unwrapped positions (or displacements from a fixed start).
        max_lag: number of lags.

    Returns:
        (max_lag, C).
    """
    x = np.asarray(displacements, dtype=float)
    s = x.shape[0]
    max_lag = min(max_lag, s)
    return np.array([np.mean((x[k:] - x[: s - k]) ** 2, axis=(0, 1)) for k in range(max_lag)])


def local_log_slope(t: np.ndarray, msd: np.ndarray, window: float = 2.0) -> np.ndarray:
    """d ln(msd) / d ln(t) by least squares over t' in [t / sqrt(window), t sqrt(window)].

    t, msd: (K,) with t > 0 and msd > 0.  Returns (K,), nan where the window is not fully
    inside the data.
    """
    lt, lm = np.log(t), np.log(msd)
    half = 0.5 * np.log(window)
    out = np.full(t.shape, np.nan)
    for k in range(t.size):
        if lt[k] - half < lt[0] - 1e-12 or lt[k] + half > lt[-1] + 1e-12:
            continue
        sel = np.abs(lt - lt[k]) <= half + 1e-12
        if np.count_nonzero(sel) >= 3:
            out[k] = np.polyfit(lt[sel], lm[sel], 1)[0]
    return out


def diffusive_regime(t: np.ndarray, msd: np.ndarray, tol: float = 0.15, window: float = 2.0,
                     min_span: float = 2.0) -> slice | None:
    """Indices of the long-time tail where msd grows linearly, or None.

    The tail starts at the earliest lag from which every local log-log slope (over a
    ``window`` factor in t) is within ``tol`` of 1 up to the last lag, and must cover a factor
    ``min_span`` in t; otherwise the motion is not (yet) diffusive.
    """
    t = np.asarray(t, dtype=float)
    msd = np.asarray(msd, dtype=float)
    ok = (t > 0) & (msd > 0)
    if np.count_nonzero(ok) < 5:
        return None
    idx = np.flatnonzero(ok)
    slope = local_log_slope(t[idx], msd[idx], window)
    defined = np.flatnonzero(~np.isnan(slope))
    if defined.size == 0:
        return None
    good = np.abs(slope[defined] - 1.0) <= tol
    if not good[-1]:
        return None
    first_bad = np.flatnonzero(~good)
    start = defined[first_bad[-1] + 1] if first_bad.size else defined[0]
    # the slope at a point uses a window around it: the linear regime reaches half a window below
    t_start = t[idx[start]] / np.sqrt(window)
    begin = idx[np.searchsorted(t[idx], t_start * (1 - 1e-12))]
    if t[idx[-1]] / t[begin] < min_span:
        return None
    return slice(int(begin), int(idx[-1]) + 1)


def diffusivity(t: np.ndarray, msd: np.ndarray, tol: float = 0.15, window: float = 2.0,
                min_span: float = 2.0) -> float | None:
    """D = (1/2) d msd / dt in the detected diffusive regime (eq 2-42, dimensional), or None."""
    reg = diffusive_regime(t, msd, tol, window, min_span)
    if reg is None:
        return None
    slope = np.polyfit(np.asarray(t)[reg], np.asarray(msd)[reg], 1)[0]
    return float(0.5 * slope)


# --------------------------------------------------------------------------------------------
# Effective viscosity, eqs 2-53 to 2-56


def particle_shear_stress(stresslet_sum: np.ndarray, pair_dipole: np.ndarray | None, volume: float) -> float:
    """Particle contribution to the mean shear stress sigma_xy (eqs 2-55, 2-56).

    Args:
        stresslet_sum: (3,3) sum of the particles' stresslets.
        pair_dipole: (3,3) sum over pairs of d (x) F (d = x_i - x_j, F on i), or None.
        volume: domain volume V.
    """
    s = float(stresslet_sum[0, 1] + stresslet_sum[1, 0]) * 0.5
    if pair_dipole is not None:
        s -= 0.5 * float(pair_dipole[0, 1] + pair_dipole[1, 0])
    return s / volume


def effective_viscosity(stresslet_sum: np.ndarray, pair_dipole: np.ndarray | None, volume: float,
                        viscosity: float, shear_rate: float) -> float:
    """mu_eff / mu = 1 + sigma_xy^p / (mu gamma) (eq 2-56) for one configuration or a mean.

    Einstein check: N rigid spheres with S = (20/3) pi mu a^3 E, E_xy = gamma/2, give
    1 + (10/3) pi a^3 N / V = 1 + 5 phi / 2 (eq 2-53).
    """
    if shear_rate == 0.0:
        raise ValueError("the effective viscosity needs a non-zero shear rate")
    return 1.0 + particle_shear_stress(stresslet_sum, pair_dipole, volume) / (viscosity * shear_rate)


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
            self.state = self._empty_state()

    # ---------------------------------------------------------------- state
    def _empty_state(self) -> dict:
        k, n, ns = self.max_lag, self.n, self.nspecies
        return {
            "samples": np.zeros((), int),
            "t": np.zeros(0),
            "temperature_series": np.zeros(0),
            "sum_v": np.zeros((ns, 3)), "sum_vv": np.zeros((ns, 3, 3)),
            "sum_w": np.zeros((ns, 3)), "sum_ww": np.zeros((ns, 3, 3)), "count_w": np.zeros(ns),
            "count": np.zeros(ns),
            "vel_buffer": np.zeros((k, n, 3)), "vel_filled": np.zeros((), int),
            "acf_sum": np.zeros((ns, k, 3)), "acf_count": np.zeros((ns, k)),
            "pos_buffer": np.zeros((k, n, 3)), "pos_filled": np.zeros((), int),
            "msd_sum": np.zeros((ns, k, 3)), "msd_count": np.zeros((ns, k)),
            "stress_sum": np.zeros(()), "stress_samples": np.zeros((), int),
            "last_shear_rate": np.zeros(()), "last_volume": np.zeros(()),
            "g_counts": np.zeros(0), "g_expected": np.zeros(0), "r_edges": np.zeros(0),
            "pdf_edges": np.zeros((0, 3)), "pdf_counts": np.zeros((ns, 0, 3)), "pdf_total": np.zeros(ns),
        }

    def to_dict(self) -> dict[str, np.ndarray]:
        """Everything needed to resume: configuration and accumulated sums, as numpy arrays."""
        def opt(x):
            return np.array(np.nan if x is None else float(x))

        out = {f"state.{k}": np.array(v, copy=True) for k, v in self.state.items()}
        out.update({"species": self.species.copy(), "radii": self.radii.copy(),
                    "viscosity": np.array(self.viscosity), "volume": opt(self.volume),
                    "shear_rate": opt(self.shear_rate), "max_lag": np.array(self.max_lag),
                    "msd_stride": np.array(self.msd_stride), "pdf_bins": np.array(self.pdf_bins),
                    "pdf_width": np.array(self.pdf_width),
                    "r_edges": np.zeros(0) if self.r_edges is None else np.asarray(self.r_edges, dtype=float)})
        return out

    @classmethod
    def from_dict(cls, d: dict, domain=None, pair_search: Callable | None = None) -> "SuspensionStatistics":
        """Rebuild from ``to_dict``; the domain and pair search are not serialised: pass them again."""
        def opt(x):
            x = float(np.asarray(x))
            return None if np.isnan(x) else x

        state = {k[len("state."):]: np.array(v, copy=True) for k, v in d.items() if k.startswith("state.")}
        r_edges = np.asarray(d["r_edges"], dtype=float)
        return cls(np.asarray(d["radii"], dtype=float), np.asarray(d["species"], dtype=int),
                   float(d["viscosity"]), opt(d["volume"]), opt(d["shear_rate"]), domain,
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
        self._add_moments("sum_v", "sum_vv", "count", v)
        st["temperature_series"] = np.append(st["temperature_series"], granular_temperature(covariance(v)))
        if angular_velocity is not None:
            self._add_moments("sum_w", "sum_ww", "count_w", np.asarray(angular_velocity, dtype=float))
        self._add_correlation("vel_buffer", "vel_filled", "acf_sum", "acf_count", v, product=True)
        if (int(st["samples"]) - 1) % self.msd_stride == 0:
            self._add_correlation("pos_buffer", "pos_filled", "msd_sum", "msd_count",
                                  np.asarray(displacement, dtype=float), product=False)
        if stresslet is not None or pair_dipole is not None:
            ssum = np.zeros((3, 3)) if stresslet is None else np.asarray(stresslet, dtype=float).sum(axis=0)
            volume = self._volume()
            if volume is None:
                raise ValueError("the stress needs the domain volume: pass volume= or a domain")
            st["stress_sum"] = st["stress_sum"] + particle_shear_stress(ssum, pair_dipole, volume)
            st["stress_samples"] = np.array(int(st["stress_samples"]) + 1)
        if domain is not None:
            self._add_pairs(domain, positions)
        self._add_pdf(v)

    def _volume(self) -> float | None:
        if self.volume is not None:
            return float(self.volume)
        v = float(self.state["last_volume"])
        return v if v > 0 else None

    def _shear_rate(self) -> float:
        return float(self.shear_rate) if self.shear_rate is not None else float(self.state["last_shear_rate"])

    def _add_moments(self, key1: str, key2: str, count_key: str, v: np.ndarray) -> None:
        st = self.state
        for s in range(self.nspecies):
            vs = v[self.species == s]
            st[key1][s] += vs.sum(axis=0)
            st[key2][s] += vs.T @ vs
            st[count_key][s] += vs.shape[0]

    def _add_correlation(self, buf_key, fill_key, sum_key, count_key, x: np.ndarray, product: bool) -> None:
        """Lag sums against the ring buffer: products (autocorrelation) or squared differences (MSD).

        The buffer holds the last ``max_lag`` samples, the newest at slot (filled - 1) % K.
        """
        st = self.state
        k = self.max_lag
        filled = int(st[fill_key])
        slot = filled % k
        st[buf_key][slot] = x
        filled += 1
        st[fill_key] = np.array(filled)
        nlag = min(filled, k)
        lags = np.arange(nlag)
        past = st[buf_key][(slot - lags) % k]  # (nlag,N,3), lag 0 first
        if product:
            terms = past * x[None]
        else:
            terms = (x[None] - past) ** 2
        for s in range(self.nspecies):
            sel = self.species == s
            st[sum_key][s, :nlag] += terms[:, sel].sum(axis=1)
            st[count_key][s, :nlag] += np.count_nonzero(sel)

    def _default_edges(self, domain) -> np.ndarray:
        # the cell-list search needs a cutoff strictly below half a period
        rmax = min(5.0 * float(self.radii.mean()), (1.0 - 1e-9) * _max_pair_radius(domain))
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
            from .particles import neighbour_pairs as search
        pairs = search(domain, np.asarray(positions, dtype=float), float(edges[-1]))
        c, e = pair_counts(domain, positions, edges, self.species, self.nspecies, pairs)
        st["g_counts"] = st["g_counts"] + c
        st["g_expected"] = st["g_expected"] + e

    def _add_pdf(self, v: np.ndarray) -> None:
        st = self.state
        if st["pdf_edges"].shape[0] == 0:
            std = v.std(axis=0)
            if not np.all(std > 0):
                return  # no fluctuation yet to set the velocity scale
            st["pdf_edges"] = np.stack([np.linspace(-self.pdf_width * s, self.pdf_width * s, self.pdf_bins + 1)
                                        for s in std], axis=1)
            st["pdf_counts"] = np.zeros((self.nspecies, self.pdf_bins, 3))
        for s in range(self.nspecies):
            vs = v[self.species == s]
            for c in range(3):
                st["pdf_counts"][s, :, c] += np.histogram(vs[:, c], bins=st["pdf_edges"][:, c])[0]
            st["pdf_total"][s] += vs.shape[0]

    # ---------------------------------------------------------------- results
    def _covariance(self, key1: str, key2: str, count_key: str, species: int | None) -> np.ndarray | None:
        st = self.state
        sel = slice(None) if species is None else slice(species, species + 1)
        cnt = st[count_key][sel].sum()
        if cnt == 0:
            return None
        mean = st[key1][sel].sum(axis=0) / cnt
        return st[key2][sel].sum(axis=0) / cnt - np.outer(mean, mean)

    def sample_interval(self) -> float | None:
        ts = self.state["t"]
        return float(ts[1] - ts[0]) if ts.size >= 2 else None

    def autocorrelation(self, species: int | None = None) -> np.ndarray | None:
        """R_aa(k dt), (K,3), for lags with data (eq 2-39), about the mean fluctuation."""
        st = self.state
        sel = slice(None) if species is None else slice(species, species + 1)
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
        sel = slice(None) if species is None else slice(species, species + 1)
        return self.state["msd_count"][sel].sum(axis=0)

    def msd(self, species: int | None = None) -> tuple[np.ndarray, np.ndarray] | None:
        """Lag times (K,) and mean-square displacements (K,3) (eq 2-42)."""
        dt = self.sample_interval()
        if dt is None:
            return None
        sel = slice(None) if species is None else slice(species, species + 1)
        cnt = self._msd_counts(species)
        valid = cnt > 0
        lags = np.arange(self.max_lag)[valid] * dt * self.msd_stride
        return lags, self.state["msd_sum"][sel].sum(axis=0)[valid] / cnt[valid, None]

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
        cov = self._covariance("sum_v", "sum_vv", "count", species)
        if st["pdf_edges"].shape[0] == 0 or cov is None:
            return None
        sel = slice(None) if species is None else slice(species, species + 1)
        counts = st["pdf_counts"][sel].sum(axis=0)
        total = int(st["pdf_total"][sel].sum())
        return [pdf_from_histogram(st["pdf_edges"][:, c], counts[:, c], total, float(np.sqrt(cov[c, c])))
                for c in range(3)]

    def _species_results(self, species: int | None) -> dict:
        T = self._covariance("sum_v", "sum_vv", "count", species)
        w = self._covariance("sum_w", "sum_ww", "count_w", species)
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
        """The results.json ``statistics`` dict (CONTRACT.md keys plus g(r), PDFs, per species)."""
        st = self.state
        out = self._species_results(None)
        out["samples"] = int(st["samples"])
        out["effective_viscosity"] = None
        gamma = self._shear_rate()
        if int(st["stress_samples"]) > 0 and gamma != 0.0:
            mean_stress = float(st["stress_sum"]) / int(st["stress_samples"])
            out["effective_viscosity"] = 1.0 + mean_stress / (self.viscosity * gamma)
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
        return _json_safe(out)


def _json_safe(obj):
    """Replace non-finite floats (e.g. a correlation of a component that never fluctuates) by
    None, recursively, so that results.json stays valid JSON."""
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj
