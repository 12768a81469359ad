"""Particulate viscosity of sheared inertial spheres: the DPS against the kinetic theory (fig 3-19).

For St = 1, 3.5, 5, 10 and phi = 0.05 to 0.4 (e = 1) a Lees-Edwards DPS measures the particle
phase's shear stress, kinetic rho_p phi T_12 and collisional theta_12 (the collision virial,
eq 3-46), and its viscosities mu = -sigma_12/gamma in units of rho_p phi gamma a^2
(``statistics["particulate_viscosity"]``).  The lines are ``fcmfem.particulate_viscosity``:
the full moment solution (eq 3-63 with eq 3-69, solid) and the Boussinesq model (eqs 3-67 with
its c1 sign corrected, 3-68 and 3-69, dashed).

Set-up: N = 500 spheres (a = gamma = 1) at random positions, started with a Maxwellian about the
local flow at the full solution's temperature (so the warm-up can be short), warm-up
max(3 St, 15) strain units, then six blocks over max(6 St, 30) strain units (each block at least
tau_p = St long); the error bars are the block standard errors.  The ``energy_balance`` column is the shear work over the drag
dissipation, exactly 1 in steady state for e = 1 (``particulate_viscosity`` docstring);
``energy_balance_steady`` in the data removes the change of the fluctuation energy over the window.

Writes docs/data/particulate_viscosity.json, docs/img/particulate_viscosity.png and the table
between ``<!-- viscosity-table -->`` markers in docs/dps.md.  About 7 minutes on one loaded core here (St = 10, phi = 0.4 is half of it)
(``--quick``: St = 5 and 10 at phi = 0.1 and 0.3, 150 spheres, 10 s, writes nothing
under docs/ unless ``--write``)::

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/viscosity_study.py [--quick] [--write]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fcmfem import dps, theory  # noqa: E402
from fcmfem import particulate_viscosity as pv  # noqa: E402
from fcmfem.domains import PeriodicBox  # noqa: E402
from fcmfem.particles import Particles  # noqa: E402
from fcmfem.placement import random_positions  # noqa: E402

DATA = ROOT / "docs" / "data" / "particulate_viscosity.json"
IMAGE = ROOT / "docs" / "img" / "particulate_viscosity.png"
START, END = "<!-- viscosity-table -->", "<!-- /viscosity-table -->"
PARTS = ("kinetic", "collisional", "total")


def quenched_kinetic(St: float, phi: float) -> float:
    """mu_kin of the quenched state, -T_12 of eq 3-52 (corrected by its factor 2), thesis units."""
    return -float(theory.quenched_kinetic_stress(St, phi)[0, 1])


def run_case(St: float, phi: float, n: int, seed: int = 1, blocks: int = 6) -> dict:
    """One sheared DPS run; its viscosities (thesis units) per block, their mean and standard error."""
    side = (n * 4.0 / 3.0 * math.pi / phi) ** (1.0 / 3.0)
    box = PeriodicBox(size=[side] * 3, shear_rate=1.0)
    pos = random_positions(box, np.ones(n), seed=seed)
    T0 = pv.full_temperature(St, phi)
    parts = Particles(pos, np.ones(n), velocities=dps.initial_velocities(box, pos, T0, seed=seed + 1))
    warm, span = max(3.0 * St, 15.0), max(6.0 * St, 30.0)
    cfg = dps.config_from_parameters(1.0, stokes_number=St)
    cfg.warmup = warm
    state = dps.initial_state(box, parts, cfg)
    every = max(1, int(0.25 / state.dt))
    t0 = time.perf_counter()
    cumulative = []
    for k in range(blocks + 1):
        steps = int(round((warm + k * span / blocks) / state.dt))
        res = dps.simulate(box, parts, cfg, steps=steps, sample_every=every, state=state)
        cumulative.append(res.statistics)
    st = res.statistics
    # the energy balance with the change of the fluctuation energy over the window, (3/2) rho_p phi dT/dt
    ts_t, ts_T = np.asarray(st["time_series"]["t"]), np.asarray(st["time_series"]["granular_temperature"])
    dEdt = 1.5 * phi * (np.interp(warm + span, ts_t, ts_T) - np.interp(warm, ts_t, ts_T)) / span
    per_block = pv.block_viscosities(cumulative, 1.0, phi)  # rho_p = 1, gamma = 1, a = 1
    mean = st["particulate_viscosity"]["viscosity_thesis_units"]
    err = per_block.std(axis=0, ddof=1) / math.sqrt(blocks)
    T = st["granular_temperature"]
    full, model = pv.full_viscosity(St, phi), pv.boussinesq_viscosity(St, phi)
    return {"St": St, "phi": phi, "n": n, "warmup": warm, "averaging": span, "wall_s": time.perf_counter() - t0,
            "T": T, "T_full": full.temperature, "T_boussinesq": model.temperature,
            "dps": {k: mean[k] for k in PARTS}, "dps_stderr": dict(zip(PARTS, err.tolist())),
            "blocks": per_block.tolist(), "energy_balance": st["particulate_viscosity"]["energy_balance"],
            "energy_balance_steady": (st["particulate_viscosity"]["viscosity"]["total"] - dEdt)
            / (np.trace(st["kinetic_stress"]) / St),
            "full": full.to_dict(), "boussinesq": model.to_dict(),
            # eq 3-69 with the run's own mu_kin and T: the Enskog closure alone
            "eq369_at_measured": pv.collisional_viscosity(mean["kinetic"], T, phi),
            "repeat_fraction": st["repeat_fraction"], "collision_frequency": st["collision_frequency"]}


def table(rows: list[dict]) -> list[str]:
    lines = ["| St | phi | mu_kin DPS | full | model | quenched eq 3-52 | mu_coll DPS | full | eq 3-69 at DPS mu_kin, T | mu DPS | full | "
             "model | DPS/full (total) | energy balance |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        d, e, f, m = r["dps"], r["dps_stderr"], r["full"], r["boussinesq"]
        lines.append(f"| {r['St']:g} | {r['phi']:g} | {d['kinetic']:.4g} ± {e['kinetic']:.2g} | {f['kinetic']:.4g} | "
                     f"{m['kinetic']:.4g} | {quenched_kinetic(r['St'], r['phi']):.3g} | {d['collisional']:.4g} ± {e['collisional']:.2g} | {f['collisional']:.4g} | "
                     f"{r['eq369_at_measured']:.4g} | {d['total']:.4g} ± {e['total']:.2g} | {f['total']:.4g} | "
                     f"{m['total']:.4g} | {d['total'] / f['total']:.3f} | {r['energy_balance']:.4f} |")
    return lines


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sts = sorted({r["St"] for r in rows})
    fig, axes = plt.subplots(1, len(sts), figsize=(4.2 * len(sts), 4.0), squeeze=False)
    grid = np.linspace(0.04, 0.42, 60)
    colours = {"kinetic": "tab:blue", "collisional": "tab:orange", "total": "k"}
    for ax, St in zip(axes[0], sts):
        full = [pv.full_viscosity(St, p) for p in grid]
        model = [pv.boussinesq_viscosity(St, p) for p in grid]
        for part in PARTS:
            c = colours[part]
            ax.plot(grid, [getattr(v, part) for v in full], "-", color=c, label=f"{part}, full (3-63, 3-69)")
            ax.plot(grid, [getattr(v, part) for v in model], "--", color=c, lw=1, label=f"{part}, Boussinesq (3-68)")
            pts = [r for r in rows if r["St"] == St]
            if part == "kinetic" and St < 5:
                ax.plot(grid, [quenched_kinetic(St, p) for p in grid], ":", color=c, label="kinetic, quenched (3-52)")
            ax.errorbar([r["phi"] for r in pts], [r["dps"][part] for r in pts],
                        yerr=[r["dps_stderr"][part] for r in pts], fmt="o", color=c, ms=4, capsize=2)
        ax.set_yscale("log")
        ax.set_xlabel("phi")
        ax.set_title(f"St = {St:g}, e = 1")
    axes[0][0].set_ylabel("mu / (rho_p phi gamma a^2)")
    axes[0][-1].legend(fontsize=6, loc="best")
    if len(sts) > 1 and sts[0] < 5:
        quenched = [(h, lab) for h, lab in zip(*axes[0][0].get_legend_handles_labels()) if "quenched" in lab]
        axes[0][0].legend(*zip(*quenched), fontsize=6, loc="lower right")
    fig.suptitle("Particulate viscosity: DPS (symbols, block errors) vs kinetic theory (fig 3-19)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_table(lines: list[str]) -> None:
    page = ROOT / "docs" / "dps.md"
    text = page.read_text()
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    page.write_text(head + START + "\n" + "\n".join(lines) + "\n" + END + tail)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="St = 5, 10 at phi = 0.1, 0.3 with 150 spheres")
    ap.add_argument("--write", action="store_true", help="with --quick: write docs/ anyway")
    ap.add_argument("--replot", action="store_true", help="rewrite the table and the figure from the data file")
    ap.add_argument("-n", type=int, default=500, help="spheres per run (default 500)")
    args = ap.parse_args(argv)
    print(f"# {' '.join([Path(sys.executable).name, *sys.argv])}")
    print(f"# machine: {platform.node()} {platform.processor() or platform.machine()}, python {platform.python_version()}")
    if args.replot:
        rows = json.loads(DATA.read_text())["rows"]
        plot(rows, IMAGE)
        write_table(table(rows))
        return
    if args.quick:
        cases, n = [(St, phi) for St in (5.0, 10.0) for phi in (0.1, 0.3)], 150
    else:
        cases, n = [(St, phi) for St in (1.0, 3.5, 5.0, 10.0) for phi in (0.05, 0.1, 0.2, 0.3, 0.4)], args.n
    rows = []
    t0 = time.perf_counter()
    for St, phi in cases:
        rows.append(run_case(St, phi, n))
        r = rows[-1]
        print(f"St = {St:g}, phi = {phi:g}: mu DPS {r['dps']['total']:.4g} +- {r['dps_stderr']['total']:.2g}, "
              f"full {r['full']['total']:.4g}, model {r['boussinesq']['total']:.4g} ({r['wall_s']:.0f} s)", flush=True)
    lines = table(rows)
    print("\n".join(lines))
    print(f"# total {time.perf_counter() - t0:.0f} s")
    if args.quick and not args.write:
        return
    meta = {"command": " ".join(["benchmarks/viscosity_study.py", *(argv if argv is not None else sys.argv[1:])]),
            "machine": platform.node(), "date": time.strftime("%Y-%m-%d"), "restitution": 1.0, "rows": rows}
    DATA.write_text(json.dumps(meta, indent=1))
    plot(rows, IMAGE)
    write_table(lines)


if __name__ == "__main__":
    main()
