"""Periodic constraints of the FE spaces and the PETSc matrix helpers that build on them.

Periodicity is imposed with dolfinx_mpc constraints, one for each non-empty set of periodic
axes (faces, edges, corner: seven for the triply periodic box, three for Couette), each slave
mapped straight onto a master on the origin side: a single constraint per axis gives wrong
values on edges and corners (measured; docs/fem.md).  The forcing right-hand side is assembled
by our own quadrature (``quadrature.py``), so the constraint is applied to it by hand: slave
contributions are added to their masters (b <- K^T b, ``PeriodicConstraint.apply_transpose``),
and after the solve the slave values are back-substituted (u = K u_reduced).  Filtering at the
same quadrature points is then the exact transpose of spreading, and the mobility matrix is
symmetric.  The operator blocks are formed the same way, K^T B K with PETSc products of the
plain DOLFINx matrices and the prolongation K (``PeriodicConstraint.prolongation``).
"""

from __future__ import annotations

import itertools

import numpy as np
from petsc4py import PETSc

import dolfinx_mpc
from dolfinx import fem

_ADD, _INSERT = PETSc.InsertMode.ADD, PETSc.InsertMode.INSERT
_REVERSE, _FORWARD = PETSc.ScatterMode.REVERSE, PETSc.ScatterMode.FORWARD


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


def diagonal_matrix(sizes, diag: np.ndarray, comm) -> PETSc.Mat:
    """Square AIJ matrix with the owned diagonal ``diag`` and the row layout ``sizes`` (local, global)."""
    n = int(sizes[0])
    r0 = comm.exscan(n) or 0  # rows are owned in rank order, as PETSc lays them out
    indptr = np.arange(n + 1, dtype=PETSc.IntType)
    cols = np.arange(r0, r0 + n, dtype=PETSc.IntType)
    mat = PETSc.Mat().createAIJ(size=(sizes, sizes), csr=(indptr, cols, np.asarray(diag, dtype=float)), comm=comm)
    mat.assemble()
    return mat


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


class PeriodicConstraint:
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
        return diagonal_matrix((self.n_owned, n_global), diag, self.space.mesh.comm)

    def owned_nonslave_ones(self) -> np.ndarray:
        """(n_owned,) 1 on owned dofs that are not slaves, 0 on slaves."""
        ones = np.ones(self.n_owned)
        ones[self.owned_slaves] = 0.0
        return ones
