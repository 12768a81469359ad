"""A sheared suspension between walls: layering, fluctuations across the gap, and the walls as a rheometer.

Scene: N rigid spheres (a = 1) at volume fraction phi in a Couette cell Lx x Ly x Lz = 16 x 8 x 16
(walls at y = 0 and y = 8, moving at -/+ gamma Ly / 2, periodic in x and z), FCM with stresslets
and the thesis barrier (R_ref = 2.2a), P2-P1 on 24 x 12 x 24 cells (sigma/h = 0.85), dt = 0.05
(gamma = 1).  The run is the project's own CLI (``fcmfem run``, resumable), on two processes
when mpirun is there; its trajectory gives

* the concentration profile phi(y) across the gap (layering at the walls),
* the velocity fluctuations T_xx, T_yy, T_zz about the local Couette velocity against y,
* the effective viscosity twice: from the wall shear stress (the traction of the FE solution on
  the walls) and from the particle stress (stresslets and barrier dipoles, eq 2-56), against
  Einstein, Batchelor-Green and a periodic (Lees-Edwards, spectral) run at the same phi.

Writes docs/couette.md (this study's page, numbers from this run only), docs/data/couette_study.json
and docs/img/couette_*.png.  Run (about half an hour on 2 cores at the default size):

    .venv/bin/python benchmarks/couette_study.py [--strain 20] [--phi 0.15] [--out out/couette-study]
    .venv/bin/python benchmarks/couette_study.py --quick      # minutes: 2 strain units, coarse mesh
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fcmfem import theory  # noqa: E402
from fcmfem.output import jsonable  # noqa: E402
from fcmfem.trajectory import read_trajectory  # noqa: E402

SIZE = [16.0, 8.0, 16.0]


def scene_text(name: str, kind: str, phi: float, strain: float, cells: list[int], every: int, seed: int) -> str:
    dt, gamma = 0.05, 1.0
    solver = (f'backend = "fem"\ncells = {cells}\nrtol = 1e-7\nrigidity_rtol = 1e-5' if kind == "couette"
              else 'backend = "spectral"\ngrid = [48, 24, 48]\nrigidity_rtol = 1e-5')
    return f"""name = "{name}"
[fluid]
viscosity = 1.0
[domain]
kind = "{kind}"
size = {SIZE}
shear_rate = {gamma}
[particles]
radius = 1.0
random = {{ volume_fraction = {phi}, seed = {seed}, min_gap = 0.1 }}
[model]
kind = "fcm"
dipole = "stresslet"
repulsion = {{ range = 2.2 }}
[solver]
{solver}
[time]
steps = {int(round(strain / (gamma * dt)))}
dt = {dt}
[output]
every = {every}
"""


def run(scene: Path, out: Path, processes: int) -> float:
    """``fcmfem run`` of a scene (resumed where a checkpoint exists); returns wall seconds."""
    cmd = [str(ROOT / ".venv" / "bin" / "fcmfem"), "-q", "run", str(scene), "--out", str(out)]
    if (out / "checkpoint.npz").is_file():
        cmd.append("--resume")
    if processes > 1:
        cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(processes)] + cmd
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    return time.perf_counter() - t0


def profiles(traj: dict, ly: float, gamma: float, skip: float, bins: int) -> dict:
    """phi(y) and the fluctuation variances against y, over frames after ``skip`` strain units."""
    keep = traj["t"] * gamma >= skip
    pos, vel, a = traj["positions"][keep], traj["velocity"][keep], traj["radius"]
    edges = np.linspace(0.0, ly, bins + 1)
    centres = 0.5 * (edges[1:] + edges[:-1])
    y = pos[:, :, 1].reshape(-1)
    # volume fraction from the spheres' cross-sections cut by each slab (not centre counts)
    lx, lz = SIZE[0], SIZE[2]
    fine = np.linspace(0.0, ly, 40 * bins + 1)
    fine_c = 0.5 * (fine[1:] + fine[:-1])
    area = np.zeros(fine_c.size)
    radius = np.tile(a, keep.sum())
    for yc, r in zip(y, radius):
        h = np.clip(r * r - (fine_c - yc) ** 2, 0.0, None)
        area += math.pi * h
    phi_y = area.reshape(bins, 40).mean(axis=1) / (lx * lz * keep.sum())
    v = vel.reshape(-1, 3).copy()
    v[:, 0] -= gamma * (y - 0.5 * ly)
    which = np.clip(np.digitize(y, edges) - 1, 0, bins - 1)
    var = np.full((bins, 3), np.nan)
    count = np.bincount(which, minlength=bins)
    for b in range(bins):
        if count[b] > 10:
            var[b] = v[which == b].var(axis=0)
    return {"y": centres.tolist(), "phi": phi_y.tolist(), "T": var.tolist(), "centres_per_bin": count.tolist(),
            "frames": int(keep.sum())}


def envelope_moments(result_path: Path, cells: list[int]) -> dict:
    """How much of the last configuration's stresslet stress the walls can see.

    A wall cuts the part of a dipole envelope beyond it, so the discrete first moment
    m_n = -int (y - y_n) d_y Delta'_n dx falls below 1 near walls; the walls then feel
    sum S_xy m_n instead of sum S_xy.  Returns min and mean m and that stresslet-weighted ratio.
    """
    from fcmfem.fem import FEMBackend

    r = json.loads(result_path.read_text())
    pos, s, radii = np.array(r["positions"]), np.array(r["stresslet"]), np.array(r["radii"])
    be = FEMBackend("couette", SIZE, 1.0, cells=tuple(cells))
    _, pairs = be.pairs(pos, radii)
    be.close()
    m = np.bincount(pairs.particle, weights=-pairs.weight * pairs.d[:, 1] * pairs.kernels[1][:, 1], minlength=len(pos))
    return {"min": float(m.min()), "mean": float(m.mean()), "weighted": float((s[:, 0, 1] * m).sum() / s[:, 0, 1].sum())}


def figures(prof: dict, phi: float, img: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    y = np.asarray(prof["y"])
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].plot(y, prof["phi"], "o-")
    ax[0].axhline(phi, color="k", lw=0.8, ls="--", label="mean")
    ax[0].set_xlabel("y / a")
    ax[0].set_ylabel("volume fraction")
    ax[0].set_title("concentration across the gap")
    ax[0].legend()
    t = np.asarray(prof["T"])
    for k, name in enumerate(("T_xx", "T_yy", "T_zz")):
        ax[1].plot(y, t[:, k], "o-", label=name)
    ax[1].set_xlabel("y / a")
    ax[1].set_ylabel("(gamma a)^2")
    ax[1].set_title("velocity fluctuations across the gap")
    ax[1].legend()
    fig.tight_layout()
    img.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(img, dpi=110)
    plt.close(fig)


def write_page(path: Path, data: dict, command: str) -> None:
    c, p = data["couette"], data["periodic"]
    prof, mom = data["profile"], data["envelope_moments"]
    phi_y = np.asarray(prof["phi"])
    y = np.asarray(prof["y"])
    quarter = max(1, len(y) // 4)
    k_lo, k_hi = int(np.argmax(phi_y[:quarter])), len(y) - quarter + int(np.argmax(phi_y[-quarter:]))
    t = np.asarray(prof["T"], dtype=float)
    mid = slice(len(y) // 2 - 2, len(y) // 2 + 2)
    filled = np.flatnonzero(np.isfinite(t[:, 0]))
    edge_lo, edge_hi = int(filled[0]), int(filled[-1])
    wall_ratio = 0.5 * (t[edge_lo] + t[edge_hi]) / np.nanmean(t[mid], axis=0)
    def cell(x):
        return "-" if x is None or not np.isfinite(x) else f"{x:.4f}"

    rows = "\n".join(f"| {y:.2f} | {f:.3f} | {cell(t[0])} | {cell(t[1])} | {cell(t[2])} |"
                     for y, f, t in zip(prof["y"], prof["phi"], prof["T"]))
    text = f"""# A suspension sheared between walls

Generated by `{command}` ({data['date']}, this machine: 2 cores); every number below is that
run's, and the run's command regenerates this page, its data (`docs/data/couette_study.json`)
and its figure.

## Scene
{c['N']} rigid spheres (a = 1), volume fraction phi = {data['phi_actual']:.3f}, in a Couette cell
16 x 8 x 16 (walls at y = 0 and y = 8 = Ly moving at -/+ gamma Ly/2, periodic in x and z): FCM
with stresslets and the thesis barrier (R_ref = 2.2a), P2-P1 on {c['cells']} cells
({c['dofs']} dofs), dt = 0.05/gamma for {data['strain']:.0f} strain units, sampled every
{data['every']} steps, statistics after {data['skip']:.1f} strain units.
Cost: {c['wall_s'] / 60:.1f} minutes on {c['processes']} process(es), {c['step_s']:.2f} s per step
(the FE time step of benchmarks/bench_fem_dynamics.py, plus one solve per sample for the wall
stress), {c['solves']} Stokes solves.
The periodic comparison is the same box with Lees-Edwards images (spectral FCM, 48 x 24 x 48),
{p['wall_s'] / 60:.1f} minutes.

## Effective viscosity
| | mu_eff / mu |
|---|---|
| walls (mean shear stress of both walls over mu gamma) | {c['wall_viscosity']:.4f} |
| particle stress between walls (stresslets and barrier dipoles, eq 2-56) | {c['effective_viscosity']:.4f} |
| particle stress, periodic box at the same phi | {p['effective_viscosity']:.4f} |
| Einstein 1 + 2.5 phi | {theory.einstein_viscosity(data['phi_actual']):.4f} |
| Batchelor-Green 1 + 2.5 phi + 6.2 phi^2 | {theory.batchelor_green_viscosity(data['phi_actual']):.4f} |

The two wall-bounded values measure one stress two ways.  For force-free particles whose
envelopes lie inside the fluid, the mean wall traction equals mu gamma plus the particle stress
per unit volume (tests/test_fem_fcm.py checks it to the quadrature's accuracy).  Here they
differ by {100 * (c['effective_viscosity'] - c['wall_viscosity']) / (c['effective_viscosity'] - 1):.1f}% of the
particle contribution: in a gap of 8a most spheres are within the envelope cutoff (6 sigma =
3.4a) of a wall, which cuts off part of their dipole envelope, so the fluid, and with it the
walls, feels less than the whole stresslet.  Measured at the last configuration: the discrete
first moments m = -int (y - y_n) d_y Delta' of the dipole envelopes are {mom['mean']:.3f} on average
(1 uncut, {mom['min']:.3f} for the sphere nearest a wall), and weighted by the stresslets
{mom['weighted']:.3f}, i.e. the cut explains a {100 * (1 - mom['weighted']):.1f}% deficit of the particle
stress seen by the walls; the rest of the difference is not accounted for here.  The wall value
is the stress the apparatus would measure.  Bottom and top walls separately: {c['wall_bottom']:.4f} and {c['wall_top']:.4f} (times mu gamma);
they differ where the zero-net-flux condition's mean pressure gradient acts.

## Across the gap
![profiles](img/couette_profiles.png)

| y / a | phi(y) | T_xx | T_yy | T_zz |
|---|---|---|---|---|
{rows}

phi(y) counts each sphere's cross-section in the slab, so it vanishes at the walls.  A layer
forms next to each wall: phi peaks at y = {y[k_lo]:.2f}a ({phi_y[k_lo]:.3f}) and y = {y[k_hi]:.2f}a
({phi_y[k_hi]:.3f}) against the mean {data['phi_actual']:.3f}.  T is the variance of
V - gamma (y - Ly/2) e_x in units of (gamma a)^2 (bins with fewer than 10 centres left out).
Mid-gap (the four central bins) T_xx, T_yy, T_zz = {np.nanmean(t[mid, 0]):.4f}, {np.nanmean(t[mid, 1]):.4f},
{np.nanmean(t[mid, 2]):.4f}; the periodic box at the same phi gives {p['T'][0]:.4f}, {p['T'][1]:.4f}, {p['T'][2]:.4f}
(ratios {np.nanmean(t[mid, 0]) / p['T'][0]:.2f}, {np.nanmean(t[mid, 1]) / p['T'][1]:.2f}, {np.nanmean(t[mid, 2]) / p['T'][2]:.2f}).
Next to the walls (the outermost bins with centres, y = {y[edge_lo]:.2f}a and {y[edge_hi]:.2f}a) they are
{wall_ratio[0]:.2f}, {wall_ratio[1]:.2f}, {wall_ratio[2]:.2f} times their mid-gap values (mean of both sides).

## What is left out
One seed and {data['strain']:.0f} strain units: the profile's error bars (seeds, longer runs) and a
mesh-refinement check of the wall stress are the next steps.
"""
    path.write_text(text)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--phi", type=float, default=0.15)
    parser.add_argument("--strain", type=float, default=20.0)
    parser.add_argument("--skip", type=float, default=None, help="strain units before statistics (default 1/4)")
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--cells", type=int, nargs=3, default=[24, 12, 24])
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--out", default="out/couette-study")
    parser.add_argument("--docs", default=str(ROOT / "docs"))
    parser.add_argument("--quick", action="store_true", help="2 strain units on 12 x 6 x 12 cells")
    args = parser.parse_args()
    if args.quick:
        args.strain, args.cells, args.every = 2.0, [12, 6, 12], 2
    skip = args.strain / 4 if args.skip is None else args.skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    processes = 2 if shutil.which("mpirun") else 1
    results = {}
    for kind in ("couette", "periodic"):
        scene = out / f"{kind}.toml"
        scene.write_text(scene_text(f"{kind}-study", kind, args.phi, args.strain, args.cells, args.every, args.seed))
        wall_s = run(scene, out / kind, processes if kind == "couette" else 1)
        res = json.loads((out / kind / "results.json").read_text())
        st = res["statistics"]
        # setup + solve seconds: solve_s accumulates over resumed sessions, wall_s is the last one's
        results[kind] = {"N": len(res["positions"]), "wall_s": res["timing"]["setup_s"] + res["timing"]["solve_s"],
                         "run_s": wall_s,
                         "step_s": res["timing"]["solve_s"] / max(res["timing"]["steps"], 1),
                         "effective_viscosity": st.get("effective_viscosity"), "T": np.diag(st["T"]).tolist(),
                         "processes": res["solver"].get("processes", 1), "solves": res["solver"].get("solves"),
                         "dofs": res["solver"].get("dofs"), "cells": args.cells}
        if kind == "couette":
            walls = st["wall_shear_stress"]
            results[kind].update({"wall_viscosity": st["wall_viscosity"], "wall_bottom": walls["bottom"],
                                  "wall_top": walls["top"]})
    n = results["couette"]["N"]
    phi_actual = n * 4.0 / 3.0 * math.pi / float(np.prod(SIZE))
    prof = profiles(read_trajectory(out / "couette" / "trajectory.xyz"), SIZE[1], 1.0, skip, bins=16)
    data = {"phi": args.phi, "phi_actual": phi_actual, "strain": args.strain, "skip": skip, "every": args.every,
            "date": time.strftime("%Y-%m-%d"), **results, "profile": prof,
            "envelope_moments": envelope_moments(out / "couette" / "results.json", args.cells)}
    docs = Path(args.docs)
    (docs / "data").mkdir(parents=True, exist_ok=True)
    (docs / "data" / "couette_study.json").write_text(json.dumps(jsonable(data), indent=1))
    figures(prof, phi_actual, docs / "img" / "couette_profiles.png")
    command = "benchmarks/couette_study.py" + (" --quick" if args.quick else f" --strain {args.strain:g} --phi {args.phi:g}")
    write_page(docs / "couette.md", data, command)
    print(json.dumps({k: results[k] for k in results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
