"""The results.json dictionary: the keys every run writes, built in one place.

Every runner (FCM static, static samples, dynamics, DPS) calls :func:`run_results`, so the
contract's keys (docs/contract.md) have one spelling and one default: a model without rotation
or stresslets reports zeros of the right shape, never a missing key.
"""

from __future__ import annotations

import numpy as np


def run_results(
    positions: np.ndarray,
    radii: np.ndarray,
    model: dict,
    statistics: dict,
    timing: dict,
    solver: dict,
    warnings: list[str],
    velocity: np.ndarray | None = None,
    angular_velocity: np.ndarray | None = None,
    stresslet: np.ndarray | None = None,
    **extra,
) -> dict:
    """results.json of a run at its last configuration.

    Args:
        positions: (N,3) last positions; radii: (N,).
        velocity, angular_velocity: (N,3) total particle motion (None: zeros).
        stresslet: (N,3,3) (None: zeros).
        model, statistics, timing, solver: the contract's entries; warnings: list of strings.
        extra: run-specific keys appended after the contract's (e.g. ``time``).
    """
    n = np.shape(positions)[0]
    out = {
        "velocity": np.zeros((n, 3)) if velocity is None else velocity,
        "angular_velocity": np.zeros((n, 3)) if angular_velocity is None else angular_velocity,
        "stresslet": np.zeros((n, 3, 3)) if stresslet is None else stresslet,
        "positions": positions,
        "radii": radii,
        "model": model,
        "statistics": statistics,
        "timing": timing,
        "solver": solver,
        "warnings": warnings,
    }
    out.update(extra)
    return out


def run_timing(setup_s: float, solve_s: float, steps: int, particle_steps: int | None) -> dict:
    """The ``timing`` entry: set-up and solve seconds, steps, and particle steps per solve second.

    ``particle_steps`` (N times the steps or samples done; None where it does not apply) over
    ``solve_s`` gives ``particle_steps_per_s``, None when nothing was timed.
    """
    rate = particle_steps / solve_s if particle_steps is not None and solve_s > 0 else None
    return {"setup_s": setup_s, "solve_s": solve_s, "steps": steps, "particle_steps_per_s": rate}
