"""FE (Taylor-Hood P2-P1) against the spectral (FFT) backend on the same periodic scenes.

Independent truth: the spectral backend solves the same FCM problem (same envelopes, same
truncation, same gauge: mean force density removed, zero mean fluid velocity) with spectral
accuracy; on the 48^3 grid used here it agrees with 64^3 to ~1e-8 (measured: V 1.3e-8,
Omega 2.5e-8, S 3.6e-9), so its answer is exact at the FE error levels (1e-3..1e-1) compared
below.  Nothing in the FE code path is shared with it except the envelope definitions in
``forcing`` and the rigidity iteration in ``mobility``.

1. Static: a random suspension of 10 spheres (radii 1 and 0.8, volume fraction 0.13) in shear
   with stresslets and a few external forces and torques, and a single sphere with a force and
   a torque in shear; the FE-minus-spectral differences of V, Omega, S over three meshes
   (6^3, 8^3, 10^3 cubes in L = 2 pi) must fall at a fitted rate, and be small on the finest.
2. Dynamic: three spheres integrated for 1.6 strain units (AB4, dt = 0.2) on both backends;
   the trajectories must agree within a Gronwall bound built from the measured FE velocity
   error, and agree better on the finer mesh.

All tests share the FE backends, built once.  LU (MUMPS) rather than fieldsplit, measured on
this machine: the suspension solve (16 Stokes solves) takes 0.9 + 16.2 s with fieldsplit and
4.9 + 4.7 s (setup + solves) with LU on 8^3, 1.7 + 36.1 s and 18.8 + 8.9 s on 10^3; one
evaluation of the dynamic scene on 8^3 takes 9.4 s with fieldsplit and 1.1 s with LU, and the
dynamic test needs ~17 per mesh.  With LU, spreading/filtering dominates a solve.
The whole file runs in ~2 min on 2 loaded cores.
Envelopes are truncated at 5 sigma (not the default 6) in both backends: at L = 2 pi the default
cutoff would exceed L/2 for a = 1, and the truncated mass (~1e-5 of the envelope) is the same
in both backends, so it is part of the model, not an error.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("dolfinx")
pytest.importorskip("dolfinx_mpc")

from fcmfem.dynamics import FCMModel, integrate  # noqa: E402
from fcmfem.mobility import ShearFlow, solve_mobility  # noqa: E402
from validation import check_bound  # noqa: E402
from fcmfem.particles import PeriodicBox  # noqa: E402
from fcmfem.placement import random_positions  # noqa: E402
from fcmfem.spectral import SpectralBackend  # noqa: E402
from fcmfem.fem import FEMBackend  # noqa: E402

L = 2 * np.pi
MU = 1.0
RATE = 1.0
TRUNCATION = 5.0
RIGID_RTOL = 1e-7  # rigidity CG: far below the FE differences (>= 1e-3), so it does not pollute them
MESHES = (6, 8, 10)
SPECTRAL_GRID = 48

_FE: dict = {}
TIMINGS: dict = {}


def fe_backend(n: int) -> FEMBackend:
    """Periodic box L = 2 pi, n^3 cubes, MUMPS LU (cached for the module)."""
    if n not in _FE:
        t0 = time.perf_counter()
        _FE[n] = FEMBackend("periodic", [L] * 3, MU, cells=(n, n, n), linear="lu", truncation=TRUNCATION)
        TIMINGS[f"fe{n}_setup_s"] = time.perf_counter() - t0
    return _FE[n]


def spectral_backend(grid: int = SPECTRAL_GRID) -> SpectralBackend:
    return SpectralBackend([L] * 3, MU, (grid,) * 3, truncation=TRUNCATION)


def fitted_rate(h, err) -> float:
    """Slope of log(err) against log(h) by least squares."""
    return float(np.polyfit(np.log(h), np.log(err), 1)[0])


def relative(a, b) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


# ------------------------------------------------------------------------------------ static
N_SUSP = 10
SUSP_RADII = np.where(np.arange(N_SUSP) % 2 == 0, 1.0, 0.8)


@pytest.fixture(scope="module")
def suspension():
    """Positions, forces, torques of the random suspension; spectral and FE mobility results."""
    box = PeriodicBox(size=np.full(3, L), shear_rate=RATE)
    x = random_positions(box, SUSP_RADII, seed=11, min_gap=0.3)
    rng = np.random.default_rng(5)
    force = np.zeros((N_SUSP, 3))
    torque = np.zeros((N_SUSP, 3))
    force[:4] = rng.normal(size=(4, 3))
    torque[:4] = 0.5 * rng.normal(size=(4, 3))
    bg = ShearFlow(RATE, L / 2)

    def solve(backend):
        return solve_mobility(backend, x, SUSP_RADII, force, torque, bg, dipole="stresslet", rtol=RIGID_RTOL)

    t0 = time.perf_counter()
    ref = solve(spectral_backend())
    TIMINGS["spectral_static_s"] = time.perf_counter() - t0
    rows = []
    for n in MESHES:
        be = fe_backend(n)
        t0 = time.perf_counter()
        res = solve(be)
        TIMINGS[f"fe{n}_static_s"] = time.perf_counter() - t0
        rows.append((be.mesh_size(), res))
    return x, bg.moments(x), ref, rows


def test_suspension_fe_converges_to_spectral(suspension):
    x, bg, ref, rows = suspension
    h = np.array([r[0] for r in rows])
    # disturbance parts only: the background is common to both and exact in both
    dv = np.array([relative(r.velocity - bg.velocity, ref.velocity - bg.velocity) for _, r in rows])
    do = np.array([relative(r.angular_velocity - bg.angular_velocity, ref.angular_velocity - bg.angular_velocity)
                   for _, r in rows])
    ds = np.array([relative(r.stresslet, ref.stresslet) for _, r in rows])
    info = dict(h=h, dV=dv, dOmega=do, dS=ds, timings=TIMINGS)
    assert np.all(np.diff(dv) < 0) and np.all(np.diff(do) < 0) and np.all(np.diff(ds) < 0), info
    # Rates.  Measured on 6/8/10^3 (longest edge h = 1.81/1.36/1.09, i.e. h/sigma' = 4.0..2.4
    # for a = 1 and 5.0..3.0 for a = 0.8): V 4.29, Omega 2.38, S 2.43.  P2 velocities converge
    # at h^3 in L2 and V (a smooth L2 functional) at least as fast; Omega and S filter velocity
    # *gradients* with the narrow dipole envelope sigma' and are still pre-asymptotic on these
    # meshes (rates 3.0 and 3.6 are measured on 8..16^3 in docs/fem.md).  The bounds sit below
    # the measured values with room for a different random scene, yet exclude first-order
    # convergence and the no-convergence of a gauge or mean-force mismatch.
    ref = "spectral FCM of the same scene (exponentially converged)"
    for name, e, p in (("V", dv, 2.5), ("Omega", do, 1.8), ("S", ds, 1.8)):
        check_bound(f"FE -> spectral, random suspension in shear: rate of {name} (6^3..10^3)", fitted_rate(h, e),
                    above=p, reference=ref, tolerance_from="P2: h^3 for V; gradients pre-asymptotic, > 1.8")
    # Finest mesh (10^3): measured 1.38e-2 (V), 9.8e-2 (Omega), 1.69e-2 (S).  Bounds 1.5x those:
    # at the measured rates (2.4..4.3) a 1.5x larger error is what a 10-18% coarser mesh gives,
    # so any regression worse than a loss of resolution of that size fails; the values are
    # deterministic (fixed seed), only round-off and the rigidity tolerance (1e-7) vary.  (Omega's relative error is
    # large because the disturbance rotation of the torque-free spheres in shear is small.)
    assert dv[-1] < 2e-2 and do[-1] < 0.15 and ds[-1] < 2.5e-2, info


@pytest.fixture(scope="module")
def single_sphere():
    """One sphere (a = 1) with a force and a torque in shear, stresslet: spectral and FE results."""
    x = np.array([[L / 2 + 0.3, L / 2 + 0.1, L / 2 - 0.2]])  # off the mesh's symmetry points
    radii = np.ones(1)
    force = np.array([[1.0, -0.4, 0.3]])
    torque = np.array([[0.2, 0.5, -0.3]])
    bg = ShearFlow(RATE, L / 2)

    def solve(backend):
        return solve_mobility(backend, x, radii, force, torque, bg, dipole="stresslet", rtol=RIGID_RTOL)

    ref = solve(spectral_backend())
    t0 = time.perf_counter()
    rows = [(fe_backend(n).mesh_size(), solve(fe_backend(n))) for n in MESHES]
    TIMINGS["fe_single_s"] = time.perf_counter() - t0
    return bg.moments(x), ref, rows


def test_single_sphere_fe_converges_to_spectral(single_sphere):
    bg, ref, rows = single_sphere
    h = np.array([r[0] for r in rows])
    dv = np.array([relative(r.velocity - bg.velocity, ref.velocity - bg.velocity) for _, r in rows])
    do = np.array([relative(r.angular_velocity - bg.angular_velocity, ref.angular_velocity - bg.angular_velocity)
                   for _, r in rows])
    ds = np.array([relative(r.stresslet, ref.stresslet) for _, r in rows])
    info = dict(h=h, dV=dv, dOmega=do, dS=ds)
    assert np.all(np.diff(dv) < 0) and np.all(np.diff(do) < 0) and np.all(np.diff(ds) < 0), info
    # Measured rates on 6/8/10^3: V 6.6 (pre-asymptotic: the error changes sign structure
    # between meshes, so do not read it as the asymptotic rate), Omega 2.9, S 2.2; bounds as
    # in the suspension test and for the same reasons.
    ref = "spectral FCM of the same scene (exponentially converged)"
    for name, e, p in (("V", dv, 2.5), ("Omega", do, 1.8), ("S", ds, 1.8)):
        check_bound(f"FE -> spectral, one sphere with F, T in shear: rate of {name} (6^3..10^3)", fitted_rate(h, e),
                    above=p, reference=ref, tolerance_from="P2: h^3 for V; gradients pre-asymptotic, > 1.8")
    # Finest mesh: measured 4.1e-3 (V), 0.175 (Omega: the disturbance rotation here is only the
    # torque's T/(8 pi mu a^3) ~ 0.025, next to the -rate/2 = -0.5 of the shear; 0.175 of it is
    # 0.9% of the total rotation rate), 1.30e-2 (S).  Bounds 1.5x, as above.
    assert dv[-1] < 6e-3 and do[-1] < 0.26 and ds[-1] < 2e-2, info


# ----------------------------------------------------------------------------------- dynamic
DYN_RADII = np.ones(3)
DT, STEPS = 0.2, 8  # T = 1.6 strain units; AB4 after three RK4 starting steps: 17 evaluations
DYN_GRID = 32  # spectral grid of the dynamic reference (checked against 48^3 in the test)


def dyn_initial() -> np.ndarray:
    """Two spheres on a shear-collision course (closest gap ~0.6a) and a sedimenting third."""
    c = L / 2
    return np.array([[c - 1.6, c + 1.2, c], [c + 1.4, c - 1.2, c + 0.5], [0.9, c + 0.3, c - 2.4]])


class RecordingModel(FCMModel):
    """FCMModel that keeps (positions, velocity) of every evaluation (AB steps and RK stages)."""

    def evaluate(self, positions, guess=None):
        ev = super().evaluate(positions, guess)
        self.record.append((np.array(positions, copy=True), ev.mobility.velocity.copy()))
        return ev


def dyn_model(backend) -> RecordingModel:
    box = PeriodicBox(size=np.full(3, L), shear_rate=RATE)
    force = np.zeros((3, 3))
    force[2, 1] = -6 * np.pi * MU * 0.5  # the third sphere sediments at about 0.5 a per unit time
    model = RecordingModel(backend=backend, domain=box, radii=DYN_RADII, viscosity=MU, force=force,
                           dipole="stresslet", rigidity_rtol=RIGID_RTOL)
    model.record = []
    return model


def log_norm(model: FCMModel, x: np.ndarray, delta: float = 1e-2) -> float:
    """Logarithmic 2-norm mu(J) = max eig (J + J^T)/2 of the Jacobian J = dV/dY (3N x 3N) at x.

    Central differences with delta = 1e-2: O(delta^2) truncation ~1e-4 relative; the 5-sigma
    envelope cutoff makes V(Y) jump by ~4e-6 |V| as grid points enter the support, i.e. ~4e-4
    noise in the quotients: both far below mu ~ 0.5.
    """
    n = x.shape[0]
    jac = np.zeros((3 * n, 3 * n))
    for k in range(3 * n):
        dx = np.zeros(3 * n)
        dx[k] = delta
        vp = model.evaluate(x + dx.reshape(n, 3)).mobility.velocity
        vm = model.evaluate(x - dx.reshape(n, 3)).mobility.velocity
        jac[:, k] = (vp - vm).reshape(-1) / (2 * delta)
    return float(np.linalg.eigvalsh(0.5 * (jac + jac.T)).max())


def evaluation_times() -> np.ndarray:
    """Times of the 17 evaluations of integrate(order=4): RK4 stages t, t+dt/2, t+dt/2, t+dt
    for the first three steps, then one per AB4 step."""
    rk = [t + c * DT for t in DT * np.arange(3) for c in (0.0, 0.5, 0.5, 1.0)]
    return np.array(rk + list(DT * np.arange(3, STEPS)))


def gronwall_bound(times: np.ndarray, eps: np.ndarray, mu: float, t_end: float) -> float:
    """Upper bound of int_0^T exp(mu (T - t)) eps(t) dt, eps taken on each interval between
    samples as the larger of its two end values (the last sample held to T)."""
    order = np.argsort(times, kind="stable")
    t, e = times[order], eps[order]
    knots = np.append(t, t_end)
    level = np.append(np.maximum(e[:-1], e[1:]), e[-1])
    w = (np.expm1(mu * (t_end - knots[:-1])) - np.expm1(mu * (t_end - knots[1:]))) / mu if mu != 0 else np.diff(knots)
    return float(np.sum(level * w))


def test_dynamic_scene_fe_follows_spectral():
    """Same scene, same integrator, both backends: trajectories agree within the FE velocity error.

    Bound.  Let e(t) = Y_FE(t) - Y_S(t) (all 3N coordinates, unwrapped displacements).  Then
        de/dt = [V_FE(Y_FE) - V_S(Y_FE)] + [V_S(Y_FE) - V_S(Y_S)],
    the first term is the FE velocity discretisation error eps(Y_FE) at the FE configuration,
    and e . (second term) <= mu |e|^2, mu the largest logarithmic norm of the Jacobian dV_S/dY
    between the two trajectories (the one-sided Lipschitz constant: for the simple shear alone
    mu = rate/2, where the plain Lipschitz constant rate would overestimate the growth of the
    nilpotent shear coupling).  So d|e|/dt <= eps(t) + mu |e|, and Gronwall with e(0) = 0:
        |e(T)| <= int_0^T exp(mu (T - t)) eps(t) dt       (<= eps_max T exp(mu T)).
    eps is measured exactly where it enters: at every configuration the FE run evaluated (17
    per run, <= dt = 0.2 apart, i.e. < 0.5 a of motion, under half a cell), against the
    spectral velocity at the same positions; mu is the largest one over three of them (start,
    middle, end; the trajectories stay within 0.02 of each other).  Both runs use the same
    AB4/RK4 scheme and step, so their time-discretisation errors cancel to leading order; the
    full size eta of the spectral run's time error (Richardson estimate from dt/2) is added once
    per run, 2 eta, to cover what does not cancel.  No factor is fitted: every term is measured.

    Measured (6^3 / 8^3): |e(T)| = 0.0170 / 0.0077, bound 0.041 / 0.019; eps at the start
    0.0106 / 0.0051 (eps(0) T = 0.0169 / 0.0082, close to |e(T)|), eps_max 0.0162 / 0.0062;
    mu = 0.65; eta = 2.7e-3.  Path lengths 1.88, 1.79, 0.42 (a = 1); closest gap of the pair
    0.59 a (sampled at the evaluations).
    """
    x0 = dyn_initial()
    t_end = DT * STEPS
    t0 = time.perf_counter()
    spec_model = dyn_model(spectral_backend(DYN_GRID))
    spec = integrate(spec_model, x0, DT, STEPS)
    fine = integrate(dyn_model(spectral_backend(DYN_GRID)), x0, DT / 2, 2 * STEPS)
    eta = np.linalg.norm(spec.displacement - fine.displacement) * 16.0 / 15.0
    TIMINGS["spectral_dyn_s"] = time.perf_counter() - t0
    # the 32^3 reference is converged: against 48^3 at the start, far below the FE errors (>1e-3)
    v32 = spec_model.record[0][1]
    v48 = dyn_model(spectral_backend(48)).evaluate(x0).mobility.velocity
    assert np.linalg.norm(v32 - v48) < 1e-6 * np.linalg.norm(v48)
    # the spheres do move and interact: each travels more than 0.4a, the pair passes at a gap < a
    moved = np.linalg.norm(spec.displacement, axis=1)
    assert moved.min() > 0.4
    gap = min(np.linalg.norm(x[0] - x[1]) - 2.0 for x, _ in spec_model.record)
    assert 0.0 < gap < 1.0, gap

    probe = dyn_model(spectral_backend(DYN_GRID))
    rows = {}
    for n in (6, 8):
        t0 = time.perf_counter()
        fe_model = dyn_model(fe_backend(n))
        st = integrate(fe_model, x0, DT, STEPS)
        TIMINGS[f"fe{n}_dyn_s"] = time.perf_counter() - t0
        eps = [np.linalg.norm(v - probe.evaluate(x).mobility.velocity) for x, v in fe_model.record]
        assert len(eps) == len(evaluation_times())
        configs = [fe_model.record[k][0] for k in (0, len(fe_model.record) // 2, -1)]
        mu = max(log_norm(probe, x) for x in configs)
        bound = gronwall_bound(evaluation_times(), np.array(eps), mu, t_end) + 2 * eta
        err = float(np.linalg.norm(st.displacement - spec.displacement))
        rows[n] = dict(err=err, bound=bound, eps0=eps[0], eps_max=max(eps), mu=mu, eta=eta, eps0_T=eps[0] * t_end)
    for n, r in rows.items():
        assert r["err"] <= r["bound"], (n, r)
    # the trajectories converge with the mesh: at least second order in h (the velocities
    # converge at > 2.5, test above), (6/8)^2 = 0.56
    assert rows[8]["err"] < (6 / 8) ** 2 * rows[6]["err"], rows
