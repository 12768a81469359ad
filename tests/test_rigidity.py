"""The rigidity (stresslet) iteration of dense lubricated suspensions: the coupled GMRES of
``coupled.py`` against the nested scheme, its tolerances checked by independent solves, its
cost at phi ~ 0.35, unconverged iterations reported in results.json, and the pair-block
preconditioner of ``preconditioner.py`` (its blocks against the FFT solver's, SPD, PCG = CG)."""

import numpy as np
import pytest

from fcmfem import interactions
from fcmfem.coupled import PairGuess, coupled_lubricated_mobility
from fcmfem.domains import make_domain
from fcmfem.dynamics import FCMModel, integrate
from fcmfem.forcing import dipole_tensor, from_traceless5, to_traceless5
from fcmfem.mobility import INNER_SHARE, ShearFlow, solve_mobility, strain_scale
from fcmfem.placement import random_positions
from fcmfem.preconditioner import pair_block, pair_preconditioner, positive_definite_above
from fcmfem.run import run_table
from fcmfem.spectral import SpectralBackend

MU, GAMMA = 1.0, 1.0
COUNT, PHI = 30, 0.35
BOX = (COUNT * 4.0 / 3.0 * np.pi / PHI) ** (1.0 / 3.0)  # 7.1 radii
GRID = (24, 24, 24)  # sigma = 1.9 grid spacings: coarse, but the same discrete operator for both schemes
BARRIER = {"force": 4.0 * np.pi, "range": 2.2}  # ~ the thesis's barrier (table 2-6) for mu = a = gamma = 1


@pytest.fixture(scope="module")
def dense():
    """30 spheres at phi = 0.35 with some near-contacts (min_gap 0: the placement's relaxation
    leaves gaps down to ~1e-3 a), a spectral backend and the shear."""
    domain = make_domain("periodic", [BOX] * 3, GAMMA)
    radii = np.ones(COUNT)
    positions = random_positions(domain, radii, seed=4)
    backend = SpectralBackend([BOX] * 3, MU, GRID, truncation=5.0)
    return domain, radii, positions, backend


def _coupled(dense, rtol, **kw):
    domain, radii, positions, backend = dense
    return coupled_lubricated_mobility(backend, domain, positions, radii, MU, background=ShearFlow.of_domain(domain),
                                       rtol=rtol, **kw)


def _nested(dense, rtol, lub_rtol):
    domain, radii, positions, backend = dense

    def mobility(f, t):
        return solve_mobility(backend, positions, radii, f, t, ShearFlow.of_domain(domain), "stresslet", rtol=rtol)

    return interactions.lubricated_mobility(mobility, domain, positions, radii, MU, rtol=lub_rtol, maxiter=60)


def test_coupled_and_nested_schemes_agree(dense):
    tight_c = _coupled(dense, 1e-10, lubrication_rtol=1e-10)
    tight_n = _nested(dense, 1e-10, 1e-10)
    assert tight_c.pairs > 10 and tight_c.mobility.info["converged"]
    for attr in ("velocity", "angular_velocity", "stresslet"):
        a, b = getattr(tight_c.mobility, attr), getattr(tight_n.mobility, attr)
        # both solve the same linear system to 1e-10 (rigidity) and 1e-10 (pairs): they agree
        # far below any physical accuracy; 1e-7 leaves room for the conditioning (~10^2 through
        # the lubrication resistances of gaps ~1e-3 a)
        assert np.linalg.norm(a - b) <= 1e-7 * np.linalg.norm(b), attr
    # at the default tolerances (rigidity 1e-6, pairs 1e-4) the coupled answer is as close to
    # the converged one as the nested answer is (measured: 10x closer for 200 spheres)
    loose_c, loose_n = _coupled(dense, 1e-6), _nested(dense, 1e-6, 1e-4)
    for attr in ("velocity", "stresslet"):
        ref = getattr(tight_c.mobility, attr)
        err_c = np.linalg.norm(getattr(loose_c.mobility, attr) - ref)
        err_n = np.linalg.norm(getattr(loose_n.mobility, attr) - ref)
        assert err_c <= max(2.0 * err_n, 1e-6 * np.linalg.norm(ref)), attr
    assert loose_c.mobility.iterations < loose_n.mobility.iterations / 3


def test_coupled_solution_meets_both_conditions_in_an_independent_solve(dense):
    """A fresh solve of the returned forcing (every monopole, the stresslets) is rigid to rtol
    (eq 2-11) and its velocities reproduce the pair forces f = -R_c (U_i - U_j) (section 3-5)."""
    domain, radii, positions, backend = dense
    rtol = 1e-6
    out = _coupled(dense, rtol)
    n = positions.shape[0]
    forces = out.pair_forces.particle_forces(n)
    m = backend.solve(positions, radii, forces, dipole_tensor(None, out.mobility.stresslet, n))
    bg = ShearFlow.of_domain(domain).moments(positions, radii)
    strain = to_traceless5(bg.strain + m.strain)
    scale = strain_scale(GAMMA, bg.velocity + m.velocity, bg.angular_velocity + m.angular_velocity, radii)
    # the iteration's own residual is read from the Arnoldi relation; a new FFT solve differs by
    # round-off only, so the tolerance holds to within a few percent of itself
    assert np.linalg.norm(strain) <= 1.05 * rtol * scale
    # the iteration assembles the velocities from its products, each solved only as accurately
    # as the inexact GMRES needs (INNER_SHARE of the tolerance's share; the spectral backend cuts
    # envelopes and precision to match): an exact solve differs by at most that much per
    # iteration (measured 3.8e-8 against this bound of 9e-7; 8e-15 with exact products)
    v_dist = np.abs(out.mobility.velocity - bg.velocity).max()
    bound = INNER_SHARE * out.mobility.iterations * rtol * v_dist
    assert np.abs(bg.velocity + m.velocity - out.mobility.velocity).max() <= bound
    lub = interactions.Lubrication(range_radii=2.2, viscosity=MU)
    lp = interactions.lubrication_pairs(domain, positions, radii, lub)
    f = lp.forces(bg.velocity + m.velocity).force
    # the pair residual meets 1e-4 of the relative velocities (in practice ~1e-6: the
    # rigidity tolerance binds first), so the forces agree to a few 1e-4 of their norm
    assert np.linalg.norm(f - out.pair_forces.force) <= 3e-4 * np.linalg.norm(f)


def test_warm_start_from_the_answer_needs_no_iteration(dense):
    first = _coupled(dense, 1e-6)
    again = _coupled(dense, 1e-6, initial_stresslet=first.mobility.stresslet, initial_pairs=first.pair_velocity)
    assert again.mobility.iterations <= 1  # the first solve of (S, x) already meets both tolerances
    assert np.allclose(again.mobility.velocity, first.mobility.velocity, rtol=0,
                       atol=1e-5 * np.abs(first.mobility.velocity).max())


def test_pair_guess_matches_pairs_by_index():
    x = np.arange(9.0).reshape(3, 3)
    guess = PairGuess.of_pairs(np.array([3, 0, 1]), np.array([4, 2, 5]), x, -2.0 * x, 6)
    i, j = np.array([0, 1, 2]), np.array([2, 5, 3])
    got = guess.lookup(i, j, 6)
    assert np.array_equal(got, [[3.0, 4.0, 5.0], [6.0, 7.0, 8.0], [0.0, 0.0, 0.0]])  # (2,3) is new
    assert not np.any(guess.lookup(np.array([0]), np.array([2]), 7))  # another particle count
    # with the resistance the forces were made of, force and velocity continuity agree
    same = guess.lookup(i, j, 6, np.broadcast_to(2.0 * np.eye(3), (3, 3, 3)), np.ones(3))
    assert np.allclose(same, got)
    # a pair become much stiffer (a closing gap) keeps about its force: x = (R + k)^-1 (-f + k x_old)
    stiff = guess.lookup(i, j, 6, np.broadcast_to(1e6 * np.eye(3), (3, 3, 3)), np.ones(3))
    assert np.allclose(stiff[:2], (2.0 + 1.0) * got[:2] / (1e6 + 1.0), rtol=1e-12)


def test_dense_lubricated_suspension_needs_at_most_20_iterations_per_evaluation(dense):
    domain, radii, positions, backend = dense
    counts = {}
    for scheme in ("coupled", "nested"):
        model = FCMModel(backend, make_domain("periodic", [BOX] * 3, GAMMA), radii, MU, repulsion=BARRIER,
                         lubrication={"range": 2.2}, rigidity_scheme=scheme)
        integrate(model, positions, 0.01, 2)  # RK4 start-up: 8 evaluations, 7 of them warm-started
        counts[scheme] = model.solver_summary()
    coupled, nested = counts["coupled"], counts["nested"]
    assert coupled["evaluations"] == nested["evaluations"] == 8
    assert coupled["rigidity_iterations_per_evaluation"] <= 20  # the target at phi = 0.35
    assert nested["rigidity_iterations_per_evaluation"] > 3 * coupled["rigidity_iterations_per_evaluation"]
    assert coupled["volume_fraction"] == pytest.approx(PHI, rel=1e-9)
    assert coupled["rigidity_unconverged"] == 0


SCENE = {
    "name": "dense-maxiter",
    "fluid": {"viscosity": MU},
    "domain": {"kind": "periodic", "size": [BOX] * 3, "shear_rate": GAMMA},
    "particles": {"radius": 1.0, "random": {"count": COUNT, "seed": 4}},
    "model": {"kind": "fcm", "dipole": "stresslet", "repulsion": {"range": 2.2}, "lubrication": {"range": 2.2}},
    "solver": {"backend": "spectral", "grid": list(GRID), "truncation": 5.0, "rigidity_maxiter": 3},
    "time": {"steps": 1, "dt": 0.01, "scheme": "euler"},
    "output": {"every": 1, "trajectory": False},
}


@pytest.mark.parametrize("scheme,lubrication", [("coupled", True), ("nested", True), ("coupled", False)])
def test_maxiter_reached_is_a_warning_in_results(tmp_path, scheme, lubrication):
    table = {**SCENE, "solver": {**SCENE["solver"], "rigidity_scheme": scheme},
             "model": {**SCENE["model"], **({} if lubrication else {"lubrication": None})}}
    if not lubrication:
        del table["model"]["lubrication"]
    _, res = run_table(table, tmp_path)
    solver = res["solver"]
    assert solver["rigidity_unconverged"] == solver["evaluations"] == 2
    assert any("rigidity_maxiter" in w for w in res["warnings"])
    assert solver["rigidity_iterations_per_evaluation"] > 0 and solver["volume_fraction"] == pytest.approx(PHI)
    converged = {**table, "solver": {**table["solver"], "rigidity_maxiter": 200}}
    _, res = run_table(converged, tmp_path / "ok")
    assert not any("rigidity_maxiter" in w for w in res["warnings"])


# -- the pair-block preconditioner (fcmfem/preconditioner.py) ---------------------------------


def _rigidity_block(backend, positions, col_particle):
    """Columns of the backend's rigidity matrix for the 5 stresslet components of one particle, (N,5,5)."""
    n = positions.shape[0]
    out = np.zeros((n, 5, 5))
    for b in range(5):
        c = np.zeros((n, 5))
        c[col_particle, b] = 1.0
        m = backend.solve(positions, np.ones(n), None, from_traceless5(c))
        out[:, :, b] = -to_traceless5(m.strain)
    return out


def test_pair_block_matches_the_spectral_rigidity_matrix():
    """The analytic unbounded two-sphere block K(d) against the FFT solver's own matrix entries."""
    box = 12.0
    backend = SpectralBackend([box] * 3, MU, (48, 48, 48), truncation=6.0)
    direction = np.array([1.0, 2.0, -0.7]) / np.linalg.norm([1.0, 2.0, -0.7])
    assert pair_block(np.zeros((1, 3)), [1.0], [1.0], MU)[0] == pytest.approx(
        np.eye(5) / (20.0 / 3.0 * np.pi * MU), rel=1e-12)  # d = 0: the isolated rigid sphere, exactly
    for r in (0.4, 1.2, 2.1):
        x = np.array([[6.0, 6.0, 6.0], [6.0, 6.0, 6.0] - r * direction])
        col = _rigidity_block(backend, x, 1)
        k = pair_block(x[0] - x[1], [1.0], [1.0], MU)[0]
        # periodic images (the dipole-dipole sum ~ (a/L)^3 = 6e-4 of the diagonal) and the grid
        # (sigma' = 1.8 spacings: the diagonal itself is within 1.5% of 1/((20/3) pi mu a^3))
        # separate the two: 2% of the diagonal
        assert np.abs(col[0] - k).max() <= 0.02 * col[1].diagonal().mean(), r


def test_pair_preconditioner_is_symmetric_positive_definite(dense):
    domain, radii, positions, backend = dense
    pre = pair_preconditioner(backend, positions, radii, MU)
    assert pre.i.size > 5 and len(set(pre.i) | set(pre.j)) == 2 * pre.i.size  # a matching
    inv = pre.matrix()
    assert np.abs(inv - inv.T).max() <= 1e-12 * np.abs(inv).max()
    assert np.linalg.eigvalsh(inv).min() > 0.0


def test_preconditioned_and_plain_cg_agree_and_an_overlapping_pair_costs_little():
    """PCG and CG give one answer; an overlapping pair, exactly inverted by its block, converges fast.

    Two spheres 0.6 a apart (what a plain periodic image across a Lees-Edwards boundary can do)
    and a third nearby, in shear."""
    box = 10.0
    backend = SpectralBackend([box] * 3, MU, (32, 32, 32), truncation=5.0)
    x = np.array([[5.0, 5.0, 5.0], [5.3, 5.4, 5.2], [7.4, 5.5, 4.6]])
    shear = ShearFlow(GAMMA, 0.5 * box)
    res = {pc: solve_mobility(backend, x, 1.0, background=shear, rtol=1e-10, preconditioner=pc)
           for pc in ("none", "pairs")}
    for attr in ("velocity", "angular_velocity", "stresslet"):
        a, b = getattr(res["pairs"], attr), getattr(res["none"], attr)
        # both meet the rigidity tolerance 1e-10 of the same SPD system; its condition number
        # (~10 here) bounds the difference of the solutions at ~1e-9 relative
        assert np.linalg.norm(a - b) <= 1e-8 * np.linalg.norm(b), attr
    assert res["pairs"].iterations < res["none"].iterations
    fast, plain = (solve_mobility(backend, x, 1.0, background=shear, rtol=1e-6, preconditioner=pc)
                   for pc in ("pairs", "none"))
    # M^-1 A = I up to the third sphere's coupling and the images: measured 6 iterations to 1e-6
    # against plain CG's 12
    assert fast.iterations <= 7 and fast.iterations < plain.iterations


def test_positive_definite_check_agrees_with_the_eigenvalues():
    """The batched Cholesky shortcut gives the eigenvalue test's answer block by block, passing or not."""
    rng = np.random.default_rng(8)
    a = rng.normal(size=(50, 10, 10))
    blocks = a @ np.transpose(a, (0, 2, 1)) + 0.5 * np.eye(10)
    floor = np.linalg.eigvalsh(blocks)[:, 0] * rng.choice([0.5, 2.0], 50)  # half above, half below
    floor[:10] = 1e-8
    assert positive_definite_above(blocks[:10], floor[:10]).all()  # the shortcut's path
    assert np.array_equal(positive_definite_above(blocks, floor), np.linalg.eigvalsh(blocks)[:, 0] > floor)
