"""Lubrication corrections of nearly touching FCM particles.

Lubrication (thesis section 3-5, eqs 2-44 to 2-51, tables 2-4 and 2-5, after Dance & Maxey
2003).  FCM with monopoles and dipoles under-resolves the pair resistance of nearly touching
spheres.  For each pair with centre distance below ``range_radii`` mean radii the pair force

    f_i = -R_c (U_i - U_j),   f_j = -f_i,   R_c = 3 pi mu a [c_1 n n + c_2 (I - n n)],

is added to the monopoles, where c_k = r_k - gamma_k is the exact two-sphere relative
resistance r_k = -lambda_k (eq 2-49, from the asymptotic forms of table 2-4) minus the one
FCM already resolves, gamma_k (the polynomials of table 2-5), along the line of centres n
(k = 1) and across it (k = 2, 3; the pair is torque free, which eliminates the rotations as
in eq 2-49).  Both are normalised as in eq 2-46: (F_i - F_j) / (6 pi mu a (U_i - U_j)) for
equal and opposite forces; far apart the value would be 1.

Because U depends on the added forces, the corrected velocities solve

    U = U_FCM(F + D^T f(U)),      i.e. (I + D M D^T R) dU = dU_0

for the relative velocities dU of the close pairs (D: particle -> pair differences, M the FCM
mobility).  ``lubricated_velocities`` offers the thesis's explicit scheme (steps 1-7 of
section 3-5: one FCM solve for U*, the forces B of eqs 2-46 to 2-51 from it, a second solve)
and an implicit one that solves the equation above by GMRES, one FCM solve per iteration,
preconditioned with each pair's own isolated-pair problem (the default; it converges in one
iteration for an isolated pair and typically a few otherwise).  The explicit scheme is
exactly that preconditioner applied once, so for an isolated pair both agree.
``lubricated_mobility`` is the same for a solve returning a ``mobility.MobilityResult``.

This project's spectral FCM reproduces the polynomials of table 2-5 (measured at eps = 0.1:
0.04% axially, 0.2% tangentially, with stresslets), so the subtraction removes what this code
resolves, not only what the thesis's code did; tests/test_interactions.py checks it.

Bidisperse pairs: the thesis tabulates equal spheres only.  A pair of radii a_i, a_j is
mapped onto the equal pair of radius a = 2 a_i a_j / (a_i + a_j) (the harmonic mean), gap
eps = h / a with h = r - a_i - a_j.  This reproduces the exact leading squeeze force
6 pi mu (a_i a_j / (a_i + a_j))^2 dU / h for every size ratio and reduces to the thesis for
equal spheres; the logarithmic and O(1) terms of unequal pairs are only approximated.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .pairs import PairForces, PairSummary, pairs_in_range

log = logging.getLogger(__name__)

#: Evaluations that met overlapping pairs, and the pairs met, since the last ``overlap_report``.
OVERLAPS = {"evaluations": 0, "pairs": 0}


def overlap_report() -> list[str]:
    """One warning line for the overlapping pairs lubrication met since ``reset_overlaps``."""
    if OVERLAPS["evaluations"] == 0:
        return []
    return [f"lubrication met overlapping pairs in {OVERLAPS['evaluations']} evaluations ({OVERLAPS['pairs']} "
            "pair-evaluations in all); their gaps were clipped: strengthen model.repulsion or lower time.dt"]


def reset_overlaps() -> None:
    """Start counting overlapping pairs afresh (at the start of a run)."""
    OVERLAPS.update(evaluations=0, pairs=0)


# Lubrication resistances, table 2-4, eq 2-49 and table 2-5

#: Table 2-5: gamma^FCM = a0 + a1 eps + a2 eps^2, rows (axial, tangential), for FCM with
#: monopoles only ("monopole") and with monopoles and dipoles ("dipole").
FCM_PAIR_RESISTANCE = {
    "monopole": np.array([[2.7253, -1.4872, 0.7579], [1.7367, -0.6973, 0.4670]]),
    "dipole": np.array([[4.0699, -4.9662, 3.8485], [1.7597, -0.7747, 0.5565]]),
}


def lubrication_tensors(eps: np.ndarray) -> dict[str, np.ndarray]:
    """Two equal sphere resistance functions near contact (table 2-4), each of shape eps.

    Keys ``A11i, A11o, A22i, A22o, B23i, B23o, D11i, D11o, D33i, D33o``: "i" is the
    coefficient of the sphere's own motion (superscript alpha of eq 2-44), "o" of the other
    sphere's (beta).  They give the hydrodynamic force on a sphere, hence negative self terms.
    """
    e = np.asarray(eps, dtype=float)
    ln = np.log(e)
    eln = e * ln
    return {
        "A11i": -0.25 / e + 9.0 / 40.0 * ln + 3.0 / 112.0 * eln - 0.995,
        "A11o": 0.25 / e - 9.0 / 40.0 * ln - 3.0 / 112.0 * eln + 0.350,
        "A22i": ln / 6.0 - 0.92,
        "A22o": -ln / 6.0 + 0.274,
        "B23i": -ln / 6.0 - eln / 12.0 - 0.159,
        "B23o": ln / 6.0 + eln / 12.0 + 0.001,
        "D11i": eln / 8.0 - 1.052,
        "D11o": -eln / 8.0 - 0.15,
        "D33i": ln / 5.0 + 47.0 / 250.0 * eln - 0.703,
        "D33o": -ln / 20.0 - 31.0 / 500.0 * eln - 0.027,
    }


def exact_pair_resistance(eps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact relative resistances r_k = -lambda_k (eq 2-49) of two torque-free equal spheres.

    r_1 along the line of centres, r_2 = r_3 across it, normalised as eq 2-46.  The couplings
    C of eq 2-44 follow from the symmetry of the resistance matrix: 8 pi mu a^2 C_32 =
    6 pi mu a^2 B_23, so C_32 = (3/4) B_23.  Returns two arrays of the shape of eps.
    """
    t = lubrication_tensors(eps)
    lam1 = t["A11i"] - t["A11o"]
    a22 = t["A22i"] - t["A22o"]
    b23 = t["B23i"] - t["B23o"]
    d33 = t["D33i"] - t["D33o"]
    lam2 = a22 - 0.75 * b23**2 / d33
    return -lam1, -lam2


def fcm_pair_resistance(eps: np.ndarray, model: str = "dipole") -> tuple[np.ndarray, np.ndarray]:
    """Relative pair resistance gamma_k^FCM(eps) FCM itself resolves (table 2-5), axial and tangential."""
    if model not in FCM_PAIR_RESISTANCE:
        raise ValueError(f"model must be one of {tuple(FCM_PAIR_RESISTANCE)}, got {model!r}")
    c = FCM_PAIR_RESISTANCE[model]
    e = np.asarray(eps, dtype=float)
    return tuple(c[k, 0] + c[k, 1] * e + c[k, 2] * e**2 for k in range(2))


def lubrication_correction(eps: np.ndarray, model: str = "dipole") -> tuple[np.ndarray, np.ndarray]:
    """Resistance FCM misses, c_k = max(r_k - gamma_k, 0), axial and tangential (shape of eps).

    Clipping at zero keeps the corrected mobility problem positive definite where the
    asymptotic forms of table 2-4 fall below the FCM polynomials (larger gaps, outside the
    lubrication range the thesis used).
    """
    r1, r2 = exact_pair_resistance(eps)
    g1, g2 = fcm_pair_resistance(eps, model)
    return np.maximum(r1 - g1, 0.0), np.maximum(r2 - g2, 0.0)


def equivalent_radius(ai: np.ndarray, aj: np.ndarray) -> np.ndarray:
    """Radius of the equal pair a bidisperse pair is mapped onto: 2 a_i a_j / (a_i + a_j)."""
    ai = np.asarray(ai, dtype=float)
    aj = np.asarray(aj, dtype=float)
    return 2.0 * ai * aj / (ai + aj)


@dataclass(frozen=True)
class Lubrication:
    """Lubrication model of section 3-5.

    Attributes:
        range_radii: pairs closer than ``range_radii`` mean radii are corrected (2.2: eps <= 0.2).
        viscosity: fluid viscosity mu.
        model: which FCM resistance of table 2-5 to subtract, "dipole" for FCM with
            stresslets, "monopole" without (torques do not change the force-driven pair
            resistance).
        min_gap: eps is clipped below at this value so that overlapping or touching pairs
            get a large but finite resistance.
    """

    range_radii: float = 2.2
    viscosity: float = 1.0
    model: str = "dipole"
    min_gap: float = 1e-3

    def __post_init__(self):
        if self.range_radii <= 2.0:
            raise ValueError(f"lubrication range must exceed contact (2 radii), got {self.range_radii}")
        if self.model not in FCM_PAIR_RESISTANCE:
            raise ValueError(f"model must be one of {tuple(FCM_PAIR_RESISTANCE)}")
        if self.range_radii > 2.6:
            log.warning("lubrication range %.3g radii: table 2-4's asymptotic forms are meant for eps << 1",
                        self.range_radii)

    def gap(self, r: np.ndarray, ai: np.ndarray, aj: np.ndarray) -> np.ndarray:
        """Dimensionless gap eps = (r - a_i - a_j) / a_eq, clipped at ``min_gap``. Shape of r."""
        eps = (np.asarray(r, dtype=float) - ai - aj) / equivalent_radius(ai, aj)
        if np.any(eps < 0.0):
            count = int(np.sum(eps < 0.0))
            # said once; the run's warnings give the total (``overlap_report``)
            level = logging.WARNING if OVERLAPS["evaluations"] == 0 else logging.DEBUG
            log.log(level, "lubrication: %d overlapping pair(s), gap clipped to %g (said once; the total is in "
                    "results.json warnings)", count, self.min_gap)
            OVERLAPS["evaluations"] += 1
            OVERLAPS["pairs"] += count
        return np.maximum(eps, self.min_gap)

    def resistance(self, d: np.ndarray, ai: np.ndarray, aj: np.ndarray) -> np.ndarray:
        """Correction resistances R_c (P,3,3) such that f_i = -R_c (U_i - U_j), for separations d (P,3)."""
        d = np.asarray(d, dtype=float).reshape(-1, 3)
        r = np.linalg.norm(d, axis=1)
        eps = self.gap(r, ai, aj)
        c1, c2 = lubrication_correction(eps, self.model)
        nn = np.einsum("pa,pb->pab", d, d) / (r**2)[:, None, None]
        scale = 3.0 * np.pi * self.viscosity * equivalent_radius(ai, aj)
        return scale[:, None, None] * (c1[:, None, None] * nn + c2[:, None, None] * (np.eye(3) - nn))

    def fcm_relative_mobility(self, d: np.ndarray, ai: np.ndarray, aj: np.ndarray) -> np.ndarray:
        """Relative mobility of an isolated pair in FCM, (P,3,3): dU = M_pair f for forces +f, -f."""
        d = np.asarray(d, dtype=float).reshape(-1, 3)
        r = np.linalg.norm(d, axis=1)
        g1, g2 = fcm_pair_resistance(self.gap(r, ai, aj), self.model)
        nn = np.einsum("pa,pb->pab", d, d) / (r**2)[:, None, None]
        scale = 1.0 / (3.0 * np.pi * self.viscosity * equivalent_radius(ai, aj))
        return scale[:, None, None] * (nn / g1[:, None, None] + (np.eye(3) - nn) / g2[:, None, None])


@dataclass
class LubricationPairs:
    """Close pairs with their correction resistances (state of one configuration).

    Attributes:
        i, j: (P,) indices; separation: (P,3) d = x_i - x_j.
        resistance: (P,3,3) R_c.  offset: (P,3) background velocity jump between the
            particle j and its image next to i (Lees-Edwards), added to U_i - U_j.
    """

    i: np.ndarray
    j: np.ndarray
    separation: np.ndarray
    resistance: np.ndarray
    offset: np.ndarray

    def relative_velocity(self, velocity: np.ndarray) -> np.ndarray:
        """U_i - U_j of each pair, (P,3), with the image's velocity jump."""
        return velocity[self.i] - velocity[self.j] + self.offset

    def forces(self, velocity: np.ndarray) -> PairForces:
        """Correction forces for particle velocities (N,3): f_i = -R_c (U_i - U_j)."""
        f = -np.einsum("pab,pb->pa", self.resistance, self.relative_velocity(velocity))
        return PairForces(self.i, self.j, self.separation, f)


def lubrication_pairs(
    domain,
    positions: np.ndarray,
    radii: np.ndarray,
    lubrication: Lubrication,
    pairs=None,
) -> LubricationPairs:
    """Close pairs of a configuration and their correction resistances.

    Args:
        domain: a ``particles`` domain; its ``background_velocity`` supplies the velocity jump
            across Lees-Edwards boundaries (the thesis adds/subtracts L gamma there).
        positions: (N,3); radii: (N,) or scalar.
        lubrication: the model.
        pairs: optional candidate pairs (i, j, d); by default ``particles.pair_cutoff_pairs``.
    """
    positions, radii, i, j, d, _ = pairs_in_range(domain, positions, radii, lubrication.range_radii, pairs)
    if i.size == 0:
        return LubricationPairs(i, j, d, np.zeros((0, 3, 3)), np.zeros((0, 3)))
    # the image of j next to i sits at x_i - d; a linear background differs there by a jump
    offset = np.asarray(domain.background_velocity(positions[j]), dtype=float) - np.asarray(
        domain.background_velocity(positions[i] - d), dtype=float
    )
    res = lubrication.resistance(d, radii[i], radii[j])
    return LubricationPairs(i, j, d, res, offset)


def lubrication_forces(
    domain,
    positions: np.ndarray,
    radii: np.ndarray,
    velocities: np.ndarray,
    lubrication: Lubrication,
    pairs=None,
) -> tuple[np.ndarray, PairForces]:
    """Correction forces for given particle velocities (N,3): totals (N,3) and the pair list."""
    lp = lubrication_pairs(domain, positions, radii, lubrication, pairs)
    pf = lp.forces(np.asarray(velocities, dtype=float))
    return pf.particle_forces(np.asarray(positions).shape[0]), pf


# --------------------------------------------------------------------------------------------
# The coupled FCM + lubrication problem

MobilityFn = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass
class LubricatedResult:
    """Particle motion with lubrication corrections.

    Attributes:
        velocity, angular_velocity: (N,3); stresslet: (N,3,3) as returned by the mobility.
        pair_forces: the lubrication forces (for the pair-dipole stress).
        mobility_calls: FCM mobility solves used; iterations: GMRES iterations (implicit).
        residual: relative residual of the pair equations (0 for no pairs; None for the
            explicit scheme, which does not compute it).
    """

    velocity: np.ndarray
    angular_velocity: np.ndarray
    stresslet: np.ndarray
    pair_forces: PairForces
    mobility_calls: int = 0
    iterations: int = 0
    residual: float | None = 0.0
    info: dict = field(default_factory=dict)


def lubricated_velocities(
    mobility_fn: MobilityFn,
    domain,
    positions: np.ndarray,
    radii: np.ndarray,
    lubrication: Lubrication,
    force: np.ndarray | None = None,
    torque: np.ndarray | None = None,
    pairs=None,
    scheme: str = "implicit",
    rtol: float = 1e-4,
    maxiter: int = 20,
) -> LubricatedResult:
    """FCM velocities with the lubrication forces of section 3-5 added to the monopoles.

    Args:
        mobility_fn: ``(force (N,3), torque (N,3)) -> (V, Omega, S)``, the FCM mobility
            solve (background flow included), e.g. a wrapper of ``mobility.solve_mobility``.
            Only differences of its outputs are used, so it may be affine in the forces.
        domain, positions (N,3), radii: the configuration.
        lubrication: the model (range, viscosity, which FCM resistance to subtract).
        force, torque: (N,3) other forces and torques (external, repulsion), or None.
        pairs: optional candidate pairs (i, j, d).
        scheme: "explicit" (the thesis: 2 solves, forces from the first solve's velocities)
            or "implicit" (the coupled equation solved to ``rtol`` by right-preconditioned
            GMRES, one solve per iteration, the first solve included).
        rtol, maxiter: GMRES tolerance on the pair relative velocities, and its limit.  The
            default 1e-4 is well below the accuracy of the asymptotic forms of table 2-4
            (about 1% at eps = 0.2) and above the noise of a rigidity iteration solved to
            1e-6, whose differences GMRES sees; each iteration costs one mobility solve.

    With no pair in range this is one call of ``mobility_fn``.
    """
    if scheme not in ("explicit", "implicit"):
        raise ValueError(f"scheme must be 'explicit' or 'implicit', got {scheme!r}")
    positions = np.asarray(positions, dtype=float)
    n = positions.shape[0]
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,))
    f_ext = np.zeros((n, 3)) if force is None else np.array(force, dtype=float).reshape(n, 3)
    t_ext = np.zeros((n, 3)) if torque is None else np.array(torque, dtype=float).reshape(n, 3)

    base = tuple(np.asarray(a, dtype=float) for a in mobility_fn(f_ext, t_ext))
    lp = lubrication_pairs(domain, positions, radii, lubrication, pairs)
    npair = len(lp.i)
    if npair == 0:
        return LubricatedResult(*base, pair_forces=PairForces.empty(), mobility_calls=1)

    # pair-local preconditioner: the exact inverse of each isolated pair's problem
    m_pair = lubrication.fcm_relative_mobility(lp.separation, radii[lp.i], radii[lp.j])
    precond = np.linalg.inv(np.eye(3) + np.einsum("pab,pbc->pac", m_pair, lp.resistance))
    du0 = lp.relative_velocity(base[0])
    if not np.any(du0):
        # no relative motion to resist: the forces vanish, and so does their response
        return LubricatedResult(*base, pair_forces=_pair_forces(lp, du0), mobility_calls=1)

    def apply_precond(v: np.ndarray) -> np.ndarray:
        return np.einsum("pab,pb->pa", precond, v.reshape(npair, 3))

    def response(x: np.ndarray):
        """Mobility response (V, Omega, S) to the pair forces -R x (x: pair velocities)."""
        f = PairForces(lp.i, lp.j, lp.separation, -np.einsum("pab,pb->pa", lp.resistance, x.reshape(npair, 3)))
        out = mobility_fn(f_ext + f.particle_forces(n), t_ext)
        return tuple(np.asarray(a, dtype=float) - b for a, b in zip(out, base))

    if scheme == "explicit":
        x = apply_precond(du0)
        delta = response(x)
        result = tuple(b + dl for b, dl in zip(base, delta))
        return LubricatedResult(*result, pair_forces=_pair_forces(lp, x),
                                mobility_calls=2, iterations=1, residual=None)

    x, delta, its, res = _gmres_pairs(du0.reshape(-1), apply_precond, response, lp, rtol, maxiter)
    calls = 1 + its
    if res > rtol:
        log.warning("lubrication GMRES stopped after %d iterations, residual %.2e", its, res)
    result = tuple(b + dl for b, dl in zip(base, delta))
    return LubricatedResult(*result, pair_forces=_pair_forces(lp, x), mobility_calls=calls,
                            iterations=its, residual=float(res))


@dataclass
class LubricatedMobility(PairSummary):
    """``lubricated_mobility``'s answer: a ``mobility.MobilityResult`` and the pair forces.

    Attributes:
        mobility: the final particle motion; its ``solves`` and ``iterations`` are summed over
            every mobility call made.
        pair_forces: the lubrication forces.  gmres_iterations: see ``LubricatedResult``.
    """

    mobility: object
    pair_forces: PairForces
    gmres_iterations: int = 0


def lubricated_mobility(
    mobility,
    domain,
    positions: np.ndarray,
    radii: np.ndarray,
    viscosity: float,
    force: np.ndarray | None = None,
    torque: np.ndarray | None = None,
    range_radii: float = 2.2,
    dipole: "bool | str" = "stresslet",
    pairs=None,
    scheme: str = "implicit",
    rtol: float = 1e-4,
    maxiter: int = 20,
) -> LubricatedMobility:
    """``lubricated_velocities`` for a mobility solve that returns a ``MobilityResult``.

    Args:
        mobility: ``(force, torque) -> MobilityResult`` (e.g. ``solve_mobility`` bound to a
            backend and configuration).
        dipole: the FCM dipole model of ``mobility``: "stresslet" (or True) subtracts the
            monopole+dipole resistance of table 2-5, "none"/"torque" (or False) the monopole one
            (a torque-free force-driven pair has no rotlet, so "torque" resolves what monopoles do).
        Other arguments as ``lubricated_velocities``; ``range_radii`` in mean radii.
    """
    if isinstance(dipole, str):
        model = "dipole" if dipole == "stresslet" else "monopole"
    else:
        model = "dipole" if dipole else "monopole"
    lub = Lubrication(range_radii=float(range_radii), viscosity=float(viscosity), model=model)
    calls = []

    def fn(f, t):
        res = mobility(f, t)
        calls.append(res)
        return res.velocity, res.angular_velocity, res.stresslet

    out = lubricated_velocities(fn, domain, positions, radii, lub, force, torque, pairs, scheme, rtol, maxiter)
    last = calls[-1]
    final = dataclasses.replace(
        last, velocity=out.velocity, angular_velocity=out.angular_velocity, stresslet=out.stresslet,
        solves=sum(c.solves for c in calls), iterations=sum(c.iterations for c in calls),
        info={**last.info, "converged": all(c.info.get("converged", True) for c in calls),
              "lubrication_pairs": len(out.pair_forces),
              "lubrication_mobility_calls": out.mobility_calls, "lubrication_residual": out.residual},
    )
    return LubricatedMobility(final, out.pair_forces, out.iterations)


def _pair_forces(lp: LubricationPairs, x: np.ndarray) -> PairForces:
    """Pair forces -R x for pair relative velocities x (P*3,)."""
    x = x.reshape(-1, 3)
    return PairForces(lp.i, lp.j, lp.separation, -np.einsum("pab,pb->pa", lp.resistance, x))


def _gmres_pairs(b, apply_precond, response, lp, rtol, maxiter):
    """Right-preconditioned GMRES for (I + D M D^T R) x = b on the pair relative velocities.

    Each Krylov vector's mobility response (V, Omega, S) is kept, so the solution's particle
    motion is their combination with the GMRES coefficients: no extra solve at the end.
    Returns x (P*3,), the response tuple, iterations, relative residual.
    """
    bnorm = np.linalg.norm(b)
    basis = [b / bnorm]
    z_list, resp_list = [], []
    h = np.zeros((maxiter + 1, maxiter))
    y = np.zeros(0)
    res = 1.0
    its = 0
    for k in range(maxiter):
        z = apply_precond(basis[k]).reshape(-1)
        resp = response(z)
        # A z = z + D M D^T R z, and resp = M D^T (-R z)
        w = z - (resp[0][lp.i] - resp[0][lp.j]).reshape(-1)
        z_list.append(z)
        resp_list.append(resp)
        for m in range(k + 1):
            h[m, k] = np.dot(basis[m], w)
            w = w - h[m, k] * basis[m]
        h[k + 1, k] = np.linalg.norm(w)
        its = k + 1
        rhs = np.zeros(k + 2)
        rhs[0] = bnorm
        y, *_ = np.linalg.lstsq(h[: k + 2, : k + 1], rhs, rcond=None)
        res = np.linalg.norm(rhs - h[: k + 2, : k + 1] @ y) / bnorm
        if res <= rtol or h[k + 1, k] <= 1e-14 * bnorm:
            break
        basis.append(w / h[k + 1, k])
    x = sum(yk * zk for yk, zk in zip(y, z_list))
    resp = tuple(sum(yk * r[c] for yk, r in zip(y, resp_list)) for c in range(3))
    return x, resp, its, res
