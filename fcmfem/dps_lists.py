"""Verlet lists of the DPS with a bound per particle: only the spheres that moved far are re-listed.

Each sphere p keeps its candidate partners (all spheres within the cutoff R = 2 max(a) + skin
when p's list was last made, at time t_p), the path length bound path_p of its peculiar motion
int |v - u| dt since then, and

    b_p(t) = path_p + |gamma| R (t - t_p) / 2.

Why this covers every contact: a pair (i, j) that is not listed was at least R apart at
t* = max(t_i, t_j) (the later search found every sphere within R).  While |r| <= R their
relative velocity is the peculiar-velocity difference plus gamma r_y e_x, so to reach contact
(|r| <= a_i + a_j <= R - skin) from the last time |r| = R they must move relative to each other
by more than the skin, and no more than path_i + path_j + |gamma| R (t - t*) <= b_i + b_j is
available.  The lists therefore cover all contacts up to time t as long as the two largest b_p
add up to less than the skin (``covers``), whatever the slow spheres do: the fastest sphere no
longer sets the re-listing of all of them.

Before a step, ``refresh`` re-lists the spheres whose b_p would pass half the skin within the
step (their current peculiar speed, with a safety factor for collisions, and the shear term);
``dps.simulate`` redoes a step after which ``covers`` fails, with the offenders re-listed.

The lists are padded arrays: partners nb (N, cap) int64, counts (N,), kept symmetric (q in p's
list iff p in q's).  The search bins all spheres in cells no smaller than R (``cells``), with the
Lees-Edwards shift of the rows across the sheared boundary at the current offset.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .cells import bin_particles, cell_counts, cell_neighbours, cell_of, distinct_neighbours, min_image

#: A sphere is re-listed before a step if its bound could pass skin/2 during the step, its
#: peculiar path over the step taken as SPEED_MARGIN times the collisionless flight's.  A
#: collision that speeds a sphere up past skin/2 is caught by ``could_have_missed`` instead;
#: measured at phi = 0.15, St = 5, skin = a (CPU s per strain unit, steps redone of 84):
#: 0 -> 0.27 s, 51; 0.5 -> 0.30 s, 33; 1 -> 0.12 s, 0; 1.5 -> 0.19 s, 0; 2 -> 0.18 s, 43 (before
#: the check existed).
SPEED_MARGIN = 1.0


@numba.njit(cache=True)
def step_growth(vel, pos, p, dt, gam, yc):
    """Bound on sphere p's peculiar path over a collisionless flight of duration dt."""
    w = vel[p, 0] - gam * (pos[p, 1] - yc)
    vy, vz = vel[p, 1], vel[p, 2]
    wmax = abs(w) + abs(gam * vy) * dt
    return dt * math.sqrt(wmax * wmax + vy * vy + vz * vz)


@numba.njit(cache=True)
def largest_two_sum(path, built, t, half_shear):
    """b_1 + b_2 of the two largest b_p = path_p + half_shear (t - t_p) (b_1 alone for N = 1)."""
    b1 = 0.0
    b2 = 0.0
    for p in range(path.size):
        b = path[p] + half_shear * (t - built[p])
        if b > b1:
            b2 = b1
            b1 = b
        elif b > b2:
            b2 = b
    return b1 + b2


@numba.njit(cache=True)
def _remove(nb, count, q, p):
    """Drop p from q's list (order is not kept)."""
    for k in range(count[q]):
        if nb[q, k] == p:
            count[q] -= 1
            nb[q, k] = nb[q, count[q]]
            return


@numba.njit(cache=True)
def _append(nb, count, p, q):
    """Add q to p's list, doubling the capacity when full; returns the (possibly new) array."""
    if count[p] == nb.shape[1]:
        bigger = np.empty((nb.shape[0], 2 * nb.shape[1]), dtype=np.int64)
        bigger[:, : nb.shape[1]] = nb
        nb = bigger
    nb[p, count[p]] = q
    count[p] += 1
    return nb


@numba.njit(cache=True)
def relist(pos, which, nb, count, cutoff, lx, ly, lz, offset, periodic_y, nx, ny, nz):
    """Re-list the spheres ``which`` (M,) at their current positions pos (N,3, wrapped).

    Each listed sphere's old partners forget it, then a cell search finds all spheres within
    ``cutoff`` (minimum image, Lees-Edwards offset ``offset``).  A pair of two re-listed spheres
    is decided by the first of them searched.  Returns the partner array (grown if needed).
    """
    n = pos.shape[0]
    stage = np.zeros(n, dtype=np.int8)  # 0 keeps its list, 1 to be searched, 2 searched
    for a in range(which.size):
        stage[which[a]] = 1
    if which.size == n:
        count[:] = 0
    else:
        for a in range(which.size):
            p = which[a]
            for k in range(count[p]):
                q = nb[p, k]
                if stage[q] == 0:
                    _remove(nb, count, q, p)
            count[p] = 0
    hx, hy, hz = lx / nx, ly / ny, lz / nz
    _, start, members = bin_particles(pos, hx, hy, hz, nx, ny, nz)
    distinct = distinct_neighbours(nx, ny, nz, periodic_y)
    buf = np.empty(64, dtype=np.int64)
    cut2 = cutoff * cutoff
    for a in range(which.size):
        p = which[a]
        xp, yp, zp = pos[p, 0], pos[p, 1], pos[p, 2]
        m = cell_neighbours(cell_of(xp, hx, nx), cell_of(yp, hy, ny), cell_of(zp, hz, nz),
                            nx, ny, nz, hx, offset, periodic_y, distinct, buf)
        for k in range(m):
            c = buf[k]
            for b in range(start[c], start[c + 1]):
                q = members[b]
                if q == p or stage[q] == 2:
                    continue  # q's own search decided this pair
                dx, dy, dz = min_image(xp - pos[q, 0], yp - pos[q, 1], zp - pos[q, 2], lx, ly, lz, offset, periodic_y)
                if dx * dx + dy * dy + dz * dz < cut2:
                    nb = _append(nb, count, p, q)
                    nb = _append(nb, count, q, p)
        stage[p] = 2
    return nb


@numba.njit(cache=True)
def due(pos, vel, path, built, t, dt, half_shear, half_skin, gam, yc, margin):
    """Spheres whose bound b_p could reach half the skin during the next step (M,) int64."""
    n = pos.shape[0]
    out = np.empty(n, dtype=np.int64)
    m = 0
    for p in range(n):
        b = path[p] + half_shear * (t + dt - built[p]) + margin * step_growth(vel, pos, p, dt, gam, yc)
        if b >= half_skin:
            out[m] = p
            m += 1
    return out[:m]


@numba.njit(cache=True)
def past(path, built, t, half_shear, limit):
    """Spheres whose bound b_p at time t is at least ``limit`` (M,) int64."""
    out = np.empty(path.size, dtype=np.int64)
    m = 0
    for p in range(path.size):
        if path[p] + half_shear * (t - built[p]) >= limit:
            out[m] = p
            m += 1
    return out[:m]


@numba.njit(cache=True)
def could_have_missed(pos, which, nb, count, growth, radii, gmax, shear_step, skin,
                      lx, ly, lz, offset, periodic_y, nx, ny, nz):
    """Whether a sphere of ``which`` (M,) may have met an unlisted sphere during the last step.

    pos (N,3): wrapped positions at the end of the step (Lees-Edwards offset ``offset``);
    growth (N,): each sphere's peculiar path bound over the step; shear_step = |gamma| R dt.
    A pair i, j that overlapped at some time in the step is, at its end, closer than
    a_i + a_j + growth_i + growth_j + shear_step, provided it stayed within R meanwhile, which
    holds when growth_i + growth_j + shear_step < skin.  True if that proviso fails for a sphere
    of ``which`` or an unlisted sphere is that close to it.
    """
    hx, hy, hz = lx / nx, ly / ny, lz / nz
    _, start, members = bin_particles(pos, hx, hy, hz, nx, ny, nz)
    distinct = distinct_neighbours(nx, ny, nz, periodic_y)
    buf = np.empty(64, dtype=np.int64)
    for a in range(which.size):
        i = which[a]
        if growth[i] + gmax + shear_step >= skin:
            return True
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        m = cell_neighbours(cell_of(xi, hx, nx), cell_of(yi, hy, ny), cell_of(zi, hz, nz),
                            nx, ny, nz, hx, offset, periodic_y, distinct, buf)
        for k in range(m):
            c = buf[k]
            for b in range(start[c], start[c + 1]):
                j = members[b]
                if j == i:
                    continue
                reach = radii[i] + radii[j] + growth[i] + growth[j] + shear_step
                dx, dy, dz = min_image(xi - pos[j, 0], yi - pos[j, 1], zi - pos[j, 2], lx, ly, lz, offset, periodic_y)
                if dx * dx + dy * dy + dz * dz >= reach * reach:
                    continue
                listed = False
                for q in range(count[i]):
                    if nb[i, q] == j:
                        listed = True
                        break
                if not listed:
                    return True
    return False


class VerletLists:
    """Per-sphere candidate partners of a DPS run and the bounds that prove they cover all contacts.

    domain: the run's PeriodicBox or CouetteSlab; radii (N,); mode "cells" (lists within the
    cutoff) or "all" (every pair, never re-listed: for tests).  After ``build`` or ``refresh``
    the kernels read ``nb`` (N, cap) and ``count`` (N,) and add path lengths to ``path`` (N,).
    """

    def __init__(self, domain, radii: np.ndarray, mode: str) -> None:
        self.domain = domain
        self.radii = radii
        self.mode = mode
        self.builds = 0  # full builds
        self.relisted = 0  # spheres re-listed one by one
        n = radii.size
        self.path = np.zeros(n)
        self.built = np.zeros(n)
        self.count = np.zeros(n, dtype=np.int64)
        self.nb = np.zeros((n, 8), dtype=np.int64)
        self.covers_all = False
        self.speed_margin = SPEED_MARGIN

    def _geometry(self, skin: float) -> None:
        self.cutoff = 2.0 * float(self.radii.max()) + skin
        self.skin = skin
        self.half_shear = 0.5 * abs(self.domain.shear_rate) * self.cutoff
        half = 0.5 * np.asarray(self.domain.size)[[0, 2] if self.domain.walls else [0, 1, 2]]
        self.covers_all = self.mode == "all" or not self.cutoff < half.min()
        self.cells = cell_counts(self.domain, self.cutoff, self.radii.size)

    def build(self, positions: np.ndarray, offset: float, time: float, skin: float) -> None:
        """Lists of every sphere at ``time`` (positions (N,3) wrapped, LE offset)."""
        self._geometry(skin)
        n = self.radii.size
        self.builds += 1
        self.path[:] = 0.0
        self.built[:] = time
        if self.covers_all:
            self.nb = np.empty((n, max(n - 1, 1)), dtype=np.int64)
            for p in range(n):
                self.nb[p, : n - 1] = np.delete(np.arange(n), p)
            self.count[:] = n - 1
            return
        self._relist(positions, offset, np.arange(n, dtype=np.int64))

    def _relist(self, positions: np.ndarray, offset: float, which: np.ndarray) -> None:
        lx, ly, lz = (float(s) for s in self.domain.size)
        nx, ny, nz = self.cells
        self.nb = relist(positions, which, self.nb, self.count, self.cutoff, lx, ly, lz, float(offset),
                         not self.domain.walls, nx, ny, nz)

    def refresh(self, positions: np.ndarray, velocities: np.ndarray, offset: float, time: float, dt: float) -> int:
        """Re-list the spheres that could pass half the skin in the next step; returns how many."""
        if self.covers_all:
            return 0
        gam = float(self.domain.shear_rate)
        which = due(positions, velocities, self.path, self.built, time, dt, self.half_shear, 0.5 * self.skin,
                    gam, 0.5 * float(self.domain.size[1]), self.speed_margin)
        self.relist_at(positions, offset, time, which)
        return int(which.size)

    def relist_at(self, positions: np.ndarray, offset: float, time: float, which: np.ndarray) -> None:
        """Re-list the spheres ``which`` (M,) at ``time``: their bounds restart from zero."""
        if which.size == 0:
            return
        self._relist(positions, offset, which)
        self.path[which] = 0.0
        self.built[which] = time
        self.relisted += int(which.size)

    def covers(self, time: float) -> bool:
        """True if no pair outside the lists can have touched by ``time`` (b_1 + b_2 < skin)."""
        return self.covers_all or largest_two_sum(self.path, self.built, time, self.half_shear) < self.skin

    def step_is_safe(self, positions: np.ndarray, offset: float, time: float, dt: float,
                     path_before: np.ndarray) -> bool:
        """True if no pair outside the lists can have touched during the step that ended at ``time``.

        ``covers`` proves it for the whole run so far; when it fails (a sphere sped up by a
        collision passed half the skin), ``could_have_missed`` checks the step itself around
        the spheres whose bound reached skin/2 (at least one of each pair the bound no longer
        proves).  positions (N,3) and offset at ``time``; path_before (N,): ``path`` before the step.
        """
        if self.covers(time):
            return True
        suspects = past(self.path, self.built, time, self.half_shear, 0.5 * self.skin)
        growth = self.path - path_before
        lx, ly, lz = (float(s) for s in self.domain.size)
        nx, ny, nz = self.cells
        shear_step = 2.0 * self.half_shear * dt
        return not could_have_missed(positions, suspects, self.nb, self.count, growth, self.radii,
                                     float(growth.max()), shear_step, self.skin, lx, ly, lz, float(offset),
                                     not self.domain.walls, nx, ny, nz)

    def offenders(self, time: float, time_now: float) -> np.ndarray:
        """Spheres to re-list at ``time_now`` after a step to ``time`` that was not safe.

        Those not re-listed at ``time_now`` whose bound reached min(skin/2, skin - b_1), b_1 the
        largest bound: each pair whose bounds add up to the skin has at least one of them.  Empty
        when the offending pairs were all re-listed at ``time_now`` (one step outruns the skin).
        """
        bounds = self.path + self.half_shear * (time - self.built)
        limit = min(0.5 * self.skin, self.skin - float(bounds.max()))
        hit = past(self.path, self.built, time, self.half_shear, limit)
        return hit[self.built[hit] < time_now]
