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
``neighbour_pairs`` bins particles into cells no smaller than the cutoff and, for every cell,
precomputes the set of cells that can hold a partner.  Across the sheared y boundary the
partner row is shifted by offset / hx cells, so up to four x cells are searched there.  The set
is deduplicated, so boxes with fewer than three cells along an axis neither miss nor double a
pair; the displacement itself is always the minimum image, computed with the same arithmetic
as ``PeriodicBox.displacement``.  Cost is linear in N (see ``benchmarks/bench_neighbours.py``).

Random placement
----------------
``random_positions`` places spheres by random sequential addition (RSA) at reduced radii (RSA
jams near phi = 0.38), then grows the radii in small steps, each followed by Gauss-Seidel
projection sweeps that push overlapping pairs apart along their line of centres (a soft
repulsion relaxed to its minimum) over a Verlet list built with the cell list.  It stops when
no pair overlaps at slightly inflated radii, so the final gaps are strictly >= min_gap.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import ClassVar, Sequence

import numba
import numpy as np

logger = logging.getLogger(__name__)

#: Highest total volume fraction (radii inflated by min_gap / 2) that ``random_positions``
#: attempts.  Random close packing of equal spheres is about 0.64; the growth algorithm here
#: is only promised well below it, so requests above this limit are refused at once.
PHI_MAX_RANDOM = 0.60

#: Volume fraction at which the RSA stage places the (reduced) spheres before growth.  RSA
#: jams near 0.38 and slows down long before; at 0.25 it needs only a few tries per sphere.
_RSA_PHI = 0.25

#: Cell lists are made no finer than this many cells per particle, which bounds memory when
#: the cutoff is tiny compared with the box; larger cells stay exact (only slower).
_MAX_CELLS_PER_PARTICLE = 4


class PlacementError(ValueError):
    """A requested random placement cannot be made (too dense, box too small, walls too close)."""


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
def _bin_particles(wpos, hx, hy, hz, nx, ny, nz):
    """Counting sort of particles into cells: (cell (N,), start (ncell+1,), members (N,))."""
    npart = wpos.shape[0]
    ncell = nx * ny * nz
    cell = np.empty(npart, dtype=np.int64)
    count = np.zeros(ncell + 1, dtype=np.int64)
    for p in range(npart):
        cx = _cell_of(wpos[p, 0], hx, nx)
        cy = _cell_of(wpos[p, 1], hy, ny)
        cz = _cell_of(wpos[p, 2], hz, nz)
        c = (cx * ny + cy) * nz + cz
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
def _neighbour_cells(nx, ny, nz, hx, offset, periodic_y):
    """For every cell, the distinct cells that may hold a partner within one cell size.

    Rows across the sheared y boundary are searched at x shifted by -/+ offset / hx cells
    (partners above sit at x_j + offset in the image, below at x_j - offset).  Returns CSR
    arrays (start (ncell+1,), cells).
    """
    ncell = nx * ny * nz
    buf = np.empty(64, dtype=np.int64)
    start = np.zeros(ncell + 1, dtype=np.int64)
    cells = np.empty(ncell * 36, dtype=np.int64)  # at most 3 rows x 4 x-cells x 3 z-cells
    pos = 0
    xs = np.empty(8, dtype=np.int64)
    # with enough cells along every axis the 27 (or 36 across the shear) cells never repeat
    distinct = nx >= 4 and nz >= 3 and (ny >= 3 or not periodic_y)
    for cx in range(nx):
        for cy in range(ny):
            for cz in range(nz):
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
                        # partner x in [cx + s - r, cx + 1 + s + r] cells with r = cutoff/hx < 1
                        lo = int(math.floor(cx + shift)) - 1
                        hi = int(math.floor(cx + 1 + shift)) + 1
                    nxs = 0
                    if hi - lo + 1 >= nx:
                        for c in range(nx):
                            xs[nxs] = c
                            nxs += 1
                    else:
                        for c in range(lo, hi + 1):
                            xs[nxs] = c % nx
                            nxs += 1
                    for a in range(nxs):
                        for dcz in range(-1, 2):
                            rz = (cz + dcz) % nz
                            buf[m] = (xs[a] * ny + ry) * nz + rz
                            m += 1
                if not distinct:
                    m = _sort_unique(buf, m)
                for k in range(m):
                    cells[pos] = buf[k]
                    pos += 1
                start[(cx * ny + cy) * nz + cz + 1] = pos
    return start, cells[:pos]


@numba.njit(cache=True)
def _pairs_kernel(pos, wpos, cutoff, lx, ly, lz, offset, periodic_y, nx, ny, nz):
    """All pairs i<j with |d| < cutoff, sorted by (i, j): (i (P,), j (P,), d (P,3)).

    pos gives the displacements, wpos (its wrapped copy) only the cell of each particle.
    """
    npart = pos.shape[0]
    hx, hy, hz = lx / nx, ly / ny, lz / nz
    cell, start, members = _bin_particles(wpos, hx, hy, hz, nx, ny, nz)
    nb_start, nb_cells = _neighbour_cells(nx, ny, nz, hx, offset, periodic_y)
    cut2 = cutoff * cutoff
    cap = max(64, 8 * npart)
    out_i = np.empty(cap, dtype=np.int64)
    out_j = np.empty(cap, dtype=np.int64)
    out_d = np.empty((cap, 3))
    count = 0
    buf_j = np.empty(npart, dtype=np.int64)
    buf_d = np.empty((npart, 3))
    # partners are read in cell order, from a copy laid out in that order (cache locality)
    spos = np.empty((npart, 3))
    for idx in range(npart):
        spos[idx, 0] = pos[members[idx], 0]
        spos[idx, 1] = pos[members[idx], 1]
        spos[idx, 2] = pos[members[idx], 2]
    for i in range(npart):
        c = cell[i]
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        m = 0
        for k in range(nb_start[c], nb_start[c + 1]):
            cc = nb_cells[k]
            for idx in range(start[cc], start[cc + 1]):
                j = members[idx]
                if j <= i:
                    continue
                dx, dy, dz = _min_image(
                    xi - spos[idx, 0], yi - spos[idx, 1], zi - spos[idx, 2], lx, ly, lz, offset, periodic_y
                )
                if dx * dx + dy * dy + dz * dz < cut2:
                    # insertion keeps this i's partners sorted by j (a few dozen at most)
                    q = m
                    while q > 0 and buf_j[q - 1] > j:
                        buf_j[q] = buf_j[q - 1]
                        buf_d[q, 0] = buf_d[q - 1, 0]
                        buf_d[q, 1] = buf_d[q - 1, 1]
                        buf_d[q, 2] = buf_d[q - 1, 2]
                        q -= 1
                    buf_j[q] = j
                    buf_d[q, 0] = dx
                    buf_d[q, 1] = dy
                    buf_d[q, 2] = dz
                    m += 1
        if count + m > cap:
            cap = max(2 * cap, count + m)
            out_i = _grow_int(out_i, cap)
            out_j = _grow_int(out_j, cap)
            out_d = _grow_vec(out_d, cap)
        for q in range(m):
            out_i[count] = i
            out_j[count] = buf_j[q]
            out_d[count, 0] = buf_d[q, 0]
            out_d[count, 1] = buf_d[q, 1]
            out_d[count, 2] = buf_d[q, 2]
            count += 1
    return out_i[:count].copy(), out_j[:count].copy(), out_d[:count].copy()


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


# ----------------------------------------------------------------------------------------
# Species and random placement
# ----------------------------------------------------------------------------------------
def species_radii(
    domain: Domain, species: Sequence[tuple[float, float]] | Sequence[dict]
) -> tuple[np.ndarray, np.ndarray]:
    """Radii (N,) and species index (N,) of a polydisperse suspension, species in blocks.

    species: [(radius, volume_fraction), ...] or [{"radius": a, "volume_fraction": phi}, ...];
    a dict may give "count" instead of "volume_fraction".
    Counts n_s = round(phi_s V / ((4/3) pi a_s^3)).
    """
    radii_list, index_list = [], []
    for s, spec in enumerate(species):
        if isinstance(spec, dict):
            a = float(spec["radius"])
            if "count" in spec:
                count = int(spec["count"])
            else:
                count = _count_from_fraction(domain, a, float(spec["volume_fraction"]))
        else:
            a, phi = (float(v) for v in spec)
            count = _count_from_fraction(domain, a, phi)
        if not a > 0.0:
            raise ValueError(f"species {s}: radius must be positive, got {a}")
        if count < 0:
            raise ValueError(f"species {s}: negative particle count {count}")
        if count == 0:
            logger.warning("species %d (radius %g) rounds to no particles in this box", s, a)
        radii_list.append(np.full(count, a))
        index_list.append(np.full(count, s, dtype=np.int64))
    if not radii_list:
        return np.zeros(0), np.zeros(0, dtype=np.int64)
    return np.concatenate(radii_list), np.concatenate(index_list)


def _count_from_fraction(domain: Domain, radius: float, phi: float) -> int:
    if not phi >= 0.0:
        raise ValueError(f"volume fraction must be >= 0, got {phi}")
    return int(round(phi * domain.volume() / (4.0 / 3.0 * np.pi * radius**3)))


@numba.njit(cache=True)
def _rsa_kernel(placed, n_placed, r, ylo, yhi, uniforms, lx, ly, lz, offset, periodic_y, nx, ny, nz):
    """Random sequential addition of spheres n_placed, n_placed+1, ... of contact radii r.

    Candidates come from uniforms (K,3) in [0,1), in order.  Returns (spheres placed, uniforms used).
    """
    npart = placed.shape[0]
    hx, hy, hz = lx / nx, ly / ny, lz / nz
    ncell = nx * ny * nz
    head = -np.ones(ncell, dtype=np.int64)
    nxt = -np.ones(npart, dtype=np.int64)
    for p in range(n_placed):
        c = (_cell_of(placed[p, 0], hx, nx) * ny + _cell_of(placed[p, 1], hy, ny)) * nz + _cell_of(placed[p, 2], hz, nz)
        nxt[p] = head[c]
        head[c] = p
    nb_start, nb_cells = _neighbour_cells(nx, ny, nz, hx, offset, periodic_y)
    used = 0
    while n_placed < npart and used < uniforms.shape[0]:
        p = n_placed
        x = uniforms[used, 0] * lx
        y = ylo[p] + uniforms[used, 1] * (yhi[p] - ylo[p])
        z = uniforms[used, 2] * lz
        used += 1
        c = (_cell_of(x, hx, nx) * ny + _cell_of(y, hy, ny)) * nz + _cell_of(z, hz, nz)
        ok = True
        for k in range(nb_start[c], nb_start[c + 1]):
            q = head[nb_cells[k]]
            while q >= 0:
                dx, dy, dz = _min_image(x - placed[q, 0], y - placed[q, 1], z - placed[q, 2],
                                        lx, ly, lz, offset, periodic_y)
                s = r[p] + r[q]
                if dx * dx + dy * dy + dz * dz < s * s:
                    ok = False
                    break
                q = nxt[q]
            if not ok:
                break
        if ok:
            placed[p, 0] = x
            placed[p, 1] = y
            placed[p, 2] = z
            nxt[p] = head[c]
            head[c] = p
            n_placed += 1
    return n_placed, used


@numba.njit(cache=True)
def _max_overlap(pos, r, pi, pj, lx, ly, lz, offset, periodic_y):
    worst = -np.inf
    for k in range(pi.size):
        i, j = pi[k], pj[k]
        dx, dy, dz = _min_image(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], pos[i, 2] - pos[j, 2],
                                lx, ly, lz, offset, periodic_y)
        ov = r[i] + r[j] - math.sqrt(dx * dx + dy * dy + dz * dz)
        if ov > worst:
            worst = ov
    return worst


@numba.njit(cache=True)
def _push(pos, p, step, dx, dy, dz, ylo, yhi, lx, ly, lz, offset, periodic_y):
    """Move centre p by step * (dx, dy, dz), clamp y to [ylo_p, yhi_p] and wrap it."""
    pos[p, 0] += step * dx
    pos[p, 1] = min(max(pos[p, 1] + step * dy, ylo[p]), yhi[p])
    pos[p, 2] += step * dz
    _wrap_point(pos, p, lx, ly, lz, offset, periodic_y)


@numba.njit(cache=True)
def _relax_kernel(pos, r, ylo, yhi, tol, max_sweeps, skin, lx, ly, lz, offset, periodic_y, nx, ny, nz):
    """Gauss-Seidel projection: push overlapping pairs apart until every overlap is <= tol.

    Each overlap r_i + r_j - |d| is removed along d, shared in inverse proportion to the
    sphere volumes; centres are then clamped to [ylo, yhi] (walls) and wrapped.  Partners come
    from a Verlet list with the given skin, rebuilt when a sphere may have moved skin/2.
    Returns (sweeps done, final largest overlap).
    """
    npart = pos.shape[0]
    cutoff = 2.0 * r.max() + skin
    moved = np.zeros(npart)
    pi, pj, _ = _pairs_kernel(pos, pos, cutoff, lx, ly, lz, offset, periodic_y, nx, ny, nz)
    vol = r * r * r
    for sweep in range(max_sweeps):
        worst = 0.0
        for k in range(pi.size):
            i, j = pi[k], pj[k]
            dx, dy, dz = _min_image(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], pos[i, 2] - pos[j, 2],
                                    lx, ly, lz, offset, periodic_y)
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            ov = r[i] + r[j] - dist
            if ov <= 0.0:
                continue
            if ov > worst:
                worst = ov
            if dist == 0.0:
                # coincident centres: any direction separates them
                dx, dist = 1.0, 1.0
            wi = vol[j] / (vol[i] + vol[j])
            _push(pos, i, wi * ov / dist, dx, dy, dz, ylo, yhi, lx, ly, lz, offset, periodic_y)
            _push(pos, j, -(1.0 - wi) * ov / dist, dx, dy, dz, ylo, yhi, lx, ly, lz, offset, periodic_y)
            moved[i] += wi * ov
            moved[j] += (1.0 - wi) * ov
        if worst <= tol:
            final = _max_overlap(pos, r, pi, pj, lx, ly, lz, offset, periodic_y)
            if final <= tol:
                return sweep + 1, final
        if 2.0 * moved.max() > skin:
            pi, pj, _ = _pairs_kernel(pos, pos, cutoff, lx, ly, lz, offset, periodic_y, nx, ny, nz)
            moved[:] = 0.0
    pi, pj, _ = _pairs_kernel(pos, pos, cutoff, lx, ly, lz, offset, periodic_y, nx, ny, nz)
    return max_sweeps, _max_overlap(pos, r, pi, pj, lx, ly, lz, offset, periodic_y)



@numba.njit(cache=True)
def _hard_sphere_mc(pos, r, ylo, yhi, picks, steps, cap, lx, ly, lz, offset, periodic_y, nx, ny, nz):
    """Hard-sphere Monte Carlo: move sphere picks[k] by steps[k] (3,) unless it would overlap.

    A move is accepted when every gap at contact radii r stays positive and y stays in
    [ylo, yhi].  Partners come from a cell list (cells >= 2 max r) updated move by move,
    with at most cap spheres per cell.  Returns the number of accepted moves.
    """
    npart = pos.shape[0]
    hx, hy, hz = lx / nx, ly / ny, lz / nz
    ncell = nx * ny * nz
    nb_start, nb_cells = _neighbour_cells(nx, ny, nz, hx, offset, periodic_y)
    count = np.zeros(ncell, dtype=np.int64)
    slots = np.empty((ncell, cap), dtype=np.int64)
    cell = np.empty(npart, dtype=np.int64)
    slot = np.empty(npart, dtype=np.int64)
    for p in range(npart):
        c = (_cell_of(pos[p, 0], hx, nx) * ny + _cell_of(pos[p, 1], hy, ny)) * nz + _cell_of(pos[p, 2], hz, nz)
        cell[p], slot[p] = c, count[c]
        slots[c, count[c]] = p
        count[c] += 1
    trial = np.empty((1, 3))
    accepted = 0
    for k in range(picks.size):
        p = picks[k]
        trial[0, 0] = pos[p, 0] + steps[k, 0]
        trial[0, 1] = pos[p, 1] + steps[k, 1]
        trial[0, 2] = pos[p, 2] + steps[k, 2]
        if trial[0, 1] < ylo[p] or trial[0, 1] > yhi[p]:
            continue
        _wrap_point(trial, 0, lx, ly, lz, offset, periodic_y)
        x, y, z = trial[0, 0], trial[0, 1], trial[0, 2]
        c_new = (_cell_of(x, hx, nx) * ny + _cell_of(y, hy, ny)) * nz + _cell_of(z, hz, nz)
        ok = True
        for kk in range(nb_start[c_new], nb_start[c_new + 1]):
            cc = nb_cells[kk]
            for q in range(count[cc]):
                o = slots[cc, q]
                if o == p:
                    continue
                dx, dy, dz = _min_image(x - pos[o, 0], y - pos[o, 1], z - pos[o, 2], lx, ly, lz, offset, periodic_y)
                s = r[p] + r[o]
                if dx * dx + dy * dy + dz * dz <= s * s:
                    ok = False
                    break
            if not ok:
                break
        if not ok or (c_new != cell[p] and count[c_new] >= cap):
            continue
        pos[p, 0], pos[p, 1], pos[p, 2] = x, y, z
        accepted += 1
        c_old = cell[p]
        if c_new != c_old:
            # swap-remove from the old cell, append to the new one
            last = slots[c_old, count[c_old] - 1]
            slots[c_old, slot[p]] = last
            slot[last] = slot[p]
            count[c_old] -= 1
            cell[p], slot[p] = c_new, count[c_new]
            slots[c_new, count[c_new]] = p
            count[c_new] += 1
    return accepted


#: Relative inflation of the contact radii while relaxing, so that the final gaps are
#: strictly above min_gap (by about this fraction of a radius) despite rounding.
_RELAX_MARGIN = 1e-4
#: Radius growth per stage (phi grows by about 3 % per stage).
_GROWTH = 1.01
#: Loose overlap tolerance (fraction of the smallest radius) for the intermediate stages.
_STAGE_TOL = 1e-2
_STAGE_SWEEPS = 200
_FINAL_SWEEPS = 20000
_RSA_TRIES_PER_SPHERE = 2000
_RSA_RETRIES = 6
#: Hard-sphere Monte Carlo step, as a fraction of the smallest contact radius.
_MC_STEP = 0.1


def random_positions(
    domain: Domain,
    radii: np.ndarray,
    seed: int,
    min_gap: float = 0.0,
    wall_gap: float = 0.0,
    mc_sweeps: int = 100,
) -> np.ndarray:
    """Random non-overlapping centres (N,3) for spheres of the given radii (N,).

    Every pair gap |d| - a_i - a_j is >= min_gap; with walls every clearance y - a and
    Ly - y - a is >= wall_gap.  Deterministic for a given seed.  RSA at reduced radii
    (volume fraction 0.25), then growth to full size with overlap relaxation, then
    ``mc_sweeps`` sweeps of hard-sphere Monte Carlo (steps of 0.1 radius) that break up the
    near-contacts left by the relaxation (about one per sphere at phi = 0.4) towards an
    equilibrium hard-sphere structure.
    Raises PlacementError when the request is too dense (volume fraction of the spheres
    inflated by min_gap/2 above PHI_MAX_RANDOM), the box or slab is too small, or the
    relaxation does not converge.
    """
    radii = np.asarray(radii, dtype=float).reshape(-1)
    npart = radii.size
    if npart == 0:
        return np.zeros((0, 3))
    if not (np.all(np.isfinite(radii)) and np.all(radii > 0.0)):
        raise PlacementError("random placement: every radius must be a positive number")
    if not (min_gap >= 0.0 and wall_gap >= 0.0):
        raise PlacementError(f"random placement: min_gap ({min_gap}) and wall_gap ({wall_gap}) must be >= 0")
    r_eff = radii + 0.5 * float(min_gap)
    phi_eff = float(np.sum(4.0 / 3.0 * np.pi * r_eff**3) / domain.volume())
    if phi_eff > PHI_MAX_RANDOM:
        raise PlacementError(
            f"random placement: volume fraction {phi_eff:.3f} (radii + min_gap/2) exceeds {PHI_MAX_RANDOM}, "
            f"the densest random packing this placement supports (random close packing is about 0.64): "
            f"use fewer or smaller particles or a larger box"
        )
    ylo, yhi = _centre_bounds(domain, radii, float(wall_gap))
    lx, ly, lz, offset, periodic_y = _domain_params(domain)
    skin = _placement_skin(domain, r_eff, npart)

    order = np.argsort(-radii, kind="stable")  # RSA places the large spheres first
    r_sorted = np.ascontiguousarray(r_eff[order])
    ylo_s, yhi_s = np.ascontiguousarray(ylo[order]), np.ascontiguousarray(yhi[order])
    rng = np.random.default_rng(seed)
    lam = min(1.0, (_RSA_PHI / phi_eff) ** (1.0 / 3.0))
    placed, lam = _rsa_stage(domain, rng, r_sorted, ylo_s, yhi_s, lam)
    _growth_stage(domain, placed, r_sorted, ylo_s, yhi_s, lam, skin)
    _mc_stage(domain, rng, placed, r_sorted, ylo_s, yhi_s, int(mc_sweeps))

    pos = np.empty((npart, 3))
    pos[order] = placed
    bad = overlaps(domain, pos, r_eff)
    if bad or wall_violations(domain, pos, radii + float(wall_gap)):
        # the relaxation stops with a margin, so only a bug can get here: refuse, never return overlaps
        raise PlacementError(f"random placement: {len(bad)} pairs still overlap after relaxation")
    logger.info("placed %d spheres at volume fraction %.4f (seed %d)", npart, phi_eff, seed)
    return pos


def _centre_bounds(domain: Domain, radii: np.ndarray, wall_gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Allowed centre y range per sphere: the walls' clearance, or the whole cell if periodic."""
    ly = float(domain.size[1])
    if not domain.walls:
        return np.zeros(radii.size), np.full(radii.size, ly)
    # a relative pad so that y - a >= wall_gap survives rounding
    pad = 1e-12 * ly
    ylo = radii + wall_gap + pad
    yhi = ly - radii - wall_gap - pad
    if np.any(ylo > yhi):
        a = float(radii.max())
        raise PlacementError(
            f"random placement: a sphere of radius {a:g} with wall_gap {wall_gap:g} does not fit between "
            f"walls {ly:g} apart (needs Ly >= 2 (a + wall_gap) = {2 * (a + wall_gap):g})"
        )
    return ylo, yhi


def _placement_skin(domain: Domain, r_eff: np.ndarray, npart: int) -> float:
    """Verlet skin of the relaxation, limited so that the list cutoff stays below half the box."""
    contact = 2.0 * float(r_eff.max()) * (1.0 + _RELAX_MARGIN)
    skin = 0.3 * float(r_eff.max())
    if npart < 2:
        return skin
    axes = (0, 2) if domain.walls else (0, 1, 2)
    room = min(0.5 * float(domain.size[ax]) for ax in axes) - contact
    if room <= 0.0:
        raise PlacementError(
            f"random placement: the box is too small for spheres of contact diameter {contact:g} "
            f"(each periodic side must exceed twice that, {2 * contact:g}, so that a pair touches through one image)"
        )
    return min(skin, 0.9 * room)


def _rsa_stage(domain, rng, r_sorted, ylo, yhi, lam):
    """RSA of all spheres at radii lam * r_sorted, shrinking lam until it succeeds.

    Returns (centres (N,3) in placement order, the lam used).
    """
    npart = r_sorted.size
    lx, ly, lz, offset, periodic_y = _domain_params(domain)
    for _ in range(_RSA_RETRIES):
        r = lam * r_sorted
        nx, ny, nz = _cell_counts(domain, 2.0 * float(r.max()), npart)
        placed = np.zeros((npart, 3))
        n_placed, tries = 0, 0
        budget = _RSA_TRIES_PER_SPHERE * npart
        while n_placed < npart and tries < budget:
            chunk = rng.random((max(1024, 4 * (npart - n_placed)), 3))
            n_placed, used = _rsa_kernel(placed, n_placed, r, ylo, yhi, chunk, lx, ly, lz, offset, periodic_y, nx, ny, nz)
            tries += used
        if n_placed == npart:
            logger.debug("RSA placed %d spheres at radius factor %.4f in %d tries", npart, lam, tries)
            return placed, lam
        logger.debug("RSA jammed after %d of %d spheres at radius factor %.4f", n_placed, npart, lam)
        lam *= 0.85
    raise PlacementError(
        f"random placement: random sequential addition could not place {npart} spheres even at "
        f"{lam / 0.85:.3g} times their size: the walls or box leave too little room"
    )


def _growth_stage(domain, placed, r_sorted, ylo, yhi, lam, skin) -> None:
    """Grow radii from lam * r_sorted to full size, relaxing overlaps at each step (in place)."""
    npart = r_sorted.size
    lx, ly, lz, offset, periodic_y = _domain_params(domain)
    if domain.walls:
        relax_lo, relax_hi = ylo, yhi
    else:
        relax_lo, relax_hi = np.full(npart, -np.inf), np.full(npart, np.inf)
    nx, ny, nz = _cell_counts(domain, 2.0 * float(r_sorted.max()) * (1.0 + _RELAX_MARGIN) + skin, npart)
    rmin = float(r_sorted.min())
    stages, sweeps = 0, 0
    while True:
        lam = min(1.0, lam * _GROWTH)
        final = lam >= 1.0
        r = r_sorted * lam * (1.0 + _RELAX_MARGIN)
        tol = _RELAX_MARGIN * rmin if final else _STAGE_TOL * rmin * lam
        done, worst = _relax_kernel(
            placed, r, relax_lo, relax_hi, tol, _FINAL_SWEEPS if final else _STAGE_SWEEPS,
            skin, lx, ly, lz, offset, periodic_y, nx, ny, nz,
        )
        stages += 1
        sweeps += done
        if final:
            break
    logger.debug("growth: %d stages, %d relaxation sweeps, final largest overlap %.3g", stages, sweeps, worst)
    if worst > tol:
        phi = float(np.sum(4.0 / 3.0 * np.pi * r_sorted**3) / domain.volume())
        raise PlacementError(
            f"random placement: overlaps did not relax at volume fraction {phi:.3f} "
            f"(largest overlap {worst:.3g} after {done} sweeps): the packing jammed; use a lower volume fraction"
        )


def _mc_stage(domain, rng, placed, r_sorted, ylo, yhi, sweeps) -> None:
    """Hard-sphere Monte Carlo at contact radii slightly inflated (gaps stay > min_gap), in place."""
    npart = r_sorted.size
    if sweeps <= 0 or npart < 2:
        return
    lx, ly, lz, offset, periodic_y = _domain_params(domain)
    r = r_sorted * (1.0 + 0.5 * _RELAX_MARGIN)
    if not domain.walls:
        ylo, yhi = np.full(npart, -np.inf), np.full(npart, np.inf)
    nx, ny, nz = _cell_counts(domain, 2.0 * float(r.max()), npart)
    # disjoint spheres of radius rmin with centres in a cell fit in the cell grown by rmin
    # at no more than the close-packing density 0.7405
    h = domain.size / np.array([nx, ny, nz])
    rmin = float(r.min())
    cap = int(np.prod(h + 2.0 * rmin) * 0.7405 / (4.0 / 3.0 * np.pi * rmin**3)) + 1
    moves = sweeps * npart
    picks = rng.integers(0, npart, size=moves)
    steps = rng.uniform(-1.0, 1.0, size=(moves, 3)) * (_MC_STEP * rmin)
    accepted = _hard_sphere_mc(placed, r, ylo, yhi, picks, steps, cap, lx, ly, lz, offset, periodic_y, nx, ny, nz)
    logger.debug("hard-sphere MC: %d sweeps, acceptance %.2f", sweeps, accepted / moves)
