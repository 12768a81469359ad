"""Cost of the FE Stokes solves as the mesh is refined, for several linear-solver set-ups.

Scene: one sphere (a = 1, unit force along x) in a triply periodic box of side 2 pi, the
DESIGN.md prototype.  For each n^3 mesh and configuration the table gives the set-up time
(assembly, AMG hierarchy or factorisation), the time of a repeated solve (median of a few
solves with the particle moved, so each is a fresh right-hand side), the Krylov iterations,
the part of it spent in the linear solve (linear_s; the rest is spreading and filtering on the
envelope's quadrature points, here rebuilt for each new position), the cost per dof of the
whole solve, and the error of V against the exact periodic FCM value (Fourier sums), so that
speed is never read without accuracy.

Measured (2026-12-12, loaded 2-core machine, 1 process): the default fieldsplit is 1.2x / 1.8x /
1.9x faster per solve than the baseline on 8^3 / 12^3 / 16^3 (92 us/dof at 113k dofs); LU
re-solves cost 8-13 us/dof (3-7 us/dof in the linear solve) on 15k-49k dofs but factorising
took 11-15 s (15k) and 150 s (49k dofs), growing ~ dofs^2.

Configurations:
  baseline    MINRES, GAMG defaults on the velocity block, Jacobi on the pressure mass matrix
              (the straightforward set-up, 40-120 us/dof per solve in DESIGN.md)
  fieldsplit  the backend default: MINRES, one GAMG V-cycle with one SOR sweep per level
  hypre       MINRES, one BoomerAMG V-cycle (HMIS, ext+i, P_max 4, threshold 0.5)
  lu          MUMPS LDL^T of the whole Stokes matrix, factorised once, re-used per solve

Run (one process, or two as in the 2-core target):
    /usr/bin/python3 benchmarks/bench_fem_solver.py [--quick] [--cells 8 12 16] [--lu-max 12]
    mpirun --allow-run-as-root -n 2 /usr/bin/python3 benchmarks/bench_fem_solver.py --quick
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import fourier_fcm  # noqa: E402

from fcmfem.stokes import FEMBackend  # noqa: E402

L = 2 * np.pi
CONFIGS = {
    "baseline": ("fieldsplit", {"fieldsplit_u_mg_levels_ksp_type": "chebyshev",
                                "fieldsplit_u_mg_levels_pc_type": "jacobi",
                                "fieldsplit_u_mg_levels_ksp_max_it": 2}),
    "hypre": ("fieldsplit", {"fieldsplit_u_pc_type": "hypre", "fieldsplit_u_pc_hypre_type": "boomeramg",
                             "fieldsplit_u_pc_hypre_boomeramg_coarsen_type": "HMIS",
                             "fieldsplit_u_pc_hypre_boomeramg_interp_type": "ext+i",
                             "fieldsplit_u_pc_hypre_boomeramg_P_max": 4,
                             "fieldsplit_u_pc_hypre_boomeramg_strong_threshold": 0.5}),
    "fieldsplit": ("fieldsplit", {}),
    "lu": ("lu", {}),
}


def measure(n: int, name: str, repeats: int, rtol: float, comm) -> dict:
    """Set-up and per-solve cost of configuration ``name`` on an n^3 periodic mesh."""
    linear, options = CONFIGS[name]
    t0 = time.perf_counter()
    be = FEMBackend("periodic", [L, L, L], 1.0, cells=(n, n, n), linear=linear, rtol=rtol,
                    petsc_options=options, comm=comm)
    setup = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    radii, force = np.array([1.0]), np.array([[1.0, 0.0, 0.0]])
    centre = np.array([[L / 2 + 0.3, L / 2 + 0.1, L / 2 - 0.2]])
    times, its, linear_times = [], [], []
    for k in range(repeats + 1):
        pos = centre + 0.05 * k
        t = time.perf_counter()
        m = be.solve(pos, radii, force, None)
        dt = comm.allreduce(time.perf_counter() - t, op=MPI.MAX)
        if k > 0:  # the first solve also builds the quadrature rule cache
            times.append(dt)
            its.append(be.stats.iterations)
            linear_times.append(comm.allreduce(be.stats.seconds, op=MPI.MAX))
    exact = fourier_fcm.moments([L] * 3, 1.0, pos, radii, force, None).velocity
    err = float(np.abs(m.velocity - exact).max() / np.abs(exact).max())
    solve = statistics.median(times)
    return {"n": n, "config": name, "dofs": be.dofs, "setup_s": setup, "solve_s": solve,
            "linear_s": statistics.median(linear_times),
            "its": int(statistics.median(its)), "us_per_dof": 1e6 * solve / be.dofs, "V_error": err,
            "h": be.mesh_size()}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="small meshes only (6^3, 8^3)")
    p.add_argument("--cells", type=int, nargs="+", default=None)
    p.add_argument("--lu-max", type=int, default=None, help="largest n for the LU configuration")
    p.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--rtol", type=float, default=1e-8)
    a = p.parse_args(argv)
    comm = MPI.COMM_WORLD
    logging.basicConfig(level=logging.WARNING)
    cells = a.cells or ([6, 8] if a.quick else [8, 12, 16, 20])
    lu_max = a.lu_max if a.lu_max is not None else (6 if a.quick else 10)
    rows = []
    say = print if comm.rank == 0 else (lambda *x, **k: None)
    say(f"# FE Stokes solver benchmark, {comm.size} process(es), periodic box 2 pi, a = 1, rtol {a.rtol:g}")
    say(f"{'n':>3} {'config':>10} {'dofs':>8} {'h':>6} {'setup_s':>8} {'solve_s':>8} {'its':>5} "
        f"{'linear_s':>8} {'us/dof':>7} {'V_error':>8}")
    for n in cells:
        for name in a.configs:
            if name == "lu" and n > lu_max:
                say(f"{n:3d} {name:>10}  skipped: factorisation beyond --lu-max {lu_max} (cost grows ~ dofs^2)")
                continue
            r = measure(n, name, a.repeats, a.rtol, comm)
            rows.append(r)
            say(f"{r['n']:3d} {r['config']:>10} {r['dofs']:8d} {r['h']:6.3f} {r['setup_s']:8.2f} {r['solve_s']:8.3f} "
                f"{r['its']:5d} {r['linear_s']:8.3f} {r['us_per_dof']:7.1f} {r['V_error']:8.1e}", flush=True)
    say("\n# ratios measured in this run (time per repeated solve)")
    for n in cells:
        by = {r["config"]: r for r in rows if r["n"] == n}
        if "baseline" in by:
            for other in ("fieldsplit", "hypre", "lu"):
                if other in by:
                    say(f"n={n:3d}: baseline / {other} = {by['baseline']['solve_s'] / by[other]['solve_s']:.2f}")
    target = [r for r in rows if r["dofs"] >= 100_000]
    if target:
        best = min(target, key=lambda r: r["us_per_dof"])
        say(f"\n# target: <= 10 us/dof per repeated solve at >= 100k dofs; best here {best['us_per_dof']:.1f} "
            f"us/dof ({best['config']}, n={best['n']}, {best['dofs']} dofs, {comm.size} process(es))")


if __name__ == "__main__":
    main()
