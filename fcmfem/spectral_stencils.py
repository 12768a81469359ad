"""Per-configuration stencils of the spectral FCM, built once and shared by every solve there.

The rigidity iteration (``mobility.solve_mobility``) solves the same configuration many times
with different stresslets.  Everything that depends on the positions and radii only is built
here once: the particles' space-filling-curve order, their envelopes, the per-axis windows,
displacements and 1D Gaussian factors of both widths, the z range of every stencil row inside
the truncation sphere and inside the dipole ball, the normalisations, and the particle lists of
the grid tiles that spreading and filtering work through (``spectral_kernels``).  ``Stencils.matches``
is the cheap check that the positions have not changed.

The sphere of the monopole is ``truncation * sigma`` (eq 2-6 truncated, as ``forcing`` defines
it); the dipole terms may be cut on their own, smaller ball ``dipole_truncation * sigma'``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from . import spectral_kernels
from .forcing import Envelopes

#: Width of the Morton-curve cells in grid points (particles within a cell stay together).
MORTON_CELL_POINTS = 4
#: Bytes of the force grid one tile holds (3 components, tx x ty columns of nz points), so that a
#: tile stays in cache while its particles add their rows; with the compiled kernels, tiles of 4 to
#: 16 columns at 128^3 measured the same (docs/spectral.md).
TILE_BYTES = 1 << 20
#: The most columns a tile has along x and along y.
MAX_TILE_COLUMNS = 16
#: A level cut at n monopole sigmas (``Stencils.at``) cuts the dipole terms at this many times n
#: dipole sigmas (0.93 n sigma, where the dipole terms of the monopole's ball reach 1.24 n sigma'):
#: on two scenes of 60 and 500 spheres at sigma = 1.5 dx, with and without forces, the largest
#: error over V, Omega, E at every level from 4 to 6 was that of the whole ball to 2 digits; at
#: 1.0 it was 2-4x the level's bound, at 1.1 up to 0.94 of it.
LEVEL_DIPOLE_RATIO = 1.15


def row_dtype(width: int) -> type:
    """The smallest integer type of the row table of windows ``width`` points wide.

    The entries are window positions: one byte each while windows have at most 255 points, two
    bytes beyond.  The table is read once per row and pass, so its size is memory traffic:
    6.4 MB at 4000 spheres and 6 sigma, against 26 MB as int32.
    """
    if width <= np.iinfo(np.uint8).max:
        return np.uint8
    if width <= np.iinfo(np.int16).max:
        return np.int16
    raise ValueError(f"stencil windows of {width} points exceed the row table's range")


@dataclass
class Stencils:
    """Stencils of N particles on one grid, in the spatial order the kernels visit them.

    Attributes:
        positions, radii: (N,3), (N,) the configuration as the caller gave it (the cache key).
        order: (N,) permutation of the caller's particles into the kernels' order; ``inverse``
            its inverse.
        pos: (N,3) positions wrapped into the box, in kernel order.
        env: envelopes in kernel order; dipole_cutoff (N,) the dipole ball's radius.
        start, count: (N,3) first unwrapped index and length of each axis window.
        disp, mono, dip: (3,N,M) displacements and 1D factors of widths sigma and sigma'.
        dipz: (N,M) dip * disp along z; index: (3,N,M) wrapped grid indices.
        zprof32: (3,N,M) float32 copies of the z profiles mono[2], dip[2] and dipz, which the
            compiled single-precision kernels read.
        rows: (N,M,M,4) z ranges of each row in the cutoff and the dipole ball (``ROW_*``).
        span: (N,2,2) window positions [lo, hi) along x (0) and y (1) that the kernels visit:
            the whole window here, the rows of a smaller ball in :meth:`at`'s stencils.
        truncation: the cutoff in monopole sigmas these rows cut at; hz the grid spacing in z.
        norm_m, norm_d: (N,) (2 pi sigma^2)^-3/2 and (2 pi sigma'^2)^-3/2.
        tile_shape: (tx, ty) grid columns per tile; tile_start, tile_particles: CSR lists of the
            particles reaching each tile; particle_start, particle_entries: each particle's
            entries in tile_particles, in a fixed order (``spectral_kernels.tile_lists``).
    """

    positions: np.ndarray
    radii: np.ndarray
    order: np.ndarray
    inverse: np.ndarray
    pos: np.ndarray
    env: Envelopes
    dipole_cutoff: np.ndarray
    start: np.ndarray
    count: np.ndarray
    disp: np.ndarray
    mono: np.ndarray
    dip: np.ndarray
    dipz: np.ndarray
    zprof32: np.ndarray
    index: np.ndarray
    rows: np.ndarray
    norm_m: np.ndarray
    norm_d: np.ndarray
    tile_shape: tuple[int, int]
    tile_start: np.ndarray
    tile_particles: np.ndarray
    particle_start: np.ndarray
    particle_entries: np.ndarray
    span: np.ndarray
    truncation: float
    hz: float
    levels: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n(self) -> int:
        return self.pos.shape[0]

    def matches(self, positions: np.ndarray, radii: np.ndarray) -> bool:
        """True when positions (N,3) and radii (N,) are exactly those the stencils were built for."""
        return (positions.shape == self.positions.shape and np.array_equal(positions, self.positions)
                and np.array_equal(radii, self.radii))

    def at(self, truncation: float, fill: Callable | None = None) -> "Stencils":
        """These stencils cut at a smaller ball, ``truncation`` monopole sigmas (itself if not smaller).

        fill(stencils, cut, cut_d, rows, span): what builds the level's row table, bitwise
        :func:`numba_level_rows` (the default), e.g. ``spectral_native.level_rows``.

        The windows, factors and tile lists are shared; only the row table and the visited
        spans are new (a few ms at 4000 spheres), kept until another level is asked for: the
        last level is cached, and a level built again is the same.
        The dipole ball is the smallest of ``LEVEL_DIPOLE_RATIO * truncation`` dipole sigmas, the
        new ball and this one's.  Solving with them is the same as solving with stencils built at
        that truncation and dipole truncation (tests/test_spectral_levels.py).
        """
        if truncation >= self.truncation:
            return self
        key = float(truncation)
        if key not in self.levels:
            cut, cut_d = self.level_balls(key)
            # one level at a time, in the previous level's arrays: an inexact iteration relaxes its
            # products monotonically, so it does not come back to a level, and a first touch of a
            # new table's pages costs more here than building it (4 tables: 25 MB at 4000 spheres)
            old = self.levels.popitem()[1] if self.levels else None
            rows = np.zeros_like(self.rows) if old is None else old.rows
            span = np.zeros_like(self.span) if old is None else old.span
            if old is not None:
                rows.fill(0)
                span.fill(0)
            if self.n:
                (fill or numba_level_rows)(self, cut, cut_d, rows, span)
            self.levels[key] = replace(self, rows=rows, span=span, truncation=key, dipole_cutoff=cut_d, levels={})
        return self.levels[key]

    def level_balls(self, truncation: float) -> tuple[np.ndarray, np.ndarray]:
        """The monopole and dipole cutoffs (N,), (N,) of the level at ``truncation`` sigmas (:meth:`at`)."""
        cut = truncation * self.env.sigma
        dipole = LEVEL_DIPOLE_RATIO * truncation * self.env.sigma_dipole
        return cut, np.minimum(np.minimum(cut, self.dipole_cutoff), dipole)

    def points(self) -> int:
        """Grid points inside the truncation spheres, summed over particles."""
        r = self.rows
        return int(np.sum(np.maximum(r[..., spectral_kernels.ROW_K1] - r[..., spectral_kernels.ROW_K0], 0)))

    def dipole_points(self) -> int:
        """Grid points inside the dipole balls, summed over particles."""
        r = self.rows
        return int(np.sum(r[..., spectral_kernels.ROW_D1] - r[..., spectral_kernels.ROW_D0]))


def numba_level_rows(st: Stencils, cut: np.ndarray, cut_d: np.ndarray, rows: np.ndarray, span: np.ndarray) -> None:
    """The row table rows (N,M,M,4) (zeroed) and spans (N,2,2) of the balls cut, cut_d (N,) in st's
    windows, by the numba kernel (``spectral_kernels.level_rows``)."""
    spectral_kernels.level_rows(st.pos, st.disp, st.start, st.count, cut, cut_d, st.hz, rows, span)


def morton_order(pos: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """Permutation (N,) of pos (N,3) along a Morton (Z-order) curve of cells of widths cell (3,)."""
    cells = (pos / cell).astype(np.int64)
    key = np.zeros(pos.shape[0], dtype=np.int64)
    for bit in range(20):
        for axis in range(3):
            key |= ((cells[:, axis] >> bit) & 1) << (3 * bit + axis)
    return np.argsort(key, kind="stable")


def tile_shape(grid: tuple[int, int, int]) -> tuple[int, int]:
    """Columns (tx, ty) of a tile: square, at most MAX_TILE_COLUMNS, holding about TILE_BYTES."""
    side = int(math.sqrt(TILE_BYTES / (3 * 8 * grid[2])))
    side = max(1, min(MAX_TILE_COLUMNS, side))
    return min(side, grid[0]), min(side, grid[1])


def build_stencils(
    positions: np.ndarray,
    radii: np.ndarray,
    size: np.ndarray,
    grid: tuple[int, int, int],
    truncation: float,
    dipole_truncation: float | None,
) -> Stencils:
    """Stencils of particles at positions (N,3) with radii (N,) on a grid of a periodic box.

    dipole_truncation: the dipole ball in units of sigma' (None: the monopole's cutoff
    ``truncation * sigma``; never larger than it).
    """
    positions = np.array(positions, dtype=float).reshape(-1, 3)
    radii = np.array(np.broadcast_to(np.asarray(radii, dtype=float), positions.shape[:1]))
    spacing = size / np.asarray(grid)
    wrapped = np.mod(positions, size)
    # Particles are visited in a space-filling-curve order: neighbours share grid cache lines.
    order = morton_order(wrapped, MORTON_CELL_POINTS * spacing)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(order.size)
    pos = np.ascontiguousarray(wrapped[order])
    env = Envelopes.from_radii(radii[order], truncation)
    cut_d = env.cutoff if dipole_truncation is None else np.minimum(dipole_truncation * env.sigma_dipole, env.cutoff)
    n = pos.shape[0]
    width = max(min(2 * math.floor(float(env.cutoff.max(initial=0.0)) / h) + 2, g) for h, g in zip(spacing, grid))
    width = -(-width // 4) * 4  # whole 4-point blocks for the vector kernels (spectral_native)
    start, count = np.zeros((n, 3), np.int64), np.zeros((n, 3), np.int64)
    disp, mono, dip = (np.zeros((3, n, width)) for _ in range(3))
    dipz = np.zeros((n, width))
    index = np.zeros((3, n, width), np.int64)
    rows = np.zeros((n, width, width, 4), row_dtype(width))
    h = tuple(float(x) for x in spacing)
    if n:
        spectral_kernels.build_stencils(pos, env.sigma, env.sigma_dipole, env.cutoff, np.ascontiguousarray(cut_d), h,
                                        tuple(grid), start, count, disp, mono, dip, dipz, index, rows)
    span = np.zeros((n, 2, 2), np.int64)
    span[:, :, 1] = count[:, :2]
    tiles = tile_shape(tuple(grid))
    tile_start, tile_particles, particle_start, particle_entries = spectral_kernels.tile_lists(
        index, count, grid[0], grid[1], tiles[0], tiles[1])
    return Stencils(
        positions=positions, radii=radii, order=order, inverse=inverse, pos=pos, env=env,
        dipole_cutoff=np.asarray(cut_d), start=start, count=count, disp=disp, mono=mono, dip=dip, dipz=dipz,
        zprof32=np.stack([mono[2], dip[2], dipz]).astype(np.float32), index=index, rows=rows,
        norm_m=(2.0 * np.pi * env.sigma**2) ** -1.5,
        norm_d=(2.0 * np.pi * env.sigma_dipole**2) ** -1.5, tile_shape=tiles, tile_start=tile_start,
        tile_particles=tile_particles, particle_start=particle_start, particle_entries=particle_entries,
        span=span, truncation=float(truncation), hz=h[2],
    )
