"""Restitution that depends on the impact velocity (thesis section 7.2, eqs 3-100 to 3-107).

The law
-------
Legendre et al. (2005) fold the damping of the fluid film drained between approaching
surfaces into a restitution coefficient that falls with the impact Stokes number (eq 3-100)::

    e = e_max exp(-beta / St_imp),     St_imp = m* V_imp / (6 pi mu a*^2)          (eq 3-101)

with V_imp the normal relative speed before the impact (undisturbed by the fluid), beta = 35
from the experiments of Joseph et al. (2001) and Richard & Quere (2000), and, following Yang &
Hunt (2006), the reduced mass and radius m* = m_i m_j/(m_i + m_j), a* = a_i a_j/(a_i + a_j) for
two spheres (m* = m, a* = a at a wall).  For two equal spheres St_imp = 2 tau_p V_imp/a, so
(eq 3-102)::

    e_pp = e_max exp(-V_L / V_imp),    V_L = (beta/2) a / tau_p.

In general ``e = e_max exp(-V_c/V_imp)`` with the pair's speed scale V_c = 6 pi mu beta a*^2/m*
(``speed_scale``); the DPS kernels evaluate it per collision (``dps_kernels``).

Kinetic theory of its distribution (eqs 3-103 to 3-107)
-------------------------------------------------------
For an isotropic Maxwellian of variance T per component, the relative velocity g = c_B - c_A
has variance 2T per component and collisions sample the normal speed u = -g.k with the flux
weight u (eq 3-103), so the impact-speed density over collisions is::

    f_u(u) = u/(2T) exp(-u^2/(4T)),            P(u < U) = 1 - exp(-U^2/(4T)).

e(u) is increasing, so the restitution's distribution follows by the change of variables of
eq 3-105; with L = ln(e_max/e) and T* = T/V_L^2::

    P(e_pp < e) = 1 - exp(-1/(4 T* L^2)),      f(e) = exp(-1/(4 T* L^2)) / (2 T* e L^3),

normalised on (0, e_max).  **Thesis misprint:** eq 3-106 prints 8 T* and 16 T* where this has
2 T* and 4 T*, i.e. it is this density at 4 T* (impact speeds twice as large: the impact speed
of the printed form has the variance 8T, not 2T).  The mean restitution (eq 3-107) is, with
x = u/(2 sqrt T) and b = V_L/(2 sqrt T) = 1/(2 sqrt T*)::

    <e_pp> = e_max int_0^inf 2x exp(-x^2 - b/x) dx,     <e_pp^2> = e_max^2 (the same at 2b).

Both assume molecular chaos and a Maxwellian of the fluctuations alone: in shear the mean
relative velocity across a contact, about 2 gamma a, adds to g, so the theory needs
T >> (gamma a)^2 (high St).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass

import numpy as np
from scipy import integrate

#: The smallest restitution the event-driven collisions run with: e = 0 leaves a pair exactly at
#: rest relative to each other in contact, a degenerate event the contact search re-finds without
#: end (``dps.simulate`` raises a constant e to it; the impact law is floored to it per collision).
MIN_EVENT_RESTITUTION = 1e-3
#: The impact law's coefficient of Legendre et al. (2005), fitted to the experiments (eq 3-100).
LEGENDRE_BETA = 35.0
#: Bins of the per-collision restitution histogram of a run (``statistics["restitution"]``).
HISTOGRAM_EDGES = np.linspace(0.0, 1.0, 21)

_TABLE_KEYS = ("model", "e_max", "beta")


# ----------------------------------------------------------------------------------------
# The law and its scene form
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RestitutionLaw:
    """Normal restitution of the DPS collisions.

    model: "constant" (e = e_max for every impact) or "impact" (eq 3-100)
    e_max: the constant e, or the dry restitution e_max of the impact law, in [0, 1]
    beta:  the impact law's beta (eq 3-100); 0 for "constant"
    """

    model: str = "constant"
    e_max: float = 1.0
    beta: float = 0.0

    @property
    def is_constant(self) -> bool:
        return self.model == "constant"


def restitution_problems(value, key: str = "model.restitution") -> list[str]:
    """One line per problem of a scene's restitution: a number in [0, 1], or a table
    ``{model = "impact", e_max = 1.0, beta = 35.0}`` (e_max in [0, 1], default 1; beta > 0,
    default LEGENDRE_BETA) or ``{model = "constant", e_max = e}``."""
    if _is_number(value):
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            return [f"{key} = {value!r}: must lie in [0, 1] (0: perfectly inelastic)"]
        return []
    if not isinstance(value, dict):
        return [f"{key} = {value!r}: give a number in [0, 1] or a table "
                '{model = "impact", e_max = 1.0, beta = 35.0}']
    problems = []
    for k in value:
        if k not in _TABLE_KEYS:
            guess = difflib.get_close_matches(str(k), _TABLE_KEYS, n=1)
            hint = f"; did you mean {key}.{guess[0]}?" if guess else f"; valid keys: {', '.join(_TABLE_KEYS)}"
            problems.append(f"unknown key {key}.{k}{hint}")
    model = value.get("model")
    if model not in ("impact", "constant"):
        problems.append(f"{key}.model = {model!r}: must be \"impact\" (eq 3-100: e = e_max exp(-beta/St_imp)) "
                        "or \"constant\"")
    e_max = value.get("e_max", 1.0)
    if not (_is_number(e_max) and math.isfinite(e_max) and 0.0 <= e_max <= 1.0):
        problems.append(f"{key}.e_max = {e_max!r}: must be a number in [0, 1]")
    if "beta" in value:
        beta = value["beta"]
        if model == "constant":
            problems.append(f"{key}.beta applies to model = \"impact\"")
        elif not (_is_number(beta) and math.isfinite(beta) and beta > 0.0):
            problems.append(f"{key}.beta = {beta!r}: must be a positive number (Legendre et al. 2005: "
                            f"{LEGENDRE_BETA:g})")
    return problems


def parse_restitution(value) -> RestitutionLaw:
    """The RestitutionLaw of a scene's ``model.restitution`` (ValueError listing the problems)."""
    problems = restitution_problems(value)
    if problems:
        raise ValueError("; ".join(problems))
    if _is_number(value):
        return RestitutionLaw("constant", float(value), 0.0)
    model = value["model"]
    beta = float(value.get("beta", LEGENDRE_BETA)) if model == "impact" else 0.0
    return RestitutionLaw(model, float(value.get("e_max", 1.0)), beta)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# ----------------------------------------------------------------------------------------
# Evaluating the law
# ----------------------------------------------------------------------------------------
def speed_scale(beta: float, viscosity: float, reduced_radius: float, reduced_mass: float) -> float:
    """V_c = 6 pi mu beta a*^2 / m*, so that beta/St_imp = V_c/V_imp (eqs 3-100, 3-101).

    Two equal spheres (a* = a/2, m* = m/2) give V_L = (beta/2) a/tau_p (eq 3-102); a wall
    (a* = a, m* = m) gives beta a/tau_p.
    """
    return 6.0 * math.pi * viscosity * beta * reduced_radius**2 / reduced_mass


def impact_restitution(speed, e_max: float, scale: float):
    """e = e_max exp(-V_c / V_imp) (eq 3-100 with ``speed_scale``), elementwise; 0 at V_imp = 0."""
    u = np.asarray(speed, dtype=float)
    with np.errstate(divide="ignore"):
        return e_max * np.exp(-scale / u)


def implied_viscosity(particle_density: float, radius: float, relaxation_time: float) -> float:
    """mu = 2 rho_p a^2 / (9 tau_p), the fluid viscosity of tau_p = m/(6 pi mu a) (eq 3-4); 0 without drag."""
    return 0.0 if math.isinf(relaxation_time) else 2.0 * particle_density * radius**2 / (9.0 * relaxation_time)


# ----------------------------------------------------------------------------------------
# Kinetic theory of the distribution (eqs 3-103 to 3-107)
# ----------------------------------------------------------------------------------------
def impact_speed_pdf(u, T: float):
    """Density over collisions of the normal impact speed u >= 0 of a Maxwellian of variance T
    per component: u/(2T) exp(-u^2/(4T)) (eqs 3-103, 3-104)."""
    u = np.asarray(u, dtype=float)
    return u / (2.0 * T) * np.exp(-u * u / (4.0 * T))


def restitution_cdf(e, T_star: float, e_max: float = 1.0):
    """P(e_pp < e) = 1 - exp(-1/(4 T* ln^2(e_max/e))) over collisions, T* = T/V_L^2 (0 <= e <= e_max)."""
    e = np.clip(np.asarray(e, dtype=float), 0.0, e_max)
    with np.errstate(divide="ignore"):
        L = np.log(e_max / e)
        return np.where(e >= e_max, 1.0, -np.expm1(-1.0 / (4.0 * T_star * L * L)))


def restitution_pdf(e, T_star: float, e_max: float = 1.0):
    """f(e_pp) = exp(-1/(4 T* L^2)) / (2 T* e L^3), L = ln(e_max/e): eq 3-106 as derived
    (the thesis prints 8 T* and 16 T* for 2 T* and 4 T*: ``printed_restitution_pdf``)."""
    e = np.asarray(e, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        L = np.log(e_max / e)
        f = np.exp(-1.0 / (4.0 * T_star * L * L)) / (2.0 * T_star * e * L**3)
    return np.where((e > 0.0) & (e < e_max), f, 0.0)


def printed_restitution_pdf(e, T_star: float):
    """Eq 3-106 as the thesis prints it (e_max = 1): -exp(-1/(16 T* ln^2 e)) / (8 T* e ln^3 e),
    which is ``restitution_pdf`` at 4 T*."""
    return restitution_pdf(e, 4.0 * T_star)


def histogram_probabilities(T_star: float, e_max: float = 1.0, edges: np.ndarray = HISTOGRAM_EDGES) -> np.ndarray:
    """Probability of each bin of ``edges`` (K+1,) under the derived distribution, shape (K,)."""
    return np.diff(restitution_cdf(edges, T_star, e_max))


def mean_restitution(T_star: float, e_max: float = 1.0, power: int = 1) -> float:
    """<e_pp^power> over collisions (eq 3-107), by quadrature of e(u)^power f_u(u).

    With x = u/(2 sqrt T) and b = power/(2 sqrt T*): e_max^power int_0^inf 2x exp(-x^2 - b/x) dx.
    """
    if T_star <= 0.0:
        return 0.0
    b = power / (2.0 * math.sqrt(T_star))
    if b == 0.0:
        return e_max**power
    # the integrand peaks near x = (b/2)^(1/3) (for large b) and is negligible past x = 7 + that
    peak = max((0.5 * b) ** (1.0 / 3.0), 1.0)
    val, _ = integrate.quad(lambda x: 2.0 * x * math.exp(-x * x - b / x) if x > 0.0 else 0.0,
                            0.0, peak + 8.0, points=[peak], limit=200, epsabs=1e-14, epsrel=1e-12)
    return e_max**power * val



def energy_restitution(T_star: float, e_max: float = 1.0) -> float:
    """The constant e that dissipates as the law does: e_E^2 = <u^2 e^2>/<u^2> over collisions,
    the collisional loss (1 - e^2) weighted by the impact energy (eq 3-98).  With x and b as
    in ``mean_restitution``: e_E^2 = e_max^2 2 int_0^inf x^3 exp(-x^2 - 2b/x) dx (<u^2> = 4T).

    Fast impacts carry the energy and have e near e_max, so e_E > <e_pp>; eq 3-37 at e_E, not at
    <e_pp> (fig 3-28), is the ignited temperature of the law (docs/dps.md).
    """
    if T_star <= 0.0:
        return 0.0
    b2 = 1.0 / math.sqrt(T_star)  # 2b
    peak = max(b2 ** (1.0 / 3.0), 1.5)
    val, _ = integrate.quad(lambda x: 2.0 * x**3 * math.exp(-x * x - b2 / x) if x > 0.0 else 0.0,
                            0.0, peak + 8.0, points=[peak], limit=200, epsabs=1e-14, epsrel=1e-12)
    return e_max * math.sqrt(val)


# ----------------------------------------------------------------------------------------
# A run's per-collision statistics
# ----------------------------------------------------------------------------------------
def collision_statistics(acc: np.ndarray, hist: np.ndarray, edges: np.ndarray = HISTOGRAM_EDGES) -> dict:
    """results.json block of the restitutions a run applied, for "pairs" and "walls": the impacts
    at or above the TC speed (``collisions``), their mean <e> and <e^2> and histogram (counts (K,)
    on ``histogram_edges`` (K+1,)), and the slower ones that rebounded elastically instead
    (``elastic_impacts``, not in the mean: ``DPSConfig.elastic_speed``); acc (2,4) and hist (2,K)
    as ``dps_kernels.impact_restitution`` fills them."""
    out = {"histogram_edges": np.asarray(edges, dtype=float).copy()}
    for row, name in enumerate(("pairs", "walls")):
        n = float(acc[row, 0])
        out[name] = {"collisions": int(n), "mean": float(acc[row, 1] / n) if n else None,
                     "mean_square": float(acc[row, 2] / n) if n else None,
                     "elastic_impacts": int(acc[row, 3]), "histogram": hist[row].astype(np.int64).copy()}
    return out
