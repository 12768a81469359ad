"""Particulate (solid-phase) viscosity of a sheared inertial suspension (thesis section 6.3).

In simple shear u = gamma y e_x the particle phase carries the shear stress
sigma_12 = rho_p phi T_12 + theta_12 (eq 3-30: kinetic plus collisional, both positive in
compression), and its viscosities are mu = -sigma_12 / gamma.  Everything here is in the
thesis's units, mu / (rho_p phi gamma a^2), with T in (gamma a)^2, St = gamma tau_p,
eta = (1 + e)/2 and pg = phi g0 (Carnahan-Starling g0, ``theory.g0_carnahan_starling``).

Derivations (checked with sympy; tests/test_particulate_viscosity.py solves the unreduced
equations with a root-finder)
-----------------------------------------------------------------------------------------
Full solution, eq 3-63.  mu_kin = -T_12 with T_12 = T a_12 from the moment equations 3-32 to
3-34 (``theory.anisotropy``, eq 3-38).  Writing eq 3-38's a_12 with lambda = -a_22 (eq 3-59),
1/(gamma tau_c) = 12 pg sqrt(T)/sqrt(pi) (eq 3-43) and eta = (1 + e)/2 gives exactly eq 3-63::

    mu_kin = T (2/St + sigma_c/(gamma tau_c))^-1 {(1 + pg phi_c) - lambda (1 + (8/5) pg eta)}

with sigma_c = (1+e)(3-e)/5 and phi_c = (2/5)(1+e)(3e-1): 2 omega_eta = sigma_c/(gamma tau_c),
and 4 eta - (12/5) eta (3 - 2 eta) = phi_c.  Eq 3-63 as printed is right.

Collisional viscosity, eq 3-69.  The 12 component of the Enskog collisional stress (eq 3-34,
the same as eq 3-57), with e_12 = gamma/2, is
theta_12/(rho_p phi) = pg eta [(8/5) T_12 - (16/(5 sqrt(pi))) a gamma sqrt(T)], so::

    mu_coll = (4/5) pg (1 + e) [mu_kin + (2/sqrt(pi)) sqrt(T)]

which is eq 3-69 as printed.

Energy balance.  The trace of eq 3-32 (eq 3-65) is the fluctuation energy balance: the shear's
work on the particle phase, -gamma sigma_12, is dissipated by drag and inelastic collisions::

    mu_kin + mu_coll = 3 T/St + (24/sqrt(pi)) pg eta (1 - eta) T^(3/2)

For e = 1 the DPS obeys it exactly (-gamma sigma_12 = 3 rho_p phi T/tau_p: between
collisions d|v''|^2/dt = -2|v''|^2/tau_p - 2 gamma v''_x v''_y, and an elastic collision
changes sum m|v''|^2/2 by -gamma r_y J_x), so it tests the sign and the per-volume
normalisation of the measured stresses without any kinetic theory (``energy_balance_viscosity``).

Boussinesq model, eqs 3-64 to 3-68.  With isotropic normal stresses (a_22 = 0, a_12 = T_12/T)
eq 3-32 keeps two equations: the 12 component (eq 3-66; theta_22 = theta_kk/3 = 4 rho_p phi pg
eta T) gives eq 3-68, mu_kin = T (2/St + sigma_c t)^-1 (1 + pg phi_c) with
t = 1/(gamma tau_c), and the trace (eq 3-65, chi_kk = -(48/sqrt(pi)) rho_p phi pg eta (1 - eta)
T^(3/2)) then is t times the cubic of eq 3-67, c3 t^3 + c2 t^2 + c1 t + c0 = 0 with c3, c2, c0
as printed and::

    c1 = 12/St^2 - 2 (1 + pg phi_c)(1 + (4/5) pg (1 + e)) - 192/(5 pi) pg^2 (1 + e) sigma_c

Thesis misprint: eq 3-67 prints + 2 (1 + pg phi_c)(...) in c1.  That term is the shear
production -2 gamma T_12 (1 + (8/5) pg eta) and must carry the sign of the other production term
c0 < 0; with the printed sign the positive root is t ~ 1/St at large St, T_mod ~ St^-2, where
the model must approach the ignited state T ~ St^2 (the printed root at St = 10, phi = 0.2 is
2e-4 of the full solution's T; with the sign corrected it is 2.3% above it).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from . import theory


@dataclass(frozen=True)
class Viscosities:
    """Particulate viscosities mu / (rho_p phi gamma a^2) and the temperature T / (gamma a)^2 they use."""

    kinetic: float
    collisional: float
    temperature: float

    @property
    def total(self) -> float:
        """mu_s = mu_kin + mu_coll (eq 3-70)."""
        return self.kinetic + self.collisional

    def to_dict(self) -> dict:
        return {**asdict(self), "total": self.total}


def _g0(phi: float, g0: float | None) -> float:
    return float(theory.g0_carnahan_starling(phi)) if g0 is None else float(g0)


def collision_rate(T: float, phi: float, g0: float | None = None) -> float:
    """t = 1/(gamma tau_c) = 12 phi g0 sqrt(T)/sqrt(pi) for T in (gamma a)^2 (eqs 3-43, 3-67)."""
    return 12.0 * phi * _g0(phi, g0) * math.sqrt(T) / math.sqrt(math.pi)


def sigma_c(e: float) -> float:
    """sigma_c = (1 + e)(3 - e)/5 (after eq 3-60)."""
    return (1.0 + e) * (3.0 - e) / 5.0


def phi_c(e: float) -> float:
    """phi_c = (2/5)(1 + e)(3e - 1) (after eq 3-63)."""
    return 0.4 * (1.0 + e) * (3.0 * e - 1.0)


# ----------------------------------------------------------------------------------------
# Full moment solution (eqs 3-37, 3-38, 3-63)
# ----------------------------------------------------------------------------------------
def full_temperature(St: float, phi: float, e: float = 1.0, g0: float | None = None) -> float:
    """Ignited T/(gamma a)^2 of the full moment equations: eq 3-35 (e = 1) or the derived eq 3-37."""
    g = _g0(phi, g0)
    return theory.ignited_temperature(St, phi, g) if e >= 1.0 else theory.inelastic_temperature(St, phi, e, g)


def kinetic_viscosity_eq363(T: float, St: float, phi: float, lam: float, e: float = 1.0,
                            g0: float | None = None) -> float:
    """Eq 3-63 as printed: mu_kin = T (2/St + sigma_c t)^-1 {(1 + pg phi_c) - lambda (1 + 8/5 pg (1+e)/2)}.

    T/(gamma a)^2 and the anisotropy lambda = -a_22 (eq 3-59) of the state; t from ``collision_rate``.
    """
    pg = phi * _g0(phi, g0)
    denom = 2.0 / St + sigma_c(e) * collision_rate(T, phi, g0)
    return T / denom * ((1.0 + pg * phi_c(e)) - lam * (1.0 + 0.8 * pg * (1.0 + e)))


def collisional_viscosity(mu_kin: float, T: float, phi: float, e: float = 1.0, g0: float | None = None) -> float:
    """Eq 3-69: mu_coll = (4/5) phi g0 (1 + e) (mu_kin + 2 sqrt(T)/sqrt(pi)), thesis units."""
    return 0.8 * phi * _g0(phi, g0) * (1.0 + e) * (mu_kin + 2.0 * math.sqrt(T) / math.sqrt(math.pi))


def full_viscosity(St: float, phi: float, e: float = 1.0, g0: float | None = None) -> Viscosities:
    """Kinetic (eq 3-63: -T_12 of the solved moment equations), collisional (eq 3-69) viscosity."""
    T = full_temperature(St, phi, e, g0)
    T12 = T * theory.anisotropy(St, phi, T, e, g0)[0, 1]
    mu_kin = -T12
    return Viscosities(mu_kin, collisional_viscosity(mu_kin, T, phi, e, g0), T)


def energy_balance_viscosity(T: float, St: float, phi: float, e: float = 1.0, g0: float | None = None) -> float:
    """Total viscosity from the trace of eq 3-32 (eq 3-65): 3T/St + (24/sqrt(pi)) pg eta (1-eta) T^(3/2).

    Exact for the elastic DPS (the module docstring); with e < 1 the collisional dissipation is
    the kinetic theory's chi_kk.
    """
    eta = 0.5 * (1.0 + e)
    pg = phi * _g0(phi, g0)
    return 3.0 * T / St + 24.0 / math.sqrt(math.pi) * pg * eta * (1.0 - eta) * T**1.5


# ----------------------------------------------------------------------------------------
# Boussinesq model (eqs 3-64 to 3-68)
# ----------------------------------------------------------------------------------------
def boussinesq_cubic_coefficients(St: float, phi: float, e: float = 1.0, g0: float | None = None,
                                  printed: bool = False) -> np.ndarray:
    """(c3, c2, c1, c0) of eq 3-67 in t = 1/(gamma tau_c), derived from eqs 3-65/3-66.

    ``printed=True`` gives the thesis's c1 (its sign misprint, module docstring), for the tests.
    """
    pg = phi * _g0(phi, g0)
    s, p = sigma_c(e), phi_c(e)
    production = 2.0 * (1.0 + pg * p) * (1.0 + 0.8 * pg * (1.0 + e))
    c3 = (1.0 - e * e) * s
    c2 = 2.0 / St * (1.0 - e * e) + 6.0 / St * s
    c1 = 12.0 / St**2 + (production if printed else -production) - 192.0 / (5.0 * math.pi) * pg**2 * (1.0 + e) * s
    c0 = -384.0 / (5.0 * math.pi) * pg**2 * (1.0 + e) / St
    return np.array([c3, c2, c1, c0])


def boussinesq_temperature(St: float, phi: float, e: float = 1.0, g0: float | None = None,
                           printed: bool = False) -> float:
    """T_mod/(gamma a)^2 of eq 3-67: the largest positive root t, T = pi t^2/(12 phi g0)^2."""
    g = _g0(phi, g0)
    c = np.trim_zeros(boussinesq_cubic_coefficients(St, phi, e, g, printed), "f")
    roots = np.roots(c)
    real = roots[np.abs(roots.imag) <= 1e-9 * np.maximum(np.abs(roots), 1e-300)].real
    t = float(np.max(real[real > 0.0]))
    return math.pi * t * t / (12.0 * phi * g) ** 2


def boussinesq_viscosity(St: float, phi: float, e: float = 1.0, g0: float | None = None) -> Viscosities:
    """Eq 3-68, mu_kin = T_mod (2/St + sigma_c t)^-1 (1 + pg phi_c), and eq 3-69 at T_mod."""
    T = boussinesq_temperature(St, phi, e, g0)
    mu_kin = kinetic_viscosity_eq363(T, St, phi, 0.0, e, g0)  # eq 3-63 with lambda = 0 is eq 3-68
    return Viscosities(mu_kin, collisional_viscosity(mu_kin, T, phi, e, g0), T)


# ----------------------------------------------------------------------------------------
# Measured viscosities (DPS statistics)
# ----------------------------------------------------------------------------------------
def measured_viscosity(kinetic_stress: np.ndarray, collisional_stress: np.ndarray, shear_rate: float,
                       volume_fraction: float, particle_density: float, radius: float,
                       relaxation_time: float, restitution: float = 1.0,
                       drag_dissipation: float | None = None) -> dict | None:
    """Particulate shear stress and viscosities of a sheared run, for results.json ``statistics``.

    kinetic_stress (3,3) = rho_p phi T_ij (mass-weighted) and collisional_stress (3,3) = theta_ij
    (positive in compression, per unit volume), with the run's particle_density rho_p; radius a
    (the mean one).  Returns None without shear.  Keys: ``shear_stress`` sigma_12 of each part
    (kinetic, collisional, total), ``viscosity`` -sigma_12/gamma in the scene's units,
    ``viscosity_thesis_units`` the same over rho_p phi gamma a^2, ``energy_balance`` the ratio of
    the shear work -gamma sigma_12 to the drag dissipation (exactly 1 in the steady state of
    elastic spheres in a Lees-Edwards box; inelastic collisions make it exceed 1), and ``theory``
    (``theory_viscosity`` at St = |gamma| tau_p, thesis units; relaxation_time is species 0's).
    drag_dissipation: the drag's power per unit volume, sum over species of rho_p phi_s tr(T_s)/tau_s
    (``dps_stats.drag_dissipation``); None: tr(kinetic_stress)/relaxation_time, one tau_p for all.
    """
    gam = float(shear_rate)
    kin = float(np.asarray(kinetic_stress)[0, 1])
    coll = float(np.asarray(collisional_stress)[0, 1])
    if gam == 0.0 or not (math.isfinite(kin) and math.isfinite(coll)):
        return None
    stress = {"kinetic": kin, "collisional": coll, "total": kin + coll}
    mu = {k: -v / gam for k, v in stress.items()}
    scale = particle_density * volume_fraction * abs(gam) * radius**2
    out = {"shear_stress": stress, "viscosity": mu,
           "viscosity_thesis_units": {k: v / scale for k, v in mu.items()} if scale > 0 else None,
           "energy_balance": None, "theory": None}
    if math.isfinite(relaxation_time):
        drag = (float(np.trace(np.asarray(kinetic_stress))) / relaxation_time if drag_dissipation is None
                else float(drag_dissipation))
        if drag > 0.0:
            out["energy_balance"] = -gam * stress["total"] / drag
        if volume_fraction > 0.0:
            out["theory"] = theory_viscosity(abs(gam) * relaxation_time, volume_fraction, restitution)
    return out


def theory_viscosity(stokes_number: float, volume_fraction: float, restitution: float) -> dict | None:
    """The full solution's and the Boussinesq model's viscosities (thesis units) for results.json,
    or None where the ignited equations have no positive root."""
    try:
        return {"full": full_viscosity(stokes_number, volume_fraction, restitution).to_dict(),
                "boussinesq": boussinesq_viscosity(stokes_number, volume_fraction, restitution).to_dict()}
    except (ValueError, IndexError, ZeroDivisionError, FloatingPointError):
        return None


def block_viscosities(cumulative: list[dict], shear_rate: float, scale: float) -> np.ndarray:
    """Viscosities (kinetic, collisional, total) of consecutive blocks, shape (K-1, 3).

    cumulative: K ``dps.statistics`` dicts of one run taken at increasing times (each averages
    from the start of the statistics; the first may come before the warm-up ends); a block's stresses are the differences of the running sums
    (samples for the kinetic stress, time for the collisional), the kinetic one up to the
    O(mean velocity^2) correction of the mean subtraction.  scale divides the viscosities, e.g.
    rho_p phi gamma a^2 for thesis units.
    """
    out = []
    for a, b in zip(cumulative, cumulative[1:]):
        if b["samples"] <= a["samples"]:
            raise ValueError("block_viscosities: each statistics dict needs more samples than the one before")
        # before the warm-up ends the sums are empty (and averaging_time counts from t = 0)
        na, nb = a["samples"], b["samples"]
        ta = a["averaging_time"] if na > 0 else 0.0
        kin_a = a["kinetic_stress"][0][1] * na if na > 0 else 0.0
        coll_a = a["collisional_stress"][0][1] * ta if ta > 0 else 0.0
        kin = (b["kinetic_stress"][0][1] * nb - kin_a) / (nb - na)
        coll = (b["collisional_stress"][0][1] * b["averaging_time"] - coll_a) / (b["averaging_time"] - ta)
        out.append([-kin / shear_rate / scale, -coll / shear_rate / scale, -(kin + coll) / shear_rate / scale])
    return np.asarray(out)
