"""Rigidity and lubrication solved together: one Krylov iteration, one Stokes solve per step.

With lubrication (section 3-5) the FCM motion of a configuration solves two linear conditions
at once: the rigidity condition eq 2-11, E_bg + E[F, S] = 0 in every particle, and the pair
condition of ``lubrication.py``, x = D V[F, S] for the relative velocities x (P,3) of the
close pairs whose correction forces f = -R_c x enter the monopoles, F = F_ext + D^T f.  The
nested scheme (``lubrication.lubricated_mobility`` around ``mobility.solve_mobility``) runs a
GMRES over x whose every step is a whole rigidity CG from scratch: at phi = 0.35 that was 8-10
mobility calls of 12-16 CG products each, ~100-175 Stokes solves per evaluation
(docs/suspensions.md, "Rigidity iterations").

Here both unknowns, the stresslet coefficients c (N,5) in ``forcing.TRACELESS_BASIS`` and x
(P,3), are corrections of one linear system

    [ -E5[S(dc) + D^T(-R dx)]            ]   [ r_c = E5[bg + m0]             ]
    [  dx - D V[S(dc) + D^T(-R dx)]      ] = [ r_x = D V[bg + m0] + o - x0   ]

(E5: the traceless components of the filtered strain, o the Lees-Edwards velocity jumps of the
pairs, m0 the moments of the first solve, which spreads the external forces and torques, the
guessed stresslets c0 and the guessed pair forces -R x0 together), solved by restarted GMRES
with one Stokes solve per iteration.  Right preconditioner: block Jacobi over the closest pairs
of the rigidity matrix for c (``preconditioner.py``; with "none" the isolated sphere,
-E = S / ((20/3) pi mu a^3), the thesis's rigid-sphere stresslet) and each pair's own
isolated-pair problem for x (``lubrication``'s).  The rows are weighted by their tolerances,
1 / (rtol * strain_scale) and 1 / (lubrication_rtol * |D V[bg + m0] + o|), so the iteration
stops when the rigidity residual has exactly the meaning of ``mobility.solve_mobility``'s
(RMS strain below rtol times the scene's strain scale) and the pair residual that of the
nested GMRES.  As in the CG, each solve's moments are accumulated with the iteration's
coefficients, so the motion of the final (c, x) costs no further solve, and the products may
be inexact (an iterative backend's accuracy relaxes as the residual falls).

In a time series the guesses are the extrapolated stresslets and the previous evaluation's
pair relative velocities (``PairGuess``), so the first solve is already close to the answer.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from . import defaults
from .forcing import Moments, dipole_tensor, from_traceless5, to_traceless5
from .lubrication import LubricatedMobility, Lubrication, LubricationPairs, equivalent_radius, lubrication_pairs
from .mobility import INNER_MAX_RTOL, INNER_SHARE, MobilityResult, ShearFlow, solve_mobility, strain_scale
from .pairs import PairForces
from .preconditioner import PairPreconditioner, pair_preconditioner, self_response

log = logging.getLogger(__name__)

#: Krylov vectors kept before a restart (each holds 5N + 3P numbers and a solve's moments).
RESTART = 60
#: The FCM pair's own relative resistance, in 3 pi mu a (table 2-5 at contact: 1.8 to 4.1),
#: that sets how a pair guess blends force and velocity (``PairGuess.lookup``).
FCM_PAIR_STIFFNESS = 2.0
#: Schemes of a lubricated rigidity solve (``solver.rigidity_scheme``).
RIGIDITY_SCHEMES = ("nested", "coupled")


@dataclass
class PairGuess:
    """Pair relative velocities and forces of an earlier evaluation, to start the next one.

    Attributes:
        key: (P,) pair keys i * n + j (i < j), sorted; velocity: (P,3) their x = U_i - U_j
            (with the image jump); force: (P,3) their correction forces -R_c x.
        n: the particle count the keys refer to.
    """

    key: np.ndarray
    velocity: np.ndarray
    force: np.ndarray
    n: int

    @classmethod
    def of_pairs(cls, i: np.ndarray, j: np.ndarray, velocity: np.ndarray, force: np.ndarray, n: int) -> "PairGuess":
        key = np.asarray(i, dtype=np.int64) * n + np.asarray(j, dtype=np.int64)
        order = np.argsort(key)
        return cls(key[order], np.asarray(velocity, dtype=float).reshape(-1, 3)[order],
                   np.asarray(force, dtype=float).reshape(-1, 3)[order], n)

    def lookup(self, i: np.ndarray, j: np.ndarray, n: int, resistance: np.ndarray | None = None,
               stiffness: np.ndarray | None = None) -> np.ndarray:
        """Starting x (P,3) of the pairs (i, j): zeros for pairs not in the earlier list.

        Without ``resistance`` the earlier velocities.  With the new resistances R_c (P,3,3)
        and a resistance scale k (P,) of the FCM pair itself: x = (R_c + k)^-1 (-f + k x_old),
        which keeps the force where lubrication dominates (a closing gap raises R_c and lowers
        x at about constant force) and the velocity where FCM does.
        """
        out = np.zeros((np.size(i), 3))
        if n != self.n or self.key.size == 0 or np.size(i) == 0:
            return out
        key = np.asarray(i, dtype=np.int64) * n + np.asarray(j, dtype=np.int64)
        at = np.minimum(np.searchsorted(self.key, key), self.key.size - 1)
        found = self.key[at] == key
        x_old, f_old = self.velocity[at[found]], self.force[at[found]]
        if resistance is None:
            out[found] = x_old
            return out
        k = np.asarray(stiffness, dtype=float)[found][:, None, None] * np.eye(3)
        out[found] = np.linalg.solve(resistance[found] + k, (-f_old + np.einsum("pab,pb->pa", k, x_old))[..., None])[..., 0]
        return out


@dataclass
class CoupledMobility(LubricatedMobility):
    """``LubricatedMobility`` of the coupled scheme, with the pair velocities for the next start."""

    pair_velocity: PairGuess | None = None


@dataclass
class _System:
    """The coupled linear system of one configuration (see the module docstring).

    Attributes:
        positions (N,3), radii (N,), force (N,3) | None, torque (N,3) | None: the configuration.
        pairs: the close pairs with their resistances R_c (P,3,3).
        stresslet_precond: M^-1 of the rigidity matrix (``preconditioner.PairPreconditioner``).
        pair_precond: (P,3,3) (I + M_pair R_c)^-1 of each isolated pair.
        w_c, w_x: row weights (inverse tolerances) of the rigidity and pair rows.
    """

    backend: object
    positions: np.ndarray
    radii: np.ndarray
    force: np.ndarray | None
    torque: np.ndarray | None
    pairs: LubricationPairs
    stresslet_precond: PairPreconditioner
    pair_precond: np.ndarray
    w_c: float = 1.0
    w_x: float = 1.0
    solves: int = 0

    @property
    def n(self) -> int:
        return self.positions.shape[0]

    def pair_forces(self, x: np.ndarray) -> PairForces:
        """Correction forces -R_c x of pair velocities x (P,3)."""
        lp = self.pairs
        return PairForces(lp.i, lp.j, lp.separation, -np.einsum("pab,pb->pa", lp.resistance, x))

    def solve(self, x: np.ndarray, c: np.ndarray, external: bool, rtol: float | None = None) -> Moments:
        """Disturbance moments of pair forces -R x, stresslets S(c) and (if ``external``) the
        external forces and torques: one Stokes solve."""
        force = self.pair_forces(x).particle_forces(self.n)
        torque = None
        if external:
            torque = self.torque
            if self.force is not None:
                force = force + self.force
        self.solves += 1
        return self.backend.solve(self.positions, self.radii, force, dipole_tensor(torque, from_traceless5(c), self.n),
                                  want_strain=True, rtol=rtol)

    def residual(self, bg: Moments, m: Moments, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unweighted residuals r_c (N,5) = E5[bg + m] and r_x (P,3) = D V[bg + m] + o - x."""
        return to_traceless5(bg.strain + m.strain), self.pairs.relative_velocity(bg.velocity + m.velocity) - x

    def precondition(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unknowns (dc (N,5), dx (P,3)) of a weighted residual vector v: P^-1 W^-1 v."""
        n5 = 5 * self.n
        zc = self.stresslet_precond.apply(v[:n5].reshape(-1, 5) / self.w_c)
        zx = np.einsum("pab,pb->pa", self.pair_precond, v[n5:].reshape(-1, 3) / self.w_x)
        return zc, zx

    def product(self, mp: Moments, zx: np.ndarray) -> np.ndarray:
        """Weighted W A z from the solve's moments mp of z = (zc, zx)."""
        lp = self.pairs
        ac = -to_traceless5(mp.strain)
        ax = zx - (mp.velocity[lp.i] - mp.velocity[lp.j])
        return np.concatenate([self.w_c * ac.reshape(-1), self.w_x * ax.reshape(-1)])

    def weighted(self, rc: np.ndarray, rx: np.ndarray) -> np.ndarray:
        return np.concatenate([self.w_c * rc.reshape(-1), self.w_x * rx.reshape(-1)])


def coupled_lubricated_mobility(
    backend,
    domain,
    positions: np.ndarray,
    radii: np.ndarray,
    viscosity: float,
    force: np.ndarray | None = None,
    torque: np.ndarray | None = None,
    background: ShearFlow | None = None,
    range_radii: float = 2.2,
    rtol: float = defaults.RIGIDITY_RTOL,
    lubrication_rtol: float = 1e-4,
    maxiter: int = defaults.RIGIDITY_MAXITER,
    initial_stresslet: np.ndarray | None = None,
    initial_pairs: PairGuess | None = None,
    final_field: bool = False,
    pairs=None,
    preconditioner: str = defaults.RIGIDITY_PRECONDITIONER,
) -> CoupledMobility:
    """FCM motion of rigid spheres (stresslets, eq 2-11) with lubrication (section 3-5), one GMRES.

    Args:
        backend: a ``mobility.StokesBackend``; domain: its ``particles`` domain (pairs, LE jumps).
        positions: (N,3); radii: (N,) or scalar; viscosity: mu.
        force, torque: (N,3) external forces (repulsion included) and torques, or None.
        background: the imposed flow (``mobility.ShearFlow`` or ``FieldFlow``).
        range_radii: lubrication range in mean radii.
        rtol: rigidity tolerance, as ``mobility.solve_mobility``'s (RMS strain <= rtol * scale).
        lubrication_rtol: pair residual |x - D V| relative to the relative velocities of the first
            solve (``lubrication.lubricated_velocities``' rtol).
        maxiter: GMRES iterations (Stokes solves after the first) allowed.
        initial_stresslet: (N,3,3) starting stresslets; initial_pairs: starting pair velocities.
        final_field: leave the backend's field the total disturbance (one more solve).
        pairs: optional candidate pairs (i, j, d).
        preconditioner: "pairs" or "none", of the stresslet unknowns (``mobility.solve_mobility``'s).

    Returns a ``CoupledMobility``: the motion (``mobility`` a ``MobilityResult`` whose
    ``iterations`` are the GMRES iterations and ``info["converged"]`` says whether both
    tolerances were met), the pair forces and the pair velocities for the next start.
    Without a close pair this is ``mobility.solve_mobility``.
    """
    positions = np.asarray(positions, dtype=float)
    n = positions.shape[0]
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,)).copy()
    background = background or ShearFlow()
    lub = Lubrication(range_radii=float(range_radii), viscosity=float(viscosity), model="dipole")
    lp = lubrication_pairs(domain, positions, radii, lub, pairs)
    if len(lp.i) == 0:
        res = solve_mobility(backend, positions, radii, force, torque, background, "stresslet", rtol=rtol,
                             maxiter=maxiter, initial_stresslet=initial_stresslet, final_field=final_field,
                             preconditioner=preconditioner)
        res.info.update(lubrication_pairs=0, lubrication_mobility_calls=1, lubrication_residual=0.0,
                        rigidity_scheme="coupled")
        return CoupledMobility(res, PairForces.empty(), 0,
                               PairGuess.of_pairs(lp.i, lp.j, np.zeros((0, 3)), np.zeros((0, 3)), n))

    m_pair = lub.fcm_relative_mobility(lp.separation, radii[lp.i], radii[lp.j])
    system = _System(
        backend, positions, radii, _nonzero(force, n), _nonzero(torque, n), lp,
        stresslet_precond=(pair_preconditioner(backend, positions, radii, viscosity) if preconditioner == "pairs"
                           else PairPreconditioner(self_response(radii, viscosity), np.zeros(0, int), np.zeros(0, int),
                                                   np.zeros((0, 10, 10)))),
        pair_precond=np.linalg.inv(np.eye(3) + np.einsum("pab,pbc->pac", m_pair, lp.resistance)),
    )
    bg = background.moments(positions, radii)
    c = np.zeros((n, 5)) if initial_stresslet is None else to_traceless5(np.asarray(initial_stresslet, dtype=float))
    x = np.zeros((len(lp.i), 3))
    if initial_pairs is not None:
        stiffness = 3.0 * np.pi * viscosity * equivalent_radius(radii[lp.i], radii[lp.j]) * FCM_PAIR_STIFFNESS
        x = initial_pairs.lookup(lp.i, lp.j, n, lp.resistance, stiffness)
    m = system.solve(x, c, external=True)

    scale = strain_scale(background.rate, bg.velocity + m.velocity, bg.angular_velocity + m.angular_velocity, radii)
    rc, rx = system.residual(bg, m, x)
    du_ref = float(np.linalg.norm(lp.relative_velocity(bg.velocity + m.velocity)))
    # a pair residual below what the rigidity tolerance itself moves the particles by is noise
    du_floor = rtol * scale * float(np.min(radii)) * np.sqrt(3.0 * len(lp.i) / (0.5 * n))
    tol_c, tol_x = rtol * scale, lubrication_rtol * max(du_ref, du_floor)
    its, converged = 0, True
    if tol_c > 0.0 and tol_x > 0.0:
        system.w_c, system.w_x = 1.0 / tol_c, 1.0 / tol_x
        while not _met(system, rc, rx) and its < maxiter:
            dc, dx, dm, k = _gmres_cycle(system, system.weighted(rc, rx), min(RESTART, maxiter - its))
            c, x, m = c + dc, x + dx, m + dm
            its += k
            rc, rx = system.residual(bg, m, x)
        converged = _met(system, rc, rx)
    if not converged:
        log.warning("coupled rigidity/lubrication GMRES reached maxiter=%d: rigidity residual %.2e, pair residual "
                    "%.2e (relative)", maxiter, np.linalg.norm(rc) / scale, np.linalg.norm(rx) / max(du_ref, du_floor))
    if final_field and its:
        system.solve(x, c, external=True)
    result = MobilityResult(
        velocity=bg.velocity + m.velocity, angular_velocity=bg.angular_velocity + m.angular_velocity,
        stresslet=from_traceless5(c), strain=bg.strain + m.strain, solves=system.solves, iterations=its,
        residual=float(np.linalg.norm(rc) / scale) if scale > 0 else 0.0,
        info={"converged": bool(converged), "rigidity_scheme": "coupled", "lubrication_pairs": len(lp.i),
              "lubrication_mobility_calls": 1,
              "lubrication_residual": float(np.linalg.norm(rx) / max(du_ref, du_floor))},
        background_velocity=bg.velocity,
    )
    log.debug("coupled rigidity/lubrication: %d pairs, %d iterations, residuals %.2e / %.2e", len(lp.i), its,
              result.residual, result.info["lubrication_residual"])
    forces = system.pair_forces(x)
    return CoupledMobility(result, forces, its, PairGuess.of_pairs(lp.i, lp.j, x, forces.force, n))


def _met(system: _System, rc: np.ndarray, rx: np.ndarray) -> bool:
    """Both tolerances met: |r_c| <= 1 / w_c and |r_x| <= 1 / w_x."""
    return bool(system.w_c * np.linalg.norm(rc) <= 1.0 and system.w_x * np.linalg.norm(rx) <= 1.0)


def _gmres_cycle(system: _System, b: np.ndarray, maxiter: int):
    """One cycle of right-preconditioned GMRES on the weighted system, from zero.

    b: the weighted residual (5N + 3P,).  Stops when both parts of the weighted residual are
    below 1 (their tolerances), read from the Arnoldi relation r = V_{k+1} (beta e1 - H y),
    or after ``maxiter`` iterations.  Returns dc (N,5), dx (P,3), the moments of their flow,
    iterations.
    """
    n5 = 5 * system.n
    beta = float(np.linalg.norm(b))
    basis = np.zeros((maxiter + 1, b.size))
    basis[0] = b / beta
    h = np.zeros((maxiter + 1, maxiter))
    directions, moments = [], []
    y = np.zeros(0)
    rk = b  # the residual (in units of the tolerances) before the first step
    k = 0
    for k in range(1, maxiter + 1):
        zc, zx = system.precondition(basis[k - 1])
        # inexact products (mobility's rule): the accuracy a product needs relaxes as the
        # residual (1 at the tolerances) falls
        est = beta if k == 1 else float(np.linalg.norm(rk))
        inner = min(INNER_MAX_RTOL, INNER_SHARE / max(est, 1.0))
        mp = system.solve(zx, zc, external=False, rtol=inner)
        directions.append((zc, zx))
        moments.append(mp)
        w = system.product(mp, zx)
        for q in range(k):  # modified Gram-Schmidt
            h[q, k - 1] = float(np.dot(basis[q], w))
            w = w - h[q, k - 1] * basis[q]
        h[k, k - 1] = float(np.linalg.norm(w))
        breakdown = h[k, k - 1] <= 1e-14 * beta
        if not breakdown:
            basis[k] = w / h[k, k - 1]
        rhs = np.zeros(k + 1)
        rhs[0] = beta
        y, *_ = np.linalg.lstsq(h[: k + 1, :k], rhs, rcond=None)
        rk = basis[: k + 1].T @ (rhs - h[: k + 1, :k] @ y)
        log.debug("coupled GMRES %d: rigidity %.2e, pairs %.2e of their tolerances", k, np.linalg.norm(rk[:n5]),
                  np.linalg.norm(rk[n5:]))
        if (np.linalg.norm(rk[:n5]) <= 1.0 and np.linalg.norm(rk[n5:]) <= 1.0) or breakdown:
            break
    dc = sum(yk * d[0] for yk, d in zip(y, directions))
    dx = sum(yk * d[1] for yk, d in zip(y, directions))
    dm = Moments(*(sum(yk * getattr(mp, a) for yk, mp in zip(y, moments))
                   for a in ("velocity", "angular_velocity", "strain")))
    return dc, dx, dm, k


def _nonzero(a: np.ndarray | None, n: int) -> np.ndarray | None:
    if a is None:
        return None
    a = np.broadcast_to(np.asarray(a, dtype=float), (n, 3)).copy()
    return a if np.any(a != 0.0) else None


