"""Pairs of particles and the equal and opposite forces within them.

The bookkeeping shared by the repulsion barrier (``repulsion.py``) and lubrication
(``lubrication.py``): which pairs interact, the forces on each, their net particle forces and
the pair-force dipole that enters the particle stress (eqs 2-55, 2-61).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .particles import pair_cutoff_pairs


@dataclass
class PairForces:
    """Equal and opposite forces within pairs of particles.

    Attributes:
        i, j: (P,) particle indices of each pair.
        separation: (P,3) d = x_i - x_j (minimum image).
        force: (P,3) force on particle i; particle j receives -force.
    """

    i: np.ndarray
    j: np.ndarray
    separation: np.ndarray
    force: np.ndarray

    @classmethod
    def empty(cls) -> "PairForces":
        return cls(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)))

    def __len__(self) -> int:
        return int(self.i.shape[0])

    def particle_forces(self, n: int) -> np.ndarray:
        """Net force on every particle, (N,3); sums to zero by construction."""
        out = np.zeros((n, 3))
        np.add.at(out, self.i, self.force)
        np.add.at(out, self.j, -self.force)
        return out

    def dipole(self) -> np.ndarray:
        """Pair-force dipole sum_p d_p (x) F_p, (3,3) with [a, b] = sum d_a F_b.

        The particle stress of these forces is -dipole / V (eqs 2-55, 2-61).
        """
        return np.einsum("pa,pb->ab", self.separation, self.force)

    def __add__(self, other: "PairForces") -> "PairForces":
        return PairForces(
            np.concatenate([self.i, other.i]),
            np.concatenate([self.j, other.j]),
            np.concatenate([self.separation, other.separation]),
            np.concatenate([self.force, other.force]),
        )


def close_pairs(domain, positions: np.ndarray, radii: np.ndarray, range_radii: float):
    """Pairs (i, j, d) with |d| < range_radii * (a_i + a_j) / 2, from ``particles.pair_cutoff_pairs``."""
    return pair_cutoff_pairs(domain, positions, radii, range_radii)


def select_pairs(pairs, radii: np.ndarray, range_radii: float):
    """Keep the pairs of a given list that are within range_radii mean radii; arrays i, j, d, r."""
    i, j, d = (np.asarray(p) for p in pairs)
    i = i.astype(int).reshape(-1)
    j = j.astype(int).reshape(-1)
    d = d.reshape(-1, 3).astype(float)
    r = np.linalg.norm(d, axis=1)
    keep = r < range_radii * 0.5 * (radii[i] + radii[j])
    return i[keep], j[keep], d[keep], r[keep]


def pairs_in_range(domain, positions: np.ndarray, radii, range_radii: float, pairs=None):
    """The configuration as arrays and its pairs within ``range_radii`` mean radii.

    positions (N,3) and radii (N,) or scalar; ``pairs`` optional candidates (i, j, d), by
    default searched with ``close_pairs``.  Returns positions (N,3), radii (N,), and i, j (P,),
    d (P,3), r (P,) of the pairs in range.
    """
    positions = np.asarray(positions, dtype=float)
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (positions.shape[0],))
    if pairs is None:
        pairs = close_pairs(domain, positions, radii, range_radii)
    return (positions, radii) + select_pairs(pairs, radii, range_radii)


class PairSummary:
    """``dipole`` and ``pairs`` of a result that carries ``pair_forces`` (a PairForces)."""

    pair_forces: PairForces

    @property
    def dipole(self) -> np.ndarray:
        """(3,3) pair-force dipole sum d (x) F (see ``PairForces.dipole``)."""
        return self.pair_forces.dipole()

    @property
    def pairs(self) -> int:
        """Number of interacting pairs."""
        return len(self.pair_forces)
