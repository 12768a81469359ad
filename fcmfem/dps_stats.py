"""Statistics of a DPS run: samples, accumulators and the results.json ``statistics`` they give.

``sample`` records one configuration (the granular temperature's time series, and once the
warm-up is over the velocity moments, the velocity PDF, the mean-square displacements and the
per-species accumulators of ``dps_diffusion``); ``statistics`` turns the accumulators of a
``dps.DPSState`` into the documented keys (docs/contract.md, docs/dps.md): T_ij, the kinetic and
collisional stresses (eqs 3-30, 3-46), collision frequencies with the repeats of a pair counted
apart, the self-diffusivities, the restitutions applied and the particulate viscosities.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import dps_diffusion, dps_species, restitution
from .domains import Domain
from .encounters import repeat_window
from .particulate_viscosity import measured_viscosity
from .stats import covariance, granular_temperature, velocity_fluctuations
from .stats.diffusion import diffusivity

#: Velocity PDF bins, in units of the component's standard deviation.
PDF_EDGES = np.linspace(-6.0, 6.0, 61)


def self_diffusivity(t: np.ndarray, msd: np.ndarray) -> float | None:
    """D = (1/2) d<dx^2>/dt at long times (eq 3-96), or None while the motion is not diffusive.

    t (K,), msd (K,).  The one rule of the package (``stats.diffusion.diffusivity``, as the FCM
    statistics use): the diffusive regime is the long-time tail where every local log-log slope
    is 1 within 0.15, over at least a factor 2 in time, and D comes from a straight-line fit
    there.  (The DPS used to fit the second half of the record and accept a slope within 0.2:
    a tail that bends late, or starts late, was fitted where it was not yet linear.)
    """
    return diffusivity(t, msd)


def sample(state: Any, domain: Domain, masses: np.ndarray, config: Any,
           species: np.ndarray | None = None) -> float:
    """Record one sample (time series; accumulators once statistics run); returns instantaneous T."""
    vpp = velocity_fluctuations(domain, state.positions, state.velocities)
    T_now = granular_temperature(covariance(vpp))
    state.series_t = np.append(state.series_t, state.time)
    state.series_T = np.append(state.series_T, T_now)
    if not state.stats_started and state.time >= config.warmup - 1e-12 * max(1.0, abs(config.warmup)):
        start_statistics(state)
    if state.stats_started:
        state.stats_samples += 1
        state.stats_sum_v += vpp.sum(axis=0)
        state.stats_sum_vv += vpp.T @ vpp
        state.stats_sum_mv += masses @ vpp
        state.stats_sum_mvv += (vpp * masses[:, None]).T @ vpp
        std = vpp.std(axis=0)
        for c in range(3):
            if std[c] > 0.0:
                state.stats_pdf[c] += np.histogram((vpp[:, c] - vpp[:, c].mean()) / std[c], bins=PDF_EDGES)[0]
        state.series_msd = np.vstack([state.series_msd, np.mean(state.displacement**2, axis=0)])
        dps_diffusion.accumulate(state, vpp, species)
        state.series_msd_t = np.append(state.series_msd_t, state.time - state.stats_t0)
    return T_now


def start_statistics(state: Any) -> None:
    """Open the statistics window at the state's time: every accumulator restarts from zero."""
    state.stats_started = True
    state.stats_t0 = state.time
    state.displacement[:] = 0.0
    dps_diffusion.start(state)
    state.stats_collisions = 0
    state.stats_repeat_collisions = 0
    state.stats_wall_collisions = 0
    state.stats_virial[:] = 0.0
    state.stats_wall_impulse[:] = 0.0
    state.stats_restitution[:] = 0.0
    state.stats_restitution_hist[:] = 0.0


#: Share of repeated collisions above which a run's collision statistics are not binary
#: collisions (benchmarks/stability_study.py, part 3: it passes 0.5 near St = 1 at phi = 0.05).
REPEAT_LIMIT = 0.5


def repeat_warning(stats: dict) -> list[str]:
    """One warning when most collisions repeat a pair's previous one within the repeat window."""
    rep = stats.get("repeat_fraction")
    if rep is None or rep <= REPEAT_LIMIT:
        return []
    return [f"{rep:.0%} of the collisions repeat the same pair's within {stats['repeat_window']:.3g} time units: "
            "pairs pressed together by the shear against the drag chatter (low St), which binary-collision theory "
            "does not describe; compare first_collision_frequency (encounters), not collision_frequency, with it, "
            "and expect the event count, and the cost, to grow as St falls"]


def statistics(state: Any, domain: Domain, radii: np.ndarray, config: Any,
               species: np.ndarray | None = None) -> dict:
    """The docs/contract.md statistics of a run from its accumulators.

    T (3,3), granular_temperature, kinetic_stress (3,3) = <sum m v''v''>/V, collisional_stress
    (3,3) eq 3-46 (both in units of particle_density), collision_frequency (per particle per time),
    collision_time (eq 3-4: 1/frequency), D22, D33 (or None), time_series {t, granular_temperature},
    velocity_pdf {edges, density (3, bins)}, wall_stress (2,3) for a Couette slab; D11, D12 and
    per-species rows ``species`` (N,) indices, None: one (``dps_diffusion.statistics``).
    """
    n = state.positions.shape[0]
    vol = domain.volume()
    out: dict = {"samples": state.stats_samples, "averaging_time": state.time - state.stats_t0}
    if state.stats_samples > 0:
        count = state.stats_samples * n
        mean = state.stats_sum_v / count
        T = state.stats_sum_vv / count - np.outer(mean, mean)
        mtot = (4.0 / 3.0 * np.pi * np.sum(radii**3) * config.particle_density)
        mean_m = state.stats_sum_mv / state.stats_samples
        kin = (state.stats_sum_mvv / state.stats_samples - np.outer(mean_m, mean_m) / mtot) / vol
        width = np.diff(PDF_EDGES)
        tot = state.stats_pdf.sum(axis=1, keepdims=True)
        density = np.divide(state.stats_pdf, tot * width, out=np.zeros_like(state.stats_pdf), where=tot > 0)
    else:
        T = np.full((3, 3), np.nan)
        kin = np.full((3, 3), np.nan)
        density = np.zeros_like(state.stats_pdf)
    span = state.time - state.stats_t0
    out["T"] = T
    out["granular_temperature"] = float(np.trace(T) / 3.0)
    out["kinetic_stress"] = kin
    if state.stats_started and span > 0.0:
        out["collisional_stress"] = state.stats_virial / (vol * span)
        freq = 2.0 * state.stats_collisions / (n * span)
        out["collision_frequency"] = float(freq)
        out["collision_time"] = float(1.0 / freq) if freq > 0.0 else None
        # a pair that touches again within the repeat window is one encounter (count_repeats):
        # binary-collision theories count encounters
        first = 2.0 * (state.stats_collisions - state.stats_repeat_collisions) / (n * span)
        out["first_collision_frequency"] = float(first)
        out["repeat_collisions"] = int(state.stats_repeat_collisions)
        out["repeat_fraction"] = (float(state.stats_repeat_collisions / state.stats_collisions)
                                  if state.stats_collisions else None)
        out["repeat_window"] = float(repeat_window(domain, config))
        if domain.walls:
            area = domain.size[0] * domain.size[2]
            out["wall_stress"] = state.stats_wall_impulse / (area * span)
            out["wall_collision_frequency"] = float(state.stats_wall_collisions / (n * span))
    else:
        out["collisional_stress"] = np.full((3, 3), np.nan)
        out["collision_frequency"] = None
        out["collision_time"] = None
    msd = state.series_msd
    out["D22"] = self_diffusivity(state.series_msd_t, msd[:, 1]) if msd.shape[0] else None
    out["D33"] = self_diffusivity(state.series_msd_t, msd[:, 2]) if msd.shape[0] else None
    taus = dps_species.relaxation_times_of(config, radii.size)
    out.update(dps_diffusion.statistics(state, species, radii, taus))
    out["msd"] = {"t": state.series_msd_t.copy(), "msd": msd.copy()}
    out["time_series"] = {"t": state.series_t.copy(), "granular_temperature": state.series_T.copy()}
    out["velocity_pdf"] = {"edges": PDF_EDGES.copy(), "density": density}
    if config.impact_beta > 0.0 or min(config.restitution, config.e_wall) < 1.0:
        out["restitution"] = {"model": "impact" if config.impact_beta > 0.0 else "constant",
                              **restitution.collision_statistics(state.stats_restitution, state.stats_restitution_hist)}
    out["volume_fraction"] = float(np.sum(4.0 / 3.0 * np.pi * radii**3) / vol)
    # particulate shear stress and viscosities, kinetic and collisional (eqs 3-63, 3-69, 3-70)
    out["particulate_viscosity"] = measured_viscosity(kin, out["collisional_stress"], domain.shear_rate,
                                                      out["volume_fraction"], config.particle_density,
                                                      float(np.mean(radii)), config.relaxation_time, config.restitution,
                                                      drag_dissipation(out, radii, taus, config.particle_density, vol))
    return out


# ----------------------------------------------------------------------------------------
# Driver
# ----------------------------------------------------------------------------------------


def drag_dissipation(stats: dict, radii: np.ndarray, relaxation_times: np.ndarray, particle_density: float,
                     volume: float) -> float | None:
    """Power per unit volume the drag takes from the fluctuations: sum over species of
    rho_p phi_s tr(T_s) / tau_s (eq 3-32's drag term), from the per-species T of ``stats``.

    radii, relaxation_times (N,); None while a species has no T yet or no drag.
    """
    total = 0.0
    for row in stats.get("species", []):
        if not row.get("count"):
            continue
        if "T" not in row or not np.all(np.isfinite(row["T"])) or not math.isfinite(row["relaxation_time"]):
            return None
        phi_s = row["count"] * 4.0 / 3.0 * math.pi * row["radius"] ** 3 / volume
        total += particle_density * phi_s * float(np.trace(row["T"])) / row["relaxation_time"]
    return total if total > 0.0 else None
