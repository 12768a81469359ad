"""Choices and default settings of the FE backend, each with the measurement that chose it.

The PETSc options of the two linear solvers (``DEFAULT_OPTIONS``) and how user options
combine with them (``solver_options``); the solvers themselves are described in
``operator.py``.
"""

from __future__ import annotations

#: Domain kinds: triply periodic box, Couette cell (walls at y = 0, Ly), and the bounded shapes
#: read from gmsh files whose named surfaces are walls: pipe, Taylor-Couette annulus, any mesh.
BOUNDED_KINDS = ("pipe", "annulus", "mesh")
KINDS = ("periodic", "couette") + BOUNDED_KINDS
#: Velocity degrees: Taylor-Hood P2-P1 and P3-P2 (the envelope quadrature's Lagrange bases).
DEGREES = (2, 3)
#: Linear solvers (``operator.StokesSolver``) and Couette net-force conventions (``backend.py``).
LINEAR = ("fieldsplit", "lu")
NET_FORCE = ("flux", "balanced", "walls")

#: Largest cell edge h near a particle, in units of its dipole width sigma', accepted without a
#: warning.  Measured against the exact periodic FCM moments (L = 2 pi, a = 1, box meshes,
#: tests/test_fem_fcm.py): h/sigma' = 4.0 / 3.0 / 2.4 / 2.0 give V errors 1.2% / 0.44% / 0.17% /
#: 0.12% and Omega errors 9.6% / 4.2% / 2.0% / 1.1%; at the limit 2.5 both are about 2% or less.
RESOLUTION_LIMIT = 2.5
#: The same limit for the rotation rates and stresslets (velocity gradients), per velocity degree.
#: The accuracy study (benchmarks/accuracy_cost.py: a sphere with a force and a torque in shear,
#: the disturbance rotation Omega' against a converged spectral solve) measured Omega' errors of
#: 10% / 5.7% / 2.1% at h/sigma' = 2.4 / 2.0 / 1.5 with P2, and 8.1% / 2.6% at 4.0 / 3.0 with P3:
#: within 2% below these limits (benchmarks/stability_study.py part 4).
ROTATION_LIMIT = {2: 1.45, 3: 2.8}
#: Fraction of the monopole envelope mass outside the fluid above which a wall warning is issued.
WALL_MASS_LIMIT = 1e-3

#: One line per net-force convention for results.json (``FEMBackend.report``); periodic
#: boxes always use "removed".
NET_FORCE_TEXT = {
    "removed": "periodic: mean force density removed (k = 0), velocity gauge of zero mean fluid velocity",
    "flux": "walls: a uniform mean pressure gradient along each periodic axis keeps the disturbance's net "
            "flow rate zero (the background carries any imposed flow)",
    "balanced": "couette: mean force density removed (pressure gradient balancing the net force)",
    "walls": "walls carry the net force (between Couette walls a mean channel flow develops; a closed "
             "container has no other choice)",
}

#: PETSc options (no prefix) of each linear solver in ``LINEAR``.
DEFAULT_OPTIONS = {
    "lu": {
        "ksp_type": "preonly",
        # the Stokes matrix is symmetric indefinite: MUMPS LDL^T (SYM=2) halves the flops and
        # the memory of LU (measured: 2.7e9 vs 5.2e9 flops on 4k dofs, 1.2 s vs 2.9 s)
        "pc_type": "cholesky",
        "pc_factor_mat_solver_type": "mumps",
        # room for the delayed pivots of the indefinite factorisation
        "mat_mumps_icntl_14": 80,
    },
    "fieldsplit": {
        "ksp_type": "minres",
        "pc_type": "fieldsplit",
        "pc_fieldsplit_type": "additive",
        "fieldsplit_u_ksp_type": "preonly",
        # Velocity block: two-level p-multigrid, P2 smoothed by Gauss-Seidel, the coarse level
        # the Galerkin P1 operator on the same mesh (``StokesSolver.p_multigrid``) with one
        # GAMG V-cycle.
        # GAMG straight on P2 aggregates the quadratic stencil poorly: 86/93/99 MINRES
        # iterations on 15k/49k/113k dofs against 58/58/56 here, at 1.6-3.2x the time per
        # solve (bench_fem_solver.py, configurations "gamg" and "fieldsplit"; docs/fem.md).
        "fieldsplit_u_pc_type": "mg",
        "fieldsplit_u_pc_mg_levels": 2,
        # a forward Gauss-Seidel sweep before the coarse correction and a backward one after
        # keep the V-cycle symmetric (MINRES needs it) at half the work of symmetric SOR on
        # both sides: 52 iterations against 49, 25% less time per solve; Chebyshev(2)/SOR
        # needed 47 at 1.7x the time
        "fieldsplit_u_pc_mg_distinct_smoothup": True,
        "fieldsplit_u_mg_levels_ksp_type": "richardson",
        "fieldsplit_u_mg_levels_pc_type": "sor",
        "fieldsplit_u_mg_levels_pc_sor_local_forward": True,
        "fieldsplit_u_mg_levels_ksp_max_it": 1,
        "fieldsplit_u_mg_levels_up_ksp_type": "richardson",
        "fieldsplit_u_mg_levels_up_pc_type": "sor",
        "fieldsplit_u_mg_levels_up_pc_sor_local_backward": True,
        "fieldsplit_u_mg_levels_up_ksp_max_it": 1,
        "fieldsplit_u_mg_coarse_ksp_type": "preonly",
        "fieldsplit_u_mg_coarse_pc_type": "gamg",
        "fieldsplit_u_mg_coarse_mg_levels_ksp_type": "richardson",
        "fieldsplit_u_mg_coarse_mg_levels_pc_type": "sor",
        "fieldsplit_u_mg_coarse_mg_levels_ksp_max_it": 1,
        "fieldsplit_p_ksp_type": "preonly",
        "fieldsplit_p_pc_type": "jacobi",
        "ksp_max_it": 2000,
    },
}


def solver_options(linear: str, user_options: dict, rtol: float) -> dict:
    """PETSc options (no prefix) of the ``linear`` solver: the defaults, overridden by the user's.

    Setting ``fieldsplit_u_pc_type`` to anything but ``mg`` drops the multigrid defaults with
    it; ``rtol`` is the Krylov tolerance of "fieldsplit" unless the user sets ``ksp_rtol``.
    """
    defaults = dict(DEFAULT_OPTIONS[linear])
    if str(user_options.get("fieldsplit_u_pc_type", "mg")) != "mg":
        # the multigrid defaults would configure a user's GAMG (itself a PCMG) as well
        defaults = {k: v for k, v in defaults.items()
                    if not k.startswith(("fieldsplit_u_pc_mg_", "fieldsplit_u_mg_"))}
    options = {**defaults, **user_options}
    if linear == "fieldsplit":
        options.setdefault("ksp_rtol", rtol)
    return options
