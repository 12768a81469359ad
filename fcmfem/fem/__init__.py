"""Finite-element Stokes backend of the FCM (DOLFINx, dolfinx_mpc, PETSc), one module per job.

* ``backend``: ``FEMBackend``, the FCM interface (spread, solve, filter; gauges and Couette
  net-force conventions) composing the pieces below.
* ``operator``: ``StokesOperator`` (Taylor-Hood spaces, constraints, constrained blocks,
  integration weights) and ``StokesSolver`` (MUMPS LDL^T or MINRES with the P2 -> P1
  p-multigrid block preconditioner, nullspaces), both built once per mesh; ``SolveStats``.
* ``constraints``: corner-safe periodic constraints (``periodic_maps``, ``PeriodicConstraint``)
  and PETSc matrix helpers (``drop_zeros``, ``diagonal_matrix``).
* ``options``: choices, limits and default PETSc options (``solver_options``).
* ``quadrature``: envelope spreading and filtering on the mesh cells (``EnvelopeQuadrature``).
* ``meshes``: structured box meshes and gmsh files.
* ``diagnostics``: resolution and wall warnings, field sampling, XDMF output.

Imports run one way: ``backend`` uses ``operator``, ``diagnostics``, ``quadrature``, ``meshes``
and ``options``; ``operator`` uses ``constraints``, ``meshes`` and ``options``; ``diagnostics``
uses ``options`` and ``quadrature``.  From the rest of fcmfem only ``defaults`` and ``forcing``
(the envelopes) are imported, and no DOLFINx, UFL or dolfinx_mpc call lives outside this package.
"""

from .backend import FEMBackend
from .constraints import PeriodicConstraint, diagonal_matrix, drop_zeros, periodic_maps
from .diagnostics import wall_mass_fraction
from .meshes import bounding_box, box_mesh, read_gmsh
from .operator import SolveStats, StokesOperator, StokesSolver
from .options import (DEFAULT_OPTIONS, DEGREES, KINDS, LINEAR, NET_FORCE, NET_FORCE_TEXT, RESOLUTION_LIMIT,
                      WALL_MASS_LIMIT)
from .quadrature import EnvelopeQuadrature, automatic_degree

__all__ = [
    "FEMBackend", "StokesOperator", "StokesSolver", "SolveStats", "PeriodicConstraint", "periodic_maps",
    "drop_zeros", "diagonal_matrix", "wall_mass_fraction", "EnvelopeQuadrature", "automatic_degree",
    "box_mesh", "read_gmsh", "bounding_box", "KINDS", "DEGREES", "LINEAR", "NET_FORCE", "NET_FORCE_TEXT",
    "RESOLUTION_LIMIT", "WALL_MASS_LIMIT", "DEFAULT_OPTIONS",
]
