"""Physics and exactness tests of the FFT backend (fcmfem/spectral.py).

Independent truths used here:
  * forcing.spread / forcing.filter_points (the particle model's definition) on the same points;
  * the adjoint identity sum_q w u.f = F.V + T.Omega - S:E for any u;
  * the exact periodic FCM self-mobilities.  For one Gaussian particle in a cubic box of side L,
    V = (1/L^3) sum_{k != 0} exp(-k^2 sigma^2) (I - kk/k^2) F / (mu k^2); sum minus integral is
    Hasimoto's point-force constant plus the missing k = 0 term of (exp(-k^2 sigma^2) - 1)/k^2
    (exactly -sigma^2 (2/3) I / mu L^3), all other corrections being exponentially small:
        V 6 pi mu a / F      = 1 - 2.8372975 a/L + 4 (a/L)^3   (4 = 4 pi sigma^2 a / a^3),
        Omega 8 pi mu a^3/T  = 1 - (4 pi/3) (a/L)^3;
  * the Gaussian-envelope Oseen tensor of eq 2-8 and its derivative (the FCM stresslet field);
  * Batchelor & Green's rigid-sphere disturbance in shear, eq 2-24, and S = (20/3) pi mu a^3 E.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from scipy.special import erf

from fcmfem import forcing, spectral_kernels
from fcmfem.mobility import ShearFlow, mobility_matrix, solve_mobility
from fcmfem.spectral import SpectralBackend
from validation import check_close  # noqa: E402

HASIMOTO = 2.8372974794806  # simple cubic array of point forces (Hasimoto 1959)
MU = 1.3  # a viscosity other than 1, so that missing factors of mu show


# ---------------------------------------------------------------------------------------------
# helpers: independent reference formulas
# ---------------------------------------------------------------------------------------------


def oseen_sigma(x: np.ndarray, sigma: float, mu: float = MU) -> np.ndarray:
    """Gaussian-envelope Oseen tensor (eq 2-8, Maxey & Patel 2001) at x (P,3): (P,3,3).

    The thesis prints the last term as sigma^4 Delta / r^2; finiteness at r -> 0 (and Maxey &
    Patel) require 4 pi sigma^4 Delta / r^2 = sqrt(2/pi) (sigma/r) exp(-r^2/2sigma^2) / r, used here.
    """
    r = np.linalg.norm(x, axis=-1)[:, None, None]
    xx = x[:, :, None] * x[:, None, :] / r**2
    eye = np.eye(3)
    z = r / (sigma * np.sqrt(2.0))
    e = erf(z)
    near = sigma**2 / r**2 * e - np.sqrt(2.0 / np.pi) * sigma / r * np.exp(-(z**2))
    return ((eye + xx) * e + (eye - 3.0 * xx) * near) / (8.0 * np.pi * mu * r)


def stresslet_field(x: np.ndarray, g: np.ndarray, sigma_d: float, step: float = 1e-4) -> np.ndarray:
    """FCM dipole field u_i = G_lj d_j O_il(x, sigma') (eq 2-9 solved with eq 2-8), central differences.

    Difference error ~ step^2 |d^3 O| ~ 1e-8 relative for |x| >= 0.3 a.
    """
    u = np.zeros_like(x)
    for j in range(3):
        e = np.zeros(3)
        e[j] = step
        d_o = (oseen_sigma(x + e, sigma_d) - oseen_sigma(x - e, sigma_d)) / (2.0 * step)
        u += np.einsum("pil,l->pi", d_o, g[:, j])
    return u


def rigid_sphere_shear_disturbance(x: np.ndarray, strain: np.ndarray, a: float) -> np.ndarray:
    """Batchelor & Green disturbance of a rigid sphere in a pure strain E (eq 2-24), x (P,3)."""
    r = np.linalg.norm(x, axis=1)
    xex = np.einsum("pi,ij,pj->p", x, strain, x)
    return -(x @ strain.T) * (a**5 / r**5)[:, None] + x * (xex * (-2.5 * a**3 / r**5 + 2.5 * a**5 / r**7))[:, None]


def pairs_within(be: SpectralBackend, pos: np.ndarray, cutoff: np.ndarray):
    """All (grid point, particle) pairs within cutoff (N,), minimum image: d (P,3), particle, point."""
    x = be.grid_points().reshape(-1, 3)
    ds, ps, qs = [], [], []
    for p in range(pos.shape[0]):
        d = x - pos[p]
        d -= be.size * np.round(d / be.size)
        inside = np.einsum("qi,qi->q", d, d) <= cutoff[p] ** 2
        ds.append(d[inside])
        ps.append(np.full(inside.sum(), p))
        qs.append(np.nonzero(inside)[0])
    return np.concatenate(ds), np.concatenate(ps), np.concatenate(qs)


def grid_for(length: float, sigma: float, points_per_sigma: float) -> int:
    """Smallest even grid size with sigma/dx >= points_per_sigma."""
    n = int(np.ceil(points_per_sigma * length / sigma))
    return n + n % 2


def single_sphere_moments(length: float, n: int, pos, force, torque, a: float = 1.0):
    be = SpectralBackend([length] * 3, MU, (n, n, n))
    return be.solve(np.array([pos]), [a], np.array([force]), forcing.dipole_tensor(np.array([torque]), None, 1))


# ---------------------------------------------------------------------------------------------
# (a) kernels equal the definition in forcing.py
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("native", [True, False], ids=["native", "numba"])
@pytest.mark.parametrize("workers, small_box, dipole_truncation",
                         [(1, False, None), (2, False, None), (1, True, None), (2, False, 6.0), (1, True, 6.5)])
def test_kernels_equal_forcing_definition(workers, small_box, dipole_truncation, native):
    """The grid kernels are forcing.spread / filter_points summed over the grid points of each ball.

    small_box: the cutoff (6 sigma = 3.7) exceeds half the box; the stencil is the minimum image
    (and the compiled kernels' z ghosts are wider than the grid).  workers = 2: the tiles run on
    two threads.  dipole_truncation: the dipole terms are cut on their own ball
    (dipole_truncation * sigma') and the monopole on 6 sigma.  native: the compiled kernels
    (``spectral_native``) or the numba ones.
    """
    rng = np.random.default_rng(3)
    size = np.array([7.0, 6.0, 6.5]) if small_box else np.array([38.0, 22.0, 24.0])
    be = SpectralBackend(size, MU, (14, 12, 13) if small_box else (76, 44, 46), workers=workers,
                         dipole_truncation=dipole_truncation, native=native)  # dx = 0.5
    n = 16
    positions = rng.uniform(-0.2, 1.2, (n, 3)) * size  # some outside the box: wrapped
    radii = rng.choice([0.8, 1.1], n)  # bidisperse
    st = be.stencils_for(positions, radii)
    pos, env = st.pos, st.env  # the kernels' order
    force = rng.normal(size=(n, 3))
    dipole = rng.normal(size=(n, 3, 3))
    gs = -dipole / env.sigma_dipole[:, None, None] ** 2
    # each (particle, tile) pair is listed once, and each particle's entries are its tiles
    assert st.particle_start[-1] == st.tile_particles.size == st.particle_entries.size
    assert np.array_equal(np.sort(st.particle_entries), np.arange(st.tile_particles.size))
    cut_d = env.cutoff if dipole_truncation is None else dipole_truncation * env.sigma_dipole
    if dipole_truncation is not None:
        assert st.dipole_points() < st.points()
    grid = be.spread_to_grid(st, force, gs).copy()

    d, part, q = pairs_within(be, pos, env.cutoff)
    dd, part_d, q_d = pairs_within(be, pos, cut_d)
    ref = np.zeros((np.prod(be.grid), 3))
    np.add.at(ref, q, forcing.spread(d, part, env, force, None))
    np.add.at(ref, q_d, forcing.spread(dd, part_d, env, None, dipole))
    # the same sums in another order: agreement to round-off of the largest density
    assert np.abs(np.moveaxis(grid.reshape(3, -1), 0, 1) - ref).max() <= 1e-13 * np.abs(ref).max()
    only_g = be.spread_to_grid(st, np.zeros((n, 3)), gs, use_f=False).copy()
    ref_g = np.zeros_like(ref)
    np.add.at(ref_g, q_d, forcing.spread(dd, part_d, env, None, dipole))
    assert np.abs(np.moveaxis(only_g.reshape(3, -1), 0, 1) - ref_g).max() <= 1e-13 * np.abs(ref_g).max()

    u = rng.normal(size=(3,) + be.grid)
    flat = np.moveaxis(u.reshape(3, -1), 0, 1)
    want_v = forcing.filter_points(d, part, np.full(q.size, np.prod(be.spacing)), flat[q], env).velocity
    want = forcing.filter_points(dd, part_d, np.full(q_d.size, np.prod(be.spacing)), flat[q_d], env)
    got = be.filter_grid(u, st)
    for g, w in ((got.velocity, want_v), (got.angular_velocity, want.angular_velocity), (got.strain, want.strain)):
        assert np.abs(g - w).max() <= 1e-13 * np.abs(w).max()
    no_strain = be.filter_grid(u, st, want_strain=False)
    assert no_strain.strain is None
    assert np.abs(no_strain.angular_velocity - want.angular_velocity).max() <= 1e-13 * np.abs(want.angular_velocity).max()


@pytest.mark.parametrize("native", [True, False], ids=["native", "numba"])
def test_solve_does_not_depend_on_the_thread_count(native):
    """One and two threads give bitwise the same grid and moments.

    Each grid point belongs to one tile and receives its terms in the particles' order; each
    particle's per-tile filter sums are added in one fixed order.  Tiles of 4 x 4 columns here (a
    grid of 32 x 28 x 24), so that a particle spans several and both threads get work.
    """
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs two numba threads")
    rng = np.random.default_rng(21)
    size = np.array([16.0, 14.0, 12.0])
    n = 30
    pos, radii = rng.uniform(0, 1, (n, 3)) * size, rng.choice([0.8, 1.0], n)
    force, dipole = rng.normal(size=(n, 3)), rng.normal(size=(n, 3, 3))
    out = []
    for workers in (1, 2):
        be = SpectralBackend(size, MU, (32, 28, 24), workers=workers, time_fft=False, native=native)
        st = be.stencils_for(pos, radii)
        st.tile_shape = (4, 4)
        st.tile_start, st.tile_particles, st.particle_start, st.particle_entries = spectral_kernels.tile_lists(
            st.index, st.count, 32, 28, 4, 4)
        m = be.solve(pos, radii, force, dipole)
        out.append((be.force_density.copy(), m))
    (g1, m1), (g2, m2) = out
    assert np.array_equal(g1, g2)
    for a, b in ((m1.velocity, m2.velocity), (m1.angular_velocity, m2.angular_velocity), (m1.strain, m2.strain)):
        assert np.array_equal(a, b)


def test_cached_stencils_equal_fresh_ones():
    """Solves reuse the stencils of an unchanged configuration and rebuild them when it moves.

    A cached solve, a solve after the particles moved and came back, and a new backend's solve
    do the same sums in the same order: equal to round-off (the tiles fix the order of the sums
    at each grid point, so they are in fact bitwise equal).
    """
    rng = np.random.default_rng(12)
    be = SpectralBackend([10.0, 11.0, 12.0], MU, (30, 32, 36), workers=2)
    n = 12
    pos, radii = rng.uniform(0, 10, (n, 3)), rng.choice([0.8, 1.0], n)
    force, dipole = rng.normal(size=(n, 3)), rng.normal(size=(n, 3, 3))
    first = be.solve(pos, radii, force, dipole)
    cached = be.solve(pos.copy(), radii, force, dipole)
    assert be.stencil_builds == 1
    moved = be.solve(pos + rng.normal(scale=0.3, size=pos.shape), radii, force, dipole)
    back = be.solve(pos, radii, force, dipole)
    assert be.stencil_builds == 3 and be.solves == 4
    fresh = SpectralBackend([10.0, 11.0, 12.0], MU, (30, 32, 36), workers=2).solve(pos, radii, force, dipole)
    for m in (cached, back, fresh):
        for a, b in ((m.velocity, first.velocity), (m.angular_velocity, first.angular_velocity), (m.strain, first.strain)):
            assert np.abs(a - b).max() <= 1e-14 * np.abs(b).max()
    assert np.abs(moved.velocity - first.velocity).max() > 1e-3 * np.abs(first.velocity).max()
    # other radii at the same positions are another configuration
    be.solve(pos, radii * 1.1, force, dipole)
    assert be.stencil_builds == 4


def test_dipole_ball_against_fourier_sums():
    """A dipole ball of 7 sigma' keeps the periodic moments of tests/fourier_fcm.py (exact lattice sums).

    The dipole's second moment beyond a ball of R sigma' is the chi-5 tail, ~ R^3 exp(-R^2/2)
    = 8e-9 at R = 7 (the default ball, 6 sigma = 7.4 sigma', 1e-9); here sigma'/dx = 1.37-1.5
    and the grid's own error, ~ exp(-pi^2 sigma'^2/dx^2) times an algebraic prefactor, is what
    remains: measured 1.0e-7 with either ball.
    """
    from fourier_fcm import moments as fourier_moments

    rng = np.random.default_rng(21)
    length, n = 12.0, 40
    count = 6
    pos, radii = rng.uniform(0, length, (count, 3)), rng.choice([0.9, 1.0], count)
    force, dipole = rng.normal(size=(count, 3)), rng.normal(size=(count, 3, 3))
    exact = fourier_moments([length] * 3, MU, pos, radii, force, dipole)
    for dip in (None, 7.0):
        be = SpectralBackend([length] * 3, MU, (n, n, n), dipole_truncation=dip)
        m = be.solve(pos, radii, force, dipole)
        for a, b in ((m.velocity, exact.velocity), (m.angular_velocity, exact.angular_velocity), (m.strain, exact.strain)):
            assert np.abs(a - b).max() <= 3e-7 * np.abs(b).max()  # 3x the grid error measured


def test_solve_is_adjoint_of_itself():
    """sum_q w u.f = F.V + T.Omega - S:E for the solve's own u: spreading is filtering's adjoint."""
    rng = np.random.default_rng(5)
    be = SpectralBackend([10.0, 10.0, 12.0], MU, (32, 32, 36))
    n = 4
    pos, radii = rng.uniform(0, 10, (n, 3)), np.array([1.0, 0.8, 1.0, 0.8])
    force, torque = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    s = forcing.from_traceless5(rng.normal(size=(n, 5)))
    g = forcing.dipole_tensor(torque, s, n)
    m = be.solve(pos, radii, force, g)
    f = be.force_density
    work = np.sum(be.velocity_field() * f) * np.prod(be.spacing)
    moments = np.sum(force * m.velocity) + np.sum(torque * m.angular_velocity) - np.sum(s * m.strain)
    assert abs(work - moments) <= 1e-12 * abs(work)  # both sides are the same sums re-ordered
    assert work > 0.0  # dissipation of a Stokes flow


# ---------------------------------------------------------------------------------------------
# (b) exponential convergence with the grid
# ---------------------------------------------------------------------------------------------


def test_exponential_grid_convergence():
    """Errors fall like exp(-pi^2 sigma^2/dx^2) = exp(-pi a^2 n^2 / L^2): fit log(err) against n^2.

    Unit sphere in L = 2 pi; RMS over random positions (the aliasing error oscillates with the
    position in the cell).  Truth: the analytic periodic self-mobilities (module docstring).
    """
    a, length = 1.0, 2.0 * np.pi
    x = a / length
    exact_v = 1.0 - HASIMOTO * x + 4.0 * x**3
    exact_w = 1.0 - 4.0 * np.pi / 3.0 * x**3
    rng = np.random.default_rng(11)
    positions = rng.uniform(0, length, (6, 3))
    sizes = np.array([10, 12, 14, 16])
    err_v, err_w = [], []
    for n in sizes:
        ev, ew = [], []
        for p in positions:
            m = single_sphere_moments(length, n, p, [1.0, 0, 0], [0, 0, 1.0], a)
            ev.append(m.velocity[0, 0] * 6 * np.pi * MU * a - exact_v)
            ew.append(m.angular_velocity[0, 2] * 8 * np.pi * MU * a**3 - exact_w)
        err_v.append(np.sqrt(np.mean(np.square(ev))))
        err_w.append(np.sqrt(np.mean(np.square(ew))))
    rate_v = -np.polyfit(sizes**2, np.log(err_v), 1)[0]
    rate_w = -np.polyfit(sizes**2, np.log(err_w), 1)[0]
    predicted_v = np.pi * a**2 / length**2  # pi^2 sigma^2 / L^2
    predicted_w = np.pi**2 * float(forcing.dipole_sigma(a)) ** 2 / length**2
    print(f"grid {sizes.tolist()}: V errors {err_v}, rate {rate_v:.4f} (predicted {predicted_v:.4f}); "
          f"Omega errors {err_w}, rate {rate_w:.4f} (predicted {predicted_w:.4f})")
    # the exponent holds up to an algebraic prefactor, which shifts a fit over n = 10..16 by ~20%
    for name, got, want in (("V", rate_v, predicted_v), ("Omega", rate_w, predicted_w)):
        check_close(f"spectral grid convergence: exponential rate of {name} in n^2", got, want, rtol=0.3,
                    reference="aliasing error exp(-pi^2 sigma^2 / dx^2) (sigma' for Omega)",
                    tolerance_from="an algebraic prefactor shifts a fit over n = 10..16 by ~20%")
    # 16 points on 2 pi a (sigma/dx = 1.44) give V to ~5e-8, the analytic value being exact up to
    # the 6-sigma truncation (~1e-8, test below), so the errors measured are the grid's own
    assert err_v[-1] < 1e-6
    assert err_w[-1] < 1e-4  # sigma'/dx = 1.16 here: the dipole converges more slowly, as predicted


# ---------------------------------------------------------------------------------------------
# (c) isolated sphere: Stokes drag and rotation, Hasimoto's image correction, Oseen field
# ---------------------------------------------------------------------------------------------


def test_isolated_sphere_periodic_correction():
    a = 0.7  # not 1: units must not matter
    ratios = np.array([6.0, 8.0, 10.0, 12.0, 16.0])
    sigma_d = float(forcing.dipole_sigma(a))
    v, w = [], []
    for r in ratios:
        length = r * a
        n = grid_for(length, sigma_d, 1.5)  # sigma'/dx >= 1.5: grid error < 1e-7
        m = single_sphere_moments(length, n, [0.31 * length, 0.77 * length, 0.12 * length], [0.6, -0.8, 0.0], [0.0, 0.6, 0.8], a)
        # V parallel to F, Omega parallel to T: the cubic box is isotropic for rank-2 tensors
        v.append(m.velocity[0] @ np.array([0.6, -0.8, 0.0]) * 6 * np.pi * MU * a)
        w.append(m.angular_velocity[0] @ np.array([0.0, 0.6, 0.8]) * 8 * np.pi * MU * a**3)
        assert np.linalg.norm(np.cross(m.velocity[0], [0.6, -0.8, 0.0])) < 1e-6 * np.linalg.norm(m.velocity[0])
    v, w = np.array(v), np.array(w)
    x = 1.0 / ratios
    # fit V 6 pi mu a / F - 1 = c1 x + c3 x^3 over the box sizes
    c1, c3 = np.linalg.lstsq(np.stack([x, x**3], axis=1), v - 1.0, rcond=None)[0]
    print(f"V 6 pi mu a/F = 1 + ({c1:.7f}) a/L + ({c3:.5f}) (a/L)^3; V residuals {v - (1.0 - HASIMOTO * x + 4.0 * x**3)}, "
          f"Omega residuals {w - (1 - 4 * np.pi / 3 * x**3)}")
    # at sigma'/dx = 1.5 the grid error is < 1e-12; what is left is the 6-sigma truncation of the
    # envelopes (6e-8 of their mass, measured residuals 2e-8), amplified by the two-parameter fit
    # by ~1/x_min = 16 on c1 and ~1/x_max^3 = 216 on c3
    check_close("spectral single sphere: periodic drag slope in a/L", c1, -HASIMOTO, atol=5e-6,
                reference="Hasimoto 1959: -2.8373", tolerance_from="6-sigma truncation 2e-8 amplified ~16x by the fit")
    assert c3 == pytest.approx(4.0, abs=1e-3)
    # and the complete prediction holds at every size to the truncation error
    assert np.abs(v - (1.0 - HASIMOTO * x + 4.0 * x**3)).max() < 1e-7
    assert np.abs(w - (1.0 - 4.0 * np.pi / 3.0 * x**3)).max() < 1e-8  # sigma' is cut at 7.4 sigma'
    # the infinite-box answer V = F/(6 pi mu a), Omega = T/(8 pi mu a^3) once the images are removed
    assert v[-1] + HASIMOTO * x[-1] - 4.0 * x[-1] ** 3 == pytest.approx(1.0, abs=1e-7)


def test_oseen_field_near_isolated_sphere():
    """Disturbance of a monopole = eq 2-8 plus the image field, ~ const + O(r^2/L^3) near the sphere.

    The constant is V - F/(6 pi mu a) (the images' velocity at the particle); the remainder's
    size, from the uniform back-flow force -F/L^3, is ~ pi a r^2/L^3 relative to F/(6 pi mu a),
    so it must fall 8-fold when L doubles.
    """
    a = 1.0
    rng = np.random.default_rng(2)
    direction = rng.normal(size=(150, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    radius = rng.uniform(0.3, 3.0, 150) * a
    offsets = direction * radius[:, None]
    force = np.array([1.0, 0.5, -0.3])
    scale = np.linalg.norm(force) / (6 * np.pi * MU * a)
    residual = []
    for length, n in ((12.0, 32), (24.0, 64)):  # sigma/dx = 1.5
        be = SpectralBackend([length] * 3, MU, (n, n, n))
        centre = np.array([0.37, 0.52, 0.45]) * length
        m = be.solve(centre[None], [a], force[None], None)
        u = be.sample_velocity(centre + offsets)
        u_oseen = np.einsum("pij,j->pi", oseen_sigma(offsets, float(forcing.monopole_sigma(a))), force)
        image_constant = m.velocity[0] - force / (6 * np.pi * MU * a)
        res = np.abs(u - u_oseen - image_constant).max() / scale
        # the estimate pi a r_max^2 / L^3 (measured 1.13x of it); 1.5x leaves room for the prefactor
        assert res < 1.5 * np.pi * a * radius.max() ** 2 / length**3
        residual.append(res)
    assert residual[0] / residual[1] == pytest.approx(8.0, rel=0.15)  # (a/L)^3 scaling


# ---------------------------------------------------------------------------------------------
# (d) rigid sphere in shear: stresslet and disturbance field
# ---------------------------------------------------------------------------------------------


def dipole_self_mobility(length: float, a: float) -> tuple[float, float]:
    """-E:B / |B|^2 for a unit stresslet B of each cubic class: (off-diagonal, diagonal) types."""
    n = grid_for(length, float(forcing.dipole_sigma(a)), 1.5)
    be = SpectralBackend([length] * 3, MU, (n, n, n))
    pos = np.array([[0.2, 0.6, 0.9]]) * length
    out = []
    for m_index in (2, 0):  # TRACELESS_BASIS[2] = (e_x e_y + e_y e_x)/sqrt2, [0] = (e_x e_x - e_y e_y)/sqrt2
        b = forcing.TRACELESS_BASIS[m_index][None]
        e = be.solve(pos, [a], None, b).strain
        out.append(-float(np.sum(e * b)))
    return out[0], out[1]


def test_rigid_sphere_stresslet_in_shear():
    a, rate = 1.0, 0.8
    lam_inf = 3.0 / (20.0 * np.pi * MU * a**3)  # E = -lam S for an isolated FCM sphere
    s0 = 20.0 / 3.0 * np.pi * MU * a**3 * 0.5 * rate
    ratios = np.array([8.0, 12.0, 16.0])
    dev = []
    for r in ratios:
        length = r * a
        n = grid_for(length, float(forcing.dipole_sigma(a)), 1.5)
        be = SpectralBackend([length] * 3, MU, (n, n, n))
        res = solve_mobility(be, np.array([[0.2, 0.6, 0.9]]) * length, [a], None, None,
                             ShearFlow(rate, length / 2), dipole="stresslet", rtol=1e-10)
        s = res.stresslet[0]
        assert np.abs(res.strain).max() < 1e-9 * rate  # rigid: the filtered strain vanishes
        assert np.abs(s - s.T).max() < 1e-12 * s0 and abs(np.trace(s)) < 1e-12 * s0
        assert np.abs(s[[0, 0, 1, 2], [0, 2, 2, 2]]).max() < 1e-9 * s0  # only S_xy = S_yx in simple shear
        assert res.angular_velocity[0] == pytest.approx([0.0, 0.0, -0.5 * rate], abs=1e-7 * rate)
        dev.append(s[0, 1] / s0 - 1.0)
        # periodic correction: its isotropic part is exactly the missing k = 0 mode (module
        # docstring), the cubic anisotropic part cancels in the trace over the five stresslet
        # components: (3 (1 - lam_off/lam) + 2 (1 - lam_diag/lam)) / 5 = (4 pi/3)(a/L)^3
        lam_off, lam_diag = dipole_self_mobility(length, a)
        iso = (3.0 * (1.0 - lam_off / lam_inf) + 2.0 * (1.0 - lam_diag / lam_inf)) / 5.0
        check_close(f"spectral rigid sphere in shear, L = {r:g}a: isotropic stresslet lattice correction", iso,
                    4.0 * np.pi / 3.0 / r**3, rtol=1e-4, reference="(4 pi/3)(a/L)^3 (k = 0 mode of the dipole)",
                    tolerance_from="grid error 1e-7 of a ~1e-3 correction")
        # and the rigidity iteration returned S = E / lam_off exactly
        assert s[0, 1] == pytest.approx(0.5 * rate / lam_off, rel=1e-9)
    dev = np.abs(dev)
    slope = np.polyfit(np.log(1.0 / ratios), np.log(dev), 1)[0]
    print(f"S/S0 - 1 = {dev} at L/a = {ratios}; log-log slope {slope:.3f}")
    # (a/L)^3 plus a Faxen-like (a/L)^5 term of opposite sign, which lowers the local slope by ~0.1
    assert 2.7 < slope < 3.2
    assert dev[-1] < 4.0 / ratios[-1] ** 3


def test_shear_disturbance_field():
    """Stresslet field of a rigid sphere in shear: eq 2-9 solved exactly, and eq 2-24 beyond ~1.25a."""
    a, rate = 1.0, 0.8
    sigma_d = float(forcing.dipole_sigma(a))
    strain = np.zeros((3, 3))
    strain[0, 1] = strain[1, 0] = 0.5 * rate
    rng = np.random.default_rng(4)
    direction = rng.normal(size=(200, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    dist = rng.uniform(0.3, 3.0, 200) * a
    x = direction * dist[:, None]
    remainder = []
    for length, n in ((12.0, 40), (24.0, 80)):  # sigma'/dx = 1.5
        be = SpectralBackend([length] * 3, MU, (n, n, n))
        centre = np.array([0.37, 0.52, 0.45]) * length
        res = solve_mobility(be, centre[None], [a], None, None, ShearFlow(rate, length / 2), rtol=1e-12)
        s = res.stresslet[0]
        m = be.solve(centre[None], [a], None, s[None])
        u = be.sample_velocity(centre + x)
        # images: a linear field near the particle, read off the filtered moments themselves
        image_strain = m.strain[0] + 3.0 / (20.0 * np.pi * MU * a**3) * s
        u_image = m.velocity[0] + x @ image_strain.T + np.cross(m.angular_velocity[0], x)
        remainder.append(np.abs(u - u_image - stresslet_field(x, s, sigma_d)).max() / (rate * a))
        # model against the rigid sphere: the FCM Gaussian differs from a solid surface inside
        # ~4 sigma' = 1.8 a, and its far field carries sigma'^2/2 = 0.103 a^2 instead of a^2/10 in
        # the a^5 term; measured 8% of the field's maximum beyond 1.25 a, 1% beyond 1.5 a (fig 2-3b)
        u_rigid = rigid_sphere_shear_disturbance(x, strain, a)
        for r_min, tol in ((1.25, 0.10), (1.5, 0.015)):
            sel = dist >= r_min * a
            assert np.abs(u - u_image - u_rigid)[sel].max() < tol * np.abs(u_rigid[sel]).max()
        # fig 2-3b: u2 along x1 through the centre.  There x.E.x = 0 and eq 2-24 leaves only
        # u2 = -(rate/2) a^5/X^4; the FCM far field (1 + sigma'^2/2 lap) S.grad(Oseen) gives
        # -(rate/2) (5 sigma'^2/a^2) a^5/X^4, 3.4% more, once the Gaussian terms have died out
        line = np.array([[2.0, 0.0, 0.0], [2.25, 0.0, 0.0], [2.5, 0.0, 0.0]]) * a
        u_line = be.sample_velocity(centre + line)[:, 1] - (m.velocity[0] + line @ image_strain.T + np.cross(m.angular_velocity[0], line))[:, 1]
        ratio = u_line / rigid_sphere_shear_disturbance(line, strain, a)[:, 1]
        print(f"L = {length}: u2(x1) FCM / eq 2-24 = {ratio}, predicted {5 * sigma_d**2 / a**2:.5f}")
        # the linear image model leaves ~2e-5 rate a, against u2 ~ 1e-2 rate a at 2.5 a (L = 24 a)
        if length > 20:
            assert ratio == pytest.approx(5.0 * sigma_d**2 / a**2, rel=5e-3)
    print(f"stresslet field minus eq 2-8 derivative and linear image field: {remainder}")
    # the linear image field leaves an O(r^3/L^5) remainder: 32-fold smaller at twice the box
    assert remainder[1] < 1e-4 and remainder[0] / remainder[1] == pytest.approx(32.0, rel=0.3)


# ---------------------------------------------------------------------------------------------
# (e) mobility matrix, (f) a suspension
# ---------------------------------------------------------------------------------------------


def test_mobility_matrix_symmetric_positive_definite():
    rng = np.random.default_rng(8)
    be = SpectralBackend([9.0, 10.0, 11.0], MU, (28, 32, 34))
    pos = np.array([[1.0, 1.0, 1.0], [3.2, 1.5, 1.2], [2.0, 3.9, 2.0], [7.5, 8.0, 9.5]]) + rng.uniform(0, 0.2, (4, 3))
    radii = np.array([1.0, 0.75, 1.0, 0.75])
    m = mobility_matrix(be, pos, radii)
    asym = np.abs(m - m.T).max() / np.abs(m).max()
    eig = np.linalg.eigvalsh(0.5 * (m + m.T))
    print(f"mobility asymmetry {asym:.2e}, eigenvalues {eig.min():.4e} .. {eig.max():.4e}")
    assert asym < 1e-13  # exact adjoints: only round-off
    assert eig.min() > 0.0


def random_non_overlapping(rng, count: int, radii: np.ndarray, length: float, gap: float = 0.1) -> np.ndarray:
    """Rejection sampling of centres in a periodic cube with surface gaps >= gap * radius."""
    pos = np.zeros((0, 3))
    for a in radii[:count]:
        while True:
            y = rng.uniform(0, length, 3)
            d = pos - y
            d -= length * np.round(d / length)
            if np.all(np.linalg.norm(d, axis=1) > radii[: pos.shape[0]] + a + gap * a):
                pos = np.vstack([pos, y])
                break
    return pos


def test_random_suspension_rigidity_converges():
    rng = np.random.default_rng(1)
    length, count = 14.0, 30
    radii = np.where(np.arange(count) % 3 == 0, 1.3, 1.0)
    pos = random_non_overlapping(rng, count, radii, length)
    phi = np.sum(4.0 / 3.0 * np.pi * radii**3) / length**3
    be = SpectralBackend([length] * 3, MU, (40, 40, 40))  # sigma'/dx = 1.3 for a = 1
    assert be.warnings(pos, radii) == []
    res = solve_mobility(be, pos, radii, rng.normal(size=(count, 3)), rng.normal(size=(count, 3)),
                         ShearFlow(1.0, length / 2), dipole="stresslet", rtol=1e-8)
    print(f"{count} spheres, phi = {phi:.3f}: rigidity CG {res.iterations} iterations, residual {res.residual:.1e}, "
          f"{res.solves} solves; {be.report()}")
    assert res.residual <= 1e-8
    assert res.iterations < 40  # well-conditioned: a few tens at this concentration
    e0 = 0.5  # |background strain| scale
    assert np.abs(res.strain).max() < 1e-7 * e0  # rigidity holds for every particle
    # every sphere resists the shear: mean S_xy near (20/3) pi mu a^3 E, raised by interactions
    sxy = res.stresslet[:, 0, 1] / (20.0 / 3.0 * np.pi * MU * radii**3 * 0.5)
    assert 0.8 < sxy.mean() < 1.5


# ---------------------------------------------------------------------------------------------
# fields, report, warnings
# ---------------------------------------------------------------------------------------------


def test_fields_and_report():
    be = SpectralBackend([6.0, 7.0, 8.0], MU, (16, 18, 20))
    with pytest.raises(RuntimeError):
        be.velocity_field()
    pos = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    m = be.solve(pos, [1.0, 1.0], np.array([[1.0, 0, 0], [0, 1.0, 0]]), None, want_strain=False)
    assert m.strain is None
    u = be.velocity_field()
    x = be.grid_points()
    assert u.shape == (3, 16, 18, 20) and x.shape == (16, 18, 20, 3)
    assert np.abs(u.mean(axis=(1, 2, 3))).max() < 1e-13 * np.abs(u).max()  # k = 0 removed: zero mean
    idx = np.random.default_rng(0).integers(0, [16, 18, 20], (25, 3))
    sampled = be.sample_velocity(x[idx[:, 0], idx[:, 1], idx[:, 2]])
    # trigonometric interpolation is exact at the grid points
    assert np.abs(sampled - u[:, idx[:, 0], idx[:, 1], idx[:, 2]].T).max() < 1e-12 * np.abs(u).max()
    rep = be.report()
    assert rep["backend"] == "spectral" and rep["grid"] == [16, 18, 20] and rep["solves"] == 1
    assert rep["points"] == 16 * 18 * 20 and rep["last_timings_s"]["total"] > 0
    # the cost a run saw: mean phases, the bare FFTs timed at construction and their ratio
    assert rep["bare_fft_s"] > 0 and rep["mean_timings_s"]["total"] > 0
    assert rep["solve_over_bare_fft"] == pytest.approx(rep["mean_timings_s"]["total"] / rep["bare_fft_s"])
    own = rep["mean_timings_s"]["forward_fft"] + rep["mean_timings_s"]["inverse_fft"]
    assert rep["solve_over_own_fft"] == pytest.approx(rep["mean_timings_s"]["total"] / own)
    assert rep["kernels"] in ("native", "numba")


def test_warnings():
    be = SpectralBackend([12.0] * 3, MU, (20, 20, 20))  # dx = 0.6
    assert be.warnings(np.zeros((1, 3)), [1.5]) == []  # sigma' = 0.68 > dx, cutoff 5.1 < L/2
    w = be.warnings(np.zeros((2, 3)), [1.5, 1.0])  # sigma' = 0.45 < dx, sigma = 0.56 < dx
    assert len(w) == 2 and "sigma'" in w[1] and "grid >=" in w[1]
    w = be.warnings(np.zeros((1, 3)), [3.0])  # cutoff 6 sigma = 10.2 > L/2
    assert len(w) == 1 and "half" in w[0]
