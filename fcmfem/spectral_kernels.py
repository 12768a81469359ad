"""numba kernels of the spectral FCM: separable Gaussian stencils, spreading, filtering, projection.

Plain arrays in and out; ``spectral.SpectralBackend`` owns the grid and ``spectral_stencils``
the per-configuration stencils these kernels build and read.

A particle's stencil is separable: along each axis its window of grid indices, displacements
and 1D Gaussian factors of both widths (``build_stencils``), and for every (x, y) row of the
window the range of z positions inside the truncation sphere (monopole cutoff) and inside the
dipole ball (``dipole cutoff <= cutoff``).  The 3D loops of spreading (eq 2-9) and filtering
(eqs 2-11, 2-13, 2-14) are then multiplications over contiguous z runs of the grid: a run that
crosses the periodic boundary in z is split in two, so the inner loops never wrap.

``spread`` and ``filter`` run in parallel over tiles of the grid (a few x-y columns with their
whole z extent, ``tile_lists``): a tile zeroes its points and adds the stencil rows of every
particle that reaches into it while they stay in the core's cache, so no two threads write the
same point and each point receives its terms in the same (particle) order whatever the thread
count; the filter keeps one partial sum per (tile, particle) and adds a particle's in tile
order.  ``project`` is the Stokes solve mode by mode.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Columns of the row table: z range of the truncation sphere, z range of the dipole ball.
ROW_K0, ROW_K1, ROW_D0, ROW_D1 = 0, 1, 2, 3


# ----------------------------------------------------------------------------------------------
# Stencils: per-axis windows and factors, per-row z ranges
# ----------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def axis_window(y: float, cutoff: float, h: float, n: int) -> tuple[int, int]:
    """First unwrapped grid index and count of the points with |i h - y| <= cutoff.

    At most n points are returned (those in (y - L/2, y + L/2]) so that a grid point is never
    visited twice when the cutoff exceeds half the box: every point then carries its minimum
    image displacement, as in ``forcing``.
    """
    lo = math.ceil((y - cutoff) / h)
    hi = math.floor((y + cutoff) / h)
    if hi - lo + 1 > n:
        lo = math.floor((y - 0.5 * n * h) / h) + 1
        hi = lo + n - 1
    return lo, hi - lo + 1


@numba.njit(cache=True)
def z_range(yz, r2, radius2, hz, loz, mz):
    """Window positions [k0, k1) of a z-row at squared in-plane distance r2 inside a ball (empty: k1 <= k0)."""
    if r2 > radius2:
        return 0, 0
    s = math.sqrt(radius2 - r2)
    return max(0, math.ceil((yz - s) / hz) - loz), min(mz, math.floor((yz + s) / hz) - loz + 1)


@numba.njit(cache=True, parallel=True)
def build_stencils(pos, sig_m, sig_d, cut, cut_d, h, shape, start, count, disp, mono, dip, dipz, index, rows):
    """Fill the stencil arrays of particles pos (N,3) (wrapped into the box).

    Per particle p and axis: start[p, ax] the first unwrapped index of the window and
    count[p, ax] its length (<= M); disp[ax, p, :] the displacements x_i - Y, mono / dip the 1D
    Gaussian factors exp(-d^2 / 2 sigma^2) of widths sig_m / sig_d, index the wrapped grid
    indices; dipz[p, :] = dip[2, p, :] * disp[2, p, :], the z profile of the dipole gradient.
    rows[p, a, b, :] (ROW_*): the z ranges of row (a, b) inside the cutoff cut[p] and inside the
    dipole ball cut_d[p] <= cut[p] (empty ranges start at k0).
    """
    for p in numba.prange(pos.shape[0]):
        am = -0.5 / (sig_m[p] * sig_m[p])
        ad = -0.5 / (sig_d[p] * sig_d[p])
        for ax in range(3):
            y, hh, n = pos[p, ax], h[ax], shape[ax]
            lo, m = axis_window(y, cut[p], hh, n)
            start[p, ax] = lo
            count[p, ax] = m
            for i in range(m):
                x = (lo + i) * hh - y
                disp[ax, p, i] = x
                mono[ax, p, i] = math.exp(am * x * x)
                dip[ax, p, i] = math.exp(ad * x * x)
                index[ax, p, i] = (lo + i) % n
        for i in range(count[p, 2]):
            dipz[p, i] = dip[2, p, i] * disp[2, p, i]
        fill_rows(pos, disp, start, count, cut[p], cut_d[p], h[2], p, rows, 0, count[p, 0], 0, count[p, 1])


@numba.njit(cache=True)
def fill_rows(pos, disp, start, count, cut, cut_d, hz, p, rows, a0, a1, b0, b1):
    """rows[p] (M,M,4): the z ranges of the window rows [a0, a1) x [b0, b1) of particle p inside
    the ball of radius cut and inside the ball of radius cut_d (clipped to the first), ``ROW_*`` columns."""
    rc2, rd2 = cut * cut, cut_d * cut_d
    for a in range(a0, a1):
        for b in range(b0, b1):
            r2 = disp[0, p, a] ** 2 + disp[1, p, b] ** 2
            k0, k1 = z_range(pos[p, 2], r2, rc2, hz, start[p, 2], count[p, 2])
            if rd2 == rc2:  # the default: one ball (half the square roots)
                d0, d1 = k0, k1
            else:
                d0, d1 = z_range(pos[p, 2], r2, rd2, hz, start[p, 2], count[p, 2])
            if d1 <= d0:
                d0 = d1 = k0
            rows[p, a, b, ROW_K0] = k0
            rows[p, a, b, ROW_K1] = k1
            rows[p, a, b, ROW_D0] = max(d0, k0)
            rows[p, a, b, ROW_D1] = max(min(d1, k1), max(d0, k0))


@numba.njit(cache=True)
def _inside(d, m, cut):
    """The window positions [lo, hi) of the first m displacements d with |d| <= cut (empty: lo = hi)."""
    lo, hi = m, 0
    for a in range(m):
        if d[a] * d[a] <= cut * cut:
            lo, hi = min(lo, a), a + 1
    return lo, max(lo, hi)


@numba.njit(cache=True, parallel=True)
def level_rows(pos, disp, start, count, cut, cut_d, hz, rows, span):
    """The row table rows (N,M,M,4), zeroed, of smaller balls cut (N,), cut_d (N,) <= cut in the same
    windows, and span (N,2,2): for x (0) and y (1) the window positions [lo, hi) within the ball,
    which the kernels visit instead of the whole window (``spectral_stencils.Stencils.at``)."""
    for p in numba.prange(pos.shape[0]):
        a0, a1 = _inside(disp[0, p], count[p, 0], cut[p])
        b0, b1 = _inside(disp[1, p], count[p, 1], cut[p])
        fill_rows(pos, disp, start, count, cut[p], cut_d[p], hz, p, rows, a0, a1, b0, b1)
        span[p, 0, 0], span[p, 0, 1] = a0, a1
        span[p, 1, 0], span[p, 1, 1] = b0, b1


@numba.njit(cache=True)
def _axis_tiles(index, p, m, width, mark, out):
    """Distinct tiles (of ``width`` indices) of particle p's window indices index[p, :m], in window order."""
    k = 0
    for a in range(m):
        t = index[p, a] // width
        if mark[t] != p:
            mark[t] = p
            out[k] = t
            k += 1
    return k


@numba.njit(cache=True)
def tile_lists(index, count, nx, ny, tx, ty):
    """CSR lists of the particles whose stencil window reaches each tile of tx x ty columns.

    A particle is listed in every tile of its window's x tiles times its y tiles (a corner tile
    the truncation sphere misses only costs an empty visit).  Returns tile_start (T+1,) and
    tile_particles (E,): the particles of tile t are tile_particles[tile_start[t]:tile_start[t+1]],
    in increasing (kernel) order.  Also particle_start (N+1,) and particle_entries (E,): the
    entries q (positions in tile_particles) of particle p, in the order of its window, which
    fixes the order the filter adds a particle's per-tile sums in.
    """
    ntx, nty = (nx + tx - 1) // tx, (ny + ty - 1) // ty
    n = count.shape[0]
    mark_x, mark_y = np.full(ntx, -1, np.int64), np.full(nty, -1, np.int64)
    xs, ys = np.zeros(ntx, np.int64), np.zeros(nty, np.int64)
    particle_start = np.zeros(n + 1, np.int64)
    for p in range(n):
        kx = _axis_tiles(index[0], p, count[p, 0], tx, mark_x, xs)
        ky = _axis_tiles(index[1], p, count[p, 1], ty, mark_y, ys)
        particle_start[p + 1] = particle_start[p] + kx * ky
    m = particle_start[n]
    tiles = np.zeros(m, np.int64)
    mark_x[:] = -1
    mark_y[:] = -1
    for p in range(n):
        kx = _axis_tiles(index[0], p, count[p, 0], tx, mark_x, xs)
        ky = _axis_tiles(index[1], p, count[p, 1], ty, mark_y, ys)
        q = particle_start[p]
        for u in range(kx):
            for v in range(ky):
                tiles[q] = xs[u] * nty + ys[v]
                q += 1
    # the same (particle, tile) pairs sorted by tile, particles in order within a tile
    ntiles = ntx * nty
    tile_start = np.zeros(ntiles + 1, np.int64)
    for k in range(m):
        tile_start[tiles[k] + 1] += 1
    for t in range(ntiles):
        tile_start[t + 1] += tile_start[t]
    fill = tile_start[:-1].copy()
    tile_particles = np.zeros(m, np.int64)
    particle_entries = np.zeros(m, np.int64)
    for p in range(n):
        for k in range(particle_start[p], particle_start[p + 1]):
            q = fill[tiles[k]]
            fill[tiles[k]] += 1
            tile_particles[q] = p
            particle_entries[k] = q
    return tile_start, tile_particles, particle_start, particle_entries


# ----------------------------------------------------------------------------------------------
# Contiguous z runs: spreading and filtering of one row
# ----------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def first_run(iz0, c0, c1, nz):
    """Grid index of window position c0 and the length of the run up to c1 or the periodic wrap."""
    s = iz0 + c0
    if s >= nz:
        s -= nz
    return s, min(c1 - c0, nz - s)


@numba.njit(cache=True)
def row_ranges(rows, p, a, b):
    """The z ranges (k0, k1, d0, d1) of row (a, b) of particle p, as integers."""
    r = rows[p, a, b]
    return np.int64(r[ROW_K0]), np.int64(r[ROW_K1]), np.int64(r[ROW_D0]), np.int64(r[ROW_D1])


@numba.njit(cache=True, fastmath=True)
def sum_run(ux, uy, uz, e1, e2, e3, both):
    """Sums of u e1 (3), u e2 (3) and u e3 (3) along one contiguous run; only u e1 unless ``both``."""
    m0 = m1 = m2 = d0 = d1 = d2 = z0 = z1 = z2 = 0.0
    if both:
        for t in range(ux.size):
            q0, q1, q2 = ux[t], uy[t], uz[t]
            u, v, w = e1[t], e2[t], e3[t]
            m0 += q0 * u
            m1 += q1 * u
            m2 += q2 * u
            d0 += q0 * v
            d1 += q1 * v
            d2 += q2 * v
            z0 += q0 * w
            z1 += q1 * w
            z2 += q2 * w
    else:
        for t in range(ux.size):
            u = e1[t]
            m0 += ux[t] * u
            m1 += uy[t] * u
            m2 += uz[t] * u
    return m0, m1, m2, d0, d1, d2, z0, z1, z2


@numba.njit(cache=True)
def filter_row(u, i, j, iz0, c0, c1, e1, e2, e3, both):
    """The sums of ``sum_run`` over window positions [c0, c1) of row (i, j), split at the wrap."""
    if c1 <= c0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    nz = u.shape[3]
    s, m = first_run(iz0, c0, c1, nz)
    g1, h = s + m, c0 + m
    out = sum_run(u[0, i, j, s:g1], u[1, i, j, s:g1], u[2, i, j, s:g1], e1[c0:h], e2[c0:h], e3[c0:h], both)
    if h < c1:
        g1 = c1 - h
        more = sum_run(u[0, i, j, :g1], u[1, i, j, :g1], u[2, i, j, :g1], e1[h:c1], e2[h:c1], e3[h:c1], both)
        out = (out[0] + more[0], out[1] + more[1], out[2] + more[2], out[3] + more[3], out[4] + more[4],
               out[5] + more[5], out[6] + more[6], out[7] + more[7], out[8] + more[8])
    return out


# ----------------------------------------------------------------------------------------------
# Spreading (eq 2-9) and filtering (eqs 2-11, 2-13, 2-14)
# ----------------------------------------------------------------------------------------------


@numba.njit(cache=True, fastmath=True, inline="always")
def _add_monopole_at(f, i, j, g, lo, hi, ezm, a0, a1, a2):
    """f[:, i, j, g + t] += a ezm[lo + t], t < hi - lo (indexed in place: views per row cost more)."""
    for t in range(hi - lo):
        u = ezm[lo + t]
        f[0, i, j, g + t] += a0 * u
        f[1, i, j, g + t] += a1 * u
        f[2, i, j, g + t] += a2 * u


@numba.njit(cache=True, fastmath=True, inline="always")
def _add_both_at(f, i, j, g, lo, hi, ezm, ezd, ezz, a0, a1, a2, b0, b1, b2, c0, c1, c2):
    """f[:, i, j, g + t] += a ezm + b ezd + c ezz at lo + t, t < hi - lo."""
    for t in range(hi - lo):
        u, v, w = ezm[lo + t], ezd[lo + t], ezz[lo + t]
        f[0, i, j, g + t] += a0 * u + b0 * v + c0 * w
        f[1, i, j, g + t] += a1 * u + b1 * v + c1 * w
        f[2, i, j, g + t] += a2 * u + b2 * v + c2 * w


@numba.njit(cache=True, fastmath=True, inline="always")
def _add_dipole_at(f, i, j, g, lo, hi, ezd, ezz, b0, b1, b2, c0, c1, c2):
    """f[:, i, j, g + t] += b ezd + c ezz at lo + t, t < hi - lo (the dipole terms alone)."""
    for t in range(hi - lo):
        v, w = ezd[lo + t], ezz[lo + t]
        f[0, i, j, g + t] += b0 * v + c0 * w
        f[1, i, j, g + t] += b1 * v + c1 * w
        f[2, i, j, g + t] += b2 * v + c2 * w


#: Terms a z range of ``_spread_run`` adds.
MONOPOLE, BOTH, DIPOLE = 0, 1, 2


@numba.njit(cache=True)
def _spread_run(f, i, j, iz0, lo, hi, ezm, ezd, ezz, a0, a1, a2, b0, b1, b2, c0, c1, c2, terms):
    """One z range [lo, hi) of window positions of row (i, j), split at the periodic wrap in z.

    terms: MONOPOLE (a ezm), BOTH (a ezm + b ezd + c ezz) or DIPOLE (b ezd + c ezz).
    """
    if hi <= lo:
        return
    nz = f.shape[3]
    wrap = max(lo, min(hi, nz - iz0))  # first window position past the wrap
    for part in range(2):
        l2, h2 = (lo, wrap) if part == 0 else (wrap, hi)
        if h2 <= l2:
            continue
        g = iz0 + l2 - (nz if part == 1 else 0)
        if terms == BOTH:
            _add_both_at(f, i, j, g, l2, h2, ezm, ezd, ezz, a0, a1, a2, b0, b1, b2, c0, c1, c2)
        elif terms == DIPOLE:
            _add_dipole_at(f, i, j, g, l2, h2, ezd, ezz, b0, b1, b2, c0, c1, c2)
        else:
            _add_monopole_at(f, i, j, g, l2, h2, ezm, a0, a1, a2)


@numba.njit(cache=True, parallel=True)
def spread(tile_start, tile_particles, tile_shape, span, disp, mono, dip, dipz, index, rows, norm_m, norm_d,
           force, gs, use_f, use_g, f):
    """f (3,nx,ny,nz) = sum_p F_p Delta_p + G_p . grad Delta'_p (eq 2-9), zeroed first.

    gs (N,3,3) = -G / sigma'^2, so that G_ij d_j Delta' = gs_ij (x_j - Y_j) Delta'; norm_m, norm_d
    (N,) the Gaussians' normalisations.  Along a z-row the density is A ezm + B ezd + C ezd dz
    with row constants A (monopole, inside the cutoff), B, C (dipole, inside the dipole ball).

    The grid is cut into tiles of tile_shape = (tx, ty) full z columns (``tile_lists``); a tile
    is small enough to stay in a core's cache while every particle reaching it adds its rows,
    and tiles run in parallel.  Each point belongs to one tile and receives its terms in the
    particles' order: the result does not depend on the thread count.
    """
    nx, ny = f.shape[1], f.shape[2]
    tx, ty = tile_shape
    nty = (ny + ty - 1) // ty
    for tile in numba.prange(tile_start.size - 1):
        x0, y0 = (tile // nty) * tx, (tile % nty) * ty
        x1, y1 = min(x0 + tx, nx), min(y0 + ty, ny)
        f[:, x0:x1, y0:y1, :] = 0.0
        for q in range(tile_start[tile], tile_start[tile + 1]):
            p = tile_particles[q]
            cm = norm_m[p] if use_f else 0.0
            cd = norm_d[p] if use_g else 0.0
            ezm, ezd, ezz = mono[2, p], dip[2, p], dipz[p]
            iz0 = index[2, p, 0]
            for ia in range(span[p, 0, 0], span[p, 0, 1]):
                i = index[0, p, ia]
                if i < x0 or i >= x1:
                    continue
                dx = disp[0, p, ia]
                for ib in range(span[p, 1, 0], span[p, 1, 1]):
                    j = index[1, p, ib]
                    if j < y0 or j >= y1:
                        continue
                    k0, k1, d0, d1 = row_ranges(rows, p, ia, ib)
                    if k1 <= k0 or (d1 <= d0 and not use_f):
                        continue
                    dy = disp[1, p, ib]
                    gm = cm * mono[0, p, ia] * mono[1, p, ib]
                    gd = cd * dip[0, p, ia] * dip[1, p, ib]
                    a0, a1, a2 = force[p, 0] * gm, force[p, 1] * gm, force[p, 2] * gm
                    if use_g:
                        b0 = (gs[p, 0, 0] * dx + gs[p, 0, 1] * dy) * gd
                        b1 = (gs[p, 1, 0] * dx + gs[p, 1, 1] * dy) * gd
                        b2 = (gs[p, 2, 0] * dx + gs[p, 2, 1] * dy) * gd
                        c0, c1, c2 = gs[p, 0, 2] * gd, gs[p, 1, 2] * gd, gs[p, 2, 2] * gd
                        _spread_run(f, i, j, iz0, d0, d1, ezm, ezd, ezz, a0, a1, a2, b0, b1, b2, c0, c1, c2,
                                    BOTH if use_f else DIPOLE)
                        if use_f:
                            _spread_run(f, i, j, iz0, k0, d0, ezm, ezd, ezz, a0, a1, a2, b0, b1, b2, c0, c1, c2,
                                        MONOPOLE)
                            _spread_run(f, i, j, iz0, d1, k1, ezm, ezd, ezz, a0, a1, a2, b0, b1, b2, c0, c1, c2,
                                        MONOPOLE)
                    else:
                        _spread_run(f, i, j, iz0, k0, k1, ezm, ezd, ezz, a0, a1, a2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                    MONOPOLE)


#: Partial sums a tile keeps per particle: V (3), then A (3x3, row-major).
FILTER_SUMS = 12


@numba.njit(cache=True, parallel=True)
def filter(tile_start, tile_particles, tile_shape, particle_start, particle_entries, span, disp, mono, dip,
           dipz, index, rows, norm_m, norm_d, weight, u, vel, amom):
    """Filtered moments of the grid velocity u (3,nx,ny,nz), the adjoint of ``spread``.

    vel (N,3) gets V = sum_q w u Delta (inside the cutoff); amom (N,3,3) gets
    A_ij = sum_q w u_i (x_j - Y_j) Delta' (inside the dipole ball), so that
    D_ij = int du_i/dx_j Delta' = A_ij / sigma'^2 (forcing.filter_points, by parts).  Along a
    z-row the sums over the z profiles are formed first, then weighted by the row's in-plane
    factors.  weight: the quadrature weight dx dy dz.

    Tiles run in parallel as in ``spread``, each summing the rows of its particles into one
    entry per (tile, particle); the entries of a particle are then added in one fixed order, so the
    result does not depend on the thread count either.
    """
    nx, ny = u.shape[1], u.shape[2]
    tx, ty = tile_shape
    nty = (ny + ty - 1) // ty
    part = np.zeros((tile_particles.size, FILTER_SUMS))
    for tile in numba.prange(tile_start.size - 1):
        x0, y0 = (tile // nty) * tx, (tile % nty) * ty
        x1, y1 = min(x0 + tx, nx), min(y0 + ty, ny)
        for q in range(tile_start[tile], tile_start[tile + 1]):
            p = tile_particles[q]
            cm = weight * norm_m[p]
            cd = weight * norm_d[p]
            ezm, ezd, ezz = mono[2, p], dip[2, p], dipz[p]
            iz0 = index[2, p, 0]
            v0 = v1 = v2 = 0.0
            a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
            for ia in range(span[p, 0, 0], span[p, 0, 1]):
                i = index[0, p, ia]
                if i < x0 or i >= x1:
                    continue
                for ib in range(span[p, 1, 0], span[p, 1, 1]):
                    j = index[1, p, ib]
                    if j < y0 or j >= y1:
                        continue
                    k0, k1, d0, d1 = row_ranges(rows, p, ia, ib)
                    if k1 <= k0:
                        continue
                    m0, m1, m2, s0, s1, s2, z0, z1, z2 = filter_row(u, i, j, iz0, d0, d1, ezm, ezd, ezz, True)
                    if k0 < d0:
                        n0, n1, n2 = filter_row(u, i, j, iz0, k0, d0, ezm, ezd, ezz, False)[:3]
                        m0, m1, m2 = m0 + n0, m1 + n1, m2 + n2
                    if d1 < k1:
                        n0, n1, n2 = filter_row(u, i, j, iz0, d1, k1, ezm, ezd, ezz, False)[:3]
                        m0, m1, m2 = m0 + n0, m1 + n1, m2 + n2
                    gm = cm * mono[0, p, ia] * mono[1, p, ib]
                    gd = cd * dip[0, p, ia] * dip[1, p, ib]
                    gx, gy = gd * disp[0, p, ia], gd * disp[1, p, ib]
                    v0 += gm * m0
                    v1 += gm * m1
                    v2 += gm * m2
                    a00 += gx * s0
                    a01 += gy * s0
                    a02 += gd * z0
                    a10 += gx * s1
                    a11 += gy * s1
                    a12 += gd * z1
                    a20 += gx * s2
                    a21 += gy * s2
                    a22 += gd * z2
            e = part[q]
            e[0], e[1], e[2] = v0, v1, v2
            e[3], e[4], e[5], e[6], e[7], e[8], e[9], e[10], e[11] = a00, a01, a02, a10, a11, a12, a20, a21, a22
    for p in numba.prange(span.shape[0]):
        acc = np.zeros(FILTER_SUMS)
        for r in range(particle_start[p], particle_start[p + 1]):
            acc += part[particle_entries[r]]
        vel[p, 0], vel[p, 1], vel[p, 2] = acc[0], acc[1], acc[2]
        for c in range(3):
            amom[p, c, 0], amom[p, c, 1], amom[p, c, 2] = acc[3 + 3 * c], acc[4 + 3 * c], acc[5 + 3 * c]


# ----------------------------------------------------------------------------------------------
# Fourier-space Stokes solve
# ----------------------------------------------------------------------------------------------


def inverse_k2(kx, ky, kz, keep_x, keep_y, keep_z):
    """(nx, ny, nzh) 1/k^2 of the retained modes, 0 at k = 0 and on the Nyquist planes (keep_* False).

    Without the Nyquist planes every retained mode has its partner -k, which keeps the operator
    real symmetric.
    """
    k2 = kx[:, None, None] ** 2 + ky[None, :, None] ** 2 + kz[None, None, :] ** 2
    keep = keep_x[:, None, None] & keep_y[None, :, None] & keep_z[None, None, :] & (k2 > 0.0)
    return np.where(keep, 1.0 / np.where(k2 > 0.0, k2, 1.0), 0.0)


@numba.njit(cache=True, parallel=True)
def project(fh, kx, ky, kz, inv_k2, inv_mu):
    """In place: f_hat (3,nx,ny,nzh) -> u_hat = (I - k k/k^2) f_hat / (mu k^2), inv_k2 from ``inverse_k2``.

    A table of 1/k^2 instead of two divisions per mode: 0.0106 -> 0.0067 s at 128^3 on 2 threads.
    """
    nx, ny, nzh = fh.shape[1], fh.shape[2], fh.shape[3]
    for i in numba.prange(nx):
        for j in range(ny):
            a_, b_, c_, w = fh[0, i, j], fh[1, i, j], fh[2, i, j], inv_k2[i, j]
            for k in range(nzh):
                a, b, c, ik2 = a_[k], b_[k], c_[k], w[k]
                kf = (kx[i] * a + ky[j] * b + kz[k] * c) * ik2
                s = inv_mu * ik2
                a_[k] = (a - kx[i] * kf) * s
                b_[k] = (b - ky[j] * kf) * s
                c_[k] = (c - kz[k] * kf) * s


@numba.njit(cache=True, parallel=True)
def trig_interpolate(uh, kx, ky, kz, weight_z, points, norm, out):
    """Trigonometric interpolant of the field with rfft coefficients uh (3,nx,ny,nzh) at points (M,3).

    u(x) = norm * sum_k w_k Re(u_hat(k) e^{i k.x}), w_k = 2 for the half-spectrum modes that stand
    for a conjugate pair, 1 otherwise (weight_z).  Exact at grid points; between them it is the
    band-limited field the spectral solve represents.
    """
    nx, ny, nzh = uh.shape[1], uh.shape[2], uh.shape[3]
    for m in numba.prange(points.shape[0]):
        px = np.exp(1j * kx * points[m, 0])
        py = np.exp(1j * ky * points[m, 1])
        pz = np.exp(1j * kz * points[m, 2]) * weight_z
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for i in range(nx):
            for j in range(ny):
                pxy = px[i] * py[j]
                for k in range(nzh):
                    e = pxy * pz[k]
                    s0 += (uh[0, i, j, k] * e).real
                    s1 += (uh[1, i, j, k] * e).real
                    s2 += (uh[2, i, j, k] * e).real
        out[m, 0] = norm * s0
        out[m, 1] = norm * s1
        out[m, 2] = norm * s2
