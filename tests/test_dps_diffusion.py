"""D11, D12 of sheared spheres, the diffusion tensor of eqs 3-89..3-93, and a drag relaxation
time per species (``dps_diffusion``, ``dps_species``, ``theory.diffusion_tensor``).

The truths here are independent of the DPS: exact random-walk and Ornstein-Uhlenbeck paths in
shear generated in the test, scipy's adaptive integration of two spheres' drag ODEs, the
exact exponential decay of each sphere's velocity without collisions, and numpy's inverse.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from fcmfem import dps, dps_diffusion, dps_species, theory
from fcmfem.cli import main
from fcmfem.domains import PeriodicBox
from fcmfem.particles import Particles
from validation import check_close


# ----------------------------------------------------------------------------------------
# The estimator on synthetic paths
# ----------------------------------------------------------------------------------------
def random_walk_in_shear(D: np.ndarray, shear_rate: float, n: int, steps: int, h: float, seed: int):
    """Exact paths of a tracer with diffusion tensor D (2,2) in u = gamma y e_x.

    Returns t (K,), xi, Y, X (each (K, n)): the non-affine displacement, the transverse one, and
    the streamwise one relative to the advection at the starting height, X = xi + gamma int Y.
    Per step (dxi, dY, int (Y - Y_k) ds) is drawn from its exact Gaussian law.
    """
    rng = np.random.default_rng(seed)
    d11, d12, d22 = D[0, 0], D[0, 1], D[1, 1]
    cov = np.array([[2 * d11 * h, 2 * d12 * h, d12 * h**2],
                    [2 * d12 * h, 2 * d22 * h, d22 * h**2],
                    [d12 * h**2, d22 * h**2, 2 * d22 * h**3 / 3]])
    inc = rng.standard_normal((steps, n, 3)) @ np.linalg.cholesky(cov).T
    xi = np.zeros((steps + 1, n))
    Y = np.zeros((steps + 1, n))
    X = np.zeros((steps + 1, n))
    for k in range(steps):
        xi[k + 1] = xi[k] + inc[k, :, 0]
        Y[k + 1] = Y[k] + inc[k, :, 1]
        X[k + 1] = X[k] + inc[k, :, 0] + shear_rate * (Y[k] * h + inc[k, :, 2])
    return h * np.arange(steps + 1), xi, Y, X


def test_nonaffine_estimator_recovers_a_random_walk_in_shear():
    D = np.array([[1.7, -0.6], [-0.6, 0.9]])
    n = 20000
    t, xi, Y, X = random_walk_in_shear(D, 1.0, n, 40, 0.25, seed=4)
    d11, d12 = dps_diffusion.nonaffine_diffusivities(t, np.mean(Y**2, 1), np.mean(xi**2, 1), np.mean(xi * Y, 1))
    # one origin, n independent paths: the fitted slope has the scatter of the last moments,
    # std D11 sqrt(2/n) and sqrt((D11 D22 + D12^2)/n); 5 of those
    check_close("D11 of an exact random walk in shear from <xi^2>", d11, D[0, 0], rtol=5 * math.sqrt(2 / n),
                reference="the walk's own D11 (exact Gaussian increments)",
                tolerance_from="5 standard errors of n = 20000 paths")
    check_close("D12 of an exact random walk in shear from <xi Y>", d12, D[0, 1],
                atol=5 * math.sqrt((D[0, 0] * D[1, 1] + D[0, 1] ** 2) / n),
                reference="the walk's own D12", tolerance_from="5 standard errors of n = 20000 paths")


def test_affine_moments_are_those_of_the_walk():
    """<X^2> = 2 D11 t + 2 gamma D12 t^2 + (2/3) gamma^2 D22 t^3 and <XY> = 2 D12 t + gamma D22 t^2."""
    D = np.array([[1.2, 0.4], [0.4, 0.8]])
    n, gam = 20000, 1.5
    t, xi, Y, X = random_walk_in_shear(D, gam, n, 30, 0.2, seed=9)
    model = dps_diffusion.affine_moments(t[-1], D[0, 0], D[0, 1], D[1, 1], gam)
    xx, xy = np.mean(X[-1] ** 2), np.mean(X[-1] * Y[-1])
    # Gaussian X: std of the mean of X^2 is sqrt(2/n) <X^2>, of XY sqrt((<X^2><Y^2> + <XY>^2)/n)
    assert abs(xx - model["xx"]) < 5 * math.sqrt(2 / n) * model["xx"]
    assert abs(xy - model["xy"]) < 5 * math.sqrt((model["xx"] * model["yy"] + model["xy"] ** 2) / n)
    # the t^3 term is what makes fitting <X^2> for D11 ill-conditioned: after 9 strains it is 4/5 of <X^2>
    assert (2 / 3) * gam**2 * D[1, 1] * t[-1] ** 3 > 0.75 * model["xx"]


def ornstein_uhlenbeck_in_shear(tau: float, gam: float, q: float, n: int, steps: int, h: float, seed: int):
    """Exact paths of an inertial tracer without collisions: dw = -(w/tau + gamma v_y) dt + sqrt(q) dW_x,
    dv_y = -v_y/tau dt + sqrt(q) dW_y, from the stationary state; returns t, xi = int w, Y = int v_y,
    and the stationary covariance T (2,2) of (w, v_y).  Exact transition by Van Loan's method."""
    B = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -1 / tau, -gam], [0, 0, 0, -1 / tau]], dtype=float)
    G = np.zeros((4, 4))
    G[2, 2] = G[3, 3] = q
    M = expm(np.block([[-B, G], [np.zeros((4, 4)), B.T]]) * h)
    phi = M[4:, 4:].T
    Q = phi @ M[:4, 4:]
    L = np.linalg.cholesky(0.5 * (Q + Q.T))
    # stationary covariance of the velocities: B_v T + T B_v^T + q I = 0
    Bv = B[2:, 2:]
    T = np.linalg.solve(np.kron(np.eye(2), Bv) + np.kron(Bv, np.eye(2)), -q * np.eye(2).ravel()).reshape(2, 2)
    rng = np.random.default_rng(seed)
    z = np.zeros((n, 4))
    z[:, 2:] = rng.standard_normal((n, 2)) @ np.linalg.cholesky(T).T
    xi, Y = [np.zeros(n)], [np.zeros(n)]
    for _ in range(steps):
        z = z @ phi.T + rng.standard_normal((n, 4)) @ L.T
        xi.append(z[:, 0].copy())
        Y.append(z[:, 1].copy())
    return h * np.arange(steps + 1), np.array(xi), np.array(Y), T


def test_inertial_tracer_without_collisions_gives_the_thesis_dilute_limit():
    """phi -> 0 and no collisions (tau_c -> inf): A = [[1/tau, gamma], [0, 1/tau]] (eq 3-91), so
    D11 = tau (T11 - gamma tau T12), D22 = tau T22 and (D12 + D21)/2 = tau T12 - gamma tau^2 T22 / 2:
    the estimator and the sign of eq 3-90's shear term, against exact OU paths."""
    tau, gam, n = 1.0, 1.0, 20000
    t, xi, Y, T = ornstein_uhlenbeck_in_shear(tau, gam, 2.0, n, 120, 0.5, seed=2)
    d11, d12 = dps_diffusion.nonaffine_diffusivities(t, np.mean(Y**2, 1), np.mean(xi**2, 1), np.mean(xi * Y, 1))
    Tij = np.zeros((3, 3))
    Tij[:2, :2] = T
    Tij[2, 2] = T[1, 1]
    D = theory.diffusion_tensor(Tij, tau, math.inf, 0.0, gam)
    # 5 standard errors of one-origin moments of n paths (as for the random walk)
    check_close("D11 of an inertial tracer in shear without collisions", d11, D[0, 0], rtol=5 * math.sqrt(2 / n),
                reference="eq 3-93 at phi = 0, tau_c = inf (exact OU paths)",
                tolerance_from="5 standard errors of n = 20000 paths")
    check_close("(D12 + D21)/2 of an inertial tracer in shear without collisions", d12, 0.5 * (D[0, 1] + D[1, 0]),
                atol=5 * math.sqrt((D[0, 0] * D[1, 1] + D[0, 1] ** 2) / n),
                reference="eq 3-92 at phi = 0, tau_c = inf", tolerance_from="5 standard errors of n = 20000 paths")
    assert d12 < 0.0  # the shear makes streamwise and transverse wandering anti-correlated


# ----------------------------------------------------------------------------------------
# Theory, eqs 3-89..3-94
# ----------------------------------------------------------------------------------------
def test_diffusion_tensor_closed_form_against_numpy():
    Tij = np.array([[2.3, -0.7, 0.0], [-0.7, 1.1, 0.0], [0.0, 0.0, 1.3]])
    args = (4.0, 0.3, 0.25, 1.0, 0.8)
    A = theory.diffusion_frequency_matrix(*args)
    D = theory.diffusion_tensor(Tij, *args)
    np.testing.assert_allclose(D, np.linalg.solve(A, Tij), rtol=1e-13, atol=1e-15)  # round-off only
    phi_a = 1 / 4.0 + 1.8 / (3 * 0.3)
    assert D[2, 2] == pytest.approx(Tij[2, 2] / phi_a, rel=1e-14)  # D33 = T33 / phi_a
    det = phi_a**2 - A[1, 0] * A[0, 1]
    assert D[0, 0] == pytest.approx(phi_a / det * (Tij[0, 0] - A[0, 1] / phi_a * Tij[0, 1]), rel=1e-13)  # eq 3-93
    assert D[1, 1] == pytest.approx(phi_a / det * (Tij[1, 1] - A[1, 0] / phi_a * Tij[0, 1]), rel=1e-13)
    # T12 < 0 and phi_c > 0 make D12 negative, as the thesis says below eq 3-92
    assert A[0, 1] > 0 and D[0, 1] < 0


def test_diffusion_tensor_without_shear_is_isotropic():
    T = 0.7
    D = theory.diffusion_tensor(T * np.eye(3), 2.0, 0.5, 0.3, 0.0, e=0.9)
    np.testing.assert_allclose(D, theory.isotropic_self_diffusivity(T, 2.0, 0.5, e=0.9) * np.eye(3), rtol=1e-14)


# ----------------------------------------------------------------------------------------
# A relaxation time per sphere
# ----------------------------------------------------------------------------------------
def two_sphere_contact_time(si, sj, tau_i, tau_j, gam, sigma, horizon):
    """First contact time of two spheres following dv/dt = -(v - gamma y e_x)/tau in unbounded
    shear, by scipy's DOP853 at rtol 1e-12 with an event at |r| = sigma (independent of the kernels)."""
    def rhs(_, s):
        out = np.empty(12)
        for k, tau in ((0, tau_i), (6, tau_j)):
            x, v = s[k:k + 3], s[k + 3:k + 6]
            out[k:k + 3] = v
            out[k + 3:k + 6] = -(v - np.array([gam * x[1], 0.0, 0.0])) / tau
        return out

    def gap(_, s):
        return np.linalg.norm(s[6:9] - s[0:3]) - sigma
    gap.terminal, gap.direction = True, -1
    sol = solve_ivp(rhs, (0.0, horizon), np.concatenate([si, sj]), method="DOP853", rtol=1e-12, atol=1e-12,
                    events=gap)
    return sol.t_events[0][0] if sol.t_events[0].size else math.inf


@pytest.mark.parametrize("across", [False, True], ids=["direct", "lees-edwards-image"])
def test_contact_of_two_relaxation_times_against_brute_force(across):
    """Different tau_p: the relative motion is no single-tau flight; the kernel follows both paths."""
    L, gam, radii, taus = 16.0, 1.0, np.array([1.0, 0.6]), np.array([0.4, 5.0])
    c = L / 2
    # j's image just above the box trails i and overtakes it with the shear; or j beside i, thrown at it
    yi, yj, xj0, slip_i, slip_j = (14.9, 0.5 + L, 2.6, -0.5, 0.5) if across else (8.0, 8.6, 7.6, 1.0, -2.0)
    xi, xj = np.array([5.0, yi, 8.0]), np.array([xj0, yj, 8.3])
    # velocities: the fluid's plus a peculiar part
    vi = np.array([gam * (yi - c) + slip_i, 0.4, 0.0])
    vj = np.array([gam * (yj - c) + slip_j, -0.3, -0.1])
    # brute force in the unwrapped frame (j's image above the box is a sphere of the extended shear)
    t_ref = two_sphere_contact_time(np.concatenate([xi - [0, c, 0], vi]), np.concatenate([xj - [0, c, 0], vj]),
                                    taus[0], taus[1], gam, radii.sum(), 2.0)
    assert 0.05 < t_ref < 2.0
    box = PeriodicBox(size=[L, L, L], shear_rate=gam)
    pos, vel = np.array([xi, xj]), np.array([vi, vj])
    if across:  # the box holds j itself, one period below its image
        pos[1, 1] -= L
        vel[1, 0] -= gam * L
    cfg = dps.DPSConfig(relaxation_time=1.0, relaxation_times=taus, dt=2.0, neighbour_search="all",
                        record_collisions=True)
    res = dps.simulate(box, Particles(pos, radii, velocities=vel), cfg, steps=1, sample_every=1)
    # contacts are resolved to a gap of 5e-13 sigma; DOP853 at 1e-12: 1e-8 is far above both
    check_close(f"first contact of two spheres with tau_p 0.4 and 5 ({'image' if across else 'direct'})",
                res.collision_log["t"][0], t_ref, atol=1e-8,
                reference="scipy DOP853 (rtol 1e-12) of the two drag ODEs with a contact event",
                tolerance_from="contact tolerance 5e-13 sigma and the integrator's 1e-12")
    # the test has teeth: one tau for the pair (either sphere's) predicts another time
    for tau in taus:
        t_one = two_sphere_contact_time(np.concatenate([xi - [0, c, 0], vi]), np.concatenate([xj - [0, c, 0], vj]),
                                        tau, tau, gam, radii.sum(), 2.0)
        assert abs(t_one - t_ref) > 0.05


def test_equal_relaxation_times_given_per_sphere_change_nothing():
    r0 = dps.sheared_random_suspension(20, 0.15, 3.0, strain=1.5, seed=7)
    box = PeriodicBox(size=[(20 * 4 / 3 * math.pi / 0.15) ** (1 / 3)] * 3, shear_rate=1.0)
    from fcmfem.placement import random_positions
    p = Particles(random_positions(box, np.ones(20), seed=7), np.ones(20))
    cfg = dps.DPSConfig(relaxation_time=3.0, relaxation_times=np.full(20, 3.0))
    st = dps.initial_state(box, p, cfg)
    r1 = dps.simulate(box, p, cfg, steps=int(1.5 / st.dt), sample_every=max(1, int(0.25 / st.dt)), state=st)
    assert np.array_equal(r0.state.positions, r1.state.positions)  # bit-identical


def test_each_species_relaxes_with_its_own_time():
    """Without collisions v(t) - u = (v0 - u) exp(-t/tau_p): T_s(t) = T_s(0) exp(-2 t / tau_s) per species."""
    radii = np.array([0.05] * 6 + [0.1] * 6)
    species = np.array([0] * 6 + [1] * 6)
    taus = dps_species.particle_relaxation_times(species, dps_species.species_relaxation_times([0.05, 0.1], 1.5))
    assert np.allclose(np.unique(taus), [1.5, 6.0])  # a^2 at one density
    rng = np.random.default_rng(3)
    box = PeriodicBox(size=[30.0, 30.0, 30.0], shear_rate=0.0)
    pos = rng.uniform(0, 30, (12, 3))
    vel = 0.05 * rng.standard_normal((12, 3))
    cfg = dps.DPSConfig(relaxation_time=1.5, relaxation_times=taus, dt=0.1)
    seen = []
    res = dps.simulate(box, Particles(pos, radii, velocities=vel, species=species), cfg, steps=40, sample_every=10,
                       on_sample=lambda s, _: seen.append((s.time, s.velocities.copy())))
    assert res.state.n_collisions == 0
    for t, v in seen:
        for s, tau in ((0, 1.5), (1, 6.0)):
            sel = species == s
            T_t = np.mean(v[sel] ** 2)
            # exact flights: round-off only
            assert T_t == pytest.approx(np.mean(vel[sel] ** 2) * math.exp(-2 * t / tau), rel=1e-12)
    rows = res.statistics["species"]
    assert [r["relaxation_time"] for r in rows] == pytest.approx([1.5, 6.0])
    assert [r["count"] for r in rows] == [6, 6]


BIDISPERSE = """
name = "bidisperse"
[domain]
size = [14.0, 14.0, 14.0]
shear_rate = 1.0
[particles.random]
species = [{{radius = 0.5, volume_fraction = 0.04}}, {{radius = 1.0, volume_fraction = 0.06}},
           {{radius = 0.75, count = 3{extra}}}]
seed = 3
[model]
kind = "{kind}"
{model}
[time]
steps = 30
[output]
every = 10
"""


def test_bidisperse_scene_reports_each_species(write_scene, tmp_path):
    text = BIDISPERSE.format(extra=", relaxation_time = 0.3", kind="dps", model="stokes_number = 2.0")
    out = tmp_path / "out"
    assert main(["run", str(write_scene(text)), "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["model"]["reference_radius"] == 0.5
    rows = res["statistics"]["species"]
    # tau_ref = St / gamma at species 0's radius, (a/a_0)^2 for species 1, its own for species 2
    assert [r["relaxation_time"] for r in rows] == pytest.approx([2.0, 8.0, 0.3])
    assert [r["radius"] for r in rows] == [0.5, 1.0, 0.75]
    for key in ("D11", "D12", "D22", "D33", "T"):
        assert all(key in r for r in rows)
    assert "D11" in res["statistics"] and "D12" in res["statistics"]


@pytest.mark.parametrize("extra,kind,model,word", [
    (", relaxation_time = -1.0", "dps", "stokes_number = 2.0", "relaxation_time"),
    (", relaxation_time = \"fast\"", "dps", "stokes_number = 2.0", "relaxation_time"),
    (", relaxation_time = 1.0", "fcm", "", "DPS parameter"),
])
def test_bad_species_relaxation_time_is_refused(extra, kind, model, word, write_scene, capsys):
    rc = main(["check", str(write_scene(BIDISPERSE.format(extra=extra, kind=kind, model=model)))])
    err = capsys.readouterr().err
    assert rc == 2 and word in err, err


def test_multi_origin_fit_recovers_the_walk():
    """The study's estimator (all time origins, ``multi_origin_moments`` + ``fit_tensor``)."""
    D = np.array([[1.7, -0.6], [-0.6, 0.9]])
    n = 2000
    t, xi, Y, X = random_walk_in_shear(D, 1.0, n, 200, 0.25, seed=5)
    record = np.stack([X, Y, np.zeros_like(Y), xi], axis=-1)
    est = dps_diffusion.fit_tensor(t[:21], dps_diffusion.multi_origin_moments(record, 20), 1.0, 5.0)
    # overlapping origins beat one origin; 5 one-origin standard errors of n paths still bound them
    assert est["D11"] == pytest.approx(D[0, 0], rel=5 * math.sqrt(2 / n))
    assert est["D22"] == pytest.approx(D[1, 1], rel=5 * math.sqrt(2 / n))
    assert est["D12"] == pytest.approx(D[0, 1], abs=5 * math.sqrt((D[0, 0] * D[1, 1] + D[0, 1] ** 2) / n))


def test_scene_relaxation_times_scale_from_species_zero():
    species, radii = np.array([0, 1, 0, 1]), np.array([1.0, 2.0, 1.0, 2.0])
    # explicit particles: species are the distinct radii, smallest first; tau_p ~ a^2
    assert dps_species.scene_relaxation_times([], species, radii, 3.0) == pytest.approx([3.0, 12.0, 3.0, 12.0])
    tables = [{"radius": 1.0, "count": 2}, {"radius": 2.0, "count": 2, "relaxation_time": 0.5}]
    assert dps_species.scene_relaxation_times(tables, species, radii, 3.0) == pytest.approx([3.0, 0.5, 3.0, 0.5])
    assert dps_species.reference_radius(species, radii) == 1.0
    # one species: None (every sphere has the scene's tau_p, the scalar path)
    assert dps_species.scene_relaxation_times([], np.zeros(3, dtype=int), np.ones(3), 3.0) is None


def test_bad_relaxation_times_are_refused_before_the_run():
    box = PeriodicBox(size=[10.0] * 3, shear_rate=1.0)
    p = Particles(np.array([[2.0, 2.0, 2.0], [6.0, 6.0, 6.0]]), np.ones(2))
    with pytest.raises(ValueError, match="relaxation_times must all be > 0"):
        dps.initial_state(box, p, dps.DPSConfig(relaxation_time=1.0, relaxation_times=np.array([1.0, -2.0])))
    with pytest.raises(ValueError, match="one value per sphere"):
        dps.simulate(box, p, dps.DPSConfig(relaxation_time=1.0, relaxation_times=np.ones(3), dt=0.1), 1, 1)
