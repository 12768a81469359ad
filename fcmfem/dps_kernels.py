"""Numba kernels of the DPS (``dps.py``): exact drag flights, contact prediction by conservative
advancement, the event heap and one event-driven time step.  See ``dps.py`` for the method.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .cells import wrap_point_xz
from .restitution import MIN_EVENT_RESTITUTION

#: Contacts are resolved to |r|^2 - sigma^2 <= _CONTACT_TOL sigma^2 (a gap of 5e-13 sigma).
_CONTACT_TOL = 1e-12
#: Conservative-advancement iterations allowed per pair prediction (quadratic convergence
#: needs a handful; near-grazing contacts converge linearly and may need more).
_MAX_ITER = 400

# ----------------------------------------------------------------------------------------
# Exact flights (numba)
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _flight_factors(t, inv_tau):
    """(E, t phi1, t^2 phi2, t^2 psi) of a flight of duration t, h = t inv_tau (see module doc).

    phi1 = (1 - e^-h)/h, phi2 = (h - 1 + e^-h)/h^2, psi = (1 - e^-h - h e^-h)/h^2.
    """
    h = t * inv_tau
    e = math.exp(-h)
    if h >= 0.5:
        return e, t * (1.0 - e) / h, t * t * (h - 1.0 + e) / (h * h), t * t * (1.0 - e - h * e) / (h * h)
    # the closed forms cancel catastrophically as h -> 0 (no drag): sum their Taylor series,
    # phi1 = sum (-h)^k/(k+1)!, phi2 = sum (-h)^k/(k+2)!, psi = sum (-h)^k (k+1)/(k+2)!
    p1 = 0.0
    p2 = 0.0
    ps = 0.0
    term = 0.5  # (-h)^k / (k+2)!
    for k in range(24):
        p2 += term
        p1 += term * (k + 2)
        ps += term * (k + 1)
        term *= -h / (k + 3)
        if abs(term) * (k + 3) < 1e-17:
            break
    return e, t * p1, t * t * p2, t * t * ps


@numba.njit(cache=True)
def flight_and_slip(x0, y0, z0, vx0, vy0, vz0, t, inv_tau, gam, yc):
    """State after an exact drag flight of duration t in u = gam (y - yc) e_x, (x, y, z, vx, vy, vz),
    and the flight's x-displacement relative to the fluid int (v_x - u(y)) dt = w0 t phi1 - gam vy0 t^2 psi."""
    e, s1, s2, s3 = _flight_factors(t, inv_tau)
    w0 = vx0 - gam * (y0 - yc)
    y = y0 + vy0 * s1
    z = z0 + vz0 * s1
    x = x0 + gam * ((y0 - yc) * t + vy0 * s2) + w0 * s1 - gam * vy0 * s3
    vx = gam * (y - yc) + e * (w0 - gam * vy0 * t)
    return x, y, z, vx, vy0 * e, vz0 * e, w0 * s1 - gam * vy0 * s3


@numba.njit(cache=True)
def flight(x0, y0, z0, vx0, vy0, vz0, t, inv_tau, gam, yc):
    """State after an exact drag flight of duration t in u = gam (y - yc) e_x: (x, y, z, vx, vy, vz)."""
    x, y, z, vx, vy, vz, _ = flight_and_slip(x0, y0, z0, vx0, vy0, vz0, t, inv_tau, gam, yc)
    return x, y, z, vx, vy, vz


@numba.njit(cache=True)
def _peculiar_path_bound(vy0, w0, vz0, t, gam):
    """Upper bound on the length of the peculiar path int |v - u| over a flight of duration t."""
    wmax = abs(w0) + abs(gam * vy0) * t
    return t * math.sqrt(wmax * wmax + vy0 * vy0 + vz0 * vz0)


@numba.njit(cache=True)
def _state_at(pos, vel, loc_t, p, t, inv_tau, gam, yc):
    """State of particle p at step-local time t, from its last update at loc_t[p] (inv_tau (N,))."""
    return flight(pos[p, 0], pos[p, 1], pos[p, 2], vel[p, 0], vel[p, 1], vel[p, 2],
                   t - loc_t[p], inv_tau[p], gam, yc)


@numba.njit(cache=True)
def _advance(pos, vel, loc_t, path, disp, nonaffine, p, t, inv_tau, gam, yc):
    """Move particle p to step-local time t along its exact flight (in place; inv_tau (N,)).

    nonaffine[p] gains the flight's x-displacement relative to the fluid, int (v_x - u(y)) dt
    = w0 tau_p (1 - E) - gamma v_y0 t^2 psi (the slip terms of the closed form, module doc).
    """
    dt = t - loc_t[p]
    if dt <= 0.0:
        return
    w0 = vel[p, 0] - gam * (pos[p, 1] - yc)
    path[p] += _peculiar_path_bound(vel[p, 1], w0, vel[p, 2], dt, gam)
    x, y, z, vx, vy, vz, slip = flight_and_slip(pos[p, 0], pos[p, 1], pos[p, 2], vel[p, 0], vel[p, 1], vel[p, 2],
                                                 dt, inv_tau[p], gam, yc)
    nonaffine[p] += slip
    disp[p, 0] += x - pos[p, 0]
    disp[p, 1] += y - pos[p, 1]
    disp[p, 2] += z - pos[p, 2]
    pos[p, 0] = x
    pos[p, 1] = y
    pos[p, 2] = z
    vel[p, 0] = vx
    vel[p, 1] = vy
    vel[p, 2] = vz
    loc_t[p] = t


@numba.njit(cache=True)
def _image(dx, dy, dz, lx, ly, lz, offset, periodic_y):
    """Minimum image of the separation (dx, dy, dz) = x_j - x_i, as particles.PeriodicBox does.

    Returns (dx, dy, dz, n): n is the y image index (the partner image sits n Ly higher, shifted
    by n offset in x and moving n gamma Ly faster).
    """
    n = 0.0
    if periodic_y:
        n = -math.floor(dy / ly + 0.5)
        dy += n * ly
        dx += n * offset
    dx -= lx * math.floor(dx / lx + 0.5)
    dz -= lz * math.floor(dz / lz + 0.5)
    return dx, dy, dz, n


@numba.njit(cache=True)
def _relative(pos, vel, loc_t, i, j, t, inv_tau, gam, yc, lx, ly, lz, offset_t, periodic_y):
    """Relative position r = x_j - x_i (minimum image) and velocity g at step-local time t (inv_tau (N,))."""
    xi, yi, zi, vxi, vyi, vzi = _state_at(pos, vel, loc_t, i, t, inv_tau, gam, yc)
    xj, yj, zj, vxj, vyj, vzj = _state_at(pos, vel, loc_t, j, t, inv_tau, gam, yc)
    rx, ry, rz, n = _image(xj - xi, yj - yi, zj - zi, lx, ly, lz, offset_t, periodic_y)
    return rx, ry, rz, vxj - vxi + n * gam * ly, vyj - vyi, vzj - vzi


@numba.njit(cache=True)
def _first_contact(rx, ry, rz, gx, gy, gz, sigma, horizon, inv_tau, gam):
    """First time in [0, horizon] at which |r(t)| = sigma, or inf (conservative advancement).

    r, g: relative position and velocity at time 0, following the relative drag flight
    (the ODE with u = gam r_y e_x).  A contact counts only while approaching (f' < 0).
    """
    s2 = sigma * sigma
    tol = _CONTACT_TOL * s2
    w0 = gx - gam * ry
    wmax = abs(w0) + abs(gam * gy) * horizon
    gxmax = abs(gam) * (abs(ry) + abs(gy) * horizon) + wmax
    vmax = math.sqrt(gxmax * gxmax + gy * gy + gz * gz)
    rmax = math.sqrt(rx * rx + ry * ry + rz * rz) + vmax * horizon
    amax = inv_tau * math.sqrt(wmax * wmax + gy * gy + gz * gz)
    r0 = math.sqrt(rx * rx + ry * ry + rz * rz)
    if r0 - sigma > vmax * horizon:
        # too far apart to meet within the horizon (most candidate pairs of a step)
        return np.inf
    m = 2.0 * rmax * amax  # -f'' <= m on [0, horizon]
    t = 0.0
    for _ in range(_MAX_ITER):
        x, y, z, ux, uy, uz = flight(rx, ry, rz, gx, gy, gz, t, inv_tau, gam, 0.0)
        d = _safe_step(x * x + y * y + z * z - s2, 2.0 * (x * ux + y * uy + z * uz), m, tol)
        if d == 0.0:
            return t
        t = _advanced(t, d, horizon)
        if t > horizon:
            return np.inf
    x, y, z, ux, uy, uz = flight(rx, ry, rz, gx, gy, gz, t, inv_tau, gam, 0.0)
    return t if _grazing_contact(x, y, z, ux, uy, uz, s2) else np.inf


@numba.njit(cache=True)
def _advanced(t, d, horizon):
    """t after a conservative-advancement step d, at least 1e-15 horizon so that a grazing
    approach (d -> 0 without contact) still moves on."""
    return t + max(d, 1e-15 * horizon)


@numba.njit(cache=True)
def _grazing_contact(x, y, z, ux, uy, uz, s2):
    """After _MAX_ITER steps of a near-grazing approach that did not converge: contact if the
    separation (x, y, z) is within 1e-8 of sigma^2 = s2 and still closing at (ux, uy, uz)."""
    return x * x + y * y + z * z - s2 < 1e-8 * s2 and x * ux + y * uy + z * uz < 0.0


@numba.njit(cache=True)
def _safe_step(f, fp, m, tol):
    """One conservative-advancement step from a point where f = |r|^2 - sigma^2 and f' = df/dt,
    with -f'' <= m ahead: 0 for a contact here (f <= tol while approaching), inf when f never
    returns to 0 (m = 0 and separating), else the step d at which the lower bound
    f + f' d - m d^2 / 2 first vanishes (it never passes the first root of f).
    """
    if f <= tol:
        if fp < 0.0:
            return 0.0
        # in contact and separating: the lower bound f' d - m d^2 / 2 stays positive until 2 f'/m
        if m == 0.0:
            return np.inf
        return 2.0 * fp / m
    if fp <= 0.0:
        return 2.0 * f / (math.sqrt(fp * fp + 2.0 * m * f) - fp)
    if m == 0.0:
        return np.inf
    return (math.sqrt(fp * fp + 2.0 * m * f) + fp) / m


@numba.njit(cache=True)
def _paths_relative(si, sj, rx, ry, rz, shift, t, inv_tau_i, inv_tau_j, gam, yc):
    """r = x_j - x_i and g = v_j - v_i after time t of the two separate flights from states si, sj
    (6-tuples x, y, z, vx, vy, vz); r starts at (rx, ry, rz), the image of j chosen at the start,
    which moves ``shift`` (n gamma Ly) faster in x than j itself."""
    xi, yi, zi, vxi, vyi, vzi = flight(si[0], si[1], si[2], si[3], si[4], si[5], t, inv_tau_i, gam, yc)
    xj, yj, zj, vxj, vyj, vzj = flight(sj[0], sj[1], sj[2], sj[3], sj[4], sj[5], t, inv_tau_j, gam, yc)
    return (rx + (xj - sj[0]) - (xi - si[0]) + shift * t, ry + (yj - sj[1]) - (yi - si[1]),
            rz + (zj - sj[2]) - (zi - si[2]), vxj - vxi + shift, vyj - vyi, vzj - vzi)


@numba.njit(cache=True)
def _first_contact_paths(pos, vel, loc_t, i, j, t0, sigma, horizon, inv_tau, gam, yc,
                         lx, ly, lz, offset_t, periodic_y):
    """First time in [0, horizon] after step-local t0 at which spheres i and j of different
    relaxation times touch while approaching, or inf.

    With tau_i != tau_j the separation does not follow one drag flight: it is the difference of
    the two exact flights (``_paths_relative``).  The advancement is ``_first_contact``'s with
    bounds for two paths: |r''| <= |a_i| + |a_j|, |a_p| = |v_p - u|/tau_p with the slip
    |w_p| <= |w_p0| + |gamma v_py0| t and |v_py|, |v_pz| decaying, so -f'' <= 2 R (|a_i| + |a_j|).
    """
    si = _state_at(pos, vel, loc_t, i, t0, inv_tau, gam, yc)
    sj = _state_at(pos, vel, loc_t, j, t0, inv_tau, gam, yc)
    rx, ry, rz, n = _image(sj[0] - si[0], sj[1] - si[1], sj[2] - si[2], lx, ly, lz, offset_t, periodic_y)
    shift = n * gam * ly
    ti, tj = inv_tau[i], inv_tau[j]
    s2 = sigma * sigma
    wi = abs(si[3] - gam * (si[1] - yc)) + abs(gam * si[4]) * horizon
    wj = abs(sj[3] - gam * (sj[1] - yc)) + abs(gam * sj[4]) * horizon
    gymax = abs(si[4]) + abs(sj[4])
    gzmax = abs(si[5]) + abs(sj[5])
    gxmax = abs(gam) * (abs(ry) + gymax * horizon) + wi + wj
    vmax = math.sqrt(gxmax * gxmax + gymax * gymax + gzmax * gzmax)
    r0 = math.sqrt(rx * rx + ry * ry + rz * rz)
    if r0 - sigma > vmax * horizon:
        return np.inf
    amax = (ti * math.sqrt(wi * wi + si[4] * si[4] + si[5] * si[5])
            + tj * math.sqrt(wj * wj + sj[4] * sj[4] + sj[5] * sj[5]))
    m = 2.0 * (r0 + vmax * horizon) * amax  # -f'' <= m on [0, horizon]
    t = 0.0
    for _ in range(_MAX_ITER):
        x, y, z, ux, uy, uz = _paths_relative(si, sj, rx, ry, rz, shift, t, ti, tj, gam, yc)
        d = _safe_step(x * x + y * y + z * z - s2, 2.0 * (x * ux + y * uy + z * uz), m, _CONTACT_TOL * s2)
        if d == 0.0:
            return t
        t = _advanced(t, d, horizon)
        if t > horizon:
            return np.inf
    x, y, z, ux, uy, uz = _paths_relative(si, sj, rx, ry, rz, shift, t, ti, tj, gam, yc)
    return t if _grazing_contact(x, y, z, ux, uy, uz, s2) else np.inf


@numba.njit(cache=True)
def _wall_contact(y0, vy0, radius, ly, horizon, inv_tau):
    """First time in [0, horizon] a sphere touches a wall while moving into it: (t, wall) or (inf, 0).

    y(t) = y0 + vy0 tau_p (1 - exp(-t/tau_p)) is monotone, so the contact time is explicit.
    wall = -1 for y = 0, -2 for y = Ly.
    """
    if vy0 < 0.0:
        s = (radius - y0) / vy0
        wall = -1
    elif vy0 > 0.0:
        s = (ly - radius - y0) / vy0
        wall = -2
    else:
        return np.inf, 0
    if s <= 0.0:
        return 0.0, wall
    if inv_tau == 0.0:
        t = s
    else:
        arg = s * inv_tau
        if arg >= 1.0:
            return np.inf, 0
        t = -math.log1p(-arg) / inv_tau
    if t > horizon:
        return np.inf, 0
    return t, wall


# ----------------------------------------------------------------------------------------
# Event queue (binary min-heap on time; payload i, j, count_i, count_j)
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _heap_push(ht, hp, size, t, i, j, ci, cj):
    """Insert an event; returns the new size (the caller guarantees capacity)."""
    k = size
    while k > 0:
        parent = (k - 1) >> 1
        if ht[parent] <= t:
            break
        ht[k] = ht[parent]
        hp[k, :] = hp[parent, :]
        k = parent
    ht[k] = t
    hp[k, 0] = i
    hp[k, 1] = j
    hp[k, 2] = ci
    hp[k, 3] = cj
    return size + 1


@numba.njit(cache=True)
def _heap_pop(ht, hp, size):
    """Remove the earliest event; returns (t, i, j, ci, cj, new size)."""
    t, i, j, ci, cj = ht[0], hp[0, 0], hp[0, 1], hp[0, 2], hp[0, 3]
    size -= 1
    lt = ht[size]
    l0, l1, l2, l3 = hp[size, 0], hp[size, 1], hp[size, 2], hp[size, 3]
    k = 0
    while True:
        c = 2 * k + 1
        if c >= size:
            break
        if c + 1 < size and ht[c + 1] < ht[c]:
            c += 1
        if ht[c] >= lt:
            break
        ht[k] = ht[c]
        hp[k, :] = hp[c, :]
        k = c
    if size > 0:
        ht[k] = lt
        hp[k, 0] = l0
        hp[k, 1] = l1
        hp[k, 2] = l2
        hp[k, 3] = l3
    return t, i, j, ci, cj, size


@numba.njit(cache=True)
def _heap_grow(ht, hp):
    nt = np.empty(2 * ht.size)
    npay = np.empty((2 * ht.size, 4), dtype=np.int64)
    nt[: ht.size] = ht
    npay[: ht.size] = hp
    return nt, npay


# ----------------------------------------------------------------------------------------
# One time step (numba)
# ----------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _predict_partners(p, t, dt, pos, vel, loc_t, radii, cnt, nb, nb_count, skip,
                      inv_tau, gam, yc, lx, ly, lz, offset0, periodic_y, walls, ht, hp, size):
    """Queue the first contacts of particle p (with its neighbours and the walls) after time t."""
    offset_t = offset0 + gam * ly * t
    horizon = dt - t
    for k in range(nb_count[p]):
        q = nb[p, k]
        if q == skip:
            continue
        # one tau_p: the relative drag flight; two: both flights (branching here keeps the
        # common case inlined: a helper holding both branches cost 12% of a monodisperse run)
        if inv_tau[p] == inv_tau[q]:
            rx, ry, rz, gx, gy, gz = _relative(pos, vel, loc_t, p, q, t, inv_tau, gam, yc,
                                               lx, ly, lz, offset_t, periodic_y)
            tc = _first_contact(rx, ry, rz, gx, gy, gz, radii[p] + radii[q], horizon, inv_tau[p], gam)
        else:
            tc = _first_contact_paths(pos, vel, loc_t, p, q, t, radii[p] + radii[q], horizon, inv_tau, gam, yc,
                                      lx, ly, lz, offset_t, periodic_y)
        if tc <= horizon:
            if size == ht.size:
                ht, hp = _heap_grow(ht, hp)
            size = _heap_push(ht, hp, size, t + tc, p, q, cnt[p], cnt[q])
    if walls:
        x, y, z, vx, vy, vz = _state_at(pos, vel, loc_t, p, t, inv_tau, gam, yc)
        tw, wall = _wall_contact(y, vy, radii[p], ly, horizon, inv_tau[p])
        if tw <= horizon:
            if size == ht.size:
                ht, hp = _heap_grow(ht, hp)
            size = _heap_push(ht, hp, size, t + tw, p, wall, cnt[p], 0)
    return ht, hp, size


@numba.njit(cache=True)
def impact_restitution(speed, e0, scale, v_el, rest_acc, rest_hist, row):
    """Restitution of one impact at normal speed ``speed`` > 0, recorded in row ``row`` (0: pairs,
    1: walls) of rest_acc (2,4: count, sum e, sum e^2 of the impacts at or above v_el; the
    elastic TC impacts below it) and rest_hist (2,K: the histogram of those e on [0, 1]).

    e = e0 for scale = 0 (constant restitution), else e0 exp(-scale/speed) (eq 3-100 with
    scale = 6 pi mu beta a*^2/m*, ``restitution.speed_scale``) floored at MIN_EVENT_RESTITUTION.
    Impacts slower than v_el rebound elastically (the TC model of Luding & McNamara 1998): an
    inelastic pair pressed together by the shear would otherwise collide ever faster, without
    end (inelastic collapse; at e = 0 after its first contact).
    """
    if speed < v_el:
        rest_acc[row, 3] += 1.0
        return 1.0
    if scale == 0.0:
        e = e0
    else:
        e = max(e0 * math.exp(-scale / speed), MIN_EVENT_RESTITUTION)
    rest_acc[row, 0] += 1.0
    rest_acc[row, 1] += e
    rest_acc[row, 2] += e * e
    nbins = rest_hist.shape[1]
    rest_hist[row, min(int(e * nbins), nbins - 1)] += 1.0
    return e


@numba.njit(cache=True)
def _collide_pair(pos, vel, mass, radii, i, j, e, beta_visc, v_el, gam, lx, ly, lz, offset_t, periodic_y,
                  virial, rest_acc, rest_hist):
    """Hard-sphere rebound of i and j at contact (corrected eq 3-40); adds r (x) J to virial (3,3).

    The restitution is ``impact_restitution`` of the normal relative speed before the impact,
    with e the constant restitution (or e_max) and the impact law's speed scale beta_visc a*^2/m*
    (beta_visc = 6 pi mu beta; 0: constant e).  Returns False if the pair is not approaching
    (nothing is done).
    """
    rx, ry, rz, n = _image(pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2],
                           lx, ly, lz, offset_t, periodic_y)
    r = math.sqrt(rx * rx + ry * ry + rz * rz)
    kx, ky, kz = rx / r, ry / r, rz / r
    gn = ((vel[j, 0] + n * gam * ly - vel[i, 0]) * kx + (vel[j, 1] - vel[i, 1]) * ky
          + (vel[j, 2] - vel[i, 2]) * kz)
    if gn >= 0.0:
        return False
    mu = mass[i] * mass[j] / (mass[i] + mass[j])
    scale = 0.0
    if beta_visc != 0.0:
        a_red = radii[i] * radii[j] / (radii[i] + radii[j])
        scale = beta_visc * a_red * a_red / mu
    e = impact_restitution(-gn, e, scale, v_el, rest_acc, rest_hist, 0)
    jn = -(1.0 + e) * mu * gn  # impulse on j along +k (> 0)
    jx, jy, jz = jn * kx, jn * ky, jn * kz
    vel[j, 0] += jx / mass[j]
    vel[j, 1] += jy / mass[j]
    vel[j, 2] += jz / mass[j]
    vel[i, 0] -= jx / mass[i]
    vel[i, 1] -= jy / mass[i]
    vel[i, 2] -= jz / mass[i]
    r3 = (rx, ry, rz)
    j3 = (jx, jy, jz)
    for a in range(3):
        for b in range(3):
            virial[a, b] += r3[a] * j3[b]
    return True


@numba.njit(cache=True)
def step_kernel(pos, vel, radii, mass, nb, nb_count, dt, inv_tau, gam,
                 lx, ly, lz, offset0, walls, e_pp, e_pw, v_el, path, disp, nonaffine, virial, wall_impulse,
                 log_t, log_i, log_j, record, max_events, beta_visc, rest_acc, rest_hist):
    """Advance all particles by dt with every collision in order; positions are wrapped at the end.

    nb (N, cap), nb_count (N,): each particle's candidate partners (a symmetric list,
    ``dps_lists``).  inv_tau (N,): each sphere's 1/tau_p (0: no drag).  pos, vel (N,3) in place; path (N,)
    gains peculiar path-length bounds, disp (N,3) the unwrapped displacements, nonaffine (N,) the
    x-displacements relative to the fluid (``_advance``); virial (3,3) gains sum r (x) J, wall_impulse (2,3) the impulses given to the
    walls.  beta_visc = 6 pi mu beta of the impact-velocity restitution (eq 3-100; 0: constant
    e_pp, e_pw), whose impacts are counted in rest_acc (2,4) and rest_hist (2,K)
    (``impact_restitution``).  Returns (collisions, wall collisions, log arrays, log size,
    status) with status 0 ok, 1 too many events.
    """
    n = pos.shape[0]
    yc = 0.5 * ly
    periodic_y = not walls
    loc_t = np.zeros(n)
    cnt = np.zeros(n, dtype=np.int64)
    cap = 64 + 4 * n
    ht = np.empty(cap)
    hp = np.empty((cap, 4), dtype=np.int64)
    size = 0
    for i in range(n):
        for k in range(nb_count[i]):
            j = nb[i, k]
            if j < i:
                continue  # each pair once, as (i, j) with i < j
            if inv_tau[i] == inv_tau[j]:  # as in _predict_partners
                rx, ry, rz, gx, gy, gz = _relative(pos, vel, loc_t, i, j, 0.0, inv_tau, gam, yc,
                                                   lx, ly, lz, offset0, periodic_y)
                tc = _first_contact(rx, ry, rz, gx, gy, gz, radii[i] + radii[j], dt, inv_tau[i], gam)
            else:
                tc = _first_contact_paths(pos, vel, loc_t, i, j, 0.0, radii[i] + radii[j], dt, inv_tau, gam, yc,
                                          lx, ly, lz, offset0, periodic_y)
            if tc <= dt:
                if size == ht.size:
                    ht, hp = _heap_grow(ht, hp)
                size = _heap_push(ht, hp, size, tc, i, j, 0, 0)
    if walls:
        for p in range(n):
            tw, wall = _wall_contact(pos[p, 1], vel[p, 1], radii[p], ly, dt, inv_tau[p])
            if tw <= dt:
                if size == ht.size:
                    ht, hp = _heap_grow(ht, hp)
                size = _heap_push(ht, hp, size, tw, p, wall, 0, 0)
    ncoll = 0
    nwall = 0
    nlog = 0
    events = 0
    status = 0
    while size > 0:
        t, i, j, ci, cj, size = _heap_pop(ht, hp, size)
        if cnt[i] != ci or (j >= 0 and cnt[j] != cj):
            continue
        events += 1
        if events > max_events:
            status = 1
            break
        _advance(pos, vel, loc_t, path, disp, nonaffine, i, t, inv_tau, gam, yc)
        if j >= 0:
            _advance(pos, vel, loc_t, path, disp, nonaffine, j, t, inv_tau, gam, yc)
            if not _collide_pair(pos, vel, mass, radii, i, j, e_pp, beta_visc, v_el, gam, lx, ly, lz,
                                 offset0 + gam * ly * t, periodic_y, virial, rest_acc, rest_hist):
                continue
            cnt[j] += 1
            ncoll += 1
        else:
            w = -1 - j
            # the walls move along x only: the impact speed is |v_y|; a* = a, m* = m (eq 3-101)
            e_w = impact_restitution(abs(vel[i, 1]), e_pw, beta_visc * radii[i] * radii[i] / mass[i], v_el,
                                     rest_acc, rest_hist, 1)
            dv = -(1.0 + e_w) * vel[i, 1]
            vel[i, 1] += dv
            wall_impulse[w, 1] -= mass[i] * dv
            nwall += 1
        cnt[i] += 1
        if record:
            if nlog == log_t.size:
                log_t = np.concatenate((log_t, np.empty(log_t.size + 16)))
                log_i = np.concatenate((log_i, np.empty(log_i.size + 16, dtype=np.int64)))
                log_j = np.concatenate((log_j, np.empty(log_j.size + 16, dtype=np.int64)))
            log_t[nlog] = t
            log_i[nlog] = min(i, j) if j >= 0 else i
            log_j[nlog] = max(i, j) if j >= 0 else j
            nlog += 1
        ht, hp, size = _predict_partners(i, t, dt, pos, vel, loc_t, radii, cnt, nb, nb_count, -1,
                                         inv_tau, gam, yc, lx, ly, lz, offset0, periodic_y, walls,
                                         ht, hp, size)
        if j >= 0:
            ht, hp, size = _predict_partners(j, t, dt, pos, vel, loc_t, radii, cnt, nb, nb_count, i,
                                             inv_tau, gam, yc, lx, ly, lz, offset0, periodic_y, walls,
                                             ht, hp, size)
    for p in range(n):
        _advance(pos, vel, loc_t, path, disp, nonaffine, p, dt, inv_tau, gam, yc)
    _wrap_all(pos, vel, lx, ly, lz, offset0 + gam * ly * dt, gam, periodic_y)
    return ncoll, nwall, log_t, log_i, log_j, nlog, status


@numba.njit(cache=True)
def _wrap_all(pos, vel, lx, ly, lz, offset, gam, periodic_y):
    """Primary-cell images (PeriodicBox.wrap convention: through y = Ly, x -= offset, v_x -= gam Ly)."""
    for p in range(pos.shape[0]):
        if periodic_y:
            k = math.floor(pos[p, 1] / ly)
            if pos[p, 1] - k * ly >= ly:
                k += 1.0
            if k != 0.0:
                pos[p, 1] -= k * ly
                pos[p, 0] -= k * offset
                vel[p, 0] -= k * gam * ly
        wrap_point_xz(pos, p, lx, lz)


