"""Inertial DPS (fcmfem.dps) against independent truths: the drag ODE integrated by scipy,
closed-form post-collision trajectories (thesis section 3.3), the exact decay
T/T0 = exp(-2t/tau_p) (fig 3-6), conservation laws, an O(N^2) event-driven reference, and the
Enskog/Carnahan-Starling collisional pressure."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fcmfem import dps, dps_kernels, dps_stats, theory
from fcmfem.particles import CouetteSlab, Particles, PeriodicBox, overlaps, wall_violations
from fcmfem.placement import random_positions
from validation import check_close


def _drag_rhs(tau, gamma, yc):
    def rhs(t, s):
        x, v = s[:3], s[3:]
        u = np.array([gamma * (x[1] - yc), 0.0, 0.0])
        return np.concatenate([v, -(v - u) / tau])
    return rhs


@pytest.mark.parametrize("tau", [0.3, 2.0, 1e7])
def test_exact_flight_matches_drag_ode(tau):
    """Closed-form flight against DOP853 on dv/dt = -(v - gamma (y - yc) e_x)/tau (eq 3-39)."""
    rng = np.random.default_rng(3)
    gamma, yc = 1.7, 0.4
    for _ in range(5):
        s0 = rng.normal(size=6)
        t = rng.uniform(0.05, 3.0)
        ref = solve_ivp(_drag_rhs(tau, gamma, yc), (0, t), s0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
        inv_tau = 1.0 / tau
        got = np.array(dps_kernels.flight(*s0, t, inv_tau, gamma, yc))
        # DOP853 at rtol 1e-13 over O(1) times is good to ~1e-11; the closed form to round-off
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    # tau = inf is plain free flight, exactly
    s0 = rng.normal(size=6)
    got = np.array(dps_kernels.flight(*s0, 2.5, 0.0, gamma, yc))
    np.testing.assert_allclose(got, np.concatenate([s0[:3] + 2.5 * s0[3:], s0[3:]]), rtol=0, atol=1e-14)


# ----------------------------------------------------------------------------------------
# Binary collision in shear (section 3.3)
# ----------------------------------------------------------------------------------------
def _reference_binary(St, e, t_end, a=1.0, gamma=1.0, gap0=0.5):
    """Two spheres on streamlines y = -/+ a/sqrt2 meeting at 45 degrees; scipy + event detection.

    Drag ODE for both (tau = St/gamma), contact |x_B - x_A| = 2a while approaching, rebound from
    momentum conservation and g'.k = -e g.k.  Returns (collision times, list of dense segments).
    """
    tau = St / gamma
    h = a / math.sqrt(2.0)
    xa = np.array([math.sqrt(2.0) * a / 2 + gap0 / 2, -h, 0.0])
    xb = np.array([-math.sqrt(2.0) * a / 2 - gap0 / 2, h, 0.0])
    state = np.concatenate([xa, [-gamma * h, 0, 0], xb, [gamma * h, 0, 0]])

    def rhs(t, s):
        out = np.empty(12)
        for o in (0, 6):
            x, v = s[o:o + 3], s[o + 3:o + 6]
            out[o:o + 3] = v
            out[o + 3:o + 6] = -(v - np.array([gamma * x[1], 0.0, 0.0])) / tau
        return out

    def contact(t, s):
        return np.linalg.norm(s[6:9] - s[0:3]) - 2.0 * a
    contact.terminal = True
    contact.direction = -1

    t0, times, segments = 0.0, [], []
    while t0 < t_end:
        sol = solve_ivp(rhs, (t0, t_end), state, method="DOP853", rtol=1e-12, atol=1e-13,
                        events=contact, dense_output=True)
        segments.append((t0, sol.t[-1], sol.sol))
        if sol.status != 1:
            break
        t0 = sol.t_events[0][0]
        state = sol.y_events[0][0].copy()
        k = (state[6:9] - state[0:3]) / (2.0 * a)
        gn = np.dot(state[9:12] - state[3:6], k)
        state[3:6] += 0.5 * (1 + e) * gn * k
        state[9:12] -= 0.5 * (1 + e) * gn * k
        times.append(t0)
        # step off the contact so the terminal event does not fire again at once
        sol2 = solve_ivp(rhs, (t0, t0 + 1e-9), state, method="DOP853", rtol=1e-13, atol=1e-14)
        state = sol2.y[:, -1]
        segments.append((t0, t0 + 1e-9, None))
        t0 += 1e-9
    return times, segments, (xa, xb)


def _run_binary(St, e, t_end, dt=0.01, a=1.0, gamma=1.0):
    L = 60.0 * a
    c = L / 2
    box = PeriodicBox(size=[L, L, L], shear_rate=gamma)
    _, _, (xa, xb) = _reference_binary(St, e, 0.0, a, gamma)
    pos = np.array([xa, xb]) + c
    vel = box.background_velocity(pos)
    cfg = dps.DPSConfig(relaxation_time=St / gamma, restitution=e, dt=dt, record_collisions=True)
    traj = []
    res = dps.simulate(box, Particles(pos, [a, a], velocities=vel), cfg, steps=int(round(t_end / dt)),
                       sample_every=1, on_sample=lambda s, _: traj.append((s.time, s.positions.copy())))
    return res, traj, c


def _dense(segments, t):
    for t0, t1, f in segments:
        if f is not None and t0 <= t <= t1:
            return f(t)
    raise ValueError(t)


@pytest.mark.parametrize("St,e", [(1.0, 1.0), (3.0, 0.8), (0.3, 1.0)])
def test_binary_collision_in_shear(St, e):
    """Post-collision trajectories of two spheres in shear against the drag ODE (fig 3-4).

    Below St = 0.44 the pair collides again (thesis section 3.3): St = 0.3 checks the repeated
    collisions, their times and the trajectories between them.
    """
    t_end = 6.0
    times, segments, _ = _reference_binary(St, e, t_end)
    res, traj, c = _run_binary(St, e, t_end)
    log = res.collision_log
    assert len(log["t"]) == len(times)
    if St < 0.44:
        assert len(times) >= 2
    else:
        assert len(times) == 1
    # event times from scipy's root finder on a 1e-12-accurate solution: 1e-8 is ample
    np.testing.assert_allclose(log["t"], times, rtol=0, atol=1e-8)
    for t, pos in traj[::10]:
        ref = _dense(segments, t)
        np.testing.assert_allclose(pos[0], ref[0:3] + c, rtol=0, atol=1e-8)
        np.testing.assert_allclose(pos[1], ref[6:9] + c, rtol=0, atol=1e-8)
    # closed form (derived from the drag ODE) for the upper sphere until a second collision:
    # y_B = c + a/sqrt2 [1 + (1+e)/2 St (1 - exp(-(t - t_c)/St))]  (thesis eq 3-42 for e = 1)
    tc = times[0]
    t_next = times[1] if len(times) > 1 else t_end
    for t, pos in traj:
        if tc < t < t_next:
            yb = c + (1 / math.sqrt(2)) * (1 + 0.5 * (1 + e) * St * (1 - math.exp(-(t - tc) / St)))
            assert abs(pos[1, 1] - yb) < 1e-10  # exact closed forms on both sides: round-off only


def test_multiple_collision_threshold_near_thesis_value():
    """The second collision disappears between St = 0.40 and 0.48 (thesis: St < 0.44)."""
    r_low, _, _ = _run_binary(0.40, 1.0, 8.0, dt=0.02)
    r_high, _, _ = _run_binary(0.48, 1.0, 8.0, dt=0.02)
    assert len(r_low.collision_log["t"]) >= 2
    assert len(r_high.collision_log["t"]) == 1


# ----------------------------------------------------------------------------------------
# Many-particle invariants
# ----------------------------------------------------------------------------------------
def _gas(n, phi, seed, radii=None, T0=1.0, shear=0.0, L=None):
    radii = np.ones(n) if radii is None else np.asarray(radii, dtype=float)
    if L is None:
        L = (np.sum(4 / 3 * np.pi * radii**3) / phi) ** (1 / 3)
    box = PeriodicBox(size=[L, L, L], shear_rate=shear)
    pos = random_positions(box, radii, seed=seed)
    vel = dps.initial_velocities(box, pos, T0, seed=seed + 1)
    return box, Particles(pos, radii, velocities=vel)


def test_quiescent_decay_is_exp_minus_2t_over_tau():
    """Elastic spheres in a quiescent fluid: T/T0 = exp(-2t/tau_p) (fig 3-6).

    Exact here: drag scales every velocity by exp(-t/tau_p) between collisions and elastic
    collisions conserve the kinetic energy and momentum, so T(t) T0^-1 exp(2t/tau_p) = 1.
    """
    box, parts = _gas(200, 0.15, seed=4, T0=25.0)
    tau = 2.0
    cfg = dps.DPSConfig(relaxation_time=tau, dt=0.01)
    res = dps.simulate(box, parts, cfg, steps=300, sample_every=10)
    ts = res.statistics["time_series"]
    ratio = np.asarray(ts["granular_temperature"]) / ts["granular_temperature"][0]
    assert res.state.n_collisions > 500  # many collisions must have happened for this to test anything
    # round-off of ~1e4 collision updates: 1e-10 relative
    check_close("DPS, quiescent elastic gas: T/T0 exp(2t/tau_p)", ratio * np.exp(2 * np.asarray(ts["t"]) / tau), 1.0,
                rtol=1e-10, reference="fig 3-6: T/T0 = exp(-2t/tau_p) (exact for elastic spheres)",
                tolerance_from="round-off of ~1e4 collision updates")


@pytest.mark.parametrize("bidisperse", [False, True])
def test_no_drag_elastic_conserves_energy_and_momentum(bidisperse):
    """tau_p = inf, e = 1: total momentum and kinetic energy are invariants (to round-off)."""
    n = 150
    radii = np.where(np.arange(n) % 2, 1.5, 1.0) if bidisperse else np.ones(n)
    box, parts = _gas(n, 0.2, seed=7, radii=radii)
    m = radii**3
    p0 = m @ parts.velocities
    e0 = 0.5 * np.sum(m * np.sum(parts.velocities**2, axis=1))
    cfg = dps.DPSConfig(relaxation_time=math.inf, dt=0.02)
    res = dps.simulate(box, parts, cfg, steps=200, sample_every=50)
    v = res.state.velocities
    assert res.state.n_collisions > 500
    # each collision conserves them exactly in exact arithmetic; ~1e3 updates of O(1) numbers
    np.testing.assert_allclose(m @ v, p0, rtol=0, atol=1e-11 * np.sum(m))
    assert abs(0.5 * np.sum(m * np.sum(v**2, axis=1)) / e0 - 1.0) < 1e-12
    assert not overlaps(box, res.state.positions, radii, tol=1e-9)


def test_no_overlap_survives_a_step_in_shear_and_couette():
    """After every step of dense sheared runs, no pair overlaps and no sphere crosses a wall."""
    box, parts = _gas(250, 0.25, seed=11, shear=1.0, T0=0.5)
    cfg = dps.DPSConfig(relaxation_time=5.0)
    worst = []
    dps.simulate(box, parts, cfg, steps=150, sample_every=1,
                 on_sample=lambda s, _: worst.extend(overlaps(PeriodicBox(box.size, 1.0, s.offset), s.positions,
                                                              parts.radii, tol=1e-9)))
    assert worst == []
    slab = CouetteSlab(size=box.size, shear_rate=1.0)
    pos = random_positions(slab, parts.radii, seed=12)
    bad = []

    def check(s, _):
        bad.extend(overlaps(slab, s.positions, parts.radii, tol=1e-9))
        bad.extend(v for v in wall_violations(slab, s.positions, parts.radii) if v[1] > 1e-9)
    res = dps.simulate(slab, Particles(pos, parts.radii, velocities=dps.initial_velocities(slab, pos, 0.5, 1)),
                       dps.DPSConfig(relaxation_time=5.0, restitution=0.9), steps=150, sample_every=1,
                       on_sample=check)
    assert bad == []
    assert res.state.n_wall_collisions > 0


def test_cell_list_detection_equals_all_pairs_with_lees_edwards():
    """The Verlet/cell-list run finds the same collisions (pairs, times) as checking all pairs."""
    box, parts = _gas(160, 0.15, seed=5, shear=2.0, T0=2.0)
    logs = []
    for mode in ("cells", "all"):
        cfg = dps.DPSConfig(relaxation_time=3.0, dt=0.01, neighbour_search=mode, record_collisions=True, skin=0.3)
        res = dps.simulate(box, parts, cfg, steps=250, sample_every=50)
        logs.append((res.collision_log, res.state.positions.copy(), res.timing["relisted"]))
    (a, pa, relisted), (b, pb, _) = logs
    assert relisted > 3 * 160  # lists were remade, so Lees-Edwards crossings and re-listing were exercised
    assert len(a["t"]) > 200
    np.testing.assert_array_equal(a["i"], b["i"])
    np.testing.assert_array_equal(a["j"], b["j"])
    np.testing.assert_array_equal(a["t"], b["t"])
    np.testing.assert_array_equal(pa, pb)


def _reference_quiescent_events(pos, vel, radii, L, tau, t_end):
    """O(N^2) event-driven hard spheres with drag in a quiescent periodic box (independent code).

    With u = 0 every sphere moves along a straight line, x = x0 + v0 s with the common
    s = tau (1 - exp(-t/tau)), so contacts are roots of quadratics in s.  Returns [(t, i, j)].
    """
    pos, vel = pos.copy(), vel.copy()
    n = len(radii)
    images = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], float) * L
    pi, pj = np.triu_indices(n, 1)
    sig2 = ((radii[pi] + radii[pj]) ** 2)[:, None]
    t, events, last = 0.0, [], None
    while True:
        r = (pos[pj] - pos[pi])[:, None, :] + images[None, :, :]  # (pairs, images, 3)
        g = (vel[pj] - vel[pi])[:, None, :]
        b = np.sum(r * g, axis=2)
        gg = np.sum(g * g, axis=2)
        c = np.sum(r * r, axis=2) - sig2
        disc = b * b - gg * c
        ok = (b < 0) & (disc >= 0)
        s = np.where(ok, c / np.where(ok, -b + np.sqrt(np.abs(disc)), 1.0), np.inf)
        s[(s / tau >= 1.0)] = np.inf
        if last is not None:
            s[last] = np.inf
        p, im = np.unravel_index(np.argmin(s), s.shape)
        best = (-tau * math.log1p(-s[p, im] / tau) if np.isfinite(s[p, im]) else math.inf, pi[p], pj[p], images[im])
        if t + best[0] > t_end:
            break
        dt, i, j, shift = best
        s = tau * (1 - math.exp(-dt / tau))
        pos += vel * s
        vel *= math.exp(-dt / tau)
        t += dt
        k = pos[j] - pos[i] + shift
        k /= np.linalg.norm(k)
        gn = (vel[j] - vel[i]) @ k
        vel[i] += gn * k
        vel[j] -= gn * k
        events.append((t, i, j))
        last = p
    return events


def test_detection_equals_brute_force_event_driven_reference():
    """Collision sequence (count, pairs, times) against an independent O(N^2) event-driven code."""
    box, parts = _gas(40, 0.2, seed=9, T0=1.0)
    tau, t_end = 1.5, 1.2
    cfg = dps.DPSConfig(relaxation_time=tau, dt=0.1, record_collisions=True)
    res = dps.simulate(box, parts, cfg, steps=int(round(t_end / 0.1)), sample_every=100)
    ref = _reference_quiescent_events(parts.positions, parts.velocities, parts.radii, box.size[0], tau, t_end)
    log = res.collision_log
    assert len(ref) > 30
    assert len(log["t"]) == len(ref)
    assert list(zip(log["i"].tolist(), log["j"].tolist())) == [(min(i, j), max(i, j)) for _, i, j in ref]
    # both solve exact contact equations; round-off grows through the chain of collisions
    np.testing.assert_allclose(log["t"], [t for t, _, _ in ref], rtol=0, atol=1e-9)


def test_resume_reproduces_the_uninterrupted_trajectory(tmp_path):
    """A state saved to npz and reloaded continues bitwise like an uninterrupted run."""
    box, parts = _gas(120, 0.15, seed=2, shear=1.0, T0=1.0)
    cfg = dps.DPSConfig(relaxation_time=4.0)
    full = dps.simulate(box, parts, cfg, steps=120, sample_every=10)
    half = dps.simulate(box, parts, cfg, steps=60, sample_every=10)
    half.state.save(tmp_path / "ck.npz")
    again = dps.simulate(box, parts, cfg, steps=120, sample_every=10, state=dps.DPSState.load(tmp_path / "ck.npz"))
    np.testing.assert_array_equal(again.state.positions, full.state.positions)
    np.testing.assert_array_equal(again.state.velocities, full.state.velocities)
    assert again.state.n_collisions == full.state.n_collisions > 0
    np.testing.assert_array_equal(again.statistics["T"], full.statistics["T"])
    np.testing.assert_array_equal(again.statistics["collisional_stress"], full.statistics["collisional_stress"])


def test_wall_bounce_with_restitution():
    """One sphere between Couette walls, no drag: bounces at the analytic times, v_y -> -e v_y."""
    slab = CouetteSlab(size=[10.0, 10.0, 10.0], shear_rate=1.0)
    e = 0.7
    cfg = dps.DPSConfig(relaxation_time=math.inf, restitution=1.0, wall_restitution=e, dt=0.05,
                        record_collisions=True)
    p = Particles([[5.0, 5.0, 5.0]], [1.0], velocities=[[0.3, 2.0, 0.0]])
    res = dps.simulate(slab, p, cfg, steps=200, sample_every=200)
    # flights of 4 (to the upper wall), then 8/(2e), 8/(2e^2)... at speeds 2, 2e, 2e^2
    t_expected = np.cumsum([2.0] + [8.0 / (2.0 * e**k) for k in range(1, 4)])
    t_expected = t_expected[t_expected <= 10.0]
    np.testing.assert_allclose(res.collision_log["t"], t_expected, rtol=0, atol=1e-12)
    assert list(res.collision_log["j"]) == [-2, -1, -2][: len(t_expected)]
    # frictionless walls keep the tangential velocity (round-off of the slip form v_x = u + w)
    assert abs(res.state.velocities[0, 0] - 0.3) < 1e-12


def test_collisional_pressure_matches_enskog_carnahan_starling():
    """Equilibrium elastic gas (no drag, no shear): theta_ii/3 = rho_p phi T 4 phi g0 (eq 3-57/3-61, e=1).

    g0 is Carnahan-Starling (corrected eq 3-47); collision frequency 1/tau_c of eq 3-43.
    """
    phi = 0.2
    box, parts = _gas(400, phi, seed=21, T0=1.0)
    a = 1.0
    tau_c = theory.collision_time(1.0, phi, a)
    cfg = dps.DPSConfig(relaxation_time=math.inf, dt=tau_c / 10, warmup=5 * tau_c)
    res = dps.simulate(box, parts, cfg, steps=10 * 45, sample_every=10)
    st = res.statistics
    T = st["granular_temperature"]
    g0 = theory.g0_carnahan_starling(phi)
    p_coll = np.trace(st["collisional_stress"]) / 3.0
    rho_phi = phi * cfg.particle_density
    # ~16000 collisions (1% noise) and the CS g0 (1% at phi = 0.2): 5%
    check_close("DPS, elastic gas at phi = 0.2: collisional pressure / rho phi T 4 phi g0", p_coll / (rho_phi * T * 4 * phi * g0),
                1.0, rtol=0.05, reference="Enskog with Carnahan-Starling g0 (eqs 3-57, 3-61, corrected 3-47)",
                tolerance_from="~16000 collisions (1% noise) + CS g0 (1% at phi = 0.2)")
    # Enskog collision time tau_c = a sqrt(pi)/(12 phi g0 sqrt(T)), same accuracy
    assert st["collision_time"] == pytest.approx(theory.collision_time(T, phi, a), rel=0.05)
    # the kinetic stress of an equilibrium gas is isotropic, rho_p phi T delta_ij (eq 3-30)
    np.testing.assert_allclose(st["kinetic_stress"], rho_phi * T * np.eye(3), atol=0.05 * rho_phi * T)


def test_config_from_parameters_validates():
    cfg = dps.config_from_parameters(2.0, stokes_number=5.0)
    assert cfg.relaxation_time == 2.5
    assert dps.config_from_parameters(0.0, relaxation_time=1.5).relaxation_time == 1.5
    with pytest.raises(ValueError, match="exactly one"):
        dps.config_from_parameters(1.0)
    with pytest.raises(ValueError, match="exactly one"):
        dps.config_from_parameters(1.0, stokes_number=1.0, relaxation_time=1.0)
    with pytest.raises(ValueError, match="nonzero shear_rate"):
        dps.config_from_parameters(0.0, stokes_number=1.0)
    with pytest.raises(ValueError, match="restitution"):
        dps.config_from_parameters(1.0, stokes_number=1.0, restitution=1.5)
    with pytest.raises(ValueError, match="dt"):
        dps.config_from_parameters(1.0, stokes_number=1.0, dt=-1.0)


def test_self_diffusivity_detects_diffusive_regime():
    t = np.linspace(0.1, 10, 50)
    assert dps_stats.self_diffusivity(t, 2 * 0.7 * t) == pytest.approx(0.7)
    assert dps_stats.self_diffusivity(t, 3.0 * t**2) is None  # ballistic


def test_trajectory_does_not_depend_on_the_time_step():
    """Flights and contacts are exact, so dt only sets the sampling: same state at t = 1.2."""
    box, parts = _gas(150, 0.2, seed=8, shear=1.0, T0=1.0)
    finals = []
    for dt in (0.02, 0.06):
        cfg = dps.DPSConfig(relaxation_time=2.0, dt=dt)
        res = dps.simulate(box, parts, cfg, steps=int(round(1.2 / dt)), sample_every=1000)
        finals.append((res.state.positions, res.state.velocities, res.state.n_collisions))
    assert finals[0][2] == finals[1][2] > 100
    # different event grouping changes only the round-off, amplified by ~100 collisions
    np.testing.assert_allclose(finals[0][0], finals[1][0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(finals[0][1], finals[1][1], rtol=0, atol=1e-8)


def test_collision_through_the_lees_edwards_boundary_equals_one_inside():
    """A pair colliding across y = 0 / Ly (through the sheared image) behaves like the same pair
    inside the box: the linear flow is invariant under y -> y + Ly with the image's x shift and
    +gamma Ly velocity, so the minimum-image separation must follow the same history."""
    St, L = 1.0, 12.0
    h = 1 / math.sqrt(2)
    rel = np.array([[0.5 + math.sqrt(2) / 2, -h, 0.0], [-(0.5 + math.sqrt(2) / 2), h, 0.0]])  # x_A, x_B about the pair centre
    seps = []
    for centre_y, offset in ((L / 2, 0.0), (0.0, 3.7)):
        box = PeriodicBox(size=[L, L, L], shear_rate=1.0, offset=offset)
        pos = rel + np.array([L / 2, centre_y, L / 2])
        vel = box.background_velocity(pos)
        # the gap closes at relative speed 2 gamma h whatever the centre: same relative velocity
        cfg = dps.DPSConfig(relaxation_time=St, dt=0.01, record_collisions=True)
        out = []
        res = dps.simulate(box, Particles(pos, [1.0, 1.0], velocities=vel), cfg, steps=300, sample_every=5,
                           on_sample=lambda s, _: out.append(
                               PeriodicBox(box.size, 1.0, s.offset).displacement(s.positions[1], s.positions[0])))
        assert len(res.collision_log["t"]) == 1
        seps.append((np.array(out), res.collision_log["t"][0]))
    (a, ta), (b, tb) = seps
    assert abs(ta - tb) < 1e-9  # same contact equation up to the round-off of the shifted coordinates
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    assert np.ptp(b[:, 1]) > 0.5  # the spheres separated in y: the test saw the rebound


def test_demo_smoke_runs_and_checks_the_physics(tmp_path):
    """fcmfem/demos/dps_shear.py --smoke: writes its summary and figure; its own assertion (T
    within 30% of eq 3-35 in the ignited case) must hold."""
    from fcmfem.demos import dps_shear

    summary = dps_shear.run(tmp_path, smoke=True)
    assert (tmp_path / "results.json").is_file() and (tmp_path / "granular_temperature.png").is_file()
    assert {row["St"] for row in summary["table"]} == {1.0, 5.0}


def test_sheared_ignited_state_against_kinetic_theory():
    """St = 5, phi = 0.2, e = 1 in Lees-Edwards shear: T against eq 3-35 and the measured
    collisional stress (eq 3-46) against eq 3-57 evaluated with the measured T_ij."""
    St, phi = 5.0, 0.2
    box, parts = _gas(200, phi, seed=13, shear=1.0, T0=theory.ignited_temperature(St, phi))
    cfg = dps.config_from_parameters(1.0, stokes_number=St)
    cfg.warmup = 10.0
    state = dps.initial_state(box, parts, cfg)
    res = dps.simulate(box, parts, cfg, steps=int(30.0 / state.dt), sample_every=10, state=state)
    st = res.statistics
    # the docs' 500-sphere study finds 6% at this point; 200 spheres and 20 strain units: 25%
    check_close("DPS, sheared St = 5, phi = 0.2, e = 1: granular temperature", st["granular_temperature"],
                theory.ignited_temperature(St, phi), rtol=0.25, reference="eq 3-35 (ignited state)",
                tolerance_from="the 500-sphere study finds 6%; 200 spheres and 20 strain units")
    pred = theory.collisional_stress(st["T"], st["volume_fraction"], 1.0, 1.0)
    theta = st["collisional_stress"]
    # eq 3-57 holds to ~5% in the ignited state (docs/dps.md table); ~1e4 collisions add ~2% noise
    for ij in [(0, 0), (1, 1), (2, 2), (0, 1)]:
        assert theta[ij] == pytest.approx(pred[ij], rel=0.12), ij
    assert st["T"][0, 1] < 0 and st["T"][0, 0] > st["T"][1, 1]  # shear ordering of fig 3-15


def test_dilute_first_encounters_follow_smoluchowski():
    """Spheres on (nearly) straight streamlines meet at Smoluchowski's rate 8 phi gamma / pi per
    sphere (theory.shear_collision_time), counting an encounter once (encounters.count_repeats): a pair pressed together by
    the shear with drag collides again and again (here 99% of all collisions), and those
    repeats within one strain unit are reported apart (statistics repeat_collisions).

    500 spheres, phi = 0.01, St = 0.5 (agitation T = 1.5e-3 (gamma a)^2, so the streamlines are
    nearly straight), 60 strain units: about 350 first encounters, a Poisson error of 5.4%.
    Asserted within 20% (3.7 sigma); the thesis's printed pi / (16 phi gamma) is a factor 2 off."""
    n, phi, St = 500, 0.01, 0.5
    st = dps.sheared_random_suspension(n, phi, St, warmup=2.0, strain=58.0, seed=3).statistics
    expected = 1.0 / theory.shear_collision_time(phi, 1.0)
    check_close("DPS, phi = 0.01, St = 0.5: first-encounter frequency", st["first_collision_frequency"], expected,
                rtol=0.2, reference="Smoluchowski 8 phi gamma / pi", tolerance_from="Poisson error 5.4% of ~350 encounters")
    assert st["repeat_fraction"] > 0.5  # the repeats outnumber the encounters at this St


def test_quenched_state_against_the_dps():
    """The quenched T_ij (theory.quenched_kinetic_stress, eq 3-52 with its factor 2 restored).

    First the derivation's collision source, by quadrature over contact directions k (not the
    closed form): C_ij = n (2a)^2 int_{g.k<0} |g.k| (g.k)^2 k_i k_j dOmega, g = 2a gamma k_y e_x,
    and T22 = tau_p C22 / 2.  Then the DPS: 500 spheres, phi = 0.02, St = 0.7, 60 strain
    units.  T22 and T12 within 25% of the theory (measured 1.05 and 1.09; the theory neglects
    the agitation's own collisions and the repeats, about 15% here, and the run's statistical
    error is a few per cent), and the printed forms, half these, are outside it."""
    phi, St, a, gam = 0.02, 0.7, 1.0, 1.0
    n_dens = phi / (4 / 3 * math.pi * a**3)
    theta = np.linspace(0.0, math.pi, 721)
    psi = np.linspace(0.0, 2 * math.pi, 1441)
    th, ps = np.meshgrid(theta, psi, indexing="ij")
    k = np.stack([np.sin(th) * np.cos(ps), np.sin(th) * np.sin(ps), np.cos(th)])
    gk = 2 * a * gam * k[1] * k[0]  # g.k, with g = 2a gamma k_y e_x the partner's streamline velocity
    weight = np.where(gk < 0, np.abs(gk) * gk**2, 0.0) * np.sin(th)
    c22 = n_dens * (2 * a) ** 2 * np.trapz(np.trapz(weight * k[1] ** 2, psi, axis=1), theta)
    tq = theory.quenched_kinetic_stress(St, phi)
    assert 0.5 * St * c22 == pytest.approx(tq[1, 1], rel=1e-4)

    res = dps.sheared_random_suspension(500, phi, St, warmup=5.0, strain=55.0, seed=3, sample_strain=0.1)
    T = np.asarray(res.statistics["T"])
    for i, j in ((1, 1), (0, 1)):
        assert abs(T[i, j] / tq[i, j] - 1) < 0.25, (i, j, T[i, j], tq[i, j])
        assert abs(T[i, j] / (0.5 * tq[i, j]) - 1) > 0.5  # the printed form is excluded


def test_inelastic_dps_decides_the_quartic():
    """At St = 10, phi = 0.2, e = 0.5 the derived quartic (theory.inelastic_temperature) and the
    thesis's printed eq 3-37 differ by 14%; the DPS (500 spheres, 90 strain units after 30 of
    warm-up, block error 0.7%) lies within 8% of the derived one (measured 3.5%: the kinetic
    theory's own accuracy at phi = 0.2) and more than 10% from the printed one (measured 18%)."""
    St, phi, e = 10.0, 0.2, 0.5
    t_printed = theory.printed_inelastic_temperature(St, phi, e)
    res = dps.sheared_random_suspension(500, phi, St, restitution=e, warmup=30.0, strain=90.0, seed=1)
    T = res.statistics["granular_temperature"]
    check_close("DPS, St = 10, phi = 0.2, e = 0.5: granular temperature", T, theory.inelastic_temperature(St, phi, e),
                rtol=0.08, reference="eq 3-37 as derived from 3-32..3-34",
                tolerance_from="kinetic theory's own accuracy at phi = 0.2 (3.5% measured) + block error 0.7%")
    assert abs(T / t_printed - 1) > 0.10, (T, t_printed)


def test_per_sphere_lists_never_miss_a_contact_in_a_hot_dense_run():
    """Per-sphere Verlet bounds (dps_lists) against all pairs: phi = 0.3, agitation far above the
    shear's, a thin skin, so spheres are re-listed one by one every few steps, collisions speed
    spheres past half the skin (the step check ``could_have_missed`` runs) and some steps are
    redone.  Exactness means the same collisions in the same order at the same times, and the
    same final state, bit for bit (the lists only choose which pairs are examined)."""
    box, parts = _gas(220, 0.3, seed=11, shear=1.0, T0=4.0)
    runs = {}
    for mode in ("cells", "all"):
        cfg = dps.DPSConfig(relaxation_time=2.0, dt=0.02, neighbour_search=mode, record_collisions=True, skin=0.25)
        runs[mode] = dps.simulate(box, parts, cfg, steps=120, sample_every=60)
    cells, full = runs["cells"], runs["all"]
    assert cells.timing["relisted"] > 5 * 220 and cells.timing["rebuilds"] <= 3
    assert len(cells.collision_log["t"]) > 2000
    for key in ("i", "j", "t"):
        np.testing.assert_array_equal(cells.collision_log[key], full.collision_log[key])
    np.testing.assert_array_equal(cells.state.positions, full.state.positions)
    np.testing.assert_array_equal(cells.state.velocities, full.state.velocities)


def test_relisting_keeps_lists_symmetric_and_complete():
    """After re-listing a subset, every pair within the cutoff is listed (against brute force) and
    the lists are symmetric without repeats."""
    from fcmfem.dps_lists import VerletLists
    from fcmfem.particles import brute_force_pairs

    box, parts = _gas(300, 0.2, seed=2, shear=1.0, T0=1.0)
    box = dataclasses.replace(box, offset=0.37 * box.size[0])
    pos, _ = box.wrap(parts.positions)
    lists = VerletLists(box, parts.radii, "cells")
    lists.build(pos, box.offset, 0.0, 0.5)
    rng = np.random.default_rng(0)
    moved = pos + rng.normal(scale=0.2, size=pos.shape)
    moved, _ = box.wrap(moved)
    lists.relist_at(moved, box.offset, 1.0, np.arange(0, 300, 3, dtype=np.int64))
    listed = {(p, int(q)) for p in range(300) for q in lists.nb[p, : lists.count[p]]}
    assert all((q, p) in listed for p, q in listed)  # symmetric
    assert sum(lists.count) == len(listed)  # no repeats
    # every re-listed sphere has all partners within the cutoff at the new positions
    i, j, _ = brute_force_pairs(box, moved, lists.cutoff)
    for p, q in zip(i, j):
        if p % 3 == 0 or q % 3 == 0:
            assert (int(p), int(q)) in listed


# ----------------------------------------------------------------------------------------
# benchmarks/dps_lammps.py: the LAMMPS side (input generation, log parsing, lmp missing)
# ----------------------------------------------------------------------------------------
_LAMMPS_LOG = """PHASE warmup
Step Time v_Tgran v_Txx v_Tyy v_Tzz c_dmin Xy 
       0            0   0.12642971   0.13706708    0.1266379   0.11558415        1e+20            0 
    3794          0.5   0.11945489   0.12822404   0.11006432   0.12007631   0.26076267    1.5707963 
Loop time of 1.25 on 1 procs for 3794 steps with 500 atoms

PHASE production
Step Time v_Tgran v_Txx v_Tyy v_Tzz c_dmin Xy 
    3794          0.5   0.11945489   0.12822404   0.11006432   0.12007631   0.26076267   -1.5707963 
    7588          1.0   0.12000000   0.13000000   0.11000000   0.12000000   0.25900000    1.5707963 
Loop time of 0.75 on 1 procs for 3794 steps with 500 atoms
PHASE done
"""


def test_lammps_input_generator_and_log_parser(tmp_path):
    """The data file LAMMPS reads, the stiffness rule and the log parser of the benchmark."""
    from benchmarks import dps_lammps as bench

    pos = np.array([[0.1, 0.2, 0.3], [1.0, 1.1, 1.2]])
    bench.write_lammps_data(tmp_path / "d.lmp", 2.0, pos, -pos, radius=0.05)
    text = (tmp_path / "d.lmp").read_text()
    assert "2 atoms" in text and "0.0 2.0 xlo xhi" in text and "0.0 0.0 0.0 xy xz yz" in text
    assert "1 1 0.1 1.0 0.1 0.2 0.3" in text and "2 -1.0 -1.1 -1.2 0.0 0.0 0.0" in text
    system = bench.System(500)
    p = bench.lammps_parameters(system)
    # a head-on impact at speed g turns (1/2) m_eff g^2 into (1/2) k_n delta^2: delta = OVERLAP a
    delta = p["impact_speed"] * math.sqrt(0.5 * p["mass"] / p["kn"])
    assert delta == pytest.approx(bench.OVERLAP * system.radius, rel=1e-12)
    assert p["steps_per_strain"] % 2 == 0 and p["dt"] <= p["contact_time"] / bench.STEPS_PER_CONTACT
    cmd = bench.lammps_command("lmp", tmp_path / "d.lmp", tmp_path / "log", system, p, 2, 3)
    assert cmd[cmd.index("nstrain") + 1] == str(p["steps_per_strain"]) and cmd[cmd.index("prod") + 1] == "3"
    assert bench.INPUT.exists()
    phases = bench.parse_lammps_log(_LAMMPS_LOG)
    assert phases["warmup"]["loop_s"] == [1.25] and phases["production"]["loop_s"] == [0.75]
    # the row at the flip (step 3794) is the same state before and after: kept once
    assert phases["warmup"]["thermo"].shape == (2, 8) and phases["production"]["thermo"].shape == (1, 8)
    assert phases["production"]["thermo"][0, 2] == pytest.approx(0.12)


def test_lammps_benchmark_says_lmp_is_missing(tmp_path, monkeypatch, capsys):
    """Without lmp on PATH the benchmark says so in one line and still runs the DPS."""
    from benchmarks import dps_lammps as bench

    monkeypatch.setenv("PATH", str(tmp_path))
    assert bench.find_lmp() is None
    assert bench.main(["--quick", "--sizes", "60", "--warm", "0", "--prod", "1"]) == 0
    out = capsys.readouterr().out
    assert bench.LMP_MISSING in out and "Traceback" not in out
    assert " dps " in out and " lammps " not in out
