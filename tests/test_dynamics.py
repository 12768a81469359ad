"""Time stepping: AB4 order, Lees-Edwards crossings, checkpoint/resume (spectral backend)."""

import os
import signal
import subprocess
import sys
import time

import numpy as np

from fcmfem.cli import main
from fcmfem.dynamics import FCMModel, integrate
from fcmfem.trajectory import read_trajectory
from fcmfem.particles import PeriodicBox
from fcmfem.spectral import SpectralBackend
from validation import check_bound  # noqa: E402

L = 2 * np.pi * 1.5


def two_sphere_model(grid=24):
    """Two spheres sedimenting side by side in shear: one Stokes solve per evaluation.

    The envelopes are truncated at 7 sigma: a truncated Gaussian makes V(Y) jump by about the
    envelope's value at the cutoff (4e-6 at 5 sigma) as grid points enter its support, which
    would put a floor under the convergence study.  The grid resolves sigma with 1.4 points: on
    coarser grids V(Y) ripples with the grid period (amplitude ~ exp(-pi^2 sigma^2/dx^2)), a
    fast forcing the large steps do not resolve.
    """
    box = PeriodicBox(size=np.full(3, L), shear_rate=1.0)
    backend = SpectralBackend(box.size, 1.0, (grid,) * 3, truncation=7.0)
    force = np.array([[0.0, -6 * np.pi, 0.0], [0.0, -3 * np.pi, 0.0]])
    return FCMModel(backend=backend, domain=box, radii=np.ones(2), viscosity=1.0, force=force, dipole="torque")


def test_adams_bashforth_4_converges_at_fourth_order():
    """Relative trajectory of two interacting spheres: error against dt fits a slope of 4."""
    x0 = np.array([[L / 2 - 2.5, L / 2 + 0.4, L / 2], [L / 2 + 0.2, L / 2 - 0.3, L / 2]])
    t_end = 3.2

    def final(dt):
        model = two_sphere_model()
        st = integrate(model, x0, dt, int(round(t_end / dt)))
        return st.displacement[0] - st.displacement[1]

    ref = final(0.0125)
    dts = np.array([0.2, 0.1, 0.05])
    errors = np.array([np.linalg.norm(final(dt) - ref) for dt in dts])
    rate = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    # fourth order; 0.5 of slack for the pre-asymptotic largest step (16 steps, 3 of them RK4)
    check_bound("AB4 time stepping: convergence order (two interacting spheres)", rate, above=3.5,
                reference="Adams-Bashforth 4: order 4", tolerance_from="0.5 slack for the pre-asymptotic largest step")


def test_lees_edwards_crossing_keeps_multistep_history_continuous():
    """A sphere pushed across y = Ly: x(t) of its unwrapped path is the exact quadratic.

    With a constant y velocity v (one sphere: constant periodic mobility), dx/dt = shear*(y - Ly/2)
    is linear in t, so AB4 integrates it exactly; a history not shifted by shear*Ly at the crossing
    would be off by O(shear*Ly*dt).
    """
    box = PeriodicBox(size=np.full(3, L), shear_rate=1.0)
    backend = SpectralBackend(box.size, 1.0, (16,) * 3, truncation=5.0)
    force = np.array([[0.0, 6 * np.pi * 2.0, 0.0]])
    model = FCMModel(backend=backend, domain=box, radii=np.ones(1), viscosity=1.0, force=force, dipole="none")
    y0 = L - 1.5
    x0 = np.array([[L / 2, y0, L / 2]])
    dt, steps = 0.05, 40
    st = integrate(model, x0, dt, steps)
    vy = st.displacement[0, 1] / (dt * steps)
    t = dt * steps
    x_exact = (y0 - L / 2) * t + 0.5 * vy * t**2
    assert st.positions[0, 1] < y0  # it did cross and was wrapped
    # AB4 is exact on quadratics; what is left is the 16^3 grid's small breaking of translation
    # invariance (the mobility varies by ~1e-6 with the position relative to the grid).  The
    # failure this guards against, an unshifted history, is O(shear*Ly*dt) ~ 0.5.
    assert abs(st.displacement[0, 0] - x_exact) < 1e-5 * L
    # the wrapped position is the image shifted by the accumulated offset
    expected_x = (L / 2 + x_exact - box.offset) % L
    assert abs(st.positions[0, 0] - expected_x) < 1e-5 * L


SCENE = """
name = "resume"
[domain]
kind = "periodic"
size = [{L}, {L}, {L}]
shear_rate = 1.0
[particles]
radius = 1.0
[particles.random]
count = 4
seed = 2
min_gap = 0.3
[model]
dipole = "stresslet"
repulsion = {{ range = 2.2 }}
[solver]
backend = "spectral"
grid = [16, 16, 16]
truncation = 5.0
[time]
steps = {steps}
dt = 0.05
[output]
every = 2
"""


def _final(out):
    import json

    return json.loads((out / "results.json").read_text())


def test_resume_continues_the_same_trajectory(write_scene, tmp_path):
    full = tmp_path / "full"
    part = tmp_path / "part"
    assert main(["run", str(write_scene(SCENE.format(L=L, steps=12), "a.toml")), "--out", str(full)]) == 0
    short = write_scene(SCENE.format(L=L, steps=6), "b.toml")
    assert main(["run", str(short), "--out", str(part)]) == 0
    longer = write_scene(SCENE.format(L=L, steps=12), "c.toml")
    assert main(["run", str(longer), "--out", str(part), "--resume"]) == 0
    a, b = _final(full), _final(part)
    # same operations in the same order: identical to round-off
    np.testing.assert_allclose(b["positions"], a["positions"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b["statistics"]["T"], a["statistics"]["T"], rtol=1e-10, atol=1e-14)
    ta, tb = read_trajectory(full / "trajectory.xyz"), read_trajectory(part / "trajectory.xyz")
    assert ta["t"].size == tb["t"].size == 7  # frames at steps 0, 2, ..., 12, none doubled
    np.testing.assert_allclose(tb["positions"], ta["positions"], atol=1e-9)


def test_killed_run_resumes(write_scene, tmp_path):
    """SIGKILL a running process after its first checkpoints, resume, compare.

    The killed process is given 100 times the steps, so it cannot finish before the kill; the
    test checks that it died by the signal, short of the reference's 40 steps, and then resumes
    it with time.steps = 40 (a resume may change time.steps only)."""
    scene = write_scene(SCENE.format(L=L, steps=40), "k.toml")
    ref, out = tmp_path / "ref", tmp_path / "killed"
    assert main(["run", str(scene), "--out", str(ref)]) == 0
    proc = subprocess.Popen([sys.executable, "-m", "fcmfem", "run", str(scene), "--out", str(out),
                             "--set", "time.steps=4000"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if (out / "checkpoint.npz").exists():
            try:
                with np.load(out / "checkpoint.npz") as ck:
                    if int(ck["trj_step"]) >= 6:
                        break
            except (OSError, ValueError, KeyError):
                pass  # caught between the rename and the read: look again
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    with np.load(out / "checkpoint.npz") as ck:
        killed_at = int(ck["trj_step"])
    assert 6 <= killed_at < 40, killed_at
    assert main(["run", str(scene), "--out", str(out), "--resume"]) == 0
    np.testing.assert_allclose(_final(out)["positions"], _final(ref)["positions"], atol=1e-12)
