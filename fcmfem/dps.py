"""Discrete Particle Simulation (DPS) of inertial spheres in a linear shear flow (thesis chapter 3).

Model
-----
Each sphere feels only the Stokes drag of the undisturbed flow u = gamma (y - Ly/2) e_x
(eqs 3-5, 3-39)::

    dv/dt = -(v - u(x)) / tau_p,        dx/dt = v,

and collides with the others as a smooth hard sphere with normal restitution e (eq 3-40).
Domains: ``particles.PeriodicBox`` (Lees-Edwards images) or ``particles.CouetteSlab`` (walls at
y = 0 and y = Ly moving with the flow; particle-wall collisions reverse the normal velocity
with restitution ``wall_restitution``; the walls are frictionless, so the tangential velocity
relative to the wall is kept).

Exact flights
-------------
The drag ODE is linear, so between collisions it is solved in closed form.  With
E = exp(-t/tau_p), s1 = tau_p (1 - E), the slip w = v_x - u(y) and c = Ly/2::

    y(t)   = y0 + v_y0 s1,                       v_y(t) = v_y0 E         (z alike)
    w(t)   = E (w0 - gamma v_y0 t)
    x(t)   = x0 + gamma [(y0 - c) t + v_y0 t^2 phi2] + w0 s1 - gamma v_y0 t^2 psi
    v_x(t) = gamma (y(t) - c) + w(t)

with phi2 = (h - 1 + e^-h)/h^2 and psi = (1 - e^-h - h e^-h)/h^2, h = t/tau_p, evaluated by
series for small h so that tau_p -> infinity (no drag) is exact free flight.  The relative
position of two spheres of one tau_p obeys the same ODE with c = 0, also across Lees-Edwards
images; with tau_p per sphere (``dps_species``) two that differ are followed on their own flights.

Collisions without misses
-------------------------
Within each time step the spheres are advanced event by event.  For every candidate pair the
first contact time is the first root of f(t) = |r(t)|^2 - (a_i + a_j)^2, found by conservative
advancement: over the step, f'' >= -2 R A with R and A bounds on |r| and |r''| that follow from
the closed form, so f(t + d) >= f + f' d - R A d^2 and the first root of that lower bound is a
safe step towards the first root of f (quadratically convergent, never past it).  A collision
changes the partners' velocities only; their future contacts are predicted again and the
queue (a binary heap, with stale entries rejected by per-particle collision counters) goes on.
Candidates come from per-sphere Verlet lists at cutoff 2 max(a) + skin (``dps_lists``): each
sphere carries a bound on its own peculiar path since its list was made, only the spheres whose
bound nears half the skin are re-listed before a step, and a step after which a pair could
have come from beyond the skin (the two largest bounds plus the relative shear motion reach the
skin) is redone with the offenders re-listed, so the lists never change the trajectory.
Binary collisions at contact are the thesis's hard-sphere model; nothing overlaps at the end
of a step.

Thesis misprint: eq 3-40 as printed moves the spheres towards each other.  From momentum
conservation and g'.k = -e g.k (g = v_B - v_A, k from A to B, g.k < 0 on impact) the rebound is
v_A' = v_A + (1+e)/2 (g.k) k, v_B' = v_B - (1+e)/2 (g.k) k (equal masses; reduced mass in general).

Statistics (section 3.4)
------------------------
T_ij = <v''_i v''_j> - <v''_i><v''_j> with v'' = v - u(x) (eq 3-45), granular temperature
T = T_ii/3, kinetic stress rho_p phi T_ij (eq 3-30), collisional stress
theta_ij = (1/(V t)) sum_collisions r_i J_j with r the centre-to-centre vector at contact and J
the impulse on the partner (eq 3-46, positive in compression), collision frequency per particle
2 N_c/(N t) = 1/tau_c, self-diffusivities D22, D33 from the mean-square displacement (eq 3-96)
and velocity PDFs f(v''_i/sqrt(T_ii)) (fig 3-8).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time as _time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import dps_species, restitution, theory
from .domains import Domain, PeriodicBox, reduce_offset
from .dps_kernels import step_kernel
from .encounters import count_repeats, repeat_window
from .dps_lists import VerletLists
from .dps_stats import PDF_EDGES, repeat_warning, sample, statistics
from .particles import Particles, overlaps
from .placement import random_positions
from .stats import covariance, granular_temperature, velocity_fluctuations

logger = logging.getLogger(__name__)




# ----------------------------------------------------------------------------------------
# Configuration, state, result
# ----------------------------------------------------------------------------------------
#: Impacts slower than ELASTIC_FRACTION (1 - e) times the shear (or drag) velocity scale times
#: the radius are elastic (``DPSConfig.elastic_speed``, the TC model).  It stops the inelastic
#: collapse of e -> 0 (measured at phi = 0.2, St = 2, e = 0: 382,000 collisions in the first step
#: without it, a pair pressed together by the shear touching again at ever smaller intervals);
#: with (1 - e) it vanishes for elastic spheres, and at e = 0.9 it touches impacts below
#: 1e-3 gamma a, whose energy is far below the statistical error of the runs here.
ELASTIC_FRACTION = 1e-2
#: The smallest restitution the event-driven collisions run with (``simulate``; ``restitution``).
MIN_EVENT_RESTITUTION = restitution.MIN_EVENT_RESTITUTION


@dataclass
class DPSConfig:
    """Parameters of a DPS run.

    relaxation_time:  tau_p of the drag (eq 3-4) of every sphere, or of species 0 when
                      relaxation_times is given; math.inf for no drag (a granular gas, whose masses
                      (4/3) pi a^3 rho_p enter the collisions only)
    relaxation_times: (N,) tau_p of each sphere (``dps_species``), or None
    restitution:      normal restitution e of particle-particle collisions, 0 < e <= 1 (eq 3-40)
    wall_restitution: restitution of particle-wall collisions (Couette); None means ``restitution``
    dt:               time step; None chooses min(tau_p, tau_c, 1/gamma)/steps_per_time_scale (section 3.4)
    steps_per_time_scale: the divisor of that rule.  The thesis needs 50 for its Adams-Bashforth
                      flights and retroactive detection; here flights and contacts are exact, so
                      dt only sets the sampling interval and the neighbour-list cadence, and 10
                      is cheaper (benchmarks/bench_dps.py)
    particle_density: rho_p, sets the masses (4/3) pi a^3 rho_p that weigh the stresses
    warmup:           time before statistics start to accumulate (the time series starts at once)
    skin:             Verlet-list skin in units of the largest radius
    neighbour_search: "cells" (Verlet list from the cell list) or "all" (all N(N-1)/2 pairs, for tests)
    record_collisions: keep the log of every collision (time, i, j; j = -1/-2 lower/upper wall)
    elastic_speed:    impacts slower than this rebound elastically (TC model, against inelastic
                      collapse); None: ELASTIC_FRACTION (1 - e) max(|shear_rate|, 1/tau_p) times
                      the mean radius (max(|shear_rate|, 1/tau_p) times ELASTIC_FRACTION a with
                      the impact law, whose e falls to 0 with the impact speed)
    impact_beta:      beta of the impact-velocity restitution e = restitution exp(-beta/St_imp)
                      (eq 3-100, ``fcmfem.restitution``: ``restitution`` is then e_max, for
                      particles and walls); 0: constant restitution
    viscosity:        the fluid's mu, which sets the impact law's speed scale; None: the mu that
                      tau_p and the mean radius imply (2 rho_p a^2 / 9 tau_p, one species)
    """

    relaxation_time: float
    restitution: float = 1.0
    wall_restitution: float | None = None
    dt: float | None = None
    steps_per_time_scale: float = 10.0
    particle_density: float = 1.0
    warmup: float = 0.0
    skin: float = 1.0
    neighbour_search: str = "cells"
    record_collisions: bool = False
    elastic_speed: float | None = None
    relaxation_times: np.ndarray | None = None
    impact_beta: float = 0.0
    viscosity: float | None = None

    def __post_init__(self) -> None:
        if not self.relaxation_time > 0.0:
            raise ValueError(f"relaxation_time must be > 0 (math.inf for no drag), got {self.relaxation_time}")
        for name in ("restitution", "wall_restitution"):
            e = getattr(self, name)
            if e is not None and not 0.0 <= e <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {e}")
        if self.dt is not None and not (math.isfinite(self.dt) and self.dt > 0.0):
            raise ValueError(f"dt must be a positive number, got {self.dt}")
        if self.neighbour_search not in ("cells", "all"):
            raise ValueError(f"neighbour_search must be 'cells' or 'all', got {self.neighbour_search!r}")
        if not self.skin > 0.0:
            raise ValueError(f"skin must be > 0, got {self.skin}")
        if not (math.isfinite(self.impact_beta) and self.impact_beta >= 0.0):
            raise ValueError(f"impact_beta must be a number >= 0, got {self.impact_beta}")

    @property
    def e_wall(self) -> float:
        """Restitution used at the walls."""
        return self.restitution if self.wall_restitution is None else self.wall_restitution


def config_from_parameters(
    shear_rate: float,
    stokes_number: float | None = None,
    relaxation_time: float | None = None,
    restitution: float = 1.0,
    dt: float | None = None,
) -> DPSConfig:
    """DPSConfig from scene parameters: St = shear_rate tau_p (eq 3-3) or tau_p directly.

    Raises ValueError with the reason when the combination is not meaningful.
    """
    if (stokes_number is None) == (relaxation_time is None):
        raise ValueError("dps: give exactly one of stokes_number (St = shear_rate * tau_p) or relaxation_time")
    if stokes_number is not None:
        if shear_rate == 0.0:
            raise ValueError("dps: stokes_number needs a nonzero shear_rate (St = shear_rate * tau_p); "
                             "give relaxation_time for a quiescent fluid")
        if not stokes_number > 0.0:
            raise ValueError(f"dps: stokes_number must be > 0, got {stokes_number}")
        tau = stokes_number / abs(shear_rate)
    else:
        if not relaxation_time > 0.0:
            raise ValueError(f"dps: relaxation_time must be > 0 (inf for no drag), got {relaxation_time}")
        tau = float(relaxation_time)
    if not 0.0 <= restitution <= 1.0:
        raise ValueError(f"dps: restitution must lie in [0, 1], got {restitution}")
    if dt is not None and not dt > 0.0:
        raise ValueError(f"dps: dt must be > 0, got {dt}")
    return DPSConfig(relaxation_time=tau, restitution=restitution, dt=dt)


def particle_density_from_relaxation_time(relaxation_time: float, viscosity: float, radius: float) -> float:
    """rho_p = 9 mu tau_p / (2 a^2), from tau_p = m_p/(6 pi mu a) (eq 3-4)."""
    return 4.5 * viscosity * relaxation_time / radius**2


def initial_velocities(domain: Domain, positions: np.ndarray, temperature: float, seed: int = 0) -> np.ndarray:
    """Velocities (N,3): local fluid velocity plus a Maxwellian fluctuation of variance ``temperature``."""
    rng = np.random.default_rng(seed)
    pos = np.asarray(positions, dtype=float)
    return domain.background_velocity(pos) + math.sqrt(temperature) * rng.standard_normal(pos.shape)


@dataclass
class DPSState:
    """Everything a run needs to continue exactly where it stopped.

    positions (N,3), velocities (N,3): wrapped into the primary cell
    time, step, offset: clock, step count, Lees-Edwards image offset (0 in a Couette slab)
    dt, skin: the time step and the current Verlet skin (absolute length)
    n_collisions, n_wall_collisions: totals since the start
    stats_*: accumulators since statistics began (stats_started False during the warmup)
    displacement (N,3): unwrapped displacement since statistics began (for the MSD); nonaffine (N,) its x
    part relative to the fluid, stats_species (S,12), series_dispersion (K,S,4): ``dps_diffusion``
    series_t, series_T (K,), series_msd (K,3): time series at every sample
    """

    positions: np.ndarray
    velocities: np.ndarray
    dt: float
    skin: float
    time: float = 0.0
    step: int = 0
    offset: float = 0.0
    n_collisions: int = 0
    n_wall_collisions: int = 0
    stats_started: bool = False
    stats_t0: float = 0.0
    stats_samples: int = 0
    stats_collisions: int = 0
    stats_repeat_collisions: int = 0
    stats_wall_collisions: int = 0
    stats_sum_v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    stats_sum_vv: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    stats_sum_mvv: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    stats_sum_mv: np.ndarray = field(default_factory=lambda: np.zeros(3))
    stats_virial: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    stats_wall_impulse: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))
    stats_pdf: np.ndarray = field(default_factory=lambda: np.zeros((3, PDF_EDGES.size - 1)))
    # restitutions applied (``dps_kernels.impact_restitution``): pairs, walls
    stats_restitution: np.ndarray = field(default_factory=lambda: np.zeros((2, 4)))
    stats_restitution_hist: np.ndarray = field(
        default_factory=lambda: np.zeros((2, restitution.HISTOGRAM_EDGES.size - 1)))
    displacement: np.ndarray | None = None
    nonaffine: np.ndarray | None = None
    stats_species: np.ndarray = field(default_factory=lambda: np.zeros((0, 12)))
    series_dispersion: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 4)))
    series_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    series_T: np.ndarray = field(default_factory=lambda: np.zeros(0))
    series_msd: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    series_msd_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # the pairs that collided within the last repeat window: their keys i * N + j and times
    recent_keys: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    recent_times: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        if self.displacement is None:
            self.displacement = np.zeros_like(self.positions)
        if self.nonaffine is None:
            self.nonaffine = np.zeros(self.positions.shape[0])

    def recent_pairs(self) -> dict[int, float]:
        """{pair key: last collision time} of the pairs that collided recently (``count_repeats``),
        kept as a dict while the run goes on and as ``recent_keys`` / ``recent_times`` on disk."""
        cache = self.__dict__.get("_recent")
        if cache is None:
            cache = dict(zip(self.recent_keys.tolist(), self.recent_times.tolist()))
            self.__dict__["_recent"] = cache
        return cache

    def to_dict(self) -> dict[str, np.ndarray]:
        """All fields as numpy arrays (for ``np.savez``)."""
        cache = self.__dict__.get("_recent")
        if cache is not None:
            self.recent_keys = np.fromiter(cache.keys(), dtype=np.int64, count=len(cache))
            self.recent_times = np.fromiter(cache.values(), dtype=float, count=len(cache))
        return {f.name: np.asarray(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data) -> "DPSState":
        """Inverse of ``to_dict`` (accepts an ``np.load`` result)."""
        kw = {}
        names = set(data.files) if hasattr(data, "files") else set(data)
        for f in dataclasses.fields(cls):
            if f.name not in names:
                continue  # a checkpoint older than the field: its default
            v = np.asarray(data[f.name])
            if v.ndim == 0:
                v = v.item()
            else:
                v = np.array(v)
            kw[f.name] = v
        kw["step"] = int(kw["step"])
        kw["n_collisions"] = int(kw["n_collisions"])
        kw["n_wall_collisions"] = int(kw["n_wall_collisions"])
        kw["stats_started"] = bool(kw["stats_started"])
        if "stats_repeat_collisions" in kw:
            kw["stats_repeat_collisions"] = int(kw["stats_repeat_collisions"])
        return cls(**kw)

    def save(self, path) -> None:
        """Write the state to an .npz file."""
        np.savez(path, **self.to_dict())

    @classmethod
    def load(cls, path) -> "DPSState":
        """Read a state written by ``save``."""
        with np.load(path) as data:
            return cls.from_dict(data)


@dataclass
class DPSResult:
    """Outcome of ``simulate``.

    state:      the final DPSState (pass it back to ``simulate`` to continue)
    statistics: the docs/contract.md statistics (numpy arrays, floats, None)
    timing:     wall_s, steps, particle_steps_per_s, rebuilds (full list builds), relisted (spheres
                re-listed one by one), redone_steps
    warnings:   what the run noticed about its own validity
    collision_log: dict t (K,), i (K,), j (K,) when config.record_collisions, else None
    """

    state: DPSState
    statistics: dict
    timing: dict
    warnings: list[str]
    collision_log: dict | None = None


# ----------------------------------------------------------------------------------------
# Time step choice
# ----------------------------------------------------------------------------------------
def choose_time_step(domain: Domain, radii: np.ndarray, config: DPSConfig, temperature: float = 0.0) -> float:
    """dt = min(tau_p, tau_c)/steps_per_time_scale (section 3.4), tau_c from eq 3-43.

    The agitation in tau_c is the larger of the ignited (eq 3-35/3-37) and quenched (eq 3-52)
    predictions under shear, and at least ``temperature`` (e.g. the initial one).
    """
    if config.dt is not None:
        return float(config.dt)
    a = float(np.mean(radii))
    phi = float(np.sum(4.0 / 3.0 * np.pi * radii**3) / domain.volume())
    gam = abs(domain.shear_rate)
    tau = dps_species.shortest_relaxation_time(config)
    T = float(temperature)
    if gam > 0.0 and phi > 0.0:
        St = gam * tau if math.isfinite(tau) else 1e6
        try:
            if config.restitution < 1.0:
                T_ig = theory.inelastic_temperature(St, phi, config.restitution)
            else:
                T_ig = theory.ignited_temperature(St, phi)
        except (IndexError, ValueError, FloatingPointError):
            T_ig = 0.0
        T = max(T, T_ig * (gam * a) ** 2, theory.quenched_temperature(St, phi) * (gam * a) ** 2)
    scales = [tau] if math.isfinite(tau) else []
    if T > 0.0 and phi > 0.0:
        scales.append(theory.collision_time(T, phi, a))
    if gam > 0.0:
        # the Lees-Edwards images move gamma Ly per unit time: keep them resolved too
        scales.append(1.0 / gam)
    if not scales:
        raise ValueError("dps: cannot choose dt (no drag, no shear, no agitation): give dt")
    return min(scales) / config.steps_per_time_scale


def initial_state(domain: Domain, particles: Particles, config: DPSConfig) -> DPSState:
    """State at t = 0: wrapped positions; velocities given, or the local fluid velocity (thesis 3.4)."""
    vel = (particles.velocities if particles.velocities is not None
           else domain.background_velocity(particles.positions))
    pos, vel = domain.wrap(particles.positions, vel)
    touching = overlaps(domain, pos, particles.radii, tol=1e-9 * float(particles.radii.max()))
    if touching:
        i, j, gap = touching[0]
        raise ValueError(f"dps: {len(touching)} overlapping pairs at the start (e.g. {i}, {j}, gap {gap:.3g}); "
                         "hard spheres must start apart")
    T0 = granular_temperature(covariance(velocity_fluctuations(domain, pos, vel))) if pos.shape[0] else 0.0
    dt = choose_time_step(domain, particles.radii, config, T0)
    return DPSState(positions=np.ascontiguousarray(pos), velocities=np.ascontiguousarray(vel), dt=dt,
                    skin=config.skin * float(particles.radii.max()), offset=float(domain.offset))


def simulate(
    domain: Domain,
    particles: Particles,
    config: DPSConfig,
    steps: int,
    sample_every: int,
    state: DPSState | None = None,
    on_sample: Callable[[DPSState, dict], None] | None = None,
) -> DPSResult:
    """Run the DPS up to step number ``steps`` (total, so a resumed state continues to it).

    domain: PeriodicBox or CouetteSlab (its shear_rate sets u; its offset the initial LE shift)
    particles: radii (and initial positions/velocities when ``state`` is None)
    sample_every: steps between statistics samples (a sample is also taken at step 0)
    state: a DPSState from an earlier run (its own dt is kept), or None to start afresh
    on_sample(state, sample): called after each sample, e.g. to checkpoint ``state.to_dict()``;
        sample = {"t", "granular_temperature", "collisions"}
    Returns a DPSResult; ``state`` is continued in place when given.
    """
    if sample_every < 1:
        raise ValueError(f"sample_every must be >= 1, got {sample_every}")
    radii = np.ascontiguousarray(particles.radii, dtype=float)
    masses = 4.0 / 3.0 * np.pi * radii**3 * config.particle_density
    if state is None:
        state = initial_state(domain, particles, config)
    if state.positions.shape != (radii.size, 3):
        raise ValueError("state and particles disagree on the number of particles")
    inv_tau = dps_species.inverse_relaxation_times(config, radii.size)
    gam = float(domain.shear_rate)
    lx, ly, lz = (float(s) for s in domain.size)
    walls = bool(domain.walls)
    lists = VerletLists(domain, radii, config.neighbour_search)
    log_t, log_i, log_j = np.empty(256), np.empty(256, dtype=np.int64), np.empty(256, dtype=np.int64)
    logs: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    warnings: list[str] = []
    e_pp, e_pw = config.restitution, config.e_wall
    if min(e_pp, e_pw) < MIN_EVENT_RESTITUTION:
        # e = 0 leaves a pair exactly at rest relative to each other at contact, a degenerate
        # event the search re-finds without end; 1e-3 is indistinguishable in the statistics
        # (measured at phi = 0.2, St = 2: T = 0.0243, 0.0238, 0.0254 for e = 0.001, 0.05, 0.2)
        warnings.append(f"restitution {min(e_pp, e_pw):g} is run as {MIN_EVENT_RESTITUTION:g}: an event-driven "
                        "collision cannot leave a pair exactly at rest in contact")
        e_pp, e_pw = max(e_pp, MIN_EVENT_RESTITUTION), max(e_pw, MIN_EVENT_RESTITUTION)
    redone = 0
    max_events = 1000 * max(radii.size, 10)
    v_el = config.elastic_speed
    if v_el is None:
        loss = 1.0 if config.impact_beta > 0.0 else 1.0 - config.restitution
        v_el = ELASTIC_FRACTION * loss * max(abs(gam), float(inv_tau.max())) * float(radii.mean())
    # 6 pi mu beta of the impact law (eq 3-100)
    mu = (config.viscosity if config.viscosity is not None
          else restitution.implied_viscosity(config.particle_density, float(radii.mean()), config.relaxation_time))
    beta_visc = 6.0 * math.pi * config.impact_beta * mu
    t_start = _time.perf_counter()
    steps0 = state.step
    if state.step == 0 and state.series_t.size == 0:
        _notify(on_sample, state, sample(state, domain, masses, config, particles.species))
    lists.build(state.positions, state.offset, state.time, state.skin)
    while state.step < steps:
        lists.refresh(state.positions, state.velocities, state.offset, state.time, state.dt)
        backup = (state.positions.copy(), state.velocities.copy(), state.displacement.copy(), lists.path.copy())
        while True:
            virial = np.zeros((3, 3))
            wall_imp = np.zeros((2, 3))
            rest_acc = np.zeros(state.stats_restitution.shape)
            rest_hist = np.zeros(state.stats_restitution_hist.shape)
            ncoll, nwall, log_t, log_i, log_j, nlog, status = step_kernel(
                state.positions, state.velocities, radii, masses, lists.nb, lists.count,
                state.dt, inv_tau, gam, lx, ly, lz, state.offset, walls, e_pp, e_pw, v_el,
                lists.path, state.displacement, state.nonaffine, virial, wall_imp, log_t, log_i, log_j,
                True, max_events, beta_visc, rest_acc, rest_hist)
            if status != 0:
                raise RuntimeError(
                    f"dps: more than {max_events} collisions in step {state.step}: a pair collides again and again "
                    "in finite time (inelastic collapse: with e < 1, or at low St even with e = 1, where the drag "
                    "damps each rebound of a pair the shear presses together; benchmarks/stability_study.py part 3 "
                    "finds it at St <= 0.2 for phi = 0.02-0.1); the hard-sphere DPS cannot continue: raise St or e")
            offset_end = reduce_offset(state.offset + gam * ly * state.dt, lx) if not walls else 0.0
            if lists.step_is_safe(state.positions, offset_end, state.time + state.dt, state.dt, backup[3]):
                break
            # a contact may have come from outside the lists: redo the step with the offenders re-listed
            redone += 1
            offenders = lists.offenders(state.time + state.dt, state.time)
            for array, saved in zip((state.positions, state.velocities, state.displacement, lists.path), backup):
                np.copyto(array, saved)
            if offenders.size:
                lists.relist_at(state.positions, state.offset, state.time, offenders)
            else:
                state.skin *= 2.0
                logger.info("dps: skin raised to %g (one step moves more than the old skin)", state.skin)
                lists.build(state.positions, state.offset, state.time, state.skin)
        state.step += 1
        state.time = state.step * state.dt
        state.offset = reduce_offset(state.offset + gam * ly * state.dt, lx) if not walls else 0.0
        state.n_collisions += int(ncoll)
        state.n_wall_collisions += int(nwall)
        repeats = count_repeats(state, (state.step - 1) * state.dt + log_t[:nlog], log_i[:nlog], log_j[:nlog],
                                radii.size, repeat_window(domain, config))
        if state.stats_started:
            state.stats_repeat_collisions += repeats
            state.stats_collisions += int(ncoll)
            state.stats_wall_collisions += int(nwall)
            state.stats_virial += virial
            state.stats_wall_impulse += wall_imp
            state.stats_restitution += rest_acc
            state.stats_restitution_hist += rest_hist
        if config.record_collisions and nlog:
            logs.append(((state.step - 1) * state.dt + log_t[:nlog], log_i[:nlog].copy(), log_j[:nlog].copy()))
        if state.step % sample_every == 0:
            _notify(on_sample, state, sample(state, domain, masses, config, particles.species))
    wall = _time.perf_counter() - t_start
    done = state.step - steps0
    stats = statistics(state, domain, radii, config, particles.species)
    if stats["D22"] is None and state.stats_samples > 0:
        warnings.append("D22/D33: the mean-square displacement is not yet diffusive; run longer")
    if gam != 0.0 and isinstance(domain, PeriodicBox) and stats.get("collision_time"):
        # eq 3-44: a particle should collide many times before crossing the box
        T = stats["granular_temperature"]
        if T > 0 and stats["collision_time"] > 0.1 * ly / math.sqrt(T):
            warnings.append("eq 3-44: collision time not << Ly/sqrt(T); Lees-Edwards crossings may add agitation")
    warnings += repeat_warning(stats)
    timing = {"wall_s": wall, "steps": done, "particle_steps_per_s": done * radii.size / wall if wall > 0 else None,
              "rebuilds": lists.builds, "relisted": lists.relisted, "redone_steps": redone,
              "dt": state.dt}
    log = None
    if config.record_collisions:
        if logs:
            log = {"t": np.concatenate([l[0] for l in logs]), "i": np.concatenate([l[1] for l in logs]),
                   "j": np.concatenate([l[2] for l in logs])}
        else:
            log = {"t": np.zeros(0), "i": np.zeros(0, dtype=np.int64), "j": np.zeros(0, dtype=np.int64)}
    logger.info("dps: %d steps of %d spheres in %.2f s (%d collisions, %d list builds, %d spheres re-listed, "
                "%d steps redone)", done, radii.size, wall, state.n_collisions, lists.builds, lists.relisted, redone)
    return DPSResult(state=state, statistics=stats, timing=timing, warnings=warnings, collision_log=log)


def sheared_random_suspension(n: int, phi: float, stokes_number: float, restitution: float = 1.0,
                              warmup: float = 0.0, strain: float = 10.0, seed: int = 1,
                              sample_strain: float = 0.25, impact_beta: float = 0.0) -> DPSResult:
    """n spheres (a = 1, gamma = 1) at random positions and volume fraction phi in a cube with
    Lees-Edwards images, started on the streamlines, run for ``warmup`` + ``strain`` strain units
    (statistics after the warm-up) and sampled every ``sample_strain``: the set-up of the
    kinetic-theory studies and tests (``impact_beta``: ``DPSConfig.impact_beta``)."""
    side = (n * 4.0 / 3.0 * math.pi / phi) ** (1.0 / 3.0)
    box = PeriodicBox(size=[side] * 3, shear_rate=1.0)
    particles = Particles(random_positions(box, np.ones(n), seed=seed), np.ones(n))
    cfg = config_from_parameters(1.0, stokes_number=stokes_number, restitution=restitution)
    cfg.warmup = float(warmup)
    cfg.impact_beta = float(impact_beta)
    state = initial_state(box, particles, cfg)
    return simulate(box, particles, cfg, steps=int((warmup + strain) / state.dt),
                    sample_every=max(1, int(sample_strain / state.dt)), state=state)


def _notify(on_sample, state: DPSState, T_now: float) -> None:
    if on_sample is not None:
        on_sample(state, {"t": state.time, "granular_temperature": T_now, "collisions": state.n_collisions})
