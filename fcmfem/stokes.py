"""Finite-element Stokes backend of the FCM: Taylor-Hood elements on a tetrahedral mesh.

The disturbance flow u' of N Gaussian particles solves (thesis eqs 2-1, 2-2, 2-9)

    -mu lap u' + grad p = f - <f>_conv,     div u' = 0,

in the box [0,Lx]x[0,Ly]x[0,Lz] with Taylor-Hood P2-P1 (``degree`` = 2) or P3-P2 elements:

* ``kind="periodic"``: triply periodic.  The mean force density is removed (the spectral
  k = 0 mode) and the velocity is reported in the gauge of zero mean fluid velocity, the
  spectral convention, so that FE and spectral mobilities are comparable.
* ``kind="couette"``: walls at y = 0 and y = Ly with u' = 0, periodic in x and z.  The
  background u_inf = shear_rate (y - Ly/2) e_x is added by ``mobility.ShearFlow``; it
  satisfies the moving-wall conditions itself, so only the disturbance is solved here.

Periodicity is imposed with dolfinx_mpc constraints, one for each non-empty set of periodic
axes (faces, edges, corner: seven for the triply periodic box, three for Couette), each slave
mapped straight onto a master on the origin side: a single constraint per axis gives wrong
values on edges and corners (DESIGN.md).  The forcing right-hand side is assembled by our own
quadrature (``fem_quadrature``), so the constraint is applied to it by hand: slave
contributions are added to their masters (b <- K^T b), and after the solve the slave values
are back-substituted (u = K u_reduced).  Filtering at the same quadrature points is then the
exact transpose of spreading, and the mobility matrix is symmetric.  The operator blocks are
formed the same way, K^T B K with PETSc products of the plain DOLFINx matrices (see
``_assemble`` for why not with dolfinx_mpc's matrix assembly).  Near a Couette wall the part
of an envelope beyond the wall has no cells and is not spread (``warnings`` reports it).

Net force in Couette cells (``net_force``): a net force along the walls in a cell periodic in
x and z drives a channel flow whose size depends on Lx Lz.  Conventions:

* ``"flux"`` (default): a uniform mean pressure gradient G, a Lagrange multiplier, keeps the
  net flow rate through the cell zero, int u'_x = int u'_z = 0, the analogue of the periodic
  zero-mean-velocity gauge; the mobility stays symmetric.  Implemented as
  u' <- u' - sum_l G_l u_l with u_l the response to a unit uniform force density along
  l in {x, z} (solved once at setup) and G from the 2x2 flux system.
* ``"balanced"``: the mean force density is removed, f <- f - F_net/|Omega| (a pressure
  gradient balancing the net force, the analogue of the spectral k = 0 removal); the walls
  carry no net force; the mobility is *not* symmetric under this convention.
* ``"walls"``: nothing is removed; the walls carry the net force and a mean channel flow
  develops.
In the periodic box the mean force is always removed (the problem has no solution otherwise).

Linear solvers, set up once per backend (operator assembly, AMG hierarchy or factorisation):

* ``"lu"``: MUMPS LDL^T (symmetric indefinite) of the monolithic matrix, with the gauge
  fixed by pinning one velocity node (periodic) and one pressure dof instead of a nullspace;
  the factorisation is reused for every right-hand side.  Pinning is exact here: the
  right-hand side is orthogonal to the nullspace, so the dropped equations hold anyway.
* ``"fieldsplit"``: MINRES with the block-diagonal preconditioner diag(MG(A_uu), M_p / mu):
  one V-cycle of a two-level P2 -> P1 multigrid on the velocity block (Gauss-Seidel on P2,
  GAMG on the Galerkin P1 operator, ``_p_multigrid``) and Jacobi on the pressure mass matrix;
  nullspaces (constant velocities in the periodic box, constant pressure) that vanish on slave
  dofs; slave rows carry a unit diagonal in both diagonal blocks.  The velocity block is
  assembled from the grad:grad form, whose components do not couple, and its explicit zeros
  are dropped (``drop_zeros``): three quarters of the entries a blocked space stores.
User PETSc options (``petsc_options``, without prefix) override the defaults; setting
``fieldsplit_u_pc_type`` to anything but ``mg`` drops the multigrid defaults with it.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc
from scipy.special import erf

import dolfinx_mpc
from dolfinx import fem, io

from . import forcing
from .fem_quadrature import EnvelopeQuadrature, automatic_degree
from .meshes import box_mesh, bounding_box, read_gmsh

log = logging.getLogger(__name__)

KINDS = ("periodic", "couette")
#: Velocity degrees: Taylor-Hood P2-P1 and P3-P2 (the envelope quadrature's Lagrange bases).
DEGREES = (2, 3)
LINEAR = ("fieldsplit", "lu")
NET_FORCE = ("flux", "balanced", "walls")

#: Largest cell edge h near a particle, in units of its dipole width sigma', accepted without a
#: warning.  Measured against the exact periodic FCM moments (L = 2 pi, a = 1, box meshes,
#: tests/test_fem_fcm.py): h/sigma' = 4.0 / 3.0 / 2.4 / 2.0 give V errors 1.2% / 0.44% / 0.17% /
#: 0.12% and Omega errors 9.6% / 4.2% / 2.0% / 1.1%; at the limit 2.5 both are about 2% or less.
RESOLUTION_LIMIT = 2.5
#: Fraction of the monopole envelope mass outside the fluid above which a wall warning is issued.
WALL_MASS_LIMIT = 1e-3

_ADD, _INSERT = PETSc.InsertMode.ADD, PETSc.InsertMode.INSERT
_REVERSE, _FORWARD = PETSc.ScatterMode.REVERSE, PETSc.ScatterMode.FORWARD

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
        # the Galerkin P1 operator on the same mesh (``_p_multigrid``) with one GAMG V-cycle.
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


#: Drop the explicit zeros of the assembled velocity block (see ``drop_zeros``); False only to
#: measure what they cost (bench_fem_solver.py).
DROP_ZEROS = True


def drop_zeros(mat: PETSc.Mat, rtol: float = 1e-12) -> PETSc.Mat:
    """Copy of an assembled AIJ matrix without its (numerically) zero entries.

    The grad:grad velocity block of a blocked (bs = 3) space is stored with dense 3x3 node
    blocks although the components do not couple: about 73% of its entries are zeros on a P2
    box mesh, and every product and smoothing sweep would pay for them.  Entries below
    ``rtol`` times the largest magnitude of their row are dropped; the diagonal is kept.
    """
    (r0, r1) = mat.getOwnershipRange()
    indptr, cols, vals = mat.getValuesCSR()
    rows = np.repeat(np.arange(r0, r1), np.diff(indptr))
    scale = np.maximum.reduceat(np.abs(vals), indptr[:-1]) if vals.size else np.zeros(0)
    keep = (np.abs(vals) > rtol * np.repeat(scale, np.diff(indptr))) | (cols == rows)
    counts = np.add.reduceat(keep.astype(np.int64), indptr[:-1]) if vals.size else np.zeros(r1 - r0, np.int64)
    new_indptr = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
    out = PETSc.Mat().createAIJ(size=mat.getSizes(), csr=(new_indptr, cols[keep].astype(PETSc.IntType), vals[keep]),
                                comm=mat.getComm())
    out.assemble()
    return out


def _diagonal(sizes, diag: np.ndarray, comm) -> PETSc.Mat:
    """Square AIJ matrix with the owned diagonal ``diag`` and the row layout ``sizes`` (local, global)."""
    n = int(sizes[0])
    r0 = comm.exscan(n) or 0  # rows are owned in rank order, as PETSc lays them out
    indptr = np.arange(n + 1, dtype=PETSc.IntType)
    cols = np.arange(r0, r0 + n, dtype=PETSc.IntType)
    mat = PETSc.Mat().createAIJ(size=(sizes, sizes), csr=(indptr, cols, np.asarray(diag, dtype=float)), comm=comm)
    mat.assemble()
    return mat


@dataclass
class SolveStats:
    """Diagnostics of the last linear solve: Krylov iterations, relative residual, wall time (s)."""

    iterations: int = 0
    residual: float = 0.0
    seconds: float = 0.0


def periodic_maps(size: np.ndarray, axes: tuple[int, ...], tol: float):
    """Indicator/relation pairs of the corner-safe periodic constraints.

    One pair per non-empty subset S of the periodic ``axes``: the slaves are the dofs on the
    upper faces x_a = L_a of every a in S and on no other upper periodic face, mapped to
    x - sum_{a in S} L_a e_a, which lies on the origin side and is never a slave.
    """
    maps = []
    for r in range(1, len(axes) + 1):
        for subset in itertools.combinations(axes, r):
            others = tuple(a for a in axes if a not in subset)

            def indicator(x, subset=subset, others=others):
                on = np.ones(x.shape[1], dtype=bool)
                for a in subset:
                    on &= np.isclose(x[a], size[a], atol=tol)
                for a in others:
                    on &= ~np.isclose(x[a], size[a], atol=tol)
                return on

            def relation(x, subset=subset):
                y = np.array(x, copy=True)
                for a in subset:
                    y[a] -= size[a]
                return y

            maps.append((indicator, relation))
    return maps


class _Constraint:
    """A finalized dolfinx_mpc periodic constraint with the index arrays of K^T b."""

    def __init__(self, space: fem.FunctionSpace, maps, bcs):
        self.mpc = dolfinx_mpc.MultiPointConstraint(space)
        for indicator, relation in maps:
            self.mpc.create_periodic_constraint_geometrical(space, indicator, relation, bcs)
        self.mpc.finalize()
        self.space = self.mpc.function_space
        imap = self.space.dofmap.index_map
        self.bs = self.space.dofmap.index_map_bs
        self.n_owned = imap.size_local * self.bs
        self.n_local = (imap.size_local + imap.num_ghosts) * self.bs
        slaves = np.asarray(self.mpc.slaves, dtype=np.int64)
        self.owned_slaves = slaves[slaves < self.n_owned]
        masters = self.mpc.masters
        coeffs, coffs = self.mpc.coefficients()
        m_off = masters.offsets
        counts = m_off[self.owned_slaves + 1] - m_off[self.owned_slaves]
        take = np.concatenate([np.arange(m_off[s], m_off[s + 1]) for s in self.owned_slaves]) \
            if self.owned_slaves.size else np.zeros(0, dtype=np.int64)
        ctake = np.concatenate([np.arange(coffs[s], coffs[s + 1]) for s in self.owned_slaves]) \
            if self.owned_slaves.size else np.zeros(0, dtype=np.int64)
        self.k_slave = np.repeat(self.owned_slaves, counts)
        self.k_master = np.asarray(masters.array, dtype=np.int64)[take]
        self.k_coeff = np.asarray(coeffs)[ctake]

    def apply_transpose(self, vec: PETSc.Vec) -> None:
        """b <- K^T b for a vector holding per-process partial sums (owned and ghost entries)."""
        vec.ghostUpdate(addv=_ADD, mode=_REVERSE)
        with vec.localForm() as loc:
            a = loc.array
            a[self.n_owned:] = 0.0
            np.add.at(a, self.k_master, self.k_coeff * a[self.k_slave])
            a[self.owned_slaves] = 0.0
        vec.ghostUpdate(addv=_ADD, mode=_REVERSE)
        vec.ghostUpdate(addv=_INSERT, mode=_FORWARD)

    def _global(self, local: np.ndarray) -> np.ndarray:
        """Global unrolled indices of local unrolled indices (owned or ghost)."""
        imap = self.space.dofmap.index_map
        local = np.asarray(local, dtype=np.int64)
        blocks = imap.local_to_global((local // self.bs).astype(np.int32))
        return blocks.astype(np.int64) * self.bs + local % self.bs

    def prolongation(self) -> PETSc.Mat:
        """K: u_full = K u_reduced; identity on non-slaves, slave rows hold the master coefficients."""
        n_global = self.space.dofmap.index_map.size_global * self.bs
        rows = np.arange(self.n_owned, dtype=np.int64)
        counts = np.ones(self.n_owned, dtype=np.int64)
        is_slave = np.zeros(self.n_owned, dtype=bool)
        is_slave[self.owned_slaves] = True
        counts[self.owned_slaves] = 0
        np.add.at(counts, self.k_slave, 1)
        indptr = np.concatenate([[0], np.cumsum(counts)])
        cols = np.empty(indptr[-1], dtype=np.int64)
        vals = np.empty(indptr[-1])
        plain = rows[~is_slave]
        cols[indptr[plain]] = self._global(plain)
        vals[indptr[plain]] = 1.0
        # k_slave is sorted by slave (built slave by slave), so masters fill each slave row in order
        order = np.argsort(self.k_slave, kind="stable")
        ks, km, kc = self.k_slave[order], self.k_master[order], self.k_coeff[order]
        first = np.searchsorted(ks, ks, side="left")
        pos = indptr[ks] + (np.arange(ks.size) - first)
        cols[pos] = self._global(km)
        vals[pos] = kc
        k = PETSc.Mat().createAIJ(size=((self.n_owned, n_global), (self.n_owned, n_global)),
                                  csr=(indptr.astype(PETSc.IntType), cols.astype(PETSc.IntType), vals),
                                  comm=self.space.mesh.comm)
        k.assemble()
        return k

    def slave_diagonal(self, extra: np.ndarray | None = None) -> PETSc.Mat:
        """Diagonal matrix with 1 on owned slave rows (and on the local rows ``extra``), 0 elsewhere."""
        n_global = self.space.dofmap.index_map.size_global * self.bs
        diag = np.zeros(self.n_owned)
        diag[self.owned_slaves] = 1.0
        if extra is not None:
            diag[np.asarray(extra, dtype=np.int64)] = 1.0
        return _diagonal((self.n_owned, n_global), diag, self.space.mesh.comm)

    def owned_nonslave_ones(self) -> np.ndarray:
        """(n_owned,) 1 on owned dofs that are not slaves, 0 on slaves."""
        ones = np.ones(self.n_owned)
        ones[self.owned_slaves] = 0.0
        return ones


class FEMBackend:
    """Taylor-Hood FE Stokes solver of the FCM disturbance flow (``mobility.StokesBackend``).

    Args:
        kind: "periodic" (triply periodic box) or "couette" (walls at y = 0, Ly).
        size: (3,) box lengths (Lx, Ly, Lz).
        viscosity: fluid viscosity mu.
        cells: structured mesh cubes per axis (each split into 6 tetrahedra), unless ``mesh``.
        mesh: path to a gmsh .msh file of the same box (e.g. from meshes/couette_graded.py).
        degree: velocity degree (2: P2-P1, 3: P3-P2).
        linear: "fieldsplit" (MINRES, block preconditioner) or "lu" (MUMPS, factorised once).
        rtol: Krylov relative tolerance (fieldsplit).
        petsc_options: extra PETSc options (no prefix) overriding the defaults.
        truncation: envelope cutoff in units of sigma.
        quadrature_degree: quadrature degree of the envelopes; None picks it from h / sigma'.
        net_force: Couette convention for the net force along the walls (module docstring).
        comm: MPI communicator.
    """

    def __init__(
        self,
        kind: str,
        size,
        viscosity: float,
        cells: tuple[int, int, int] = (16, 16, 16),
        mesh: str | None = None,
        degree: int = 2,
        linear: str = "fieldsplit",
        rtol: float = 1e-8,
        petsc_options: dict | None = None,
        truncation: float = forcing.DEFAULT_TRUNCATION,
        quadrature_degree: int | None = None,
        net_force: str = "flux",
        comm: MPI.Comm = MPI.COMM_WORLD,
    ):
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        if linear not in LINEAR:
            raise ValueError(f"linear must be one of {LINEAR}, got {linear!r}")
        if net_force not in NET_FORCE:
            raise ValueError(f"net_force must be one of {NET_FORCE}, got {net_force!r}")
        if degree not in DEGREES:
            raise NotImplementedError(f"Taylor-Hood velocity degree must be one of {DEGREES}, got {degree}")
        t0 = time.perf_counter()
        self.kind, self.linear, self.degree = kind, linear, degree
        self.size = np.asarray(size, dtype=float).reshape(3)
        self.viscosity = float(viscosity)
        self.cells = tuple(int(c) for c in cells) if mesh is None else None
        self.mesh_path = None if mesh is None else str(mesh)
        self.rtol = float(rtol)
        self.truncation = float(truncation)
        self.quadrature_degree = quadrature_degree
        self.net_force = "removed" if kind == "periodic" else net_force
        self.comm = comm
        self.periodic_axes = (0, 1, 2) if kind == "periodic" else (0, 2)
        self.lengths = np.array([self.size[a] if a in self.periodic_axes else 0.0 for a in range(3)])

        self.msh = box_mesh(comm, self.size, self.cells) if mesh is None else read_gmsh(mesh, comm)
        self._check_domain()
        self._build_spaces()
        self._build_constraints()
        self._assemble()
        self._build_solver(petsc_options or {})
        self._build_quadrature()
        self._build_integration_vectors()
        self.stats = SolveStats()
        self.solves = 0
        self.solve_seconds = 0.0
        self._pairs_key = None
        self._last_quadrature_degree = None
        if self.kind == "couette" and self.net_force == "flux":
            self._build_flux_modes()
        self.setup_seconds = time.perf_counter() - t0
        log.info("FEM %s backend: %d dofs, setup %.2f s", kind, self.dofs, self.setup_seconds)

    # ------------------------------------------------------------------ setup
    def _check_domain(self) -> None:
        lo, hi = bounding_box(self.msh)
        ext = self.size.max()
        if np.any(np.abs(lo) > 1e-8 * ext) or np.any(np.abs(hi - self.size) > 1e-8 * ext):
            raise ValueError(f"mesh spans {lo} .. {hi}, expected [0, {self.size}]")
        self._tol = 1e-8 * ext

    def _build_spaces(self) -> None:
        cell = self.msh.ufl_cell()
        self.V = fem.FunctionSpace(self.msh, ufl.VectorElement("Lagrange", cell, self.degree))
        self.Q = fem.FunctionSpace(self.msh, ufl.FiniteElement("Lagrange", cell, self.degree - 1))
        self.bcs_v: list = []
        self.wall_blocks = np.zeros(0, dtype=np.int32)
        if self.kind == "couette":
            self.wall_blocks = self._wall_blocks(self.V)
            self.bcs_v.append(fem.dirichletbc(np.zeros(3, dtype=PETSc.ScalarType), self.wall_blocks, self.V))
        # LU fixes the gauge by pinning dofs at the centre of the box (never on a periodic face)
        self.pin_v = np.zeros(0, dtype=np.int32)
        self.pin_p = np.zeros(0, dtype=np.int32)
        self.bcs_pin_v, self.bcs_pin_p = [], []
        if self.linear == "lu":
            self.pin_p = self._nearest_owned_dof(self.Q, 0.5 * self.size)
            self.bcs_pin_p.append(fem.dirichletbc(PETSc.ScalarType(0), self.pin_p, self.Q))
            if self.kind == "periodic":
                self.pin_v = self._nearest_owned_dof(self.V, 0.5 * self.size)
                self.bcs_pin_v.append(fem.dirichletbc(np.zeros(3, dtype=PETSc.ScalarType), self.pin_v, self.V))

    def _wall_blocks(self, space: fem.FunctionSpace) -> np.ndarray:
        """Local block indices of the dofs of ``space`` on the Couette walls y = 0 and y = Ly."""
        ly, tol = self.size[1], self._tol
        return fem.locate_dofs_geometrical(
            space, lambda x: np.isclose(x[1], 0.0, atol=tol) | np.isclose(x[1], ly, atol=tol))

    def _nearest_owned_dof(self, space: fem.FunctionSpace, target: np.ndarray) -> np.ndarray:
        """Local block index of the dof node nearest to target, on every process that holds it.

        The node is chosen once across processes; processes that see it as a ghost must know
        it too, or their contributions to its column survive the Dirichlet pin.
        """
        n = space.dofmap.index_map.size_local
        x = space.tabulate_dof_coordinates()
        dist = np.linalg.norm(x[:n] - target, axis=1)
        i = int(np.argmin(dist)) if n else -1
        best = self.comm.allreduce((float(dist[i]) if n else np.inf, self.comm.rank), op=MPI.MINLOC)
        node = self.comm.bcast(x[i].copy() if best[1] == self.comm.rank else None, root=best[1])
        local = np.flatnonzero(np.all(np.abs(x - node) <= self._tol, axis=1))
        return local.astype(np.int32)

    def _build_constraints(self) -> None:
        maps = periodic_maps(self.size, self.periodic_axes, self._tol)
        self.cv = _Constraint(self.V, maps, self.bcs_v + self.bcs_pin_v)
        self.cp = _Constraint(self.Q, maps, self.bcs_pin_p)
        self.Vm, self.Qm = self.cv.space, self.cp.space
        if not np.array_equal(self.Vm.dofmap.list.array, self.V.dofmap.list.array):
            raise RuntimeError("dolfinx_mpc renumbered the velocity dofs; the envelope quadrature needs V's numbering")
        imv, imq = self.V.dofmap.index_map, self.Q.dofmap.index_map
        self.dofs = 3 * imv.size_global + imq.size_global

    def _forms(self):
        """Viscous block, pressure coupling and scaled pressure mass (preconditioner) forms."""
        u, v = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        p, q = ufl.TrialFunction(self.Q), ufl.TestFunction(self.Q)
        mu = fem.Constant(self.msh, PETSc.ScalarType(self.viscosity))
        dx = ufl.dx
        # mu grad:grad equals the symmetric-gradient form for div-free fields with no-slip or
        # periodic boundaries, and decouples the velocity components for the AMG.
        a00 = fem.form(mu * ufl.inner(ufl.grad(u), ufl.grad(v)) * dx)
        a01 = fem.form(-p * ufl.div(v) * dx)
        m11 = fem.form(p * q / mu * dx)
        return a00, a01, m11

    def _assemble(self) -> None:
        """Constrained blocks A = K^T B K of the plain assembled blocks B.

        K (a prolongation, ``_Constraint.prolongation``) maps the non-slave dofs to all dofs;
        slave rows and columns of K^T B K vanish and get a unit diagonal in the diagonal
        blocks (the pressure block is zero apart from those rows and the pinned dof).  We form
        the products with PETSc instead of dolfinx_mpc's matrix assembly, whose rectangular
        blocks came out wrong on gmsh meshes (A01 != A10^T, constant pressure not in the
        kernel), while its constraint data and vector assembly are right.
        """
        a00, a01, m11 = self._forms()
        bcs_u = self.bcs_v + self.bcs_pin_v
        ku, kp = self.cv.prolongation(), self.cp.prolongation()
        b00 = fem.petsc.assemble_matrix(a00, bcs=bcs_u)
        b00.assemble()
        a00_c = b00.PtAP(ku)
        a00_c.axpy(1.0, self.cv.slave_diagonal(), structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        if DROP_ZEROS:
            a00_c = drop_zeros(a00_c)
        if a00_c.getBlockSize() != 3:
            a00_c.setBlockSize(3)  # the AMG aggregates the three velocity components per node
        b01 = fem.petsc.assemble_matrix(a01, bcs=bcs_u + self.bcs_pin_p)
        b01.assemble()
        a01_c = ku.transposeMatMult(b01.matMult(kp))
        a10_c = PETSc.Mat()
        a01_c.transpose(a10_c)
        a11_c = self.cp.slave_diagonal(extra=self.pin_p[self.pin_p < self.cp.n_owned])
        self.A = PETSc.Mat().createNest([[a00_c, a01_c], [a10_c, a11_c]], comm=self.comm)
        self.A.assemble()
        self.P = None
        if self.linear == "fieldsplit":
            m = fem.petsc.assemble_matrix(m11, bcs=self.bcs_pin_p)
            m.assemble()
            p11 = m.PtAP(kp)
            p11.axpy(1.0, self.cp.slave_diagonal(), structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
            self.P = PETSc.Mat().createNest([[a00_c, None], [None, p11]], comm=self.comm)
            self.P.assemble()
        self._blocks = (a00_c, a01_c, a10_c, a11_c)
        self.uh = fem.Function(self.Vm, name="velocity")
        self.ph = fem.Function(self.Qm, name="pressure")
        self._bu = fem.Function(self.Vm)
        self._bp = fem.Function(self.Qm)
        # owned velocity entries whose right-hand side must vanish: walls and pins
        n_owned = self.V.dofmap.index_map.size_local
        zero_blocks = np.concatenate([self.wall_blocks[self.wall_blocks < n_owned],
                                      self.pin_v[self.pin_v < n_owned]]).astype(np.int64)
        self._zero_rows_u = (3 * zero_blocks[:, None] + np.arange(3)).reshape(-1)

    def _build_solver(self, user_options: dict) -> None:
        t0 = time.perf_counter()
        self.prefix = f"fcmfem_stokes_{id(self)}_"
        defaults = dict(DEFAULT_OPTIONS[self.linear])
        if str(user_options.get("fieldsplit_u_pc_type", "mg")) != "mg":
            # the multigrid defaults would configure a user's GAMG (itself a PCMG) as well
            defaults = {k: v for k, v in defaults.items()
                        if not k.startswith(("fieldsplit_u_pc_mg_", "fieldsplit_u_mg_"))}
        options = {**defaults, **user_options}
        if self.linear == "fieldsplit":
            options.setdefault("ksp_rtol", self.rtol)
        opts = PETSc.Options()
        for key, value in options.items():
            opts[self.prefix + key] = value
        self.options = options
        ksp = PETSc.KSP().create(self.comm)
        ksp.setOptionsPrefix(self.prefix)
        self.nullspace = None
        # Right-hand side and solution live in monolithic vectors laid out [u owned, p owned]
        # on each process, the row layout of the nest matrix and of its AIJ conversion.
        self._x_mono, self._b_mono = self.A.createVecs()
        if self.linear == "lu":
            self.A_mono = self.A.convert("aij")
            ksp.setOperators(self.A_mono)
        else:
            ksp.setOperators(self.A, self.P)
            pc = ksp.getPC()
            pc.setType("fieldsplit")
            isets = self.P.getNestISs()[0]
            pc.setFieldSplitIS(("u", isets[0]), ("p", isets[1]))
            self._set_nullspace()
        ksp.setFromOptions()
        if self.linear == "fieldsplit" and ksp.getPC().getType() == "fieldsplit":
            ksp.getPC().setUp()  # creates the split KSPs (their PCs are set up at ksp.setUp)
            pc_u = ksp.getPC().getFieldSplitSubKSP()[0].getPC()
            if pc_u.getType() == "mg":
                self._p_multigrid(pc_u)
        self.ksp = ksp
        self.convert_seconds = time.perf_counter() - t0
        t1 = time.perf_counter()
        ksp.setUp()
        if self.linear == "fieldsplit" and ksp.getPC().getType() == "fieldsplit":
            for sub in ksp.getPC().getFieldSplitSubKSP():
                sub.setUp()
        self.factor_seconds = time.perf_counter() - t1
        log.info("linear solver %s set up in %.2f s", self.linear, self.factor_seconds)

    def _p_multigrid(self, pc: PETSc.PC) -> None:
        """Make a PCMG of ``pc_mg_levels`` = 2 a P2 -> P1 multigrid on the velocity block.

        Interpolation P = D_f I K_1 D_c: I interpolates vector P1 into P2 on the same mesh
        (exact, P1 is a subspace), K_1 is the P1 periodic prolongation, D_f / D_c zero the
        fine / coarse slave and wall dofs.  The coarse operator is the Galerkin product
        P^T A_uu P (the P1 viscous operator with the same constraints), with unit diagonal on
        the coarse dofs P leaves out, so that the coarse AMG sees a regular matrix.
        """
        if pc.getMGLevels() != 2:
            raise ValueError("the velocity multigrid is two-level (P2 -> P1): set fieldsplit_u_pc_mg_levels = 2")
        import dolfinx.cpp.fem.petsc as cpp_petsc

        cell = self.msh.ufl_cell()
        v1 = fem.FunctionSpace(self.msh, ufl.VectorElement("Lagrange", cell, 1))
        c1 = _Constraint(v1, periodic_maps(self.size, self.periodic_axes, self._tol), [])
        interp = cpp_petsc.interpolation_matrix(v1._cpp_object, self.V._cpp_object)
        interp.assemble()
        prolong = interp.matMult(c1.prolongation())
        fine_free = self.cv.owned_nonslave_ones().reshape(-1, 3)
        n_fine = self.V.dofmap.index_map.size_local
        fine_free[self.wall_blocks[self.wall_blocks < n_fine]] = 0.0
        coarse_free = c1.owned_nonslave_ones().reshape(-1, 3)
        if self.kind == "couette":
            walls = self._wall_blocks(v1)
            coarse_free[walls[walls < v1.dofmap.index_map.size_local]] = 0.0
        coarse_vec, fine_vec = prolong.createVecs()
        fine_vec.array[:] = fine_free.reshape(-1)
        coarse_vec.array[:] = coarse_free.reshape(-1)
        prolong.diagonalScale(fine_vec, coarse_vec)
        prolong = drop_zeros(prolong)
        coarse = self._blocks[0].PtAP(prolong)
        coarse.axpy(1.0, _diagonal(prolong.getSizes()[1], 1.0 - coarse_free.reshape(-1), self.comm),
                    structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        coarse = drop_zeros(coarse)
        coarse.setBlockSize(3)
        pc.setMGInterpolation(1, prolong)
        pc.getMGCoarseSolve().setOperators(coarse)
        self._mg = (prolong, coarse)

    def _mono_vector(self, u_owned: np.ndarray | None, p_owned: np.ndarray | None) -> PETSc.Vec:
        """A monolithic vector [u owned, p owned] (None: zeros)."""
        vec = self._b_mono.duplicate()
        nu = self.cv.n_owned
        vec.array[:nu] = 0.0 if u_owned is None else u_owned
        vec.array[nu:] = 0.0 if p_owned is None else p_owned
        return vec

    def _set_nullspace(self) -> None:
        """Constant pressure (and, periodic, constant velocities), zero on slave dofs."""
        vecs = []
        ones_u = self.cv.owned_nonslave_ones().reshape(-1, 3)
        if self.kind == "periodic":
            for k in range(3):
                u = np.zeros_like(ones_u)
                u[:, k] = ones_u[:, k]
                vecs.append(self._mono_vector(u.reshape(-1), None))
        vecs.append(self._mono_vector(None, self.cp.owned_nonslave_ones()))
        for v in vecs:
            v.normalize()
        self.nullspace = PETSc.NullSpace().create(vectors=vecs, comm=self.comm)
        self._nullspace_vectors = vecs
        if not self.nullspace.test(self.A):
            log.warning("the Stokes nullspace does not annihilate the assembled operator")
        self.A.setNullSpace(self.nullspace)

    def _build_quadrature(self) -> None:
        tdim = 3
        n_owned = self.msh.topology.index_map(tdim).size_local
        gdofs = self.msh.geometry.dofmap.array.reshape(-1, 4)[:n_owned]
        vertices = self.msh.geometry.x[gdofs]
        cell_dofs = self.V.dofmap.list.array.reshape(-1, self.V.dofmap.dof_layout.num_dofs)[:n_owned]
        self.quad = EnvelopeQuadrature(vertices, cell_dofs, self.lengths, self.degree)
        self.n_blocks = self.Vm.dofmap.index_map.size_local + self.Vm.dofmap.index_map.num_ghosts

    def _build_integration_vectors(self) -> None:
        """w_i = int phi_i dx for velocity and pressure, full (no constraint) and reduced (K^T w)."""
        v, q = ufl.TestFunction(self.V), ufl.TestFunction(self.Q)
        one3 = fem.Constant(self.msh, PETSc.ScalarType((1.0, 1.0, 1.0)))
        one = fem.Constant(self.msh, PETSc.ScalarType(1.0))
        lv, lq = fem.form(ufl.inner(one3, v) * ufl.dx), fem.form(one * q * ufl.dx)

        def owned(vec, n):
            vec.ghostUpdate(addv=_ADD, mode=_REVERSE)
            return vec.array[:n].copy()

        self.w_u = owned(fem.petsc.assemble_vector(lv), self.cv.n_owned).reshape(-1, 3)
        self.w_p = owned(fem.petsc.assemble_vector(lq), self.cp.n_owned)
        self.w_u_red = owned(dolfinx_mpc.assemble_vector(lv, self.cv.mpc), self.cv.n_owned).reshape(-1, 3)
        self.volume = self.comm.allreduce(float(self.w_p.sum()), op=MPI.SUM)

    def _build_flux_modes(self) -> None:
        """Responses u_l to a unit uniform force density along x and z, and their flux matrix."""
        self._flux_axes = (0, 2)
        self._flux_modes = []
        for axis in self._flux_axes:
            rhs = np.zeros_like(self.w_u_red)
            rhs[:, axis] = self.w_u_red[:, axis]
            self._solve_owned_rhs(rhs.reshape(-1))
            self._flux_modes.append((self._local(self.uh).copy(), self._local(self.ph).copy()))
        m = np.array([[self._flux(mode[0], k) for mode in self._flux_modes] for k in self._flux_axes])
        self._flux_matrix = m
        self.solves = 0
        self.solve_seconds = 0.0

    # ------------------------------------------------------------------ linear algebra
    @staticmethod
    def _local(f: fem.Function) -> np.ndarray:
        """Writable view of a Function's local (owned + ghost) dof values."""
        return f.x.array

    def _solve_owned_rhs(self, b_owned: np.ndarray, bp_owned: np.ndarray | None = None) -> None:
        """Solve with reduced right-hand sides (owned entries, K^T applied) for u and p (default 0).

        The solution, slaves back-substituted, is left in ``self.uh`` and ``self.ph``.
        """
        t0 = time.perf_counter()
        b = b_owned.copy()
        b[self._zero_rows_u] = 0.0
        bp = np.zeros(self.cp.n_owned) if bp_owned is None else bp_owned.copy()
        bp[self.pin_p[self.pin_p < self.cp.n_owned]] = 0.0
        nu = self.cv.n_owned
        self._b_mono.array[:nu] = b
        self._b_mono.array[nu:] = bp
        if self.nullspace is not None:
            self.nullspace.remove(self._b_mono)
        self.ksp.solve(self._b_mono, self._x_mono)
        self.uh.vector.array[:nu] = self._x_mono.array[:nu]
        self.ph.vector.array[:] = self._x_mono.array[nu:]
        residual = self._true_residual()
        reason = self.ksp.getConvergedReason()
        if reason < 0:
            log.warning("Stokes solve diverged (PETSc reason %d) after %d iterations", reason,
                        self.ksp.getIterationNumber())
        for f, c in ((self.uh, self.cv), (self.ph, self.cp)):
            f.vector.ghostUpdate(addv=_INSERT, mode=_FORWARD)  # masters may be ghosts
            c.mpc.backsubstitution(f.vector)
        self.stats = SolveStats(self.ksp.getIterationNumber(), float(residual), time.perf_counter() - t0)
        self.solves += 1
        self.solve_seconds += self.stats.seconds

    def _true_residual(self) -> float:
        """|b - A x| / |b| of the last solve (the reduced system, before back-substitution)."""
        bnorm = self._b_mono.norm()
        if bnorm == 0.0:
            return 0.0
        r = self._b_mono.duplicate()
        self.A.mult(self._x_mono, r)
        r.aypx(-1.0, self._b_mono)
        if self.nullspace is not None:
            self.nullspace.remove(r)
        return r.norm() / bnorm

    def _flux(self, u_local: np.ndarray, axis: int) -> float:
        """int u_axis dx of a full local velocity array."""
        u = u_local[: self.cv.n_owned].reshape(-1, 3)
        return self.comm.allreduce(float(u[:, axis] @ self.w_u[:, axis]), op=MPI.SUM)

    def _fix_gauge(self) -> None:
        """Periodic: zero mean velocity and pressure.  Couette "flux": zero net flow rate."""
        u, p = self._local(self.uh), self._local(self.ph)
        if self.kind == "periodic":
            mean = np.array([self._flux(u, k) for k in range(3)]) / self.volume
            u.reshape(-1, 3)[:] -= mean
            p -= self.comm.allreduce(float(p[: self.cp.n_owned] @ self.w_p), op=MPI.SUM) / self.volume
        elif self.net_force == "flux":
            flux = np.array([self._flux(u, k) for k in self._flux_axes])
            g = np.linalg.solve(self._flux_matrix, flux)
            for gl, (ul, pl) in zip(g, self._flux_modes):
                u -= gl * ul
                p -= gl * pl

    # ------------------------------------------------------------------ FCM interface
    def _pairs(self, positions: np.ndarray, radii: np.ndarray):
        key = (positions.tobytes(), radii.tobytes())
        if key != self._pairs_key:
            env = forcing.Envelopes.from_radii(radii, self.truncation)
            cand = self.quad.touched_cells(positions, env)
            degree = self.quadrature_degree
            if degree is None:
                touched = np.unique(np.concatenate(cand)) if cand else np.zeros(0, dtype=np.int64)
                h_loc = float(self.quad.max_edge[touched].max()) if touched.size else 0.0
                h = self.comm.allreduce(h_loc, op=MPI.MAX)
                degree = automatic_degree(h, float(env.sigma_dipole.min()), self.degree)
            self._pairs_cache = (env, self.quad.pairs(positions, env, degree, cand))
            self._pairs_key = key
            self._last_quadrature_degree = degree
        return self._pairs_cache

    def solve(
        self,
        positions: np.ndarray,
        radii: np.ndarray,
        force: np.ndarray | None,
        dipole: np.ndarray | None,
        want_strain: bool = True,
    ) -> forcing.Moments:
        """Spread (F, G) of particles at ``positions`` (N,3), solve, filter the disturbance u'.

        Returns V (N,3), Omega (N,3) and E (N,3,3) of u' (eqs 2-13, 2-14, 2-11), summed over
        processes; the background flow is not included.
        """
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        n = positions.shape[0]
        radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,)).copy()
        self._check_positions(positions)
        env, pairs = self._pairs(positions, radii)
        force = None if force is None else np.asarray(force, dtype=float).reshape(n, 3)
        dipole = None if dipole is None else np.asarray(dipole, dtype=float).reshape(n, 3, 3)
        b_blocks, total_local = self.quad.spread(pairs, env, force, dipole, self.n_blocks)
        net = np.empty(3)
        self.comm.Allreduce(total_local, net, op=MPI.SUM)
        self._bu.x.array[:] = b_blocks.reshape(-1)
        self.cv.apply_transpose(self._bu.vector)
        b = self._bu.vector.array[: self.cv.n_owned].copy()
        if self.net_force in ("removed", "balanced"):
            b -= (self.w_u_red * (net / self.volume)).reshape(-1)
        self._solve_owned_rhs(b)
        self._fix_gauge()
        mom = self.quad.filter(pairs, env, self._local(self.uh).reshape(-1, 3), want_strain=True)
        return self._allreduce_moments(mom, want_strain)

    def _allreduce_moments(self, mom: forcing.Moments, want_strain: bool) -> forcing.Moments:
        out = []
        for arr in (mom.velocity, mom.angular_velocity, mom.strain):
            tot = np.empty_like(arr)
            self.comm.Allreduce(np.ascontiguousarray(arr), tot, op=MPI.SUM)
            out.append(tot)
        return forcing.Moments(out[0], out[1], out[2] if want_strain else None)

    def _check_positions(self, positions: np.ndarray) -> None:
        if self.kind == "couette" and np.any((positions[:, 1] < 0) | (positions[:, 1] > self.size[1])):
            raise ValueError("a particle centre lies outside the Couette gap 0 <= y <= Ly")

    def solve_moving_walls(self, shear_rate: float) -> None:
        """Solve the particle-free total Couette flow with walls moving at -/+ shear_rate Ly/2.

        The wall data are lifted by a field that is non-zero only on wall dofs, so the
        interior linear profile u = shear_rate (y - Ly/2) e_x must come out of the solve (P2
        contains it exactly).  The result becomes the last field (``sample_velocity``).
        """
        if self.kind != "couette":
            raise ValueError("moving walls need kind='couette'")
        lift = fem.Function(self.Vm)
        x = self.Vm.tabulate_dof_coordinates()[self.wall_blocks]
        lift.x.array.reshape(-1, 3)[self.wall_blocks, 0] = shear_rate * (x[:, 1] - 0.5 * self.size[1])
        v, q = ufl.TestFunction(self.V), ufl.TestFunction(self.Q)
        mu = fem.Constant(self.msh, PETSc.ScalarType(self.viscosity))
        # right-hand side -A [lift; 0] of the correction, which vanishes on the walls
        lu = fem.form(-mu * ufl.inner(ufl.grad(lift), ufl.grad(v)) * ufl.dx)
        lp = fem.form(q * ufl.div(lift) * ufl.dx)
        bu = dolfinx_mpc.assemble_vector(lu, self.cv.mpc)
        bu.ghostUpdate(addv=_ADD, mode=_REVERSE)
        bp = dolfinx_mpc.assemble_vector(lp, self.cp.mpc)
        bp.ghostUpdate(addv=_ADD, mode=_REVERSE)
        self._solve_owned_rhs(bu.array[: self.cv.n_owned].copy(), bp.array[: self.cp.n_owned].copy())
        self._local(self.uh)[:] += lift.x.array

    # ------------------------------------------------------------------ diagnostics and output
    def mesh_size(self) -> float:
        """h: the longest cell edge of the mesh."""
        h = float(self.quad.max_edge.max()) if self.quad.max_edge.size else 0.0
        return self.comm.allreduce(h, op=MPI.MAX)

    def close(self) -> None:
        """Destroy the PETSc solver and matrices now, on every process together.

        PETSc destruction is collective; left to Python's garbage collector it may happen at
        different points on different processes and mismatch their messages (seen as
        MPI_ERR_TRUNCATE when a script builds several backends under mpirun).
        """
        objs = [getattr(self, "ksp", None), getattr(self, "A", None), getattr(self, "P", None),
                getattr(self, "A_mono", None), *getattr(self, "_blocks", ()), *getattr(self, "_mg", ())]
        for obj in objs:
            if obj is not None:
                obj.destroy()
        self.ksp = self.A = self.P = self.A_mono = None
        self._blocks, self._mg = (), ()

    def report(self) -> dict:
        """Solver description for results.json."""
        out = {
            "backend": "fem",
            "kind": self.kind,
            "dofs": int(self.dofs),
            "degree": self.degree,
            "elements": f"P{self.degree}-P{self.degree - 1}",
            "linear": self.linear,
            "iterations": int(self.stats.iterations),
            "residual": float(self.stats.residual),
            "setup_s": float(self.setup_seconds),
            "solve_s": float(self.stats.seconds),
            "solves": int(self.solves),
            "solve_s_total": float(self.solve_seconds),
            "mesh_size": self.mesh_size(),
            "quadrature_degree": self._last_quadrature_degree,
            "net_force": self.net_force,
            "net_force_convention": _NET_FORCE_TEXT[self.net_force],
            "processes": self.comm.size,
        }
        if self.cells is not None:
            out["cells"] = list(self.cells)
        else:
            out["mesh"] = self.mesh_path
        return out

    def warnings(self, positions: np.ndarray, radii: np.ndarray) -> list[str]:
        """Resolution and wall warnings for particles at positions (N,3) with radii (N,).

        Resolution: the longest edge h of the cells within one sigma of a centre must not
        exceed RESOLUTION_LIMIT * sigma' (see its comment for the measured error).  Couette:
        the fraction of the monopole envelope's mass inside 0 <= y <= Ly is reported when more
        than WALL_MASS_LIMIT of it lies beyond a wall (that part is cut off, not spread).
        """
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        n = positions.shape[0]
        radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,))
        env = forcing.Envelopes.from_radii(radii, self.truncation)
        out = []
        for i in range(n):
            cells = self.quad.candidate_cells(positions[i], float(env.sigma[i]))
            h_loc = float(self.quad.max_edge[cells].max()) if cells.size else 0.0
            h = self.comm.allreduce(h_loc, op=MPI.MAX)
            if h > RESOLUTION_LIMIT * env.sigma_dipole[i]:
                out.append(f"particle {i}: mesh under-resolves the envelopes: local cell edge h = {h:.3g} > "
                           f"{RESOLUTION_LIMIT} sigma' = {RESOLUTION_LIMIT * env.sigma_dipole[i]:.3g} "
                           f"(sigma = {env.sigma[i]:.3g}, h/sigma = {h / env.sigma[i]:.2f})")
        if self.kind == "couette":
            ly = self.size[1]
            for i in range(n):
                inside = wall_mass_fraction(positions[i, 1], ly, float(env.sigma[i]))
                if 1.0 - inside > WALL_MASS_LIMIT:
                    inside_d = wall_mass_fraction(positions[i, 1], ly, float(env.sigma_dipole[i]))
                    out.append(f"particle {i}: a wall cuts its envelope: {inside:.4f} of the monopole and "
                               f"{inside_d:.4f} of the dipole envelope mass lie inside the fluid")
        return out

    def sample_velocity(self, points: np.ndarray) -> np.ndarray:
        """Last computed velocity field at points (M,3): (M,3); NaN outside the mesh."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        cell, xi = self.quad.locate(points)
        found = cell >= 0
        val = np.zeros((points.shape[0], 3))
        if np.any(found):
            val[found] = self.quad.evaluate_at(cell[found], xi[found], self._local(self.uh).reshape(-1, 3))
        count = found.astype(float)
        tot, cnt = np.empty_like(val), np.empty_like(count)
        self.comm.Allreduce(val, tot, op=MPI.SUM)
        self.comm.Allreduce(count, cnt, op=MPI.SUM)
        with np.errstate(invalid="ignore", divide="ignore"):
            return tot / cnt[:, None]

    def write_fields(self, path: str | Path) -> None:
        """Write the last velocity and pressure (interpolated to P1) to an XDMF file for ParaView."""
        path = Path(path)
        v1 = fem.FunctionSpace(self.msh, ufl.VectorElement("Lagrange", self.msh.ufl_cell(), 1))
        u1 = fem.Function(v1, name="velocity")
        u1.interpolate(self.uh)
        # XDMF wants the mesh's degree, P1 (for P2-P1 the pressure's interpolation is a copy)
        q1 = fem.FunctionSpace(self.msh, ufl.FiniteElement("Lagrange", self.msh.ufl_cell(), 1))
        p = fem.Function(q1, name="pressure")
        p.interpolate(self.ph)
        with io.XDMFFile(self.comm, str(path), "w") as xdmf:
            xdmf.write_mesh(self.msh)
            xdmf.write_function(u1)
            xdmf.write_function(p)


_NET_FORCE_TEXT = {
    "removed": "periodic: mean force density removed (k = 0), velocity gauge of zero mean fluid velocity",
    "flux": "couette: uniform mean pressure gradient keeps the net flow rate along x and z zero",
    "balanced": "couette: mean force density removed (pressure gradient balancing the net force)",
    "walls": "couette: walls carry the net force (a mean channel flow develops)",
}


def wall_mass_fraction(y: float, ly: float, sigma: float) -> float:
    """Mass of a Gaussian of width sigma centred at height y that lies in 0 <= y <= ly."""
    s = np.sqrt(2.0) * sigma
    return float(0.5 * (erf((ly - y) / s) + erf(y / s)))
