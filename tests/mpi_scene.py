"""A small FCM scene solved by the FE backend; run under mpirun by tests/test_fem_mpi.py.

Usage: mpirun -n 2 python3 tests/mpi_scene.py OUT.json
Writes, from rank 0, the particle velocities and rotation rates of a periodic and a Couette
scene, each with both linear solvers, and the number of processes, as JSON.
"""

from __future__ import annotations

import json
import sys

import numpy as np
from mpi4py import MPI

from fcmfem import forcing
from fcmfem.fem import FEMBackend

POSITIONS = np.array([[0.3, 2.0, 3.0], [4.0, 5.9, 1.0], [3.1, 3.3, 5.5]])
RADII = np.array([1.0, 0.8, 0.9])
FORCE = np.array([[1.0, 0.0, 0.5], [0.0, -1.0, 0.2], [0.3, 0.3, -0.4]])
TORQUE = np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 0.0], [0.0, -0.7, 0.2]])
CASES = (("periodic", "fieldsplit"), ("couette", "fieldsplit"), ("periodic", "lu"), ("couette", "lu"))


def scene(kind: str, linear: str = "fieldsplit", comm=MPI.COMM_WORLD) -> dict:
    """Velocities and rotation rates (lists) of the scene on a 6^3 mesh of kind."""
    size = [2 * np.pi] * 3 if kind == "periodic" else [6.3, 6.3, 6.3]
    be = FEMBackend(kind, size, 1.0, cells=(6, 6, 6), linear=linear, rtol=1e-11, comm=comm)
    m = be.solve(POSITIONS, RADII, FORCE, forcing.dipole_tensor(TORQUE, None, 3))
    return {"velocity": m.velocity.tolist(), "angular_velocity": m.angular_velocity.tolist(),
            "iterations": be.stats.iterations}


def divergent_inputs(comm=MPI.COMM_WORLD) -> dict:
    """The scene with rank 1's positions moved by 1e-12: rank 0's inputs decide, nothing hangs."""
    be = FEMBackend("couette", [6.3, 6.3, 6.3], 1.0, cells=(6, 6, 6), rtol=1e-11, comm=comm)
    be.solve(POSITIONS, RADII, FORCE, None)  # caches the quadrature of these positions
    moved = POSITIONS + (1e-12 if comm.rank == 1 else 0.0)
    m = be.solve(moved, RADII, FORCE, None)
    return {"velocity": m.velocity.tolist(), "solves": be.solves}


def main(path: str) -> None:
    out = {"processes": MPI.COMM_WORLD.size}
    for kind, linear in CASES:
        out[f"{kind}-{linear}"] = scene(kind, linear)
    out["divergent"] = divergent_inputs()
    if MPI.COMM_WORLD.rank == 0:
        with open(path, "w") as f:
            json.dump(out, f)


if __name__ == "__main__":
    main(sys.argv[1])
