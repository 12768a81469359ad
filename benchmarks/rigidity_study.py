"""Rigidity iterations per evaluation against the volume fraction, with lubrication: nested
against coupled (``solver.rigidity_scheme``).

Every evaluation of a lubricated FCM suspension with stresslets solves the rigidity condition
(thesis eq 2-11) and the lubrication pair condition (section 3-5).  "nested" runs a rigidity CG
for every step of the lubrication GMRES; "coupled" (the default, ``fcmfem/coupled.py``) runs
one GMRES over stresslets and pair velocities together.  Each iteration of either is one
Stokes solve.  Three settings: before (nested, plain CG), coupled with no preconditioner, and
coupled with the pair-block preconditioner (``solver.rigidity_preconditioner = "pairs"``,
``fcmfem/preconditioner.py``; the defaults now).  Here: random suspensions of ``--count`` unit spheres at phi = 0.05 ... 0.35
in shear (gamma = 1), thesis barrier and lubrication range 2.2, spectral grid with sigma =
2 grid spacings, 5 sigma truncation, rigidity rtol 1e-6 (the default), dt = 0.01 for
``--steps`` steps (RK4 start-up, then AB4), each scene run through the CLI's runner, so the
numbers are those of results.json's ``solver`` section (``rigidity_iterations_per_evaluation``,
``volume_fraction``).  Then the issue's case, ``scenes/dense-lubricated.toml`` (200 spheres at
phi = 0.35 on 48^3), for ``--dense-steps`` steps with each scheme: time per step.

Writes docs/data/rigidity.json and docs/img/rigidity_iterations.png.

Run:  .venv/bin/python benchmarks/rigidity_study.py [--quick]   (about 15 minutes on 2 cores;
      --quick: 60 spheres, 3 steps, 4 dense steps, about 3 minutes)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fcmfem.run import run_table  # noqa: E402
from fcmfem.scene import load_table  # noqa: E402

PHIS = (0.05, 0.15, 0.25, 0.35)
#: (rigidity_scheme, rigidity_preconditioner): before (the nested CG of every lubrication GMRES
#: step, unpreconditioned), the coupled GMRES alone, and with the pair-block preconditioner (now)
CONFIGS = (("nested", "none"), ("coupled", "none"), ("coupled", "pairs"))
LABELS = {CONFIGS[0]: "before: nested, plain CG", CONFIGS[1]: "coupled GMRES", CONFIGS[2]: "coupled + pair blocks"}
SIGMA_PER_SPACING = 2.0  # the 48^3 box of 13.38 radii: sigma = a / sqrt(pi) = 2.0 dx
TARGET = 20  # rigidity iterations per evaluation at phi = 0.35 (the issue)


def suspension_table(count: int, phi: float, steps: int, config: tuple[str, str], seed: int = 5) -> dict:
    """A sheared random suspension of ``count`` unit spheres at volume fraction phi."""
    side = (count * 4.0 / 3.0 * math.pi / phi) ** (1.0 / 3.0)
    points = 8 * math.ceil(side * SIGMA_PER_SPACING * math.sqrt(math.pi) / 8.0)
    return {
        "name": f"rigidity-phi{phi:.2f}-{'-'.join(config)}",
        "fluid": {"viscosity": 1.0},
        "domain": {"kind": "periodic", "size": [side] * 3, "shear_rate": 1.0},
        "particles": {"radius": 1.0, "random": {"count": count, "seed": seed}},
        "model": {"kind": "fcm", "dipole": "stresslet", "repulsion": {"range": 2.2}, "lubrication": {"range": 2.2}},
        "solver": {"backend": "spectral", "grid": [points] * 3, "truncation": 5.0,
                   "rigidity_scheme": config[0], "rigidity_preconditioner": config[1]},
        "time": {"steps": steps, "dt": 0.01},
        "output": {"every": max(steps, 1), "trajectory": False},
    }


def run(table: dict, out: Path) -> dict:
    """One run; the solver counters and timing of its results.json."""
    _, res = run_table(table, out)
    solver, timing = res["solver"], res["timing"]
    return {
        "volume_fraction": solver["volume_fraction"],
        "grid": solver["grid"][0],
        "evaluations": solver["evaluations"],
        "mobility_calls": solver["mobility_calls"],
        "rigidity_iterations": solver["rigidity_iterations"],
        "rigidity_iterations_per_evaluation": solver["rigidity_iterations_per_evaluation"],
        "rigidity_iterations_per_call": solver["rigidity_iterations_per_call"],
        "stokes_solves": solver["solves"],
        "unconverged": solver["rigidity_unconverged"],
        "steps": timing["steps"],
        "solve_s": timing["solve_s"],
        "s_per_step": timing["solve_s"] / max(timing["steps"], 1),
        "warnings": res["warnings"],
    }


def dense_case(steps: int, config: tuple[str, str], out: Path) -> dict:
    table = load_table(ROOT / "scenes" / "dense-lubricated.toml",
                       [f"time.steps={steps}", f"solver.rigidity_scheme={config[0]}",
                        f"solver.rigidity_preconditioner={config[1]}"])
    return run(table, out)


def figure(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.0, 3.6))
    for config, marker in zip(CONFIGS, ("s", "^", "o")):
        rows = [r for r in data["suspensions"] if (r["scheme"], r["preconditioner"]) == config]
        phi = [r["volume_fraction"] for r in rows]
        ax.plot(phi, [r["rigidity_iterations_per_evaluation"] for r in rows], marker=marker, label=LABELS[config])
        bx.plot(phi, [r["mobility_calls"] / r["evaluations"] for r in rows], marker=marker, label=LABELS[config])
    ax.axhline(TARGET, color="0.5", ls="--", lw=0.8, label=f"target {TARGET}")
    ax.set_yscale("log")
    ax.set_xlabel(r"$\phi$")
    ax.set_ylabel("rigidity iterations (Stokes solves) / evaluation")
    ax.legend(frameon=False, fontsize=8)
    bx.set_xlabel(r"$\phi$")
    bx.set_ylabel("mobility calls / evaluation")
    bx.legend(frameon=False, fontsize=8)
    n = data["settings"]["count"]
    fig.suptitle(f"{n} spheres, shear, barrier + lubrication, rigidity rtol 1e-6, "
                 f"{data['settings']['steps']} steps", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="60 spheres, 3 steps, 4 dense steps")
    parser.add_argument("--count", type=int, default=None)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--dense-steps", type=int, default=None)
    parser.add_argument("--out", type=Path, default=ROOT / "docs")
    args = parser.parse_args()
    count = args.count or (60 if args.quick else 100)
    steps = args.steps or (3 if args.quick else 5)
    dense_steps = args.dense_steps if args.dense_steps is not None else (4 if args.quick else 12)
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print("command:", " ".join([Path(sys.executable).name] + sys.argv))

    data = {"settings": {"count": count, "steps": steps, "dt": 0.01, "rigidity_rtol": 1e-6,
                         "sigma_per_spacing": SIGMA_PER_SPACING, "truncation": 5.0, "dense_steps": dense_steps},
            "suspensions": [], "dense": []}
    with tempfile.TemporaryDirectory() as tmp:
        print(f"\n{'phi':>5} {'grid':>5} {'scheme':>8} {'precond':>7} {'evals':>6} {'calls/ev':>9} {'its/ev':>7} "
              f"{'its/call':>9} {'s/step':>7}")
        for phi in PHIS:
            for config in CONFIGS:
                row = run(suspension_table(count, phi, steps, config), Path(tmp) / f"{phi}-{'-'.join(config)}")
                row.update(scheme=config[0], preconditioner=config[1], phi=phi)
                data["suspensions"].append(row)
                print(f"{row['volume_fraction']:5.3f} {row['grid']:5d} {config[0]:>8} {config[1]:>7} {row['evaluations']:6d} "
                      f"{row['mobility_calls'] / row['evaluations']:9.2f} {row['rigidity_iterations_per_evaluation']:7.1f} "
                      f"{row['rigidity_iterations_per_call']:9.1f} {row['s_per_step']:7.2f}", flush=True)
        if dense_steps:
            print(f"\nscenes/dense-lubricated.toml (200 spheres, phi = 0.35, 48^3), {dense_steps} steps:")
            for config in (CONFIGS[0], CONFIGS[2]):
                row = dense_case(dense_steps, config, Path(tmp) / f"dense-{'-'.join(config)}")
                row.update(scheme=config[0], preconditioner=config[1])
                data["dense"].append(row)
                print(f"  {LABELS[config]:>24}: {row['rigidity_iterations_per_evaluation']:6.1f} iterations / evaluation, "
                      f"{row['mobility_calls'] / row['evaluations']:.2f} calls / evaluation, "
                      f"{row['s_per_step']:.2f} s / step ({row['solve_s']:.1f} s)", flush=True)
            before, after = data["dense"]
            print(f"  time per step before / after = {before['s_per_step'] / after['s_per_step']:.1f}")
    out_json = args.out / "data" / "rigidity.json"
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps(data, indent=1) + "\n")
    figure(data, args.out / "img" / "rigidity_iterations.png")
    print(f"\nwrote {out_json} and {args.out / 'img' / 'rigidity_iterations.png'}")


if __name__ == "__main__":
    main()
