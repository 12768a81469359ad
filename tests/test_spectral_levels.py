"""Inexact solves of the spectral backend: envelopes cut, and transforms in single precision,
as far as the accuracy asked allows.

The rigidity iteration asks each of its products for a relative accuracy (``mobility._rigidity_cg``,
inexact Krylov); the spectral backend meets it with the smallest truncation of
``spectral.TRUNCATION_LADDER`` whose error bound ``spectral.truncation_error`` is within it, and
in single precision where its round-off fits (and float sums in the compiled filter where theirs
does: ``SpectralBackend.plan``).  Checked here: the plan's order; a level is the
same operator as stencils built at that truncation and its dipole ball; the truncation bound holds
(and is not loose by more than 10x) on an independent scene, for built stencils and for levels;
each precision stays within its stated error; the rigidity iteration with adaptive products reaches the same answer as with exact
ones, within its own tolerance, and the same converged answer when the tolerance is tight.
"""

import numpy as np
import pytest

from fcmfem import spectral_kernels, spectral_native
from fcmfem.mobility import ShearFlow, solve_mobility
from fcmfem.spectral import (FLOAT_SUMS_ERROR, SINGLE_PRECISION_ERROR, TRUNCATION_LADDER, SpectralBackend,
                             truncation_error, truncation_for)
from fcmfem.spectral_stencils import LEVEL_DIPOLE_RATIO, build_stencils

L, GRID = 24.0, (32, 32, 32)
KERNELS = [pytest.param(True, id="native",
                        marks=pytest.mark.skipif(not spectral_native.available(), reason="no C compiler")),
           pytest.param(False, id="numba")]


def scene(n=40, seed=3, radius=1.0):
    """n spheres at random in the box with random forces (N,3) and dipoles (N,3,3); sigma = 0.56 a / dx."""
    rng = np.random.default_rng(seed)
    return (rng.uniform(0.0, L, (n, 3)), np.full(n, radius), rng.standard_normal((n, 3)),
            rng.standard_normal((n, 3, 3)))


def rel_max(a, ref, scale=None):
    """Largest error over particles relative to the RMS of scale (default: of the reference)."""
    return float(np.abs(a - ref).max() / np.sqrt(np.mean((ref if scale is None else scale) ** 2)))


def test_truncation_for_picks_the_smallest_level_within_rtol():
    assert truncation_for(None, 6.0) == 6.0
    assert truncation_for(1e-12, 6.0) == 6.0  # no level is accurate enough
    assert truncation_for(1.0, 6.0) == TRUNCATION_LADDER[0]
    for n in TRUNCATION_LADDER:
        assert truncation_for(truncation_error(n), 6.0) == n
    # never above the scene's own truncation
    assert truncation_for(truncation_error(5.5), 5.0) == 5.0
    assert truncation_for(truncation_error(4.5), 5.0) == 4.5


def test_plan_takes_precision_then_truncation_then_float_sums():
    be = SpectralBackend([L] * 3, 1.0, GRID, time_fft=False, native=spectral_native.available())
    sums = "single_sums" if be.native else "single"
    assert be.plan(None) == ("double", 6.0)
    assert be.plan(0.5 * SINGLE_PRECISION_ERROR) == ("double", 6.0)  # the round-off alone is too much
    # single as soon as its round-off fits; the truncation gets what is left
    assert be.plan(1.2 * SINGLE_PRECISION_ERROR) == ("single", 6.0)
    rtol = SINGLE_PRECISION_ERROR + truncation_error(5.5)
    assert be.plan(rtol) == ("single", 5.5)  # float sums would cost this level: not taken
    rtol = FLOAT_SUMS_ERROR + 1.01 * truncation_error(5.5)
    assert be.plan(rtol) == (sums, 5.5)  # the same level with float sums
    assert be.plan(1.0) == (sums, TRUNCATION_LADDER[0])
    # each plan's error bounds add up to within rtol
    for rtol in np.geomspace(1e-7, 1e-1, 40):
        precision, level = be.plan(rtol)
        bound = {"double": 0.0, "single": SINGLE_PRECISION_ERROR, "single_sums": FLOAT_SUMS_ERROR}[precision]
        assert bound + (truncation_error(level) if level < 6.0 else 0.0) <= rtol
    # without adaptivity in one, the other still adapts
    fixed = SpectralBackend([L] * 3, 1.0, GRID, time_fft=False, adaptive_truncation=False)
    assert fixed.plan(1.0)[1] == 6.0 and fixed.plan(1.0)[0] != "double"
    assert SpectralBackend([L] * 3, 1.0, GRID, time_fft=False, adaptive_precision=False).plan(1.0) == (
        "double", TRUNCATION_LADDER[0])


@pytest.mark.parametrize("native", KERNELS)
def test_a_level_is_the_operator_built_at_that_truncation(native):
    pos, rad, f, g = scene()
    full = SpectralBackend([L] * 3, 1.0, GRID, truncation=6.0, time_fft=False, native=native,
                           adaptive_precision=False)
    for n in TRUNCATION_LADDER:
        built = SpectralBackend([L] * 3, 1.0, GRID, truncation=n, dipole_truncation=LEVEL_DIPOLE_RATIO * n,
                                time_fft=False, native=native, adaptive_truncation=False)
        ref = built.solve(pos, rad, f, g)
        got = full.solve(pos, rad, f, g, rtol=truncation_error(n))
        # the same sums in the same order: equal to round-off
        for a, b in ((got.velocity, ref.velocity), (got.angular_velocity, ref.angular_velocity),
                     (got.strain, ref.strain)):
            assert rel_max(a, b) < 1e-13
    # one configuration, each solve counted at its level; the last level is kept
    assert full.stencil_builds == 1
    assert full.truncation_solves == {f"{n:g}": 1 for n in TRUNCATION_LADDER}
    assert list(full._stencils.levels) == [TRUNCATION_LADDER[-1]]
    # a level asked for again is built again, in the last one's arrays, and is the same operator
    first = TRUNCATION_LADDER[0]
    again = full.solve(pos, rad, f, g, rtol=truncation_error(first))
    ref = SpectralBackend([L] * 3, 1.0, GRID, truncation=first, dipole_truncation=LEVEL_DIPOLE_RATIO * first,
                          time_fft=False, native=native, adaptive_truncation=False).solve(pos, rad, f, g)
    assert rel_max(again.strain, ref.strain) < 1e-13 and rel_max(again.velocity, ref.velocity) < 1e-13
    assert list(full._stencils.levels) == [first]
    # a new configuration drops it
    full.solve(pos + 0.1, rad, f, g, rtol=truncation_error(5.0))
    assert full.stencil_builds == 2 and list(full._stencils.levels) == [5.0]


@pytest.mark.skipif(not spectral_native.available(), reason="no C compiler")
@pytest.mark.parametrize("box, grid, radius, truncation", [
    (L, GRID, 1.0, 6.0),         # the scenes here: one-byte table
    (6.0, (12, 12, 12), 1.0, 6.0),  # windows cut to the box (cutoff beyond half of it)
    (400.0, (300, 300, 300), 40.0, 6.0),  # windows over 255 points: two-byte table
])
def test_compiled_level_rows_are_the_numba_table(box, grid, radius, truncation):
    # the compiled kernels build a level's rows in C; both kernel sets must see the same support,
    # so the table must be numba's bit for bit, for every level and dipole ball of the ladder
    rng = np.random.default_rng(11)
    n = 3 if radius > 10 else 30
    st = build_stencils(rng.uniform(0.0, box, (n, 3)), np.full(n, radius), np.full(3, box), grid, truncation, None)
    assert st.rows.dtype == (np.uint8 if st.rows.shape[1] <= 255 else np.int16)
    for level in TRUNCATION_LADDER:
        cut, level_cut_d = st.level_balls(level)
        assert np.all(level_cut_d < cut)  # the level's own dipole ball, and the single-ball case below
        for cut_d in (cut, level_cut_d):
            want_rows, want_span = np.zeros_like(st.rows), np.zeros_like(st.span)
            spectral_kernels.level_rows(st.pos, st.disp, st.start, st.count, cut, cut_d, st.hz, want_rows, want_span)
            got_rows, got_span = np.zeros_like(st.rows), np.full_like(st.span, -1)
            spectral_native.level_rows(st, cut, cut_d, got_rows, got_span, threads=2)
            assert np.array_equal(got_rows, want_rows) and np.array_equal(got_span, want_span)
            assert want_rows.any()


def test_a_level_keeps_a_smaller_dipole_ball():
    # the scene's dipole_truncation 6 sigma': the levels whose own dipole ball (LEVEL_DIPOLE_RATIO n
    # sigma') is larger keep the scene's, the others cut it
    pos, rad, f, g = scene(n=25, seed=8)
    full = SpectralBackend([L] * 3, 1.0, GRID, truncation=6.0, dipole_truncation=6.0, time_fft=False,
                           adaptive_precision=False)
    assert any(LEVEL_DIPOLE_RATIO * n > 6.0 for n in TRUNCATION_LADDER)
    assert any(LEVEL_DIPOLE_RATIO * n < 6.0 for n in TRUNCATION_LADDER)
    for n in TRUNCATION_LADDER:
        built = SpectralBackend([L] * 3, 1.0, GRID, truncation=n, dipole_truncation=min(6.0, LEVEL_DIPOLE_RATIO * n),
                                time_fft=False, adaptive_truncation=False)
        ref, got = built.solve(pos, rad, f, g), full.solve(pos, rad, f, g, rtol=truncation_error(n))
        assert rel_max(got.strain, ref.strain) < 1e-13 and rel_max(got.velocity, ref.velocity) < 1e-13


def test_adaptive_off_solves_exactly():
    pos, rad, f, g = scene(n=10)
    be = SpectralBackend([L] * 3, 1.0, GRID, time_fft=False, adaptive_truncation=False, adaptive_precision=False)
    be.solve(pos, rad, f, g, rtol=1e-2)
    assert be.truncation_solves == {"6": 1} and be.precision_solves == {"double": 1, "single": 0, "single_sums": 0}
    rep = be.report()
    assert rep["adaptive_truncation"] is False and rep["adaptive_precision"] is False


@pytest.mark.parametrize("native", KERNELS)
@pytest.mark.parametrize("grid, side, n", [((32, 32, 32), 24.0, 40), ((48, 48, 48), 48.0, 300)])
def test_single_precision_error_is_within_its_bound(native, grid, side, n):
    rng = np.random.default_rng(7)
    pos, rad = rng.uniform(0.0, side, (n, 3)), np.full(n, 1.5 * np.sqrt(np.pi) * side / grid[0])
    f, g = rng.standard_normal((n, 3)), rng.standard_normal((n, 3, 3))
    exact = SpectralBackend([side] * 3, 1.0, grid, time_fft=False, native=native, adaptive_truncation=False)
    ref = exact.solve(pos, rad, f, g)
    got = exact.solve(pos, rad, f, g, rtol=2.0 * SINGLE_PRECISION_ERROR)
    assert exact.precision_solves == {"double": 1, "single": 1, "single_sums": 0}
    err = max(rel_max(got.velocity, ref.velocity), rel_max(got.angular_velocity, ref.angular_velocity),
              rel_max(got.strain, ref.strain))
    # float32 transforms and spreading sums: round-off ~ 1e-7 per mode, a few times that at the particles
    assert 1e-8 < err <= SINGLE_PRECISION_ERROR, err
    # the fields of the last solve read in double, and the spectrum interpolates them at grid points
    u = exact.velocity_field()
    assert u.dtype == np.float64
    idx = [(1, 2, 3), (5, 0, 7)]
    pts = np.array([exact.grid_points()[i] for i in idx])
    np.testing.assert_allclose(exact.sample_velocity(pts), [u[(slice(None),) + i] for i in idx],
                               atol=1e-5 * np.abs(u).max())


@pytest.mark.parametrize("grid, side, n", [((32, 32, 32), 24.0, 40), ((48, 48, 48), 48.0, 300)])
def test_float_sums_error_is_within_its_bound(grid, side, n):
    rng = np.random.default_rng(9)
    pos, rad = rng.uniform(0.0, side, (n, 3)), np.full(n, 1.5 * np.sqrt(np.pi) * side / grid[0])
    f, g = rng.standard_normal((n, 3)), rng.standard_normal((n, 3, 3))
    for native, precision in ((True, "single_sums"), (False, "single")):
        if native and not spectral_native.available():
            continue
        be = SpectralBackend([side] * 3, 1.0, grid, time_fft=False, native=native, adaptive_truncation=False)
        rtol = 10.0 * FLOAT_SUMS_ERROR
        assert be.plan(rtol) == (precision, 6.0)  # the numba filter always sums in double
        ref = be.solve(pos, rad, f, g)
        got = be.solve(pos, rad, f, g, rtol=rtol)
        assert be.precision_solves[precision] == 1
        err = max(rel_max(got.velocity, ref.velocity), rel_max(got.angular_velocity, ref.angular_velocity),
                  rel_max(got.strain, ref.strain))
        # float row sums over a window slab (~20 rows): ~1e-7 relative each, more in E, whose
        # terms cancel; the bound is 6x the largest measured (1.6e-6, 64^3 and 500 spheres)
        bound = FLOAT_SUMS_ERROR if native else SINGLE_PRECISION_ERROR
        assert 1e-8 < err <= bound, (native, err)


def test_truncation_error_bound_holds_on_an_independent_scene():
    # sigma = 1.5 dx as in the benchmark the factor was measured on, but another box, grid and
    # particle count; reference 8 sigma, whose own truncation error (~5e-13) is negligible
    grid, side = (40, 40, 40), 40.0
    radius = 1.5 * np.sqrt(np.pi)
    rng = np.random.default_rng(11)
    n = 60
    pos, rad = rng.uniform(0.0, side, (n, 3)), np.full(n, radius)
    f, g = rng.standard_normal((n, 3)), rng.standard_normal((n, 3, 3))
    ref = SpectralBackend([side] * 3, 1.0, grid, truncation=8.0, time_fft=False).solve(pos, rad, f, g)
    for n_sigma in TRUNCATION_LADDER + (6.0,):
        m = SpectralBackend([side] * 3, 1.0, grid, truncation=n_sigma, time_fft=False).solve(pos, rad, f, g)
        err = max(rel_max(m.velocity, ref.velocity), rel_max(m.angular_velocity, ref.angular_velocity),
                  rel_max(m.strain, ref.strain))
        bound = truncation_error(n_sigma)
        assert err <= bound, (n_sigma, err, bound)
        assert err >= 0.1 * bound, (n_sigma, err, bound)  # the bound is not loose by more than 10x
    # the levels, whose dipole ball is smaller (LEVEL_DIPOLE_RATIO), within the same bound
    be = SpectralBackend([side] * 3, 1.0, grid, truncation=6.0, time_fft=False, adaptive_precision=False)
    for n_sigma in TRUNCATION_LADDER:
        m = be.solve(pos, rad, f, g, rtol=truncation_error(n_sigma))
        err = max(rel_max(m.velocity, ref.velocity), rel_max(m.angular_velocity, ref.angular_velocity),
                  rel_max(m.strain, ref.strain))
        assert err <= truncation_error(n_sigma), (n_sigma, err)
    assert be.truncation_solves == {f"{n:g}": 1 for n in TRUNCATION_LADDER}


def test_adaptive_rigidity_iteration_matches_exact_products():
    # force-free spheres in shear made rigid by the stresslet iteration: every solve is a CG
    # product asked for an accuracy (mobility._rigidity_cg), so the adaptive backend cuts most
    rng = np.random.default_rng(5)
    n, side, grid = 30, 24.0, (32, 32, 32)
    pos, rad = rng.uniform(0.0, side, (n, 3)), np.full(n, 1.2)
    bg = ShearFlow(rate=1.0, y0=0.5 * side)
    rtol = 1e-6
    def exact_backend():
        return SpectralBackend([side] * 3, 1.0, grid, time_fft=False, adaptive_truncation=False,
                               adaptive_precision=False)

    ref = solve_mobility(exact_backend(), pos, rad, background=bg, rtol=1e-12)
    exact = solve_mobility(exact_backend(), pos, rad, background=bg, rtol=rtol)
    be = SpectralBackend([side] * 3, 1.0, grid, time_fft=False)
    adaptive = solve_mobility(be, pos, rad, background=bg, rtol=rtol)
    assert len(be.truncation_solves) > 1 and be.precision_solves["single"] > 0  # some products were cut
    dist = ref.velocity - ref.background_velocity
    for name, scale in (("velocity", dist), ("angular_velocity", ref.angular_velocity), ("stresslet", ref.stresslet)):
        e_exact = rel_max(getattr(exact, name), getattr(ref, name), scale)
        e_adapt = rel_max(getattr(adaptive, name), getattr(ref, name), scale)
        # inexact Krylov (Bouras & Fraysse): each product's error is held to a tenth of the
        # tolerance's share, so the answer moves by about the tolerance's own error, not more
        assert e_adapt <= max(2.0 * e_exact, 10.0 * rtol), (name, e_adapt, e_exact)


def test_adaptive_products_converge_to_the_exact_answer():
    # with a tight tolerance the late products are asked for little and still cut, but the
    # iteration's answer is the exact one: the inexactness does not limit the attainable accuracy
    rng = np.random.default_rng(6)
    n, side, grid = 20, 24.0, (32, 32, 32)
    pos, rad = rng.uniform(0.0, side, (n, 3)), np.full(n, 1.2)
    bg = ShearFlow(rate=1.0, y0=0.5 * side)
    ref = solve_mobility(SpectralBackend([side] * 3, 1.0, grid, time_fft=False, adaptive_truncation=False,
                                         adaptive_precision=False), pos, rad, background=bg, rtol=1e-11)
    be = SpectralBackend([side] * 3, 1.0, grid, time_fft=False)
    got = solve_mobility(be, pos, rad, background=bg, rtol=1e-10)
    assert len(be.truncation_solves) > 1 and be.precision_solves["single"] > 0
    dist = ref.velocity - ref.background_velocity
    assert rel_max(got.velocity, ref.velocity, dist) < 1e-8
    assert rel_max(got.stresslet, ref.stresslet) < 1e-8
