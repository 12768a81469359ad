"""Running a scene: dispatch to the FCM or DPS runner, then write results.json.

``run_scene`` is what ``fcmfem run`` calls; user scripts can call it too, and ``run_table``
runs a scene given as a nested dict (a demo's).  The runners are ``fcm_run.py`` (static
solve, static samples, dynamics) and ``dps_run.py``.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from .auto import choose as choose_model
from .dps_run import run_dps_scene
from .fcm_run import run_fcm_dynamics, run_fcm_static
from .output import mpi_rank, write_json_atomic
from .scene import Scene, apply_override, parse_scene

log = logging.getLogger(__name__)


def run_scene(scene: Scene, out: Path, resume: bool = False, state=None) -> dict:
    """Run a validated scene and write ``out/results.json``; returns the results dict.

    state: the placed particles (``scene.particle_state()``), when the caller has placed them.
    """
    out = Path(out)
    t0 = time.perf_counter()
    state = scene.particle_state() if state is None else state
    auto_record, backend = None, None
    if scene.kind != "dps" and scene.model.get("auto"):
        scene, auto_record, backend = choose_model(scene, state)
    if scene.kind == "dps":
        results = run_dps_scene(scene, state, out, resume=resume)
    elif scene.time["steps"] == 0 and scene.time["mode"] == "dynamic":
        results = run_fcm_static(scene, state, out, backend=backend)
    else:
        results = run_fcm_dynamics(scene, state, out, resume=resume, backend=backend)
    if auto_record is not None:
        results.setdefault("model", {})["auto"] = auto_record
    results.setdefault("timing", {})["wall_s"] = time.perf_counter() - t0
    if mpi_rank() == 0:
        write_json_atomic(out / "results.json", results)
    return results


def run_table(table: dict, out: Path, overrides: list[str] = ()) -> tuple[Scene, dict]:
    """Run a scene given as a nested dict (a demo's), after ``--set`` overrides; returns both."""
    for item in overrides:
        apply_override(table, item)
    scene = parse_scene(table)
    return scene, run_scene(scene, Path(out))


def run_demo(table: dict, out: Path, overrides: list[str], figures, check_physics) -> dict:
    """A scene demo: ``run_table``, then ``figures(scene, results, out)`` and the demo's own
    ``check_physics(scene, results)`` assertion; returns the results."""
    out = Path(out)
    scene, results = run_table(table, out, overrides)
    figures(scene, results, out)
    check_physics(scene, results)
    return results
