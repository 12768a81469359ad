"""The FCM mobility problem, independent of how the Stokes equations are solved.

Given particle positions, external forces and torques and the background shear, find the
translational velocities V, rotation rates Omega and stresslets S (thesis section 2-1):

    u = u_inf + u'[F, G],          u_inf = shear_rate * (y - Ly/2) e_x,
    V = <u>_Delta,  Omega = (1/2)<curl u>_Delta',  E = <e(u)>_Delta' = 0   (eq 2-11).

The rigidity condition E = 0 is linear in the stresslets.  In the orthonormal basis of
symmetric traceless tensors (``forcing.TRACELESS_BASIS``) the map c -> -E[S(c)] is symmetric
positive definite (it is minus the dipole block of the symmetric FCM mobility, whose
dissipation -S:E is positive), so it is solved by conjugate gradients whose matrix-vector
product is one Stokes solve.

Any object implementing :class:`StokesBackend` can be used: ``fem.FEMBackend`` (finite
elements, periodic or wall-bounded) or ``spectral.SpectralBackend`` (FFT, periodic).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from . import defaults
from .forcing import Moments, dipole_tensor, from_traceless5, to_traceless5

log = logging.getLogger(__name__)


class StokesBackend(Protocol):
    """A solver of the FCM disturbance flow u' forced by Gaussian particles.

    ``solve`` spreads the monopoles (N,3) and dipoles G (N,3,3) of particles at ``positions``
    (N,3) with ``radii`` (N,), solves Stokes with viscosity given at construction (periodic:
    zero mean velocity, mean force density removed; Couette: u' = 0 on the walls) and
    filters the disturbance back.  The background flow is *not* included.
    """

    def solve(
        self,
        positions: np.ndarray,
        radii: np.ndarray,
        force: np.ndarray | None,
        dipole: np.ndarray | None,
        want_strain: bool = True,
    ) -> Moments: ...

    def report(self) -> dict:
        """Solver description for results.json: backend, size, dofs, iterations, residual."""
        ...

    def warnings(self, positions: np.ndarray, radii: np.ndarray) -> list[str]:
        """Accuracy warnings for this configuration (under-resolution, walls cutting envelopes)."""
        ...


@dataclass
class ShearFlow:
    """Background simple shear u_inf = rate * (y - y0) e_x, y0 the mid-plane."""

    rate: float = 0.0
    y0: float = 0.0

    @classmethod
    def of_domain(cls, domain) -> "ShearFlow":
        """The background of a ``domains`` box: its shear rate about the mid-plane y0 = Ly/2."""
        return cls(domain.shear_rate, 0.5 * domain.size[1])

    def moments(self, positions: np.ndarray) -> Moments:
        """Exact filtered background at particle centres: linear flows are filtered exactly."""
        n = positions.shape[0]
        vel = np.zeros((n, 3))
        vel[:, 0] = self.rate * (positions[:, 1] - self.y0)
        omega = np.zeros((n, 3))
        omega[:, 2] = -0.5 * self.rate
        strain = np.zeros((n, 3, 3))
        strain[:, 0, 1] = strain[:, 1, 0] = 0.5 * self.rate
        return Moments(vel, omega, strain)


@dataclass
class MobilityResult:
    """Particle motion of one mobility solve.

    Attributes:
        velocity: (N,3) total translational velocity (background + disturbance).
        angular_velocity: (N,3) total rotation rate.
        stresslet: (N,3,3) stresslets S (zeros unless the dipole model is "stresslet").
        strain: (N,3,3) residual filtered strain rate of the final flow (about 0 when rigid).
        solves: number of Stokes solves performed.
        iterations: rigidity (CG) iterations.
        residual: final relative residual of the rigidity condition.
    """

    velocity: np.ndarray
    angular_velocity: np.ndarray
    stresslet: np.ndarray
    strain: np.ndarray
    solves: int = 0
    iterations: int = 0
    residual: float = 0.0
    info: dict = field(default_factory=dict)


DIPOLE_MODELS = ("none", "torque", "stresslet")


def solve_mobility(
    backend: StokesBackend,
    positions: np.ndarray,
    radii: np.ndarray,
    force: np.ndarray | None = None,
    torque: np.ndarray | None = None,
    background: ShearFlow | None = None,
    dipole: str = "stresslet",
    rtol: float = defaults.RIGIDITY_RTOL,
    maxiter: int = defaults.RIGIDITY_MAXITER,
    initial_stresslet: np.ndarray | None = None,
) -> MobilityResult:
    """Solve the FCM mobility problem for N particles.

    Args:
        backend: Stokes solver of the disturbance flow.
        positions: (N,3) particle centres.
        radii: (N,) radii.
        force: (N,3) external forces on the particles (the monopoles), or None.
        torque: (N,3) external torques (the antisymmetric dipoles), or None.
        background: the imposed shear; None for a quiescent fluid.
        dipole: "none" (monopoles only), "torque" (monopoles and torques) or "stresslet"
            (and the rigidity iteration of eq 2-11).
        rtol: relative tolerance of the rigidity condition, |E| <= rtol |E_0|.
        maxiter: maximum CG iterations.
        initial_stresslet: (N,3,3) starting guess (e.g. the previous time step's).

    Only what the scene needs is computed: no Stokes solve when nothing forces the fluid,
    no iteration when no particle feels a strain.
    """
    if dipole not in DIPOLE_MODELS:
        raise ValueError(f"dipole must be one of {DIPOLE_MODELS}, got {dipole!r}")
    positions = np.asarray(positions, dtype=float)
    n = positions.shape[0]
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,)).copy()
    background = background or ShearFlow()
    bg = background.moments(positions)

    force = _nonzero_or_none(force, (n, 3))
    torque = _nonzero_or_none(torque, (n, 3)) if dipole != "none" else None
    stresslet = np.zeros((n, 3, 3))
    want_rigid = dipole == "stresslet"

    solves = 0
    g0 = dipole_tensor(torque, None, n) if torque is not None else None
    if force is not None or g0 is not None:
        m0 = backend.solve(positions, radii, force, g0, want_strain=want_rigid)
        solves += 1
    else:
        m0 = Moments(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3, 3)))

    iterations, residual = 0, 0.0
    if want_rigid:
        e0 = bg.strain + m0.strain
        rhs = to_traceless5(e0)
        # a strain below rtol of the scene's own strain scale (shear rate, or velocity over
        # radius) is round-off, e.g. the self-strain of an isolated sphere: nothing to iterate
        scale = max(abs(background.rate), float(np.max(np.abs(m0.velocity)) / np.min(radii)) if n else 0.0)
        if np.linalg.norm(rhs) > rtol * scale * np.sqrt(n):
            c0 = None if initial_stresslet is None else to_traceless5(initial_stresslet)
            c, iterations, residual, nsolve = _rigidity_cg(backend, positions, radii, rhs, c0, rtol, maxiter)
            solves += nsolve
            stresslet = from_traceless5(c)
            ms = backend.solve(positions, radii, None, stresslet, want_strain=True)
            solves += 1
            m0 = m0 + ms
            if iterations >= maxiter:
                log.warning("rigidity iteration reached maxiter=%d, residual %.2e", maxiter, residual)

    strain = bg.strain + (m0.strain if m0.strain is not None else 0.0)
    total = Moments(bg.velocity + m0.velocity, bg.angular_velocity + m0.angular_velocity, strain)
    return MobilityResult(
        velocity=total.velocity,
        angular_velocity=total.angular_velocity,
        stresslet=stresslet,
        strain=total.strain,
        solves=solves,
        iterations=iterations,
        residual=float(residual),
    )


def _nonzero_or_none(a: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray | None:
    if a is None:
        return None
    a = np.broadcast_to(np.asarray(a, dtype=float), shape).copy()
    return a if np.any(a != 0.0) else None


def _rigidity_cg(backend, positions, radii, rhs, c0, rtol, maxiter):
    """CG on A c = rhs with A c = -to5(E[S(c)]), rhs = to5(E_0) (N,5). Returns c, its, res, solves."""
    solves = 0

    def apply(c):
        nonlocal solves
        m = backend.solve(positions, radii, None, from_traceless5(c), want_strain=True)
        solves += 1
        return -to_traceless5(m.strain)

    bnorm = np.linalg.norm(rhs)
    c = np.zeros_like(rhs) if c0 is None else c0.copy()
    r = rhs - apply(c) if c0 is not None else rhs.copy()
    p = r.copy()
    rr = float(np.vdot(r, r))
    it = 0
    while np.sqrt(rr) > rtol * bnorm and it < maxiter:
        ap = apply(p)
        alpha = rr / float(np.vdot(p, ap))
        c += alpha * p
        r -= alpha * ap
        rr_new = float(np.vdot(r, r))
        p = r + (rr_new / rr) * p
        rr = rr_new
        it += 1
    log.debug("rigidity CG: %d iterations, residual %.2e", it, np.sqrt(rr) / bnorm)
    return c, it, np.sqrt(rr) / bnorm, solves


def mobility_matrix(backend: StokesBackend, positions: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """The 6N x 6N FCM mobility (F, T) -> (V, Omega) without stresslets, column by column.

    Used by tests to check symmetry; costs 6N Stokes solves.
    """
    n = positions.shape[0]
    m = np.zeros((6 * n, 6 * n))
    for col in range(6 * n):
        f = np.zeros((n, 3))
        t = np.zeros((n, 3))
        p, k = divmod(col, 6)
        (f if k < 3 else t)[p, k % 3] = 1.0
        g = dipole_tensor(t, None, n)
        mom = backend.solve(positions, radii, f, g, want_strain=False)
        m[:, col] = np.concatenate([mom.velocity, mom.angular_velocity], axis=1).reshape(-1)
    return m
