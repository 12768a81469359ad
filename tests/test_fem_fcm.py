"""FCM physics on the FE backend against independent truth.

Truth used here:
* exact periodic FCM moments and fields by direct Fourier sums (tests/fourier_fcm.py);
* the Gaussian-regularised Oseen tensor, eq 2-8, and its dipole derivative (tests/fcm_analytic.py);
* the rigid sphere in a pure strain, eq 2-24, and the stresslet (20/3) pi mu a^3 E;
* Hasimoto's periodic drag, V 6 pi mu a / F = 1 - 2.837 a/L + O((a/L)^3).

Meshes are small (6^3 to 10^3 cubes, 7k to 30k dofs); each backend is built once per module.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("dolfinx")
pytest.importorskip("dolfinx_mpc")

import fcm_analytic as fa  # noqa: E402
import fourier_fcm as ff  # noqa: E402
from validation import check_bound, check_close  # noqa: E402

from fcmfem import forcing  # noqa: E402
from fcmfem.mobility import ShearFlow, solve_mobility  # noqa: E402
from fcmfem.fem import FEMBackend  # noqa: E402

L = 2 * np.pi
MU = 1.0
HASIMOTO = -2.8373
CENTRE = np.array([[L / 2 + 0.3, L / 2 + 0.1, L / 2 - 0.2]])  # off the mesh's symmetry points
UNIT_F = np.array([[1.0, 0.0, 0.0]])
UNIT_T = np.array([[0.0, 0.0, 1.0]])

_BACKENDS: dict = {}


def periodic(n: int) -> FEMBackend:
    """Periodic box of side 2 pi with n^3 cubes (cached for the module)."""
    if n not in _BACKENDS:
        _BACKENDS[n] = FEMBackend("periodic", [L, L, L], MU, cells=(n, n, n), rtol=1e-9)
    return _BACKENDS[n]


def oseen_points() -> np.ndarray:
    """Sample offsets (12,3) from the sphere centre, at 0.5a..2a in random directions."""
    rng = np.random.default_rng(4)
    dirs = rng.normal(size=(12, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    return dirs * np.linspace(0.5, 2.0, 12)[:, None]


@pytest.fixture(scope="module")
def refinement():
    """V and Omega of one sphere (a = 1) on 6^3, 8^3, 10^3 meshes, the exact values, and the
    10^3 field of the unit force sampled at :func:`oseen_points`."""
    radii = np.array([1.0])
    exact_v = ff.moments([L] * 3, MU, CENTRE, radii, UNIT_F, None).velocity
    exact_o = ff.moments([L] * 3, MU, CENTRE, radii, None, forcing.dipole_tensor(UNIT_T, None, 1)).angular_velocity
    rows = []
    for n in (6, 8, 10):
        be = periodic(n)
        o = be.solve(CENTRE, radii, None, forcing.dipole_tensor(UNIT_T, None, 1)).angular_velocity
        v = be.solve(CENTRE, radii, UNIT_F, None).velocity
        rows.append((be.mesh_size(), v, o))
    field = be.sample_velocity(CENTRE + oseen_points())
    return rows, exact_v, exact_o, field


def fitted_rate(h: np.ndarray, err: np.ndarray) -> float:
    """Slope of log(err) against log(h) by least squares."""
    return float(np.polyfit(np.log(h), np.log(err), 1)[0])


def test_velocities_converge_to_exact_periodic_fcm(refinement):
    rows, exact_v, exact_o, _ = refinement
    h = np.array([r[0] for r in rows])
    ev = np.array([np.abs(r[1] - exact_v).max() for r in rows]) / np.abs(exact_v).max()
    eo = np.array([np.abs(r[2] - exact_o).max() for r in rows]) / np.abs(exact_o).max()
    # P2 velocity errors are O(h^3) in L2 and the filtered moments are L2 functionals of u;
    # measured rates 3.5 (V) and 3.0 (Omega) on 6..10: assert at least 2.5
    ref = "exact periodic FCM by direct Fourier sums (tests/fourier_fcm.py)"
    why = "P2 velocity error O(h^3): moments converge at rate 3, asserted > 2.5"
    check_bound("FE P2 periodic: convergence rate of V (6^3..10^3 cells)", fitted_rate(h, ev), above=2.5,
                reference=ref, tolerance_from=why)
    check_bound("FE P2 periodic: convergence rate of Omega (6^3..10^3 cells)", fitted_rate(h, eo), above=2.5,
                reference=ref, tolerance_from=why)
    # finest mesh (10^3, h/sigma' = 2.4): measured 1.7e-3 and 2.0e-2
    assert ev[-1] < 3e-3 and eo[-1] < 3e-2


def test_single_sphere_drag_recovers_stokes_and_hasimoto():
    """V 6 pi mu a / F over a/L, fitted: the intercept is Stokes drag, the slope Hasimoto's.

    The cubic coefficient c3 is taken from the exact periodic FCM sums (fitted over a/L in
    0.04..0.2), so that only the intercept and the slope are fitted to the FE values.
    """
    xs = np.linspace(0.04, 0.25, 12)
    truth = np.array([ff.moments([1.0 / x] * 3, MU, np.full((1, 3), 0.5 / x), np.array([1.0]),
                                 UNIT_F, None).velocity[0, 0] for x in xs]) * 6 * np.pi * MU
    c3, c2, c1, c0 = np.polyfit(xs, truth, 3)
    # the exact sums themselves start at 1 with Hasimoto's slope (fit over 12 points)
    assert c0 == pytest.approx(1.0, abs=2e-3) and c1 == pytest.approx(HASIMOTO, rel=2e-2)

    be = periodic(8)
    radii = (1.0, 1.25, 1.5)
    x = np.array(radii) / L
    y = np.array([be.solve(CENTRE, np.array([a]), UNIT_F, None).velocity[0, 0] * 6 * np.pi * MU * a
                  for a in radii])
    b1, b0 = np.polyfit(x, y - c3 * x**3 - c2 * x**2, 1)
    # mesh errors 0.45%..0.1% over this range (the mesh is finer relative to larger spheres)
    # shift the intercept by < 1% and the slope by < 0.1
    check_close("FE single sphere: Stokes drag (a/L -> 0 intercept)", b0, 1.0, atol=1e-2,
                reference="Stokes: V = F/(6 pi mu a)", tolerance_from="P2 mesh error 0.1-0.45% on 8^3 cells")
    check_close("FE single sphere: periodic drag slope in a/L", b1, HASIMOTO, atol=0.1,
                reference="Hasimoto 1959: -2.8373", tolerance_from="mesh errors shift a 3-point slope by < 0.1")


def test_single_sphere_rotation(refinement):
    """Omega 8 pi mu a^3 / T -> 1 as a/L -> 0, and the FE value follows the exact periodic one."""
    xs = np.linspace(0.04, 0.2, 9)
    dip = forcing.dipole_tensor(UNIT_T, None, 1)
    truth = np.array([ff.moments([1.0 / x] * 3, MU, np.full((1, 3), 0.5 / x), np.array([1.0]), None, dip)
                      .angular_velocity[0, 2] for x in xs]) * 8 * np.pi * MU
    c3, _, _, c0 = np.polyfit(xs, truth, 3)
    # Lomholt & Maxey's sigma' gives exactly T/(8 pi mu a^3) in an unbounded fluid
    assert c0 == pytest.approx(1.0, abs=1e-3)
    rows, _, exact_o, _ = refinement
    fe = rows[-1][2][0, 2] * 8 * np.pi * MU
    # periodic images reduce the rotation by about (a/L)^3 * 4.2 = 1.7% at a/L = 1/(2 pi);
    # the 10^3 mesh is within 2% of the exact periodic value (previous test)
    check_close("FE single sphere: rotation Omega 8 pi mu a^3 / T, periodic L = 2 pi a", fe,
                exact_o[0, 2] * 8 * np.pi * MU, rtol=2.5e-2,
                reference="exact periodic FCM (Fourier sums); 1 - (4 pi/3)(a/L)^3",
                tolerance_from="P2 on 10^3 cells: Omega converges at rate 3, 2% at h/sigma' = 2.4")
    assert fe == pytest.approx(1.0, abs=5e-2)


def test_oseen_field_near_the_sphere(refinement):
    """The sampled FE field of a unit force vs eq 2-8 plus the periodic image correction.

    The image correction c(x) = u_periodic(x) - O(x, sigma) F is computed from the exact
    Fourier sums; near the sphere it is a nearly uniform backflow close to Hasimoto's
    -2.837 F / (6 pi mu L) (checked below), so the FE field is eq 2-8 shifted by it.
    """
    radii = np.array([1.0])
    x = oseen_points()
    oseen = np.einsum("mij,j->mi", fa.gaussian_oseen(x, float(forcing.monopole_sigma(1.0)), MU), UNIT_F[0])
    periodic_exact = ff.field([L] * 3, MU, CENTRE, radii, CENTRE + x, UNIT_F, None)
    image = periodic_exact - oseen
    fe = refinement[3]
    scale = np.abs(oseen).max()
    # mesh error of the pointwise P2 field on 10^3 cells: measured below 1% of the peak
    np.testing.assert_allclose(fe, oseen + image, atol=2e-2 * scale)
    # the image correction within 2a is the Hasimoto backflow to within its O(r^2/L^3) variation
    hasimoto = HASIMOTO / (6 * np.pi * MU * L)
    assert np.abs(image[:, 0] - hasimoto).max() < 0.3 * abs(hasimoto)
    assert np.abs(image[:, 1:]).max() < 0.3 * abs(hasimoto)


def exact_rigid_stresslet(size, centre, a, strain):
    """Stresslet making the exact periodic filtered strain vanish: (3,3)."""
    basis = forcing.TRACELESS_BASIS
    cols = [forcing.to_traceless5(ff.moments(size, MU, centre, np.array([a]), None, b[None]).strain)[0]
            for b in basis]
    c = np.linalg.solve(np.array(cols).T, -forcing.to_traceless5(strain[None])[0])
    return forcing.from_traceless5(c[None])[0]


def test_shear_stresslet_and_disturbance():
    """A free sphere in simple shear: S = (20/3) pi mu a^3 E and the disturbance of eq 2-24."""
    be = periodic(8)
    rate, a = 1.0, 1.0
    shear = ShearFlow(rate=rate, y0=CENTRE[0, 1])
    res = solve_mobility(be, CENTRE, np.array([a]), background=shear, dipole="stresslet", rtol=1e-7)
    strain = np.zeros((3, 3))
    strain[0, 1] = strain[1, 0] = 0.5 * rate
    s_exact = exact_rigid_stresslet([L] * 3, CENTRE, a, strain)
    s_unbounded = 20.0 / 3.0 * np.pi * MU * a**3 * strain
    # exact periodic FCM vs the unbounded rigid sphere: the lattice lowers S by 1.2% at a/L = 0.16
    assert s_exact[0, 1] == pytest.approx(s_unbounded[0, 1], rel=0.02)
    # FE on 8^3 (h/sigma' = 3) vs the exact periodic stresslet: filtered gradients, ~2% mesh error
    check_close("FE sphere in shear: stresslet S_xy", res.stresslet[0], s_exact, atol=3e-2 * s_exact[0, 1],
                reference="exact periodic FCM; (20/3) pi mu a^3 E unbounded",
                tolerance_from="filtered gradients on 8^3 P2 cells: ~2% mesh error")
    # free sphere: it translates with the local fluid and rotates at -rate/2
    np.testing.assert_allclose(res.velocity, 0.0, atol=2e-3 * rate * a)
    assert res.angular_velocity[0, 2] == pytest.approx(-0.5 * rate, abs=2e-2 * rate)

    # disturbance along the extensional axis beyond 1.25 a: eq 2-24 plus the periodic images
    # (exact periodic FCM field minus the free-space FCM field of the same stresslet)
    dist = np.linspace(1.25, 2.5, 6)
    x = np.outer(dist, np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0))
    be.solve(CENTRE, np.array([a]), None, res.stresslet)
    fe = be.sample_velocity(CENTRE + x)
    sd = float(forcing.dipole_sigma(a))
    image = (ff.field([L] * 3, MU, CENTRE, np.array([a]), CENTRE + x, None, s_exact[None])
             - fa.fcm_stresslet_field(x, s_exact, sd, MU))
    analytic = fa.rigid_sphere_strain_disturbance(x, strain, a)
    # Free-space FCM reproduces eq 2-24 within 2% beyond 1.25 a (fig 2-3b, checked here with
    # fcm_analytic).  The sampled P2 field on 8^3 cells adds a pointwise error measured at 7%
    # (1.25 a) to 3% (2.5 a) against the exact periodic field: bound 12% overall, 5% beyond 2a.
    err = np.linalg.norm(fe - (analytic + image), axis=1) / np.linalg.norm(analytic, axis=1)
    check_bound("FE sphere in shear: disturbance along the extensional axis, r >= 1.25a", err.max(), below=0.12,
                reference="eq 2-24 (rigid sphere in pure strain) + periodic images",
                tolerance_from="FCM vs eq 2-24 2% (fig 2-3b) + sampled P2 field 7% at 1.25a on 8^3")
    assert err[dist >= 2.0].max() < 0.05, err
    free = fa.fcm_stresslet_field(x, s_unbounded, sd, MU)
    assert np.max(np.linalg.norm(free - analytic, axis=1) / np.linalg.norm(analytic, axis=1)) < 0.02


def test_free_sphere_at_mid_gap_of_couette():
    """A free rigid sphere at the centre of a Couette cell moves with the fluid (V = 0).

    The structured mesh and the domain are invariant under inversion through the centre,
    which maps the Couette problem onto itself with u -> -u: V = 0 to solver tolerance.  The
    rotation is -rate/2 up to the wall images of the stresslet (O((a/d)^3) with d = 3a).
    """
    size = np.array([6.0, 6.0, 6.0])
    be = FEMBackend("couette", size, MU, cells=(6, 6, 6), rtol=1e-10)
    rate = 2.0
    centre = 0.5 * size[None]
    res = solve_mobility(be, centre, np.array([1.0]), background=ShearFlow(rate, 0.5 * size[1]),
                         dipole="stresslet", rtol=1e-8)
    # MINRES stops at rtol 1e-10 of the preconditioned residual, the rigidity CG at 1e-8;
    # measured |V| = 5e-7 rate a (a mesh without the symmetry gives 1e-3): bound 2e-6
    np.testing.assert_allclose(res.velocity, 0.0, atol=2e-6 * rate)
    assert res.angular_velocity[0, 2] == pytest.approx(-0.5 * rate, rel=3e-2)
    # 3a from both walls: the envelope mass beyond them is 1e-7, below the warning threshold
    assert not any("wall" in w for w in be.warnings(centre, np.array([1.0])))


def test_regularised_oseen_formula_is_consistent():
    """Our reading of eq 2-8 (see fcm_analytic): divergence-free, exact centre value, Stokeslet far away."""
    sigma = 0.5
    o = lambda x: fa.gaussian_oseen(x, sigma, MU)  # noqa: E731
    x0 = np.array([[0.3, -0.2, 0.4]])
    h = 1e-5
    div = sum((o(x0 + h * e)[0, j, :] - o(x0 - h * e)[0, j, :]) / (2 * h) for j, e in enumerate(np.eye(3)))
    # central differences of a smooth field: truncation ~h^2, rounding ~1e-11
    np.testing.assert_allclose(div, 0.0, atol=1e-8)
    centre = 1.0 / (3 * np.sqrt(2) * np.pi**1.5 * MU * sigma)  # (2/3) int d^3k/(2pi)^3 e^(-k^2 s^2/2)/k^2
    assert o(np.array([[1e-3, 0, 0]]))[0, 0, 0] == pytest.approx(centre, rel=1e-5)
    far = np.array([[20.0, 5.0, -7.0]])
    r = np.linalg.norm(far)
    stokeslet = (np.eye(3) / r + np.outer(far[0], far[0]) / r**3) / (8 * np.pi * MU)
    # beyond 40 sigma only the sigma^2/r^3 term of eq 2-8 remains: relative size (sigma/r)^2
    np.testing.assert_allclose(o(far)[0], stokeslet, atol=2 * (sigma / r) ** 2 * np.abs(stokeslet).max())


# ----------------------------------------------------------------------------- walls as a rheometer
COUETTE = np.array([8.0, 6.0, 8.0])
SPHERES = np.array([[2.0, 2.5, 3.0], [5.5, 3.8, 5.0], [4.0, 3.0, 1.5]])
SPHERE_RADII = np.array([1.0, 0.8, 0.9])


@pytest.fixture(scope="module")
def couette_backend():
    be = FEMBackend("couette", COUETTE, 1.3, cells=(8, 6, 8), rtol=1e-11)
    yield be
    be.close()


def test_wall_stress_of_force_free_rigid_spheres_is_their_stresslet_stress(couette_backend):
    """Force-free spheres between walls sheared at gamma: the mean shear stress of the two walls
    is mu gamma + (1/V) sum S_xy (eq 2-56), the walls measuring what the particles carry.

    Testing the discrete equations with v = y e_x (in the P2 space) gives it exactly, up to
    the envelope quadrature's first moment int y d_y Delta' = -1 (its error is below 1e-5 at
    the automatic degree, docs/fem.md) and the MINRES tolerance: rtol 1e-5 of the particle
    stress.  The flux gauge's uniform pressure gradient shifts the two walls apart by equal
    and opposite amounts, which the mean removes.
    """
    be, mu, gamma = couette_backend, 1.3, 0.7
    res = solve_mobility(be, SPHERES, SPHERE_RADII, background=ShearFlow(gamma, COUETTE[1] / 2),
                         dipole="stresslet", rtol=1e-10, final_field=True)
    wall = mu * gamma + be.wall_shear_stress()
    particle = res.stresslet[:, 0, 1].sum() / np.prod(COUETTE)
    assert particle > 0.02 * mu * gamma  # a real particle stress is being measured
    check_close("FE Couette: wall shear stress - mu gamma = particle stresslet stress", wall.mean() - mu * gamma,
                particle, rtol=1e-5, reference="eq 2-56 (Batchelor's particle stress) from the stresslets",
                tolerance_from="exact identity of the weak form; solver rtol 1e-10")
    assert abs(wall[0] - wall[1]) > 1e-3 * particle  # this configuration drives a net flux


def test_wall_stress_of_a_force_dipole(couette_backend):
    """Two spheres pushed apart along x by +-F (a force dipole, no shear): the walls carry
    -(1/V) sum_n y_n F_x,n, the pair-dipole stress of eq 2-56, to the first moment
    int y Delta = y_n of the discrete envelopes.  Sphere 0 (y = 2.5) has its envelope cut by
    the wall beyond 4.4 sigma, which moves that moment by ~1e-5 (measured 1.3e-5): rel 1e-4."""
    be = couette_backend
    force = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    be.solve(SPHERES, SPHERE_RADII, force, None)
    expected = -(SPHERES[:, 1] * force[:, 0]).sum() / np.prod(COUETTE)
    assert be.wall_shear_stress().mean() == pytest.approx(expected, rel=1e-4)


def test_fluid_alone_and_a_centred_sphere(couette_backend):
    """No forcing: the disturbance puts no stress on the walls (the total is mu gamma exactly).
    One force-free sphere at mid-gap: both walls carry the same stress (mirror symmetry
    y -> Ly - y)."""
    be, gamma = couette_backend, 1.0
    be.solve(SPHERES, SPHERE_RADII, None, np.zeros((3, 3, 3)))
    np.testing.assert_allclose(be.wall_shear_stress(), 0.0, atol=1e-14)
    centre = np.array([[3.7, 3.0, 4.2]])
    solve_mobility(be, centre, np.array([1.0]), background=ShearFlow(gamma, 3.0), rtol=1e-10, final_field=True)
    top, bottom = be.wall_shear_stress()
    # the mesh is symmetric about y = Ly/2 up to the tetrahedra's orientation: P2 on 8 x 6 x 8
    assert top == pytest.approx(bottom, rel=1e-2)


def test_lubricated_pair_stress_is_what_the_walls_carry(tmp_path):
    """Two spheres at a gap of 0.12a in a Couette cell with lubrication (section 3-5): the walls'
    traction (wall_viscosity) and the particle stress (effective_viscosity: stresslets and the
    pair dipole, eq 2-56) are the same number.  Lubrication's tangential forces, applied without
    lubrication torques, carry an antisymmetric couple: the stress is -sum d_y F_x, not its
    symmetric part (which missed 3.5% of the lubrication's 0.0114 here).  The identity is exact
    for the discrete problem, so: to the rigidity tolerance, 1e-8 relative to mu gamma."""
    import json

    from fcmfem.cli import main

    path = tmp_path / "s.toml"
    path.write_text("""
name = "lubricated-walls"
[domain]
kind = "couette"
size = [8.0, 8.0, 8.0]
shear_rate = 1.0
[particles]
radius = 1.0
positions = [[3.25, 3.25, 4.0], [4.75, 4.75, 4.0]]
[model]
dipole = "stresslet"
lubrication = { range = 2.2 }
[solver]
cells = [10, 10, 10]
linear = "lu"
rigidity_rtol = 1e-10
""")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    st = json.loads((tmp_path / "out" / "results.json").read_text())["statistics"]
    assert st["wall_viscosity"] > 1.005  # the lubricated pair stiffens the suspension visibly
    assert st["wall_viscosity"] == pytest.approx(st["effective_viscosity"], abs=1e-8)
