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
from .preconditioner import PRECONDITIONERS, pair_preconditioner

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
        rtol: float | None = None,
    ) -> Moments:
        """Disturbance moments; ``rtol`` is the relative accuracy this solve needs (an iterative
        backend may stop there, never below its own tolerance), None the backend's own."""
        ...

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

    def moments(self, positions: np.ndarray, radii: np.ndarray | None = None) -> Moments:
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
class FieldFlow:
    """A background flow solved by the backend (moving curved walls, an imposed flux), filtered
    at the particles like any other flow (``backend.background_moments``).

    rate: the flow's shear-rate scale, which sets the rigidity tolerance (``strain_scale``).
    """

    backend: object
    rate: float = 0.0

    def moments(self, positions: np.ndarray, radii: np.ndarray | None = None) -> Moments:
        """V, Omega, E of the background flow filtered by the envelopes of spheres at positions (N,3)."""
        return self.backend.background_moments(positions, radii)


def background_flow(domain, backend=None) -> "ShearFlow | FieldFlow":
    """The background of a domain: the box's linear shear, or a bounded shape's solved flow."""
    if getattr(domain, "box", True):
        return ShearFlow.of_domain(domain)
    if backend is not None and getattr(backend, "background_u", None) is not None:
        return FieldFlow(backend, float(domain.rate_scale))
    return ShearFlow()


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
        info: ``converged`` (False when the iteration stopped at maxiter above its tolerance)
            and what a wrapper adds (lubrication pairs and calls, the rigidity scheme).
        background_velocity: (N,3) the imposed flow's filtered velocity at the particles, the
            part of ``velocity`` the particles do not cause (zeros in a quiescent fluid).
    """

    velocity: np.ndarray
    angular_velocity: np.ndarray
    stresslet: np.ndarray
    strain: np.ndarray
    solves: int = 0
    iterations: int = 0
    residual: float = 0.0
    info: dict = field(default_factory=dict)
    background_velocity: np.ndarray | None = None

    @property
    def disturbance_velocity(self) -> np.ndarray:
        """(N,3) velocity relative to the imposed flow at the particles."""
        return self.velocity if self.background_velocity is None else self.velocity - self.background_velocity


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
    final_field: bool = False,
    preconditioner: str = defaults.RIGIDITY_PRECONDITIONER,
) -> MobilityResult:
    """Solve the FCM mobility problem for N particles.

    Args:
        backend: Stokes solver of the disturbance flow.
        positions: (N,3) particle centres.
        radii: (N,) radii.
        force: (N,3) external forces on the particles (the monopoles), or None.
        torque: (N,3) external torques (the antisymmetric dipoles), or None.
        background: the imposed flow (``ShearFlow``, or ``FieldFlow`` of a bounded shape);
            None for a quiescent fluid.
        dipole: "none" (monopoles only), "torque" (monopoles and torques) or "stresslet"
            (and the rigidity iteration of eq 2-11).
        rtol: the rigidity condition is met when the RMS filtered strain of the particles is
            below rtol times the scene's strain scale (``strain_scale``).
        maxiter: maximum CG iterations.
        initial_stresslet: (N,3,3) starting guess (e.g. extrapolated from earlier time steps).
        final_field: leave the backend's last field the total disturbance (one more solve),
            for pictures and field output; otherwise the motion is assembled from the
            iteration's own solves.
        preconditioner: "pairs" (block Jacobi over the closest pairs, ``preconditioner.py``)
            or "none" (plain CG); the tolerance means the same with either.

    Only what the scene needs is computed: no Stokes solve when nothing forces the fluid,
    no iteration when no particle feels a strain.  The forces, torques and starting stresslets
    are spread together in the first solve, whose strain is the CG's first residual; each CG
    product is one solve, and since the motion is linear in the stresslets the products' own
    moments add up to the answer (without ``final_field``, no solve after the iteration).
    """
    if dipole not in DIPOLE_MODELS:
        raise ValueError(f"dipole must be one of {DIPOLE_MODELS}, got {dipole!r}")
    if preconditioner not in PRECONDITIONERS:
        raise ValueError(f"preconditioner must be one of {PRECONDITIONERS}, got {preconditioner!r}")
    positions = np.asarray(positions, dtype=float)
    n = positions.shape[0]
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,)).copy()
    background = background or ShearFlow()
    bg = background.moments(positions, radii)

    force = _nonzero_or_none(force, (n, 3))
    torque = _nonzero_or_none(torque, (n, 3)) if dipole != "none" else None
    want_rigid = dipole == "stresslet"
    c0 = to_traceless5(initial_stresslet) if want_rigid and initial_stresslet is not None else None
    if c0 is not None and not np.any(c0):
        c0 = None
    g0 = _dipoles(torque, c0, n)

    solves = 0
    if force is not None or g0 is not None:
        m = backend.solve(positions, radii, force, g0, want_strain=want_rigid)
        solves += 1
    else:
        m = Moments(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3, 3)))

    c = np.zeros((n, 5)) if c0 is None else c0
    iterations, residual, converged = 0, 0.0, True
    if want_rigid:
        scale = strain_scale(background.rate, bg.velocity + m.velocity, bg.angular_velocity + m.angular_velocity,
                             radii)
        precond = (pair_preconditioner(backend, positions, radii, getattr(backend, "viscosity", 1.0)).apply
                   if preconditioner == "pairs" else None)
        c, m, iterations, residual, nsolve = _rigidity_cg(backend, positions, radii, bg, m, c, rtol, scale, maxiter,
                                                          precond)
        solves += nsolve
        converged = bool(iterations < maxiter or residual <= rtol)
        if not converged:
            log.warning("rigidity iteration reached maxiter=%d, residual %.2e", maxiter, residual)
        if final_field and nsolve:
            m = backend.solve(positions, radii, force, _dipoles(torque, c, n), want_strain=True)
            solves += 1
    stresslet = from_traceless5(c) if want_rigid else np.zeros((n, 3, 3))
    strain = bg.strain + (m.strain if m.strain is not None else 0.0)
    return MobilityResult(
        velocity=bg.velocity + m.velocity,
        angular_velocity=bg.angular_velocity + m.angular_velocity,
        stresslet=stresslet,
        strain=strain,
        solves=solves,
        iterations=iterations,
        residual=float(residual),
        info={"converged": converged},
        background_velocity=bg.velocity,
    )


def strain_scale(rate: float, velocity: np.ndarray, angular_velocity: np.ndarray, radii: np.ndarray) -> float:
    """RMS strain norm the rigidity tolerance is relative to: s sqrt(N/2) in the traceless basis.

    s is the largest rate of the scene: the imposed shear rate, particle speeds over radius,
    rotation rates.  For a shear flow alone this is exactly the norm of the imposed strain
    (each particle's E_xy = E_yx = rate/2 has norm rate/sqrt(2)), so ``rtol`` reads as
    "residual strain over imposed strain"; without shear, V/a and Omega set the scale.
    """
    n = radii.size
    if n == 0:
        return 0.0
    s = max(abs(float(rate)), float(np.max(np.abs(velocity)) / np.min(radii)), float(np.max(np.abs(angular_velocity))))
    return s * np.sqrt(0.5 * n)


def _dipoles(torque: np.ndarray | None, c: np.ndarray | None, n: int) -> np.ndarray | None:
    """G = S(c) + (1/2) eps.T (N,3,3), or None when both parts are absent."""
    if torque is None and c is None:
        return None
    return dipole_tensor(torque, None if c is None else from_traceless5(c), n)


def _nonzero_or_none(a: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray | None:
    if a is None:
        return None
    a = np.broadcast_to(np.asarray(a, dtype=float), shape).copy()
    return a if np.any(a != 0.0) else None


def _add_scaled(m: Moments, alpha: float, dm: Moments) -> Moments:
    """m + alpha dm, moment by moment."""
    return Moments(m.velocity + alpha * dm.velocity, m.angular_velocity + alpha * dm.angular_velocity,
                   m.strain + alpha * dm.strain)


#: Share of the rigidity tolerance one inexact CG product may cost, and the loosest accuracy
#: a product is solved to.
INNER_SHARE = 0.1
INNER_MAX_RTOL = 1e-2


def _rigidity_cg(backend, positions, radii, bg: Moments, m: Moments, c: np.ndarray, rtol: float, scale: float,
                 maxiter: int, precond=None):
    """(P)CG on A c = to5(E_bg + E_0), A c = -to5(E[S(c)]), started at c with moments m of its flow.

    ``precond``: z = M^-1 r for residuals (N,5), SPD (``preconditioner.PairPreconditioner.apply``),
    or None for plain CG.  The stopping test is on the unpreconditioned residual either way.

    ``m`` are the disturbance moments of the forces, torques and stresslets S(c) together, so
    the first residual is r = to5(E_bg + E[m]) at no extra solve.  Each product A p is one
    solve, whose moments are added to m with the step length: at the end m is the motion of
    the final stresslets.  Stops when |r| <= rtol * scale.  Returns c (N,5), m, iterations,
    |r| / scale and the number of solves.
    """
    solves = 0
    r = to_traceless5(bg.strain + m.strain)
    z = r.copy() if precond is None else precond(r)
    p = z.copy()
    rr = float(np.vdot(r, r))
    rz = float(np.vdot(r, z))
    it = 0
    while np.sqrt(rr) > rtol * scale and it < maxiter:
        # inexact products (Bouras & Fraysse 2005): an error e|A p| in a product shifts the
        # residual by about e|r|, so the accuracy may relax as |r| falls, keeping each
        # product's share of the final residual at INNER_SHARE of the tolerance
        inner = min(INNER_MAX_RTOL, INNER_SHARE * rtol * scale / np.sqrt(rr))
        mp = backend.solve(positions, radii, None, from_traceless5(p), want_strain=True, rtol=inner)
        solves += 1
        ap = -to_traceless5(mp.strain)
        alpha = rz / float(np.vdot(p, ap))
        c = c + alpha * p
        m = _add_scaled(m, alpha, mp)
        r = r - alpha * ap
        z = r if precond is None else precond(r)
        rz_new = float(np.vdot(r, z))
        p = z + (rz_new / rz) * p
        rr, rz = float(np.vdot(r, r)), rz_new
        it += 1
    residual = np.sqrt(rr) / scale if scale > 0 else 0.0
    log.debug("rigidity CG: %d iterations, relative residual %.2e", it, residual)
    return c, m, it, residual, solves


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
