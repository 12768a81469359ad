"""Particle state, simulation domains, neighbour search and random placement.

Shared by the FCM code (thesis chapter 2) and the inertial DPS (chapter 3).

Domains
-------
``PeriodicBox``: triply periodic box [0,Lx]x[0,Ly]x[0,Lz] sheared by Lees-Edwards images
(thesis section 2-5, Allen & Tildesley 1987).  The background flow is
u = shear_rate (y - Ly/2) e_x; the image cell above the primary one (y + Ly) is shifted in x
by ``offset`` = shear_rate Ly t (mod Lx) and moves at + shear_rate Ly relative to it.  A
particle leaving through y = Ly re-enters at y - Ly with x -= offset and v_x -= shear_rate Ly
(the thesis: "en retranchant la vitesse gamma L"); through y = 0 the reverse.

``CouetteSlab``: periodic in x and z, no-slip walls at y = 0 and y = Ly moving at
-/+ shear_rate Ly / 2, so that the same u = shear_rate (y - Ly/2) e_x is the undisturbed flow.

Minimum image
-------------
``displacement(xi, xj)`` returns the shortest lattice image of xi - xj.  With Lees-Edwards
images the lattice is sheared, so the y image is chosen first (dy -> dy - n Ly, dx -> dx - n
offset) and x and z are wrapped afterwards.  When a cutoff is below half the box size in every
periodic direction, at most one image of a pair lies within it and this construction finds it,
which is what makes the cell list below exact.

Neighbour search
----------------
``neighbour_pairs`` bins particles into cells no smaller than the cutoff and visits the cells in
order; for each it lists the cells that can hold a partner.  Across the sheared y boundary the
partner row is shifted by offset / hx cells, so up to four x cells are searched there.  The list
is deduplicated, so boxes with fewer than three cells along an axis neither miss nor double a
pair; the displacement itself is always the minimum image, computed with the same arithmetic
as ``PeriodicBox.displacement``.  A counting sort puts the pairs in (i, j) order.  Cost is
linear in N (see ``benchmarks/bench_neighbours.py``).

Random placement lives in ``placement.py`` (re-exported here).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import ClassVar, Sequence

import numba
import numpy as np

logger = logging.getLogger(__name__)

#: Cell lists are made no finer than this many cells per particle, which bounds memory when
#: the cutoff is tiny compared with the box; larger cells stay exact (only slower).
_MAX_CELLS_PER_PARTICLE = 4


# ----------------------------------------------------------------------------------------
# Domains
# ----------------------------------------------------------------------------------------
def _as_size(size) -> np.ndarray:
    arr = np.array(size, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ValueError(f"domain size must be three positive numbers, got {size!r}")
    return arr


def _nearest_integer(x: np.ndarray) -> np.ndarray:
    """floor(x + 1/2): the image index of the minimum image (same formula as the numba kernels)."""
    return np.floor(x + 0.5)


@dataclass
class PeriodicBox:
    """Triply periodic box [0,Lx]x[0,Ly]x[0,Lz] with Lees-Edwards shear images.

    size:       (3,) Lx, Ly, Lz
    shear_rate: background u = shear_rate (y - Ly/2) e_x
    offset:     x-shift of the image cell above (y + Ly) relative to the primary cell, in [0, Lx)
    """

    size: np.ndarray
    shear_rate: float = 0.0
    offset: float = 0.0
    kind: ClassVar[str] = "periodic"
    walls: ClassVar[bool] = False

    def __post_init__(self) -> None:
        self.size = _as_size(self.size)
        self.shear_rate = float(self.shear_rate)
        self.offset = self._reduce_offset(float(self.offset))

    def _reduce_offset(self, offset: float) -> float:
        lx = self.size[0]
        offset = offset % lx
        # a tiny negative offset reduces to lx in floating point
        return 0.0 if offset >= lx else offset

    def advance(self, dt: float) -> None:
        """Move the Lees-Edwards images by one time step: offset += shear_rate Ly dt (mod Lx)."""
        self.offset = self._reduce_offset(self.offset + self.shear_rate * self.size[1] * dt)

    def displacement(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        """Minimum-image separation xi - xj (shape of the broadcast, e.g. (M,3)).

        The y image is taken first (dy -> dy - n Ly with dx -> dx - n offset), then x and z wrap.
        """
        d = np.array(np.asarray(xi, dtype=float) - np.asarray(xj, dtype=float), dtype=float)
        lx, ly, lz = self.size
        n = _nearest_integer(d[..., 1] / ly)
        d[..., 1] -= n * ly
        d[..., 0] -= n * self.offset
        d[..., 0] -= lx * _nearest_integer(d[..., 0] / lx)
        d[..., 2] -= lz * _nearest_integer(d[..., 2] / lz)
        return d

    def wrap(
        self, positions: np.ndarray, velocities: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Images of positions (N,3) in the primary cell, and the matching velocities (N,3).

        Crossing y = Ly: y -= Ly, x -= offset, v_x -= shear_rate Ly; crossing y = 0 the reverse
        (as many times as needed); x and z are plain periodic.  Returns copies.
        """
        x = np.array(positions, dtype=float)
        v = None if velocities is None else np.array(velocities, dtype=float)
        lx, ly, lz = self.size
        n = np.floor(x[..., 1] / ly)
        x[..., 1] -= n * ly
        # y = -tiny maps to ly in floating point: that point is y = 0 of the cell above
        top = x[..., 1] >= ly
        x[..., 1] = np.where(top, x[..., 1] - ly, x[..., 1])
        n = n + top
        x[..., 0] -= n * self.offset
        if v is not None:
            v[..., 0] -= n * self.shear_rate * ly
        x[..., 0] = _wrap_plain(x[..., 0], lx)
        x[..., 2] = _wrap_plain(x[..., 2], lz)
        return x, v

    def background_velocity(self, x: np.ndarray) -> np.ndarray:
        """Undisturbed velocity shear_rate (y - Ly/2) e_x at points x (N,3); shape (N,3)."""
        return _shear_velocity(x, self.shear_rate, self.size[1])

    def volume(self) -> float:
        """Lx Ly Lz."""
        return float(np.prod(self.size))


@dataclass
class CouetteSlab:
    """Periodic in x and z, no-slip walls at y=0 and y=Ly moving at -/+ shear_rate*Ly/2.

    size:       (3,) Lx, Ly (wall separation), Lz
    shear_rate: wall velocity difference / Ly; undisturbed u = shear_rate (y - Ly/2) e_x
    """

    size: np.ndarray
    shear_rate: float = 0.0
    kind: ClassVar[str] = "couette"
    walls: ClassVar[bool] = True

    def __post_init__(self) -> None:
        self.size = _as_size(self.size)
        self.shear_rate = float(self.shear_rate)

    @property
    def offset(self) -> float:
        """No Lees-Edwards images between walls: always 0 (lets generic code read domain.offset)."""
        return 0.0

    def advance(self, dt: float) -> None:
        """Nothing moves with the walls' frame: a no-op kept for a common domain interface."""

    def displacement(self, xi: np.ndarray, xj: np.ndarray) -> np.ndarray:
        """Separation xi - xj with the minimum image in x and z only (shape of the broadcast)."""
        d = np.array(np.asarray(xi, dtype=float) - np.asarray(xj, dtype=float), dtype=float)
        lx, _, lz = self.size
        d[..., 0] -= lx * _nearest_integer(d[..., 0] / lx)
        d[..., 2] -= lz * _nearest_integer(d[..., 2] / lz)
        return d

    def wrap(
        self, positions: np.ndarray, velocities: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Positions (N,3) with x and z wrapped into the cell; velocities copied unchanged."""
        x = np.array(positions, dtype=float)
        v = None if velocities is None else np.array(velocities, dtype=float)
        x[..., 0] = _wrap_plain(x[..., 0], self.size[0])
        x[..., 2] = _wrap_plain(x[..., 2], self.size[2])
        return x, v

    def background_velocity(self, x: np.ndarray) -> np.ndarray:
        """Undisturbed Couette velocity shear_rate (y - Ly/2) e_x at points x (N,3); shape (N,3)."""
        return _shear_velocity(x, self.shear_rate, self.size[1])

    def wall_velocity(self) -> tuple[float, float]:
        """x-velocities of the lower (y=0) and upper (y=Ly) walls: -/+ shear_rate Ly / 2."""
        half = 0.5 * self.shear_rate * self.size[1]
        return -half, half

    def volume(self) -> float:
        """Lx Ly Lz."""
        return float(np.prod(self.size))


Domain = PeriodicBox | CouetteSlab


def make_domain(kind: str, size: Sequence[float], shear_rate: float = 0.0) -> Domain:
    """The domain named by a scene's ``kind`` ("periodic" or "couette")."""
    if kind == PeriodicBox.kind:
        return PeriodicBox(size=np.asarray(size, dtype=float), shear_rate=shear_rate)
    if kind == CouetteSlab.kind:
        return CouetteSlab(size=np.asarray(size, dtype=float), shear_rate=shear_rate)
    raise ValueError(f"unknown domain kind {kind!r}: expected 'periodic' or 'couette'")


def _wrap_plain(x: np.ndarray, length: float) -> np.ndarray:
    w = np.mod(x, length)
    return np.where(w >= length, w - length, w)


def _shear_velocity(x: np.ndarray, shear_rate: float, ly: float) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    u = np.zeros(x.shape)
    u[..., 0] = shear_rate * (x[..., 1] - 0.5 * ly)
    return u


# ----------------------------------------------------------------------------------------
# Particle state
# ----------------------------------------------------------------------------------------
@dataclass
class Particles:
    """Spheres in a domain.

    positions:  (N,3) centres
    radii:      (N,) radii (a scalar is broadcast)
    species:    (N,) int, index into the species list (0 for monodisperse; None gives zeros)
    velocities: (N,3) translational velocities, or None
    """

    positions: np.ndarray
    radii: np.ndarray
    species: np.ndarray | None = None
    velocities: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.positions = np.array(self.positions, dtype=float).reshape(-1, 3)
        n = self.positions.shape[0]
        self.radii = np.broadcast_to(np.asarray(self.radii, dtype=float), (n,)).copy()
        if self.species is None:
            self.species = np.zeros(n, dtype=np.int64)
        self.species = np.broadcast_to(np.asarray(self.species, dtype=np.int64), (n,)).copy()
        if self.velocities is not None:
            self.velocities = np.array(self.velocities, dtype=float).reshape(n, 3)

    @property
    def n(self) -> int:
        """Number of particles."""
        return int(self.positions.shape[0])

    def volume_fraction(self, domain: Domain) -> float:
        """Solid volume fraction sum_n (4/3) pi a_n^3 / V."""
        return float(np.sum(4.0 / 3.0 * np.pi * self.radii**3) / domain.volume())


# ----------------------------------------------------------------------------------------
# Numba kernels: minimum image, cell lists, pair search, placement
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _min_image(dx, dy, dz, lx, ly, lz, offset, periodic_y):
    """Minimum image of (dx, dy, dz); the same arithmetic as the domains' displacement()."""
    if periodic_y:
        n = math.floor(dy / ly + 0.5)
        dy -= n * ly
        dx -= n * offset
    dx -= lx * math.floor(dx / lx + 0.5)
    dz -= lz * math.floor(dz / lz + 0.5)
    return dx, dy, dz


@numba.njit(cache=True)
def _wrap_point(pos, p, lx, ly, lz, offset, periodic_y):
    """Wrap particle p of pos (N,3) into the primary cell in place (Lees-Edwards in y)."""
    if periodic_y:
        n = math.floor(pos[p, 1] / ly)
        if n != 0.0:
            pos[p, 1] -= n * ly
            pos[p, 0] -= n * offset
        if pos[p, 1] >= ly:
            pos[p, 1] -= ly
            pos[p, 0] -= offset
    pos[p, 0] -= lx * math.floor(pos[p, 0] / lx)
    if pos[p, 0] >= lx:
        pos[p, 0] -= lx
    pos[p, 2] -= lz * math.floor(pos[p, 2] / lz)
    if pos[p, 2] >= lz:
        pos[p, 2] -= lz


@numba.njit(cache=True)
def _cell_of(x, h, n):
    c = int(math.floor(x / h))
    if c < 0:
        # clamping keeps index differences <= true differences, so no neighbour is lost
        return 0
    if c >= n:
        return n - 1
    return c


@numba.njit(cache=True)
def _cell_index(x, y, z, hx, hy, hz, nx, ny, nz):
    """Flat index of the cell holding (x, y, z), cells numbered (cx * ny + cy) * nz + cz."""
    return (_cell_of(x, hx, nx) * ny + _cell_of(y, hy, ny)) * nz + _cell_of(z, hz, nz)


@numba.njit(cache=True)
def _bin_particles(wpos, hx, hy, hz, nx, ny, nz):
    """Counting sort of particles into cells: (cell (N,), start (ncell+1,), members (N,))."""
    npart = wpos.shape[0]
    ncell = nx * ny * nz
    cell = np.empty(npart, dtype=np.int64)
    count = np.zeros(ncell + 1, dtype=np.int64)
    for p in range(npart):
        c = _cell_index(wpos[p, 0], wpos[p, 1], wpos[p, 2], hx, hy, hz, nx, ny, nz)
        cell[p] = c
        count[c + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    members = np.empty(npart, dtype=np.int64)
    for p in range(npart):
        members[fill[cell[p]]] = p
        fill[cell[p]] += 1
    return cell, start, members


@numba.njit(cache=True)
def _sort_unique(buf, m):
    """Sort buf[:m] in place (insertion sort: m <= 36) and drop repeats; returns the new length."""
    for a in range(1, m):
        v = buf[a]
        b = a
        while b > 0 and buf[b - 1] > v:
            buf[b] = buf[b - 1]
            b -= 1
        buf[b] = v
    k = 0
    for a in range(m):
        if k == 0 or buf[a] != buf[k - 1]:
            buf[k] = buf[a]
            k += 1
    return k


@numba.njit(cache=True)
def _cell_neighbours(cx, cy, cz, nx, ny, nz, hx, offset, periodic_y, distinct, buf):
    """Cells that may hold a partner (within one cell size) of a point in cell (cx, cy, cz).

    Writes their indices to buf (>= 36 long), each once, and returns how many.  Rows across
    the sheared y boundary are searched at x shifted by -/+ offset / hx cells (partners above
    sit at x_j + offset in the image, below at x_j - offset).  ``distinct`` says the axes
    have enough cells for the candidates never to repeat, which skips the deduplication.
    """
    m = 0
    for dcy in range(-1, 2):
        ry = cy + dcy
        shift = 0.0
        if ry < 0:
            if not periodic_y:
                continue
            ry += ny
            shift = offset / hx
        elif ry >= ny:
            if not periodic_y:
                continue
            ry -= ny
            shift = -offset / hx
        if shift == 0.0:
            lo = cx - 1
            hi = cx + 1
        else:
            # partner x in [cx + s - r, cx + 1 + s + r] cells with r = cutoff / hx < 1
            lo = int(math.floor(cx + shift)) - 1
            hi = int(math.floor(cx + 1 + shift)) + 1
        if hi - lo + 1 >= nx:
            lo, hi = 0, nx - 1
        for c in range(lo, hi + 1):
            rx = c % nx
            for dcz in range(-1, 2):
                rz = cz + dcz
                if rz < 0:
                    rz += nz
                elif rz >= nz:
                    rz -= nz
                buf[m] = (rx * ny + ry) * nz + rz
                m += 1
    if not distinct:
        m = _sort_unique(buf, m)
    return m


@numba.njit(cache=True)
def _distinct_neighbours(nx, ny, nz, periodic_y):
    """Whether the 27 (36 across the shear) candidate cells of every cell are all different.

    Three cells suffice in x too: a shifted row spans four candidates, which with nx <= 4
    become the whole row, each cell once.
    """
    return nx >= 3 and nz >= 3 and (ny >= 3 or not periodic_y)


@numba.njit(cache=True)
def _neighbour_cells(nx, ny, nz, hx, offset, periodic_y):
    """``_cell_neighbours`` of every cell as CSR arrays (start (ncell+1,), cells)."""
    ncell = nx * ny * nz
    buf = np.empty(64, dtype=np.int64)
    start = np.zeros(ncell + 1, dtype=np.int64)
    cells = np.empty(ncell * 36, dtype=np.int64)  # at most 3 rows x 4 x-cells x 3 z-cells
    distinct = _distinct_neighbours(nx, ny, nz, periodic_y)
    pos = 0
    for cx in range(nx):
        for cy in range(ny):
            for cz in range(nz):
                m = _cell_neighbours(cx, cy, cz, nx, ny, nz, hx, offset, periodic_y, distinct, buf)
                cells[pos : pos + m] = buf[:m]
                pos += m
                start[(cx * ny + cy) * nz + cz + 1] = pos
    return start, cells[:pos]


@numba.njit(cache=True)
def _pairs_kernel(pos, wpos, cutoff, lx, ly, lz, offset, periodic_y, nx, ny, nz):
    """All pairs i<j with |d| < cutoff, sorted by (i, j): (i (P,), j (P,), d (P,3)).

    pos gives the displacements, wpos (its wrapped copy) only the cell of each particle.
    Cells are visited in order, reading positions from a copy laid out in cell order (for
    cache locality whatever the particle numbering); a counting sort on i and an insertion
    sort of each i's few partners then give the (i, j) order, keeping the cost linear.
    """
    npart = pos.shape[0]
    hx, hy, hz = lx / nx, ly / ny, lz / nz
    _, start, members = _bin_particles(wpos, hx, hy, hz, nx, ny, nz)
    spos = np.empty((npart, 3))
    for idx in range(npart):
        spos[idx, 0] = pos[members[idx], 0]
        spos[idx, 1] = pos[members[idx], 1]
        spos[idx, 2] = pos[members[idx], 2]
    distinct = _distinct_neighbours(nx, ny, nz, periodic_y)
    buf = np.empty(64, dtype=np.int64)
    cut2 = cutoff * cutoff
    cap = max(64, 4 * npart)
    found_i = np.empty(cap, dtype=np.int64)
    found_j = np.empty(cap, dtype=np.int64)
    found_d = np.empty((cap, 3))
    count = 0
    for cx in range(nx):
        for cy in range(ny):
            for cz in range(nz):
                c = (cx * ny + cy) * nz + cz
                if start[c] == start[c + 1]:
                    continue
                m = _cell_neighbours(cx, cy, cz, nx, ny, nz, hx, offset, periodic_y, distinct, buf)
                for a in range(start[c], start[c + 1]):
                    i = members[a]
                    xi, yi, zi = spos[a, 0], spos[a, 1], spos[a, 2]
                    for k in range(m):
                        cc = buf[k]
                        for b in range(start[cc], start[cc + 1]):
                            j = members[b]
                            if j <= i:
                                continue
                            dx, dy, dz = _min_image(
                                xi - spos[b, 0], yi - spos[b, 1], zi - spos[b, 2], lx, ly, lz, offset, periodic_y
                            )
                            if dx * dx + dy * dy + dz * dz < cut2:
                                if count == cap:
                                    cap *= 2
                                    found_i = _grow_int(found_i, cap)
                                    found_j = _grow_int(found_j, cap)
                                    found_d = _grow_vec(found_d, cap)
                                found_i[count] = i
                                found_j[count] = j
                                found_d[count, 0] = dx
                                found_d[count, 1] = dy
                                found_d[count, 2] = dz
                                count += 1
    return _sort_pairs(found_i[:count], found_j[:count], found_d[:count], npart)


@numba.njit(cache=True)
def _sort_pairs(pi, pj, pd, npart):
    """Pairs reordered by (i, j): counting sort on i, then insertion sort on j within each i."""
    first = np.zeros(npart + 1, dtype=np.int64)
    for k in range(pi.size):
        first[pi[k] + 1] += 1
    first = np.cumsum(first)
    fill = first[:-1].copy()
    out_i = np.empty(pi.size, dtype=np.int64)
    out_j = np.empty(pi.size, dtype=np.int64)
    out_d = np.empty((pi.size, 3))
    for k in range(pi.size):
        q = fill[pi[k]]
        fill[pi[k]] += 1
        out_i[q] = pi[k]
        out_j[q] = pj[k]
        out_d[q, 0] = pd[k, 0]
        out_d[q, 1] = pd[k, 1]
        out_d[q, 2] = pd[k, 2]
    for i in range(npart):
        for a in range(first[i] + 1, first[i + 1]):
            j = out_j[a]
            d0, d1, d2 = out_d[a, 0], out_d[a, 1], out_d[a, 2]
            b = a
            while b > first[i] and out_j[b - 1] > j:
                out_j[b] = out_j[b - 1]
                out_d[b, 0] = out_d[b - 1, 0]
                out_d[b, 1] = out_d[b - 1, 1]
                out_d[b, 2] = out_d[b - 1, 2]
                b -= 1
            out_j[b] = j
            out_d[b, 0], out_d[b, 1], out_d[b, 2] = d0, d1, d2
    return out_i, out_j, out_d


@numba.njit(cache=True)
def _grow_int(a, cap):
    b = np.empty(cap, dtype=a.dtype)
    b[: a.size] = a
    return b


@numba.njit(cache=True)
def _grow_vec(a, cap):
    b = np.empty((cap, 3))
    b[: a.shape[0]] = a
    return b


# ----------------------------------------------------------------------------------------
# Pair search: public API
# ----------------------------------------------------------------------------------------
def _domain_params(domain: Domain) -> tuple[float, float, float, float, bool]:
    lx, ly, lz = (float(s) for s in domain.size)
    return lx, ly, lz, float(domain.offset), not domain.walls


def _check_positions(positions: np.ndarray) -> np.ndarray:
    pos = np.ascontiguousarray(positions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {pos.shape}")
    return pos


def _check_cutoff(domain: Domain, cutoff: float) -> None:
    if not (np.isfinite(cutoff) and cutoff > 0.0):
        raise ValueError(f"cutoff must be a positive number, got {cutoff!r}")
    axes = (0, 1, 2) if not domain.walls else (0, 2)
    for ax in axes:
        if cutoff >= 0.5 * domain.size[ax]:
            raise ValueError(
                f"cutoff {cutoff:g} must be < half the box size along {'xyz'[ax]} "
                f"({0.5 * domain.size[ax]:g}): otherwise a pair can interact through several images"
            )


def _cell_counts(domain: Domain, cutoff: float, npart: int) -> tuple[int, int, int]:
    """Cells per axis, each at least the cutoff (with a relative margin against rounding)."""
    cell_min = cutoff * (1.0 + 1e-9)
    counts = [max(1, int(np.floor(length / cell_min))) for length in domain.size]
    limit = max(27, _MAX_CELLS_PER_PARTICLE * npart)
    while counts[0] * counts[1] * counts[2] > limit:
        # coarser cells are still exact, and bound memory for tiny cutoffs
        ax = int(np.argmax(counts))
        counts[ax] = max(1, counts[ax] // 2)
    return counts[0], counts[1], counts[2]


def _empty_pairs() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 3))


def neighbour_pairs(
    domain: Domain, positions: np.ndarray, cutoff: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pairs i<j with |d| < cutoff, d = domain.displacement(x_i, x_j), by a cell list.

    positions: (N,3), anywhere (they are wrapped for binning only).
    Returns i (P,) int64, j (P,) int64, d (P,3), sorted lexicographically by (i, j).
    Raises ValueError unless cutoff < half the box size in every periodic direction.
    """
    pos = _check_positions(positions)
    cutoff = float(cutoff)
    _check_cutoff(domain, cutoff)
    if pos.shape[0] < 2:
        return _empty_pairs()
    wpos, _ = domain.wrap(pos)
    nx, ny, nz = _cell_counts(domain, cutoff, pos.shape[0])
    lx, ly, lz, offset, periodic_y = _domain_params(domain)
    return _pairs_kernel(pos, np.ascontiguousarray(wpos), cutoff, lx, ly, lz, offset, periodic_y, nx, ny, nz)


def brute_force_pairs(
    domain: Domain, positions: np.ndarray, cutoff: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs of ``neighbour_pairs`` by checking all N(N-1)/2 pairs (O(N^2), for tests).

    Only the minimum image of each pair is considered; no restriction on the cutoff.
    """
    pos = _check_positions(positions)
    npart = pos.shape[0]
    cut2 = float(cutoff) ** 2
    out_i, out_j, out_d = [], [], []
    for i in range(npart - 1):
        d = domain.displacement(pos[i], pos[i + 1 :])
        r2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
        hit = np.nonzero(r2 < cut2)[0]
        out_i.append(np.full(hit.size, i, dtype=np.int64))
        out_j.append((hit + i + 1).astype(np.int64))
        out_d.append(d[hit])
    if not out_i:
        return _empty_pairs()
    return np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_d).reshape(-1, 3)


def pair_cutoff_pairs(
    domain: Domain, positions: np.ndarray, radii: np.ndarray, factor: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs i<j with |d| < factor (a_i + a_j) / 2, e.g. factor = 2.2 for a range of 2.2 radii.

    Bidisperse-safe: the cell list uses the largest cutoff factor * max(a), then filters.
    Returns i (P,), j (P,), d (P,3) sorted by (i, j).
    """
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (np.shape(positions)[0],))
    if radii.size < 2:
        return _empty_pairs()
    i, j, d = neighbour_pairs(domain, positions, float(factor) * float(radii.max()))
    r2 = np.einsum("pk,pk->p", d, d)
    keep = r2 < (0.5 * factor * (radii[i] + radii[j])) ** 2
    return i[keep], j[keep], d[keep]


def overlaps(
    domain: Domain, positions: np.ndarray, radii: np.ndarray, tol: float = 0.0
) -> list[tuple[int, int, float]]:
    """Pairs whose gap |d| - a_i - a_j is below -tol, as (i, j, gap) sorted by (i, j).

    Uses the minimum image of each pair (the image with the smallest gap); when the box is too
    small for the cell list (2 max(a) - tol >= half a periodic side) all pairs are checked.
    """
    pos = _check_positions(positions)
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (pos.shape[0],))
    if pos.shape[0] < 2:
        return []
    cutoff = 2.0 * float(radii.max()) - float(tol)
    if cutoff <= 0.0:
        return []
    try:
        i, j, d = neighbour_pairs(domain, pos, cutoff)
    except ValueError:
        logger.debug("overlaps: box small compared with the spheres, checking all pairs")
        i, j, d = brute_force_pairs(domain, pos, cutoff)
    gap = np.sqrt(np.einsum("pk,pk->p", d, d)) - radii[i] - radii[j]
    bad = np.nonzero(gap < -tol)[0]
    return [(int(i[p]), int(j[p]), float(gap[p])) for p in bad]


def wall_violations(domain: Domain, positions: np.ndarray, radii: np.ndarray) -> list[tuple[int, float]]:
    """Particles crossing a wall (y - a < 0 or y + a > Ly), as (index, penetration > 0).

    Empty for a domain without walls.
    """
    if not domain.walls:
        return []
    pos = _check_positions(positions)
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (pos.shape[0],))
    y = pos[:, 1]
    pen = np.maximum(radii - y, y + radii - domain.size[1])
    return [(int(p), float(pen[p])) for p in np.nonzero(pen > 0.0)[0]]


# Random placement is its own module; these names stay importable from here.
_PLACEMENT_NAMES = ("PHI_MAX_RANDOM", "PlacementError", "random_positions", "species_radii")


def __getattr__(name: str):
    if name in _PLACEMENT_NAMES:
        from . import placement

        return getattr(placement, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

