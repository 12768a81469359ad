"""Where explicit time stepping fails, and that runs say so (benchmarks/stability_study.py).

Truth used: finite differences of the barrier forces (eq 2-30) for its Jacobian; the exact
relaxation rate of an isolated pair; the roots of the Adams-Bashforth characteristic polynomial
for the stability intervals; the study's measured limit (docs/data/stability.json: AB4 turns
unstable between 1.0 and 1.25 times the estimate at phi = 0.1-0.4) for where runs warn.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import Box
from fcmfem.cli import main
from fcmfem.dynamics import AB_COEFFICIENTS
from fcmfem.interactions import repulsion_forces
from fcmfem.lubrication import fcm_pair_resistance
from fcmfem.stability import STABILITY_INTERVAL, barrier_jacobian, barrier_rate, stable_time_step
from validation import check_close


def test_barrier_jacobian_is_the_derivative_of_the_barrier_forces():
    box = Box([12.0, 12.0, 12.0])
    rng = np.random.default_rng(4)
    x = np.array([[5.0, 5.0, 5.0], [7.05, 5.2, 5.1], [5.3, 7.1, 4.9], [9.0, 9.0, 9.0]]) + 0.01 * rng.normal(size=(4, 3))
    radii = np.array([1.0, 1.0, 1.1, 0.9])
    force, rng_r = 2.5, 2.2

    def forces(y):
        return repulsion_forces(box, y.reshape(-1, 3), radii, force, rng_r).forces.ravel()

    jac = barrier_jacobian(box, x, radii, force, rng_r).toarray()
    h = 1e-6
    fd = np.column_stack([(forces(x.ravel() + h * e) - forces(x.ravel() - h * e)) / (2 * h) for e in np.eye(12)])
    # central differences of a smooth force: truncation O(h^2 F''') ~ 1e-10, rounding ~F/h 1e-16 ~ 1e-9
    np.testing.assert_allclose(jac, fd, atol=1e-7 * np.abs(fd).max())
    np.testing.assert_allclose(jac, jac.T, atol=1e-14)  # a central force is conservative


def test_pair_rate_is_the_relative_stiffness_over_the_relative_resistance():
    """Two spheres at gap eps a: the only fast mode is the gap's, |lambda| = 2 |F'(r)| / (6 pi mu a gamma_1)."""
    box = Box([20.0, 20.0, 20.0])
    a, mu, force, rng_r, eps = 1.0, 1.3, 4.0, 2.2, 0.05
    r = 2 * a + eps * a
    x = np.array([[8.0, 8.0, 8.0], [8.0 + r, 8.0, 8.0]])
    s, rr = 2 * a, 0.5 * rng_r * 2 * a
    w = (rr**2 - r**2) / (rr**2 - s**2)
    df = force * (w**2 - 4 * r**2 * w / (rr**2 - s**2)) / s  # d/dr of F_ref (r/s) w^2
    gamma_axial = float(fcm_pair_resistance(np.array(eps), "monopole")[0])
    exact = 2 * abs(df) / (6 * np.pi * mu * a)
    check_close("isolated pair: barrier relaxation rate (isolated-sphere mobility)",
                barrier_rate(box, x, a, force, rng_r, mu), exact, rtol=1e-12,
                reference="2 |F'(r)| / (6 pi mu a) from eq 2-30", tolerance_from="round-off")
    assert barrier_rate(box, x, a, force, rng_r, mu, "monopole") == pytest.approx(exact / gamma_axial, rel=1e-12)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_stability_intervals_are_where_the_characteristic_roots_leave_the_unit_circle(order):
    """AB_k on y' = lambda y: rho(z) - lambda dt sigma(z) has all roots in |z| <= 1 iff stable."""
    beta = AB_COEFFICIENTS[order]

    def largest_root(x):
        # z^k - z^(k-1) - x sum_j beta_j z^(k-1-j) = 0
        poly = np.zeros(order + 1)
        poly[0], poly[1] = 1.0, -1.0
        poly[1:] -= x * beta
        return np.abs(np.roots(poly)).max()

    edge = STABILITY_INTERVAL[order]
    assert largest_root(-0.99 * edge) <= 1.0 + 1e-12
    assert largest_root(-1.01 * edge) > 1.0
    assert stable_time_step(10.0, order) == pytest.approx(edge / 10.0)


SCENE = """
name = "stability"
[domain]
kind = "periodic"
size = [{side}, {side}, {side}]
shear_rate = 1.0
[particles]
radius = 1.0
[particles.random]
volume_fraction = 0.3
seed = 1
min_gap = 0.05
[model]
dipole = "torque"
repulsion = {{ force = 17.6, range = 2.2 }}
[solver]
backend = "spectral"
grid = [{grid}, {grid}, {grid}]
truncation = 5.0
[time]
dt = {dt}
steps = {steps}
[output]
every = 2
trajectory = false
"""


def run_scene(write_scene, tmp_path, dt: float, name: str) -> dict:
    side = (40 * 4 / 3 * math.pi / 0.3) ** (1 / 3)
    grid = int(2 * round(side / (1 / math.sqrt(math.pi) / 1.2) / 2))
    path = write_scene(SCENE.format(side=side, grid=grid, dt=dt, steps=int(round(1.5 / dt))), f"{name}.toml")
    assert main(["run", str(path), "--out", str(tmp_path / name), "-q"]) == 0
    return json.loads((tmp_path / name / "results.json").read_text())


def test_a_step_beyond_the_ab4_limit_is_reported_and_one_inside_is_not(write_scene, tmp_path):
    """40 spheres at phi = 0.3 with the thesis barrier (the study's scene, 1.5 strain units)."""
    small = run_scene(write_scene, tmp_path, 0.01, "small")
    limit = small["solver"]["stability_limit_dt"]
    assert not any("stability limit" in w for w in small["warnings"])
    assert small["solver"]["stability_limit_method"] == "many-body FCM mobility"
    inside = run_scene(write_scene, tmp_path, 0.5 * limit, "inside")
    beyond = run_scene(write_scene, tmp_path, 2.5 * limit, "beyond")
    assert not any("stability limit" in w for w in inside["warnings"])
    assert any("exceeds the linear stability limit" in w for w in beyond["warnings"])
    # and the warning is right: beyond it the closest pairs oscillate into each other.  The
    # study (phi = 0.1-0.4, two seeds each) finds every run stable up to 1.25x this limit and
    # overlaps deeper by > 0.05a from at most 2x on; inside, overlaps match the small step's
    # to within 0.02a
    def deepest(res):
        return min([0.0] + [float(w.split("deepest gap ")[1].split()[0]) for w in res["warnings"] if "deepest gap" in w])

    assert abs(deepest(inside) - deepest(small)) < 0.02
    assert deepest(beyond) < deepest(small) - 0.05


def test_pairs_driven_through_each_other_without_a_barrier_are_reported(write_scene, tmp_path):
    """Two spheres pushed together, no barrier, no lubrication: FCM lets them overlap; the run says so."""
    text = """
name = "contact"
[domain]
kind = "periodic"
size = [12.0, 12.0, 12.0]
[particles]
radius = 1.0
positions = [[4.5, 6.0, 6.0], [7.5, 6.0, 6.0]]
force = [[18.85, 0.0, 0.0], [-18.85, 0.0, 0.0]]
[model]
dipole = "torque"
[solver]
backend = "spectral"
grid = [32, 32, 32]
[time]
dt = 0.01
steps = 150
[output]
every = 10
trajectory = false
"""
    path = write_scene(text)
    assert main(["run", str(path), "--out", str(tmp_path / "c"), "-q"]) == 0
    res = json.loads((tmp_path / "c" / "results.json").read_text())
    assert any("overlapping spheres" in w for w in res["warnings"]), res["warnings"]


DPS_SCENE = """
name = "dps-low-st"
[domain]
kind = "periodic"
size = [30.0, 30.0, 30.0]
shear_rate = 1.0
[particles]
radius = 1.0
[particles.random]
volume_fraction = {phi}
seed = 3
initial_temperature = 0.1
[model]
kind = "dps"
stokes_number = {st}
restitution = 1.0
[time]
steps = {steps}
warmup = 2.0
[output]
every = 50
trajectory = false
"""


@pytest.mark.parametrize("st,warned", [(0.5, True), (5.0, False)])
def test_dps_runs_dominated_by_repeated_collisions_say_so(write_scene, tmp_path, st, warned):
    """phi = 0.05, 10 strain units: the study finds 99% repeats at St = 0.5 and 4% at St = 5;
    the first encounters stay near the Smoluchowski rate 8 phi gamma / pi either way."""
    path = write_scene(DPS_SCENE.format(phi=0.05, st=st, steps=int(round(10.0 / min(0.01, 0.05 * st)))))
    assert main(["run", str(path), "--out", str(tmp_path / "d"), "-q"]) == 0
    res = json.loads((tmp_path / "d" / "results.json").read_text())
    assert any("repeat the same pair" in w for w in res["warnings"]) == warned
    if warned:
        # quenched: binary encounters follow Smoluchowski (Poisson counts of ~100 encounters: 20%)
        check_close("DPS, phi = 0.05, St = 0.5: first-encounter frequency", res["statistics"]["first_collision_frequency"],
                    8 * 0.05 / math.pi, rtol=0.2, reference="Smoluchowski 8 phi gamma / pi (shear-induced encounters)",
                    tolerance_from="Poisson error of ~100 encounters in 10 strain units")


def test_dps_event_explosion_stops_with_a_clear_message(write_scene, tmp_path, capsys):
    """phi = 0.1, St = 0.1, e = 1: drag-damped rebounds collapse in finite time (the study: every
    phi at St = 0.1); the run stops in one line naming the cause, exit 1, no traceback."""
    path = write_scene(DPS_SCENE.format(phi=0.1, st=0.1, steps=1000))
    assert main(["run", str(path), "--out", str(tmp_path / "x"), "-q"]) == 1
    err = capsys.readouterr().err
    assert "inelastic collapse" in err and "raise St or e" in err and "Traceback" not in err


def test_spectral_resolution_warning_fires_where_the_errors_pass_the_percent_level():
    """One sphere with a force and a torque, L = 2 pi a (the accuracy study's scene): the grid
    warns below sigma'/dx = 1.  Here V and Omega are off by 7e-4 at 0.87 (12^3) against a
    converged solve, and by 3e-6 at 1.16 (16^3); with shear and stresslets the study measures
    5e-3 and 4.5e-2 at 0.87 (benchmarks/stability_study.py part 4)."""
    from fcmfem.forcing import dipole_tensor
    from fcmfem.spectral import SpectralBackend

    side = 2 * math.pi
    x = np.array([[side / 2 + 0.3, side / 2 + 0.1, side / 2 - 0.2]])
    f, t = np.array([[0.6, 0.8, 0.0]]), np.array([[0.0, 0.3, 1.0]])

    def solve(n):
        be = SpectralBackend([side] * 3, 1.0, (n,) * 3, time_fft=False)
        m = be.solve(x, np.ones(1), f, dipole_tensor(t, None, 1), want_strain=False)
        return m, be.warnings(x, np.ones(1))

    ref, _ = solve(48)
    for n, warned, worst in ((12, True, 3e-4), (16, False, 1e-4)):
        m, w = solve(n)
        err = max(np.abs(m.velocity - ref.velocity).max() / np.abs(ref.velocity).max(),
                  np.abs(m.angular_velocity - ref.angular_velocity).max() / np.abs(ref.angular_velocity).max())
        assert any("under-resolves the envelope sigma'" in s for s in w) == warned
        # warned: the error is past 3e-4; not warned: below 1e-4 (exponential convergence in sigma'/dx)
        assert (err > worst) if warned else (err < worst), (n, err)
