"""The dynamic study with error bars: independent seeds, a larger box, a smaller step, a stiffer barrier.

Issue 14 asks whether the transverse self-diffusivities of the dynamic FCM study (phi = 10%,
docs/suspensions.md) really lie 25-55% below the thesis's T22 T_L, or whether one seed, the
box and the soft barrier put them there.  This script runs (or reads) groups of
``fcmfem run scenes/dynamic-study.toml`` runs that differ in one setting each, reduces every run
with ``dynamic_report.report`` and gives each quantity as the mean over a group's seeds with its
standard error (the seeds are independent, so the scatter between them is the statistical error
of one run's estimate, whatever correlations a run has within itself).

Groups (each a list of ``--set`` overrides of the scene; ``--quick`` makes them short):

* ``seeds-200``: 200 spheres, box 20.3a, 48^3, dt = 0.02/gamma, 80 strain units, 6 seeds;
* ``box-1000``: 1000 spheres, box 34.74a, 80^3 (the same a/dx), dt = 0.02, 100 strain units, one seed;
* ``dt-0.01``: as seeds-200 at dt = 0.01 (below the AB4 limit of the barrier, ~0.017), 60 units, 2 seeds;
* ``stiff-2x``: the barrier's force doubled, dt = 0.008 (its AB4 limit halves), 60 units, 2 seeds;
* ``box-1000-dt-0.01``: the 1000-sphere box at dt = 0.01, 80 strain units, one seed.

    .venv/bin/python benchmarks/dynamic_seeds.py [--run] [--root out/dyn-seeds] [--quick]

``--run`` runs the missing members (resuming killed ones) on one core each in turn, about 2.5
hours here in all; without it the script reads what is there.  Writes docs/data/dynamic_seeds.json
and docs/img/dynamic_seeds.png (under --root with --quick).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from dynamic_report import THESIS, report  # noqa: E402

SCENE = ROOT / "scenes" / "dynamic-study.toml"

#: name -> (seeds, overrides); the seeds go to particles.random.seed.
GROUPS = {
    "seeds-200": ([11, 12, 13, 14, 15, 16], ["time.steps=4000", "output.every=8"]),
    "box-1000": ([5], ["particles.random.count=1000", "domain.size=[34.74,34.74,34.74]", "solver.grid=[80,80,80]",
                       "time.steps=5000", "output.every=8"]),
    "dt-0.01": ([21, 22], ["time.dt=0.01", "time.steps=6000", "output.every=16"]),
    "box-1000-dt-0.01": ([5], ["particles.random.count=1000", "domain.size=[34.74,34.74,34.74]",
                               "solver.grid=[80,80,80]", "time.dt=0.01", "time.steps=8000", "output.every=16"]),
    "stiff-2x": ([21, 22], ["model.repulsion={range=2.2, force=35.2}", "time.dt=0.008", "time.steps=7500",
                            "output.every=20"]),
}
#: Where each group's runs live under --root (the names the first runs were made with).
FOLDERS = {"seeds-200": "seed-{seed}", "box-1000": "big-1000", "dt-0.01": "dt01-{seed}", "stiff-2x": "stiff-{seed}",
           "box-1000-dt-0.01": "big-1000-dt01"}
#: Quantities tabulated, as (key, how to read it from dynamic_report.report).
QUANTITIES = {
    "sqrt_T22": lambda r: r["sqrt_T22"],
    "T11": lambda r: r["T_diag"][0],
    "T22": lambda r: r["T_diag"][1],
    "T33": lambda r: r["T_diag"][2],
    "M2": lambda r: r["M2_at_gamma_t_1"],
    "T_c1_R22": lambda r: r["T_c1"]["R22"],
    "T_L2_to_8.8": lambda r: r["T_L2_to_T_c2"],
    "D22_R_to_8.8": lambda r: r["D22_autocorrelation_to_T_c2"],
    "D22_R_all_lags": lambda r: r["D22_autocorrelation"],
    "D22_msd_late": lambda r: r["msd_y"]["D_late"],
    "D33_R_to_8.8": lambda r: r["D33_autocorrelation_to_T_c2"],
    "D33_R_all_lags": lambda r: r["D33_autocorrelation"],
    "D33_msd_late": lambda r: r["msd_z"]["D_late"],
    "mu_eff": lambda r: r["effective_viscosity"],
}
#: The thesis's D22 = T22 T_L at phi = 10% (tables 2-2, 2-3).
THESIS_D22 = THESIS["sqrt_T22"] ** 2 * THESIS["T_L"]


def run_member(folder: Path, seed: int, overrides: list[str], quick: bool) -> None:
    """``fcmfem run`` of one member (resumed when a checkpoint is there), on one core."""
    if (folder / "DONE").is_file():
        return
    sets = [f"particles.random.seed={seed}"] + overrides
    if quick:
        sets += ["time.steps=200"]
    cmd = [str(ROOT / ".venv" / "bin" / "fcmfem"), "run", str(SCENE), "--out", str(folder), "-q"]
    if (folder / "checkpoint.npz").is_file():
        cmd.append("--resume")
    for s in sets:
        cmd += ["--set", s]
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    print(" ".join(cmd[1:]), flush=True)
    subprocess.run(cmd, check=True, env=env)
    (folder / "DONE").touch()


def group_summary(reports: list[dict]) -> dict:
    """Mean, standard error (None for one member) and members of every quantity over a group."""
    out = {}
    for key, read in QUANTITIES.items():
        vals = np.array([read(r) for r in reports], dtype=float)
        n = vals.size
        out[key] = {"mean": float(vals.mean()), "stderr": float(vals.std(ddof=1) / np.sqrt(n)) if n > 1 else None,
                    "members": vals.tolist()}
    return out


#: Rows of the docs table: (quantity key, label, thesis value or None).
TABLE_ROWS = [("sqrt_T22", "sqrt(T22)", THESIS["sqrt_T22"]), ("T22", "T22", None), ("T33", "T33", None),
              ("M2", "M2 at gamma t = 1", THESIS["M2"]), ("T_c1_R22", "T_c1 of R22", THESIS["T_c1"]),
              ("T_L2_to_8.8", "T_L2 (R22 to 8.8)", THESIS["T_L"]), ("D22_R_to_8.8", "D22 = T22 T_L2 (to 8.8)", None),
              ("D22_R_all_lags", "D22 (R22, all lags)", None), ("D22_msd_late", "D22 (MSD late slope)", None),
              ("D33_R_to_8.8", "D33 = T33 T_L3 (to 8.8)", None), ("D33_msd_late", "D33 (MSD late slope)", None),
              ("mu_eff", "mu_eff / mu", None)]
MARKERS = ("<!-- dynamic-seeds-table -->", "<!-- /dynamic-seeds-table -->")


def markdown_table(groups: dict) -> str:
    """The docs table: one column per group (mean +- standard error over its seeds), the thesis's values."""
    head = "| quantity (a, 1/gamma) | " + " | ".join(
        f"{n}: {g['particles']} spheres, {g['members']} run{'s' if g['members'] > 1 else ''}, "
        f"{g['strain_units']:.0f} strains" for n, g in groups.items()) + " | thesis |"
    lines = [head, "|" + "---|" * (len(groups) + 2)]
    for key, label, ref in TABLE_ROWS:
        cells = []
        for g in groups.values():
            q = g["summary"][key]
            cells.append(f"{q['mean']:.4g}" + (f" +- {q['stderr']:.2g}" if q["stderr"] is not None else ""))
        if key == "D22_R_to_8.8":
            ref = THESIS_D22
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {'' if ref is None else f'{ref:.4g}'} |")
    return "\n".join(lines)


def write_table(groups: dict, page: Path) -> None:
    """Replace the table between MARKERS on the docs page."""
    text = page.read_text()
    a, b = text.index(MARKERS[0]), text.index(MARKERS[1])
    page.write_text(text[:a + len(MARKERS[0])] + "\n" + markdown_table(groups) + "\n" + text[b:])


def figure(groups: dict, path: Path) -> None:
    """D22 and D33 by each estimator, per group, with the seeds' standard errors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ["D22_R_to_8.8", "D22_R_all_lags", "D22_msd_late", "D33_R_to_8.8", "D33_R_all_lags", "D33_msd_late"]
    fig, ax = plt.subplots(figsize=(8.0, 3.6))
    width = 0.8 / max(1, len(groups))
    x = np.arange(len(keys))
    for k, (name, g) in enumerate(groups.items()):
        s = g["summary"]
        ax.bar(x + k * width, [s[q]["mean"] for q in keys], width,
               yerr=[s[q]["stderr"] or 0.0 for q in keys], capsize=3, label=f"{name} ({g['members']} runs)")
    ax.axhline(THESIS_D22, color="k", ls=":", lw=1.0, label="thesis T22 T_L (D22)")
    ax.set_ylim(0.0, max(ax.get_ylim()[1], 1.15 * THESIS_D22))
    ax.set_xticks(x + 0.4 - width / 2, [q.replace("_", " ") for q in keys], fontsize=8)
    ax.set_ylabel(r"$D / \gamma a^2$")
    ax.set_title("phi = 10%: self-diffusivities by estimator (bars: standard error over seeds)", fontsize=10)
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", type=Path, default=ROOT / "out" / "dyn-seeds")
    p.add_argument("--run", action="store_true", help="run the missing members first")
    p.add_argument("--quick", action="store_true", help="200 steps a member (a check of the pipeline)")
    args = p.parse_args(argv)
    groups = {}
    for name, (seeds, overrides) in GROUPS.items():
        folders = [args.root / FOLDERS[name].format(seed=s) for s in seeds]
        if args.run:
            for folder, seed in zip(folders, seeds):
                run_member(folder, seed, overrides, args.quick)
        done = [f for f in folders if (f / "DONE").is_file()]
        if not done:
            print(f"{name}: no finished run under {args.root}")
            continue
        reports = [report(f / "results.json") for f in done]
        groups[name] = {"overrides": overrides, "seeds": seeds[:len(done)], "members": len(done),
                        "particles": len(json.loads((done[0] / "results.json").read_text())["radii"]),
                        "strain_units": reports[0]["time"], "summary": group_summary(reports),
                        "overlap_warnings": [w for r in reports for w in r["warnings"] if "overlapping" in w]}
    print(f"{'quantity':16s}" + "".join(f"{n:>22s}" for n in groups) + f"{'thesis':>10s}")
    thesis = {"sqrt_T22": THESIS["sqrt_T22"], "M2": THESIS["M2"], "T_c1_R22": THESIS["T_c1"], "T_L2_to_8.8": THESIS["T_L"],
              "D22_R_to_8.8": THESIS_D22}
    for q in QUANTITIES:
        cells = []
        for g in groups.values():
            s = g["summary"][q]
            cells.append(f"{s['mean']:.4g}" + (f" +- {s['stderr']:.2g}" if s["stderr"] is not None else ""))
        print(f"{q:16s}" + "".join(f"{c:>22s}" for c in cells) + f"{thesis.get(q, ''):>10}")
    data = {"command": "benchmarks/dynamic_seeds.py" + (" --quick" if args.quick else ""),
            "machine": f"{platform.node()} ({platform.machine()})", "date": time.strftime("%Y-%m-%d"),
            "thesis": {**THESIS, "D22": THESIS_D22}, "groups": groups}
    out_dir = args.root if args.quick else ROOT / "docs"
    data_path = out_dir / "dynamic_seeds.json" if args.quick else out_dir / "data" / "dynamic_seeds.json"
    image_path = out_dir / "dynamic_seeds.png" if args.quick else out_dir / "img" / "dynamic_seeds.png"
    data_path.write_text(json.dumps(data, indent=1))
    if groups:
        figure(groups, image_path)
        if not args.quick:
            write_table(groups, ROOT / "docs" / "suspensions.md")
    print(f"wrote {data_path} and {image_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
