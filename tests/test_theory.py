"""Closed forms of fcmfem.theory: limits, internal consistency and the root structure the thesis states."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from fcmfem import theory
from validation import check_close  # noqa: E402


def test_g0_forms_and_dilute_limit():
    # Carnahan-Starling with the corrected sign: g0(0.3) = 0.85/0.343
    assert theory.g0_carnahan_starling(0.3) == pytest.approx(0.85 / 0.343, rel=1e-14)
    # both tend to 1 + 5/2 phi (hard-sphere second virial coefficient) as phi -> 0
    for g0 in (theory.g0_carnahan_starling, lambda p: theory.g0_lun_savage(p, 0.64)):
        phi = 1e-6
        assert (g0(phi) - 1.0) / phi == pytest.approx(2.5, rel=1e-4)  # O(phi) correction
    # thesis fig 3-5: the two are close at moderate phi, Lun-Savage diverges at phi_m
    assert theory.g0_lun_savage(0.15) == pytest.approx(theory.g0_carnahan_starling(0.15), rel=0.05)
    assert theory.g0_lun_savage(0.6399) > 100


def test_viscosity_closed_forms():
    assert theory.einstein_viscosity(0.1) == pytest.approx(1.25)
    assert theory.batchelor_green_viscosity(0.1) == pytest.approx(1.25 + 0.062)
    # Krieger-Dougherty reduces to Einstein at first order and diverges at phi_m
    phi = 1e-6
    assert (theory.krieger_dougherty(phi) - 1) / phi == pytest.approx(2.5, rel=1e-5)
    assert theory.krieger_dougherty(0.699) > 1e3


def test_batchelor_green_far_field():
    r = np.array([3.0, 5.0, 10.0])
    A, B, C = theory.batchelor_green_ABC(r)
    np.testing.assert_allclose(A, 5 / r**3 - 8 / r**5 + 25 / r**6, rtol=1e-14)
    np.testing.assert_allclose(B, 16 / (3 * r**5), rtol=1e-14)
    np.testing.assert_allclose(C, 5 / (2 * r**3) - 25 / (4 * r**6), rtol=1e-14)
    # far field: A ~ 5/r^3 (the stresslet of one sphere), B decays faster
    A, B, _ = theory.batchelor_green_ABC(1e3)
    assert A * 1e9 == pytest.approx(5.0, rel=1e-5) and B < 1e-14


@pytest.mark.parametrize("St", [1.0, 3.5, 5.0, 10.0])
@pytest.mark.parametrize("phi", [0.05, 0.15, 0.3])
def test_elastic_quartic_is_the_cubic(St, phi):
    """At e = 1 the quartic 3-37 loses its leading term and equals (9/St) times the cubic 3-35."""
    d = theory.inelastic_quartic_coefficients(St, phi, 1.0)
    assert d[0] == 0.0
    np.testing.assert_allclose(d[1:], 9 / St * theory.ignited_cubic_coefficients(St, phi), rtol=1e-12, atol=1e-14)
    # and the temperatures agree as e -> 1 (continuity of the root)
    assert theory.inelastic_temperature(St, phi, 1 - 1e-7) == pytest.approx(theory.ignited_temperature(St, phi), rel=1e-4)


def test_ignited_root_is_a_root_and_positive():
    for St in (1.0, 3.5, 5.0, 10.0):
        for phi in (0.05, 0.15, 0.3):
            T = theory.ignited_temperature(St, phi)
            g0 = theory.g0_carnahan_starling(phi)
            w = 24 / (5 * math.sqrt(math.pi)) * phi * g0 * math.sqrt(T)
            c = theory.ignited_cubic_coefficients(St, phi)
            assert T > 0
            assert abs(np.polyval(c, w)) < 1e-9 * max(1.0, w**3)


def test_root_structure_stated_in_section_5_3():
    """phi > phi_cr = 0.058: one positive root for every St; below, three between St_i ~ 4.9 and St_q."""
    for St in (1.0, 3.5, 5.0, 7.0, 10.0, 20.0):
        assert len(theory.ignited_roots(St, 0.1)) == 1
    assert len(theory.ignited_roots(6.0, 0.01)) == 3  # St_i ~ 4.9 < 6 < St_q ~ 0.96^(1/2)/0.1 = 9.8
    assert len(theory.ignited_roots(4.0, 0.01)) == 1  # below St_i only the quenched-like root
    # the highest root scales like the ignited O(St^2/phi^2) ..., the lowest like O(St^3 phi)
    lo, _, hi = theory.ignited_roots(6.0, 0.005)
    assert hi > 100 * lo


def test_inelasticity_lowers_agitation():
    """Inelastic collisions add dissipation: T decreases with e (fig 3-25a)."""
    Ts = [theory.inelastic_temperature(5.0, 0.15, e) for e in (1 - 1e-9, 0.9, 0.7, 0.5)]
    assert all(a > b for a, b in zip(Ts, Ts[1:]))


def test_anisotropy_traceless_and_signs():
    T = theory.ignited_temperature(5.0, 0.15)
    a = theory.anisotropy(5.0, 0.15, T)
    assert np.trace(a) == pytest.approx(0.0, abs=1e-15)
    assert a[0, 0] > 0 > a[1, 1] == a[2, 2]  # flow direction dominant (fig 3-15)
    assert a[0, 1] < 0  # shear stress of the right sign: T12 < 0 under u = gamma y e_x
    # St -> infinity with e = 1: the collisions isotropise the agitation (a_22 -> -1/(St w + 1) -> 0)
    T = theory.ignited_temperature(1e4, 0.15)
    assert abs(theory.anisotropy(1e4, 0.15, T)[1, 1]) < 1e-3


def test_quenched_state_consistency():
    """eq 3-52: T equals (T11 + T22 + T33)/3 of its own components, and T22 = 4 T33."""
    for St in (0.5, 1.0, 3.5):
        Tij = theory.quenched_kinetic_stress(St, 0.05)
        assert np.trace(Tij) / 3 == pytest.approx(theory.quenched_temperature(St, 0.05), rel=1e-14)
        assert Tij[1, 1] == pytest.approx(4 * Tij[2, 2])
        assert Tij[0, 1] < 0


def transition_temperatures_unreduced(St: float, phi: float, q: float) -> np.ndarray:
    """Roots T/(gamma a)^2 of 3 T = T11 + T22 + T33 with the T_ii of eq 3-53 written out here
    (quenched sources times q), found by a sign scan and bisection: independent of the quartic."""
    eta = 24.0 / (5.0 * math.sqrt(math.pi))

    def excess(s):
        al = 1.0 + eta * s * St * phi
        ign = eta * s * St * phi / al
        t = s * s
        t11 = (ign + eta * s * St**3 * phi / (2 * al**3)) * t + q * (64 / (315 * math.pi) * St**3 * phi / al**3
                                                                    + 4 / 35 * St**2 * phi / al**2
                                                                    + 128 / (315 * math.pi) * St * phi / al)
        t22 = ign * t + q * 128 / (315 * math.pi) * St * phi / al
        t33 = ign * t + q * 32 / (315 * math.pi) * St * phi / al
        return t11 + t22 + t33 - 3 * t

    s = np.geomspace(1e-6, 1e4, 200001)
    f = np.array([excess(x) for x in s])
    roots = [brentq(excess, s[k], s[k + 1], xtol=1e-14) for k in np.flatnonzero(np.sign(f[:-1]) != np.sign(f[1:]))]
    return np.array(roots) ** 2


@pytest.mark.parametrize("St, phi", [(1.0, 0.05), (3.0, 0.02), (10.0, 0.01), (2.0, 0.2)])
@pytest.mark.parametrize("q", [1.0, 2.0])
def test_transition_quartic_solves_its_moment_equations(St, phi, q):
    """eq 3-54's roots are those of the superposed moment equations 3-53 it reduces (printed
    quenched source q = 1, corrected q = 2); tolerance: bisection to 1e-14 in s, polynomial roots
    to ~1e-10 relative."""
    want = transition_temperatures_unreduced(St, phi, q)
    got = theory.transition_roots(St, phi, quenched_factor=q)
    assert got.size == want.size
    np.testing.assert_allclose(got, want, rtol=1e-8)


def test_transition_selects_quenched_and_ignited_limits():
    """eq 3-54 at low St phi has a root near the quenched state; at high agitation near the ignited one.

    With the corrected quenched source the low root is the corrected quenched temperature
    (within 5%: the ignited collisions' share alpha - 1 = eta s St phi ~ 0.03 here); the printed
    equation's is half of it.
    """
    lo = theory.transition_roots(1.0, 0.05)
    assert lo[0] == pytest.approx(theory.quenched_temperature(1.0, 0.05), rel=0.05)
    assert theory.transition_roots(1.0, 0.05, quenched_factor=1.0)[0] == pytest.approx(
        0.5 * theory.quenched_temperature(1.0, 0.05), rel=0.05)
    hi = theory.transition_roots(10.0, 0.01)
    assert hi[-1] == pytest.approx(theory.ignited_temperature(10.0, 0.01), rel=0.1)


def test_collision_times():
    # Smoluchowski's rate per sphere, integrated here over the collision disc by quadrature: the
    # flux n |gamma y| through the disc y^2 + z^2 < (2a)^2 (independent of the closed form)
    phi, a, gam = 0.1, 0.3, 2.0
    n = phi / (4 / 3 * math.pi * a**3)
    y = np.linspace(-2 * a, 2 * a, 20001)
    chord = 2.0 * np.sqrt(np.maximum((2 * a) ** 2 - y**2, 0.0))
    rate = n * np.trapz(np.abs(gam * y) * chord, y)
    assert rate == pytest.approx(theory.shear_collision_frequency(phi, gam, a) / n, rel=1e-6)
    assert 1.0 / rate == pytest.approx(theory.shear_collision_time(phi, gam), rel=1e-6)
    # eq 3-43 scales as 1/sqrt(T)
    assert theory.collision_time(4.0, phi, a) == pytest.approx(0.5 * theory.collision_time(1.0, phi, a))


def test_collisional_stress_isotropic_limit():
    """eq 3-57 with isotropic T_ij and no shear gives 2(1+e) phi^2 g0 T delta_ij, eq 3-61 at lambda = 0."""
    theta = theory.collisional_stress(2.0 * np.eye(3), 0.2, 1.0, 0.0)
    expect = theory.collisional_normal_stress(2.0, 0.2, 0.0) * 0.2
    np.testing.assert_allclose(np.diag(theta), expect, rtol=1e-14)
    assert theory.anisotropy_lambda(0.0) == 1.0  # drag dominated: lambda -> 1


def moment_residual(x, St: float, phi: float, e: float) -> list[float]:
    """The 11, 12 and 22 components of eq 3-32 with eqs 3-33 and 3-34 (a = 1, gamma = 1), unreduced.

    x = (sqrt(T), a22, a12) with a33 = a22, a11 = -2 a22.  Transcribed from the thesis, not from
    theory.py; the length in eq 3-34's strain term is a (times, not over: the term is a stress).
    """
    s, a22, a12 = x
    T = s * s
    g, eta = theory.g0_carnahan_starling(phi), 0.5 * (1.0 + e)
    a = np.diag([-2 * a22, a22, a22])
    a[0, 1] = a[1, 0] = a12
    strain = np.zeros((3, 3))
    strain[0, 1] = strain[1, 0] = 0.5
    chi = phi * eta * g * (-48 / (5 * math.sqrt(math.pi)) * T**1.5 * ((2 - eta) * a + 5 / 3 * (1 - eta) * np.eye(3))
                           + 24 / 5 * T * (3 - 2 * eta) * strain)
    theta = phi * eta * g * (4 * T * (np.eye(3) + 0.4 * a) - 32 / (5 * math.sqrt(math.pi)) * s * strain)
    tij = T * (np.eye(3) + a)
    grad = np.zeros((3, 3))
    grad[0, 1] = 1.0  # du_1/dx_2
    production = grad @ (tij + theta)
    res = production + production.T + 2 / St * tij - chi
    return [res[0, 0], res[0, 1], res[1, 1]]


@pytest.mark.parametrize("St,phi,e", [(10, 0.1, 1.0), (10, 0.2, 0.9), (10, 0.3, 0.7), (10, 0.3, 0.5), (5, 0.15, 0.8),
                                      (3, 0.1, 0.6)])
def test_inelastic_quartic_solves_the_moment_equations(St, phi, e):
    """Eq 3-37 as theory.py writes it is the reduction of eqs 3-32 to 3-34: its largest root, and
    eq 3-38's anisotropy at it, solve the unreduced system (a root-finder on it) to round-off.
    The thesis's printed d2 and d1 miss it by up to 22% (e = 0.5, phi = 0.3)."""
    from scipy.optimize import fsolve

    T = theory.inelastic_temperature(St, phi, e) if e < 1 else theory.ignited_temperature(St, phi)
    root = fsolve(moment_residual, [1.05 * math.sqrt(T), -0.1, -0.1], args=(St, phi, e), xtol=1e-13)
    check_close(f"eq 3-37 quartic, St = {St}, phi = {phi}, e = {e}: granular temperature", T, root[0] ** 2,
                rtol=1e-9, reference="root-finder on the unreduced moment equations 3-32..3-34",
                tolerance_from="round-off of fsolve at xtol 1e-13")
    a = theory.anisotropy(St, phi, T, e)
    assert root[1] == pytest.approx(a[1, 1], rel=1e-9, abs=1e-12)
    assert root[2] == pytest.approx(a[0, 1], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("St,phi,e", [(5, 0.1, 1.0), (10, 0.2, 0.9), (3, 0.3, 0.7)])
def test_anisotropy_lambda_is_the_moment_equations_anisotropy(St, phi, e):
    """Eqs 3-59/3-60 write the ignited anisotropy as lambda(tau_p/tau_c) with tau_c of eq 3-43;
    it must equal -a22 of the moment equations 3-32 to 3-34 solved unreduced (independent of
    theory.anisotropy), to the root-finder's tolerance."""
    from scipy.optimize import fsolve

    T0 = theory.inelastic_temperature(St, phi, e) if e < 1 else theory.ignited_temperature(St, phi)
    s, a22, _ = fsolve(moment_residual, [1.05 * math.sqrt(T0), -0.1, -0.1], args=(St, phi, e), xtol=1e-13)
    tau_c = theory.collision_time(s * s, phi, 1.0)
    assert theory.anisotropy_lambda(St / tau_c, e) == pytest.approx(-a22, rel=1e-8)


def test_sangani_estimate_is_the_large_stokes_limit_of_the_ignited_state():
    """Eq 3-7 is the St -> infinity form of the ignited temperature: its relative distance from
    the root of eq 3-35 falls like St^-2 (the next order of the expansion): 1.5% at St = 30,
    0.13% at 100, 0.015% at 300 (phi = 0.1)."""
    sts = np.array([30.0, 100.0, 300.0])
    gap = np.array([theory.sangani_high_stokes_temperature(St, 0.1) / theory.ignited_temperature(St, 0.1) - 1
                    for St in sts])
    assert np.all(gap > 0) and gap[-1] < 2e-4
    order = -np.polyfit(np.log(sts), np.log(gap), 1)[0]
    assert 1.8 < order < 2.2, order
