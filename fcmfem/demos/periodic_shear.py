# # A sheared suspension in a periodic box
#
# Non-Brownian spheres of radius $a$ at volume fraction $\phi$ in simple shear
# $u_\infty = \dot\gamma\,(y - L/2)\,\mathbf{e}_x$, modelled by the Force Coupling Method
# (Abbas 2008, chapter 2): each sphere is a force-free, torque-free Gaussian dipole whose
# stresslet makes the filtered strain rate vanish inside it (eq 2-11),
#
# $$ 0 = -\nabla p + \mu \nabla^2 \mathbf{u} + \sum_n S^{(n)}_{ij}\,\partial_j \Delta'(\mathbf{x}-\mathbf{Y}^{(n)}), \qquad
#    \frac{d\mathbf{Y}^{(n)}}{dt} = \int \mathbf{u}\,\Delta(\mathbf{x}-\mathbf{Y}^{(n)})\,d^3x, $$
#
# with the repulsion barrier of eq 2-30 keeping pairs apart, Lees-Edwards images for the
# periodic shear, and fourth-order Adams-Bashforth steps. Time is in units of $1/\dot\gamma$.
#
# The same scene runs on either backend: spectral (FFT, the default here) or finite elements,
#
#     fcmfem demo periodic-shear                                 # spectral, ~2 minutes
#     fcmfem demo periodic-shear --set solver.backend=fem        # Taylor-Hood P2-P1
#     fcmfem demo periodic-shear --smoke                         # the seconds-long test version
#
# It writes `results.json`, `trajectory.xyz` (OVITO reads it), and the pictures a researcher
# looks at first: particle paths, the velocity-fluctuation covariance against time, the
# mean-square displacement, and the disturbance flow on a mid-plane.

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

import numpy as np

from fcmfem import viz
from fcmfem.trajectory import read_trajectory
from fcmfem.output import write_json_atomic
from fcmfem.run import run_demo

NAME = "periodic-shear"
log = logging.getLogger(NAME)

# ## Parameters
#
# The thesis resolved each sphere with $\sigma = 1.5\,\Delta x$ on $128^3$ grids; here the grid
# is chosen from the box so that $\Delta x \le \sigma / 1.5$ as well.


def scene_table(smoke: bool) -> dict:
    a, phi, gamma, mu = 1.0, 0.10, 1.0, 1.0
    count = 8 if smoke else 40
    side = (count * 4.0 / 3.0 * math.pi * a**3 / phi) ** (1.0 / 3.0)
    sigma = a / math.sqrt(math.pi)
    grid = int(2 * math.ceil(side / (sigma / 1.5) / 2))
    return {
        "name": NAME,
        "fluid": {"viscosity": mu},
        "domain": {"kind": "periodic", "size": [side] * 3, "shear_rate": gamma},
        "particles": {"radius": a, "random": {"count": count, "seed": 7, "min_gap": 0.1 * a}},
        "model": {"kind": "fcm", "dipole": "stresslet", "repulsion": {"range": 2.2}},
        "solver": {"backend": "spectral", "grid": [grid] * 3, "cells": [6, 6, 6] if smoke else [12, 12, 12],
                   "truncation": 5.0, "rigidity_rtol": 1e-5},
        "time": {"steps": 12 if smoke else 800, "dt": 0.02},
        "output": {"every": 2 if smoke else 10},
    }


# ## Run
#
# `run_demo` hands the table to `run_table`, which validates the scene, places the spheres,
# integrates and writes `results.json` (kept current during the run; `fcmfem run ... --resume`
# continues a killed run), then draws the figures and checks the physics below.


def run(out: Path, smoke: bool = False, overrides: list[str] = ()) -> dict:
    return run_demo(scene_table(smoke), out, overrides, figures, check_physics)


def figures(scene, results: dict, out: Path) -> None:
    traj = read_trajectory(out / "trajectory.xyz")
    # paths in the (y, z) plane, unwrapped across the periodic faces for readability
    viz.plot_paths(traj["positions"], scene.size, out / "paths_yz.png", axes=(1, 2))

    stats = results["statistics"]
    ts = stats.get("time_series", {})
    if ts.get("t"):
        viz.plot_time_series(np.asarray(ts["t"]), {"granular temperature": np.asarray(ts["granular_temperature"])},
                             out / "temperature.png", ylabel="T / (gamma a)^2")
    msd = stats.get("msd")
    if msd and msd.get("t"):
        viz.plot_time_series(np.asarray(msd["t"][1:]), {k: np.asarray(msd[k][1:]) for k in ("y", "z") if k in msd},
                             out / "msd.png", ylabel="mean-square displacement", logy=True, logx=True)

    # the disturbance flow at the final configuration, solved once more for the picture
    pos, radii = np.asarray(results["positions"]), np.asarray(results["radii"])
    viz.render_scene_flow(scene, pos, radii, out / "flow_midplane.png", resolution=24 if scene.time["steps"] < 50 else 64)


# ## What the physics must show
#
# Particles are carried by the shear: a least-squares fit of $V_x$ against $y$ recovers the
# imposed rate (to within the particle-induced fluctuations, a few percent at $\phi = 0.1$),
# rigid spheres raise the viscosity above the fluid's ($\mu_{eff}/\mu > 1 + 2.5\phi \cdot 0.5$
# allows for the small-sample noise of a smoke run).  Overlaps the barrier lets through at this
# time step are reported in `results.json` under `warnings`.


def check_physics(scene, results: dict) -> None:
    v = np.asarray(results["velocity"])
    y = np.asarray(results["positions"])[:, 1] - scene.size[1] / 2
    slope = float(np.polyfit(y, v[:, 0], 1)[0])
    assert abs(slope / scene.shear_rate - 1.0) < 0.25, f"V_x(y) slope {slope} vs shear {scene.shear_rate}"
    mu_eff = results["statistics"].get("effective_viscosity")
    phi = len(y) * 4 / 3 * math.pi * np.mean(np.asarray(results["radii"]) ** 3) / float(np.prod(scene.size))
    assert mu_eff is not None and mu_eff > 1.0 + 1.25 * phi, f"effective viscosity {mu_eff} at phi {phi:.3f}"
    log.info("V_x slope %.3f, mu_eff/mu %.3f at phi %.3f", slope, mu_eff, phi)


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO)
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--out", default=f"out/demo-{NAME}")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    summary = run(Path(args.out), smoke=args.smoke, overrides=args.overrides)
    write_json_atomic(Path(args.out) / "summary.json", {"statistics": summary["statistics"]})
