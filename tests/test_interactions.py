"""Repulsion barrier (eq 2-30) and lubrication corrections (section 3-5) against known truth."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import Box, all_pairs
from validation import check_close  # noqa: E402

from fcmfem.interactions import (
    Lubrication,
    RepulsionBarrier,
    exact_pair_resistance,
    fcm_pair_resistance,
    lubricated_velocities,
    lubrication_correction,
    lubrication_forces,
    lubrication_pairs,
    lubrication_tensors,
    repulsion_forces,
    thesis_repulsion_force,
    wall_repulsion_forces,
)


# ------------------------------------------------------------------------- repulsion barrier


def test_barrier_is_fref_at_contact_and_zero_at_range():
    barrier = RepulsionBarrier(force=0.7, range_radii=2.2)
    a = 0.35
    s = np.array([2 * a])
    # contact: w = 1 and r/s = 1 exactly, so |F| = F_ref to rounding
    assert barrier.magnitude(np.array([2 * a]), s)[0] == pytest.approx(0.7, rel=1e-14)
    # at and beyond R_ref = 2.2a the barrier is off
    assert barrier.magnitude(np.array([2.2 * a, 3 * a]), np.array([2 * a, 2 * a])).tolist() == [0.0, 0.0]
    # eq 2-30 at an intermediate distance, evaluated by hand
    r = 2.1 * a
    expect = 0.7 / (2 * a) * ((4.84 * a**2 - r**2) / (4.84 * a**2 - 4 * a**2)) ** 2 * r
    assert barrier.magnitude(np.array([r]), s)[0] == pytest.approx(expect, rel=1e-13)


def test_barrier_pushes_apart_with_action_reaction():
    rng = np.random.default_rng(3)
    box = Box([4.0, 4.0, 4.0])
    x = rng.uniform(0, 4.0, size=(60, 3))
    radii = rng.choice([0.2, 0.4], size=60)
    rep = repulsion_forces(box, x, radii, RepulsionBarrier(1.3, 2.2), pairs=all_pairs(box, x))
    total, pairs = rep.forces, rep.pair_forces
    assert len(pairs) > 0
    # Newton's third law: the forces cancel to rounding of sums of O(F_ref) terms
    assert np.abs(total.sum(axis=0)).max() < 1e-12
    # repulsive: the force on i points along d = x_i - x_j
    assert np.all(np.einsum("pa,pa->p", pairs.force, pairs.separation) > 0)
    # bidisperse range counted in mean radii: every pair acting is within 1.1 (a_i + a_j)
    r = np.linalg.norm(pairs.separation, axis=1)
    assert np.all(r < 1.1 * (radii[pairs.i] + radii[pairs.j]))


def test_barrier_with_cell_list_search_matches_brute_force_in_a_sheared_box():
    rng = np.random.default_rng(5)
    box = Box([5.0, 5.0, 5.0], shear_rate=1.0, offset=1.3)
    x = rng.uniform(0, 5.0, size=(120, 3))
    radii = rng.choice([0.25, 0.5], size=120)
    fast = repulsion_forces(box, x, radii, 0.3, 2.2)  # particles.pair_cutoff_pairs
    slow = repulsion_forces(box, x, radii, 0.3, 2.2, pairs=all_pairs(box, x))
    assert fast.pairs == slow.pairs > 0
    # same pairs, same arithmetic: equal to rounding
    assert fast.forces == pytest.approx(slow.forces, abs=1e-14)
    assert fast.dipole == pytest.approx(slow.dipole, abs=1e-13)


def test_bidisperse_barrier_contact_value():
    box = Box([10.0, 10.0, 10.0])
    a1, a2 = 0.5, 1.25
    x = np.array([[2.0, 5.0, 5.0], [2.0 + a1 + a2, 5.0, 5.0]])
    total = repulsion_forces(box, x, np.array([a1, a2]), 0.4, 2.2, pairs=all_pairs(box, x)).forces
    # touching pair: F_ref along the line of centres, equal and opposite
    assert total[0] == pytest.approx([-0.4, 0.0, 0.0], abs=1e-14)
    assert total[1] == pytest.approx([0.4, 0.0, 0.0], abs=1e-14)


def test_wall_barrier_is_mirror_particle():
    slab = Box([5.0, 3.0, 5.0], walls=True)
    a = 0.3
    barrier = RepulsionBarrier(0.9, 2.2)
    y = np.array([a, 1.05 * a, 1.1 * a, 1.5, 3.0 - a])
    x = np.column_stack([np.ones_like(y), y, np.ones_like(y)])
    f = wall_repulsion_forces(slab, x, a, barrier)
    # touching the bottom wall: F_ref upwards; touching the top: F_ref downwards
    assert f[0] == pytest.approx([0, 0.9, 0], abs=1e-14)
    assert f[4] == pytest.approx([0, -0.9, 0], abs=1e-14)
    # a mirror particle at distance 2y: same as the particle barrier
    assert f[1, 1] == pytest.approx(barrier.magnitude(np.array([2.1 * a]), np.array([2 * a]))[0], rel=1e-14)
    # barrier edge (2y = 2.2a) and mid-gap: no force
    assert f[2, 1] == 0.0 and f[3, 1] == 0.0


def test_thesis_table_2_6():
    assert thesis_repulsion_force(1.0) == 0.3 and thesis_repulsion_force(2.5) == 0.6
    with pytest.raises(ValueError):
        thesis_repulsion_force(3.0)


# ------------------------------------------------------------------------- lubrication functions


def test_squeeze_resistance_matches_reynolds_lubrication():
    # Two equal spheres approaching: F = (3/2) pi mu a^2 dU / h (Reynolds film), i.e. the
    # relative resistance (F_i - F_j)/(6 pi mu a dU) -> 1/(2 eps); the next terms are
    # (9/20) ln(1/eps) (Jeffrey & Onishi 1984), so the ratio deviates by O(eps ln eps).
    for eps in (1e-4, 1e-5):
        r1, _ = exact_pair_resistance(np.array(eps))
        assert r1 * 2 * eps == pytest.approx(1.0, abs=2 * eps * (0.45 * np.log(1 / eps) + 1.4))
    # table 2-4's constants: r1 - 1/(2 eps) - (9/20) ln(1/eps) - (3/56) eps ln(1/eps)
    # = 0.995 + 0.350 exactly for every eps (all other terms are in the formula)
    eps = np.array([0.01, 0.1, 0.2])
    r1, _ = exact_pair_resistance(eps)
    rest = r1 - 0.5 / eps - 0.45 * np.log(1 / eps) - 3 / 56 * eps * np.log(1 / eps)
    assert rest == pytest.approx(np.full(3, 1.345), abs=1e-12)


def test_tangential_resistance_is_torque_free_solution_of_eq_2_44():
    # Solve eq 2-44 for two spheres translating +-v/2 across the line of centres with both
    # torques zero (two unknown rotations), C_32 = (3/4) B_23 by reciprocity, and compare the
    # resulting relative resistance with the closed form of eq 2-49.
    for eps in (0.01, 0.05, 0.2):
        t = lubrication_tensors(eps)
        c_i, c_o = 0.75 * t["B23i"], 0.75 * t["B23o"]
        v = 1.0
        va, vb = v / 2, -v / 2
        # T3^a = C^a Va + C^b Vb + D^a Wa - D^b Wb = 0 ; T3^b = -C^a Vb - C^b Va - D^b Wa + D^a Wb = 0
        m = np.array([[t["D33i"], -t["D33o"]], [-t["D33o"], t["D33i"]]])
        rhs = -np.array([c_i * va + c_o * vb, -c_i * vb - c_o * va])
        wa, wb = np.linalg.solve(m, rhs)
        fa = t["A22i"] * va + t["A22o"] * vb + t["B23i"] * wa - t["B23o"] * wb
        fb = t["A22i"] * vb + t["A22o"] * va + t["B23o"] * wa - t["B23i"] * wb
        _, r2 = exact_pair_resistance(np.array(eps))
        # (F_a - F_b)/(6 pi mu a v) is minus the relative resistance; linear algebra only
        assert -(fa - fb) / v == pytest.approx(float(r2), rel=1e-12)
        assert fa == pytest.approx(-fb, rel=1e-12)  # equal and opposite


def test_fcm_polynomials_and_correction_sign():
    eps = np.linspace(0.001, 0.2, 50)
    g1, g2 = fcm_pair_resistance(eps, "dipole")
    r1, r2 = exact_pair_resistance(eps)
    c1, c2 = lubrication_correction(eps, "dipole")
    # table 2-5 at eps = 0 gives a0
    assert fcm_pair_resistance(0.0, "monopole")[0] == pytest.approx(2.7253)
    # FCM under-resolves the squeeze everywhere in range: the correction is the difference
    assert np.all(r1 > g1) and c1 == pytest.approx(r1 - g1, rel=1e-14)
    assert np.all(c2 >= 0) and np.all(c2 <= np.maximum(r2 - g2, 0) + 1e-15)


def test_bidisperse_squeeze_leading_order():
    # Reynolds film between unequal spheres: F = 6 pi mu (a1 a2/(a1+a2))^2 dU / h.
    lub = Lubrication(range_radii=2.2, viscosity=2.5, model="dipole", min_gap=1e-9)
    a1, a2 = 0.4, 1.0
    for h in (1e-5, 1e-6):
        d = np.array([[a1 + a2 + h, 0.0, 0.0]])
        res = lub.resistance(d, np.array([a1]), np.array([a2]))[0]
        du = 1.0
        force = res[0, 0] * du  # correction force on i for U_i - U_j = du along d
        exact = 6 * np.pi * 2.5 * (a1 * a2 / (a1 + a2)) ** 2 * du / h
        # relative error O(eps ln eps) from the log term and the subtracted FCM part
        eps = h / (2 * a1 * a2 / (a1 + a2))
        assert force / exact == pytest.approx(1.0, abs=4 * eps * np.log(1 / eps) + 10 * eps)


def test_lubrication_forces_action_reaction_and_lees_edwards_jump():
    gamma, L = 0.8, 6.0
    box = Box([L, L, L], shear_rate=gamma, offset=1.7)
    a = 0.5
    lub = Lubrication(range_radii=2.2, viscosity=1.3)
    # j sits just below the top boundary, i just above the bottom: their nearest images touch
    # across y = 0 with the image of j shifted by -offset in x
    xj = np.array([3.0, L - 0.45, 3.0])
    xi = np.array([3.0 - 1.7 + 0.3, 0.6, 3.0])
    x = np.array([xi, xj])
    pairs = all_pairs(box, x)
    d = pairs[2][0]
    assert np.linalg.norm(d) < 2.2 * a
    # both particles follow the background: the pair sees the shear's relative velocity
    u = box.background_velocity(x)
    total, pf = lubrication_forces(box, x, a, u, lub, pairs=pairs)
    assert np.abs(total.sum(axis=0)).max() < 1e-12
    ref = Box([100.0, 100.0, 100.0], shear_rate=gamma)
    x_direct = np.array([[50.0, 50.0, 50.0] + d, [50.0, 50.0, 50.0]])
    _, pf_direct = lubrication_forces(ref, x_direct, a, ref.background_velocity(x_direct), lub,
                                      pairs=all_pairs(ref, x_direct))
    # the same geometry without boundaries gives the same force to rounding
    assert pf.force == pytest.approx(pf_direct.force, rel=1e-10, abs=1e-14)


# ------------------------------------------------------------------------- coupled problem


def pair_model_mobility(d, a, mu, lub, gamma=0.0):
    """Two-particle mobility whose relative part is exactly FCM's pair model (table 2-5):
    V_i = m0 F_i + mc F_j + background with m0 - mc = M_pair / 2."""
    m_pair = lub.fcm_relative_mobility(d[None], np.array([a]), np.array([a]))[0]
    m0 = np.eye(3) / (6 * np.pi * mu * a)
    mc = m0 - 0.5 * m_pair
    centres = np.array([[0.0, 0.0, 0.0] + 0.5 * d, [0.0, 0.0, 0.0] - 0.5 * d])
    bg = np.zeros((2, 3))
    bg[:, 0] = gamma * centres[:, 1]
    calls = []

    def fn(force, torque):
        calls.append(1)
        v = np.stack([m0 @ force[0] + mc @ force[1], mc @ force[0] + m0 @ force[1]]) + bg
        return v, np.zeros((2, 3)), np.zeros((2, 3, 3))

    return fn, calls


@pytest.mark.parametrize("scheme", ["explicit", "implicit"])
def test_isolated_pair_recovers_exact_resistance(scheme):
    mu, a = 1.7, 0.6
    lub = Lubrication(range_radii=2.2, viscosity=mu, model="dipole")
    box = Box([50.0, 50.0, 50.0])
    n = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    eps = 0.07
    d = (2 * a + eps * a) * n
    x = np.array([[20.0, 20.0, 20.0] + d, [20.0, 20.0, 20.0]])
    fn, _ = pair_model_mobility(d, a, mu, lub)
    r1, r2 = exact_pair_resistance(np.array(eps))
    t = np.cross(n, [0.0, 0.0, 1.0])
    t /= np.linalg.norm(t)
    for direction, r in ((n, r1), (t, r2)):
        f = np.array([direction, -direction]) * 0.37
        res = lubricated_velocities(fn, box, x, a, lub, force=f, pairs=all_pairs(box, x), scheme=scheme)
        du = res.velocity[0] - res.velocity[1]
        # FCM pair model + correction = exact two-sphere law (F_i - F_j) = 6 pi mu a r dU;
        # only rounding separates them (implicit: GMRES to 1e-6, exact in one step here)
        assert du @ direction == pytest.approx(2 * 0.37 / (6 * np.pi * mu * a * float(r)), rel=1e-9)
        assert np.abs(res.pair_forces.particle_forces(2).sum(axis=0)).max() < 1e-12


def test_isolated_pair_in_shear_is_slowed_by_fcm_over_exact_resistance():
    mu, a, gamma = 1.0, 1.0, 2.0
    lub = Lubrication(range_radii=2.2, viscosity=mu, model="dipole")
    box = Box([50.0, 50.0, 50.0], shear_rate=gamma)
    eps = 0.05
    n = np.array([1.0, -1.0, 0.0]) / np.sqrt(2)  # compressional axis
    d = (2 + eps) * a * n
    fn, _ = pair_model_mobility(d, a, mu, lub, gamma)
    x = np.array([[25.0, 25.0, 25.0] + 0.5 * d, [25.0, 25.0, 25.0] - 0.5 * d])
    res = lubricated_velocities(fn, box, x, a, lub, pairs=all_pairs(box, x))
    du0 = fn(np.zeros((2, 3)), np.zeros((2, 3)))[0]
    du0 = du0[0] - du0[1]
    g1, g2 = fcm_pair_resistance(eps)
    r1, r2 = exact_pair_resistance(eps)
    du = res.velocity[0] - res.velocity[1]
    # pair algebra: (gamma_k + c_k) dU_k = gamma_k dU0_k in each pair direction
    assert du @ n == pytest.approx(float(g1 / r1) * (du0 @ n), rel=1e-9)


def test_implicit_scheme_solves_many_body_equation():
    rng = np.random.default_rng(7)
    n, a, mu = 4, 0.5, 1.0
    lub = Lubrication(range_radii=2.2, viscosity=mu)
    box = Box([30.0, 30.0, 30.0])
    x = np.array([[5.0 + 1.05 * k, 5.0 + 0.02 * k, 5.0] for k in range(n)])  # a close chain
    q = rng.normal(size=(3 * n, 3 * n))
    m = (q @ q.T / (3 * n) + np.eye(3 * n)) / (6 * np.pi * mu * a)  # SPD mobility
    u_bg = rng.normal(size=(n, 3))

    def fn(force, torque):
        return (m @ force.reshape(-1)).reshape(n, 3) + u_bg, np.zeros((n, 3)), np.zeros((n, 3, 3))

    f_ext = rng.normal(size=(n, 3))
    pairs = all_pairs(box, x)
    res = lubricated_velocities(fn, box, x, a, lub, force=f_ext, pairs=pairs, scheme="implicit", rtol=1e-10)
    # dense truth: U = M (F + D^T f(U)) + U_bg with f = -R D U, i.e. (I + M D^T R D) U = M F + U_bg
    lp = lubrication_pairs(box, x, a, lub, pairs)
    dmat = np.zeros((3 * len(lp.i), 3 * n))
    rmat = np.zeros((3 * len(lp.i), 3 * len(lp.i)))
    for p, (i, j) in enumerate(zip(lp.i, lp.j)):
        dmat[3 * p:3 * p + 3, 3 * i:3 * i + 3] = np.eye(3)
        dmat[3 * p:3 * p + 3, 3 * j:3 * j + 3] = -np.eye(3)
        rmat[3 * p:3 * p + 3, 3 * p:3 * p + 3] = lp.resistance[p]
    lhs = np.eye(3 * n) + m @ dmat.T @ rmat @ dmat
    truth = np.linalg.solve(lhs, m @ f_ext.reshape(-1) + u_bg.reshape(-1)).reshape(n, 3)
    # GMRES to 1e-10 on a well conditioned 9x9 system (3 pairs): agreement to ~1e-9 relative
    assert res.velocity == pytest.approx(truth, rel=1e-7, abs=1e-9 * np.abs(truth).max())
    assert res.iterations <= 9  # at most the system size in exact arithmetic
    assert np.abs(res.pair_forces.particle_forces(n).sum(axis=0)).max() < 1e-10


def test_lubricated_mobility_adapter_counts_solves():
    from fcmfem.mobility import MobilityResult
    from fcmfem.interactions import lubricated_mobility

    mu, a = 1.0, 1.0
    lub = Lubrication(range_radii=2.2, viscosity=mu, model="dipole")
    box = Box([50.0, 50.0, 50.0])
    d = np.array([2.1, 0.0, 0.0])
    fn, _ = pair_model_mobility(d, a, mu, lub)

    def mobility(f, t):
        v, w, s = fn(f, t)
        return MobilityResult(v, w, s, np.zeros((2, 3, 3)), solves=3, iterations=2)

    x = np.array([[20.0, 20.0, 20.0] + d, [20.0, 20.0, 20.0]])
    f = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    out = lubricated_mobility(mobility, box, x, a, mu, f, None, 2.2, dipole="stresslet", pairs=all_pairs(box, x))
    direct = lubricated_velocities(fn, box, x, a, lub, force=f, pairs=all_pairs(box, x))
    assert out.mobility.velocity == pytest.approx(direct.velocity, rel=1e-12)
    assert out.pairs == 1 and out.dipole[0, 0] < 0  # lubrication resists the separation
    calls = direct.mobility_calls
    assert out.mobility.solves == 3 * calls and out.mobility.iterations == 2 * calls


def test_no_close_pair_costs_one_solve():
    lub = Lubrication(range_radii=2.2)
    box = Box([20.0, 20.0, 20.0])
    x = np.array([[2.0, 2.0, 2.0], [8.0, 2.0, 2.0]])
    d = x[0] - x[1]
    fn, calls = pair_model_mobility(d, 1.0, 1.0, lub)
    res = lubricated_velocities(fn, box, x, 1.0, lub, force=np.ones((2, 3)), pairs=all_pairs(box, x))
    assert len(calls) == 1 and res.mobility_calls == 1 and len(res.pair_forces) == 0


def test_lubricated_spectral_fcm_pair_gives_the_exact_two_sphere_resistance():
    # End to end with this project's FCM: an isolated pair (box 16a, sigma = 2.26 grid spacings)
    # first reproduces table 2-5 (what the correction assumes FCM resolves), then with the
    # correction added reproduces the exact two-sphere resistance of table 2-4.
    from fcmfem.mobility import solve_mobility
    from fcmfem.spectral import SpectralBackend

    a, mu, eps = 0.7, 1.3, 0.1
    L = 16 * a
    backend = SpectralBackend([L, L, L], mu, (64, 64, 64))
    box = Box([L, L, L])
    r = (2 + eps) * a
    x = np.array([[L / 2 + r / 2, L / 2, L / 2], [L / 2 - r / 2, L / 2, L / 2]])
    exact = exact_pair_resistance(np.array(eps))
    table = fcm_pair_resistance(eps, "dipole")

    def mobility(f, t):
        return solve_mobility(backend, x, a, f, t, None, "stresslet", rtol=1e-8)

    from fcmfem.interactions import lubricated_mobility

    for k, direction in enumerate((np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))):
        f = 0.2 * np.array([direction, -direction])
        plain = mobility(f, None)
        gamma = 2 * 0.2 / (6 * np.pi * mu * a * ((plain.velocity[0] - plain.velocity[1]) @ direction))
        # measured 0.04% (axial), 0.18% (tangential) off the polynomial fits; periodic images
        # and grid resolution give up to 0.8% at a 12a box, so 1%
        check_close(f"spectral FCM pair at gap 0.1a: {('axial', 'tangential')[k]} resistance", gamma,
                    float(table[k]), rtol=0.01, reference="thesis table 2-5 (FCM pair resistance fits)",
                    tolerance_from="periodic images and grid: up to 0.8% at a 12a box")
        lub = lubricated_mobility(mobility, box, x, a, mu, f, None, 2.2, dipole="stresslet")
        du = (lub.mobility.velocity[0] - lub.mobility.velocity[1]) @ direction
        # FCM's own deviation from table 2-5 carries over, diluted by gamma/exact: 1%
        check_close(f"lubricated FCM pair at gap 0.1a: {('axial', 'tangential')[k]} resistance",
                    2 * 0.2 / (6 * np.pi * mu * a * du), float(exact[k]), rtol=0.01,
                    reference="exact two-sphere resistance, thesis table 2-4 (Jeffrey & Onishi)",
                    tolerance_from="FCM's 1% deviation from table 2-5, diluted")


def test_thesis_barrier_in_scene_units_keeps_its_dimensionless_strength():
    """F_ref = 0.3 of table 2-6 was set in the thesis's units: box 2 pi on 128 points, a = 1.5
    sqrt(pi) dx (sigma = 1.5 dx), mu = gamma = 1.  What matters physically is the barrier over the
    Stokes drag of a sphere moving at the shear velocity, F / (6 pi mu a . gamma a): the same in
    any scene's units.  Checked for scenes with other mu, gamma and a, the thesis's radius
    computed here from its grid (not from repulsion.THESIS_RADIUS)."""
    from fcmfem.repulsion import thesis_repulsion_force

    a_thesis = 1.5 * np.sqrt(np.pi) * (2 * np.pi / 128)
    strength = 0.3 / (6 * np.pi * a_thesis**2)  # mu = gamma = 1 in the thesis
    for mu, gamma, a in ((1.0, 1.0, 1.0), (2.5e-3, 40.0, 3e-6), (7.0, -0.2, 12.0)):
        f = thesis_repulsion_force(1.0, mu, gamma, a)
        assert f / (6 * np.pi * mu * a * abs(gamma) * a) == pytest.approx(strength, rel=1e-12)
    # the docs' number: 17.6 mu gamma a^2 for equal spheres
    assert thesis_repulsion_force(1.0, 1.0, 1.0, 1.0) == pytest.approx(17.6, abs=0.05)
