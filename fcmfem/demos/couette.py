# # Spheres in a wall-bounded Couette cell (finite elements)
#
# The case the spectral method cannot do: no-slip walls at $y = 0$ and $y = L_y$ moving at
# $\mp \dot\gamma L_y / 2$, periodic in $x$ and $z$. The finite-element backend solves the
# disturbance $\mathbf{u}'$ of the FCM forcing with $\mathbf{u}' = 0$ on the walls (Taylor-Hood
# P2-P1, walls as real boundaries, not images) and adds the linear Couette flow, which P2
# represents exactly:
#
# $$ 0 = -\nabla p' + \mu \nabla^2 \mathbf{u}' + \sum_n S^{(n)}_{ij}\,\partial_j\Delta'(\mathbf{x}-\mathbf{Y}^{(n)})
#        + \mathbf{F}^{(n)}_{b}\,\Delta(\mathbf{x}-\mathbf{Y}^{(n)}), \qquad \mathbf{u}'|_{walls} = 0. $$
#
# The repulsion barrier (eq 2-30) acts between pairs and between each sphere and its mirror
# image in a wall, so spheres never touch the walls.
#
#     fcmfem demo couette              # a dozen spheres on a 12^3 mesh, some minutes
#     fcmfem demo couette --smoke      # two spheres, a few steps
#
# It writes `results.json`, `trajectory.xyz`, the paths in the shear plane and the flow on
# the mid-plane $z = L_z/2$.

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from fcmfem import viz
from fcmfem.trajectory import read_trajectory
from fcmfem.run import run_demo

NAME = "couette"
log = logging.getLogger(NAME)

# ## Parameters
#
# A cell of $8a \times 8a \times 8a$; spheres start in the middle third of the gap.


def scene_table(smoke: bool) -> dict:
    a, gamma, mu, side = 1.0, 1.0, 1.0, 8.0
    if smoke:
        particles = {"radius": a, "positions": [[2.5, 3.4, 4.0], [5.5, 4.6, 4.0]]}
    else:
        particles = {"radius": a, "random": {"count": 10, "seed": 3, "min_gap": 0.2 * a}}
    return {
        "name": NAME,
        "fluid": {"viscosity": mu},
        "domain": {"kind": "couette", "size": [side] * 3, "shear_rate": gamma},
        "particles": particles,
        "model": {"kind": "fcm", "dipole": "stresslet", "repulsion": {"range": 2.2}},
        "solver": {"backend": "fem", "cells": [6, 6, 6] if smoke else [12, 12, 12], "linear": "fieldsplit",
                   "rtol": 1e-7, "rigidity_rtol": 1e-5},
        "time": {"steps": 4 if smoke else 300, "dt": 0.05},
        "output": {"every": 1 if smoke else 10},
    }


def run(out: Path, smoke: bool = False, overrides: list[str] = ()) -> dict:
    return run_demo(scene_table(smoke), out, overrides, figures, check_physics)


def figures(scene, results: dict, out: Path) -> None:
    traj = read_trajectory(out / "trajectory.xyz")
    # paths in the shear plane; x is periodic, y lies between the walls
    viz.plot_paths(traj["positions"], scene.size, out / "paths_xy.png", axes=(0, 1), periodic=(True, False))

    pos, radii = np.asarray(results["positions"]), np.asarray(results["radii"])
    viz.render_scene_flow(scene, pos, radii, out / "flow_midplane.png", resolution=24 if scene.time["steps"] < 50 else 48)


# ## What the physics must show
#
# Each sphere is carried at nearly the local wall-driven velocity and spins at nearly
# $-\dot\gamma/2$: the walls and the neighbours perturb the velocity by less than the shear
# velocity scale $\dot\gamma a$ and the spin by less than $\dot\gamma/4$, and no sphere
# ever reaches a wall.


def check_physics(scene, results: dict) -> None:
    pos, v, w = (np.asarray(results[k]) for k in ("positions", "velocity", "angular_velocity"))
    radii = np.asarray(results["radii"])
    gamma = scene.shear_rate
    local = gamma * (pos[:, 1] - scene.size[1] / 2)
    assert np.all(np.abs(v[:, 0] - local) < gamma * radii.max()), (v[:, 0], local)
    assert np.all(np.abs(w[:, 2] + 0.5 * gamma) < 0.25 * gamma), w[:, 2]
    assert np.all(pos[:, 1] > radii) and np.all(pos[:, 1] < scene.size[1] - radii), pos[:, 1]


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO)
    parser = argparse.ArgumentParser(description="FCM spheres in a Couette cell (finite elements)")
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--out", default=f"out/demo-{NAME}")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    run(Path(args.out), smoke=args.smoke, overrides=args.overrides)
