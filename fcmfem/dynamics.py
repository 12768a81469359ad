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

This module is the integrator only: what moves the particles (``FCMModel``), the state a run
continues from (``TrajectoryState``) and the step (``advance``, ``integrate``).  Scenes, files
and statistics are the runner's (``fcm_run.py``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from . import defaults, interactions
from .coupled import RIGIDITY_SCHEMES, PairGuess, coupled_lubricated_mobility
from .mobility import FieldFlow, MobilityResult, ShearFlow, background_flow, solve_mobility

log = logging.getLogger(__name__)

#: Adams-Bashforth coefficients, newest velocity first.
AB_COEFFICIENTS = {
    1: np.array([1.0]),
    2: np.array([3.0, -1.0]) / 2.0,
    3: np.array([23.0, -16.0, 5.0]) / 12.0,
    4: np.array([55.0, -59.0, 37.0, -9.0]) / 24.0,
}
SCHEME_ORDER = {"euler": 1, "ab2": 2, "ab4": 4}
#: Polynomial extrapolation to the next step from the last k values, newest first.
EXTRAPOLATION = {1: np.array([1.0]), 2: np.array([2.0, -1.0])}


@dataclass
class Evaluation:
    """Particle motion at one configuration, with what the statistics need.

    Attributes:
        mobility: the FCM solve (velocities, rotation rates, stresslets; all (N,...)).
        pair_dipole: (3,3) sum over interacting pairs of r_i F_j (pair-force dipole, eq 2-56).
        close_pairs: number of pairs inside the repulsion/lubrication range.
        forces: (N,3) every monopole the solve spread: external, repulsion and lubrication.
        total_field: the backend's last field is this configuration's whole forcing (monopoles,
            torques, final stresslets), solved by ``fcm_run.solve_total_forcing`` for the wall
            loads and field files of a sample.
    """

    mobility: MobilityResult
    pair_dipole: np.ndarray
    close_pairs: int = 0
    forces: np.ndarray | None = None
    total_field: bool = False


@dataclass
class FCMModel:
    """What moves the particles: the Stokes backend plus the pair interactions of a scene.

    Attributes:
        backend: a ``mobility.StokesBackend``.
        domain: ``domains.PeriodicBox`` or ``domains.CouetteSlab`` (carries the LE offset).
        radii: (N,) radii.
        viscosity: fluid viscosity.
        force, torque: (N,3) external forces and torques, or None.
        dipole: "none" | "torque" | "stresslet".
        repulsion: {"force": F_ref, "range": R_ref in radii} or None (eq 2-30).
        lubrication: {"range": in radii} or None (section 3-5).
        rigidity_scheme: with lubrication and stresslets, "coupled" solves the rigidity and the
            lubrication conditions in one GMRES (``coupled.py``), "nested" runs a rigidity CG for
            every step of the lubrication GMRES (``lubrication.lubricated_mobility``).
        rigidity_preconditioner: "pairs" (``preconditioner.py``) or "none".
        stats_counters: Stokes solves, rigidity iterations (CG, or coupled GMRES, products),
            evaluations, mobility calls and evaluations whose iteration stopped unconverged,
            summed over the run (``solver_summary`` adds the ratios).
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
    final_field: bool = False  # leave the backend's field the total flow (fields, pictures)
    rigidity_rtol: float = defaults.RIGIDITY_RTOL
    rigidity_maxiter: int = defaults.RIGIDITY_MAXITER
    rigidity_scheme: str = defaults.RIGIDITY_SCHEME
    rigidity_preconditioner: str = defaults.RIGIDITY_PRECONDITIONER
    stats_counters: dict = field(default_factory=lambda: dict.fromkeys(COUNTERS, 0))
    pair_guess: PairGuess | None = field(default=None, repr=False)  # the last evaluation's pair velocities

    def __post_init__(self) -> None:
        if self.rigidity_scheme not in RIGIDITY_SCHEMES:
            raise ValueError(f"rigidity_scheme must be one of {RIGIDITY_SCHEMES}, got {self.rigidity_scheme!r}")

    @property
    def background(self) -> ShearFlow | FieldFlow:
        return background_flow(self.domain, self.backend)

    def evaluate(self, positions: np.ndarray, guess: np.ndarray | None = None) -> Evaluation:
        """FCM velocities at ``positions`` (N,3) in the primary cell (eqs 2-13, 2-14, 2-11)."""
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
                final_field=self.final_field, preconditioner=self.rigidity_preconditioner,
            )

        calls = 1
        if self.lubrication is not None and n > 1 and self.dipole == "stresslet" and self.rigidity_scheme == "coupled":
            # the previous evaluation's pair forces start a time series' next one, as its
            # stresslets do (a guess is given only for a nearby configuration)
            lub = coupled_lubricated_mobility(
                self.backend, self.domain, positions, self.radii, self.viscosity, force, self.torque,
                self.background, self.lubrication["range"], rtol=self.rigidity_rtol,
                maxiter=self.rigidity_maxiter, initial_stresslet=guess,
                initial_pairs=self.pair_guess if guess is not None else None, final_field=self.final_field,
                preconditioner=self.rigidity_preconditioner,
            )
            self.pair_guess = lub.pair_velocity
            result = lub.mobility
            pair_dipole += lub.dipole
            close += lub.pairs
            force = force + lub.pair_forces.particle_forces(n)
        elif self.lubrication is not None and n > 1:
            lub = interactions.lubricated_mobility(
                mobility, self.domain, positions, self.radii, self.viscosity, force, self.torque,
                self.lubrication["range"], dipole=self.dipole,
            )
            result = lub.mobility
            pair_dipole += lub.dipole
            close += lub.pairs
            force = force + lub.pair_forces.particle_forces(n)
            calls = result.info["lubrication_mobility_calls"]
        else:
            result = mobility(force, self.torque)
        counters = self.stats_counters
        counters["solves"] += result.solves
        counters["rigidity_iterations"] += result.iterations
        counters["evaluations"] = counters.get("evaluations", 0) + 1
        counters["mobility_calls"] = counters.get("mobility_calls", 0) + calls
        if not result.info.get("converged", True):
            counters["rigidity_unconverged"] = counters.get("rigidity_unconverged", 0) + 1
        return Evaluation(result, pair_dipole, close, force)

    def solver_summary(self) -> dict:
        """The run's solver counters for results.json, with their ratios and the volume fraction.

        ``rigidity_iterations_per_evaluation`` counts every rigidity product of an evaluation
        (all mobility calls of a nested lubrication GMRES; the coupled GMRES's iterations);
        ``rigidity_iterations_per_call`` divides by the mobility calls instead.
        """
        c = {**dict.fromkeys(COUNTERS, 0), **self.stats_counters}
        per = (lambda k: c["rigidity_iterations"] / c[k] if c[k] else None)
        volume = getattr(self.domain, "volume", None)
        phi = float(np.sum(4.0 / 3.0 * np.pi * np.asarray(self.radii) ** 3) / volume()) if callable(volume) else None
        return {**c, "rigidity_scheme": self.rigidity_scheme, "rigidity_preconditioner": self.rigidity_preconditioner,
                "rigidity_iterations_per_evaluation": per("evaluations"),
                "rigidity_iterations_per_call": per("mobility_calls"), "volume_fraction": phi}


#: Counters of ``FCMModel.stats_counters`` (integers: they are checkpointed).
COUNTERS = ("solves", "rigidity_iterations", "evaluations", "mobility_calls", "rigidity_unconverged")


def rigidity_warnings(counters: dict) -> list[str]:
    """A warning line for results.json when some rigidity iteration stopped at maxiter unconverged."""
    bad = int(counters.get("rigidity_unconverged", 0))
    if bad == 0:
        return []
    return [f"the rigidity iteration reached solver.rigidity_maxiter without meeting solver.rigidity_rtol in {bad} of "
            f"{int(counters.get('evaluations', 0))} evaluations: raise rigidity_maxiter or lower time.dt"]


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
        stresslet: (N,3,3) last stresslets.
        stresslet_history: (k,N,3,3) stresslets of the last k <= 2 steps, newest first; their
            linear extrapolation (``stresslet_guess``) starts the next rigidity iteration.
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
    stresslet_history: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.jump is None:
            self.jump = np.zeros_like(self.positions)
        if self.stresslet_history is None:
            self.stresslet_history = np.zeros((0,) + self.positions.shape[:1] + (3, 3))

    @property
    def stresslet_guess(self) -> np.ndarray | None:
        """Stresslets (N,3,3) at the next step, extrapolated from the last ones (constant step).

        Through 1 or 2 points: S0, or 2 S0 - S1.  Linear, not higher: on FE meshes the
        stresslets carry a discretisation jitter of ~0.3% as particles cross cells, which a
        quadratic amplifies (measured on the 40-sphere Couette cell of
        benchmarks/bench_fem_dynamics.py: guess errors 0.9% constant, 0.3-0.4% linear,
        0.2-0.6% quadratic), and the rigidity iteration then needs 2-3 CG steps instead of 4.
        """
        h = self.stresslet_history
        if h.shape[0] == 0:
            return self.stresslet
        return np.tensordot(EXTRAPOLATION[h.shape[0]], h, axes=1)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {
            "step": np.array(self.step), "time": np.array(self.time), "positions": self.positions,
            "displacement": self.displacement, "history": self.history, "offset": np.array(self.offset),
            "sampled": np.array(self.sampled), "jump": self.jump,
            "overlap_samples": np.array(self.overlap_samples), "min_gap": np.array(self.min_gap),
        }
        if self.stresslet is not None:
            out["stresslet"] = self.stresslet
        out["stresslet_history"] = self.stresslet_history
        return out

    @classmethod
    def from_arrays(cls, a: dict) -> "TrajectoryState":
        return cls(
            step=int(a["step"]), time=float(a["time"]), positions=np.array(a["positions"]),
            displacement=np.array(a["displacement"]), history=np.array(a["history"]),
            offset=float(a["offset"]), sampled=int(a.get("sampled", -1)),
            jump=np.array(a["jump"]) if "jump" in a else None,
            overlap_samples=int(a.get("overlap_samples", 0)), min_gap=float(a.get("min_gap", np.inf)),
            stresslet=np.array(a["stresslet"]) if "stresslet" in a else None,
            stresslet_history=np.array(a["stresslet_history"]) if "stresslet_history" in a else None,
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
    # each stage's stresslets start the next stage's rigidity iteration: they are closer than
    # the step's first ones
    k2, ev = _evaluate_anywhere(model, x + 0.5 * dt * k1, guess)
    k3, ev = _evaluate_anywhere(model, x + 0.5 * dt * k2, ev.mobility.stresslet)
    dom.advance(0.5 * dt)
    k4, _ = _evaluate_anywhere(model, x + dt * k3, ev.mobility.stresslet)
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
    state.stresslet_history = np.concatenate([state.stresslet[None], state.stresslet_history])[:2]
    state.step += 1
    state.time += dt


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
        ev = model.evaluate(state.positions, state.stresslet_guess)
        advance(model, state, dt, order, ev)
    return state
