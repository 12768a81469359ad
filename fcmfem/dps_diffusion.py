"""The self-diffusion tensor of DPS spheres in simple shear: D11, D12 with D22, D33, per species.

Streamwise dispersion in shear
------------------------------
In u = gamma y e_x a tracer's streamwise displacement carries the advection of its transverse
wandering.  For a tracer whose non-affine motion is diffusive with tensor D (the Fokker-Planck
equation dP/dt + gamma y dP/dx = D_kj d_k d_j P; only the symmetric part of D enters it),
Y = y(t) - y(0) and X = x(t) - x(0) - gamma y(0) t (the displacement relative to the affine
advection at the starting height) have, by the moments of that equation,

    d<Y^2>/dt = 2 D22,    d<XY>/dt = 2 D12 + gamma <Y^2>,    d<X^2>/dt = 2 D11 + 2 gamma <XY>,

so at long times

    <Y^2> = 2 D22 t,   <XY> = 2 D12 t + gamma D22 t^2,   <X^2> = 2 D11 t + 2 gamma D12 t^2 + (2/3) gamma^2 D22 t^3.

Estimator
---------
X = xi + gamma int_0^t Y ds, where xi = int_0^t (v_x - u(y)) ds is the non-affine
displacement (the path of the slip).  The kernels integrate xi exactly along every flight
(``dps_kernels._advance``), so the DPS reports

    D11 = (1/2) d<xi^2>/dt,   D12 = (1/2) d<xi Y>/dt,   D22 = (1/2) d<Y^2>/dt,   D33 = (1/2) d<Z^2>/dt,

fitted over the long-time tail where the moments grow linearly (``nonaffine_diffusivities``;
results.json: one time origin, the start of the statistics, as for D22 and D33; studies that
keep the record average over all origins, ``multi_origin_moments``).  Fitting <X^2> instead is ill-conditioned: its t^3
term, (2/3) gamma^2 D22 t^3, is (gamma t)^2 D22/(3 D11) times the D11 term (about 30 times it
after 10 strains), so D11 is the small difference of large noisy terms and carries the
scatter of D22 amplified by (gamma t)^2; subtracting the advection integral along each path
removes that term exactly.  ``affine_moments`` gives the formulas above, for checking.

D12 here is the symmetric part (D12 + D21)/2 of the thesis's Fickian tensor (eq 3-89): tracer
dispersion in homogeneous shear sees only the symmetric part, as the Fokker-Planck equation does.

Per species
-----------
For each species the accumulators hold the velocity sums (the kinetic stress T_ij of eq 3-45
per species) and, at every sample, the species means of Y^2, Z^2, xi^2 and xi Y.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .stats.diffusion import diffusive_regime, diffusivity

#: Columns of ``series_dispersion``: species means of Y^2, Z^2, xi^2, xi Y.
DISPERSION_MOMENTS = ("yy", "zz", "xixi", "xiy")


def affine_moments(t: np.ndarray, D11: float, D12: float, D22: float, shear_rate: float) -> dict[str, np.ndarray]:
    """Long-time <X^2>, <XY>, <Y^2> (each (K,)) of a tracer in shear with diffusion tensor D (module doc)."""
    t = np.asarray(t, dtype=float)
    g = float(shear_rate)
    return {"xx": 2 * D11 * t + 2 * g * D12 * t**2 + (2.0 / 3.0) * g**2 * D22 * t**3,
            "xy": 2 * D12 * t + g * D22 * t**2, "yy": 2 * D22 * t}


def nonaffine_diffusivities(t: np.ndarray, yy: np.ndarray, xixi: np.ndarray,
                            xiy: np.ndarray) -> tuple[float | None, float | None]:
    """(D11, D12) from the non-affine moments <xi^2>, <xi Y> (each (K,)) at times t (K,).

    Fitted over the diffusive tail (``stats.diffusion.diffusive_regime``) of <xi^2> or of <Y^2>,
    the later of the two where both are found: the slip and the transverse velocity lose their
    memory together (rate phi_a, eq 3-91), and one-origin moments of a few hundred spheres are
    often too noisy for the slope test on both.  (None, None) while neither is diffusive.
    """
    t = np.asarray(t, dtype=float)
    found = [r for r in (diffusive_regime(t, xixi), diffusive_regime(t, yy)) if r is not None]
    if not found:
        return None, None
    sel = slice(max(r.start for r in found), t.size)
    if t[sel].size < 3:
        return None, None
    d11 = 0.5 * np.polyfit(t[sel], np.asarray(xixi)[sel], 1)[0]
    d12 = 0.5 * np.polyfit(t[sel], np.asarray(xiy)[sel], 1)[0]
    return float(d11), float(d12)


# ----------------------------------------------------------------------------------------
# Accumulators on a dps.DPSState (fields nonaffine, stats_species, series_dispersion)
# ----------------------------------------------------------------------------------------
def start(state: Any) -> None:
    """Reset the non-affine displacements and the per-species accumulators (statistics begin)."""
    state.nonaffine[:] = 0.0
    state.stats_species = np.zeros((0, 12))
    state.series_dispersion = np.zeros((0, 0, len(DISPERSION_MOMENTS)))


def species_sums(species: np.ndarray, values: np.ndarray, n_species: int) -> np.ndarray:
    """Column sums (S, K) of values (N, K) over the spheres of each species (N,) indices.

    By bincount, not a (S, N) indicator matrix times values: that product went to the
    multithreaded BLAS at every sample, and its spinning threads halved the speed of a whole
    1000-sphere DPS run on this 2-core machine (30 strain units: 2.8-3.0 s, against 1.3-1.4 s).
    """
    return np.stack([np.bincount(species, weights=values[:, k], minlength=n_species)
                     for k in range(values.shape[1])], axis=1)


def accumulate(state: Any, vpp: np.ndarray, species: np.ndarray) -> None:
    """Add one sample: velocity fluctuations vpp (N,3) to each species' sums, and the species
    means of the dispersion moments (S,4) to ``series_dispersion``; species (N,) indices or None (one)."""
    n = vpp.shape[0]
    species = np.zeros(n, dtype=np.int64) if species is None else np.asarray(species, dtype=np.int64)
    n_species = int(species.max()) + 1
    if state.stats_species.shape[0] != n_species:
        state.stats_species = np.zeros((n_species, 12))
    counts = np.bincount(species, minlength=n_species).astype(float)
    state.stats_species += species_sums(species, np.hstack([vpp, (vpp[:, :, None] * vpp[:, None, :]).reshape(-1, 9)]),
                                        n_species)
    d, xi = state.displacement, state.nonaffine
    moments = np.stack([d[:, 1] ** 2, d[:, 2] ** 2, xi**2, xi * d[:, 1]], axis=1)
    means = species_sums(species, moments, n_species) / np.maximum(counts, 1.0)[:, None]
    series = state.series_dispersion
    if series.shape[1:] != means.shape:
        series = np.zeros((0,) + means.shape)
    state.series_dispersion = np.concatenate([series, means[None]], axis=0)


def _tensor_diffusivities(t: np.ndarray, moments: np.ndarray) -> dict[str, float | None]:
    """D11, D12, D22, D33 from a (K,4) series of DISPERSION_MOMENTS."""
    if moments.shape[0] == 0 or t.size != moments.shape[0]:
        return {"D11": None, "D12": None, "D22": None, "D33": None}
    d11, d12 = nonaffine_diffusivities(t, moments[:, 0], moments[:, 2], moments[:, 3])
    return {"D11": d11, "D12": d12, "D22": diffusivity(t, moments[:, 0]), "D33": diffusivity(t, moments[:, 1])}


def statistics(state: Any, species: np.ndarray | None, radii: np.ndarray, relaxation_times: np.ndarray) -> dict:
    """D11, D12 of all spheres and the per-species statistics of a run.

    Returns {"D11", "D12", "species": [{"index", "count", "radius", "relaxation_time", "T" (3,3),
    "granular_temperature", "D11", "D12", "D22", "D33"}, ...]}; species (N,) or None (one species),
    radii (N,), relaxation_times (N,).
    """
    n = state.positions.shape[0]
    species = np.zeros(n, dtype=np.int64) if species is None else np.asarray(species, dtype=np.int64)
    counts = np.bincount(species, minlength=int(species.max()) + 1 if n else 1)
    series = state.series_dispersion
    t = state.series_msd_t
    out: dict = {}
    if series.shape[0] and series.shape[1] == counts.size:
        overall = np.einsum("ksm,s->km", series, counts / max(n, 1))
        out.update({k: v for k, v in _tensor_diffusivities(t, overall).items() if k in ("D11", "D12")})
    else:
        out.update({"D11": None, "D12": None})
    rows = []
    for s, count in enumerate(counts):
        row: dict = {"index": s, "count": int(count)}
        members = species == s
        if count:
            row["radius"] = float(radii[members][0])
            row["relaxation_time"] = float(relaxation_times[members][0])
        if state.stats_species.shape[0] == counts.size and state.stats_samples > 0 and count:
            tot = state.stats_samples * count
            mean = state.stats_species[s, :3] / tot
            T = state.stats_species[s, 3:].reshape(3, 3) / tot - np.outer(mean, mean)
            row.update({"T": T, "granular_temperature": float(np.trace(T) / 3.0)})
        if series.shape[0] and series.shape[1] == counts.size:
            row.update(_tensor_diffusivities(t, series[:, s, :]))
        rows.append(row)
    out["species"] = rows
    return out


# ----------------------------------------------------------------------------------------
# Many time origins (studies that keep the displacement record)
# ----------------------------------------------------------------------------------------
def multi_origin_moments(record: np.ndarray, max_lag: int) -> np.ndarray:
    """Moments (max_lag+1, 4) of DISPERSION_MOMENTS at lags 0..max_lag samples, averaged over all
    time origins of the record and all spheres.

    record (K, N, 4): per sample and sphere the unwrapped x, y, z displacements and xi (the
    ``displacement`` columns and ``nonaffine`` of a DPSState), at a fixed sampling interval.
    """
    rec = np.asarray(record, dtype=float)
    out = np.zeros((max_lag + 1, len(DISPERSION_MOMENTS)))
    for lag in range(1, max_lag + 1):
        d = rec[lag:] - rec[:-lag]
        out[lag] = [np.mean(d[..., 1] ** 2), np.mean(d[..., 2] ** 2), np.mean(d[..., 3] ** 2),
                    np.mean(d[..., 3] * d[..., 1])]
    return out


def fit_tensor(t: np.ndarray, moments: np.ndarray, t_min: float, t_max: float) -> dict[str, float]:
    """D11, D12, D22, D33 as half the slopes of the moments (K,4) against lag t (K,) over [t_min, t_max]."""
    sel = (t >= t_min) & (t <= t_max)
    if np.count_nonzero(sel) < 3:
        raise ValueError(f"fit_tensor: fewer than 3 lags in [{t_min}, {t_max}]")
    slopes = np.polyfit(t[sel], moments[sel], 1)[0]
    return {"D22": 0.5 * slopes[0], "D33": 0.5 * slopes[1], "D11": 0.5 * slopes[2], "D12": 0.5 * slopes[3]}
