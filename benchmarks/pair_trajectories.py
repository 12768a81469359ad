"""Relative trajectories of two spheres in simple shear (thesis figs 2-6 and 2-19).

Two equal force-free, torque-free spheres (FCM with stresslets, spectral backend, triply
periodic box) start at relative position r = x2 - x1 = (-x0, y0, 0) in u = gamma y e_x and are
integrated with AB4 (eq 2-15) until r_x reaches +x0.  Three models:

* ``none``: FCM with dipoles only (the thin line of fig 2-6);
* ``barrier``: plus the repulsion barrier of eq 2-30 (F_ref = 0.3 in thesis units, i.e.
  17.6 mu gamma a^2, R_ref = 2.2a);
* ``lubrication``: plus the lubrication forces of section 3-5 (range 2.2a).

Stokes flow is reversible and the pair is symmetric under x -> -x with time reversal, so a
purely hydrodynamic trajectory (with or without lubrication, which is linear in the velocities)
returns to its initial cross-stream offset: y(+x0) = y(-x0).  The barrier is a position-dependent
force that does not reverse with the flow, and leaves a net offset (fore-aft asymmetry).

Default setting: box 16a on 48^3 (sigma/dx = 1.69), start (-5a, 1a, 0), dt gamma = 0.05.
Run (a few minutes on 2 cores)::

    .venv/bin/python benchmarks/pair_trajectories.py            # table + out/pair_trajectories.png
    .venv/bin/python benchmarks/pair_trajectories.py --quick    # the test's small setting
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fcmfem.dynamics import FCMModel, integrate
from fcmfem.interactions import thesis_repulsion_force
from fcmfem.particles import PeriodicBox
from fcmfem.spectral import SpectralBackend

log = logging.getLogger(__name__)

MODELS = ("none", "barrier", "lubrication")


@dataclass
class PairTrajectory:
    """One relative trajectory.

    Attributes:
        model: "none", "barrier" or "lubrication".
        relative: (T,3) r = x2 - x1 (minimum image) at every step, in units of a.
        min_gap: min over the run of |r|/a - 2.
        net_offset: y/a where r_x crosses +x0 (linear interpolation) minus the initial y/a.
        steps: time steps taken; seconds: wall time.
    """

    model: str
    relative: np.ndarray
    min_gap: float
    net_offset: float
    steps: int
    seconds: float


def pair_model(model: str, size: float, grid: int, radius: float = 1.0, viscosity: float = 1.0,
               shear_rate: float = 1.0, truncation: float = 5.0, lubrication_range: float = 2.2,
               barrier_range: float = 2.2) -> FCMModel:
    """FCMModel of two spheres in a cubic periodic box of side ``size`` on ``grid``^3 points."""
    box = PeriodicBox([size] * 3, shear_rate)
    backend = SpectralBackend([size] * 3, viscosity, (grid,) * 3, truncation=truncation)
    repulsion = lubrication = None
    if model == "barrier":
        repulsion = {"force": thesis_repulsion_force(1.0, viscosity, shear_rate, radius), "range": barrier_range}
    elif model == "lubrication":
        lubrication = {"range": lubrication_range}
    elif model != "none":
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    return FCMModel(backend, box, np.full(2, radius), viscosity, dipole="stresslet",
                    repulsion=repulsion, lubrication=lubrication, rigidity_rtol=1e-8)


def start_positions(size: float, start: tuple[float, float], radius: float = 1.0) -> np.ndarray:
    """Pair centred in the box (on the mid-plane, where the background flow vanishes): (2,3)."""
    c = np.full(3, 0.5 * size)
    r = np.array([start[0], start[1], 0.0]) * radius
    return np.array([c - 0.5 * r, c + 0.5 * r])


def relative_trajectory(model: str, size: float = 16.0, grid: int = 40, start=(-4.0, 0.5), dt: float = 0.05,
                        max_steps: int = 4000, radius: float = 1.0, **kw) -> PairTrajectory:
    """Integrate the pair until r_x >= -start[0] (time in 1/gamma, lengths in a, gamma = mu = 1)."""
    m = pair_model(model, size, grid, radius=radius, **kw)
    x = start_positions(size, start, radius)
    t0 = time.perf_counter()
    rel = [m.domain.displacement(x[1], x[0]) / radius]
    state = None
    x_end = -start[0]
    steps = 0
    while rel[-1][0] < x_end and steps < max_steps:
        state = integrate(m, x, dt, 1, order=4, state=state)
        steps += 1
        rel.append(m.domain.displacement(state.positions[1], state.positions[0]) / radius)
    rel = np.array(rel)
    gap = float(np.min(np.linalg.norm(rel, axis=1)) - 2.0)
    if rel[-1][0] < x_end:
        raise RuntimeError(f"{model}: r_x reached only {rel[-1][0]:.3f} < {x_end} in {steps} steps")
    # y where r_x crosses x_end, from the last two steps
    (xa, ya), (xb, yb) = rel[-2, :2], rel[-1, :2]
    y_end = ya + (yb - ya) * (x_end - xa) / (xb - xa)
    return PairTrajectory(model, rel, gap, float(y_end - rel[0, 1]), steps, time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="the test's setting (L = 12.8a, 32^3, dt = 0.1)")
    parser.add_argument("--out", default="out", help="folder of the PNG")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.quick:
        setting = dict(size=12.8, grid=32, start=(-4.0, 1.0), dt=0.1)
    else:
        setting = dict(size=16.0, grid=48, start=(-5.0, 1.0), dt=0.05, max_steps=20000)
    runs = [relative_trajectory(name, **setting) for name in MODELS]
    print(f"setting: {setting}")
    print(f"{'model':<12} {'min gap/a':>10} {'net offset/a':>13} {'steps':>6} {'seconds':>8}")
    for t in runs:
        print(f"{t.model:<12} {t.min_gap:>10.4f} {t.net_offset:>13.5f} {t.steps:>6d} {t.seconds:>8.1f}")
    save_plot(runs, Path(args.out) / "pair_trajectories.png")


def save_plot(runs: list[PairTrajectory], path: Path) -> None:
    """Relative trajectories in the shear plane around the reference sphere (fig 2-6 style)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4))
    phi = np.linspace(0, 2 * np.pi, 200)
    ax.fill(np.cos(phi), np.sin(phi), color="k")
    ax.plot(2 * np.cos(phi), 2 * np.sin(phi), "k:", lw=0.8, label="contact r = 2a")
    ax.plot(2.2 * np.cos(phi), 2.2 * np.sin(phi), "k--", lw=0.5, label="r = 2.2a")
    for t in runs:
        ax.plot(t.relative[:, 0], t.relative[:, 1], label=f"{t.model} (net {t.net_offset:+.3f}a)")
    ax.set_aspect("equal")
    ax.set_xlabel("x / a")
    ax.set_ylabel("y / a")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    log.info("wrote %s", path)


if __name__ == "__main__":
    main()
