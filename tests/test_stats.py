"""Suspension statistics against analytic and statistical truth."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from conftest import Box, all_pairs
from validation import check_close  # noqa: E402

from fcmfem.interactions import RepulsionBarrier, repulsion_forces
from fcmfem.stats import (
    SuspensionStatistics,
    Unwrapper,
    angular_distribution,
    autocorrelation,
    autocorrelation_diffusivity,
    ball_volume_in_domain,
    covariance,
    diffusivity,
    effective_viscosity,
    granular_temperature,
    integral_time,
    mean_square_displacement,
    pair_distribution,
    rotation_fluctuations,
    velocity_fluctuations,
    velocity_pdf,
)


def ou_process(rng, n_steps, n, dt, tau, sigma, dims=3):
    """Exact discretisation of an Ornstein-Uhlenbeck velocity: variance sigma^2, R(t) = exp(-t/tau)."""
    f = np.exp(-dt / tau)
    v = np.empty((n_steps, n, dims))
    v[0] = sigma * rng.normal(size=(n, dims))
    kick = sigma * np.sqrt(1 - f**2)
    for k in range(1, n_steps):
        v[k] = f * v[k - 1] + kick * rng.normal(size=(n, dims))
    return v


# ------------------------------------------------------------------------- covariances


def test_fluctuations_are_taken_about_the_background_exactly():
    rng = np.random.default_rng(0)
    box = Box([4.0, 3.0, 5.0], shear_rate=1.7)
    x = rng.uniform(0, 3.0, size=(500, 3))
    noise = rng.normal(size=(500, 3)) @ np.array([[1.0, 0.3, 0], [0, 0.5, 0], [0, 0, 0.2]])
    v = box.background_velocity(x) + noise
    T = covariance(velocity_fluctuations(box, x, v))
    # the shear is removed exactly, leaving the (biased) covariance of the added noise
    assert T == pytest.approx(np.cov(noise.T, bias=True), rel=1e-10, abs=1e-13)
    assert granular_temperature(T) == pytest.approx(np.trace(np.cov(noise.T, bias=True)) / 3, rel=1e-10)
    omega = np.array([0.0, 0.0, -0.85]) + noise  # solid-body rotation of the shear, -gamma/2 e_z
    w = covariance(rotation_fluctuations(box, omega))
    assert w == pytest.approx(np.cov(noise.T, bias=True), rel=1e-10, abs=1e-13)


def test_covariance_of_a_known_gaussian():
    rng = np.random.default_rng(1)
    sigma = np.array([[2.0, -0.6, 0.1], [-0.6, 1.0, 0.0], [0.1, 0.0, 0.5]])
    m = 40000
    v = rng.multivariate_normal([0.3, -1.0, 2.0], sigma, size=(8, m // 8))
    T = covariance(v)
    # standard error of a sample covariance: sqrt((S_ii S_jj + S_ij^2) / M); 5 sigma
    se = np.sqrt((np.outer(np.diag(sigma), np.diag(sigma)) + sigma**2) / m)
    assert np.all(np.abs(T - sigma) < 5 * se)


# ------------------------------------------------------------------------- g(r)


def test_pair_distribution_of_ideal_gas_is_one_periodic_and_bidisperse():
    rng = np.random.default_rng(2)
    box = Box([10.0, 10.0, 10.0])
    n, configs = 300, 6
    species = (np.arange(n) % 3 == 0).astype(int)
    edges = np.linspace(0.5, 5.0, 10)
    x = rng.uniform(0, 10.0, size=(configs, n, 3))
    counts = expected = 0
    from fcmfem.stats import pair_counts

    for c in range(configs):
        cc, ee = pair_counts(box, x[c], edges, species, 2, all_pairs(box, x[c], 5.0))
        counts, expected = counts + cc, expected + ee
    g = counts / expected
    # Poisson counts: |g - 1| < 5 / sqrt(expected) per bin and species pair
    assert np.all(np.abs(g - 1) < 5 / np.sqrt(expected))
    assert expected.min() > 30  # the test has statistical power


def test_pair_distribution_of_ideal_gas_in_a_slab_needs_the_wall_correction():
    rng = np.random.default_rng(3)
    slab = Box([8.0, 2.0, 8.0], walls=True)
    n, configs = 250, 8
    edges = np.linspace(0.25, 3.0, 12)
    g_sum = []
    for c in range(configs):
        x = rng.uniform(0, 1, size=(n, 3)) * slab.size
        g_sum.append(pair_distribution(slab, x, edges, pairs=all_pairs(slab, x, 3.0)))
    counts_total = sum(np.asarray(gd.total) for gd in g_sum) / configs
    # shells cut by the walls are accounted for: g = 1 within 5 Poisson sigmas of the mean
    per_config_expect = np.diff(ball_volume_in_domain(slab, rng.uniform(0, 1, (20000, 3)) * slab.size,
                                                      edges), axis=1).mean(axis=0) * n * (n - 1) / 2 / slab.volume()
    assert np.all(np.abs(counts_total - 1) < 5 / np.sqrt(per_config_expect * configs))
    # without the correction the largest shells would be short by the caps beyond the walls
    full = np.diff(4 / 3 * np.pi * edges**3)
    assert per_config_expect[-1] < 0.6 * full[-1] * n * (n - 1) / 2 / slab.volume()


def test_pair_distribution_of_a_cubic_lattice():
    b, m = 1.0, 6
    box = Box([b * m] * 3)
    grid = np.stack(np.meshgrid(*[np.arange(m) * b] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5 * b
    n = len(grid)
    edges = np.array([0.9, 1.1, 1.3, 1.5])
    gd = pair_distribution(box, grid, edges, pairs=all_pairs(box, grid, 1.5))
    # 6 nearest neighbours at b, 12 at sqrt(2) b: 3N and 6N unordered pairs, nothing between
    shell = np.diff(4 / 3 * np.pi * edges**3)
    ideal = 0.5 * (n - 1) * n * shell / box.volume()
    assert gd.total == pytest.approx([3 * n / ideal[0], 0.0, 6 * n / ideal[2]], rel=1e-12)


def test_angular_distribution_isotropic():
    rng = np.random.default_rng(4)
    d = rng.normal(size=(20000, 3))
    _, ratio = angular_distribution(d, bins=12)
    # isotropic separations: azimuth in the shear plane uniform; each bin holds 40000/12 samples
    assert np.all(np.abs(ratio - 1) < 5 * np.sqrt(12 / 40000))


# ------------------------------------------------------------------------- PDF


def test_velocity_pdf_of_gaussian_samples():
    rng = np.random.default_rng(5)
    v = 0.37 * rng.normal(size=200000)
    pdf = velocity_pdf(v, bins=40, width=4.0)
    width = pdf.x[1] - pdf.x[0]
    # normalised: the mass inside +-4 sigma is 0.99994
    assert np.sum(pdf.density) * width == pytest.approx(0.99994, abs=1e-3)
    # each bin's count is Poisson: density error sqrt(p / (M w)); 5 sigma plus binning O(w^2)
    err = np.sqrt(pdf.gaussian / (v.size * width))
    assert np.all(np.abs(pdf.density - pdf.gaussian) < 5 * err + 0.01 * pdf.gaussian + 1e-4)


# ------------------------------------------------------------------------- autocorrelation


def test_ou_autocorrelation_integral_time_and_diffusivity():
    rng = np.random.default_rng(6)
    tau, sigma, dt = 0.5, 0.2, 0.05
    v = ou_process(rng, 2000, 200, dt, tau, sigma, dims=1)[..., 0]
    r = autocorrelation(v, 160)  # 16 tau: R has decayed to 1e-7
    t = np.arange(160) * dt
    # 200 particles x 200 tau: about 4e4 independent samples, sd of R about 0.007
    assert r[:60] == pytest.approx(np.exp(-t[:60] / tau), abs=0.035)
    # the integral accumulates the noise of 160 lags: sd about 0.05 tau
    assert integral_time(r, dt) == pytest.approx(tau, rel=0.15)
    # eq 2-41: D = T * T_L = sigma^2 tau for an OU velocity
    assert autocorrelation_diffusivity(sigma**2, r, dt) == pytest.approx(sigma**2 * tau, rel=0.15)


def test_integral_time_trapezoid_exact_for_linear():
    r = 1 - np.arange(11) / 10.0  # triangle of area 0.5 with dt = 0.1
    assert integral_time(r, 0.1) == pytest.approx(0.5, rel=1e-14)


# ------------------------------------------------------------------------- MSD and diffusivity


def test_random_walk_diffusivity():
    rng = np.random.default_rng(7)
    dcoef, dt = 0.3, 0.1
    steps = np.sqrt(2 * dcoef * dt) * rng.normal(size=(400, 300, 2))
    x = np.cumsum(steps, axis=0)
    msd = mean_square_displacement(x, 100)
    t = np.arange(100) * dt
    # MSD = 2 D t exactly in expectation; 300 walkers x 400 steps, relative sd ~ 2%
    assert msd[1:] == pytest.approx(np.broadcast_to(2 * dcoef * t[1:, None], msd[1:].shape), rel=0.1)
    for c in range(2):
        assert diffusivity(t, msd[:, c]) == pytest.approx(dcoef, rel=0.05)


def test_ballistic_motion_is_not_diffusive():
    rng = np.random.default_rng(8)
    v = rng.normal(size=(200, 2))
    t = np.arange(100) * 0.1
    x = t[:, None, None] * v[None]
    msd = mean_square_displacement(x, 100)
    # slope 2 everywhere: no diffusive regime
    assert diffusivity(t, msd[:, 0]) is None


def test_ou_positions_become_diffusive_with_d_equal_sigma2_tau():
    rng = np.random.default_rng(9)
    tau, sigma, dt = 0.2, 0.5, 0.05
    v = ou_process(rng, 3000, 200, dt, tau, sigma, dims=1)
    x = np.cumsum(v * dt, axis=0)
    msd = mean_square_displacement(x, 400)  # 100 tau
    t = np.arange(400) * dt
    # Taylor: D = sigma^2 tau (1 + O(dt/tau) from the rectangle rule: exp(-dt/tau) sums)
    exact = sigma**2 * dt * (1 + np.exp(-dt / tau)) / (2 * (1 - np.exp(-dt / tau)))
    assert exact == pytest.approx(sigma**2 * tau, rel=0.01)
    # 200 walkers: statistical error of the long-lag slope about 5%; 15%
    assert diffusivity(t, msd[:, 0]) == pytest.approx(exact, rel=0.15)
    # only up to 4 tau: still ballistic-to-diffusive crossover, not detected
    assert diffusivity(t[:16], msd[:16, 0]) is None


def test_unwrapper_recovers_straight_lines_across_lees_edwards_boundaries():
    box = Box([3.0, 2.0, 2.5], shear_rate=0.0, offset=1.1)
    rng = np.random.default_rng(10)
    x0 = rng.uniform(0, 1, (20, 3)) * box.size
    vel = rng.normal(size=(20, 3))
    un = Unwrapper.start(box.wrap(x0)[0])
    dt = 0.05
    for k in range(1, 200):
        disp = un.update(box, box.wrap(x0 + k * dt * vel)[0])
    # steps below half a period; only rounding accumulates over 200 additions
    assert disp == pytest.approx(199 * dt * vel, abs=1e-10)
    un2 = Unwrapper.from_dict(un.to_dict())
    assert np.array_equal(un2.displacement, un.displacement)


# ------------------------------------------------------------------------- viscosity


def test_einstein_viscosity_from_rigid_sphere_stresslets():
    rng = np.random.default_rng(11)
    mu, gamma, a = 0.7, 2.3, 0.25
    box = Box([5.0, 5.0, 5.0], shear_rate=gamma)
    n = 40
    e = np.zeros((3, 3))
    e[0, 1] = e[1, 0] = 0.5 * gamma
    s = np.broadcast_to(20 / 3 * np.pi * mu * a**3 * e, (n, 3, 3))
    phi = n * 4 / 3 * np.pi * a**3 / box.volume()
    # eq 2-53 is exact for additive rigid-sphere stresslets
    assert effective_viscosity(s.sum(axis=0), None, box.volume(), mu, gamma) == pytest.approx(1 + 2.5 * phi,
                                                                                              rel=1e-13)
    st = SuspensionStatistics(np.full(n, a), viscosity=mu, max_lag=4, domain=box)
    x = rng.uniform(0, 5.0, (n, 3))
    for k in range(3):
        st.add(0.1 * k, x, np.zeros((n, 3)), 1e-3 * rng.normal(size=(n, 3)), stresslet=s)
    assert st.results()["effective_viscosity"] == pytest.approx(1 + 2.5 * phi, rel=1e-13)


def test_einstein_from_this_projects_fcm_stresslets():
    # One rigid sphere per periodic cell of 12a (phi = 0.24%): the spectral FCM stresslet
    # through eq 2-56 gives 1 + 2.5 phi; measured 0.2% off (the cubic lattice's O(phi) and
    # the grid), so 1% checks the sign and scale conventions shared by mobility and stats.
    from fcmfem.mobility import ShearFlow, solve_mobility
    from fcmfem.spectral import SpectralBackend

    a, mu, gamma = 0.6, 1.7, 0.9
    L = 12 * a
    backend = SpectralBackend([L] * 3, mu, (48, 48, 48))
    res = solve_mobility(backend, np.array([[0.3 * L, 0.6 * L, 0.45 * L]]), a, None, None,
                         ShearFlow(gamma, L / 2), "stresslet", rtol=1e-8)
    phi = 4 / 3 * np.pi * a**3 / L**3
    mu_eff = effective_viscosity(res.stresslet.sum(axis=0), None, L**3, mu, gamma)
    check_close("spectral FCM stresslet -> Einstein viscosity (eq 2-56), phi = 0.24%", (mu_eff - 1) / (2.5 * phi),
                1.0, rtol=0.01, reference="Einstein 1906: 2.5 phi", tolerance_from="lattice O(phi) + grid: 0.2%")


def test_repulsion_on_compressional_axis_raises_the_viscosity():
    mu, gamma = 1.0, 1.0
    box = Box([10.0, 10.0, 10.0], shear_rate=gamma)
    a = 0.5
    s = 2.05 * a
    x = np.array([[5.0, 5.0, 5.0], [5.0 + s / np.sqrt(2), 5.0 - s / np.sqrt(2), 5.0]])
    barrier = RepulsionBarrier(0.3, 2.2)
    pairs = repulsion_forces(box, x, a, barrier, pairs=all_pairs(box, x)).pair_forces
    f = barrier.magnitude(np.array([s]), np.array([2 * a]))[0]
    # by hand: d = s(-1, 1, 0)/sqrt2, F || d, sym(d F)_xy = -s f / 2, particle stress +s f /(2V)
    mu_eff = effective_viscosity(np.zeros((3, 3)), pairs.dipole(), box.volume(), mu, gamma)
    assert mu_eff == pytest.approx(1 + s * f / (2 * box.volume() * mu * gamma), rel=1e-12)
    assert mu_eff > 1


# ------------------------------------------------------------------------- accumulator


def feed(st, box, x_traj, v_traj, w_traj, start, stop, dt):
    for k in range(start, stop):
        st.add(k * dt, box.wrap(x_traj[k])[0], x_traj[k] - x_traj[0], v_traj[k], w_traj[k],
               stresslet=np.zeros((x_traj.shape[1], 3, 3)), pair_dipole=np.zeros((3, 3)), domain=box)


def synthetic_run(seed=12, n=30, steps=120):
    rng = np.random.default_rng(seed)
    box = Box([6.0, 6.0, 6.0], shear_rate=0.0)
    dt, tau = 0.1, 0.3
    v = ou_process(rng, steps, n, dt, tau, 0.4)
    v[:, n // 2:] *= 2.0  # second species fluctuates twice as much
    x = rng.uniform(0, 6.0, (n, 3)) + np.cumsum(v * dt, axis=0)
    w = ou_process(rng, steps, n, dt, tau, 0.1)
    species = (np.arange(n) >= n // 2).astype(int)
    return box, x, v, w, species, dt


def make_stats(n, species):
    return SuspensionStatistics(np.full(n, 0.3), species=species, max_lag=40, r_edges=np.linspace(0, 2.9, 16),
                                pair_search=lambda d, x, c: all_pairs(d, x, c))


def test_accumulator_matches_batch_estimators():
    box, x, v, w, species, dt = synthetic_run()
    st = make_stats(len(species), species)
    feed(st, box, x, v, w, 0, len(x), dt)
    res = st.results()
    # every estimator sums the same terms as its batch version: agreement to rounding
    assert np.asarray(res["T"]) == pytest.approx(covariance(v), rel=1e-10, abs=1e-14)
    assert np.asarray(res["w"]) == pytest.approx(covariance(w), rel=1e-10, abs=1e-14)
    assert np.asarray(res["species"]["1"]["T"]) == pytest.approx(covariance(v[:, species == 1]), rel=1e-10)
    r = autocorrelation(v, 40)
    assert np.asarray(res["autocorrelation"]["R22"]) == pytest.approx(r[:, 1], rel=1e-9, abs=1e-12)
    msd = mean_square_displacement(x - x[0], 40)
    assert np.asarray(res["msd"]["y"]) == pytest.approx(msd[:, 1], rel=1e-10, abs=1e-14)
    gd = pair_distribution(box, np.array([box.wrap(p)[0] for p in x]), np.linspace(0, 2.9, 16))
    assert np.asarray(res["pair_distribution"]["g"]) == pytest.approx(gd.total, rel=1e-12)
    assert res["time_series"]["t"] == pytest.approx(np.arange(len(x)) * dt)
    assert res["time_series"]["granular_temperature"][5] == pytest.approx(granular_temperature(covariance(v[5])))
    assert res["effective_viscosity"] is None  # no shear, no viscosity
    for key in ("T", "granular_temperature", "w", "D22", "D33", "effective_viscosity", "time_series"):
        assert key in res
    json.dumps(res, allow_nan=False)  # results.json must be strict JSON


def test_accumulator_resumes_identically_from_a_checkpoint():
    box, x, v, w, species, dt = synthetic_run()
    whole = make_stats(len(species), species)
    feed(whole, box, x, v, w, 0, len(x), dt)
    first = make_stats(len(species), species)
    feed(first, box, x, v, w, 0, 70, dt)
    buf = io.BytesIO()
    np.savez(buf, **first.to_dict())  # through a real file format
    buf.seek(0)
    loaded = dict(np.load(buf))
    resumed = SuspensionStatistics.from_arrays(loaded, pair_search=lambda d, p, c: all_pairs(d, p, c))
    feed(resumed, box, x, v, w, 70, len(x), dt)
    assert resumed.results() == whole.results()


def test_accumulator_rejects_uneven_sampling():
    box, x, v, w, species, dt = synthetic_run(steps=4)
    st = make_stats(len(species), species)
    feed(st, box, x, v, w, 0, 3, dt)
    with pytest.raises(ValueError):
        st.add(10.0, box.wrap(x[3])[0], x[3] - x[0], v[3], w[3], domain=box)
