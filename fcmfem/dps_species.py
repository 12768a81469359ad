"""A drag relaxation time per sphere for the DPS: Stokes drag at one particle density.

Stokes drag on a sphere of radius a and density rho_p gives tau_p = m_p / (6 pi mu a)
= 2 rho_p a^2 / (9 mu) (eq 3-4).  In one fluid at one particle density every sphere's
relaxation time therefore scales as a^2::

    tau_p(a) = tau_ref (a / a_ref)^2,

with tau_ref the scene's ``model.relaxation_time`` (or ``model.stokes_number / shear_rate``)
referring to the reference radius a_ref, the radius of species 0: the first
``[particles.random] species`` table, or the smallest radius of an explicit particle list.  A
species table may give its own ``relaxation_time`` (a drag correction, say); it replaces that
species' tau_p and leaves its mass (4/3) pi a^3 rho_p alone, rho_p = 9 mu tau_ref / (2 a_ref^2)
being one density for all spheres.

The kernels take 1/tau_p per sphere (0 where tau_p is infinite: no drag).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np


def species_relaxation_times(radii: Sequence[float], reference_time: float,
                             overrides: Sequence[float | None] | None = None) -> np.ndarray:
    """tau_p of each species (S,): reference_time (a_k / a_0)^2, or the species' own value.

    radii (S,): the species radii, species 0 the reference; overrides (S,): a relaxation time
    or None per species (None: the a^2 rule).
    """
    a = np.asarray(radii, dtype=float)
    taus = reference_time * (a / a[0]) ** 2
    for k, tau in enumerate(overrides or []):
        if tau is not None:
            taus[k] = float(tau)
    return taus


def particle_relaxation_times(species: np.ndarray, species_times: np.ndarray) -> np.ndarray:
    """tau_p of each sphere (N,) from its species index (N,) and the species' tau_p (S,)."""
    return np.asarray(species_times, dtype=float)[np.asarray(species, dtype=np.int64)]


def relaxation_times_of(config: Any, n: int) -> np.ndarray:
    """tau_p of each of n spheres (N,): ``config.relaxation_times``, or ``config.relaxation_time`` for all.

    Raises ValueError for a per-sphere array of the wrong length or with values not > 0.
    """
    given = getattr(config, "relaxation_times", None)
    if given is None:
        return np.full(n, float(config.relaxation_time))
    taus = np.asarray(given, dtype=float)
    if taus.shape != (n,):
        raise ValueError(f"relaxation_times must have one value per sphere ({n}), got shape {taus.shape}")
    if not np.all(taus > 0.0):
        raise ValueError(f"relaxation_times must all be > 0 (math.inf for no drag), got min {taus.min()}")
    return taus


def inverse_relaxation_times(config: Any, n: int) -> np.ndarray:
    """1/tau_p of each sphere (N,), 0 where tau_p is infinite (the kernels' inv_tau)."""
    taus = relaxation_times_of(config, n)
    inv = np.zeros(n)
    finite = np.isfinite(taus)
    inv[finite] = 1.0 / taus[finite]
    return inv


def shortest_relaxation_time(config: Any) -> float:
    """The smallest tau_p of a run (sets the time step, ``dps.choose_time_step``)."""
    given = getattr(config, "relaxation_times", None)
    if given is None:
        return float(config.relaxation_time)
    return float(np.min(relaxation_times_of(config, np.size(given))))


def scene_relaxation_times(species_tables: list[dict] | None, species: np.ndarray, radii: np.ndarray,
                           reference_time: float) -> np.ndarray | None:
    """Per-sphere tau_p (N,) of a DPS scene, or None when every sphere has reference_time.

    species_tables: the ``[particles.random] species`` list (may be empty: explicit particles,
    whose species are their distinct radii, smallest first); species (N,), radii (N,).
    """
    n_species = int(species.max()) + 1 if species.size else 0
    if n_species == 0:
        return None
    species_radii = [float(radii[species == k][0]) if np.any(species == k) else math.nan for k in range(n_species)]
    if species_tables:
        species_radii = [float(t["radius"]) for t in species_tables]
    overrides = [t.get("relaxation_time") for t in (species_tables or [])]
    taus = species_relaxation_times(species_radii, reference_time, overrides)
    if np.all(taus == reference_time):
        return None  # one tau_p for all: the scalar path, as before species had their own
    return particle_relaxation_times(species, taus)


def check_species_relaxation(random: dict | None, model: dict) -> list[str]:
    """Scene problems with ``particles.random.species[k].relaxation_time`` (empty list if none)."""
    problems: list[str] = []
    tables = (random or {}).get("species") or []
    if not isinstance(tables, list):
        return problems
    for k, table in enumerate(tables):
        if not isinstance(table, dict) or "relaxation_time" not in table:
            continue
        tau = table["relaxation_time"]
        if model.get("kind") != "dps":
            problems.append(f"particles.random.species[{k}].relaxation_time is a DPS parameter "
                            "(model.kind = \"dps\"); the FCM models have no particle inertia")
        elif isinstance(tau, bool) or not isinstance(tau, (int, float)) or not tau > 0.0:
            problems.append(f"particles.random.species[{k}].relaxation_time = {tau!r}: must be a number > 0 "
                            "(inf for no drag)")
    return problems


def reference_radius(species: np.ndarray, radii: np.ndarray) -> float:
    """a_ref of the scene's tau_p: the radius of species 0, or the mean radius when there is one species."""
    species = np.asarray(species)
    if species.size == 0 or np.all(species == species[0]):
        return float(np.mean(radii))
    return float(np.asarray(radii)[species == 0][0])
