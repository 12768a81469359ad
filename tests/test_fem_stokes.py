"""FE Stokes backend mechanics: quadrature, adjointness, constraints, gauges, conventions.

Physics against analytic truth is in test_fem_fcm.py; these tests check the pieces that must
be exact (to rounding or to the linear-solver tolerance) on tiny meshes.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("dolfinx")
pytest.importorskip("dolfinx_mpc")

from dolfinx import fem  # noqa: E402

from fcmfem import forcing  # noqa: E402
from fcmfem.mobility import mobility_matrix  # noqa: E402
from fcmfem.fem import FEMBackend, wall_mass_fraction  # noqa: E402
from validation import check_bound, check_close  # noqa: E402

L = 2 * np.pi


@pytest.fixture(scope="module")
def periodic_lu():
    """Periodic 5^3 box solved by a reused MUMPS factorisation (4.2k dofs)."""
    return FEMBackend("periodic", [L, L, L], 1.3, cells=(5, 5, 5), linear="lu")


@pytest.fixture(scope="module")
def periodic_iterative():
    return FEMBackend("periodic", [L, L, L], 1.3, cells=(5, 5, 5), linear="fieldsplit", rtol=1e-11)


@pytest.fixture(scope="module")
def couette_iterative():
    return FEMBackend("couette", [6.0, 4.0, 6.0], 0.7, cells=(5, 4, 5), linear="fieldsplit", rtol=1e-11)


def _quadratic(x):
    return np.stack([1 + x[0] * x[1], x[2] ** 2 - x[0], 0.5 * x[1] * x[2] + x[1]])


def _cubic(x):
    return np.stack([1 + x[0] * x[1] * x[2], x[2] ** 3 - x[0] * x[1], 0.5 * x[1] ** 2 * x[2] + x[1]])


@pytest.mark.parametrize("backend, poly", [("periodic_iterative", _quadratic), ("periodic_p3", _cubic)])
def test_basis_tabulation_matches_dolfinx(backend, poly, request):
    """Our reference tabulation on each cell reproduces DOLFINx's interpolant of a polynomial of
    the velocity degree exactly.  For P3 the edge and face dofs depend on the cell's orientation:
    DOLFINx's dofmap carries the permutations, and a wrong one would give O(1) errors."""
    be = request.getfixturevalue(backend)
    f = fem.Function(be.V)
    f.interpolate(poly)
    rng = np.random.default_rng(1)
    # stay off the periodic faces: the interpolant of a non-periodic field is not periodic
    pts = 0.1 + (L - 0.2) * rng.random((60, 3))
    cell, xi = be.quad.locate(pts)
    assert np.all(cell >= 0)
    u = be.quad.evaluate_at(cell, xi, f.x.array.reshape(-1, 3))
    # the space contains the polynomial: only rounding separates the two
    np.testing.assert_allclose(u, poly(pts.T).T, atol=1e-11)


def test_spreading_and_filtering_are_adjoint(periodic_iterative):
    """sum_i b_i.u_i = F.V + T.Omega - S:E for any discrete u (forcing.py docstring)."""
    be = periodic_iterative
    rng = np.random.default_rng(2)
    pos = np.array([[0.2, 3.0, 3.1], [4.0, 6.1, 2.0]])  # both envelopes cross faces
    radii = np.array([1.0, 0.8])
    force = rng.normal(size=(2, 3))
    torque = rng.normal(size=(2, 3))
    s = rng.normal(size=(2, 3, 3))
    s = 0.5 * (s + np.swapaxes(s, 1, 2))
    s -= np.trace(s, axis1=1, axis2=2)[:, None, None] * np.eye(3) / 3
    env, pairs = be.pairs(pos, radii)
    b, _ = be.quad.spread(pairs, env, force, forcing.dipole_tensor(torque, s, 2), be.n_blocks)
    u = rng.normal(size=(be.n_blocks, 3))
    mom = be.quad.filter(pairs, env, u, want_strain=True)
    lhs = np.sum(b * u)
    rhs = np.sum(force * mom.velocity) + np.sum(torque * mom.angular_velocity) - np.sum(s * mom.strain)
    # the same points and weights on both sides: equality up to summation rounding
    assert lhs == pytest.approx(rhs, rel=1e-11)


def test_dof_stencil_is_the_quadrature_collapsed(periodic_iterative):
    """Spreading and filtering through the per-configuration sparse matrices (what every solve
    uses) give the point-by-point quadrature's numbers: the same sums in another order, so
    they agree to rounding (1e-13 of the largest entry)."""
    be = periodic_iterative
    rng = np.random.default_rng(4)
    pos = np.array([[0.2, 3.0, 3.1], [4.0, 6.1, 2.0], [3.0, 3.2, 0.1]])  # envelopes cross faces
    radii = np.array([1.0, 0.8, 1.1])
    force = rng.normal(size=(3, 3))
    dipole = rng.normal(size=(3, 3, 3))
    env, pairs = be.pairs(pos, radii)
    st = be.quad.stencil(pairs, 3, be.n_blocks)
    b_ref, total_ref = be.quad.spread(pairs, env, force, dipole, be.n_blocks)
    b, total = be.quad.spread_stencil(st, force, dipole)
    np.testing.assert_allclose(b, b_ref, rtol=0, atol=1e-13 * np.abs(b_ref).max())
    np.testing.assert_allclose(total, total_ref, rtol=0, atol=1e-13 * np.abs(total_ref).max())
    u = rng.normal(size=(be.n_blocks, 3))
    ref = be.quad.filter(pairs, env, u, want_strain=True)
    got = be.quad.filter_stencil(st, u, want_strain=True)
    for g, r in ((got.velocity, ref.velocity), (got.angular_velocity, ref.angular_velocity), (got.strain, ref.strain)):
        np.testing.assert_allclose(g, r, rtol=0, atol=1e-13 * np.abs(r).max())
    # a dof holds entries for the few particles whose envelopes reach it, not one per point
    assert st.entries < pairs.point.size
    # the solves' own stencil, built in one fused pass without the pairs: the same sums
    fused = be.stencil(pos, radii)
    for a, r in zip((fused.mono, *fused.grad), (st.mono, *st.grad)):
        assert (a != r).nnz == 0 or abs(a - r).max() <= 1e-13 * abs(r).max()
    np.testing.assert_allclose(fused.mono_total, st.mono_total, rtol=1e-13)
    # the gradient totals cancel to ~1e-6 from terms whose absolute sum is int |grad Delta'| ~ 1/sigma'
    # ~ 2: summation rounding leaves ~1e-13 of that
    np.testing.assert_allclose(fused.grad_total, st.grad_total, rtol=0, atol=1e-12)


def test_nullspace_and_zero_mean_gauge(periodic_iterative):
    be = periodic_iterative
    assert be.nullspace.test(be.A)
    be.solve(np.array([[1.0, 2.0, 3.0]]), np.array([1.0]), np.array([[1.0, -0.5, 0.2]]), None)
    mean = [be.operator.flux(be.uh.x.array, k) / be.volume for k in range(3)]
    # gauge fixed by subtracting the computed mean: zero to rounding
    np.testing.assert_allclose(mean, 0.0, atol=1e-14)
    assert be.report()["residual"] < 1e-10


def test_lu_and_fieldsplit_agree(periodic_lu, periodic_iterative):
    """The pinned-gauge factorisation and the nullspace MINRES give the same mobility."""
    pos = np.array([[1.0, 2.0, 3.0], [5.9, 0.4, 3.5]])
    radii = np.array([1.0, 0.9])
    force = np.array([[1.0, 0.0, 0.3], [0.0, -1.0, 0.5]])
    dip = forcing.dipole_tensor(np.array([[0.0, 0.0, 1.0], [0.4, 0.0, 0.0]]), None, 2)
    a = periodic_lu.solve(pos, radii, force, dip)
    b = periodic_iterative.solve(pos, radii, force, dip)
    # the iterative solve stops at rtol 1e-11; LU is exact to rounding
    np.testing.assert_allclose(a.velocity, b.velocity, atol=1e-8 * np.abs(a.velocity).max())
    np.testing.assert_allclose(a.angular_velocity, b.angular_velocity, atol=1e-8 * np.abs(a.angular_velocity).max())


def test_periodic_images_wrap(periodic_lu):
    """A particle shifted by a whole number of cells, across a periodic face, moves the same.

    The structured mesh is invariant under shifts by one cell edge, so the two scenes are the
    same discrete problem; one envelope lies inside the box, the shifted one is cut by the
    faces x = 0 and y = 0 and must be wrapped through them.
    """
    be = periodic_lu
    dx = L / 5
    radii = np.array([1.0])
    force = np.array([[0.3, 1.0, -0.2]])
    dip = forcing.dipole_tensor(np.array([[0.0, 1.0, 0.5]]), None, 1)
    a = be.solve(np.array([[2.6, 2.7, 3.0]]), radii, force, dip)
    b = be.solve(np.array([[2.6 - 2 * dx, 2.7 - 2 * dx, 3.0]]), radii, force, dip)
    np.testing.assert_allclose(a.velocity, b.velocity, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.angular_velocity, b.angular_velocity, rtol=1e-9, atol=1e-12)


def test_periodic_mobility_is_symmetric(periodic_lu):
    pos = np.array([[1.0, 1.2, 3.0], [4.1, 5.8, 2.2]])
    m = mobility_matrix(periodic_lu, pos, np.array([1.0, 0.8]))
    # spreading and filtering are exact adjoints and the factorisation is exact to rounding
    check_bound("FE periodic mobility matrix: asymmetry |M - M^T| / |M|", np.abs(m - m.T).max() / np.abs(m).max(),
                below=1e-10, reference="reciprocity: the FCM mobility is symmetric",
                tolerance_from="adjoint spreading/filtering and an exact LU to rounding")
    assert np.all(np.linalg.eigvalsh(0.5 * (m + m.T)) > 0)  # dissipation is positive


def test_couette_mobility_is_symmetric_under_zero_flux(couette_iterative):
    pos = np.array([[1.5, 1.6, 3.0], [4.0, 2.5, 5.5]])
    m = mobility_matrix(couette_iterative, pos, np.array([0.8, 0.7]))
    # MINRES at rtol 1e-11: asymmetry at the level of the solver tolerance
    np.testing.assert_allclose(m, m.T, atol=1e-8 * np.abs(m).max())
    assert np.all(np.linalg.eigvalsh(0.5 * (m + m.T)) > 0)


def test_couette_zero_flux_convention(couette_iterative):
    be = couette_iterative
    be.solve(np.array([[3.0, 2.0, 3.0]]), np.array([0.8]), np.array([[1.0, 0.0, 1.0]]), None)
    flux = [be.operator.flux(be.uh.x.array, k) for k in range(3)]
    # the multiplier solve makes the x and z fluxes vanish to rounding; the y flux of a
    # div-free field between walls is zero by the weak incompressibility against q = y
    np.testing.assert_allclose(flux, 0.0, atol=1e-9)
    assert be.report()["net_force"] == "flux"


def test_couette_linear_profile_is_exact(couette_iterative):
    """Moving walls and no particle: P2 contains the linear profile, which must come back."""
    be = couette_iterative
    rate = 0.7
    be.solve_moving_walls(rate)
    rng = np.random.default_rng(3)
    pts = rng.random((30, 3)) * be.size
    u = be.sample_velocity(pts)
    expected = np.zeros_like(pts)
    expected[:, 0] = rate * (pts[:, 1] - 0.5 * be.size[1])
    # exact up to the MINRES tolerance (rtol 1e-11 on the lifted system)
    check_close("FE Couette: linear profile without particles", u, expected, atol=1e-8 * rate * be.size[1],
                reference="Couette flow (exact in P2)", tolerance_from="MINRES rtol 1e-11")


def test_couette_without_particle_forcing_has_no_disturbance(couette_iterative):
    be = couette_iterative
    m = be.solve(np.array([[3.0, 2.0, 3.0]]), np.array([0.8]), np.zeros((1, 3)), None)
    assert np.all(m.velocity == 0.0) and np.all(m.angular_velocity == 0.0)
    assert np.all(be.sample_velocity(np.array([[1.0, 1.0, 1.0], [5.0, 3.0, 2.0]])) == 0.0)


def test_warnings_resolution_and_walls(couette_iterative):
    be = couette_iterative
    # h = 2.0 on this mesh: a = 0.3 has sigma' = 0.14, far below the mesh
    w = be.warnings(np.array([[3.0, 2.0, 3.0]]), np.array([0.3]))
    assert any("under-resolves" in s for s in w)
    w = be.warnings(np.array([[3.0, 0.5, 3.0]]), np.array([1.0]))
    frac = wall_mass_fraction(0.5, 4.0, float(forcing.monopole_sigma(1.0)))
    assert any("wall cuts" in s and f"{frac:.4f}" in s for s in w)
    assert 0.75 < frac < 0.85  # half-width 0.5 a from the wall: erf(0.5/(sqrt 2 sigma)) ~ 0.8


def test_report_and_fields(periodic_iterative, tmp_path):
    be = periodic_iterative
    be.solve(np.array([[1.0, 2.0, 3.0]]), np.array([1.0]), np.array([[1.0, 0.0, 0.0]]), None)
    rep = be.report()
    for key in ("backend", "kind", "cells", "dofs", "degree", "linear", "iterations", "residual",
                "setup_s", "solve_s", "net_force_convention"):
        assert key in rep
    assert rep["backend"] == "fem" and rep["dofs"] == 3 * 11**3 + 6**3  # unconstrained P2 nodes x 3 + P1 nodes
    be.write_fields(tmp_path / "fields.xdmf")
    assert (tmp_path / "fields.xdmf").stat().st_size > 0 and (tmp_path / "fields.h5").stat().st_size > 0
    assert be.mesh_size() == pytest.approx(np.sqrt(3) * L / 5)


def _couette_gmsh(tmp_path_factory):
    """Run meshes/couette_graded.py as a user would; return the .msh path."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "meshes" / "couette_graded.py"
    path = tmp_path_factory.mktemp("mesh") / "couette.msh"
    cmd = [sys.executable, str(script), "--size", "6", "3", "6", "--h-bulk", "1.2", "--h-wall", "0.6",
           "--grading", "0.3", "--point", "3", "1.5", "3", "--h-point", "0.5", "--out", str(path)]
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    return path


@pytest.fixture(scope="module")
def couette_gmsh(tmp_path_factory):
    """A graded, point-refined gmsh Couette mesh (1.7k tetrahedra) with LU."""
    return FEMBackend("couette", [6.0, 3.0, 6.0], 1.0, mesh=str(_couette_gmsh(tmp_path_factory)), linear="lu")


def test_gmsh_mesh_periodic_nodes_match(couette_gmsh):
    """Every slave dof on x = Lx or z = Lz has one master with coefficient 1: nodes coincide."""
    c = couette_gmsh.cv
    assert c.owned_slaves.size > 0
    assert np.unique(c.k_slave).size == c.k_slave.size
    np.testing.assert_allclose(c.k_coeff, 1.0, atol=1e-12)
    # graded towards the walls and the refinement point: cells there are smaller than in the bulk
    assert couette_gmsh.mesh_size() > 1.0


def test_gmsh_couette_exact_and_symmetric(couette_gmsh):
    be = couette_gmsh
    be.solve_moving_walls(1.0)
    pts = np.random.default_rng(5).random((25, 3)) * be.size
    expected = np.zeros_like(pts)
    expected[:, 0] = pts[:, 1] - 1.5
    # LU: exact to rounding on an unstructured mesh too
    np.testing.assert_allclose(be.sample_velocity(pts), expected, atol=1e-10)
    m = mobility_matrix(be, np.array([[0.3, 1.5, 3.0], [3.0, 1.0, 5.8]]), np.array([0.6, 0.5]))
    np.testing.assert_allclose(m, m.T, atol=1e-10 * np.abs(m).max())


def test_kernel_cached_forms_equal_the_definitions():
    """forcing.spread_with_kernels / filter_with_kernels reproduce spread / filter_points."""
    rng = np.random.default_rng(6)
    env = forcing.Envelopes.from_radii(np.array([1.0, 0.7]))
    d = rng.normal(size=(200, 3))
    particle = rng.integers(0, 2, size=200)
    force, dip = rng.normal(size=(2, 3)), rng.normal(size=(2, 3, 3))
    w, u = rng.random(200), rng.normal(size=(200, 3))
    k = forcing.envelope_kernels(d, particle, env)
    np.testing.assert_allclose(forcing.spread_with_kernels(particle, k, force, dip),
                               forcing.spread(d, particle, env, force, dip), rtol=1e-13, atol=1e-15)
    a = forcing.filter_with_kernels(particle, w, u, k, 2)
    b = forcing.filter_points(d, particle, w, u, env)
    for x, y in ((a.velocity, b.velocity), (a.angular_velocity, b.angular_velocity), (a.strain, b.strain)):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-15)


@pytest.fixture(scope="module")
def periodic_p3():
    """Taylor-Hood P3-P2 on a periodic 3^3 box (6.2k dofs)."""
    return FEMBackend("periodic", [L, L, L], 1.3, cells=(3, 3, 3), degree=3, linear="fieldsplit", rtol=1e-11)


def test_p3_mobility_is_symmetric(periodic_p3):
    pos = np.array([[1.0, 2.0, 3.0], [4.0, 3.5, 1.2]])
    m = mobility_matrix(periodic_p3, pos, np.array([1.0, 0.8]))
    # adjoint spreading/filtering: symmetric to the solver tolerance (rtol 1e-11)
    np.testing.assert_allclose(m, m.T, atol=1e-8 * np.abs(m).max())


def test_p3_is_closer_to_exact_fcm_than_p2():
    """One more order of accuracy: on the same 6^3 mesh P3-P2 errs far less than P2-P1."""
    import fourier_fcm as ff

    pos = np.array([[L / 2 + 0.3, L / 2 + 0.1, L / 2 - 0.2], [1.0, 2.0, 5.5]])
    radii = np.array([1.0, 0.9])
    force = np.array([[1.0, 0.3, -0.2], [0.0, -1.0, 0.4]])
    exact = ff.moments([L] * 3, 1.0, pos, radii, force, None).velocity
    errs = {}
    for degree, linear in ((2, "lu"), (3, "fieldsplit")):
        be = FEMBackend("periodic", [L, L, L], 1.0, cells=(6, 6, 6), degree=degree, linear=linear, rtol=1e-10)
        v = be.solve(pos, radii, force, None).velocity
        errs[degree] = np.abs(v - exact).max() / np.abs(exact).max()
        be.close()
    # measured (6^3, h/sigma' = 4.4 for a = 0.9; quadrature not limiting: degree 16 gives the
    # same): P2 1.6e-2, P3 2.2e-3; assert a factor 4 and the P3 level within 2x
    assert errs[3] < errs[2] / 4, errs
    assert errs[3] < 4.5e-3, errs
