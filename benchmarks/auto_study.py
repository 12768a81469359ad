"""``model.auto`` on the demos' scenes: does it match the full model within the accuracy, and what does it save?

For every FCM demo that runs a scene (periodic-shear, sedimentation, couette, pipe-sedimentation's
cloud, taylor-couette), two runs through the scene route:

1. accuracy: the scene's first configuration solved statically (time.steps = 0) with the full
   model (as the demo names it, at the reference resolution auto itself uses: spectral at
   sigma/dx = 1.5 for periodic boxes, the scene's mesh otherwise) and with ``model.auto = true``
   at the requested accuracy; the largest particle velocity difference over the RMS velocity
   without the imposed flow must be within the accuracy.
   Auto decides from its pilot's timings, so the timed run below may choose otherwise: its
   choice is then solved too, fixed, on the same configuration, and the row's error is the
   larger of the two;
2. cost: the demo's own dynamic run (at most ``STEPS`` of its steps; ``--smoke`` sizes with
   ``--quick``) with and without auto: whole ``run_scene`` wall time each (auto's includes its
   pilot, which longer runs amortise) and the stepping time per step.

Writes docs/data/auto.json.  Run (about 10 minutes on 2 cores; --quick: the smoke scenes):

    .venv/bin/python benchmarks/auto_study.py [--quick] [--accuracy 0.01]
"""

from __future__ import annotations

import argparse
import copy
import json
import logging
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fcmfem.auto import REFERENCE_POINTS_PER_SIGMA, relative_error, spectral_grid  # noqa: E402
from fcmfem.demos import couette, periodic_shear, pipe_sedimentation, sedimentation, taylor_couette  # noqa: E402
from fcmfem.mobility import background_flow  # noqa: E402
from fcmfem.run import run_scene  # noqa: E402
from fcmfem.scene import parse_scene  # noqa: E402


#: Dynamic steps of the cost comparison (the demos' own counts, at most this).
STEPS = 10


def demo_tables(quick: bool) -> dict[str, dict]:
    return {
        "periodic-shear": periodic_shear.scene_table(quick),
        "sedimentation": {**sedimentation.scene_table(0.1, 32 if quick else 128, 1),
                          "time": {"steps": 10 if quick else 40, "dt": 0.05}, "output": {"every": 5}},
        "couette": couette.scene_table(quick),
        "pipe-sedimentation": pipe_sedimentation.cloud_table(quick),
        "taylor-couette": taylor_couette.scene_table(quick),
    }


def with_auto(table: dict, accuracy: float) -> dict:
    t = copy.deepcopy(table)
    t.setdefault("model", {}).update({"auto": True, "accuracy": accuracy})
    return t


def reference_table(table: dict) -> dict:
    """The full model at auto's reference resolution (spectral sigma/dx = 1.5 in periodic boxes)."""
    t = copy.deepcopy(table)
    scene = parse_scene(t)
    if scene.domain_kind == "periodic":
        state = scene.particle_state()
        t.setdefault("solver", {}).update({"backend": "spectral", "grid": spectral_grid(scene, state.radii,
                                                                                        REFERENCE_POINTS_PER_SIGMA),
                                           "truncation": 6.0, "rigidity_rtol": 1e-6})
    return t


def with_choice(table: dict, record: dict) -> dict:
    """The scene with the model and solver an auto run chose (its results.json ``model.auto``), fixed."""
    t = copy.deepcopy(table)
    t.setdefault("model", {})["dipole"] = record["model"]["dipole"]
    t.setdefault("solver", {}).update({k: v for k, v in record["solver"].items() if v is not None})
    return t


def static(table: dict) -> dict:
    t = copy.deepcopy(table)
    t["time"] = {**t.get("time", {}), "steps": 0}
    t.setdefault("output", {})["trajectory"] = False
    return t


def run(table: dict, out: Path) -> tuple[dict, float, object]:
    scene = parse_scene(copy.deepcopy(table))
    t0 = time.perf_counter()
    res = run_scene(scene, out)
    return res, time.perf_counter() - t0, scene


def disturbance(res: dict, scene) -> np.ndarray:
    """Particle velocities without the imposed flow (N,3), for a box's shear (bounded: as they are)."""
    v = np.asarray(res["velocity"])
    if scene.domain_kind in ("periodic", "couette") and scene.shear_rate:
        x = np.asarray(res["positions"])
        v = v - background_flow(scene.domain()).moments(x).velocity
    return v


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--accuracy", type=float, default=1e-2)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, table in demo_tables(args.quick).items():
            full_s, _, sc = run(static(reference_table(table)), Path(tmp) / name / "full-static")
            auto_s, _, _ = run(static(with_auto(table, args.accuracy)), Path(tmp) / name / "auto-static")
            err = relative_error(disturbance(auto_s, sc), disturbance(full_s, sc))
            dyn = copy.deepcopy(table)
            dyn["time"] = {**dyn.get("time", {}), "steps": min(int(dyn.get("time", {}).get("steps", 0)), STEPS)}
            full_d, t_full, _ = run(dyn, Path(tmp) / name / "full")
            auto_d, t_auto, _ = run(with_auto(dyn, args.accuracy), Path(tmp) / name / "auto")
            rec = auto_d["model"]["auto"]
            # auto decides per run from its pilot's timings, so the timed run may choose otherwise
            # than the static one: its choice is checked too, fixed, on the same configuration
            timed_err = err
            if rec["chosen"] != auto_s["model"]["auto"]["chosen"]:
                fixed, _, _ = run(static(with_choice(table, rec)), Path(tmp) / name / "choice-static")
                timed_err = relative_error(disturbance(fixed, sc), disturbance(full_s, sc))
            rows.append({"demo": name, "accuracy": args.accuracy, "error": max(err, timed_err),
                         "passed": max(err, timed_err) <= args.accuracy, "static_error": err,
                         "timed_choice_error": timed_err, "accuracy_chosen": auto_s["model"]["auto"]["chosen"],
                         "chosen": rec["chosen"], "pilot_s": rec["pilot_s"], "full_s": t_full, "auto_s": t_auto,
                         "speedup": t_full / t_auto, "steps": full_d["timing"].get("steps"),
                         "full_step_s": full_d["timing"]["solve_s"] / max(1, full_d["timing"]["steps"]),
                         "auto_step_s": auto_d["timing"]["solve_s"] / max(1, auto_d["timing"]["steps"])})
            r = rows[-1]
            print(f"{name:20s} error {err:.2e} ({'ok' if err <= args.accuracy else 'FAIL'}), full {t_full:.1f} s, "
                  f"auto {t_auto:.1f} s (pilot {rec['pilot_s']:.1f} s), per step {r['full_step_s']:.3g} -> "
                  f"{r['auto_step_s']:.3g} s: {rec['chosen']}"
                  + ("" if r["accuracy_chosen"] == rec["chosen"] else
                     f" (static run: {r['accuracy_chosen']}, error {err:.2e}; the timed run's choice {timed_err:.2e})"),
                  flush=True)
    data = {"command": "benchmarks/auto_study.py" + (" --quick" if args.quick else ""),
            "machine": f"{platform.node()} ({platform.machine()})", "date": time.strftime("%Y-%m-%d"), "rows": rows}
    if not args.quick:
        (ROOT / "docs" / "data" / "auto.json").write_text(json.dumps(data, indent=1))
    return 0 if all(r["passed"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
