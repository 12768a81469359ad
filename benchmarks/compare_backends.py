"""Finite elements against the FFT solver on one triply periodic scene, over a sequence of meshes.

Both backends solve the same FCM problem (thesis section 2-1: Gaussian monopoles and dipoles,
rigidity of eq 2-11 by the stresslets), in the same gauge (mean force density removed, zero mean
disturbance velocity).  The spectral answer on a fine grid (sigma'/dx >= 4, converged to ~1e-10)
is the reference; for each FE mesh the script reports the relative differences of

    V (particle velocities), Omega (rotation rates), S (stresslets), u' (disturbance field,
    FE sampled at a sub-grid of the spectral grid points, RMS over those points),

and fits the rate p of error ~ h^p over the meshes (Taylor-Hood P2-P1: up to p = 3 for the
velocity in L2 once the mesh resolves sigma'; coarser meshes converge more slowly).  The scene:
three spheres (two radii) with forces and torques in simple shear.

Expected run time: ~1 min for 8^3 and 12^3 cells (2 loaded cores), the FE solves dominating.

Run:  /usr/bin/python3 benchmarks/compare_backends.py [--cells 8 12 16] [--grid 64]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fcmfem import forcing  # noqa: E402
from fcmfem.mobility import ShearFlow, solve_mobility  # noqa: E402
from fcmfem.spectral import SpectralBackend  # noqa: E402

# ---- Parameters --------------------------------------------------------------------------
LENGTH = 2.0 * math.pi
VISCOSITY = 1.0
RATE = 1.0
POSITIONS = np.array([[1.3, 2.9, 3.4], [4.2, 3.3, 2.6], [2.8, 5.1, 4.9]])
RADII = np.array([1.0, 0.8, 1.0])
FORCE = np.array([[1.0, 0.0, 0.3], [-0.5, 0.8, 0.0], [0.0, -0.4, -0.6]])
TORQUE = np.array([[0.0, 0.5, 0.0], [0.3, 0.0, -0.2], [0.0, 0.0, 0.4]])
RTOL = 1e-9


def import_fem():
    """fcmfem.fem.FEMBackend, or exit with a message saying why it is not available."""
    try:
        from fcmfem.fem import FEMBackend
    except ImportError as exc:  # DOLFINx missing, or the module not written yet
        sys.exit(f"compare_backends: cannot import fcmfem.fem.FEMBackend ({exc}); the FE backend is "
                 "needed for this comparison (Debian python3-dolfinx-real, run with /usr/bin/python3)")
    return FEMBackend


def solve_scene(backend):
    """Rigid-particle mobility solve of the scene, then the full disturbance field of its result."""
    t0 = time.perf_counter()
    res = solve_mobility(backend, POSITIONS, RADII, FORCE, TORQUE, ShearFlow(RATE, LENGTH / 2.0),
                         dipole="stresslet", rtol=RTOL)
    # one more solve with every moment, so that the backend's last field is the whole disturbance
    # (want_strain=True: FEMBackend's MPI reduction does not accept want_strain=False yet)
    backend.solve(POSITIONS, RADII, FORCE, forcing.dipole_tensor(TORQUE, res.stresslet, len(RADII)), want_strain=True)
    return res, time.perf_counter() - t0


def relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def fitted_rate(h: list[float], err: list[float]) -> float:
    """Slope p of log(err) against log(h) (least squares); nan with fewer than two meshes."""
    if len(h) < 2:
        return float("nan")
    return float(np.polyfit(np.log(h), np.log(err), 1)[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, nargs="+", default=[8, 12], help="FE cells per axis, one mesh each")
    parser.add_argument("--grid", type=int, default=64, help="spectral reference grid per axis")
    parser.add_argument("--field-stride", type=int, default=4, help="compare the field every STRIDE grid points")
    parser.add_argument("--quick", action="store_true", help="two small meshes (6^3, 8^3) and a 48^3 reference")
    args = parser.parse_args()
    if args.quick:
        args.cells, args.grid = [6, 8], 48
    fem_backend = import_fem()

    spec = SpectralBackend([LENGTH] * 3, VISCOSITY, (args.grid,) * 3)
    for w in spec.warnings(POSITIONS, RADII):
        print("spectral warning:", w)
    spec.solve(POSITIONS, RADII, FORCE, None)  # numba compilation (or cache load) out of the timing
    ref, t_spec = solve_scene(spec)
    s = args.field_stride
    points = spec.grid_points()[::s, ::s, ::s].reshape(-1, 3)
    u_ref = np.moveaxis(spec.velocity_field()[:, ::s, ::s, ::s], 0, -1).reshape(-1, 3)
    print(f"spectral reference: grid {args.grid}^3, {ref.solves} solves, rigidity CG {ref.iterations} it "
          f"(residual {ref.residual:.1e}), {t_spec:.2f} s; field compared at {points.shape[0]} points")

    header = f"{'cells':>6} {'dofs':>8} {'h':>7} {'solves':>6} {'CG':>3} {'time_s':>8} {'dV':>9} {'dOmega':>9} {'dS':>9} {'du_rms':>9}"
    print(header)
    rows = []
    for n in args.cells:
        fem = fem_backend(kind="periodic", size=[LENGTH] * 3, viscosity=VISCOSITY, cells=(n, n, n), degree=2,
                          linear="fieldsplit", rtol=RTOL)
        for w in fem.warnings(POSITIONS, RADII):
            print(f"  fem {n}^3 warning:", w)
        res, t_fem = solve_scene(fem)
        u_fem = fem.sample_velocity(points)
        du = float(np.sqrt(np.nanmean(np.sum((u_fem - u_ref) ** 2, axis=1)) / np.mean(np.sum(u_ref**2, axis=1))))
        row = {
            "cells": n, "dofs": fem.report()["dofs"], "h": LENGTH / n, "solves": res.solves, "cg": res.iterations,
            "time": t_fem,
            # disturbance parts only: the background is common to both and would hide the errors
            "dV": relative(res.velocity - ShearFlow(RATE, LENGTH / 2).moments(POSITIONS).velocity,
                           ref.velocity - ShearFlow(RATE, LENGTH / 2).moments(POSITIONS).velocity),
            "dOmega": relative(res.angular_velocity - ShearFlow(RATE).moments(POSITIONS).angular_velocity,
                               ref.angular_velocity - ShearFlow(RATE).moments(POSITIONS).angular_velocity),
            "dS": relative(res.stresslet, ref.stresslet), "du": du,
        }
        rows.append(row)
        print(f"{n:>6} {row['dofs']:>8} {row['h']:>7.4f} {row['solves']:>6} {row['cg']:>3} {t_fem:>8.2f} "
              f"{row['dV']:>9.2e} {row['dOmega']:>9.2e} {row['dS']:>9.2e} {row['du']:>9.2e}", flush=True)

    h = [r["h"] for r in rows]
    print("fitted rates p (error ~ h^p): " + ", ".join(
        f"{key} {fitted_rate(h, [r[key] for r in rows]):.2f}" for key in ("dV", "dOmega", "dS", "du")))


if __name__ == "__main__":
    main()
