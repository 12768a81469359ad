"""Speed of the inertial DPS (fcmfem.dps): the thesis's reference suspension and scaling with N.

System (thesis section 3.4): 4000 spheres of radius a = L/48 in a periodic box L = 2 pi
(phi = 15.1%), St = gamma tau_p = 5, e = 1, Lees-Edwards shear gamma = 1.  The spheres start at
random with the ignited-state agitation of eq 3-35 and run for a warm-up before timing, so the
timed strain units see the steady collision rate.

Reference: LAMMPS soft granular spheres took 5.1 s of wall time per strain unit on one core for
this system (the issue's measurement); benchmarks/dps_lammps.py runs LAMMPS and the DPS side by
side in one session and is the comparison to quote.

Run:  /usr/bin/python3 benchmarks/bench_dps.py [--quick]
Prints one table per part; all ratios come from this run.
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

from fcmfem import dps, theory  # noqa: E402
from fcmfem.particles import Particles, PeriodicBox  # noqa: E402
from fcmfem.placement import random_positions  # noqa: E402

LAMMPS_S_PER_STRAIN = 5.1


def suspension(n: int, phi: float, St: float, seed: int = 1):
    """Box, particles (ignited agitation about the shear flow) and config for n spheres at phi."""
    a = 2 * math.pi / 48
    L = (n * 4 / 3 * math.pi * a**3 / phi) ** (1 / 3)
    box = PeriodicBox(size=[L, L, L], shear_rate=1.0)
    radii = np.full(n, a)
    pos = random_positions(box, radii, seed=seed)
    T = theory.ignited_temperature(St, phi) * a**2
    vel = dps.initial_velocities(box, pos, T, seed=seed + 1)
    return box, Particles(pos, radii, velocities=vel), dps.DPSConfig(relaxation_time=St)


def time_strain(box, parts, cfg, warm: float, strain: float) -> dict:
    """Warm up for ``warm`` strain units, then time ``strain`` more; returns the measurements."""
    res = dps.simulate(box, parts, cfg, steps=1, sample_every=1)  # includes numba (cached) load
    dt = res.state.dt
    warm_steps = max(1, int(round(warm / dt)))
    res = dps.simulate(box, parts, cfg, steps=warm_steps, sample_every=50, state=res.state)
    c0 = res.state.n_collisions
    steps = int(round(strain / dt))
    t0, c0_cpu = time.perf_counter(), time.process_time()
    res = dps.simulate(box, parts, cfg, steps=warm_steps + steps, sample_every=50, state=res.state)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0_cpu
    n = parts.n
    return {"n": n, "wall_per_strain": wall / (steps * dt), "cpu_per_strain": cpu / (steps * dt),
            "psps": n * steps / wall,
            "collisions_per_strain": (res.state.n_collisions - c0) / (steps * dt),
            "steps_per_strain": 1 / dt, "rebuilds": res.timing["rebuilds"], "redone": res.timing["redone_steps"],
            "relisted": res.timing["relisted"] / steps,
            "T": float(np.mean(res.state.series_T[-5:]) / parts.radii[0] ** 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs, fewer sizes")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    warm, strain = (0.5, 0.5) if args.quick else (2.0, 2.0)
    St, phi = 5.0, 4000 * 4 / 3 * math.pi / 48**3

    print(f"# DPS reference system: N = 4000, phi = {phi:.4f}, St = {St}, e = 1, periodic Lees-Edwards shear")
    box, parts, cfg = suspension(4000, phi, St)
    m = time_strain(box, parts, cfg, warm, strain)
    print(f"{'quantity':<34}{'value':>14}")
    print(f"{'wall s per strain unit':<34}{m['wall_per_strain']:>14.3f}")
    print(f"{'CPU s per strain unit (1 thread)':<34}{m['cpu_per_strain']:>14.3f}")
    print(f"{'particle-steps per s':<34}{m['psps']:>14.3e}")
    print(f"{'steps per strain unit (dt rule)':<34}{m['steps_per_strain']:>14.1f}")
    print(f"{'collisions per strain unit':<34}{m['collisions_per_strain']:>14.0f}")
    print(f"{'T/(gamma a)^2 (theory eq 3-35)':<34}{m['T']:>9.2f} ({theory.ignited_temperature(St, phi):.2f})")
    print(f"{'list builds / steps redone':<34}{m['rebuilds']:>9d} / {m['redone']}")
    print(f"{'spheres re-listed per step':<34}{m['relisted']:>14.0f}")
    print(f"{'speed-up over LAMMPS, wall':<34}{LAMMPS_S_PER_STRAIN / m['wall_per_strain']:>14.1f}")
    print(f"{'speed-up over LAMMPS, CPU':<34}{LAMMPS_S_PER_STRAIN / m['cpu_per_strain']:>14.1f}")
    print("(wall and CPU differ when other processes share the cores; CPU is the one-core cost)")

    sizes = [500, 1000, 2000, 4000] if args.quick else [500, 1000, 2000, 4000, 8000]
    print("\n# scaling with N at the same phi and St (linear: constant us per particle per strain unit)")
    print(f"{'N':>6}{'wall s/strain':>15}{'CPU s/strain':>14}{'CPU us/(particle strain)':>26}{'ratio to N=500':>16}"
          f"{'coll/strain':>13}")
    base = None
    for n in sizes:
        box, parts, cfg = suspension(n, phi, St, seed=3)
        m = time_strain(box, parts, cfg, warm / 2, strain / 2)
        per = m["cpu_per_strain"] / n * 1e6
        base = base or per
        print(f"{n:>6}{m['wall_per_strain']:>15.3f}{m['cpu_per_strain']:>14.3f}{per:>26.1f}{per / base:>16.2f}"
              f"{m['collisions_per_strain']:>13.0f}")


if __name__ == "__main__":
    main()
