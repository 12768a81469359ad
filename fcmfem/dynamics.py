"""FCM suspension dynamics: time stepping, Lees-Edwards crossings, sampling, checkpoints.

Particles move with their FCM velocities, dY/dt = V (eq 2-15), integrated by the
fourth-order Adams-Bashforth scheme of the thesis,

    Y^{n+1} = Y^n + dt/24 (55 V^n - 59 V^{n-1} + 37 V^{n-2} - 9 V^{n-3}),

started consistently: the first three steps are classical Runge-Kutta 4 steps, so the
history the multistep formula needs is fourth-order accurate too.

Lees-Edwards (thesis section 2-5): the disturbance flow is solved triply periodic; a particle
leaving through y = Ly re-enters at y - Ly shifted by the image offset in x and by
-shear_rate*Ly in velocity (the reverse through y = 0).  The stored velocity history of a
crossing particle is shifted by the same jump, so the multistep formula stays continuous.

Two modes: ``dynamic`` integrates trajectories; ``static`` averages one mobility solve over
independent random configurations (the thesis's "static" simulations).

A run writes, in its output folder, ``trajectory.xyz`` (extended XYZ, which OVITO and ASE
read: per frame a ``Lattice`` whose second vector carries the Lees-Edwards offset, and per
particle species, position, radius, velocity, angular velocity), ``checkpoint.npz`` and
``results.json`` every ``output.every`` steps, so a killed run loses at most that much and
``--resume`` continues the same trajectory.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .mobility import MobilityResult, ShearFlow, solve_mobility
from .output import save_npz_atomic, write_json_atomic

log = logging.getLogger(__name__)

#: Adams-Bashforth coefficients, newest velocity first.
AB_COEFFICIENTS = {
    1: np.array([1.0]),
    2: np.array([3.0, -1.0]) / 2.0,
    3: np.array([23.0, -16.0, 5.0]) / 12.0,
    4: np.array([55.0, -59.0, 37.0, -9.0]) / 24.0,
}
SCHEME_ORDER = {"euler": 1, "ab2": 2, "ab4": 4}


@dataclass
class Evaluation:
    """Particle motion at one configuration, with what the statistics need.

    Attributes:
        mobility: the FCM solve (velocities, rotation rates, stresslets; all (N,...)).
        pair_dipole: (3,3) sum over interacting pairs of r_i F_j (pair-force dipole, eq 2-56).
        close_pairs: number of pairs inside the repulsion/lubrication range.
    """

    mobility: MobilityResult
    pair_dipole: np.ndarray
    close_pairs: int = 0


@dataclass
class FCMModel:
    """What moves the particles: the Stokes backend plus the pair interactions of a scene.

    Attributes:
        backend: a ``mobility.StokesBackend``.
        domain: ``particles.PeriodicBox`` or ``particles.CouetteSlab`` (carries the LE offset).
        radii: (N,) radii.
        viscosity: fluid viscosity.
        force, torque: (N,3) external forces and torques, or None.
        dipole: "none" | "torque" | "stresslet".
        repulsion: {"force": F_ref, "range": R_ref in radii} or None (eq 2-30).
        lubrication: {"range": in radii} or None (section 3-5).
    """

    backend: object
    domain: object
    radii: np.ndarray
    viscosity: float
    force: np.ndarray | None = None
    torque: np.ndarray | None = None
    dipole: str = "stresslet"
    repulsion: dict | None = None
    lubrication: dict | None = None
    rigidity_rtol: float = 1e-6
    rigidity_maxiter: int = 200
    stats_counters: dict = field(default_factory=lambda: {"solves": 0, "rigidity_iterations": 0})

    @property
    def background(self) -> ShearFlow:
        return ShearFlow(self.domain.shear_rate, 0.5 * self.domain.size[1])

    def evaluate(self, positions: np.ndarray, guess: np.ndarray | None = None) -> Evaluation:
        """FCM velocities at ``positions`` (N,3) in the primary cell (eqs 2-13, 2-14, 2-11)."""
        from . import interactions

        n = positions.shape[0]
        force = np.zeros((n, 3)) if self.force is None else self.force.copy()
        pair_dipole = np.zeros((3, 3))
        close = 0
        if self.repulsion is not None and n > 1:
            rep = interactions.repulsion_forces(
                self.domain, positions, self.radii, self.repulsion["force"], self.repulsion["range"]
            )
            force += rep.forces
            pair_dipole += rep.dipole
            close += rep.pairs

        def mobility(f, t):
            return solve_mobility(
                self.backend, positions, self.radii, f, t, self.background, self.dipole,
                rtol=self.rigidity_rtol, maxiter=self.rigidity_maxiter, initial_stresslet=guess,
            )

        if self.lubrication is not None and n > 1:
            lub = interactions.lubricated_mobility(
                mobility, self.domain, positions, self.radii, self.viscosity, force, self.torque,
                self.lubrication["range"], dipole=self.dipole,
            )
            result = lub.mobility
            pair_dipole += lub.dipole
            close += lub.pairs
        else:
            result = mobility(force, self.torque)
        self.stats_counters["solves"] += result.solves
        self.stats_counters["rigidity_iterations"] += result.iterations
        return Evaluation(result, pair_dipole, close)


# ----------------------------------------------------------------------------------------
@dataclass
class TrajectoryState:
    """Everything a dynamic run needs to continue exactly where it stopped.

    Attributes:
        step: steps completed.
        time: simulated time.
        positions: (N,3) in the primary cell.
        displacement: (N,3) accumulated displacement (no boundary jumps), for the MSD.
        history: (k,N,3) velocities of the last k steps, newest first, expressed at the
            particles' current images (k <= 4).
        offset: Lees-Edwards offset of the domain.
        stresslet: (N,3,3) last stresslets (warm start of the rigidity iteration).
    """

    step: int
    time: float
    positions: np.ndarray
    displacement: np.ndarray
    history: np.ndarray
    offset: float
    stresslet: np.ndarray | None = None
    sampled: int = -1  # last step whose sample is already in the statistics
    jump: np.ndarray | None = None  # (N,3) velocity jumps accumulated over LE crossings
    overlap_samples: int = 0  # samples in which some pair overlapped
    min_gap: float = np.inf  # deepest overlap seen, in units of the pair's mean radius

    def __post_init__(self) -> None:
        if self.jump is None:
            self.jump = np.zeros_like(self.positions)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {
            "step": np.array(self.step), "time": np.array(self.time), "positions": self.positions,
            "displacement": self.displacement, "history": self.history, "offset": np.array(self.offset),
            "sampled": np.array(self.sampled), "jump": self.jump,
            "overlap_samples": np.array(self.overlap_samples), "min_gap": np.array(self.min_gap),
        }
        if self.stresslet is not None:
            out["stresslet"] = self.stresslet
        return out

    @classmethod
    def from_arrays(cls, a: dict) -> "TrajectoryState":
        return cls(
            step=int(a["step"]), time=float(a["time"]), positions=np.array(a["positions"]),
            displacement=np.array(a["displacement"]), history=np.array(a["history"]),
            offset=float(a["offset"]), sampled=int(a.get("sampled", -1)),
            jump=np.array(a["jump"]) if "jump" in a else None,
            overlap_samples=int(a.get("overlap_samples", 0)), min_gap=float(a.get("min_gap", np.inf)), stresslet=np.array(a["stresslet"]) if "stresslet" in a else None,
        )


def _velocity_jump(domain, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wrap positions (N,3) into the cell; return them and the velocity jump (N,3) of each."""
    wrapped, jump = domain.wrap(positions, np.zeros_like(positions))
    return wrapped, jump


def _evaluate_anywhere(model: FCMModel, x: np.ndarray, guess) -> tuple[np.ndarray, Evaluation]:
    """Velocity at positions that may have left the cell: V(x) = V(image) - jump (RK stages)."""
    wrapped, jump = _velocity_jump(model.domain, x)
    ev = model.evaluate(wrapped, guess)
    return ev.mobility.velocity - jump, ev


def rk4_step(model: FCMModel, x: np.ndarray, dt: float, k1: np.ndarray, guess) -> np.ndarray:
    """One classical Runge-Kutta step from x (N,3) given k1 = V(x); returns the increment.

    The Lees-Edwards offset is advanced to each stage's time, so stage velocities see the
    images where they are at that time.
    """
    dom = model.domain
    offset0 = dom.offset
    dom.advance(0.5 * dt)
    k2, _ = _evaluate_anywhere(model, x + 0.5 * dt * k1, guess)
    k3, _ = _evaluate_anywhere(model, x + 0.5 * dt * k2, guess)
    dom.advance(0.5 * dt)
    k4, _ = _evaluate_anywhere(model, x + dt * k3, guess)
    if not dom.walls:  # a Couette slab has no images to move back
        dom.offset = offset0
    return dt * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0


def advance(model: FCMModel, state: TrajectoryState, dt: float, order: int, ev: Evaluation) -> None:
    """Move the particles one step from the evaluation ``ev`` at state.positions (in place)."""
    v = ev.mobility.velocity
    history = np.concatenate([v[None], state.history])[:order]
    if history.shape[0] < order and order == 4:
        dx = rk4_step(model, state.positions, dt, v, ev.mobility.stresslet)
    else:
        k = history.shape[0]
        dx = np.tensordot(AB_COEFFICIENTS[k], history, axes=1) * dt
    model.domain.advance(dt)
    wrapped, jump = _velocity_jump(model.domain, state.positions + dx)
    state.positions = wrapped
    state.history = history + jump[None]
    # the history is expressed at each particle's current image, whose velocity differs from
    # the continuous one by the jumps accumulated so far: undo them for the displacement
    state.displacement = state.displacement + dx - dt * state.jump
    state.jump = state.jump + jump
    state.offset = model.domain.offset
    state.stresslet = ev.mobility.stresslet
    state.step += 1
    state.time += dt


# ----------------------------------------------------------------------------------------
class TrajectoryWriter:
    """Extended XYZ trajectory, appended frame by frame; truncatable to a checkpoint."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def size(self) -> int:
        return self.path.stat().st_size if self.path.exists() else 0

    def truncate(self, nbytes: int) -> None:
        if self.path.exists():
            with open(self.path, "r+b") as fh:
                fh.truncate(nbytes)

    def append(self, t: float, domain, species, positions, radii, velocity, omega) -> None:
        lx, ly, lz = domain.size
        off = domain.offset
        lines = [
            f"{positions.shape[0]}",
            f'Lattice="{lx:.10g} 0 0 {off:.10g} {ly:.10g} 0 0 0 {lz:.10g}" '
            f'Properties=species:S:1:pos:R:3:radius:R:1:velo:R:3:omega:R:3 Time={t:.10g} '
            f'pbc="T {"F" if domain.walls else "T"} T"',
        ]
        for s, x, a, v, w in zip(species, positions, radii, velocity, omega):
            lines.append(
                f"S{s} {x[0]:.10g} {x[1]:.10g} {x[2]:.10g} {a:.10g} "
                f"{v[0]:.10g} {v[1]:.10g} {v[2]:.10g} {w[0]:.10g} {w[1]:.10g} {w[2]:.10g}"
            )
        with open(self.path, "a") as fh:
            fh.write("\n".join(lines) + "\n")


# ----------------------------------------------------------------------------------------
def build_model(scene, state, backend=None) -> FCMModel:
    """The FCMModel of a scene (backend built unless given)."""
    from .run import make_backend

    return FCMModel(
        backend=backend if backend is not None else make_backend(scene),
        domain=scene.domain(),
        radii=state.radii,
        viscosity=scene.viscosity,
        force=scene.force,
        torque=scene.torque,
        dipole=scene.model["dipole"],
        repulsion=scene.model.get("repulsion"),
        lubrication=scene.model.get("lubrication"),
        rigidity_rtol=scene.solver["rigidity_rtol"],
        rigidity_maxiter=scene.solver["rigidity_maxiter"],
    )


def _progress(total: int, initial: int, desc: str):
    """A tqdm bar on runs long enough to want one (it hides itself when not on a terminal)."""
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm comes from Debian
        return None
    return tqdm(total=total, initial=initial, desc=desc, unit="step", disable=None, mininterval=2.0, leave=False)


def run_fcm_dynamics(scene, state, out: Path, resume: bool = False) -> dict:
    """Integrate a FCM scene for ``time.steps`` steps (or sample it statically); write outputs.

    Returns the results dict (CONTRACT.md keys); ``out/results.json`` is rewritten at every
    checkpoint, so it is current while the run goes on.
    """
    from .run import mpi_rank, model_description

    if scene.time["mode"] == "static":
        return run_fcm_static_samples(scene, state)
    out = Path(out)
    root = mpi_rank() == 0
    t_setup = time.perf_counter()
    model = build_model(scene, state)
    setup_s = time.perf_counter() - t_setup
    dt = scene.time["dt"] if scene.time.get("dt") is not None else 0.005
    steps = scene.time["steps"]
    order = SCHEME_ORDER[scene.time["scheme"]]
    every = scene.output["every"]
    stats = _new_statistics(scene, state, model.domain)
    traj = TrajectoryWriter(out / "trajectory.xyz") if scene.output["trajectory"] else None
    warnings = model.backend.warnings(state.positions, state.radii)

    ckpt_path = out / "checkpoint.npz"
    if resume:
        with np.load(ckpt_path) as data:
            arrays = {k: data[k] for k in data.files}
        traj_state = TrajectoryState.from_arrays({k[4:]: v for k, v in arrays.items() if k.startswith("trj_")})
        if traj_state.positions.shape != state.positions.shape:
            raise ValueError(f"checkpoint has {traj_state.positions.shape[0]} particles, scene {state.n}")
        stats = stats.__class__.from_arrays({k[4:]: v for k, v in arrays.items() if k.startswith("sta_")},
                                            domain=model.domain)
        if not model.domain.walls:
            model.domain.offset = traj_state.offset
        if traj is not None:
            traj.truncate(int(arrays["traj_bytes"]))
        solve_s_before = float(arrays["solve_s"])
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
        n = state.n
        return {
            "velocity": mob.velocity if mob else np.zeros((n, 3)),
            "angular_velocity": mob.angular_velocity if mob else np.zeros((n, 3)),
            "stresslet": mob.stresslet if mob else np.zeros((n, 3, 3)),
            "positions": traj_state.positions,
            "radii": state.radii,
            "model": model_description(scene, state),
            "statistics": stats.results(),
            "timing": {"setup_s": setup_s, "solve_s": solve_s, "steps": traj_state.step,
                       "particle_steps_per_s": n * traj_state.step / solve_s if solve_s > 0 else None},
            "solver": {**model.backend.report(), **model.stats_counters},
            "warnings": warnings + _overlap_warning(traj_state),
            "time": traj_state.time,
            "lees_edwards_offset": model.domain.offset,
        }

    def checkpoint(ev, solve_s):
        if not root:
            return
        arrays = {f"trj_{k}": v for k, v in traj_state.arrays().items()}
        arrays.update({f"sta_{k}": v for k, v in stats.arrays().items()})
        arrays["traj_bytes"] = np.array(traj.size() if traj is not None else 0)
        arrays["solve_s"] = np.array(solve_s)
        save_npz_atomic(ckpt_path, arrays)
        write_json_atomic(out / "results.json", results(ev, solve_s))

    bar = _progress(steps, traj_state.step, scene.name) if steps - traj_state.step > 50 else None
    t0 = time.perf_counter()
    ev = None
    while traj_state.step <= steps:
        ev = model.evaluate(traj_state.positions, traj_state.stresslet)
        if traj_state.step % every == 0 and traj_state.sampled != traj_state.step:
            _sample(stats, traj_state, model, ev)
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
    if bar is not None:
        bar.close()
    solve_s = solve_s_before + time.perf_counter() - t0
    checkpoint(ev, solve_s)
    return results(ev, solve_s)


def _sample(stats, ts: TrajectoryState, model: FCMModel, ev: Evaluation) -> None:
    from .particles import overlaps

    found = overlaps(model.domain, ts.positions, model.radii) if ts.positions.shape[0] > 1 else []
    if found:
        ts.overlap_samples += 1
        ts.min_gap = min(ts.min_gap, min(2 * g / (model.radii[i] + model.radii[j]) for i, j, g in found))
    mob = ev.mobility
    stats.add(
        t=ts.time,
        positions=ts.positions,
        displacement=ts.displacement,
        velocity=mob.velocity - model.domain.background_velocity(ts.positions),
        angular_velocity=mob.angular_velocity - model.background.moments(ts.positions).angular_velocity,
        stresslet=mob.stresslet,
        pair_dipole=ev.pair_dipole,
        domain=model.domain,
    )


def _overlap_warning(ts: TrajectoryState) -> list[str]:
    if ts.overlap_samples == 0:
        return []
    return [f"{ts.overlap_samples} samples had overlapping spheres (deepest gap {ts.min_gap:.3f} mean radii): "
            "strengthen model.repulsion or add lubrication, or lower time.dt"]


def _new_statistics(scene, state, domain):
    from .stats import SuspensionStatistics

    return SuspensionStatistics(
        volume=float(np.prod(scene.size)), viscosity=scene.viscosity, shear_rate=scene.shear_rate,
        radii=state.radii, species=state.species, domain=domain,
        max_lag=scene.output["max_lag"], msd_stride=scene.output["msd_stride"],
    )


def run_fcm_static_samples(scene, state) -> dict:
    """Static mode: one mobility solve per independent random configuration (``time.samples``)."""
    from . import particles
    from .run import model_description

    t0 = time.perf_counter()
    model = build_model(scene, state)
    setup_s = time.perf_counter() - t0
    stats = _new_statistics(scene, state, model.domain)
    warnings = model.backend.warnings(state.positions, state.radii)
    positions = state.positions
    ev = None
    bar = _progress(scene.time["samples"], 0, f"{scene.name} (static)") if scene.time["samples"] > 5 else None
    t1 = time.perf_counter()
    for k in range(scene.time["samples"]):
        if k > 0:
            seed = int(scene.random["seed"]) + k if scene.random else k
            positions = particles.random_positions(model.domain, state.radii, seed=seed,
                                                   min_gap=float((scene.random or {}).get("min_gap", 0.0)))
        ev = model.evaluate(positions)
        ts = TrajectoryState(k, float(k), positions, np.zeros_like(positions), np.zeros((0, state.n, 3)), 0.0)
        _sample(stats, ts, model, ev)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    solve_s = time.perf_counter() - t1
    res = stats.results()
    # independent configurations have no time axis: diffusivities and time series do not apply
    res["D22"] = res["D33"] = None
    return {
        "velocity": ev.mobility.velocity, "angular_velocity": ev.mobility.angular_velocity,
        "stresslet": ev.mobility.stresslet, "positions": positions, "radii": state.radii,
        "model": {**model_description(scene, state), "mode": "static", "samples": scene.time["samples"]},
        "statistics": res,
        "timing": {"setup_s": setup_s, "solve_s": solve_s, "steps": 0,
                   "particle_steps_per_s": state.n * scene.time["samples"] / solve_s if solve_s > 0 else None},
        "solver": {**model.backend.report(), **model.stats_counters},
        "warnings": warnings,
    }


def read_trajectory(path: str | Path) -> dict[str, np.ndarray]:
    """Read a trajectory.xyz written by :class:`TrajectoryWriter`.

    Returns ``t`` (T,), ``offset`` (T,), ``positions``, ``velocity``, ``omega`` (T,N,3) and
    ``radius`` (N,).
    """
    frames_t, frames_off, pos, vel, omg = [], [], [], [], []
    radius = None
    with open(path) as fh:
        while True:
            head = fh.readline()
            if not head.strip():
                break
            n = int(head)
            info = fh.readline()
            fields = dict(item.split("=", 1) for item in info.replace('"', "").split(" ") if "=" in item)
            frames_t.append(float(fields["Time"]))
            lattice = info.split('Lattice="')[1].split('"')[0].split()
            frames_off.append(float(lattice[3]))
            rows = np.array([fh.readline().split()[1:] for _ in range(n)], dtype=float).reshape(n, 10)
            pos.append(rows[:, 0:3])
            radius = rows[:, 3]
            vel.append(rows[:, 4:7])
            omg.append(rows[:, 7:10])
    return {"t": np.array(frames_t), "offset": np.array(frames_off), "positions": np.array(pos),
            "velocity": np.array(vel), "omega": np.array(omg), "radius": radius}


def integrate(model: FCMModel, positions: np.ndarray, dt: float, steps: int, order: int = 4,
              state: TrajectoryState | None = None) -> TrajectoryState:
    """Integrate dY/dt = V (eq 2-15) for ``steps`` steps without output: the core loop.

    Args:
        model: what moves the particles (its domain's LE offset advances with time).
        positions: (N,3) initial positions (ignored when ``state`` continues a run).
        dt: time step; order: Adams-Bashforth order (4 starts with three RK4 steps).
    """
    if state is None:
        state = TrajectoryState(0, 0.0, np.asarray(positions, dtype=float).copy(),
                                np.zeros_like(positions, dtype=float), np.zeros((0,) + np.shape(positions)),
                                model.domain.offset)
    for _ in range(steps):
        ev = model.evaluate(state.positions, state.stresslet)
        advance(model, state, dt, order, ev)
    return state
