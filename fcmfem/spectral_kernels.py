"""numba kernels of the spectral FCM: separable Gaussian stencils, spreading, filtering, projection.

Plain arrays in and out; ``spectral.SpectralBackend`` owns the grid and calls them.  Each
particle's stencil is built per axis (``stencil``: 1D displacements, Gaussian factors and
wrapped indices inside the cutoff), so the 3D loops of spreading (eq 2-9) and filtering
(eqs 2-11, 2-13, 2-14) are multiplications only.  ``spread_colored`` runs over (x, y) blocks
coloured so that no two blocks of one colour touch the same grid points; ``filter`` runs in
parallel over particles; ``project`` is the Stokes solve mode by mode.
"""

from __future__ import annotations

import math

import numba
import numpy as np


# ----------------------------------------------------------------------------------------------
# Grid geometry of one particle: its stencil along one axis
# ----------------------------------------------------------------------------------------------


@numba.njit(cache=True, inline="always")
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


@numba.njit(cache=True, inline="always")
def axis_factors(y, lo, count, h, n, sigma_m, sigma_d, d, em, ed, idx):
    """Fill displacements d, 1D Gaussian factors em (width sigma_m), ed (sigma_d), wrapped indices."""
    am = -0.5 / (sigma_m * sigma_m)
    ad = -0.5 / (sigma_d * sigma_d)
    for i in range(count):
        g = lo + i
        x = g * h - y
        d[i] = x
        em[i] = math.exp(am * x * x)
        ed[i] = math.exp(ad * x * x)
        idx[i] = g % n


# ----------------------------------------------------------------------------------------------
# Spreading (eq 2-9) and filtering (eqs 2-11, 2-13, 2-14) kernels
# ----------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def stencil(p, pos, sig_m, sig_d, cut, h, shape):
    """Separable stencil of particle p: per-axis displacements, 1D Gaussian factors, wrapped indices.

    Returns 14 arrays and an integer, (dx, dy, dz, exm, eym, ezm, exd, eyd, ezd, ezdd, ix, iy, iz,
    loz): displacements d? (M?,), 1D factors e?m of the monopole width and e?d of the dipole
    width (M?,), ezdd = ezd * dz (the z profile of the dipole gradient), wrapped grid indices i?
    (M?,) and the first unwrapped z index loz.
    """
    nx, ny, nz = shape
    hx, hy, hz = h
    rc = cut[p]
    lox, mx = axis_window(pos[p, 0], rc, hx, nx)
    loy, my = axis_window(pos[p, 1], rc, hy, ny)
    loz, mz = axis_window(pos[p, 2], rc, hz, nz)
    sm, sd = sig_m[p], sig_d[p]
    dx, exm, exd, ix = np.empty(mx), np.empty(mx), np.empty(mx), np.empty(mx, np.int64)
    dy, eym, eyd, iy = np.empty(my), np.empty(my), np.empty(my), np.empty(my, np.int64)
    dz, ezm, ezd, iz = np.empty(mz), np.empty(mz), np.empty(mz), np.empty(mz, np.int64)
    axis_factors(pos[p, 0], lox, mx, hx, nx, sm, sd, dx, exm, exd, ix)
    axis_factors(pos[p, 1], loy, my, hy, ny, sm, sd, dy, eym, eyd, iy)
    axis_factors(pos[p, 2], loz, mz, hz, nz, sm, sd, dz, ezm, ezd, iz)
    return dx, dy, dz, exm, eym, ezm, exd, eyd, ezd, ezd * dz, ix, iy, iz, loz


@numba.njit(cache=True, inline="always")
def row_range(yz, r2, rc2, hz, loz, mz):
    """Stencil positions [k0, k1) of the z-row at squared in-plane distance r2 inside the cutoff sphere."""
    s = math.sqrt(rc2 - r2)
    k0 = max(0, math.ceil((yz - s) / hz) - loz)
    k1 = min(mz, math.floor((yz + s) / hz) - loz + 1)
    return k0, k1


@numba.njit(cache=True, fastmath=True)
def spread_one(p, pos, sig_m, sig_d, cut, force, gs, h, shape, fx, fy, fz, use_f, use_g):
    """Add particle p's force density F Delta + G . grad Delta' (eq 2-9) to the grid fx, fy, fz.

    gs is the (N,3,3) array -G / sigma'^2, so that G_ij d_j Delta' = gs_ij (x_j - Y_j) Delta'.
    Along a z-row the density is A ezm + B ezd + C ezd*dz with row constants A, B, C (3-vectors).
    """
    nz = shape[2]
    hz = h[2]
    dx, dy, dz, exm, eym, ezm, exd, eyd, ezd, ezdd, ix, iy, iz, loz = stencil(p, pos, sig_m, sig_d, cut, h, shape)
    sm, sd = sig_m[p], sig_d[p]
    cm = (2.0 * math.pi * sm * sm) ** -1.5 if use_f else 0.0
    cd = (2.0 * math.pi * sd * sd) ** -1.5 if use_g else 0.0
    rc2 = cut[p] * cut[p]
    mz = dz.size
    for a in range(dx.size):
        for b in range(dy.size):
            r2 = dx[a] * dx[a] + dy[b] * dy[b]
            if r2 > rc2:
                continue
            k0, k1 = row_range(pos[p, 2], r2, rc2, hz, loz, mz)
            gm = cm * exm[a] * eym[b]
            gd = cd * exd[a] * eyd[b]
            a0, a1, a2 = force[p, 0] * gm, force[p, 1] * gm, force[p, 2] * gm
            b0 = (gs[p, 0, 0] * dx[a] + gs[p, 0, 1] * dy[b]) * gd
            b1 = (gs[p, 1, 0] * dx[a] + gs[p, 1, 1] * dy[b]) * gd
            b2 = (gs[p, 2, 0] * dx[a] + gs[p, 2, 1] * dy[b]) * gd
            c0, c1, c2 = gs[p, 0, 2] * gd, gs[p, 1, 2] * gd, gs[p, 2, 2] * gd
            i, j = ix[a], iy[b]
            c = k0
            while c < k1:
                # contiguous run of grid indices up to the periodic wrap
                k = iz[c]
                seg = min(k1 - c, nz - k)
                for t in range(seg):
                    e1, e2, e3 = ezm[c + t], ezd[c + t], ezdd[c + t]
                    fx[i, j, k + t] += a0 * e1 + b0 * e2 + c0 * e3
                    fy[i, j, k + t] += a1 * e1 + b1 * e2 + c1 * e3
                    fz[i, j, k + t] += a2 * e1 + b2 * e2 + c2 * e3
                c += seg


@numba.njit(cache=True, parallel=True)
def spread_colored(order, starts, colors, pos, sig_m, sig_d, cut, force, gs, h, shape, f, use_f, use_g):
    """Spread all particles; blocks of one colour run in parallel and never share grid points.

    order: particle indices sorted by block; starts: (nblocks+1,) offsets into order;
    colors: (4, nblocks/4) block ids of each colour.
    """
    fx, fy, fz = f[0], f[1], f[2]
    for col in range(colors.shape[0]):
        for bi in numba.prange(colors.shape[1]):
            blk = colors[col, bi]
            for q in range(starts[blk], starts[blk + 1]):
                spread_one(order[q], pos, sig_m, sig_d, cut, force, gs, h, shape, fx, fy, fz, use_f, use_g)


@numba.njit(cache=True)
def spread_serial(pos, sig_m, sig_d, cut, force, gs, h, shape, f, use_f, use_g):
    """Spread all particles one after the other."""
    fx, fy, fz = f[0], f[1], f[2]
    for p in range(pos.shape[0]):
        spread_one(p, pos, sig_m, sig_d, cut, force, gs, h, shape, fx, fy, fz, use_f, use_g)


@numba.njit(cache=True, parallel=True, fastmath=True)
def filter(pos, sig_m, sig_d, cut, h, shape, u, want_strain, vel, amom):
    """Filtered moments of the grid velocity u (3,nx,ny,nz), the adjoint of the spreading.

    vel (N,3) gets V = sum_q w u Delta; amom (N,3,3) gets A_ij = sum_q w u_i (x_j - Y_j) Delta',
    so that D_ij = int du_i/dx_j Delta' = A_ij / sigma'^2 (forcing.filter_points, by parts).
    Along a z-row the sums over the z profiles ezm, ezd, ezd*dz are formed first, then weighted by
    the row's in-plane factors.  Without want_strain, A_22 (needed by E only) is not accumulated.
    """
    nz = shape[2]
    hx, hy, hz = h
    wq = hx * hy * hz
    ux, uy, uz = u[0], u[1], u[2]
    for p in numba.prange(pos.shape[0]):
        dx, dy, dz, exm, eym, ezm, exd, eyd, ezd, ezdd, ix, iy, iz, loz = stencil(p, pos, sig_m, sig_d, cut, h, shape)
        sm, sd = sig_m[p], sig_d[p]
        cm = wq * (2.0 * math.pi * sm * sm) ** -1.5
        cd = wq * (2.0 * math.pi * sd * sd) ** -1.5
        rc2 = cut[p] * cut[p]
        mz = dz.size
        v0 = v1 = v2 = 0.0
        a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
        for a in range(dx.size):
            for b in range(dy.size):
                r2 = dx[a] * dx[a] + dy[b] * dy[b]
                if r2 > rc2:
                    continue
                k0, k1 = row_range(pos[p, 2], r2, rc2, hz, loz, mz)
                i, j = ix[a], iy[b]
                sm0 = sm1 = sm2 = sd0 = sd1 = sd2 = sz0 = sz1 = sz2 = 0.0
                c = k0
                while c < k1:
                    k = iz[c]
                    seg = min(k1 - c, nz - k)
                    for t in range(seg):
                        q0, q1, q2 = ux[i, j, k + t], uy[i, j, k + t], uz[i, j, k + t]
                        e1, e2, e3 = ezm[c + t], ezd[c + t], ezdd[c + t]
                        sm0 += q0 * e1
                        sm1 += q1 * e1
                        sm2 += q2 * e1
                        sd0 += q0 * e2
                        sd1 += q1 * e2
                        sd2 += q2 * e2
                        sz0 += q0 * e3
                        sz1 += q1 * e3
                        if want_strain:
                            sz2 += q2 * e3
                    c += seg
                gm = cm * exm[a] * eym[b]
                gd = cd * exd[a] * eyd[b]
                gx, gy = gd * dx[a], gd * dy[b]
                v0 += gm * sm0
                v1 += gm * sm1
                v2 += gm * sm2
                a00 += gx * sd0
                a01 += gy * sd0
                a02 += gd * sz0
                a10 += gx * sd1
                a11 += gy * sd1
                a12 += gd * sz1
                a20 += gx * sd2
                a21 += gy * sd2
                a22 += gd * sz2
        vel[p, 0], vel[p, 1], vel[p, 2] = v0, v1, v2
        amom[p, 0, 0], amom[p, 0, 1], amom[p, 0, 2] = a00, a01, a02
        amom[p, 1, 0], amom[p, 1, 1], amom[p, 1, 2] = a10, a11, a12
        amom[p, 2, 0], amom[p, 2, 1], amom[p, 2, 2] = a20, a21, a22


# ----------------------------------------------------------------------------------------------
# Fourier-space Stokes solve
# ----------------------------------------------------------------------------------------------


@numba.njit(cache=True, parallel=True)
def project(fh, kx, ky, kz, inv_mu, keep_x, keep_y, keep_z):
    """In place: f_hat (3,nx,ny,nzh) -> u_hat = (I - k k/k^2) f_hat / (mu k^2).

    The k = 0 mode and the Nyquist planes (keep_* False) are set to zero; without the Nyquist
    planes every retained mode has its partner -k, which keeps the operator real symmetric.
    """
    nx, ny, nzh = fh.shape[1], fh.shape[2], fh.shape[3]
    for i in numba.prange(nx):
        for j in range(ny):
            for k in range(nzh):
                k2 = kx[i] * kx[i] + ky[j] * ky[j] + kz[k] * kz[k]
                if k2 == 0.0 or not (keep_x[i] and keep_y[j] and keep_z[k]):
                    fh[0, i, j, k] = 0.0
                    fh[1, i, j, k] = 0.0
                    fh[2, i, j, k] = 0.0
                    continue
                a = fh[0, i, j, k]
                b = fh[1, i, j, k]
                c = fh[2, i, j, k]
                kf = (kx[i] * a + ky[j] * b + kz[k] * c) / k2
                s = inv_mu / k2
                fh[0, i, j, k] = (a - kx[i] * kf) * s
                fh[1, i, j, k] = (b - ky[j] * kf) * s
                fh[2, i, j, k] = (c - kz[k] * kf) * s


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
