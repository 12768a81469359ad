"""Default numerical settings, defined once.

The scene schema (``scene.SCHEMA``), the backends' and the integrators' keyword defaults all
read these names, so a scene that omits a key and a script that omits an argument get the
same model.  Each value carries the measurement that chose it.
"""

from __future__ import annotations

#: Envelope truncation radius in units of the monopole width sigma.  The Gaussian mass
#: outside 6 sigma is 6e-8, below the accuracy any backend here reaches (docs/spectral.md).
TRUNCATION = 6.0

#: Relative tolerance of the rigidity condition, |E| <= rtol |E_0| (thesis eq 2-11).
RIGIDITY_RTOL = 1e-6
#: Conjugate-gradient iterations allowed for the rigidity condition.
RIGIDITY_MAXITER = 200
#: With lubrication: one GMRES for the rigidity and pair conditions together ("coupled"), or a
#: rigidity CG inside every lubrication GMRES step ("nested").  200 spheres at phi = 0.35, 12
#: steps: 13.5 against 98.5 rigidity iterations per evaluation (benchmarks/rigidity_study.py).
RIGIDITY_SCHEME = "coupled"
#: Preconditioner of the rigidity iteration: block Jacobi over the closest pairs ("pairs") or
#: none.  200 spheres at phi = 0.35 after 60 steps: cond 18.9 -> 4.8 (fcmfem/preconditioner.py).
RIGIDITY_PRECONDITIONER = "pairs"

#: Krylov relative tolerance of the FE Stokes solve (fieldsplit MINRES).
FEM_RTOL = 1e-8
#: FE structured-mesh cells per axis and Taylor-Hood velocity degree (P2-P1).
FEM_CELLS = (16, 16, 16)
FEM_DEGREE = 2
FEM_LINEAR = "fieldsplit"

#: Spectral grid points per axis.
SPECTRAL_GRID = (64, 64, 64)

#: FCM time step when the scene gives none, in the scene's time unit.
FCM_DT = 0.005
