"""Scene runners of the FCM: one static solve, static samples, and dynamic runs with checkpoints.

What runs is decided from the scene alone, and nothing more is modelled than the scene needs:
no Stokes solve without forcing, no rigidity iteration without strain, no lubrication without
close pairs (``needs_solve`` and ``mobility.solve_mobility``).

A dynamic run writes, in its output folder, ``trajectory.xyz`` (``trajectory.py``),
``checkpoint.npz`` and ``results.json`` every ``output.every`` steps, so a killed run loses at
most that much and ``--resume`` continues the same trajectory.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from . import placement
from .backends import make_backend, model_description
from .dynamics import SCHEME_ORDER, Evaluation, FCMModel, TrajectoryState, advance, rigidity_warnings
from .forcing import dipole_tensor
from .lubrication import overlap_report, reset_overlaps
from .mobility import ShearFlow, solve_mobility
from .output import mpi_rank, progress, save_npz_atomic, write_json_atomic, write_pvd, write_vtk_grid
from .particles import Particles, overlaps
from .results import run_results, run_timing
from .scene import Scene
from .scene_checks import checkpoint_identity
from .stability import StabilityMonitor
from .stats import SuspensionStatistics, effective_viscosity, rotation_fluctuations, velocity_fluctuations
from .stats.vessel import VesselStatistics
from .trajectory import TrajectoryWriter

log = logging.getLogger(__name__)


def build_model(scene: Scene, state: Particles, backend=None) -> FCMModel:
    """The FCMModel of a scene (its backend built unless given)."""
    return FCMModel(
        backend=backend if backend is not None else make_backend(scene),
        domain=scene.domain(),
        radii=state.radii,
        viscosity=scene.viscosity,
        force=scene.particle_forces(state, "force"),
        torque=scene.particle_forces(state, "torque"),
        dipole=scene.model["dipole"],
        repulsion=scene.model.get("repulsion"),
        lubrication=scene.model.get("lubrication"),
        rigidity_rtol=scene.solver["rigidity_rtol"],
        rigidity_maxiter=scene.solver["rigidity_maxiter"],
        rigidity_scheme=scene.solver["rigidity_scheme"],
        rigidity_preconditioner=scene.solver["rigidity_preconditioner"],
    )


# ----------------------------------------------------------------------------------------
# One configuration (time.steps = 0)
# ----------------------------------------------------------------------------------------
def needs_solve(scene: Scene, state: Particles) -> bool:
    """A Stokes solve is needed when something forces the fluid: forces, torques, or strain."""
    if state.n == 0:
        return False
    force, torque = scene.particle_forces(state, "force"), scene.particle_forces(state, "torque")
    forced = force is not None and np.any(force != 0)
    torqued = torque is not None and np.any(torque != 0) and scene.model["dipole"] != "none"
    strained = scene.shear_rate != 0 and scene.model["dipole"] == "stresslet"
    # a bounded shape's background flow is solved, even when nothing else forces the fluid
    carried = scene.vessel is not None and scene.has_background
    repelled = scene.model.get("repulsion") is not None and state.n > 1
    lubricated = scene.model.get("lubrication") is not None and state.n > 1 and scene.shear_rate != 0
    return bool(forced or torqued or strained or repelled or lubricated or carried)


class NoFlow:
    """Stand-in backend for scenes where nothing forces the fluid: never solves."""

    def solve(self, *args, **kwargs):  # pragma: no cover - solve_mobility never calls it then
        raise RuntimeError("no Stokes solve is needed for this scene")


def run_fcm_static(scene: Scene, state: Particles, out: Path | None = None, backend=None) -> dict:
    """One mobility solve of the given configuration (``time.steps = 0``); ``backend``: one built
    for this scene already (``auto``'s pilot), or None."""
    t0 = time.perf_counter()
    if not needs_solve(scene, state):
        backend = None
    elif backend is None:
        backend = make_backend(scene)
    setup_s = time.perf_counter() - t0
    warnings: list[str] = []
    t1 = time.perf_counter()
    if backend is None:
        result = solve_mobility(NoFlow(), state.positions, state.radii, None, None,
                                ShearFlow.of_domain(scene.domain()), scene.model["dipole"])
    else:
        # the same model as a time step: external forces, repulsion, lubrication, rigidity
        warnings += backend.warnings(state.positions, state.radii)
        model = build_model(scene, state, backend)
        model.final_field = bool(scene.output["fields"])
        ev = model.evaluate(state.positions)
        result = ev.mobility
        statistics = (static_wall_statistics(scene, model, state.positions, ev) if scene.vessel is None
                      else static_vessel_statistics(scene, model, state, ev))
    solve_s = time.perf_counter() - t1
    if backend is None:
        statistics = {}
    solver = backend.report() if backend is not None else {"backend": "none", "reason": "nothing forces the fluid"}
    if backend is not None:
        solver.update(model.solver_summary())
        warnings += rigidity_warnings(model.stats_counters)
    solver.update({"stokes_solves": result.solves, "rigidity_iterations": result.iterations,
                   "rigidity_residual": result.residual})
    if backend is not None and scene.output["fields"] and out is not None:
        solver["fields"] = str(write_fields(backend, Path(out)))
    return run_results(state.positions, state.radii, model_description(scene), statistics,
                       run_timing(setup_s, solve_s, 0, None), solver, warnings,
                       result.velocity, result.angular_velocity, result.stresslet)


def static_wall_statistics(scene: Scene, model: FCMModel, positions: np.ndarray, ev: Evaluation) -> dict:
    """A sheared wall-bounded configuration's viscosity two ways: wall traction and particle stress.

    For force-free particles between walls moving at fixed velocity the mean wall shear
    stress is mu gamma + (1/V) (sum S_xy - sum_pairs d_y F_x) (eq 2-56): the walls as a
    rheometer, next to the stresslets (tests/test_fem_fcm.py checks the identity).
    """
    walls = wall_stress(model, positions, ev)
    if walls is None or scene.shear_rate == 0.0:
        return {}
    mu, gamma = scene.viscosity, scene.shear_rate
    return {
        "wall_shear_stress": {"bottom": float(walls[0]), "top": float(walls[1]), "mean": float(walls.mean()),
                              "samples": 1},
        "wall_viscosity": float(walls.mean()) / (mu * gamma),
        "effective_viscosity": effective_viscosity(ev.mobility.stresslet.sum(axis=0), ev.pair_dipole,
                                                   float(np.prod(scene.size)), mu, gamma),
    }


def vessel_loads(model: FCMModel, positions: np.ndarray, ev: Evaluation) -> dict | None:
    """Force and torque of the total flow on each wall of a bounded shape (``FEMBackend.wall_loads``).

    The configuration's whole forcing (``solve_total_forcing``), plus the background's loads.
    """
    backend = model.backend
    if not hasattr(backend, "wall_loads") or getattr(model.domain, "box", True):
        return None
    n = positions.shape[0]
    if n:
        solve_total_forcing(model, positions, ev)
        disturbance = backend.wall_loads()
    bg = backend.wall_loads(background=True)
    if not n:
        return bg
    return {name: {key: (np.asarray(bg[name][key]) + np.asarray(disturbance[name][key])).tolist()
                   for key in ("force", "torque")} for name in bg}


def new_vessel_statistics(scene: Scene, state: Particles, domain) -> VesselStatistics | None:
    return VesselStatistics(domain, state.radii, scene.viscosity) if scene.vessel is not None else None


def vessel_results(vstats: VesselStatistics | None, model: FCMModel) -> dict:
    if vstats is None:
        return {}
    bg = model.backend.wall_loads(background=True) if hasattr(model.backend, "wall_loads") else None
    return vstats.results(sorted(bg) if bg else None, bg)


def static_vessel_statistics(scene: Scene, model: FCMModel, state: Particles, ev: Evaluation) -> dict:
    """A bounded configuration's radial profile and wall loads (torque and viscosity of an annulus)."""
    vstats = new_vessel_statistics(scene, state, model.domain)
    vstats.add(state.positions, ev.mobility.velocity, vessel_loads(model, state.positions, ev))
    return vessel_results(vstats, model)


class FieldFrames:
    """The flow at every sample of a dynamic run (``output.fields = true``), as a time series.

    FE: ``fields.xdmf`` (XDMF/HDF5, one file; a resumed run starts ``fields-<step>.xdmf``).
    Spectral: ``fields/frame_<k>.vtk`` (legacy VTK structured points, the disturbance velocity
    and the background on the grid) listed with their times in ``fields.pvd``.  A frame needs
    the configuration's whole forcing solved (``solve_total_forcing``, shared with the wall
    statistics of the same sample).
    """

    def __init__(self, backend, out: Path, start_step: int, domain):
        self.backend, self.out, self.domain = backend, Path(out), domain
        self.fem = hasattr(backend, "write_frame")
        self.frames: list[tuple[float, str]] = []
        if self.fem:
            from .fem.diagnostics import FieldSeries

            name = "fields.xdmf" if start_step == 0 else f"fields-{start_step}.xdmf"
            self.series = FieldSeries(self.out / name, backend.msh, backend.comm)
            self.path = self.out / name
        else:
            (self.out / "fields").mkdir(parents=True, exist_ok=True)
            self.path = self.out / "fields.pvd"
            if start_step and self.path.exists():
                import re

                self.frames = [(float(t), f) for t, f in re.findall(r'timestep="([^"]+)" part="0" file="([^"]+)"',
                                                                      self.path.read_text())]

    def add(self, model: FCMModel, t: float, positions: np.ndarray, ev: Evaluation) -> None:
        solve_total_forcing(model, positions, ev)
        if self.fem:
            self.backend.write_frame(self.series, t)
            return
        if mpi_rank() != 0:
            return
        pts = self.backend.grid_points()
        name = f"fields/frame_{len(self.frames):05d}.vtk"
        write_vtk_grid(self.out / name, self.backend.spacing, {
            "velocity": np.moveaxis(self.backend.velocity_field(), 0, -1),
            "background_velocity": self.domain.background_velocity(pts.reshape(-1, 3)).reshape(pts.shape)})
        self.frames.append((t, name))
        write_pvd(self.path, self.frames)

    def close(self) -> None:
        if self.fem:
            self.series.close()


def write_fields(backend, out: Path) -> Path:
    """Disturbance velocity (and FE pressure) of the last solve: XDMF for FE, VTK structured points
    (``output.write_vtk_grid``) for spectral."""
    out.mkdir(parents=True, exist_ok=True)
    if hasattr(backend, "write_fields"):
        path = out / "fields.xdmf"
        backend.write_fields(path)
        return path
    path = out / "fields.vtk"
    if mpi_rank() == 0:
        write_vtk_grid(path, backend.spacing, {"velocity": np.moveaxis(backend.velocity_field(), 0, -1)})
    return path


# ----------------------------------------------------------------------------------------
# Statistics of a run
# ----------------------------------------------------------------------------------------
def new_statistics(scene: Scene, state: Particles, domain) -> SuspensionStatistics:
    """The streaming statistics of a FCM run of this scene."""
    return SuspensionStatistics(
        volume=scene.volume, viscosity=scene.viscosity, shear_rate=scene.shear_rate,
        radii=state.radii, species=state.species, domain=domain,
        max_lag=scene.output["max_lag"], msd_stride=scene.output["msd_stride"],
    )


def solve_total_forcing(model: FCMModel, positions: np.ndarray, ev: Evaluation) -> None:
    """Leave the backend's field that of the configuration's whole forcing (every monopole,
    torques and the final stresslets): one more Stokes solve, once per evaluation however many
    of the wall stress, the wall loads and the field files of a sample need it."""
    if ev.total_field:
        return
    n = positions.shape[0]
    model.backend.solve(positions, model.radii, ev.forces, dipole_tensor(model.torque, ev.mobility.stresslet, n),
                        want_strain=False)
    model.stats_counters["solves"] += 1
    ev.total_field = True


def wall_stress(model: FCMModel, positions: np.ndarray, ev: Evaluation) -> np.ndarray | None:
    """Shear stress of the total flow on the walls y = 0 and y = Ly (2,), or None without walls.

    One more Stokes solve, of the configuration's whole forcing (every monopole, torques and
    the final stresslets), whose wall traction the FE backend integrates
    (``FEMBackend.wall_shear_stress``), plus the undisturbed mu * shear_rate.
    """
    backend = model.backend
    if model.domain.kind != "couette" or not hasattr(backend, "wall_shear_stress"):
        return None
    solve_total_forcing(model, positions, ev)
    return model.viscosity * model.domain.shear_rate + backend.wall_shear_stress()


def add_sample(stats: SuspensionStatistics, t: float, positions: np.ndarray, displacement: np.ndarray,
               model: FCMModel, ev: Evaluation) -> None:
    """Feed one configuration's motion, as fluctuations about the background (eq 2-32), to ``stats``."""
    mob = ev.mobility
    stats.add(
        t=t,
        positions=positions,
        displacement=displacement,
        velocity=velocity_fluctuations(model.domain, positions, mob.velocity),
        angular_velocity=rotation_fluctuations(model.domain, mob.angular_velocity, positions),
        stresslet=mob.stresslet,
        pair_dipole=ev.pair_dipole,
        # g(r) needs the ideal-gas pair volume inside the domain, known for the boxes only
        domain=model.domain if getattr(model.domain, "box", True) else None,
        wall_stress=wall_stress(model, positions, ev),
    )


def record_overlaps(ts: TrajectoryState, model: FCMModel) -> None:
    """Count a sample in which spheres overlap, and keep the deepest gap (in mean radii)."""
    found = overlaps(model.domain, ts.positions, model.radii) if ts.positions.shape[0] > 1 else []
    if found:
        ts.overlap_samples += 1
        ts.min_gap = min(ts.min_gap, min(2 * g / (model.radii[i] + model.radii[j]) for i, j, g in found))


def overlap_warning(ts: TrajectoryState) -> list[str]:
    if ts.overlap_samples == 0:
        return []
    return [f"{ts.overlap_samples} samples had overlapping spheres (deepest gap {ts.min_gap:.3f} mean radii): "
            "strengthen model.repulsion or add lubrication, or lower time.dt"]


# ----------------------------------------------------------------------------------------
# Static mode: independent random configurations
# ----------------------------------------------------------------------------------------
def run_fcm_static_samples(scene: Scene, state: Particles, backend=None) -> dict:
    """Static mode: one mobility solve per independent random configuration (``time.samples``)."""
    t0 = time.perf_counter()
    model = build_model(scene, state, backend)
    setup_s = time.perf_counter() - t0
    stats = new_statistics(scene, state, model.domain)
    vstats = new_vessel_statistics(scene, state, model.domain)
    warnings = model.backend.warnings(state.positions, state.radii)
    samples = scene.time["samples"]
    positions = state.positions
    ev = None
    bar = progress(samples, 0, f"{scene.name} (static)") if samples > 1 else None
    t1 = time.perf_counter()
    for k in range(samples):
        if k > 0:
            seed = int(scene.random["seed"]) + k if scene.random else k
            positions = placement.random_positions(model.domain, state.radii, seed=seed,
                                                   min_gap=float((scene.random or {}).get("min_gap", 0.0)))
        ev = model.evaluate(positions)
        add_sample(stats, float(k), positions, np.zeros_like(positions), model, ev)
        if vstats is not None:
            vstats.add(positions, ev.mobility.velocity, vessel_loads(model, positions, ev))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    solve_s = time.perf_counter() - t1
    res = {**stats.results(), **vessel_results(vstats, model)}
    # independent configurations have no time axis: diffusivities and time series do not apply
    res["D22"] = res["D33"] = None
    mob = ev.mobility
    return run_results(positions, state.radii, {**model_description(scene), "mode": "static", "samples": samples},
                       res, run_timing(setup_s, solve_s, 0, state.n * samples),
                       {**model.backend.report(), **model.solver_summary()},
                       warnings + rigidity_warnings(model.stats_counters),
                       mob.velocity, mob.angular_velocity, mob.stresslet)


# ----------------------------------------------------------------------------------------
# Dynamic mode: trajectories with checkpoints
# ----------------------------------------------------------------------------------------
def run_fcm_dynamics(scene: Scene, state: Particles, out: Path, resume: bool = False, backend=None) -> dict:
    """Integrate a FCM scene for ``time.steps`` steps (or sample it statically); write outputs.

    Returns the results dict (docs/contract.md keys); ``out/results.json`` is rewritten at
    every checkpoint, so it is current while the run goes on.
    """
    if scene.time["mode"] == "static":
        return run_fcm_static_samples(scene, state, backend)
    out = Path(out)
    root = mpi_rank() == 0
    reset_overlaps()
    t_setup = time.perf_counter()
    model = build_model(scene, state, backend)
    setup_s = time.perf_counter() - t_setup
    dt, steps, every = scene.dt, scene.time["steps"], scene.output["every"]
    order = SCHEME_ORDER[scene.time["scheme"]]
    monitor = StabilityMonitor(dt, order, "dipole" if model.dipole == "stresslet" else "monopole")
    stats = new_statistics(scene, state, model.domain)
    vstats = new_vessel_statistics(scene, state, model.domain)
    traj = TrajectoryWriter(out / "trajectory.xyz") if scene.output["trajectory"] else None
    warnings = model.backend.warnings(state.positions, state.radii)
    ckpt_path = out / "checkpoint.npz"
    if resume:
        traj_state, stats, solve_s_before, vstats = _resume(ckpt_path, state, model, traj, vstats, monitor)
        log.info("resuming at step %d of %d", traj_state.step, steps)
    else:
        out.mkdir(parents=True, exist_ok=True)
        if traj is not None and traj.path.exists():
            traj.path.unlink()
        traj_state = TrajectoryState(0, 0.0, state.positions.copy(), np.zeros_like(state.positions),
                                     np.zeros((0, state.n, 3)), model.domain.offset)
        solve_s_before = 0.0

    def results(ev: Evaluation | None, solve_s: float) -> dict:
        mob = ev.mobility if ev is not None else None
        return run_results(
            traj_state.positions, state.radii, model_description(scene),
            {**stats.results(), **vessel_results(vstats, model)},
            run_timing(setup_s, solve_s, traj_state.step, state.n * traj_state.step),
            {**model.backend.report(), **model.solver_summary(), **monitor.report()},
            warnings + overlap_warning(traj_state) + overlap_report() + rigidity_warnings(model.stats_counters)
            + monitor.warnings(),
            mob.velocity if mob else None, mob.angular_velocity if mob else None, mob.stresslet if mob else None,
            time=traj_state.time, lees_edwards_offset=model.domain.offset,
        )

    def checkpoint(ev, solve_s):
        # built on every rank: a backend's report may involve collectives
        current = results(ev, solve_s)
        if not root:
            return
        arrays = {f"trj_{k}": v for k, v in traj_state.arrays().items()}
        arrays.update({f"sta_{k}": v for k, v in stats.arrays().items()})
        if vstats is not None:
            arrays.update({f"ves_{k}": v for k, v in vstats.arrays().items()})
        arrays["traj_bytes"] = np.array(traj.size() if traj is not None else 0)
        arrays["solve_s"] = np.array(solve_s)
        arrays.update({f"stb_{k}": v for k, v in monitor.arrays().items()})
        arrays.update({f"cnt_{k}": np.array(v) for k, v in model.stats_counters.items()})
        arrays.update(checkpoint_identity(scene, traj_state.step))
        save_npz_atomic(ckpt_path, arrays)
        write_json_atomic(out / "results.json", current)

    def detail() -> str:
        strain = f"strain {abs(scene.shear_rate) * traj_state.time:.3g}, " if scene.shear_rate else ""
        return f"t = {traj_state.time:.4g}, {strain}{model.stats_counters['solves']} Stokes solves"

    bar = progress(steps, traj_state.step, scene.name, detail) if steps > traj_state.step else None
    frames = FieldFrames(model.backend, out, traj_state.step, model.domain) if scene.output["fields"] else None
    t0 = time.perf_counter()
    ev = None
    try:
        while traj_state.step <= steps:
            ev = model.evaluate(traj_state.positions, traj_state.stresslet_guess)
            monitor.step(traj_state.step, ev.mobility.disturbance_velocity, model.radii)
            if traj_state.step % every == 0 and traj_state.sampled != traj_state.step:
                record_overlaps(traj_state, model)
                add_sample(stats, traj_state.time, traj_state.positions, traj_state.displacement, model, ev)
                if vstats is not None:
                    vstats.add(traj_state.positions, ev.mobility.velocity,
                               vessel_loads(model, traj_state.positions, ev))
                if frames is not None:
                    frames.add(model, traj_state.time, traj_state.positions, ev)
                # last in the sample: its solves (near the limit only) leave the backend's field changed
                monitor.sample(model.domain, traj_state.positions, model.radii, model.repulsion, model.viscosity,
                               traj_state.time, stability_mobility(model, traj_state.positions))
                traj_state.sampled = traj_state.step
                if traj is not None and root:
                    traj.append(traj_state.time, model.domain, state.species, traj_state.positions, state.radii,
                                ev.mobility.velocity, ev.mobility.angular_velocity)
            if traj_state.step == steps:
                break
            advance(model, traj_state, dt, order, ev)
            if bar is not None:
                bar.update(1)
            if traj_state.step % every == 0 and traj_state.step < steps:
                checkpoint(None, solve_s_before + time.perf_counter() - t0)
    finally:
        if frames is not None:
            frames.close()
    if bar is not None:
        bar.close()
    solve_s = solve_s_before + time.perf_counter() - t0
    checkpoint(ev, solve_s)
    return results(ev, solve_s)


def stability_mobility(model: FCMModel, positions: np.ndarray):
    """Forces (N,3) -> velocities (N,3) of the backend at these positions: one monopole solve."""
    return lambda force: model.backend.solve(positions, model.radii, force, None, want_strain=False).velocity


def _resume(ckpt_path: Path, state: Particles, model: FCMModel, traj: TrajectoryWriter | None,
            vstats: VesselStatistics | None = None, monitor: StabilityMonitor | None = None):
    """Trajectory state, statistics, solve seconds and vessel statistics of a checkpoint;
    restores the LE offset and the stability monitor."""
    with np.load(ckpt_path) as data:
        arrays = {k: data[k] for k in data.files}
    traj_state = TrajectoryState.from_arrays({k[4:]: v for k, v in arrays.items() if k.startswith("trj_")})
    if traj_state.positions.shape != state.positions.shape:
        raise ValueError(f"checkpoint has {traj_state.positions.shape[0]} particles, scene {state.n}")
    stats = SuspensionStatistics.from_arrays({k[4:]: v for k, v in arrays.items() if k.startswith("sta_")},
                                             domain=model.domain)
    if not model.domain.walls:
        model.domain.offset = traj_state.offset
    if traj is not None:
        traj.truncate(int(arrays["traj_bytes"]))
    # solve and iteration counts continue from the checkpoint, as an uninterrupted run's would
    model.stats_counters.update({k[4:]: int(v) for k, v in arrays.items() if k.startswith("cnt_")})
    if vstats is not None:
        vstats = VesselStatistics.from_arrays({k[4:]: v for k, v in arrays.items() if k.startswith("ves_")},
                                              model.domain, state.radii, vstats.viscosity)
    if monitor is not None:
        monitor.restore({k[4:]: v for k, v in arrays.items() if k.startswith("stb_")})
    return traj_state, stats, float(arrays["solve_s"]), vstats
