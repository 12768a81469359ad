"""Closed-form predictions the simulations are compared with.

Suspension viscosity (thesis chapter 2): Einstein, Batchelor-Green, Krieger-Dougherty, and the
Batchelor-Green far-field pair mobility functions A, B, C (eq 2-29).

Kinetic theory of sheared inertial suspensions (thesis chapter 3, Sangani et al. 1996,
Tsao & Koch 1995): the radial distribution at contact g0 (eqs 3-47, 3-48), the ignited-state
cubic (eq 3-35) and its inelastic quartic (eq 3-37) with the anisotropy coefficients (eq 3-38),
the quenched state (eq 3-52), the transition equation (eq 3-54), collision times (eqs 3-43,
3-56), and the stresses of section 6 (eqs 3-57, 3-59 to 3-61).

Units.  Chapter 3 makes time dimensionless with the shear rate gamma and length with the radius
a, so the kinetic-theory functions take the Stokes number St = gamma tau_p and return the
granular temperature as T / (gamma a)^2; multiply by (gamma a)^2 for the scene's units.

Thesis misprints corrected here: Carnahan-Starling is g0 = (1 - phi/2)/(1 - phi)^3 (eq 3-47
prints a plus sign).  In eq 3-37 the symbols ``chi`` and ``St-bar`` are read as g0 and St: with
that reading the quartic at e = 1 is exactly (9/St) times the cubic 3-35, which the tests check.
"""

from __future__ import annotations

import math

import numpy as np

# ----------------------------------------------------------------------------------------
# Radial distribution at contact
# ----------------------------------------------------------------------------------------


def g0_carnahan_starling(phi: float | np.ndarray) -> float | np.ndarray:
    """Carnahan & Starling (1969) pair distribution at contact, g0 = (1 - phi/2)/(1 - phi)^3.

    Thesis eq 3-47 with its sign corrected (the thesis prints 1 + phi/2).  g0 -> 1 + 5 phi/2
    as phi -> 0, the exact second virial coefficient of hard spheres.
    """
    phi = np.asarray(phi, dtype=float)
    return _scalar((1.0 - 0.5 * phi) / (1.0 - phi) ** 3)


def g0_lun_savage(phi: float | np.ndarray, phi_m: float = 0.64) -> float | np.ndarray:
    """Lun & Savage (1986) g0 = (1 - phi/phi_m)^(-2.5 phi_m), diverging at close packing (eq 3-48)."""
    phi = np.asarray(phi, dtype=float)
    return _scalar((1.0 - phi / phi_m) ** (-2.5 * phi_m))


def _scalar(x: np.ndarray) -> float | np.ndarray:
    return float(x) if np.ndim(x) == 0 else x


# ----------------------------------------------------------------------------------------
# Viscosity closed forms (chapter 2)
# ----------------------------------------------------------------------------------------


def einstein_viscosity(phi: float | np.ndarray) -> float | np.ndarray:
    """Einstein's relative viscosity mu_eff/mu = 1 + 5/2 phi (dilute rigid spheres)."""
    return _scalar(1.0 + 2.5 * np.asarray(phi, dtype=float))


def batchelor_green_viscosity(phi: float | np.ndarray, K: float = 6.2) -> float | np.ndarray:
    """Relative viscosity 1 + 5/2 phi + K phi^2 (eq 2-54).

    K = 6.2 is Batchelor's (1977) value for Brownian spheres in pure straining, the one the
    thesis plots in fig 2-21; Batchelor & Green (1972b) give K = 7.6 for non-Brownian spheres
    in pure straining (thesis section 2, after eq 2-54).
    """
    phi = np.asarray(phi, dtype=float)
    return _scalar(1.0 + 2.5 * phi + K * phi**2)


def krieger_dougherty(phi: float | np.ndarray, phi_m: float = 0.7, intrinsic: float = 2.5) -> float | np.ndarray:
    """Krieger-Dougherty relative viscosity (1 - phi/phi_m)^(-[mu] phi_m), [mu] = intrinsic viscosity.

    Reduces to Einstein's 1 + [mu] phi at first order in phi; diverges at phi_m.
    """
    phi = np.asarray(phi, dtype=float)
    return _scalar((1.0 - phi / phi_m) ** (-intrinsic * phi_m))


def batchelor_green_ABC(r_over_a, size_ratio: float = 1.0):
    """Far-field Batchelor-Green functions A, B, C of two spheres in a linear flow (eq 2-29).

    r_over_a: centre distance r / a1 (scalar or array); size_ratio = a2 / a1.
    A and B give the radial and tangential parts of the relative velocity (eq 2-25), C the
    rotation (eq 2-26, normalised as in eq 2-28).  Truncated at O(r^-6) as in the thesis; for
    equal spheres A = 5/r^3 - 8/r^5 + 25/r^6, B = 16/(3 r^5), C = 5/(2 r^3) - 25/(4 r^6).

    The thesis prints C = 25 a2^3/(2 r^3): a misprint.  The stresslet S = (20/3) pi mu a^3 E of
    one sphere rotates the fluid at the other by (5/2)(a/r)^3 r x (E.r)/r^2, which in the
    normalisation of eq 2-28 is C = (5/2)(a2/r)^3; spectral FCM approaches it (C r^3 = 2.30,
    2.36, 2.42, 2.48 at r/a = 2.5, 3, 4, 6; tests/test_pair_shear.py).
    Returns (A, B, C) with the shape of r_over_a.
    """
    r = np.asarray(r_over_a, dtype=float)
    a1, a2 = 1.0, float(size_ratio)
    A = (2.5 * (a1**3 + a2**3) / r**3
         - 0.5 * (3.0 * (a1**5 + a2**5) + 5.0 * a1**2 * a2**2 * (a1 + a2)) / r**5
         + 25.0 * a1**3 * a2**3 / r**6)
    B = (a1**5 + a2**5) / r**5 + (5.0 / 3.0) * a1**2 * a2**2 * (a1 + a2) / r**5
    C = 2.5 * a2**3 / r**3 - 6.25 * a1**3 * a2**3 / r**6
    return _scalar(A), _scalar(B), _scalar(C)


# ----------------------------------------------------------------------------------------
# Ignited state (kinetic theory, Grad's moment method)
# ----------------------------------------------------------------------------------------


def _positive_real_roots(coeffs: np.ndarray) -> np.ndarray:
    """Real positive roots of a polynomial (highest degree first), sorted ascending."""
    coeffs = np.trim_zeros(np.asarray(coeffs, dtype=float), "f")
    roots = np.roots(coeffs)
    scale = np.maximum(np.abs(roots), 1e-300)
    real = roots[np.abs(roots.imag) <= 1e-9 * scale].real
    return np.sort(real[real > 0.0])


def ignited_cubic_coefficients(St: float, phi: float, g0: float | None = None) -> np.ndarray:
    """Coefficients (c3, c2, c1, c0) of the elastic ignited-state cubic in omega (eq 3-35).

    omega = 24/(5 sqrt(pi)) phi g0 sqrt(T)/(gamma a) (eq 3-36); e = 1.
    """
    g = g0_carnahan_starling(phi) if g0 is None else g0
    pg2 = phi**2 * g**2
    return np.array([
        1.0,
        2.0 / St - St / 6.0 * (1.0 + 1.6 * phi * g) ** 2 - 128.0 / (25.0 * math.pi) * St * pg2,
        1.0 / St**2 - 256.0 / (25.0 * math.pi) * pg2,
        -128.0 / (25.0 * math.pi) / St * pg2,
    ])


def omega_to_temperature(omega, phi: float, g0: float, eta: float = 1.0):
    """T/(gamma a)^2 from omega_eta = 24/(5 sqrt(pi)) phi g0 eta (2 - eta) sqrt(T)/(gamma a) (eqs 3-36, 3-37)."""
    sqrt_t = np.asarray(omega) * 5.0 * math.sqrt(math.pi) / (24.0 * phi * g0 * eta * (2.0 - eta))
    return _scalar(sqrt_t**2)


def ignited_roots(St: float, phi: float, g0: float | None = None) -> np.ndarray:
    """All real positive roots of eq 3-35 as T/(gamma a)^2, ascending (one or three)."""
    g = g0_carnahan_starling(phi) if g0 is None else g0
    omegas = _positive_real_roots(ignited_cubic_coefficients(St, phi, g))
    return np.asarray(omega_to_temperature(omegas, phi, g))


def ignited_temperature(St: float, phi: float, g0: float | None = None) -> float:
    """Granular temperature T/(gamma a)^2 of the ignited state: the largest positive root of eq 3-35."""
    return float(ignited_roots(St, phi, g0)[-1])


def inelastic_quartic_coefficients(St: float, phi: float, e: float, g0: float | None = None) -> np.ndarray:
    """Coefficients (d4, d3, d2, d1, d0) of the inelastic ignited-state quartic in omega_eta (eq 3-37).

    eta = (1 + e)/2, alpha = 384/(25 pi) g0^2 eta^2 (2 - eta), omega_eta as in eq 3-36/3-37.
    Derived here from the moment equations 3-32 to 3-34 in simple shear (the 22, 12 and 11
    components, with a33 = a22 and a11 = -2 a22): the 22 equation gives a22 and the 12 equation
    a12, both linear; the 11 equation then is a quintic in omega_eta, which is (omega_eta + 1/St)
    times this quartic (sympy does the algebra; tests/test_theory.py checks the roots against a
    root-finder on the unreduced system).  d4, d3 and d0 are the thesis's; its d2 and d1 are
    misprinted: d2 lacks the factor (2 - eta) on the alpha phi^2 term and has other eta
    polynomials in its g0 phi terms, and d1's g0 phi term differs; both forms agree at e = 1.
    The DPS decides (St = 10, phi = 0.1-0.2, e = 0.9-0.5): 2.8% RMS from the derived quartic,
    8.1% from the printed one (benchmarks/inelastic_study.py, docs/dps.md).  At e = 1, d4 = 0 and the cubic left is 9/St times
    eq 3-35.
    """
    g = g0_carnahan_starling(phi) if g0 is None else g0
    eta = 0.5 * (1.0 + e)
    alpha = 384.0 / (25.0 * math.pi) * g**2 * eta**2 * (2.0 - eta)
    pg = phi * g
    inv = 1.0 / St
    d4 = 15.0 * (1.0 - eta)
    d3 = (48.0 - 39.0 * eta) * inv
    d2 = (3.0 * (17.0 - 11.0 * eta) * inv**2 - 0.5 * (2.0 * eta + 1.0)
          + 0.8 * pg * (9.0 * eta**3 - 31.0 * eta**2 + 16.0 * eta)
          + 1.28 * pg**2 * (9.0 * eta**4 - 29.0 * eta**3 + 17.0 * eta**2)
          - 3.0 * (2.0 - eta) * alpha * phi**2)
    d1 = 3.0 * (2.0 - eta) * inv * (3.0 * inv**2 - 2.0 * alpha * phi**2
                                    + 0.48 * eta * pg * (1.0 - eta) * (5.0 + 8.0 * eta * pg))
    d0 = -3.0 * alpha * phi**2 * inv**2 * (2.0 - eta)
    return np.array([d4, d3, d2, d1, d0])


def printed_inelastic_temperature(St: float, phi: float, e: float, g0: float | None = None) -> float:
    """T/(gamma a)^2 of eq 3-37 with the thesis's printed d2 and d1: kept only so that studies
    and tests can show the misprint (``inelastic_quartic_coefficients`` is the derived form)."""
    g = g0_carnahan_starling(phi) if g0 is None else g0
    eta = 0.5 * (1.0 + e)
    alpha = 384.0 / (25.0 * math.pi) * g**2 * eta**2 * (2.0 - eta)
    pg, inv = phi * g, 1.0 / St
    c = inelastic_quartic_coefficients(St, phi, e, g).copy()
    c[2] = (3.0 * ((17.0 - 11.0 * eta) * inv**2 - phi**2 * alpha)
            - 0.5 * (1.0 + 1.6 * pg) * (2.0 * eta + 1.0 - 1.6 * pg * (9.0 * eta**3 - 24.0 * eta**2 + 7.0 * eta + 5.0)))
    c[3] = 3.0 * (2.0 - eta) * inv * (3.0 * inv**2 - 2.0 * alpha * phi**2
                                      + 0.8 * pg * (1.0 + 1.6 * pg) * (1.0 - eta) * (3.0 * eta + 1.0))
    return float(omega_to_temperature(_positive_real_roots(c)[-1], phi, g, eta))


def inelastic_temperature(St: float, phi: float, e: float, g0: float | None = None) -> float:
    """Ignited granular temperature T/(gamma a)^2 for restitution e: largest positive root of eq 3-37."""
    g = g0_carnahan_starling(phi) if g0 is None else g0
    eta = 0.5 * (1.0 + e)
    omegas = _positive_real_roots(inelastic_quartic_coefficients(St, phi, e, g))
    return float(omega_to_temperature(omegas[-1], phi, g, eta))


def anisotropy(St: float, phi: float, T: float, e: float = 1.0, g0: float | None = None) -> np.ndarray:
    """Anisotropy a_ij = (T_ij - T delta_ij)/T of the ignited state (eq 3-38), shape (3,3).

    T is the granular temperature T/(gamma a)^2 (e.g. from ``inelastic_temperature``);
    a22 = a33 = -a11/2 and a12 from eq 3-38, with omega_eta from T.
    """
    g = g0_carnahan_starling(phi) if g0 is None else g0
    eta = 0.5 * (1.0 + e)
    w = 24.0 / (5.0 * math.sqrt(math.pi)) * phi * g * eta * (2.0 - eta) * math.sqrt(T)
    inv = 1.0 / St
    a22 = -(5.0 * (1.0 - eta) * w + 3.0 * (2.0 - eta) * inv) / (3.0 * (2.0 - eta) * (w + inv))
    pge = phi * g * eta
    a12 = (-(1.0 + 1.6 * pge) * a22 - (1.0 + 4.0 * pge) + 2.4 * pge * (3.0 - 2.0 * eta)) / (2.0 * (w + inv))
    a = np.diag([-2.0 * a22, a22, a22])
    a[0, 1] = a[1, 0] = a12
    return a


def ignited_kinetic_stress(St: float, phi: float, e: float = 1.0, g0: float | None = None) -> np.ndarray:
    """T_ij/(gamma a)^2 of the ignited state, T (delta_ij + a_ij) (eqs 3-37, 3-38), shape (3,3)."""
    T = inelastic_temperature(St, phi, e, g0) if e < 1.0 else ignited_temperature(St, phi, g0)
    return T * (np.eye(3) + anisotropy(St, phi, T, e, g0))


def sangani_high_stokes_temperature(St: float, phi: float, g0: float | None = None) -> float:
    """Large-St elastic estimate of T/(gamma a)^2 (eq 3-7)."""
    g = g0_carnahan_starling(phi) if g0 is None else g0
    pg = phi * g
    root = 16.0 / (15.0 * math.sqrt(math.pi)) * St * pg * (1.0 + math.pi / 12.0 * (1.0 + 5.0 / (8.0 * pg)) ** 2)
    return root**2


# ----------------------------------------------------------------------------------------
# Quenched state and transition (Tsao & Koch 1995)
# ----------------------------------------------------------------------------------------


def quenched_kinetic_stress(St: float, phi: float) -> np.ndarray:
    """T_ij/(gamma a)^2 of the quenched state (eq 3-52 corrected by a factor 2), shape (3,3).

    Derivation (the 3-32 balance with the collision source 3-51).  In the quenched state the
    spheres move on the streamlines of u = gamma y e_x between collisions, so a sphere meets a
    partner at contact direction k (centre to centre 2a k) with relative velocity
    g = 2a gamma k_y e_x (so g.k = 2a gamma k_x k_y), at the rate n (2a)^2 |g.k| dOmega over the half of the directions
    where g.k < 0; an elastic collision changes its velocity by (g.k) k.  Its velocity variance
    therefore grows at the rate C_ij = n (2a)^2 int_{g.k<0} |g.k| (g.k)^2 k_i k_j dOmega, and
    drag and shear balance it:
        0 = -2 T_ij / tau_p - gamma (T_i2 delta_j1 + T_j2 delta_i1) + C_ij.
    With int |k_x|^a |k_y|^b |k_z|^c dOmega = 2 G((a+1)/2) G((b+1)/2) G((c+1)/2) / G((a+b+c+3)/2):
    C22 = C11 = 512/(315 pi) phi a^2 gamma^3, C33 = C22/4, C12 = -16/35 phi a^2 gamma^3, so
        T22 = 4 T33 = 256/(315 pi) St phi,
        T12 = -128/(315 pi) St^2 phi [1 + 9 pi/(16 St)],
        T11 = 128/(315 pi) St^3 phi [1 + 9 pi/(16 St) + 2/St^2].
    The thesis prints 128/(315 pi), -64/(315 pi) and 64/(315 pi): half of each.  The DPS decides
    for these (tests/test_dps.py: at St = 0.7, phi = 0.02 it gives 1.05 T22 and 1.09 T12 of the
    forms here, 2.1 and 2.2 times the printed ones).
    """
    c = 128.0 / (315.0 * math.pi) * phi
    t11 = c * St**3 * (1.0 + 9.0 * math.pi / (16.0 * St) + 2.0 / St**2)
    t22 = 2.0 * c * St
    t12 = -c * St**2 * (1.0 + 9.0 * math.pi / (16.0 * St))
    return np.array([[t11, t12, 0.0], [t12, t22, 0.0], [0.0, 0.0, 0.25 * t22]])


def quenched_temperature(St: float, phi: float) -> float:
    """Quenched granular temperature T/(gamma a)^2 = 128/(945 pi) St^3 phi [1 + 9 pi/(16 St) + 9/(2 St^2)],
    the trace over 3 of ``quenched_kinetic_stress`` (eq 3-52 corrected by the factor 2 derived there)."""
    return 128.0 / (945.0 * math.pi) * St**3 * phi * (1.0 + 9.0 * math.pi / (16.0 * St) + 4.5 / St**2)


def transition_coefficients(St: float, phi: float, quenched_factor: float = 2.0) -> np.ndarray:
    """Coefficients (d0, d1, d2, d3, d4) of the transition equation in s = sqrt(T)/(gamma a) (eq 3-54).

    d0 s^4 + d1 s^3 + d2 s^2 + d3 s + d4 = 0 with the constant eta = 24/(5 sqrt(pi)).

    Derivation (checked with sympy): eq 3-53 writes each T_ii as an ignited part, linear in T
    with the factor eta s St phi / alpha, plus the quenched source of eq 3-52 with 1/tau_p
    replaced by the drag and the ignited collisions together, alpha = 1 + eta s St phi;
    3 T = T11 + T22 + T33, times alpha^3 / 3937.5 pi^2, is the quartic.  With the quenched
    source as printed (quenched_factor = 1) this gives exactly the printed d0..d4.  The
    quenched source derived in ``quenched_kinetic_stress`` is twice the printed one, which
    doubles every term it brings: the St^3 phi^3 term of d2, and d3 and d4 entirely; d0, d1 and
    the -6 of d2 (drag and ignited collisions) are unchanged.  quenched_factor = 2 (default) is
    that corrected equation, 1 the printed one.
    """
    eta = 24.0 / (5.0 * math.sqrt(math.pi))
    c = 576.0 / (315.0 * math.pi)
    q = float(quenched_factor)
    d0 = -6.0 * eta**2 * St**2 * phi**2
    d1 = eta * (St**3 * phi - 12.0 * St * phi)
    d2 = q * c * eta**2 * St**3 * phi**3 - 6.0
    d3 = q * 2.0 * eta * (c * St**2 * phi**2 + 4.0 / 35.0 * St**3 * phi**2)
    d4 = q * (128.0 / (315.0 * math.pi) * St**3 * phi + 8.0 / 35.0 * St**2 * phi + c * St * phi)
    return np.array([d0, d1, d2, d3, d4])


def transition_roots(St: float, phi: float, quenched_factor: float = 2.0) -> np.ndarray:
    """Real positive roots of eq 3-54 (``transition_coefficients``) as T/(gamma a)^2, ascending."""
    return _positive_real_roots(transition_coefficients(St, phi, quenched_factor)) ** 2


# ----------------------------------------------------------------------------------------
# Time scales
# ----------------------------------------------------------------------------------------


def collision_time(T: float, phi: float, radius: float, g0: float | None = None) -> float:
    """Mean time between collisions of one particle, tau_c = a sqrt(pi)/(12 phi g0 sqrt(T)) (eq 3-43).

    T in the same units as (radius / time)^2; the collision frequency per particle is 1/tau_c.
    """
    g = g0_carnahan_starling(phi) if g0 is None else g0
    return radius * math.sqrt(math.pi) / (12.0 * phi * g * math.sqrt(T))


def shear_collision_frequency(phi: float, shear_rate: float, radius: float) -> float:
    """Shear-induced collision participations per unit volume and time, (4/3)(2a)^3 gamma n^2 (eq 3-56).

    Smoluchowski (1917): spheres on straight streamlines of u = gamma y e_x meet a given sphere
    through the disc of radius 2a at the rate int |gamma y| n dA over the disc = (4/3) n gamma
    (2a)^3 per sphere.  n times that is this quantity, which counts each collision twice (once
    for each partner); the number of collisions per unit volume and time is half of it.
    """
    n = phi / (4.0 / 3.0 * math.pi * radius**3)
    return 4.0 / 3.0 * (2.0 * radius) ** 3 * abs(shear_rate) * n**2


def shear_collision_time(phi: float, shear_rate: float) -> float:
    """Mean time between the shear-induced collisions of one sphere, pi / (8 phi gamma).

    Its collision rate is (4/3) n gamma (2a)^3 = 8 phi gamma / pi (``shear_collision_frequency``
    over n).  The thesis (eq 3-56, after Tsao & Koch) writes tau_cgamma = n / (2 f_cgamma) =
    pi / (16 phi gamma): with f_cgamma already counting both partners, the 2 counts each pair
    twice.  The DPS decides: in a dilute quenched run (St = 0.5, phi = 0.01) its rate of first
    encounters (repeats of a pair within one strain unit removed, ``dps.count_repeats``) is 0.94
    times 8 phi gamma / pi and 0.47 times the printed value (tests/test_dps.py).
    """
    return math.pi / (8.0 * phi * abs(shear_rate))


# ----------------------------------------------------------------------------------------
# Stresses (section 6) and diffusion
# ----------------------------------------------------------------------------------------


def collisional_stress(Tij: np.ndarray, phi: float, radius: float, shear_rate: float,
                       e: float = 1.0, g0: float | None = None) -> np.ndarray:
    """Collisional stress theta_ij / rho_p (eq 3-57) in simple shear u = gamma y e_x, shape (3,3).

    theta_ij = (1+e) rho_p phi^2 g0 {2T delta_ij + 4/5 (T_ij - T delta_ij) - 8/5 d_p sqrt(T/pi) e_ij}
    with e_12 = gamma/2, e_kk = 0, d_p = 2a.  Tij (3,3) in the scene's velocity units squared.
    """
    g = g0_carnahan_starling(phi) if g0 is None else g0
    Tij = np.asarray(Tij, dtype=float)
    T = np.trace(Tij) / 3.0
    strain = np.zeros((3, 3))
    strain[0, 1] = strain[1, 0] = 0.5 * shear_rate
    return (1.0 + e) * phi**2 * g * (2.0 * T * np.eye(3) + 0.8 * (Tij - T * np.eye(3))
                                     - 1.6 * 2.0 * radius * math.sqrt(T / math.pi) * strain)


def anisotropy_lambda(tau_ratio: float, e: float = 1.0) -> float:
    """Ignited anisotropy coefficient lambda(tau_p/tau_c) of T11 = T(1+2 lambda), T22 = T33 = T(1-lambda) (eqs 3-59, 3-60)."""
    xi = (1.0 + e) * (1.0 - e) / 6.0
    sigma = (1.0 + e) * (3.0 - e) / 5.0
    return (1.0 + xi * tau_ratio) / (1.0 + 0.5 * sigma * tau_ratio)


def collisional_normal_stress(T: float, phi: float, lam: float, e: float = 1.0, g0: float | None = None) -> np.ndarray:
    """theta_11/(rho_p phi), theta_22/(rho_p phi) = theta_33/(rho_p phi) of the ignited state (eq 3-61), shape (3,)."""
    g = g0_carnahan_starling(phi) if g0 is None else g0
    c = (1.0 + e) * phi * g * T
    return np.array([c * (2.0 + 1.6 * lam), c * (2.0 - 0.8 * lam), c * (2.0 - 0.8 * lam)])


def isotropic_self_diffusivity(T: float, tau_p: float, tau_c: float, e: float = 1.0) -> float:
    """Lavieville et al. D_iso = [1/tau_p + (1+e)/(3 tau_c)]^-1 T (eq 3-94)."""
    return T / (1.0 / tau_p + (1.0 + e) / (3.0 * tau_c))


def diffusion_frequency_matrix(tau_p: float, tau_c: float, phi: float, shear_rate: float,
                               e: float = 1.0, g0: float | None = None) -> np.ndarray:
    """The frequency tensor A_ik of eq 3-90 in simple shear u = gamma y e_x (eq 3-91), shape (3,3).

    A = [[phi_a, phi_c, 0], [phi_b, phi_a, 0], [0, 0, phi_a]] with phi_a = 1/tau_p + (1+e)/(3 tau_c),
    phi_b = -(8/5) phi g0 (1+e)/2 gamma, phi_c = (1 - (8/5) phi g0 (1+e)/2) gamma.  From eq 3-90:
    dU_1/dx_2 = gamma puts gamma in A_12, and the collisional term (24/5) phi g0 (1+e)/2 gamma
    Pi_i1k2 is nonzero for (i,k) = (1,2), (2,1) only, with Pi_1122 = Pi_2112 = 1/3: phi_b and phi_c
    as printed.  tau_p = inf: no drag.
    """
    g = g0_carnahan_starling(phi) if g0 is None else g0
    coll = 1.6 * phi * g * 0.5 * (1.0 + e)
    phi_a = (0.0 if math.isinf(tau_p) else 1.0 / tau_p) + (1.0 + e) / (3.0 * tau_c)
    return np.array([[phi_a, (1.0 - coll) * shear_rate, 0.0], [-coll * shear_rate, phi_a, 0.0], [0.0, 0.0, phi_a]])


def diffusion_tensor(Tij: np.ndarray, tau_p: float, tau_c: float, phi: float, shear_rate: float,
                     e: float = 1.0, g0: float | None = None) -> np.ndarray:
    """Self-diffusion tensor D = A^-1 T (eqs 3-89, 3-92), shape (3,3), by the closed-form block inverse.

    D11 = (phi_a T11 - phi_c T12)/det, D22 = (phi_a T22 - phi_b T12)/det (eq 3-93),
    D12 = (phi_a T12 - phi_c T22)/det, D21 = (phi_a T12 - phi_b T11)/det, D33 = T33/phi_a, with
    det = phi_a^2 - phi_b phi_c (``diffusion_frequency_matrix``).  D is not symmetric (a Fickian
    flux law); tracer dispersion measures its symmetric part.  Tij (3,3) with T13 = T23 = 0.
    """
    A = diffusion_frequency_matrix(tau_p, tau_c, phi, shear_rate, e, g0)
    a, c, b = A[0, 0], A[0, 1], A[1, 0]
    det = a * a - b * c
    if det == 0.0:
        raise ValueError("eq 3-92: phi_a^2 - phi_b phi_c = 0, the frequency tensor is singular")
    T = np.asarray(Tij, dtype=float)
    inv = np.array([[a, -c, 0.0], [-b, a, 0.0], [0.0, 0.0, det / a]]) / det
    return inv @ np.array([[T[0, 0], T[0, 1], 0.0], [T[0, 1], T[1, 1], 0.0], [0.0, 0.0, T[2, 2]]])


# ----------------------------------------------------------------------------------------
# Stokes flows in bounded vessels (the references of the pipe, annulus and container tests)
# ----------------------------------------------------------------------------------------
def brenner_drag(h_over_a: float, tol: float = 1e-15) -> float:
    """Brenner's exact drag factor beta = F / (6 pi mu a V) of a sphere moving towards a plane wall.

    Brenner (1961), bispherical coordinates, alpha = arccosh(h/a) for a centre at h:
    beta = (4/3) sinh(alpha) sum_n n(n+1)/((2n-1)(2n+3)) [(2 sinh((2n+1)alpha) + (2n+1) sinh(2 alpha))
    / (4 sinh^2((n+1/2)alpha) - (2n+1)^2 sinh^2(alpha)) - 1]; beta ~ a/(h - a) at contact
    (lubrication).  tests/test_wall_mobility.py checks it against Brenner's table.
    """
    alpha = math.acosh(h_over_a)
    total, n = 0.0, 1
    while True:
        k = n * (n + 1) / ((2 * n - 1) * (2 * n + 3))
        # numerator and denominator scaled by exp(-(2n+1) alpha) so that large n cannot overflow
        e = math.exp(-(2 * n + 1) * alpha)
        num = (1.0 - e * e) + (2 * n + 1) * math.sinh(2 * alpha) * e
        den = (1.0 - 2.0 * e + e * e) - (2 * n + 1) ** 2 * math.sinh(alpha) ** 2 * e
        term = k * (num / den - 1.0)
        total += term
        if abs(term) < tol * abs(total) or n > 10000:
            return 4.0 / 3.0 * math.sinh(alpha) * total
        n += 1


def normal_wall_mobility(h_over_a: float) -> float:
    """V / (F / 6 pi mu a) of a sphere moving normal to one plane wall (Brenner 1961)."""
    return 1.0 / brenner_drag(h_over_a)


def parallel_wall_mobility(h_over_a: float) -> float:
    """V / (F / 6 pi mu a) of a torque-free sphere moving parallel to one plane wall.

    Faxén's reflection series (1923, as quoted by Goldman, Cox & Brenner 1967): 1 - (9/16)(a/h)
    + (1/8)(a/h)^3 - (45/256)(a/h)^4 - (1/16)(a/h)^5; its last term is 0.2% at h = 2a, and it
    fails near contact (h - a < a), where the mobility falls logarithmically.
    """
    x = 1.0 / h_over_a
    return 1.0 - 9.0 / 16.0 * x + x**3 / 8.0 - 45.0 / 256.0 * x**4 - x**5 / 16.0


def bohlin_pipe_mobility(lam: float) -> float:
    """U / U_Stokes of a sphere moving along the axis of a circular pipe, lam = a / R.

    Bohlin (1960)'s series for the drag factor, 1/K = 1 - 2.10443 lam + 2.08877 lam^3
    - 0.94813 lam^5 - 1.372 lam^6 + 3.87 lam^8 - 4.19 lam^10, for fluid at rest far from the
    sphere (no net flow through the pipe).  Accurate to about 1e-3 up to lam = 0.6.
    """
    lam = float(lam)
    return (1.0 - 2.10443 * lam + 2.08877 * lam**3 - 0.94813 * lam**5 - 1.372 * lam**6
            + 3.87 * lam**8 - 4.19 * lam**10)


def haberman_sayre_pipe_mobility(lam: float) -> float:
    """U / U_Stokes on the axis of a pipe from Haberman & Sayre (1958)'s closed form, lam = a / R:
    K = (1 - 0.75857 lam^5) / (1 - 2.1050 lam + 2.0865 lam^3 - 1.7068 lam^5 + 0.72603 lam^6)."""
    lam = float(lam)
    k = (1.0 - 0.75857 * lam**5) / (1.0 - 2.1050 * lam + 2.0865 * lam**3 - 1.7068 * lam**5 + 0.72603 * lam**6)
    return 1.0 / k


def concentric_sphere_mobility(lam: float) -> float:
    """U / U_Stokes of a sphere at the centre of a fixed spherical container, lam = a / R.

    The exact solution (Williams 1915; Happel & Brenner 1965, sec. 4-22):
    K = (1 - lam^5) / (1 - 9/4 lam + 5/2 lam^3 - 9/4 lam^5 + lam^6).
    """
    lam = float(lam)
    return (1.0 - 2.25 * lam + 2.5 * lam**3 - 2.25 * lam**5 + lam**6) / (1.0 - lam**5)


def couette_cylinders(inner_radius: float, outer_radius: float, inner_omega: float,
                      outer_omega: float) -> tuple[float, float]:
    """(A, B) of the flow u_theta = A r + B / r between coaxial cylinders turning at the angular
    velocities inner_omega and outer_omega (Landau & Lifshitz, Fluid Mechanics, sec. 18)."""
    ri2, ro2 = inner_radius**2, outer_radius**2
    return ((outer_omega * ro2 - inner_omega * ri2) / (ro2 - ri2),
            (inner_omega - outer_omega) * ri2 * ro2 / (ro2 - ri2))


def couette_cylinder_torque(viscosity: float, inner_radius: float, outer_radius: float, inner_omega: float,
                            outer_omega: float, height: float) -> float:
    """Axial torque of the fluid on the inner cylinder over a height H: -4 pi mu B H.

    The shear stress is sigma_r_theta = -2 mu B / r^2 at any r, so the torque does not depend on
    the radius at which it is taken; the outer cylinder feels the opposite torque.
    """
    _, b = couette_cylinders(inner_radius, outer_radius, inner_omega, outer_omega)
    return -4.0 * math.pi * viscosity * b * height
