"""Inelastic spheres in shear (thesis section 7): constant e (figs 3-25a, 3-26) and a restitution
that depends on the impact velocity (section 7.2, eqs 3-100 to 3-107, fig 3-27).

Part 1, constant e: St = 5, phi = 0.15, e = 1, 0.9, 0.7, 0.6, 0.5.  The DPS granular temperature
against the dissipation ratio (tau_p/tau_c)(1 - e^2)/2, with tau_c from eq 3-43 at the simulated
T (as the thesis does; its text says "eq 3.42", which is the binary-collision trajectory) and
from the DPS's own collision count, and the ignited theory (eq 3-37, theory.inelastic_temperature)
for e from 1 to 0.1.

Part 2, the impact law e = exp(-beta/St_imp) (e_max = 1, beta = 35, Legendre et al. 2005): St =
10, 20, 50, 100, phi = 0.15.  The DPS's mean restitution <e_pp> over collisions and its
histogram against eq 3-107 and eq 3-106 at the run's own T* = T/V_L^2, V_L = (beta/2) a/tau_p
(fcmfem.restitution: the density as derived and as printed, which is the derived one at 4 T*),
and T against eq 3-37 at e = <e_pp> (fig 3-28).

Every run: 500 spheres (a = 1, gamma = 1) on the streamlines in a Lees-Edwards cube, a warm-up
of 20 strain units (2 St for the impact law: T relaxes over tau_p), then 8 blocks of 10 strain
units; errors are the standard error of the block means.  Writes docs/data/restitution.json and
docs/img/restitution_{dissipation,pdf}.png.  About 5 minutes on one core (--quick: 150
spheres, 15 seconds, written under out/restitution_quick/ only):

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/restitution_study.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from fcmfem import dps, restitution, theory  # noqa: E402
from fcmfem.domains import PeriodicBox  # noqa: E402
from fcmfem.particles import Particles  # noqa: E402
from fcmfem.placement import random_positions  # noqa: E402

PHI = 0.15
ST_CONSTANT = 5.0
RESTITUTIONS = (1.0, 0.9, 0.7, 0.6, 0.5)
ST_IMPACT = (10.0, 20.0, 50.0, 100.0)
BETA = restitution.LEGENDRE_BETA


# ----------------------------------------------------------------------------------------
# One run in blocks
# ----------------------------------------------------------------------------------------
def run_blocks(St: float, e: float, beta: float, n: int, warmup: float, strain: float, blocks: int,
               seed: int = 1) -> dict:
    """A sheared DPS (a = 1, gamma = 1, phi = PHI) run as a warm-up and ``blocks`` blocks of
    strain/blocks each: block means of T, the collision frequency and the restitution."""
    side = (n * 4.0 / 3.0 * math.pi / PHI) ** (1.0 / 3.0)
    box = PeriodicBox(size=[side] * 3, shear_rate=1.0)
    particles = Particles(random_positions(box, np.ones(n), seed=seed), np.ones(n))
    cfg = dps.config_from_parameters(1.0, stokes_number=St, restitution=e)
    cfg.warmup, cfg.impact_beta = float(warmup), float(beta)
    state = dps.initial_state(box, particles, cfg)
    # whole sample intervals, so that the statistics start exactly at the end of the warm-up
    every = max(1, int(0.1 / state.dt))
    steps = every * max(1, round(warmup / state.dt / every))
    wall = time.perf_counter()
    res = dps.simulate(box, particles, cfg, steps=steps, sample_every=every, state=state)
    per_block = every * max(1, round(strain / blocks / state.dt / every))
    T_blocks, f_blocks, e_blocks = [], [], []
    last = (0, np.zeros(2), 0.0)
    for b in range(blocks):
        t_start = state.time
        steps += per_block
        res = dps.simulate(box, particles, cfg, steps=steps, sample_every=every, state=state)
        ts = np.asarray(state.series_t)
        T_blocks.append(float(np.mean(np.asarray(state.series_T)[ts > t_start + 1e-9])))
        ncoll = state.stats_collisions
        f_blocks.append(2.0 * (ncoll - last[0]) / (n * (state.time - t_start)))
        acc = state.stats_restitution[0, :2].copy()
        d = acc - last[1]
        e_blocks.append(d[1] / d[0] if d[0] else math.nan)
        last = (ncoll, acc, state.time)
    st = res.statistics
    rest = st.get("restitution", {}).get("pairs", {})
    stderr = (lambda x: float(np.std(x, ddof=1) / math.sqrt(len(x))))
    return {"St": St, "e": e, "beta": beta, "n": n, "warmup": warmup, "strain": strain, "blocks": blocks,
            "T": st["granular_temperature"], "T_stderr": stderr(T_blocks),
            "collision_frequency": st["collision_frequency"], "collision_frequency_stderr": stderr(f_blocks),
            "repeat_fraction": st["repeat_fraction"],
            "mean_e": rest.get("mean"), "mean_e_stderr": stderr(e_blocks) if rest else None,
            "mean_e2": rest.get("mean_square"), "collisions": rest.get("collisions"),
            "elastic_impacts": rest.get("elastic_impacts"),
            "histogram": [int(c) for c in rest["histogram"]] if rest else None,
            "wall_s": time.perf_counter() - wall}


# ----------------------------------------------------------------------------------------
# Part 1: constant e
# ----------------------------------------------------------------------------------------
def dissipation_ratio(St: float, e: float, tau_c: float) -> float:
    """(tau_p/tau_c)(1 - e^2)/2 with tau_p = St/gamma, gamma = 1 (fig 3-26)."""
    return St / tau_c * (1.0 - e * e) / 2.0


def theory_temperature(St: float, e: float) -> float:
    """Ignited T/(gamma a)^2 at restitution e (eq 3-37; eq 3-35 for e = 1)."""
    return theory.inelastic_temperature(St, PHI, e) if e < 1.0 else theory.ignited_temperature(St, PHI)


def constant_part(n: int, warmup: float, strain: float, blocks: int) -> dict:
    rows = []
    for e in RESTITUTIONS:
        r = run_blocks(ST_CONSTANT, e, 0.0, n, warmup, strain, blocks)
        tau_343 = theory.collision_time(r["T"], PHI, 1.0)
        tau_dps = 1.0 / r["collision_frequency"]
        r.update({"tau_c_eq343": tau_343, "tau_c_dps": tau_dps,
                  "ratio_eq343": dissipation_ratio(ST_CONSTANT, e, tau_343),
                  "ratio_dps": dissipation_ratio(ST_CONSTANT, e, tau_dps),
                  "T_theory": theory_temperature(ST_CONSTANT, e)})
        rows.append(r)
        print(f"St {ST_CONSTANT:g} e {e:g}: T {r['T']:.4g} +- {r['T_stderr']:.2g} (eq 3-37 {r['T_theory']:.4g}), "
              f"ratio {r['ratio_eq343']:.3g} (eq 3-43 tau_c) / {r['ratio_dps']:.3g} (DPS tau_c), "
              f"{r['wall_s']:.1f} s", flush=True)
    line_e = np.linspace(1.0, 0.1, 46)
    line_T = [theory_temperature(ST_CONSTANT, float(e)) for e in line_e]
    line_ratio = [dissipation_ratio(ST_CONSTANT, float(e), theory.collision_time(T, PHI, 1.0))
                  for e, T in zip(line_e, line_T)]
    return {"St": ST_CONSTANT, "phi": PHI, "rows": rows,
            "theory_line": {"e": line_e.tolist(), "T": line_T, "ratio": line_ratio}}


# ----------------------------------------------------------------------------------------
# Part 2: the impact law
# ----------------------------------------------------------------------------------------
def energy_columns(St: float, T: float, t_star: float, mean_e: float) -> dict:
    """Eq 3-37 at e = <e_pp> (fig 3-28) and at the energy-weighted e_E (restitution.energy_restitution)."""
    e_energy = restitution.energy_restitution(t_star)
    return {"T_eq337_at_mean_e": theory.inelastic_temperature(St, PHI, mean_e), "e_energy": e_energy,
            "T_eq337_at_e_energy": theory.inelastic_temperature(St, PHI, e_energy)}


def impact_part(n: int, warmup: float, strain: float, blocks: int, quick: bool = False) -> dict:
    rows = []
    edges = restitution.HISTOGRAM_EDGES
    for St in ST_IMPACT:
        # T relaxes over tau_p = St strain units: warm up for 2 St at least (but in --quick)
        r = run_blocks(St, 1.0, BETA, n, warmup if quick else max(warmup, 2.0 * St), strain, blocks)
        v_l = 0.5 * BETA / St  # (beta/2) a/tau_p, a = gamma = 1 (eq 3-102)
        t_star = r["T"] / v_l**2
        t_lo, t_hi = (r["T"] - r["T_stderr"]) / v_l**2, (r["T"] + r["T_stderr"]) / v_l**2
        derived = restitution.mean_restitution(t_star)
        r.update({"V_L": v_l, "T_star": t_star, "mean_e_derived": derived,
                  # eq 3-107's spread over the measured T's standard error
                  "mean_e_derived_spread": 0.5 * abs(restitution.mean_restitution(t_hi)
                                                     - restitution.mean_restitution(t_lo)),
                  "mean_e_printed": restitution.mean_restitution(4.0 * t_star),
                  "histogram_derived": (r["collisions"] * restitution.histogram_probabilities(t_star)).tolist(),
                  "histogram_printed": (r["collisions"] * restitution.histogram_probabilities(4.0 * t_star)).tolist(),
                  **energy_columns(St, r["T"], t_star, r["mean_e"])})
        rows.append(r)
        print(f"St {St:g}: T {r['T']:.4g} +- {r['T_stderr']:.2g} (T* {t_star:.3g}), <e_pp> {r['mean_e']:.4f} +- "
              f"{r['mean_e_stderr']:.2g}, eq 3-107 {derived:.4f} +- {r['mean_e_derived_spread']:.2g} (printed "
              f"{r['mean_e_printed']:.4f}); eq 3-37 at <e>: T {r['T_eq337_at_mean_e']:.4g}, at e_E = "
              f"{r['e_energy']:.4f}: T {r['T_eq337_at_e_energy']:.4g}; "
              f"{r['elastic_impacts']} TC-elastic impacts of {r['collisions'] + r['elastic_impacts']}, "
              f"repeats {r['repeat_fraction']:.0%}, {r['wall_s']:.1f} s", flush=True)
    return {"phi": PHI, "beta": BETA, "e_max": 1.0, "histogram_edges": edges.tolist(), "rows": rows}


# ----------------------------------------------------------------------------------------
# Figures
# ----------------------------------------------------------------------------------------
def dissipation_figure(part: dict, path: Path) -> None:
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.5, 3.8))
    line = part["theory_line"]
    ax1.plot(line["ratio"], line["T"], "k-", lw=1, label="ignited theory, eq 3-37 (e = 1 to 0.1)")
    rows = part["rows"]
    for key, mark, lab in (("ratio_eq343", "s", "DPS, tau_c from eq 3-43 at its T"),
                           ("ratio_dps", "o", "DPS, tau_c from its collision count")):
        ax1.errorbar([r[key] for r in rows], [r["T"] for r in rows], yerr=[r["T_stderr"] for r in rows],
                     fmt=mark, mfc="none", ms=6, label=lab)
    for r in rows:
        ax1.annotate(f"e={r['e']:g}", (r["ratio_eq343"], r["T"]), textcoords="offset points", xytext=(5, 3),
                     fontsize=7)
    ax1.set_yscale("log")
    ax1.set_xlabel("(tau_p / tau_c)(1 - e^2)/2")
    ax1.set_ylabel("T / (gamma a)^2")
    ax1.set_title(f"fig 3-26: St = {part['St']:g}, phi = {part['phi']:g}", fontsize=9)
    ax1.legend(fontsize=7)
    ax2.plot(line["e"], line["T"], "k-", lw=1, label="eq 3-37")
    ax2.errorbar([r["e"] for r in rows], [r["T"] for r in rows], yerr=[r["T_stderr"] for r in rows], fmt="s",
                 mfc="none", label="DPS")
    ax2.set_yscale("log")
    ax2.set_xlabel("e")
    ax2.set_ylabel("T / (gamma a)^2")
    ax2.set_title("fig 3-25a", fontsize=9)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def pdf_figure(part: dict, path: Path) -> None:
    edges = np.asarray(part["histogram_edges"])
    width = np.diff(edges)
    mid = 0.5 * (edges[1:] + edges[:-1])
    fig, axes = plt.subplots(1, len(part["rows"]), figsize=(3.0 * len(part["rows"]), 3.2), sharey=False)
    for ax, r in zip(np.atleast_1d(axes), part["rows"]):
        n = r["collisions"]
        ax.step(edges, np.append(np.asarray(r["histogram"]) / (n * width), np.nan), where="post", color="C0",
                label="DPS")
        e = np.linspace(1e-4, 1.0 - 1e-6, 800)
        ax.plot(e, restitution.restitution_pdf(e, r["T_star"]), "k-", lw=1, label="eq 3-106 derived")
        ax.plot(e, restitution.printed_restitution_pdf(e, r["T_star"]), "k:", lw=1, label="eq 3-106 printed")
        ax.plot(mid, np.asarray(r["histogram_derived"]) / (n * width), "k.", ms=3)
        ax.set_title(f"St = {r['St']:g}: <e> {r['mean_e']:.3f} (eq 3-107 {r['mean_e_derived']:.3f})", fontsize=8)
        ax.set_xlabel("e_pp")
    np.atleast_1d(axes)[0].set_ylabel("f(e_pp)")
    np.atleast_1d(axes)[0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="150 spheres, short runs; output under out/ only")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    t0 = time.perf_counter()
    n, warmup, strain, blocks = (150, 10.0, 20.0, 4) if args.quick else (500, 20.0, 80.0, 8)
    data = {"constant": constant_part(n, warmup, strain, blocks), "impact": impact_part(n, warmup, strain, blocks, args.quick)}
    command = "NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/restitution_study.py" + (" --quick" if args.quick else "")
    data.update({"command": command, "machine": f"{platform.node()} ({platform.machine()}, 2 cores shared)",
                 "date": time.strftime("%Y-%m-%d"), "seconds": time.perf_counter() - t0})
    if args.quick:
        data_dir = img_dir = ROOT / "out" / "restitution_quick"
        data_dir.mkdir(parents=True, exist_ok=True)
    else:
        data_dir, img_dir = ROOT / "docs" / "data", ROOT / "docs" / "img"
    (data_dir / "restitution.json").write_text(json.dumps(data, indent=1))
    dissipation_figure(data["constant"], img_dir / "restitution_dissipation.png")
    pdf_figure(data["impact"], img_dir / "restitution_pdf.png")
    print(f"{command}: {data['seconds']:.0f} s on {data['machine']}; wrote {data_dir / 'restitution.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
