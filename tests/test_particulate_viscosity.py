"""Particulate viscosity (fcmfem.particulate_viscosity, thesis eqs 3-63 to 3-70) against independent
truths: root-finders on the unreduced moment equations, closed-form limits, the fluctuation energy
balance, and the sheared DPS (the collision virial and the kinetic stress it measures)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import fsolve

from fcmfem import dps, theory
from fcmfem import particulate_viscosity as pv
from fcmfem.cli import main
from fcmfem.domains import PeriodicBox
from fcmfem.particles import Particles
from fcmfem.placement import random_positions
from test_theory import moment_residual
from validation import check_close


def boussinesq_residual(x, St: float, phi: float, e: float) -> list[float]:
    """Eqs 3-65 (trace) and 3-66 (12 component) of eq 3-32 with a_22 = 0, a = gamma = 1, unreduced.

    x = (sqrt(T), T12).  theta_ij and chi_ij transcribed from eqs 3-34 and 3-33 (divided by
    rho_p phi), not from particulate_viscosity.py; e_12 = 1/2, e_kk = 0.
    """
    s, T12 = x
    T = s * s
    g, eta = theory.g0_carnahan_starling(phi), 0.5 * (1.0 + e)
    pge = phi * g * eta
    a12 = T12 / T
    theta12 = pge * (4 * T * 0.4 * a12 - 32 / (5 * math.sqrt(math.pi)) * s * 0.5)
    theta_kk = pge * 12 * T
    chi12 = pge * (-48 / (5 * math.sqrt(math.pi)) * T**1.5 * (2 - eta) * a12 + 24 / 5 * T * (3 - 2 * eta) * 0.5)
    chi_kk = pge * (-48 / (5 * math.sqrt(math.pi)) * T**1.5 * 5 / 3 * (1 - eta) * 3)
    eq65 = 2 * (T12 + theta12) + 2 / St * 3 * T - chi_kk
    eq66 = (T + theta_kk / 3) + 2 / St * T12 - chi12
    return [eq65, eq66]


@pytest.mark.parametrize("St,phi,e", [(10, 0.1, 1.0), (5, 0.2, 1.0), (3.5, 0.3, 0.9), (10, 0.3, 0.7), (1, 0.4, 1.0),
                                      (5, 0.15, 0.5)])
def test_boussinesq_cubic_solves_eqs_3_65_3_66(St, phi, e):
    """Eq 3-67 (c1 sign corrected) and eq 3-68 are the reduction of eqs 3-65/3-66: a root-finder
    on the unreduced pair gives the same T_mod and mu_kin to its tolerance.  The printed c1 does not."""
    model = pv.boussinesq_viscosity(St, phi, e)
    s, T12 = fsolve(boussinesq_residual, [1.02 * math.sqrt(model.temperature), -0.98 * model.kinetic],
                    args=(St, phi, e), xtol=1e-13)
    check_close(f"eq 3-67, St = {St}, phi = {phi}, e = {e}: T_mod", model.temperature, s * s, rtol=1e-9,
                reference="root-finder on the unreduced eqs 3-65/3-66", tolerance_from="fsolve xtol 1e-13")
    assert model.kinetic == pytest.approx(-T12, rel=1e-9)  # eq 3-68, same root-finder
    printed = pv.boussinesq_temperature(St, phi, e, printed=True)
    assert abs(printed / model.temperature - 1) > 0.5  # the thesis's c1 sign: a different, wrong root


@pytest.mark.parametrize("St,phi,e", [(10, 0.1, 1.0), (5, 0.2, 1.0), (10, 0.2, 0.9), (3.5, 0.3, 0.7)])
def test_full_kinetic_viscosity_is_eq_3_63(St, phi, e):
    """mu_kin = -T12 of the moment equations 3-32..3-34 solved unreduced (test_theory.moment_residual)
    equals full_viscosity's and eq 3-63 as printed, with lambda of eq 3-60 at tau_p/tau_c of eq 3-43."""
    T0 = pv.full_temperature(St, phi, e)
    s, a22, a12 = fsolve(moment_residual, [1.05 * math.sqrt(T0), -0.1, -0.1], args=(St, phi, e), xtol=1e-13)
    mu_kin = -s * s * a12
    check_close(f"eq 3-63, St = {St}, phi = {phi}, e = {e}: kinetic viscosity", pv.full_viscosity(St, phi, e).kinetic,
                mu_kin, rtol=1e-8, reference="-T12 of the unreduced moment equations 3-32..3-34 (root-finder)",
                tolerance_from="fsolve xtol 1e-13")
    lam = theory.anisotropy_lambda(St / theory.collision_time(s * s, phi, 1.0), e)
    assert lam == pytest.approx(-a22, rel=1e-8)
    assert pv.kinetic_viscosity_eq363(s * s, St, phi, lam, e) == pytest.approx(mu_kin, rel=1e-8)


@pytest.mark.parametrize("St,phi,e", [(5, 0.2, 1.0), (10, 0.3, 0.8)])
def test_collisional_viscosity_is_theta12_of_eq_3_57(St, phi, e):
    """Eq 3-69 is -theta_12/(rho_p phi gamma a^2) of the Enskog stress eq 3-57 (theory.collisional_stress)."""
    full = pv.full_viscosity(St, phi, e)
    Tij = theory.ignited_kinetic_stress(St, phi, e)
    theta = theory.collisional_stress(Tij, phi, 1.0, 1.0, e)  # theta / rho_p, gamma = a = 1
    assert full.collisional == pytest.approx(-theta[0, 1] / phi, rel=1e-12)


@pytest.mark.parametrize("e", [1.0, 0.9, 0.6])
def test_total_viscosity_is_the_energy_balance(e):
    """The trace of eq 3-32 is part of the solved system: mu_kin (3-63) + mu_coll (3-69) must equal
    3T/St plus the collisional dissipation for every St, phi (an independent combination)."""
    for St in (1.0, 3.5, 5.0, 10.0):
        for phi in (0.1, 0.2, 0.4):
            full = pv.full_viscosity(St, phi, e)
            assert full.total == pytest.approx(pv.energy_balance_viscosity(full.temperature, St, phi, e), rel=1e-9)
            model = pv.boussinesq_viscosity(St, phi, e)  # eq 3-65 holds for the model too
            assert model.total == pytest.approx(pv.energy_balance_viscosity(model.temperature, St, phi, e), rel=1e-9)


def test_dilute_limits():
    """phi -> 0 (St = 10 > sqrt(24), e = 1): omega -> the larger root of w^2 + (2/St - St/6) w + 1/St^2 = 0
    (eq 3-35 without its phi^2 terms), a12 -> -St^2 w/(2(St w + 1)^2), so (phi g0)^2 mu_kin ->
    (25 pi w^2/576) St^2 w/(2 (St w + 1)^2): the kinetic viscosity diverges like phi^-2.  The model's
    cubic tends to t = St (1 - 6/St^2)/(3 sigma_c).  The relative corrections are O(phi) (5.8 phi here)."""
    St, phi = 10.0, 1e-4
    pg = phi * theory.g0_carnahan_starling(phi)
    b = 2 / St - St / 6
    w = 0.5 * (-b + math.sqrt(b * b - 4 / St**2))
    assert pg**2 * pv.full_viscosity(St, phi).kinetic == pytest.approx(
        25 * math.pi * w**2 / 576 * St**2 * w / (2 * (St * w + 1) ** 2), rel=10 * phi)
    t = St * (1 - 6 / St**2) / (3 * pv.sigma_c(1.0))
    model = pv.boussinesq_viscosity(St, phi)
    assert pg**2 * model.temperature == pytest.approx(math.pi * t * t / 144, rel=10 * phi)
    assert pg**2 * model.kinetic == pytest.approx(math.pi * t * t / 144 / (2 / St + pv.sigma_c(1.0) * t), rel=10 * phi)
    # collisions vanish: mu_coll / mu_kin = O(phi g0)
    assert pv.full_viscosity(St, phi).collisional < 1e-3 * pv.full_viscosity(St, phi).kinetic


def test_boussinesq_model_approaches_the_full_solution_as_the_anisotropy_vanishes():
    """Eq 3-64 assumes isotropic normal stresses: the model differs from the full solution by O(lambda)
    (lambda = -a22, ~ St^-2 at e = 1): 2.8% at St = 10, 3e-6 at St = 1000 (phi = 0.2)."""
    for St in (10.0, 100.0, 1000.0):
        full, model = pv.full_viscosity(St, 0.2), pv.boussinesq_viscosity(St, 0.2)
        lam = -theory.anisotropy(St, 0.2, full.temperature)[1, 1]
        assert abs(model.kinetic / full.kinetic - 1) < 3 * lam
        assert abs(model.temperature / full.temperature - 1) < 3 * lam


def _sheared_blocks(n, phi, St, warm, span, blocks, seed):
    """A sheared DPS (a = gamma = rho_p = 1) started at the full solution's temperature; the cumulative
    statistics after the warm-up and after each block."""
    side = (n * 4 / 3 * math.pi / phi) ** (1 / 3)
    box = PeriodicBox(size=[side] * 3, shear_rate=1.0)
    pos = random_positions(box, np.ones(n), seed=seed)
    parts = Particles(pos, np.ones(n), velocities=dps.initial_velocities(box, pos, pv.full_temperature(St, phi), seed))
    cfg = dps.config_from_parameters(1.0, stokes_number=St)
    cfg.warmup = warm
    state = dps.initial_state(box, parts, cfg)
    every = max(1, int(0.25 / state.dt))
    cumulative = []
    for k in range(blocks + 1):
        res = dps.simulate(box, parts, cfg, steps=int(round((warm + k * span / blocks) / state.dt)),
                           sample_every=every, state=state)
        cumulative.append(res.statistics)
    return cumulative


def test_sheared_dps_viscosities_against_the_kinetic_theory():
    """St = 5, phi = 0.3, e = 1 (ignited; docs/dps.md: T within 1% of eq 3-35 and theta_ij within 2% of
    eq 3-57 at this point): 300 spheres, 20 strain units of warm-up, six blocks of 10 (tau_p = 5).

    1. The energy balance -gamma sigma_12 = tr(rho_p phi T_ij)/tau_p + d(3/2 rho_p phi T)/dt is exact
       for elastic spheres; it checks the sign and per-volume normalisation of the collision virial
       against the kinetic stress with no theory in it.
    2. mu_kin and mu_coll against the full solution (eqs 3-63, 3-69).
    3. mu_coll against eq 3-69 at the run's own mu_kin and T (the Enskog closure alone)."""
    St, phi = 5.0, 0.3
    cum = _sheared_blocks(300, phi, St, warm=20.0, span=60.0, blocks=6, seed=7)
    st = cum[-1]
    visc = st["particulate_viscosity"]
    blocks = pv.block_viscosities(cum, 1.0, phi)
    err = blocks.std(axis=0, ddof=1) / math.sqrt(len(blocks))
    ts_t, ts_T = np.asarray(st["time_series"]["t"]), np.asarray(st["time_series"]["granular_temperature"])
    dEdt = 1.5 * phi * (np.interp(80.0, ts_t, ts_T) - np.interp(20.0, ts_t, ts_T)) / 60.0
    drag = np.trace(st["kinetic_stress"]) / St
    # exact identity; what is left is the sampling of T_ij every 0.25 strain units against the
    # continuous virial, and the instantaneous T at the window's ends (measured 0.1-0.3%)
    check_close("DPS St = 5, phi = 0.3, e = 1: shear work / (drag dissipation + dE/dt)",
                visc["viscosity"]["total"], drag + dEdt, rtol=0.01,
                reference="fluctuation energy balance (exact for elastic spheres)",
                tolerance_from="sampling of T_ij every 0.25 strain units and the end-point T of the window")
    assert visc["viscosity"]["total"] > 0 and visc["shear_stress"]["collisional"] < 0  # mu > 0: sigma_12 < 0
    mine = visc["viscosity_thesis_units"]
    full = pv.full_viscosity(St, phi)
    # the theory's own limit: eqs 3-33/3-34 drop O(a_ij^2), so a12 (first order) carries a relative
    # error O(|a_ij|), 0.13 here; mu_coll is two thirds its sqrt(T) term, which T's 5% (the ignited
    # state at phi <= 0.3, docs/dps.md: 1 to 10% at St = 5-10) moves by 2.5%, one third mu_kin's: 5%
    a12 = abs(theory.anisotropy(St, phi, full.temperature)[0, 1])
    for k, (part, rtol, why) in enumerate((("kinetic", a12, f"O(a_ij^2) closure, |a12| = {a12:.2f}"),
                                            ("collisional", 0.05, "T within 5% + a third of mu_kin's O(a_ij)"))):
        check_close(f"DPS St = 5, phi = 0.3, e = 1: {part} viscosity", mine[part], getattr(full, part),
                    atol=3 * err[k], rtol=rtol, reference=f"eq {'3-63' if k == 0 else '3-69'} (full moment solution)",
                    tolerance_from=f"3 block stderr ({err[k]:.2g}) + {why}")
    closure = pv.collisional_viscosity(mine["kinetic"], st["granular_temperature"], phi)
    # eq 3-57's shear stress at the measured T_ij was within 2% here (docs/dps.md) + the statistics
    check_close("DPS St = 5, phi = 0.3, e = 1: collisional viscosity vs eq 3-69 at the measured mu_kin, T",
                mine["collisional"], closure, atol=3 * err[1], rtol=0.03,
                reference="eq 3-69 (Enskog closure) with the DPS's own mu_kin and T",
                tolerance_from="3 block stderr + eq 3-57's 2% at this point (docs/dps.md)")
    theory_entry = visc["theory"]["full"]
    assert theory_entry["total"] == pytest.approx(full.total, rel=1e-12)


SCENE = """
name = "visc"
[fluid]
viscosity = {mu}
[domain]
size = [12.0, 12.0, 12.0]
shear_rate = 2.0
[particles]
radius = 1.0
[particles.random]
volume_fraction = 0.2
seed = 3
initial_temperature = 1.0
[model]
kind = "dps"
stokes_number = 5.0
[time]
steps = 200
dt = 0.02
[output]
every = 10
"""


def test_scene_reports_viscosities_in_scene_and_thesis_units(write_scene, tmp_path):
    """`fcmfem run` reports the particulate viscosity; the fluid viscosity only sets rho_p
    (= 9 mu tau_p/(2 a^2)), so doubling it doubles the scene-unit viscosities and leaves the
    thesis units and the trajectory unchanged (to round-off)."""
    out = {}
    for mu in (1.0, 2.0):
        path = tmp_path / f"mu{mu:g}"
        assert main(["run", str(write_scene(SCENE.format(mu=mu), f"s{mu:g}.toml")), "--out", str(path)]) == 0
        out[mu] = json.loads((path / "results.json").read_text())
    a, b = (out[m]["statistics"]["particulate_viscosity"] for m in (1.0, 2.0))
    rho = out[1.0]["model"]["particle_density"]
    assert rho == pytest.approx(4.5 * 1.0 * 2.5 / 1.0)  # tau_p = St / gamma = 2.5
    kin = out[1.0]["statistics"]["kinetic_stress"][0][1]
    assert a["viscosity"]["kinetic"] == pytest.approx(-kin / 2.0, rel=1e-12)
    phi = out[1.0]["statistics"]["volume_fraction"]
    for part in ("kinetic", "collisional", "total"):
        assert a["viscosity_thesis_units"][part] == pytest.approx(a["viscosity"][part] / (rho * phi * 2.0), rel=1e-12)
        assert b["viscosity"][part] == pytest.approx(2 * a["viscosity"][part], rel=1e-9)
        assert b["viscosity_thesis_units"][part] == pytest.approx(a["viscosity_thesis_units"][part], rel=1e-9)
    assert a["theory"]["full"]["total"] == pytest.approx(pv.full_viscosity(5.0, phi).total, rel=1e-12)
