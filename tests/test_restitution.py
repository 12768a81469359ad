"""Restitution that depends on the impact velocity (thesis section 7.2, ``fcmfem.restitution``).

The law in the DPS's collision kernel against hand computations (a head-on pair and a wall
bounce through a drag flight), eq 3-106/3-107 as derived against an independent Monte Carlo of
Maxwellian pairs, a sheared DPS against eq 3-107 at its own temperature, and the scene keys.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from validation import check_close

from fcmfem import dps, restitution
from fcmfem.cli import main
from fcmfem.domains import CouetteSlab, PeriodicBox
from fcmfem.particles import Particles
from fcmfem.placement import random_positions
from fcmfem.scene import SceneError, parse_scene

BETA = restitution.LEGENDRE_BETA


# ----------------------------------------------------------------------------------------
# The law in the collision kernel
# ----------------------------------------------------------------------------------------
def test_head_on_pair_rebounds_with_the_impact_law():
    """Two equal spheres approaching head on at +-v0 through a drag flight (tau_p = 10): the gap
    closes by 2 v0 tau (1 - E), so contact at E = 0.9 for a gap of 2 at v0 = 1, impact speed
    V = 2 v0 E = 1.8, e = exp(-V_L/V) with V_L = (beta/2) a/tau_p (eq 3-102), rebound at e V/2
    each, then drag decay.  Exact flights and contact times: round-off only."""
    tau, v0, a, c = 10.0, 1.0, 1.0, 10.0
    box = PeriodicBox(size=[20.0, 20.0, 20.0], shear_rate=0.0)
    p = Particles([[c - 2.0, c, c], [c + 2.0, c, c]], [a, a], velocities=[[v0, 0, 0], [-v0, 0, 0]])
    cfg = dps.DPSConfig(relaxation_time=tau, dt=0.25, impact_beta=BETA, record_collisions=True)
    res = dps.simulate(box, p, cfg, steps=8, sample_every=8)
    t_c = -tau * math.log(0.9)
    V = 2.0 * v0 * 0.9
    e = math.exp(-0.5 * BETA * a / tau / V)
    assert res.collision_log["t"].tolist() == pytest.approx([t_c], abs=1e-12)
    v_end = 0.5 * e * V * math.exp(-(res.state.time - t_c) / tau)
    np.testing.assert_allclose(res.state.velocities[:, 0], [-v_end, v_end], rtol=1e-12, atol=0)
    pairs = res.statistics["restitution"]["pairs"]
    assert pairs["collisions"] == 1 and pairs["mean"] == pytest.approx(e, rel=1e-13)
    assert pairs["histogram"][int(e * 20)] == 1


def test_unequal_pair_uses_reduced_mass_and_radius():
    """Radii 1 and 2: St_imp = m* V/(6 pi mu a*^2) with m* and a* the reduced mass and radius
    (eq 3-101, Yang & Hunt 2006), mu the viscosity tau_p implies at the mean radius
    (``restitution.implied_viscosity``); no drag during the approach would change V, so the
    spheres start touching-close and the flight is short."""
    tau, rho = 50.0, 2.0  # V_c = 0.79: e = 0.45 at V = 1
    box = PeriodicBox(size=[30.0, 30.0, 30.0], shear_rate=0.0)
    gap = 1e-3
    p = Particles([[10.0, 10, 10], [13.0 + gap, 10, 10]], [1.0, 2.0], velocities=[[1.0, 0, 0], [0.0, 0, 0]])
    cfg = dps.DPSConfig(relaxation_time=tau, dt=0.01, impact_beta=BETA, particle_density=rho, record_collisions=True)
    res = dps.simulate(box, p, cfg, steps=1, sample_every=1)
    t_c = res.collision_log["t"][0]
    V = math.exp(-t_c / tau)  # only sphere 1 moves before the impact
    m1, m2 = (4 / 3 * math.pi * r**3 * rho for r in (1.0, 2.0))
    mu = restitution.implied_viscosity(rho, 1.5, tau)
    scale = restitution.speed_scale(BETA, mu, 2.0 / 3.0, m1 * m2 / (m1 + m2))
    e = float(restitution.impact_restitution(V, 1.0, scale))
    assert res.statistics["restitution"]["pairs"]["mean"] == pytest.approx(e, rel=1e-12)
    # momentum is kept and the normal relative speed reverses by e (at the impact)
    decay = math.exp(-(res.state.time - t_c) / tau)
    v1, v2 = res.state.velocities[:, 0] / decay
    assert m1 * v1 + m2 * v2 == pytest.approx(m1 * V, rel=1e-12)
    assert v2 - v1 == pytest.approx(e * V, rel=1e-12)


def test_wall_bounce_with_the_impact_law():
    """A sphere falling on the lower Couette wall from y0 = 3 at v0 = 1 with tau_p = 10: contact
    when tau v0 (1 - E) = y0 - a, V = v0 E = 0.8; at a wall m* = m, a* = a (eq 3-101), so
    e = e_max exp(-beta a/(tau_p V)); e_max = 0.9 (the scene's e_max applies at walls too)."""
    tau, e_max = 10.0, 0.9
    slab = CouetteSlab(size=[10.0, 10.0, 10.0], shear_rate=0.0)
    p = Particles([[5.0, 3.0, 5.0]], [1.0], velocities=[[0.0, -1.0, 0.0]])
    cfg = dps.DPSConfig(relaxation_time=tau, restitution=e_max, dt=0.5, impact_beta=BETA, record_collisions=True)
    res = dps.simulate(slab, p, cfg, steps=6, sample_every=6)
    t_c = -tau * math.log(0.8)
    e = e_max * math.exp(-BETA * 1.0 / tau / 0.8)
    assert res.collision_log["t"].tolist() == pytest.approx([t_c], abs=1e-12)
    assert list(res.collision_log["j"]) == [-1]
    v_end = e * 0.8 * math.exp(-(res.state.time - t_c) / tau)
    assert res.state.velocities[0, 1] == pytest.approx(v_end, rel=1e-12)
    walls = res.statistics["restitution"]["walls"]
    assert walls["collisions"] == 1 and walls["mean"] == pytest.approx(e, rel=1e-13)


def test_constant_restitution_is_applied_exactly():
    """Without the law every impact above the TC speed gets exactly e (the constant path is the
    old one: benchmarks showed bit-identical trajectories), slower ones e = 1 and are counted apart."""
    res = dps.sheared_random_suspension(80, 0.2, 2.0, restitution=0.7, warmup=0.0, strain=3.0, seed=4)
    pairs = res.statistics["restitution"]["pairs"]
    assert res.statistics["restitution"]["model"] == "constant"
    assert pairs["collisions"] > 50 and pairs["mean"] == pytest.approx(0.7, rel=1e-14)
    assert pairs["collisions"] + pairs["elastic_impacts"] == res.state.n_collisions
    assert "restitution" not in dps.sheared_random_suspension(20, 0.1, 2.0, strain=0.5).statistics


# ----------------------------------------------------------------------------------------
# Eq 3-106 and 3-107
# ----------------------------------------------------------------------------------------
def test_restitution_distribution_against_maxwellian_pairs():
    """f(e_pp) and <e_pp> against a Monte Carlo of the collision integral (eq 3-103): pairs of
    Maxwellian velocities (variance T per component), random contact normals, each weighted by
    its flux |g.k| when approaching.  400,000 pairs: bin probabilities to 4 standard errors of
    the weighted counts; the printed eq 3-106 (the derived form at 4 T*) fails by far."""
    rng = np.random.default_rng(7)
    n, T, v_l = 400_000, 0.8, 1.3
    g = math.sqrt(T) * (rng.standard_normal((n, 3)) - rng.standard_normal((n, 3)))
    k = rng.standard_normal((n, 3))
    k /= np.linalg.norm(k, axis=1)[:, None]
    gk = np.einsum("ij,ij->i", g, k)
    w = np.where(gk < 0, -gk, 0.0)
    e = np.exp(-v_l / np.maximum(-gk, 1e-300))
    edges = restitution.HISTOGRAM_EDGES
    counts = np.histogram(e, bins=edges, weights=w)[0] / w.sum()
    # weighted-count standard error of each bin: sqrt(sum w^2 in bin) / sum w
    err = np.sqrt(np.histogram(e, bins=edges, weights=w * w)[0]) / w.sum()
    t_star = T / v_l**2
    expected = restitution.histogram_probabilities(t_star)
    check_close("eq 3-106 (derived): bin probabilities of e_pp", counts, expected, atol=4 * err.max(),
                reference="Monte Carlo of the collision integral eq 3-103 over Maxwellian pairs",
                tolerance_from="4 standard errors of the weighted counts (400,000 pairs)")
    assert np.max(np.abs(restitution.histogram_probabilities(4 * t_star) - counts)) > 20 * err.max()
    mc_mean = float(np.sum(w * e) / w.sum())
    mc_err = float(np.sqrt(np.sum(w * w * (e - mc_mean) ** 2)) / w.sum())
    check_close("eq 3-107: <e_pp> of Maxwellian pairs", restitution.mean_restitution(t_star), mc_mean,
                atol=4 * mc_err, reference="Monte Carlo of eq 3-103 (400,000 pairs)",
                tolerance_from="4 standard errors of the weighted mean")
    # the energy-weighted restitution: e_E^2 = <u^2 e^2>/<u^2> over the same flux
    u2 = gk * gk
    mc_e2 = float(np.sum(w * u2 * e * e) / np.sum(w * u2))
    mc_e2_err = float(np.sqrt(np.sum((w * u2) ** 2 * (e * e - mc_e2) ** 2)) / np.sum(w * u2))
    assert restitution.energy_restitution(t_star) ** 2 == pytest.approx(mc_e2, abs=4 * mc_e2_err)


@pytest.mark.parametrize("t_star", [0.02, 0.3, 5.0, 300.0])
def test_restitution_pdf_is_normalised_and_matches_its_cdf(t_star):
    """f integrates to 1 on (0, 1) and to <e>, <e^2> with weights e, e^2 (a quadrature in e,
    independent of the quadrature in the impact speed of ``mean_restitution``), and is the
    derivative of the closed-form CDF.  f has a slowly decaying tail 1/(e ln^3 e) at e -> 0, so
    the quadrature runs in ln L, L = -ln e, from 1e-4 to 1e8 (the tail beyond holds
    1 - exp(-1/(4 T* L^2)) < 1e-12 of the mass); trapezoids on 40,000 points: 1e-7."""
    ln_l = np.linspace(math.log(1e-4), math.log(1e8), 40_001)
    L = np.exp(ln_l)
    e = np.exp(-L)
    # de = e dL = e L d(ln L); the pdf is written in L directly (e underflows for L > 700)
    dens = np.exp(-1.0 / (4.0 * t_star * L * L)) / (2.0 * t_star * L**3) * L
    assert np.trapz(dens, ln_l) == pytest.approx(1.0, abs=1e-7)
    assert np.trapz(dens * e, ln_l) == pytest.approx(restitution.mean_restitution(t_star), abs=1e-7)
    assert np.trapz(dens * e * e, ln_l) == pytest.approx(restitution.mean_restitution(t_star, power=2), abs=1e-7)
    mid = (L > 0.01) & (L < 5.0)
    np.testing.assert_allclose(restitution.restitution_pdf(e[mid], t_star) * e[mid], dens[mid] / L[mid], rtol=1e-10, atol=1e-12)
    e = np.linspace(0.05, 0.95, 19)
    h = 1e-6
    dcdf = (restitution.restitution_cdf(e + h, t_star) - restitution.restitution_cdf(e - h, t_star)) / (2 * h)
    np.testing.assert_allclose(dcdf, restitution.restitution_pdf(e, t_star), rtol=1e-6, atol=1e-8)


def _blocks(St: float, n: int, warmup: float, strain: float, blocks: int, seed: int):
    """A sheared impact-law DPS (a = gamma = 1, phi = 0.15) in blocks: (T, block <e>, block T)."""
    side = (n * 4.0 / 3.0 * math.pi / 0.15) ** (1.0 / 3.0)
    box = PeriodicBox(size=[side] * 3, shear_rate=1.0)
    particles = Particles(random_positions(box, np.ones(n), seed=seed), np.ones(n))
    cfg = dps.config_from_parameters(1.0, stokes_number=St)
    cfg.warmup, cfg.impact_beta = warmup, BETA
    state = dps.initial_state(box, particles, cfg)
    every = max(1, int(0.1 / state.dt))
    steps = every * round(warmup / state.dt / every)
    dps.simulate(box, particles, cfg, steps=steps, sample_every=every, state=state)
    e_b, T_b, last = [], [], np.zeros(2)
    for _ in range(blocks):
        t0 = state.time
        steps += every * round(strain / blocks / state.dt / every)
        res = dps.simulate(box, particles, cfg, steps=steps, sample_every=every, state=state)
        acc = state.stats_restitution[0, :2].copy()
        e_b.append((acc[1] - last[1]) / (acc[0] - last[0]))
        T_b.append(np.mean(np.asarray(state.series_T)[np.asarray(state.series_t) > t0 + 1e-9]))
        last = acc
    return res.statistics, np.array(e_b), np.array(T_b)


def test_sheared_dps_mean_restitution_against_eq_3_107():
    """St = 20, phi = 0.15, e_max = 1, beta = 35 (the thesis's <e_pp> = 0.7 case of fig 3-28):
    150 spheres, 10 strain units of warm-up and 30 in 6 blocks.  Eq 3-107 assumes a Maxwellian
    of the fluctuations alone; here T = 6 (gamma a)^2, so the mean shear across a contact (2 gamma
    a) is a minor part of the impact speeds, and benchmarks/restitution_study.py finds the
    derived eq 3-107 within 0.2% at 500 spheres.  Asserted within 3 standard errors of the block
    means, plus eq 3-107's own spread over the measured T's standard error; the printed eq 3-106
    (0.86 here, 9 standard errors off) is excluded at 5."""
    st, e_b, T_b = _blocks(20.0, 150, 10.0, 30.0, 6, seed=2)
    mean = st["restitution"]["pairs"]["mean"]
    T, T_err = st["granular_temperature"], float(np.std(T_b, ddof=1) / math.sqrt(len(T_b)))
    v_l = 0.5 * BETA / 20.0
    pred = restitution.mean_restitution(T / v_l**2)
    spread = 0.5 * abs(restitution.mean_restitution((T + T_err) / v_l**2)
                       - restitution.mean_restitution((T - T_err) / v_l**2))
    err = float(np.std(e_b, ddof=1) / math.sqrt(len(e_b)))
    check_close("DPS, St = 20, phi = 0.15, impact law (beta = 35): <e_pp>", mean, pred,
                atol=3 * math.hypot(err, spread), reference="eq 3-107 (derived) at the run's own T",
                tolerance_from="3 standard errors of 6 block means + eq 3-107's spread over T's error")
    printed = restitution.mean_restitution(4 * T / v_l**2)
    assert abs(mean - printed) > 5 * math.hypot(err, spread), (mean, printed)
    assert st["restitution"]["pairs"]["elastic_impacts"] == 0  # the TC threshold is not reached here


# ----------------------------------------------------------------------------------------
# Scene keys
# ----------------------------------------------------------------------------------------
SCENE = """
name = "impact"
[domain]
size = [10.0, 10.0, 10.0]
shear_rate = 1.0
[particles]
radius = 1.0
[particles.random]
volume_fraction = 0.1
seed = 2
initial_temperature = 1.0
[model]
kind = "dps"
stokes_number = 20.0
restitution = { model = "impact", e_max = 1.0, beta = 35.0 }
[time]
steps = 300
[output]
every = 100
trajectory = false
"""


@pytest.mark.parametrize("value,word", [
    ("1.5", "must lie in [0, 1]"),
    ("-0.1", "must lie in [0, 1]"),
    ('"soft"', "give a number in [0, 1] or a table"),
    ('{model = "impact", beta = 0.0}', "beta = 0.0: must be a positive number"),
    ('{model = "impact", e_max = 1.2}', "e_max = 1.2: must be a number in [0, 1]"),
    ('{model = "legendre"}', "model = 'legendre': must be \"impact\""),
    ('{model = "impact", bta = 3.0}', "did you mean model.restitution.beta?"),
    ('{model = "constant", e_max = 0.8, beta = 3.0}', "beta applies to model = \"impact\""),
])
def test_bad_restitution_is_refused_with_exit_2(tmp_path, capsys, value, word):
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    rc = main(["check", str(path), "--set", f"model.restitution={value}"])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("invalid:")]
    assert rc == 2 and len(lines) == 1 and word in lines[0], err


def test_restitution_keys_parse():
    """A number stays the constant e; the table's defaults are e_max = 1 and beta = 35."""
    import tomllib

    table = tomllib.loads(SCENE)
    assert restitution.parse_restitution(0.8) == restitution.RestitutionLaw("constant", 0.8, 0.0)
    assert restitution.parse_restitution({"model": "impact"}) == restitution.RestitutionLaw("impact", 1.0, BETA)
    assert parse_scene(table).model["restitution"] == {"model": "impact", "e_max": 1.0, "beta": 35.0}
    table["model"]["restitution"] = {"model": "impact", "e_max": 2.0}
    with pytest.raises(SceneError, match="e_max"):
        parse_scene(table)


def test_impact_law_scene_runs_and_reports(tmp_path):
    """Smoke: the impact law from a scene through ``fcmfem run``; results.json carries the law
    and the restitution statistics (mean within the histogram's range, counts consistent)."""
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "-q"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["model"]["restitution_law"] == {"model": "impact", "e_max": 1.0, "beta": 35.0}
    rest = res["statistics"]["restitution"]
    assert rest["model"] == "impact" and len(rest["histogram_edges"]) == len(rest["pairs"]["histogram"]) + 1
    assert sum(rest["pairs"]["histogram"]) == rest["pairs"]["collisions"] > 0
    assert 0.0 < rest["pairs"]["mean"] < 1.0
