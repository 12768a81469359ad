"""Short-range pair interactions of FCM particles: the repulsion barrier and lubrication.

One import surface for three modules: ``pairs.py`` (pair lists, their forces and dipole),
``repulsion.py`` (the barrier of thesis eq 2-30, between particles and from walls) and
``lubrication.py`` (the pair corrections of thesis section 3-5, explicit and implicit).
Their module docstrings state the models.  Pair ranges (``range_radii``) are counted in mean
radii of each pair, as the scene's ``repulsion.range`` and ``lubrication.range``.
"""

from __future__ import annotations

from .lubrication import (
    FCM_PAIR_RESISTANCE,
    LubricatedMobility,
    LubricatedResult,
    Lubrication,
    LubricationPairs,
    MobilityFn,
    equivalent_radius,
    exact_pair_resistance,
    fcm_pair_resistance,
    lubricated_mobility,
    lubricated_velocities,
    lubrication_correction,
    lubrication_forces,
    lubrication_pairs,
    lubrication_tensors,
)
from .pairs import PairForces, PairSummary, close_pairs, pairs_in_range, select_pairs
from .repulsion import (
    THESIS_RADIUS,
    THESIS_REPULSION_FORCE,
    Interaction,
    RepulsionBarrier,
    repulsion_forces,
    thesis_repulsion_force,
    wall_repulsion_forces,
)

__all__ = [
    "FCM_PAIR_RESISTANCE", "LubricatedMobility", "LubricatedResult", "Lubrication", "LubricationPairs",
    "MobilityFn", "equivalent_radius", "exact_pair_resistance", "fcm_pair_resistance", "lubricated_mobility",
    "lubricated_velocities", "lubrication_correction", "lubrication_forces", "lubrication_pairs",
    "lubrication_tensors", "PairForces", "PairSummary", "close_pairs", "pairs_in_range", "select_pairs", "THESIS_RADIUS",
    "THESIS_REPULSION_FORCE", "Interaction", "RepulsionBarrier", "repulsion_forces", "thesis_repulsion_force",
    "wall_repulsion_forces",
]
