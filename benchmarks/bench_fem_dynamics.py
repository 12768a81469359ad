"""Cost of a wall-bounded FCM time step on finite elements, and where it goes.

Scene (issue "Couette time step in seconds"): N spheres (a = 1) at random in a Couette cell
16 x 8 x 16 sheared at rate 1, stresslets and the thesis barrier, P2-P1 on 24 x 12 x 24 cells
(188,200 dofs), fieldsplit MINRES rtol 1e-7, rigidity rtol 1e-5, dt = 0.05.  For each N the
run takes the RK4 start-up (three steps, four configurations each) and then ``--steps``
steady AB4 steps (one configuration each), and prints per phase and per configuration:

    quad_s   envelope quadrature and its sparse stencils (once per configuration)
    spread_s / filter_s   right-hand sides and moments through the stencils
    solves, its, lin_s    Stokes solves, their Krylov iterations and seconds
    other_s  the rest: pair interactions, rigidity CG algebra, stepping
    step_s   wall seconds per step; peak_GB: the process's peak resident memory

With one process the script runs itself again under ``mpirun -n 2`` and prints both, so the
ratio is measured in one run (``--no-mpi`` skips that).

Run:
    .venv/bin/python benchmarks/bench_fem_dynamics.py                  # N = 10, 40, 160
    .venv/bin/python benchmarks/bench_fem_dynamics.py --quick          # N = 10 on 12 x 6 x 12
    .venv/bin/python benchmarks/bench_fem_dynamics.py --counts 40 --cells 32 16 32
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fcmfem.dynamics import TrajectoryState, advance  # noqa: E402
from fcmfem.fcm_run import build_model  # noqa: E402
from fcmfem.scene import parse_scene  # noqa: E402


def scene_table(count: int, cells: list[int], seed: int) -> dict:
    return {
        "name": f"couette-step-{count}",
        "fluid": {"viscosity": 1.0},
        "domain": {"kind": "couette", "size": [16.0, 8.0, 16.0], "shear_rate": 1.0},
        "particles": {"radius": 1.0, "random": {"count": count, "seed": seed, "min_gap": 0.2}},
        "model": {"kind": "fcm", "dipole": "stresslet", "repulsion": {"range": 2.2}},
        "solver": {"backend": "fem", "cells": cells, "rtol": 1e-7, "rigidity_rtol": 1e-5},
        "time": {"steps": 0, "dt": 0.05},
    }


def peak_gb(comm) -> float:
    """Peak resident memory of all processes together (kB from getrusage on Linux)."""
    return comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, op=MPI.SUM) / 1e6


def snapshot(model) -> dict:
    be = model.backend
    w = be.work
    return {"quad_s": w.quadrature_s, "spread_s": w.spread_s, "filter_s": w.filter_s, "solves": be.solves,
            "its": w.iterations, "lin_s": be.solve_seconds, "configs": w.configurations,
            "rigidity_its": model.stats_counters["rigidity_iterations"], "t": time.perf_counter()}


def phase(before: dict, after: dict, steps: int, comm) -> dict:
    """Per-step averages of the differences between two snapshots (maximum over processes)."""
    d = {k: after[k] - before[k] for k in before}
    d["other_s"] = d["t"] - d["quad_s"] - d["spread_s"] - d["filter_s"] - d["lin_s"]
    row = {k: comm.allreduce(d[k], op=MPI.MAX) / steps for k in ("quad_s", "spread_s", "filter_s", "lin_s", "other_s")}
    row.update({k: d[k] / steps for k in ("solves", "its", "configs", "rigidity_its")})
    row["step_s"] = comm.allreduce(d["t"], op=MPI.MAX) / steps
    return row


def measure(count: int, cells: list[int], steady: int, seed: int, comm) -> dict:
    scene = parse_scene(scene_table(count, cells, seed))
    state = scene.particle_state()
    t0 = time.perf_counter()
    model = build_model(scene, state)
    setup = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    ts = TrajectoryState(0, 0.0, state.positions.copy(), np.zeros_like(state.positions),
                         np.zeros((0, state.n, 3)), model.domain.offset)

    def steps(k: int) -> None:
        for _ in range(k):
            ev = model.evaluate(ts.positions, ts.stresslet_guess)
            advance(model, ts, scene.dt, 4, ev)

    s0 = snapshot(model)
    steps(3)  # the RK4 start-up
    s1 = snapshot(model)
    steps(steady)
    s2 = snapshot(model)
    return {"N": count, "cells": cells, "dofs": model.backend.dofs, "processes": comm.size, "setup_s": setup,
            "startup": phase(s0, s1, 3, comm), "steady": phase(s1, s2, steady, comm), "peak_GB": peak_gb(comm)}


COLUMNS = ("step_s", "quad_s", "spread_s", "filter_s", "solves", "its", "lin_s", "other_s", "rigidity_its")


def print_table(rows: list[dict]) -> None:
    head = f"{'np':>3} {'N':>4} {'dofs':>8} {'phase':>8} " + " ".join(f"{c:>12}" for c in COLUMNS) + f" {'peak_GB':>8}"
    print(head)
    for r in rows:
        for name in ("startup", "steady"):
            p = r[name]
            cells = " ".join(f"{p[c]:12.3f}" if isinstance(p[c], float) else f"{p[c]:12}" for c in COLUMNS)
            print(f"{r['processes']:>3} {r['N']:>4} {r['dofs']:>8} {name:>8} {cells} {r['peak_GB']:8.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[10, 40, 160])
    parser.add_argument("--cells", type=int, nargs=3, default=[24, 12, 24])
    parser.add_argument("--steps", type=int, default=3, help="steady AB4 steps measured after the start-up")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="N = 10 on 12 x 6 x 12 cells, 2 steady steps")
    parser.add_argument("--no-mpi", action="store_true", help="do not repeat the run under mpirun -n 2")
    parser.add_argument("--json", help=argparse.SUPPRESS)  # where the mpirun child writes its rows
    args = parser.parse_args()
    if args.quick:
        args.counts, args.cells, args.steps = [10], [12, 6, 12], 2
    logging.basicConfig(level=logging.WARNING)
    comm = MPI.COMM_WORLD
    rows = [measure(n, args.cells, args.steps, args.seed, comm) for n in args.counts]
    if args.json:
        if comm.rank == 0:
            Path(args.json).write_text(json.dumps(rows))
        return 0
    if not args.no_mpi and comm.size == 1 and shutil.which("mpirun"):
        out = Path(f"/tmp/bench_fem_dynamics_{time.time_ns()}.json")
        cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", "2", sys.executable, __file__,
               "--counts", *map(str, args.counts), "--cells", *map(str, args.cells), "--steps", str(args.steps),
               "--seed", str(args.seed), "--json", str(out)]
        # this process is an MPI singleton already: its launcher variables would confuse mpirun
        env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "OPAL_", "PRTE_"))}
        if subprocess.run(cmd, env=env).returncode == 0:
            rows += json.loads(out.read_text())
            out.unlink()
        else:
            print("the mpirun -n 2 run failed; one-process rows only")
    if comm.rank == 0:
        print_table(rows)
        one = {r["N"]: r["steady"]["step_s"] for r in rows if r["processes"] == 1}
        for r in rows:
            if r["processes"] == 2 and r["N"] in one:
                print(f"N = {r['N']}: steady step {one[r['N']]:.2f} s on 1 process, {r['steady']['step_s']:.2f} s "
                      f"on 2 ({one[r['N']] / r['steady']['step_s']:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
