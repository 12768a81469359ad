"""``model.auto``: the chosen model meets the requested accuracy against an independent full run.

Truth used: a separate run of the full model at the reference resolution (spectral at the
thesis's sigma = 1.5 dx, truncation 6, rigidity tolerance 1e-6: errors ~1e-7, docs/spectral.md),
and one exact invariant: torque-free spheres translate the same with or without the torque
level (the rotation does not feed back on the translation without torques or strain).
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from fcmfem.auto import REFERENCE_POINTS_PER_SIGMA, relative_error, spectral_grid
from fcmfem.cli import main
from fcmfem.mobility import ShearFlow
from fcmfem.scene import load_scene, parse_scene
from validation import check_bound

SHEARED = """
name = "auto"
[domain]
kind = "periodic"
size = [{side}, {side}, {side}]
shear_rate = 1.0
[particles]
radius = 1.0
[particles.random]
count = 12
seed = 5
min_gap = 0.1
[model]
dipole = "stresslet"
{auto}
[solver]
backend = "spectral"
grid = [{grid}, {grid}, {grid}]
"""


def results(write_scene, tmp_path, text: str, name: str) -> dict:
    path = write_scene(text, f"{name}.toml")
    assert main(["run", str(path), "--out", str(tmp_path / name), "-q"]) == 0
    return json.loads((tmp_path / name / "results.json").read_text())


def test_auto_meets_its_accuracy_against_the_full_model_and_is_cheaper(write_scene, tmp_path):
    side = (12 * 4 / 3 * math.pi / 0.1) ** (1 / 3)
    scene = load_scene(write_scene(SHEARED.format(side=side, grid=32, auto=""), "probe.toml"))
    ref_grid = spectral_grid(scene, np.ones(1), REFERENCE_POINTS_PER_SIGMA)[0]
    full = results(write_scene, tmp_path, SHEARED.format(side=side, grid=ref_grid, auto="") +
                   "truncation = 6.0\nrigidity_rtol = 1e-6\n", "full")
    accuracy = 1e-2
    auto = results(write_scene, tmp_path, SHEARED.format(side=side, grid=32, auto=f"auto = true\naccuracy = {accuracy}"),
                   "auto")
    record = auto["model"]["auto"]
    x = np.asarray(full["positions"])
    np.testing.assert_array_equal(np.asarray(auto["positions"]), x)  # the same configuration
    bg = ShearFlow(1.0, side / 2).moments(x).velocity
    err = relative_error(np.asarray(auto["velocity"]) - bg, np.asarray(full["velocity"]) - bg)
    check_bound("model.auto, 12 spheres in shear: velocity error against the full model", err, below=accuracy,
                reference="full model at the reference resolution, separate run",
                tolerance_from="the requested model.accuracy (auto aims at half of it)")
    # it took something cheaper than the reference, and says what and why
    assert record["candidates"][0]["label"].startswith("reference")
    assert np.prod(record["solver"]["grid"]) < ref_grid**3
    assert "cheapest candidate" in record["reason"]


def test_torque_free_spheres_drop_the_torque_level_exactly(write_scene, tmp_path):
    text = """
name = "settle"
[domain]
kind = "periodic"
size = [14.0, 14.0, 14.0]
[particles]
radius = 1.0
force = [[0.0, 0.0, -1.0]]
[particles.random]
count = 6
seed = 3
min_gap = 0.2
[model]
dipole = "torque"
auto = true
accuracy = 1e-3
[solver]
backend = "spectral"
grid = [24, 24, 24]
"""
    rec = results(write_scene, tmp_path, text, "settle")["model"]["auto"]
    none = next(c for c in rec["candidates"] if c["label"].startswith("none"))
    assert none["error"] < 1e-12  # without torques or strain the rotations never reach the translations
    assert rec["model"]["dipole"] == "none"


@pytest.mark.parametrize("extra,message", [
    ('kind = "fcm"\naccuracy = 0.01', "model.accuracy is the target of model.auto"),
    ('auto = true\naccuracy = 0.9', "model.accuracy = 0.9"),
])
def test_bad_auto_settings_are_refused_before_any_work(write_scene, capsys, extra, message):
    path = write_scene(SHEARED.format(side=12.0, grid=24, auto=extra))
    assert main(["check", str(path)]) == 2
    assert message in capsys.readouterr().err


def test_auto_is_refused_for_the_dps(write_scene, capsys):
    text = """
name = "d"
[domain]
kind = "periodic"
size = [10.0, 10.0, 10.0]
shear_rate = 1.0
[particles]
radius = 1.0
[particles.random]
count = 4
seed = 1
[model]
kind = "dps"
stokes_number = 5.0
auto = true
"""
    assert main(["check", str(write_scene(text))]) == 2
    assert "model.auto chooses among FCM models" in capsys.readouterr().err


COUETTE = """
name = "auto-fem"
[domain]
kind = "couette"
size = [8.0, 8.0, 8.0]
shear_rate = 1.0
[particles]
radius = 1.0
positions = [[3.0, 3.5, 4.0], [5.2, 4.6, 4.1]]
[model]
dipole = "stresslet"
{auto}
[solver]
backend = "fem"
cells = [8, 8, 8]
linear = "fieldsplit"
"""


def test_auto_on_the_finite_elements_meets_its_accuracy(write_scene, tmp_path):
    """A wall-bounded scene: auto's candidates are the FE's own (coarser cells, a looser Krylov
    tolerance); what it picks must match the full model (the scene's mesh at its 1e-8
    tolerance) within the requested accuracy."""
    accuracy = 1e-2
    full = results(write_scene, tmp_path, COUETTE.format(auto=""), "full")
    auto = results(write_scene, tmp_path, COUETTE.format(auto=f"auto = true\naccuracy = {accuracy}"), "auto")
    rec = auto["model"]["auto"]
    labels = [c["label"] for c in rec["candidates"]]
    assert any("[4, 4, 4] cells" in x for x in labels) and any("rtol 1e-04" in x for x in labels)
    x = np.asarray(full["positions"])
    bg = ShearFlow(1.0, 4.0).moments(x).velocity
    err = relative_error(np.asarray(auto["velocity"]) - bg, np.asarray(full["velocity"]) - bg)
    check_bound("model.auto on the finite elements, 2 spheres in a Couette cell: velocity error against the full "
                "model", err, below=accuracy, reference="the full model on the scene's mesh at rtol 1e-8",
                tolerance_from="the requested model.accuracy (auto aims at half of it)")


def test_fem_candidates_follow_the_shape_and_the_solver():
    """Boxes coarsen their cells, pipes and annuli their cell sizes, a user's mesh never; the
    fieldsplit tolerance is loosened on every mesh (with a tighter retry), LU's never."""
    from fcmfem.auto import fem_trials
    from fcmfem.particles import Particles

    def scene_of(text):
        return parse_scene(tomllib.loads(text))

    state = Particles(positions=np.array([[3.0, 3.5, 4.0]]), radii=np.array([1.0]))
    box = scene_of(COUETTE.format(auto="auto = true\naccuracy = 0.01"))
    labels = [t.label for _, t in sorted(fem_trials(box, state, "stresslet", {"rigidity_rtol": 1e-3}),
                                         key=lambda x: x[0])]
    assert labels[0].startswith("fem [4, 4, 4] cells, rtol 1e-04") and labels[-1].startswith("fem the scene's mesh")
    trials = fem_trials(box, state, "stresslet", {"rigidity_rtol": 1e-3})
    tight = trials[0][1].tighter
    assert tight.solver["rtol"] == pytest.approx(1e-5) and tight.solver["rigidity_rtol"] == pytest.approx(1e-4)
    lu = scene_of(COUETTE.format(auto="auto = true\naccuracy = 0.01").replace('"fieldsplit"', '"lu"'))
    assert all("rtol" not in t.solver and t.tighter is None for _, t in fem_trials(lu, state, "stresslet", {}))
    pipe = scene_of("""
name = "p"
[domain]
kind = "pipe"
radius = 4.0
length = 12.0
[particles]
radius = 1.0
positions = [[6.0, 0.0, 0.0]]
[model]
auto = true
accuracy = 0.01
""")
    sizes = sorted(t.solver["mesh_size"] for _, t in fem_trials(pipe, state, "torque", {}) if "mesh_size" in t.solver)
    from fcmfem.scene_domains import mesh_sizes
    h, _ = mesh_sizes("pipe", pipe.vessel, pipe.solver, [1.0])
    assert sizes == pytest.approx([1.5 * h, 2.0 * h])
