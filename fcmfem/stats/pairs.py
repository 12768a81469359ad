"""Pair statistics of a configuration: pair counts and g(r) (eq 2-36, per species pair, with
the wall correction of Couette slabs) and the shear-plane angular distribution of close pairs
(fig 2-10)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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


def max_pair_radius(domain) -> float:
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
    if r_edges[-1] > max_pair_radius(domain) * (1.0 + 1e-12):
        raise ValueError(f"g(r) range {r_edges[-1]} exceeds half the period {max_pair_radius(domain)}")
    labels = np.zeros(n, int) if species is None else np.asarray(species, dtype=int)
    if pairs is None:
        from ..particles import neighbour_pairs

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

