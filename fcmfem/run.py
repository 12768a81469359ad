"""Running a scene: build the model a scene asks for, run it, write results.json.

``run_scene`` is what ``fcmfem run`` calls; user scripts can call it too.  What runs is
decided from the scene alone, and nothing more is modelled than the scene needs: no Stokes
solve without forcing, no rigidity iteration without strain, no lubrication without close
pairs.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from .mobility import ShearFlow, solve_mobility
from .output import write_json_atomic
from .scene import Scene

log = logging.getLogger(__name__)


def mpi_rank() -> int:
    try:
        from mpi4py import MPI

        return MPI.COMM_WORLD.rank
    except ImportError:  # pragma: no cover - mpi4py comes with DOLFINx
        return 0


def make_backend(scene: Scene):
    """The Stokes backend of a FCM scene (``stokes.FEMBackend`` or ``spectral.SpectralBackend``)."""
    sol = scene.solver
    if sol["backend"] == "spectral":
        from .spectral import SpectralBackend

        return SpectralBackend(scene.size, scene.viscosity, tuple(sol["grid"]), truncation=sol["truncation"])
    from .stokes import FEMBackend

    return FEMBackend(
        kind=scene.domain_kind,
        size=scene.size,
        viscosity=scene.viscosity,
        cells=tuple(sol["cells"]),
        mesh=sol.get("mesh"),
        degree=sol["degree"],
        linear=sol["linear"],
        rtol=sol["rtol"],
        petsc_options=sol.get("petsc_options"),
        truncation=sol["truncation"],
    )


def model_description(scene: Scene, state=None) -> dict:
    """The ``model`` entry of results.json: what was active."""
    mod = scene.model
    if mod["kind"] == "dps":
        return {"kind": "dps", "restitution": mod["restitution"], "stokes_number": mod.get("stokes_number"),
                "relaxation_time": mod.get("relaxation_time")}
    return {
        "kind": "fcm",
        "monopole": True,
        "dipole": mod["dipole"],
        "repulsion": mod.get("repulsion") is not None,
        "lubrication": mod.get("lubrication") is not None,
        "background": "lees-edwards shear" if scene.domain_kind == "periodic" else "couette walls",
        "shear_rate": scene.shear_rate,
    }


def run_scene(scene: Scene, out: Path, resume: bool = False) -> dict:
    """Run a validated scene and write ``out/results.json``; returns the results dict."""
    out = Path(out)
    t0 = time.perf_counter()
    state = scene.particle_state()
    if scene.kind == "dps":
        from .dps_run import run_dps_scene

        results = run_dps_scene(scene, state, out, resume=resume)
    elif scene.time["steps"] == 0 and scene.time["mode"] == "dynamic":
        results = run_fcm_static(scene, state, out)
    else:
        from .dynamics import run_fcm_dynamics

        results = run_fcm_dynamics(scene, state, out, resume=resume)
    results.setdefault("timing", {})["wall_s"] = time.perf_counter() - t0
    if mpi_rank() == 0:
        write_json_atomic(out / "results.json", results)
    return results


def run_table(table: dict, out: Path, overrides: list[str] = ()) -> tuple[Scene, dict]:
    """Run a scene given as a nested dict (a demo's), after ``--set`` overrides; returns both."""
    from .scene import apply_override, parse_scene

    for item in overrides:
        apply_override(table, item)
    scene = parse_scene(table)
    return scene, run_scene(scene, Path(out))


def run_fcm_static(scene: Scene, state, out: Path | None = None) -> dict:
    """One mobility solve of the given configuration (``time.steps = 0``)."""
    t0 = time.perf_counter()
    backend = make_backend(scene) if _needs_solve(scene, state) else None
    setup_s = time.perf_counter() - t0
    warnings: list[str] = []
    t1 = time.perf_counter()
    if backend is None:
        result = solve_mobility(_NoFlow(), state.positions, state.radii, None, None,
                                ShearFlow(scene.shear_rate, scene.size[1] / 2), scene.model["dipole"])
    else:
        from .dynamics import build_model

        # the same model as a time step: external forces, repulsion, lubrication, rigidity
        warnings += backend.warnings(state.positions, state.radii)
        result = build_model(scene, state, backend).evaluate(state.positions).mobility
    solve_s = time.perf_counter() - t1
    solver = backend.report() if backend is not None else {"backend": "none", "reason": "nothing forces the fluid"}
    solver.update({"stokes_solves": result.solves, "rigidity_iterations": result.iterations,
                   "rigidity_residual": result.residual})
    if backend is not None and scene.output["fields"] and out is not None:
        solver["fields"] = str(write_fields(backend, Path(out)))
    return {
        "velocity": result.velocity,
        "angular_velocity": result.angular_velocity,
        "stresslet": result.stresslet,
        "positions": state.positions,
        "radii": state.radii,
        "model": model_description(scene, state),
        "statistics": {},
        "timing": {"setup_s": setup_s, "solve_s": solve_s, "steps": 0,
                   "particle_steps_per_s": None},
        "solver": solver,
        "warnings": warnings,
    }


def write_fields(backend, out: Path) -> Path:
    """Disturbance velocity (and FE pressure) of the last solve: XDMF for FE, NPZ grid for spectral."""
    out.mkdir(parents=True, exist_ok=True)
    if hasattr(backend, "write_fields"):
        path = out / "fields.xdmf"
        backend.write_fields(path)
        return path
    path = out / "fields.npz"
    if mpi_rank() == 0:
        np.savez(path, points=backend.grid_points(), velocity=backend.velocity_field())
    return path


def _needs_solve(scene: Scene, state) -> bool:
    """A Stokes solve is needed when something forces the fluid: forces, torques, or strain."""
    if state.n == 0:
        return False
    forced = scene.force is not None and np.any(scene.force != 0)
    torqued = scene.torque is not None and np.any(scene.torque != 0) and scene.model["dipole"] != "none"
    strained = scene.shear_rate != 0 and scene.model["dipole"] == "stresslet"
    repelled = scene.model.get("repulsion") is not None and state.n > 1
    lubricated = scene.model.get("lubrication") is not None and state.n > 1 and scene.shear_rate != 0
    return bool(forced or torqued or strained or repelled or lubricated)


class _NoFlow:
    """Stand-in backend for scenes where nothing forces the fluid: never solves."""

    def solve(self, *args, **kwargs):  # pragma: no cover - solve_mobility never calls it then
        raise RuntimeError("no Stokes solve is needed for this scene")
