"""numba kernel that builds a configuration's spreading/filtering stencil in one pass.

For every particle n and every candidate cell c of its envelope, the quadrature points of c
are mapped to the cell, displaced to every periodic image within the cutoff, and the weighted
envelope kernels w_q Delta_n(x_q), w_q grad Delta'_n(x_q) (thesis eq 2-6) are contracted with
the basis table on the fly:

    mono[s, i]    = sum_q w_q Delta_n(x_q) phi_i(xi_q),
    grad[s, i, j] = sum_q w_q d_j Delta'_n(x_q) phi_i(xi_q),

one row s per (particle, cell) slot.  The same numbers as ``EnvelopeQuadrature.pairs``
followed by ``stencil`` (tests/test_fem_stokes.py checks it to rounding), without the
per-point arrays: memory is per slot, and particles run in parallel (each owns its slots).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, parallel=True)
def slot_stencils(v0, jac, volume, points, weights, basis, slot_ptr, slot_cell, positions, sigma, sigma_d,
                  cutoff, lengths):
    """Per-slot stencils and per-particle kernel totals.

    Args:
        v0 (C,3), jac (C,3,3), volume (C,): each cell's first vertex, affine map and |det J|.
        points (Q,3), weights (Q,), basis (Q,D): the reference rule and Lagrange table.
        slot_ptr (N+1,), slot_cell (K,): particle n's slots are slot_ptr[n]:slot_ptr[n+1], each
            naming a cell.
        positions (N,3), sigma (N,), sigma_d (N,), cutoff (N,): the envelopes.
        lengths (3,): period per axis, 0 where the axis is not periodic.

    Returns mono (K,D), grad (K,D,3), mono_total (N,), grad_total (N,3).
    """
    nq, nd = basis.shape
    n_part = positions.shape[0]
    k = slot_cell.size
    mono = np.zeros((k, nd))
    grad = np.zeros((k, nd, 3))
    mono_total = np.zeros(n_part)
    grad_total = np.zeros((n_part, 3))
    for n in numba.prange(n_part):
        s2, sd2, rc2 = sigma[n] ** 2, sigma_d[n] ** 2, cutoff[n] ** 2
        norm_m = (2.0 * math.pi * s2) ** -1.5
        norm_d = (2.0 * math.pi * sd2) ** -1.5
        # images beyond the minimum one only along axes where the cutoff exceeds half a period
        reach = np.zeros(3, dtype=np.int64)
        for a in range(3):
            if lengths[a] > 0.0 and cutoff[n] > 0.5 * lengths[a]:
                reach[a] = 1
        for s in range(slot_ptr[n], slot_ptr[n + 1]):
            c = slot_cell[s]
            for q in range(nq):
                d = np.empty(3)
                for a in range(3):
                    x = v0[c, a] + jac[c, a, 0] * points[q, 0] + jac[c, a, 1] * points[q, 1] + jac[c, a, 2] * points[q, 2]
                    d[a] = x - positions[n, a]
                    if lengths[a] > 0.0:
                        d[a] -= lengths[a] * math.floor(d[a] / lengths[a] + 0.5)
                w = weights[q] * volume[c]
                for ix in range(-reach[0], reach[0] + 1):
                    for iy in range(-reach[1], reach[1] + 1):
                        for iz in range(-reach[2], reach[2] + 1):
                            dx = d[0] + ix * lengths[0]
                            dy = d[1] + iy * lengths[1]
                            dz = d[2] + iz * lengths[2]
                            r2 = dx * dx + dy * dy + dz * dz
                            if r2 >= rc2:
                                continue
                            gm = w * norm_m * math.exp(-0.5 * r2 / s2)
                            gd = -w * norm_d * math.exp(-0.5 * r2 / sd2) / sd2
                            gx, gy, gz = gd * dx, gd * dy, gd * dz
                            mono_total[n] += gm
                            grad_total[n, 0] += gx
                            grad_total[n, 1] += gy
                            grad_total[n, 2] += gz
                            for i in range(nd):
                                b = basis[q, i]
                                mono[s, i] += gm * b
                                grad[s, i, 0] += gx * b
                                grad[s, i, 1] += gy * b
                                grad[s, i, 2] += gz * b
    return mono, grad, mono_total, grad_total
