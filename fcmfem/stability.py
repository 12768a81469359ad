"""Where the explicit time steppers stop being stable: the repulsion barrier's stiffness.

The FCM dynamics are first order, dx/dt = M F(x).  Near contact the barrier of eq 2-30 is the
stiffest part of F: linearised about a configuration, a perturbation obeys d(delta)/dt =
M J delta with J = dF/dx, whose eigenvalues lambda are real and negative (the barrier is a
central, conservative force, so J is symmetric; M is symmetric positive definite).  An explicit
scheme is stable when |lambda| dt lies inside its stability interval on the negative real axis:
2 (Euler), 1 (AB2), 6/11 (AB3), 3/10 (AB4; the thesis's scheme), 2.785 (RK4).

``barrier_rate`` estimates |lambda|_max cheaply: with the isolated-sphere mobility M = 1/(6 pi mu
a) per sphere it is an upper bound; dividing each pair's stiffness by the relative resistance FCM
gives the pair at its gap (table 2-5) brings in the pair's hydrodynamic interaction, which slows
its approach 2.7-fold at contact.  ``mobility_rate`` computes it with the backend's own many-body
mobility by power iteration (a few Stokes solves), which the dense suspensions need: there
the pair estimate is up to 2x optimistic (``benchmarks/stability_study.py`` measures both against
the observed limit, for phi = 0.1-0.4).  ``stable_time_step`` turns a rate into the largest stable
dt.  ``StabilityMonitor`` watches a
running integration: the estimated limit over its samples, the largest disturbance displacement
per step in radii, and non-finite velocities, which a run reports in its ``warnings`` or stops on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from .lubrication import fcm_pair_resistance
from .pairs import pairs_in_range

#: |lambda dt| at the edge of each scheme's stability interval on the negative real axis.
STABILITY_INTERVAL = {1: 2.0, 2: 1.0, 3: 6.0 / 11.0, 4: 0.3}

#: One step moving a sphere by more than this many radii is reported (resolved dynamics move a
#: sphere by a small fraction of its radius per step; the barrier's range is 0.1 radius).
MAX_STEP_RADII = 0.5


def barrier_jacobian(domain, positions: np.ndarray, radii: np.ndarray, force: float, range_radii: float,
                     pair_model: str | None = None):
    """J = dF/dx of the pair barrier (eq 2-30), a symmetric sparse (3N, 3N) matrix.

    For a pair at distance r < R_ref along the unit vector n (from j to i), with F(r) =
    F_ref (r/s) w^2, w = (R_ref^2 - r^2)/(R_ref^2 - s^2), the block K = F'(r) n n^T +
    (F/r)(I - n n^T) enters +K at (i,i), (j,j) and -K at (i,j), (j,i).

    ``pair_model`` ("monopole" or "dipole", table 2-5): divide the axial and transverse parts of
    K by the relative resistance FCM itself gives the pair at its gap, so that the isolated-
    sphere mobilities applied afterwards yield the pair's FCM relative mobility (the pair's
    hydrodynamic interaction, which slows its approach 2.7-fold (monopoles) or 4-fold
    (stresslets) at contact).  None: isolated spheres, an upper bound on the rate.
    """
    _, radii, i, j, d, r = pairs_in_range(domain, positions, radii, range_radii)
    n_dof = 3 * radii.size
    if i.size == 0:
        return scipy.sparse.csr_matrix((n_dof, n_dof))
    s = radii[i] + radii[j]
    r_ref = 0.5 * range_radii * s
    w = (r_ref**2 - r**2) / (r_ref**2 - s**2)
    f = force * w**2 * r / s
    df = force * (w**2 - 4.0 * r**2 * w / (r_ref**2 - s**2)) / s
    if pair_model is not None:
        axial, transverse = fcm_pair_resistance(np.maximum(2.0 * (r - s) / s, 0.0), pair_model)
        df, f = df / axial, f / transverse
    nn = d / r[:, None]
    outer = nn[:, :, None] * nn[:, None, :]
    k = df[:, None, None] * outer + (f / r)[:, None, None] * (np.eye(3) - outer)
    rows, cols, vals = [], [], []
    a, b = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    for p, q, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
        rows.append((3 * p[:, None, None] + a).ravel())
        cols.append((3 * q[:, None, None] + b).ravel())
        vals.append(sign * k.ravel())
    return scipy.sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                   shape=(n_dof, n_dof))


def barrier_rate(domain, positions: np.ndarray, radii, force: float, range_radii: float, viscosity: float,
                 pair_model: str | None = None) -> float:
    """Largest decay rate |lambda| of the barrier-driven motion.

    The most negative eigenvalue of D^(1/2) J D^(1/2), D = diag(1/(6 pi mu a_i)) (3N), J from
    ``barrier_jacobian`` (with ``pair_model``, each pair's stiffness over its FCM relative
    resistance); 0 when no pair is in range.  Without ``pair_model`` an upper bound.
    """
    positions = np.asarray(positions, dtype=float)
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (positions.shape[0],))
    jac = barrier_jacobian(domain, positions, radii, force, range_radii, pair_model)
    if jac.nnz == 0:
        return 0.0
    scale = np.repeat(1.0 / np.sqrt(6.0 * math.pi * viscosity * radii), 3)
    a = scipy.sparse.diags(scale) @ jac @ scipy.sparse.diags(scale)
    if a.shape[0] <= 300:
        return float(max(0.0, -np.linalg.eigvalsh(a.toarray())[0]))
    # Lanczos for the lowest eigenvalue; the Gershgorin bound if it does not converge
    try:
        lam = scipy.sparse.linalg.eigsh(a, k=1, which="SA", tol=1e-3, maxiter=2000, return_eigenvectors=False)
        return float(max(0.0, -lam[0]))
    except scipy.sparse.linalg.ArpackNoConvergence:
        return float(abs(a).sum(axis=1).max())


def mobility_rate(jacobian, mobility, start: np.ndarray | None = None, iterations: int = 40,
                  rtol: float = 1e-2) -> tuple[float, np.ndarray, int]:
    """Largest decay rate |lambda| of d(delta)/dt = M J delta with the backend's own mobility M.

    Power iteration on A = M J, whose eigenvalues are those of the symmetric M^(1/2) J M^(1/2);
    after x_k = M J x_(k-1) the Rayleigh quotient of that symmetric matrix is
    x_k^T J x_k / ((J x_(k-1))^T x_k), which needs no M^(-1/2) and converges at twice the rate
    of the iterate.  ``mobility`` maps forces (N,3) to velocities (N,3) (one Stokes solve);
    ``start`` (3N,) warm-starts from an earlier run's vector.  Returns |lambda|, the last iterate
    and the number of solves; stops when the quotient changes by less than ``rtol``.
    """
    n_dof = jacobian.shape[0]
    active = np.asarray(abs(jacobian).sum(axis=1)).ravel() > 0.0
    if not np.any(active):
        return 0.0, np.zeros(n_dof), 0
    if start is None or start.shape != (n_dof,) or not np.any(start[active]):
        # the same start on every MPI rank: backend solves are collective
        start = np.where(active, np.random.default_rng(0).normal(size=n_dof), 0.0)
    x = start / np.linalg.norm(start)
    rho_old, rho = 0.0, 0.0
    for k in range(1, iterations + 1):
        jx = jacobian @ x
        y = np.asarray(mobility(jx.reshape(-1, 3)), dtype=float).ravel()
        energy = float(jx @ y)  # (Jx)^T M (Jx) > 0
        if energy <= 0.0:
            return 0.0, x, k
        rho = float(y @ (jacobian @ y)) / energy
        x = y / np.linalg.norm(y)
        if k > 1 and abs(rho - rho_old) <= rtol * abs(rho):
            break
        rho_old = rho
    return max(0.0, -rho), x, k


def stable_time_step(rate: float, order: int) -> float:
    """Largest stable dt of the Adams-Bashforth scheme of this order for a decay rate ``rate``."""
    return math.inf if rate <= 0.0 else STABILITY_INTERVAL[order] / rate


class UnstableRun(RuntimeError):
    """Velocities stopped being finite: the integration diverged."""


#: The pair estimate is refined with the backend's mobility when dt exceeds this fraction of it
#: (the study finds the measured limit at 0.5-1.25 of the pair estimate).
REFINE_ABOVE = 0.4


@dataclass
class StabilityMonitor:
    """What a dynamic run learns about its own time step, checkpointed with it.

    At every sample ``sample`` evaluates the barrier's rate with the FCM pair mobility
    (``barrier_rate``, cheap) and, where dt comes within ``REFINE_ABOVE`` of that limit and a
    mobility is given, with the backend's own many-body mobility (``mobility_rate``, a few
    solves, warm-started sample to sample); it keeps the largest.  At every step ``step`` checks
    the disturbance velocity: non-finite raises ``UnstableRun``, a step moving a sphere by more
    than ``MAX_STEP_RADII`` radii relative to the imposed flow is counted.
    """

    dt: float
    order: int
    pair_model: str | None = None
    max_rate: float = 0.0
    max_rate_time: float = 0.0
    max_step_radii: float = 0.0
    large_steps: int = 0
    refined: int = 0
    solves: int = 0
    vector: np.ndarray | None = None

    def sample(self, domain, positions: np.ndarray, radii: np.ndarray, repulsion: dict | None, viscosity: float,
               time: float, mobility=None, refine_above: float = REFINE_ABOVE) -> float:
        """Update the limit at this configuration; returns its rate (0 without a barrier in range).

        mobility: forces (N,3) -> velocities (N,3) of the Stokes backend, or None (pair estimate only).
        """
        if repulsion is None or positions.shape[0] < 2:
            return 0.0
        radii = np.broadcast_to(np.asarray(radii, dtype=float), (positions.shape[0],))
        rate = barrier_rate(domain, positions, radii, repulsion["force"], repulsion["range"], viscosity,
                            self.pair_model)
        if mobility is not None and self.dt > refine_above * stable_time_step(rate, self.order):
            jac = barrier_jacobian(domain, positions, radii, repulsion["force"], repulsion["range"])
            rate, self.vector, used = mobility_rate(jac, mobility, self.vector)
            self.refined += 1
            self.solves += used
        if rate > self.max_rate:
            self.max_rate, self.max_rate_time = rate, time
        return rate

    def step(self, step: int, disturbance: np.ndarray, radii: np.ndarray) -> None:
        """disturbance (N,3): the evaluated velocity minus the imposed flow at the particles."""
        if not np.all(np.isfinite(disturbance)):
            raise UnstableRun(f"the integration diverged at step {step} (non-finite velocities); time.dt = "
                              f"{self.dt:g} is beyond the stability limit: lower it")
        moved = float(np.max(np.linalg.norm(disturbance, axis=1) / radii)) * self.dt if disturbance.size else 0.0
        self.max_step_radii = max(self.max_step_radii, moved)
        if moved > MAX_STEP_RADII:
            self.large_steps += 1

    @property
    def method(self) -> str:
        """How the limit was estimated: with the backend's mobility at some sample, or pairs only."""
        return "many-body FCM mobility" if self.refined else "FCM pair mobility"

    @property
    def limit(self) -> float:
        """Estimated largest stable dt over the samples so far (inf without a barrier in range)."""
        return stable_time_step(self.max_rate, self.order)

    def warnings(self) -> list[str]:
        out = []
        if self.dt > self.limit:
            out.append(f"time.dt = {self.dt:.4g} exceeds the linear stability limit {self.limit:.3g} of AB{self.order} "
                       f"with the repulsion barrier at the stiffest sampled configuration (|lambda| = "
                       f"{self.max_rate:.3g} at t = {self.max_rate_time:.4g}, {self.method}): the closest pairs may "
                       "oscillate into each other (in benchmarks/stability_study.py overlaps deepen from 1.25-2 "
                       "times this limit); lower time.dt")
        if self.large_steps:
            out.append(f"{self.large_steps} steps moved a sphere by more than {MAX_STEP_RADII} radii relative to the "
                       f"imposed flow (largest {self.max_step_radii:.2f}): time.dt = {self.dt:g} does not resolve "
                       "the motion; lower it")
        return out

    def report(self) -> dict:
        """For results.json's solver section."""
        return {"stability_limit_dt": None if math.isinf(self.limit) else self.limit,
                "stability_limit_method": self.method if self.max_rate > 0.0 else None,
                "stability_refined_samples": self.refined, "stability_solves": self.solves,
                "max_step_radii": self.max_step_radii}

    def arrays(self) -> dict[str, np.ndarray]:
        return {"max_rate": np.array(self.max_rate), "max_rate_time": np.array(self.max_rate_time),
                "max_step_radii": np.array(self.max_step_radii), "large_steps": np.array(self.large_steps),
                "refined": np.array(self.refined), "solves": np.array(self.solves)}

    def restore(self, a: dict) -> None:
        self.max_rate = float(a.get("max_rate", 0.0))
        self.max_rate_time = float(a.get("max_rate_time", 0.0))
        self.max_step_radii = float(a.get("max_step_radii", 0.0))
        self.large_steps = int(a.get("large_steps", 0))
        self.refined = int(a.get("refined", 0))
        self.solves = int(a.get("solves", 0))
