"""Cost of the FE Stokes solves as the mesh is refined, for several linear-solver set-ups.

Scene: one sphere (a = 1) in a triply periodic box of side 2 pi, the first FE prototype (docs/fem.md).
For each n^3 mesh and configuration the table gives the set-up time (assembly, multigrid
hierarchy or factorisation), the time of a repeated solve (solve_s, us/dof: median over
solves of one configuration with a new force each, as the Stokes solves of a rigidity
iteration or of a time step's stages; spreading, linear solve, filtering), the Krylov
iterations, the part spent in the linear solve (linear_s, lin_us), the time of a solve at a
new position (moved_s: the envelope's quadrature pairs rebuilt, which happens once per
configuration), and the error of V against the exact periodic FCM value (Fourier sums), so
that speed is never read without accuracy.  With L = 2 pi the envelope (cutoff 6 sigma =
3.4a) reaches 2/3 of the box, so spreading and filtering here cost far more per dof than in a
suspension of small particles.

Measured: see docs/fem.md ("Solver cost"), which quotes this script's output.

Configurations:
  baseline    the straightforward set-up: MINRES, GAMG defaults on the velocity block as
              assembled (dense 3x3 node blocks, 73% explicit zeros), Jacobi on the pressure mass
              matrix (40-120 us/dof per solve in the first prototype)
  gamg        MINRES, explicit zeros dropped, one GAMG V-cycle on P2 with one SOR sweep per level
  hypre       MINRES, explicit zeros dropped, one BoomerAMG V-cycle (HMIS, ext+i, P_max 4,
              threshold 0.5, one level of aggressive coarsening)
  fieldsplit  the backend default: MINRES, explicit zeros dropped, two-level P2 -> P1
              p-multigrid on the velocity block (forward/backward Gauss-Seidel, GAMG on P1)
  lu          MUMPS LDL^T of the whole Stokes matrix, factorised once, re-used per solve

Run (one process, or two as in the 2-core target):
    /usr/bin/python3 benchmarks/bench_fem_solver.py [--quick] [--cells 8 12 16] [--lu-max 16]
    mpirun --allow-run-as-root -n 2 /usr/bin/python3 benchmarks/bench_fem_solver.py --cells 8 12 16
(the full run takes ~15 minutes on 2 cores, most of it the baseline; --configs picks some)
"""

from __future__ import annotations

import argparse
import gc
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

from fcmfem.fem import FEMBackend  # noqa: E402

L = 2 * np.pi
GAMG_P2 = {"fieldsplit_u_pc_type": "gamg", "fieldsplit_u_mg_levels_ksp_type": "richardson",
           "fieldsplit_u_mg_levels_pc_type": "sor", "fieldsplit_u_mg_levels_ksp_max_it": 1}
#: name -> (linear, PETSc options, drop the velocity block's explicit zeros)
CONFIGS = {
    "baseline": ("fieldsplit", {"fieldsplit_u_pc_type": "gamg",
                                "fieldsplit_u_mg_levels_ksp_type": "chebyshev",
                                "fieldsplit_u_mg_levels_pc_type": "jacobi",
                                "fieldsplit_u_mg_levels_ksp_max_it": 2}, False),
    "gamg": ("fieldsplit", GAMG_P2, True),
    "hypre": ("fieldsplit", {"fieldsplit_u_pc_type": "hypre", "fieldsplit_u_pc_hypre_type": "boomeramg",
                             "fieldsplit_u_pc_hypre_boomeramg_coarsen_type": "HMIS",
                             "fieldsplit_u_pc_hypre_boomeramg_interp_type": "ext+i",
                             "fieldsplit_u_pc_hypre_boomeramg_P_max": 4,
                             "fieldsplit_u_pc_hypre_boomeramg_agg_nl": 1,
                             "fieldsplit_u_pc_hypre_boomeramg_strong_threshold": 0.5}, True),
    "fieldsplit": ("fieldsplit", {}, True),
    "lu": ("lu", {}, True),
}


def measure(n: int, name: str, repeats: int, rtol: float, comm) -> dict:
    """Set-up and per-solve cost of configuration ``name`` on an n^3 periodic mesh."""
    linear, options, drop = CONFIGS[name]
    t0 = time.perf_counter()
    be = FEMBackend("periodic", [L, L, L], 1.0, cells=(n, n, n), linear=linear, rtol=rtol,
                    petsc_options=options, drop_zeros=drop, comm=comm)
    setup = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    radii = np.array([1.0])
    centre = np.array([[L / 2 + 0.3, L / 2 + 0.1, L / 2 - 0.2]])

    def timed(pos, force):
        t = time.perf_counter()
        m = be.solve(pos, radii, force, None)
        return m, comm.allreduce(time.perf_counter() - t, op=MPI.MAX)

    # First solve: builds the envelope's quadrature pairs (and the rule cache).  Then the
    # repeated solves of one configuration, as in a rigidity iteration or the stages of a
    # time step: a new force (right-hand side) each time, pairs reused.  Last, one solve at a
    # new position, which rebuilds the pairs.
    timed(centre, np.array([[1.0, 0.0, 0.0]]))
    times, its, linear_times = [], [], []
    for k in range(repeats):
        force = np.array([[np.cos(0.3 * k), np.sin(0.3 * k), 0.2]])
        m, dt = timed(centre, force)
        times.append(dt)
        its.append(be.stats.iterations)
        linear_times.append(comm.allreduce(be.stats.seconds, op=MPI.MAX))
    pos = centre + 0.05
    m, moved = timed(pos, force)
    exact = fourier_fcm.moments([L] * 3, 1.0, pos, radii, force, None).velocity
    err = float(np.abs(m.velocity - exact).max() / np.abs(exact).max())
    solve = statistics.median(times)
    dofs, h = be.dofs, be.mesh_size()
    be.close()
    gc.collect()  # the rest of the backend, at the same point on every process
    comm.Barrier()
    return {"n": n, "config": name, "dofs": dofs, "setup_s": setup, "solve_s": solve, "moved_s": moved,
            "linear_s": statistics.median(linear_times),
            "its": int(statistics.median(its)), "us_per_dof": 1e6 * solve / dofs,
            "linear_us_per_dof": 1e6 * statistics.median(linear_times) / dofs, "V_error": err,
            "h": h}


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
    cells = a.cells or ([6, 8] if a.quick else [8, 12, 16])
    lu_max = a.lu_max if a.lu_max is not None else (6 if a.quick else 16)
    rows = []
    say = print if comm.rank == 0 else (lambda *x, **k: None)
    say(f"# FE Stokes solver benchmark, {comm.size} process(es), periodic box 2 pi, a = 1, rtol {a.rtol:g}")
    say(f"{'n':>3} {'config':>10} {'dofs':>8} {'h':>6} {'setup_s':>8} {'solve_s':>8} {'its':>5} "
        f"{'linear_s':>8} {'us/dof':>7} {'lin_us':>7} {'moved_s':>8} {'V_error':>8}")
    for n in cells:
        for name in a.configs:
            if name == "lu" and n > lu_max:
                say(f"{n:3d} {name:>10}  skipped: factorisation beyond --lu-max {lu_max} (cost grows ~ dofs^2)")
                continue
            r = measure(n, name, a.repeats, a.rtol, comm)
            rows.append(r)
            say(f"{r['n']:3d} {r['config']:>10} {r['dofs']:8d} {r['h']:6.3f} {r['setup_s']:8.2f} {r['solve_s']:8.3f} "
                f"{r['its']:5d} {r['linear_s']:8.3f} {r['us_per_dof']:7.1f} {r['linear_us_per_dof']:7.1f} {r['moved_s']:8.3f} {r['V_error']:8.1e}", flush=True)
    say("\n# ratios measured in this run (time per repeated solve)")
    for n in cells:
        by = {r["config"]: r for r in rows if r["n"] == n}
        if "baseline" in by:
            for other in ("gamg", "hypre", "fieldsplit", "lu"):
                if other in by:
                    say(f"n={n:3d}: baseline / {other} = {by['baseline']['solve_s'] / by[other]['solve_s']:.2f}")
    target = [r for r in rows if r["dofs"] >= 100_000]
    if target:
        best = min(target, key=lambda r: r["us_per_dof"])
        say(f"\n# target: <= 10 us/dof per repeated solve at >= 100k dofs; best here {best['us_per_dof']:.1f} "
            f"us/dof, {best['linear_us_per_dof']:.1f} us/dof of it in the linear solve "
            f"({best['config']}, n={best['n']}, {best['dofs']} dofs, {comm.size} process(es))")


if __name__ == "__main__":
    main()
