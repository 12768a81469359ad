"""Static random suspensions in shear (thesis section 3, fig 2-8a and fig 2-21).

For each volume fraction, independent random configurations of force-free, torque-free rigid
spheres in simple shear are solved once each (spectral FCM with stresslets); the particle
velocity fluctuations give T_ij and the stresslets give the effective viscosity, compared
with Einstein (1 + 2.5 phi) and Batchelor-Green (1 + 2.5 phi + 6.2 phi^2).

    /usr/bin/python3 benchmarks/static_suspensions.py            # ~10 minutes on 2 cores
    /usr/bin/python3 benchmarks/static_suspensions.py --quick    # ~1 minute

Prints a table and writes it to out/static_suspensions.json.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fcmfem import theory  # noqa: E402
from fcmfem.fcm_run import run_fcm_static_samples  # noqa: E402
from fcmfem.output import write_json_atomic  # noqa: E402
from fcmfem.scene import parse_scene  # noqa: E402


def scene_for(phi: float, count: int, samples: int, seed: int = 11, repulsion: bool = False):
    a = 1.0
    side = (count * 4.0 / 3.0 * math.pi * a**3 / phi) ** (1.0 / 3.0)
    sigma = a / math.sqrt(math.pi)
    grid = int(2 * math.ceil(side / (sigma / 1.5) / 2))
    table = {
        "name": f"static-{phi}",
        "domain": {"kind": "periodic", "size": [side] * 3, "shear_rate": 1.0},
        "particles": {"radius": a, "random": {"count": count, "seed": seed, "min_gap": 0.02 * a}},
        "model": {"dipole": "stresslet"},
        "solver": {"backend": "spectral", "grid": [grid] * 3, "truncation": 5.0, "rigidity_rtol": 1e-5},
        "time": {"mode": "static", "samples": samples, "steps": 0},
    }
    if repulsion:
        table["model"]["repulsion"] = {"range": 2.2}
    return parse_scene(table)


def study(phis, count, samples) -> list[dict]:
    rows = []
    for phi in phis:
        scene = scene_for(phi, count, samples)
        state = scene.particle_state()
        t0 = time.perf_counter()
        res = run_fcm_static_samples(scene, state)
        st = res["statistics"]
        t = np.asarray(st["T"])
        rows.append({
            "phi": phi, "N": state.n, "samples": samples, "grid": scene.solver["grid"][0],
            "T11": t[0, 0], "T22": t[1, 1], "T33": t[2, 2],
            "mu_eff": st["effective_viscosity"],
            "einstein": theory.einstein_viscosity(phi),
            "batchelor_green": theory.batchelor_green_viscosity(phi),
            "wall_s": time.perf_counter() - t0,
        })
        logging.info("phi %.3f done", phi)
    return rows


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true")
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO)
    if args.quick:
        rows = study([0.01, 0.05, 0.10], count=16, samples=6)
    else:
        rows = study([0.01, 0.02, 0.05, 0.075, 0.10], count=48, samples=20)
    print(f"{'phi':>6} {'N':>4} {'grid':>5} {'T11':>10} {'T22':>10} {'T33':>10} {'T11/T33':>8} "
          f"{'mu_eff':>8} {'Einstein':>8} {'BG':>8} {'s':>6}")
    for r in rows:
        print(f"{r['phi']:6.3f} {r['N']:4d} {r['grid']:5d} {r['T11']:10.3e} {r['T22']:10.3e} {r['T33']:10.3e} "
              f"{r['T11'] / r['T33']:8.2f} {r['mu_eff']:8.4f} {r['einstein']:8.4f} {r['batchelor_green']:8.4f} "
              f"{r['wall_s']:6.1f}")
    phis = np.array([r["phi"] for r in rows])
    t22 = np.array([r["T22"] for r in rows])
    slope = np.polyfit(phis, t22, 1)
    print(f"T22 ~ {slope[0]:.4f} phi + {slope[1]:.2e}  (linear fit; thesis fig 2-8a)")
    write_json_atomic(Path("out") / "static_suspensions.json", {"rows": rows, "T22_fit": slope})


if __name__ == "__main__":
    main()
