"""``model.auto``: the cheapest FCM model and resolution that meet a requested accuracy, by measuring.

A scene with ``model.auto = true`` and ``model.accuracy = eps`` (the relative error of the
particle velocities it accepts, default 1e-2) gets a pilot at its initial configuration, before
its run:

1. the reference: the terms the scene names (its dipole level, barrier, lubrication) at the
   reference resolution.  Periodic boxes: the spectral solver at sigma/dx = 1.5 (the thesis's
   resolution), truncation 6, rigidity tolerance 1e-6; its error is ~1e-7 (docs/spectral.md),
   below any FE mesh's, so it is the reference whichever backend the scene named, and the
   finite elements are not candidates there (docs/accuracy.md: at equal accuracy every FE
   solve costs more than the spectral one).  Walls and bounded shapes: the finite elements on
   the scene's own mesh (only coarser meshes are candidates);
2. the dipole levels below the scene's ("none" < "torque" < "stresslet"), at the reference
   resolution, from the cheapest up: the first whose error passes is kept;
3. with it, coarser resolutions from the cheapest up (spectral: sigma/dx = 0.8, 1.0, 1.2 and
   truncations 4, 5, 6; structured FE boxes: 1/2 and 3/4 of the scene's cells; pipes and
   annuli: 1.5 and 2 times the scene's cell sizes; every FE mesh, the scene's own included,
   with the Krylov tolerance of the fieldsplit solver loosened to eps/100; where that fails by
   less than a factor 10, again with both it and the rigidity tolerance ten times tighter), with the rigidity
   tolerance eps/10 (the residual strain r moves a velocity by about r of itself).  A user's
   own gmsh mesh is never coarsened.

A candidate's error is the largest particle velocity error against the reference, over the RMS
reference velocity without the imposed flow (the part the FCM computes), and it passes at
``SAFETY * eps`` (the pilot's configuration stands for the run's).  Its cost is the wall time of
one evaluation, the run's unit of work.  What auto never drops: the barrier and lubrication
(their effect shows over a trajectory, at contacts, not in one configuration), and the finite
elements where walls need them.  The pilot is recorded in results.json under ``model.auto``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from .backends import make_backend
from .fcm_run import build_model
from .forcing import monopole_sigma
from .particles import Particles
from .scene import Scene
from .scene_domains import mesh_sizes

log = logging.getLogger(__name__)

#: Share of the requested accuracy a candidate may use at the pilot's configuration.
SAFETY = 0.5
#: Dipole levels in order of cost.
DIPOLE_LEVELS = ("none", "torque", "stresslet")
#: Spectral candidates: points per monopole width sigma/dx, and truncations (in sigma).
SPECTRAL_POINTS_PER_SIGMA = (0.8, 1.0, 1.2)
SPECTRAL_TRUNCATIONS = (4.0, 5.0, 6.0)
#: The reference: the thesis's resolution and the default truncation and rigidity tolerance.
REFERENCE_POINTS_PER_SIGMA = 1.5
REFERENCE_TRUNCATION = 6.0
REFERENCE_RIGIDITY_RTOL = 1e-6
#: Structured FE candidates: fractions of the scene's cells per axis.
FEM_CELL_FRACTIONS = (0.5, 0.75)
#: Pipe and annulus candidates: the scene's cell sizes (bulk and wall) times these.
FEM_MESH_SIZE_FACTORS = (2.0, 1.5)
#: Krylov tolerance of the FE candidates' fieldsplit solves, as a fraction of model.accuracy
#: (the scene's own tolerance, 1e-8 by default, is far below any accuracy a run asks for; the
#: pilot measures what a looser one costs in the particles' velocities).
FEM_RTOL_SHARE = 1e-2
#: A candidate failing by less than this factor gets its tighter-tolerance variant (x 1/10).
RESCUE_FACTOR = 10.0


@dataclasses.dataclass
class Trial:
    """One evaluated candidate: what it changes, its error against the reference, its cost."""

    label: str
    model: dict
    solver: dict
    error: float | None = None
    seconds: float | None = None
    #: the same candidate with a tighter solver tolerance, tried when this one fails by less
    #: than a factor RESCUE_FACTOR (its error is then mostly the tolerance's, which is linear in it)
    tighter: "Trial | None" = None

    def record(self) -> dict:
        return {"label": self.label, "model": self.model, "solver": self.solver, "error": self.error,
                "seconds_per_evaluation": self.seconds}


def variant(scene: Scene, model: dict, solver: dict) -> Scene:
    """The scene with some model and solver keys replaced."""
    return dataclasses.replace(scene, model={**scene.model, **model}, solver={**scene.solver, **solver})


def spectral_grid(scene: Scene, radii: np.ndarray, points_per_sigma: float) -> list[int]:
    """Even grid sizes giving ``points_per_sigma`` points per monopole width of the smallest sphere."""
    dx = float(monopole_sigma(float(np.min(radii)))) / points_per_sigma
    return [int(2 * math.ceil(float(side) / dx / 2.0)) for side in scene.size]


#: Solver keys that change the Stokes backend (the others, dipole level and rigidity tolerance,
#: reuse it): the pilot builds one backend per distinct set.
BACKEND_KEYS = ("backend", "grid", "truncation", "cells", "degree", "mesh", "mesh_size", "wall_mesh_size", "linear",
                "rtol", "petsc_options")


class Backends:
    """The pilot's Stokes backends, one per distinct set of ``BACKEND_KEYS``, built on first use."""

    def __init__(self) -> None:
        self.built: dict[str, object] = {}

    def get(self, scene: Scene):
        key = repr([scene.solver.get(k) for k in BACKEND_KEYS])
        if key not in self.built:
            self.built[key] = make_backend(scene)
        return self.built[key]

    def keep(self, scene: Scene):
        """The backend of ``scene`` for its run; every other one is closed."""
        kept = self.get(scene)
        for backend in self.built.values():
            if backend is not kept and hasattr(backend, "close"):
                backend.close()
        return kept


def pilot_velocities(scene: Scene, state: Particles, backends: Backends) -> tuple[np.ndarray, float]:
    """Particle velocities without the imposed flow (N,3) at the initial configuration, and the
    wall time of one evaluation (the second one: stencils, factorisations and caches built)."""
    model = build_model(scene, state, backends.get(scene))
    model.evaluate(state.positions)
    t0 = time.perf_counter()
    ev = model.evaluate(state.positions)
    seconds = time.perf_counter() - t0
    return ev.mobility.disturbance_velocity, seconds


def relative_error(v: np.ndarray, ref: np.ndarray) -> float:
    """max_i |v_i - ref_i| / RMS |ref| (0 when the reference is still)."""
    scale = float(np.sqrt(np.mean(np.sum(ref**2, axis=1)))) if ref.size else 0.0
    if scale == 0.0:
        return 0.0
    return float(np.max(np.linalg.norm(v - ref, axis=1)) / scale)


def timed(scene: Scene, state: Particles, trial: Trial, ref: np.ndarray | None, backends: Backends) -> np.ndarray:
    """Evaluate a trial's scene; fill its error (against ref) and cost; return its velocities."""
    v, trial.seconds = pilot_velocities(variant(scene, trial.model, trial.solver), state, backends)
    trial.error = 0.0 if ref is None else relative_error(v, ref)
    log.info("auto: %s: error %.2e, %.3g s per evaluation", trial.label, trial.error, trial.seconds)
    return v


def first_passing(scene: Scene, state: Particles, trials: list[Trial], ref: np.ndarray, target: float,
                  tried: list[Trial], backends: Backends, budget: float = math.inf) -> Trial | None:
    """Evaluate trials in order (cheapest first) until one's error is within target and its
    measured evaluation is cheaper than ``budget`` seconds (the reference's).

    A trial that fails by less than RESCUE_FACTOR is followed by its ``tighter`` variant.
    """
    for first in trials:
        trial = first
        while trial is not None:
            timed(scene, state, trial, ref, backends)
            tried.append(trial)
            if trial.error <= target:
                if trial.seconds < budget:
                    return trial
                log.info("auto: %s meets the accuracy but costs %.3g s >= the reference's %.3g s", trial.label,
                         trial.seconds, budget)
                break
            trial = trial.tighter if trial.error <= RESCUE_FACTOR * target else None
    return None


def resolution_trials(scene: Scene, state: Particles, dipole: str, rtol: float) -> list[Trial]:
    """Coarser resolutions than the reference, in order of estimated cost (cheapest first)."""
    base = {"dipole": dipole}
    rigid = {"rigidity_rtol": rtol} if dipole == "stresslet" else {}
    trials = []
    if scene.solver["backend"] == "spectral":
        for r in SPECTRAL_POINTS_PER_SIGMA:
            for t in SPECTRAL_TRUNCATIONS:
                grid = spectral_grid(scene, state.radii, r)
                # cost: the FFTs plus the stencils (points ~ (truncation r)^3 per particle)
                cost = float(np.prod(grid)) * np.log(np.prod(grid)) + 12.0 * state.n * (t * r) ** 3
                trials.append((cost, Trial(f"spectral {grid[0]}^3 (sigma/dx {r}), truncation {t:g}, {dipole}",
                                           base, {"grid": grid, "truncation": t, **rigid})))
    else:
        trials = fem_trials(scene, state, dipole, rigid)
    trials.sort(key=lambda x: x[0])
    return [t for _, t in trials]


def fem_trials(scene: Scene, state: Particles, dipole: str, rigid: dict) -> list[tuple[float, Trial]]:
    """(relative cost, trial) of the FE candidates: coarser meshes of the scene's shape and, for the
    fieldsplit solver, its Krylov tolerance loosened to FEM_RTOL_SHARE * model.accuracy.

    The cost is the mesh's cell count relative to the scene's (cells of size h number ~ h^-3).
    A loosened trial that fails narrowly is retried with ten times tighter Krylov and rigidity
    tolerances.
    """
    base = {"dipole": dipole}
    sol = scene.solver
    linear = {}
    loose = FEM_RTOL_SHARE * float(scene.model["accuracy"])
    if sol.get("linear", "fieldsplit") != "lu" and loose > float(sol.get("rtol", 0.0)):
        linear = {"rtol": loose}
    meshes: list[tuple[float, str, dict]] = []
    if scene.vessel is None and not sol.get("mesh"):
        for frac in FEM_CELL_FRACTIONS:
            cells = [max(2, int(round(c * frac))) for c in sol["cells"]]
            meshes.append((float(np.prod(cells)) / float(np.prod(sol["cells"])), f"{cells} cells", {"cells": cells}))
    elif scene.domain_kind in ("pipe", "annulus"):
        h, h_wall = mesh_sizes(scene.domain_kind, scene.vessel, sol, state.radii)
        for factor in FEM_MESH_SIZE_FACTORS:
            meshes.append((factor ** -3, f"mesh size {factor:g} x ({factor * h:.3g}, wall {factor * h_wall:.3g})",
                           {"mesh_size": factor * h, "wall_mesh_size": factor * h_wall}))
    if linear:
        meshes.append((1.0, "the scene's mesh", {}))
    out = []
    for cost, label, solver in meshes:
        if not linear:
            out.append((cost, Trial(f"fem {label}, {dipole}", base, {**solver, **rigid})))
            continue
        # both tolerances are relative to the imposed flow (walls' motion included), so where a
        # wall drives the flow their error in the particles' small disturbance can be larger
        tight = {"rtol": 0.1 * linear["rtol"]}
        tight.update({k: 0.1 * v for k, v in rigid.items()})
        tighter = Trial(f"fem {label}, rtol {tight['rtol']:.0e}"
                        + (f", rigidity_rtol {tight['rigidity_rtol']:.0e}" if rigid else "") + f", {dipole}",
                        base, {**solver, **tight})
        out.append((cost, Trial(f"fem {label}, rtol {linear['rtol']:.0e}, {dipole}", base,
                                {**solver, **linear, **rigid}, tighter=tighter)))
    return out


def choose(scene: Scene, state: Particles) -> tuple[Scene, dict, object]:
    """The scene with the cheapest passing model and resolution, the pilot's record, and the
    pilot's backend of the chosen resolution (built and warm: the run uses it)."""
    t0 = time.perf_counter()
    backends = Backends()
    eps = float(scene.model["accuracy"])
    target = SAFETY * eps
    periodic = scene.domain_kind == "periodic"
    ref_solver = ({"backend": "spectral", "grid": spectral_grid(scene, state.radii, REFERENCE_POINTS_PER_SIGMA),
                   "truncation": REFERENCE_TRUNCATION, "rigidity_rtol": REFERENCE_RIGIDITY_RTOL}
                  if periodic else {})
    reference = Trial("reference: " + ("spectral at the thesis's resolution" if periodic else "the scene's mesh")
                      + f", {scene.model['dipole']}", {}, ref_solver)
    base = variant(scene, {}, ref_solver)
    ref = timed(base, state, reference, None, backends)
    tried = [reference]
    levels = DIPOLE_LEVELS[:DIPOLE_LEVELS.index(scene.model["dipole"])]
    dip_trial = first_passing(base, state, [Trial(f"{d} at the reference resolution", {"dipole": d}, {})
                                            for d in levels], ref, target, tried, backends)
    dipole = dip_trial.model["dipole"] if dip_trial is not None else scene.model["dipole"]
    rtol = 0.1 * eps
    res_trial = first_passing(base, state, resolution_trials(base, state, dipole, rtol), ref, target, tried, backends,
                              budget=reference.seconds)
    chosen = res_trial or dip_trial or reference
    if chosen is reference:
        model, solver = {}, ref_solver
        reason = "no cheaper candidate met the accuracy: the reference model and resolution"
    else:
        model = {"dipole": dipole}
        solver = {**ref_solver, **chosen.solver}
        reason = (f"the cheapest candidate with error {chosen.error:.2e} <= {SAFETY} x {eps:g} at the initial "
                  f"configuration ({chosen.seconds:.3g} s per evaluation against the reference's "
                  f"{reference.seconds:.3g} s)")
    picked = variant(scene, model, solver)
    record = {"accuracy": eps, "safety": SAFETY, "chosen": chosen.label, "reason": reason,
              "model": {"dipole": picked.model["dipole"]},
              "solver": {k: picked.solver.get(k) for k in (("backend", "grid", "truncation", "rigidity_rtol")
                                                       if picked.solver["backend"] == "spectral"
                                                       else ("backend", "cells", "degree", "mesh_size",
                                                             "wall_mesh_size", "rtol", "rigidity_rtol"))},
              "candidates": [t.record() for t in tried], "pilot_s": time.perf_counter() - t0,
              "kept": "barrier and lubrication as the scene gives them"}
    log.info("auto: chose %s (%s)", chosen.label, reason)
    return picked, record, backends.keep(picked)
