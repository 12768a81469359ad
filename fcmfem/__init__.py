"""fcmfem: Force Coupling Method suspensions on finite elements and FFTs, and inertial DPS.

The public surface a user script needs::

    import fcmfem
    box = fcmfem.PeriodicBox(size=[L, L, L], shear_rate=1.0)
    backend = fcmfem.SpectralBackend(box.size, viscosity=1.0, grid=(64, 64, 64))
    res = fcmfem.solve_mobility(backend, positions, radii, force=F,
                                background=fcmfem.ShearFlow(1.0, L / 2))

Names are imported on first use, so ``import fcmfem`` stays cheap and the spectral path
never loads DOLFINx.
"""

from __future__ import annotations

import importlib
import os

# numba's OpenMP threads spin-wait after each parallel region and take the cores from scipy's FFT
# threads: a 128^3 spectral solve of 4000 spheres on 2 cores took 0.49-0.53 s with spinning
# threads against 0.43 s without (same session).  libgomp reads this when it loads, after this.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"

_EXPORTS = {
    "Scene": "scene", "SceneError": "scene", "load_scene": "scene",
    "PeriodicBox": "domains", "CouetteSlab": "domains", "make_domain": "domains",
    "Pipe": "vessels", "Annulus": "vessels", "MeshDomain": "vessels", "WallMotion": "vessels",
    "Particles": "particles", "neighbour_pairs": "particles", "random_positions": "placement",
    "Envelopes": "forcing", "Moments": "forcing",
    "ShearFlow": "mobility", "FieldFlow": "mobility", "background_flow": "mobility",
    "solve_mobility": "mobility", "MobilityResult": "mobility",
    "mobility_matrix": "mobility",
    "SpectralBackend": "spectral", "FEMBackend": "fem", "make_backend": "backends",
    "FCMModel": "dynamics", "integrate": "dynamics", "read_trajectory": "trajectory",
    "run_scene": "run", "run_table": "run",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        module = importlib.import_module(f".{_EXPORTS[name]}", __name__)
        return getattr(module, name)
    raise AttributeError(f"module 'fcmfem' has no attribute {name!r}")
