"""Cell lists for particle pairs: numba kernels on plain arrays, shared by every particle code.

A domain is described to the kernels by ``(lx, ly, lz, offset, periodic_y)`` (``domain_params``):
box lengths, the Lees-Edwards offset of the image cell above, and whether y is periodic (False
between walls).  ``min_image`` is the same arithmetic as the domains' ``displacement``.

Cells are numbered ``(cx * ny + cy) * nz + cz`` and are never smaller than the search cutoff
(``cell_counts``), so a partner lies in one of the 27 neighbouring cells, or one of 36 across
the sheared y boundary, where the partner row is shifted by offset / hx cells
(``cell_neighbours``).  The candidate list is deduplicated, so boxes with fewer than three cells
along an axis neither miss nor double a pair.  Users: ``particles.neighbour_pairs`` (pair
search), ``placement`` (random sequential addition, relaxation, Monte Carlo).
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Cell lists are made no finer than this many cells per particle, which bounds memory when
#: the cutoff is tiny compared with the box; larger cells stay exact (only slower).
MAX_CELLS_PER_PARTICLE = 4


def domain_params(domain) -> tuple[float, float, float, float, bool]:
    """(lx, ly, lz, offset, periodic_y) of a ``domains`` box: what the kernels need to know of it."""
    lx, ly, lz = (float(s) for s in domain.size)
    return lx, ly, lz, float(domain.offset), not domain.walls


def cell_counts(domain, cutoff: float, npart: int) -> tuple[int, int, int]:
    """Cells per axis, each at least the cutoff (with a relative margin against rounding)."""
    cell_min = cutoff * (1.0 + 1e-9)
    counts = [max(1, int(np.floor(length / cell_min))) for length in domain.size]
    limit = max(27, MAX_CELLS_PER_PARTICLE * npart)
    while counts[0] * counts[1] * counts[2] > limit:
        # coarser cells are still exact, and bound memory for tiny cutoffs
        ax = int(np.argmax(counts))
        counts[ax] = max(1, counts[ax] // 2)
    return counts[0], counts[1], counts[2]


@numba.njit(cache=True)
def min_image(dx, dy, dz, lx, ly, lz, offset, periodic_y):
    """Minimum image of (dx, dy, dz); the same arithmetic as the domains' displacement()."""
    if periodic_y:
        n = math.floor(dy / ly + 0.5)
        dy -= n * ly
        dx -= n * offset
    dx -= lx * math.floor(dx / lx + 0.5)
    dz -= lz * math.floor(dz / lz + 0.5)
    return dx, dy, dz


@numba.njit(cache=True)
def wrap_point(pos, p, lx, ly, lz, offset, periodic_y):
    """Wrap particle p of pos (N,3) into the primary cell in place (Lees-Edwards in y)."""
    if periodic_y:
        n = math.floor(pos[p, 1] / ly)
        if n != 0.0:
            pos[p, 1] -= n * ly
            pos[p, 0] -= n * offset
        if pos[p, 1] >= ly:
            pos[p, 1] -= ly
            pos[p, 0] -= offset
    wrap_point_xz(pos, p, lx, lz)


@numba.njit(cache=True)
def wrap_point_xz(pos, p, lx, lz):
    """Wrap particle p of pos (N,3) into [0, Lx) x [0, Lz) in place (the plain periodic axes)."""
    pos[p, 0] -= lx * math.floor(pos[p, 0] / lx)
    if pos[p, 0] >= lx:
        pos[p, 0] -= lx
    pos[p, 2] -= lz * math.floor(pos[p, 2] / lz)
    if pos[p, 2] >= lz:
        pos[p, 2] -= lz


@numba.njit(cache=True)
def cell_of(x, h, n):
    c = int(math.floor(x / h))
    if c < 0:
        # clamping keeps index differences <= true differences, so no neighbour is lost
        return 0
    if c >= n:
        return n - 1
    return c


@numba.njit(cache=True)
def cell_index(x, y, z, hx, hy, hz, nx, ny, nz):
    """Flat index of the cell holding (x, y, z), cells numbered (cx * ny + cy) * nz + cz."""
    return (cell_of(x, hx, nx) * ny + cell_of(y, hy, ny)) * nz + cell_of(z, hz, nz)


@numba.njit(cache=True)
def bin_particles(wpos, hx, hy, hz, nx, ny, nz):
    """Counting sort of particles into cells: (cell (N,), start (ncell+1,), members (N,))."""
    npart = wpos.shape[0]
    ncell = nx * ny * nz
    cell = np.empty(npart, dtype=np.int64)
    count = np.zeros(ncell + 1, dtype=np.int64)
    for p in range(npart):
        c = cell_index(wpos[p, 0], wpos[p, 1], wpos[p, 2], hx, hy, hz, nx, ny, nz)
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
def sort_unique(buf, m):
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
def cell_neighbours(cx, cy, cz, nx, ny, nz, hx, offset, periodic_y, distinct, buf):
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
        m = sort_unique(buf, m)
    return m


@numba.njit(cache=True)
def distinct_neighbours(nx, ny, nz, periodic_y):
    """Whether the 27 (36 across the shear) candidate cells of every cell are all different.

    Three cells suffice in x too: a shifted row spans four candidates, which with nx <= 4
    become the whole row, each cell once.
    """
    return nx >= 3 and nz >= 3 and (ny >= 3 or not periodic_y)


@numba.njit(cache=True)
def neighbour_cells(nx, ny, nz, hx, offset, periodic_y):
    """``cell_neighbours`` of every cell as CSR arrays (start (ncell+1,), cells)."""
    ncell = nx * ny * nz
    buf = np.empty(64, dtype=np.int64)
    start = np.zeros(ncell + 1, dtype=np.int64)
    cells = np.empty(ncell * 36, dtype=np.int64)  # at most 3 rows x 4 x-cells x 3 z-cells
    distinct = distinct_neighbours(nx, ny, nz, periodic_y)
    pos = 0
    for cx in range(nx):
        for cy in range(ny):
            for cz in range(nz):
                m = cell_neighbours(cx, cy, cz, nx, ny, nz, hx, offset, periodic_y, distinct, buf)
                cells[pos : pos + m] = buf[:m]
                pos += m
                start[(cx * ny + cy) * nz + cz + 1] = pos
    return start, cells[:pos]


@numba.njit(cache=True)
def pairs_kernel(pos, wpos, cutoff, lx, ly, lz, offset, periodic_y, nx, ny, nz):
    """All pairs i<j with |d| < cutoff, sorted by (i, j): (i (P,), j (P,), d (P,3)).

    pos gives the displacements, wpos (its wrapped copy) only the cell of each particle.
    Cells are visited in order, reading positions from a copy laid out in cell order (for
    cache locality whatever the particle numbering); a counting sort on i and an insertion
    sort of each i's few partners then give the (i, j) order, keeping the cost linear.
    """
    npart = pos.shape[0]
    hx, hy, hz = lx / nx, ly / ny, lz / nz
    _, start, members = bin_particles(wpos, hx, hy, hz, nx, ny, nz)
    spos = np.empty((npart, 3))
    for idx in range(npart):
        spos[idx, 0] = pos[members[idx], 0]
        spos[idx, 1] = pos[members[idx], 1]
        spos[idx, 2] = pos[members[idx], 2]
    distinct = distinct_neighbours(nx, ny, nz, periodic_y)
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
                m = cell_neighbours(cx, cy, cz, nx, ny, nz, hx, offset, periodic_y, distinct, buf)
                for a in range(start[c], start[c + 1]):
                    i = members[a]
                    xi, yi, zi = spos[a, 0], spos[a, 1], spos[a, 2]
                    for k in range(m):
                        cc = buf[k]
                        for b in range(start[cc], start[cc + 1]):
                            j = members[b]
                            if j <= i:
                                continue
                            dx, dy, dz = min_image(
                                xi - spos[b, 0], yi - spos[b, 1], zi - spos[b, 2], lx, ly, lz, offset, periodic_y
                            )
                            if dx * dx + dy * dy + dz * dz < cut2:
                                if count == cap:
                                    cap *= 2
                                    found_i = grow_int(found_i, cap)
                                    found_j = grow_int(found_j, cap)
                                    found_d = grow_vec(found_d, cap)
                                found_i[count] = i
                                found_j[count] = j
                                found_d[count, 0] = dx
                                found_d[count, 1] = dy
                                found_d[count, 2] = dz
                                count += 1
    return sort_pairs(found_i[:count], found_j[:count], found_d[:count], npart)


@numba.njit(cache=True)
def sort_pairs(pi, pj, pd, npart):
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
def grow_int(a, cap):
    b = np.empty(cap, dtype=a.dtype)
    b[: a.size] = a
    return b


@numba.njit(cache=True)
def grow_vec(a, cap):
    b = np.empty((cap, 3))
    b[: a.shape[0]] = a
    return b
