"""Finite-element Stokes backend of the FCM: the public names of ``fcmfem.fem``.

The implementation lives in ``fcmfem/fem/`` (backend, operator, constraints, options,
quadrature, meshes, diagnostics; see ``fcmfem/fem/__init__.py``).  This module keeps the
``fcmfem.stokes`` names that scripts, docs and ``run.py`` use.
"""

from .fem import (DEFAULT_OPTIONS, DEGREES, KINDS, LINEAR, NET_FORCE, RESOLUTION_LIMIT, WALL_MASS_LIMIT,
                  FEMBackend, SolveStats, drop_zeros, wall_mass_fraction)

__all__ = ["FEMBackend", "SolveStats", "wall_mass_fraction", "drop_zeros", "KINDS", "DEGREES", "LINEAR",
           "NET_FORCE", "RESOLUTION_LIMIT", "WALL_MASS_LIMIT", "DEFAULT_OPTIONS"]
