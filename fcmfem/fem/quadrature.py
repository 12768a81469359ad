"""Quadrature of the FCM envelopes on the cells of a tetrahedral mesh.

Spreading (the right-hand side of the Stokes problem, thesis eq 2-9) and filtering (eqs 2-13,
2-14, 2-11) are both evaluated on one set of quadrature points x_q with weights w_q:

    b_{i,k} = sum_q w_q f_k(x_q) phi_i(x_q),        u(x_q) = sum_i phi_i(x_q) u_i,

with f from :func:`forcing.spread` and the moments from :func:`forcing.filter_points`.  The
two operators are transposes of each other, so the FCM mobility built from them is symmetric.

Only the cells an envelope reaches are visited: the cell midpoints sit in a k-d tree (toroidal
along the periodic axes), a particle's candidate cells are those whose midpoint lies within the
envelope cutoff plus the largest cell circumradius, and quadrature pairs beyond the cutoff are
dropped.  Periodic axes use displacements to every image of the particle within the cutoff, so
an envelope near a face wraps through it (and envelopes wider than half the box still see both
images).

This module needs numpy, scipy and basix (for the reference element and quadrature rule); it
works on plain arrays and never touches DOLFINx objects, which stay in ``operator.py`` and
``backend.py``.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import dataclass

import basix
import numpy as np
from mpi4py import MPI
import scipy.sparse
from scipy.spatial import cKDTree

from .. import forcing
from .stencil_kernels import slot_stencils

log = logging.getLogger(__name__)

#: Smallest and largest automatic quadrature degree (Xiao-Gimbutas rules on tetrahedra).
MIN_DEGREE, MAX_DEGREE = 4, 12


def automatic_degree(h: float, sigma_dipole: float, element_degree: int = 2) -> int:
    """Quadrature degree that resolves the narrowest envelope on cells of edge length h.

    Measured on structured box meshes (envelope mass and second moment of Delta' at random
    centres): h/sigma' = 4 needs degree 8 for 2e-5, h/sigma' = 3 degree 6 for 2e-5 and
    degree 8 for 3e-7, h/sigma' = 2 degree 4 for 7e-8.  p = 2 + 2 ceil(h / sigma') keeps
    one degree in hand (the integrands are Gaussians times P2 basis functions, locally less
    smooth than the total mass), within [MIN_DEGREE, MAX_DEGREE]; higher-degree bases add
    their extra polynomial degree.
    """
    p = 2 + 2 * int(np.ceil(h / sigma_dipole)) + max(element_degree - 2, 0)
    return int(min(max(p, MIN_DEGREE), MAX_DEGREE))


@dataclass(frozen=True)
class ReferenceRule:
    """Quadrature rule and Lagrange basis on the reference tetrahedron.

    Attributes:
        points: (Q,3) reference quadrature points.
        weights: (Q,) weights (they sum to the reference volume 1/6).
        basis: (Q,D) scalar basis functions phi_i at the points, D the dofs per cell.
        degree: quadrature degree.
    """

    points: np.ndarray
    weights: np.ndarray
    basis: np.ndarray
    degree: int

    @classmethod
    def create(cls, element_degree: int, quadrature_degree: int) -> "ReferenceRule":
        pts, wts = basix.make_quadrature(basix.CellType.tetrahedron, quadrature_degree)
        tab = lagrange_element(element_degree).tabulate(0, pts)[0, :, :, 0]
        return cls(pts, wts, tab, quadrature_degree)


def lagrange_element(degree: int):
    """The basix Lagrange element DOLFINx 0.5 builds for ``ufl.FiniteElement("Lagrange", tet, degree)``.

    Degrees 1 and 2 have at most one dof per edge and none on faces.  From degree 3 on, the
    edge and face dofs depend on the cell's orientation, but for Lagrange elements DOLFINx
    bakes those permutations into the dofmap (``needs_dof_transformations`` is False), so the
    reference tabulation holds on every cell with the dofmap's numbering
    (tests/test_fem_stokes.py checks spreading against DOLFINx's own assembly for P2 and P3).
    """
    if degree not in (1, 2, 3):
        raise NotImplementedError("envelope quadrature supports Lagrange degrees 1-3 (Taylor-Hood P2-P1, P3-P2)")
    return basix.create_element(basix.ElementFamily.P, basix.CellType.tetrahedron, degree,
                                basix.LagrangeVariant.gll_warped)


@dataclass
class PairSet:
    """Quadrature point / particle-image pairs inside the envelope cutoffs.

    Attributes:
        rule: the reference rule the points come from.
        cells: (U,) local indices (into the mesh's owned cells) of the cells touched.
        point: (P,) flat index c*Q + q of each pair's point, c indexing ``cells``.
        particle: (P,) particle index of each pair.
        d: (P,3) displacement x_q - (Y_n + image shift).
        weight: (P,) quadrature weight w_q |det J| of the pair's point.
        point_weight: (U*Q,) weight of every point of the touched cells.
        kernels: Delta and grad Delta' at each pair (``forcing.envelope_kernels``), evaluated
            once and reused by every spreading and filtering with these pairs.
        slot: (P,) the (particle, cell) slot of each pair; a particle's candidate cells each
            have one slot, images of a point share their point's slot.
        slot_cell: (K,) index into ``cells`` of each slot; slot_particle: (K,) its particle.
    """

    rule: ReferenceRule
    cells: np.ndarray
    point: np.ndarray
    particle: np.ndarray
    d: np.ndarray
    weight: np.ndarray
    point_weight: np.ndarray
    kernels: tuple[np.ndarray, np.ndarray]
    slot: np.ndarray
    slot_cell: np.ndarray
    slot_particle: np.ndarray


@dataclass
class DofStencil:
    """Spreading and filtering of one configuration as sparse matrices on the velocity blocks.

    Spreading (eq 2-9) and filtering (eqs 2-11, 2-13, 2-14) are linear in the particle moments
    and in the velocity dofs, so the quadrature sums over points collapse, once per
    configuration, into (N, ndofs) matrices:

        mono[n, i]    = sum_q w_q Delta_n(x_q) phi_i(x_q),
        grad[j][n, i] = sum_q w_q d_j Delta'_n(x_q) phi_i(x_q),

    and every solve of the configuration then costs sparse products over the dofs the
    envelopes touch, not over their quadrature points.  Filtering is the transpose of
    spreading by construction (the mobility matrix stays symmetric).

    Attributes:
        mono: (N, ndofs) CSR; grad: three (N, ndofs) CSR, one per derivative direction j.
        mono_total: (N,) sum_q w_q Delta_n; grad_total: (N,3) sum_q w_q grad Delta'_n
            (this process's points), which give the discrete net force.
    """

    mono: object
    grad: tuple
    mono_total: np.ndarray
    grad_total: np.ndarray

    @property
    def entries(self) -> int:
        """Stored (particle, dof) entries per matrix."""
        return int(self.mono.nnz)


class EnvelopeQuadrature:
    """Spreading and filtering of Gaussian envelopes on a set of affine tetrahedra.

    Args:
        vertices: (C,4,3) vertex coordinates of the cells this process integrates over (its
            owned cells, so that every quadrature point is counted once across processes).
        cell_dofs: (C,D) block indices of the scalar Lagrange dofs of each cell, in the
            reference element's order.
        lengths: (3,) period along each axis, 0 for a non-periodic axis.
        element_degree: Lagrange degree of the velocity.
    """

    def __init__(self, vertices: np.ndarray, cell_dofs: np.ndarray, lengths: np.ndarray,
                 element_degree: int):
        self.vertices = np.ascontiguousarray(vertices, dtype=float)
        self.cell_dofs = np.ascontiguousarray(cell_dofs, dtype=np.int64)
        self.lengths = np.asarray(lengths, dtype=float)
        self.element_degree = element_degree
        self._element = lagrange_element(element_degree)
        self._rules: dict[int, ReferenceRule] = {}
        self.jacobian = np.swapaxes(self.vertices[:, 1:, :] - self.vertices[:, :1, :], 1, 2)  # (C,3,3)
        self.volume = np.abs(np.linalg.det(self.jacobian)) if len(self.vertices) else np.zeros(0)
        self.midpoint = self.vertices.mean(axis=1)
        # each cell's radius about its midpoint, and the largest (the k-d tree's search margin)
        self.cell_radius = np.linalg.norm(self.vertices - self.midpoint[:, None, :], axis=2).max(axis=1) \
            if len(self.vertices) else np.zeros(0)
        self.circumradius = float(self.cell_radius.max()) if len(self.vertices) else 0.0
        edges = [self.vertices[:, i] - self.vertices[:, j] for i, j in itertools.combinations(range(4), 2)]
        self.max_edge = np.max(np.linalg.norm(np.stack(edges, axis=1), axis=2), axis=1) if len(self.vertices) \
            else np.zeros(0)
        self._tree = self._build_tree()

    def rule(self, quadrature_degree: int) -> ReferenceRule:
        """The reference rule of a given degree (cached)."""
        if quadrature_degree not in self._rules:
            self._rules[quadrature_degree] = ReferenceRule.create(self.element_degree, quadrature_degree)
        return self._rules[quadrature_degree]

    # ------------------------------------------------------------------ geometry
    def _box(self) -> np.ndarray:
        """k-d tree box: the period on periodic axes, a box far larger than the mesh elsewhere."""
        extent = np.ptp(self.vertices.reshape(-1, 3), axis=0) if len(self.vertices) else np.ones(3)
        far = 1e3 * (np.max(extent) + np.max(self.lengths) + 1.0)
        return np.where(self.lengths > 0, self.lengths, far)

    def _wrap(self, x: np.ndarray) -> np.ndarray:
        per = self.lengths > 0
        y = np.array(x, dtype=float, copy=True)
        y[..., per] = np.mod(y[..., per], self.lengths[per])
        # mod can return exactly L for tiny negative inputs; the tree needs [0, L)
        y[..., per] = np.where(y[..., per] >= self.lengths[per], 0.0, y[..., per])
        return y

    def _build_tree(self):
        if len(self.midpoint) == 0:
            return None
        box = self._box()
        shift = np.where(self.lengths > 0, 0.0, box / 2 - self.midpoint.mean(axis=0))
        self._tree_shift = shift
        return cKDTree(self._wrap(self.midpoint) + shift, boxsize=box)

    def candidate_cells(self, centre: np.ndarray, radius: float) -> np.ndarray:
        """Owned cells some point of which may lie within ``radius`` of ``centre`` (any image).

        The tree search reaches ``radius`` plus the largest cell radius; each candidate is then
        kept only if its midpoint lies within ``radius`` plus its own radius, so that on a graded
        mesh the large bulk cells near a small-celled sphere do not count as touched (they set
        the resolution warning's h and the quadrature degree).
        """
        if self._tree is None:
            return np.zeros(0, dtype=np.int64)
        q = self._wrap(centre) + self._tree_shift
        cells = np.asarray(self._tree.query_ball_point(q, radius + self.circumradius), dtype=np.int64)
        d = self._wrap(self.midpoint[cells]) + self._tree_shift - q
        per = self.lengths > 0
        d[:, per] -= self.lengths[per] * np.round(d[:, per] / self.lengths[per])
        return cells[np.einsum("ij,ij->i", d, d) <= (radius + self.cell_radius[cells]) ** 2]

    def touched_cells(self, positions: np.ndarray, env: forcing.Envelopes) -> list[np.ndarray]:
        """Candidate cells of every particle's envelope: a list of N index arrays."""
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        return [self.candidate_cells(y, rc) for y, rc in zip(positions, env.cutoff)]

    def physical_points(self, cells: np.ndarray, rule: ReferenceRule) -> np.ndarray:
        """Quadrature points of ``cells``: (len(cells), Q, 3)."""
        v0 = self.vertices[cells, 0, :]
        # one (3C,3) x (3,Q) product: einsum's loop is ~10x slower on the 10^4-10^5 cells an
        # envelope can touch
        jx = (self.jacobian[cells].reshape(-1, 3) @ rule.points.T).reshape(len(cells), 3, -1)
        return v0[:, None, :] + jx.transpose(0, 2, 1)

    def images(self, pid: np.ndarray, d0: np.ndarray, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
        """Every image displacement within ``cutoff`` of minimum-image displacements d0 (P,3).

        Along a periodic axis with cutoff > L/2 a point may also see the image one period
        further: only the points with |d0_a| > L - cutoff get that extra copy.  Returns the
        point ids and displacements of all images (the minimum ones first).
        """
        pid_out, d_out = [pid], [d0]
        for a, length in enumerate(self.lengths):
            if length <= 0 or cutoff <= 0.5 * length:
                continue
            if cutoff >= 1.5 * length:
                raise ValueError(f"envelope cutoff {cutoff:.3g} exceeds 1.5 periods ({length:.3g})")
            pid_all, d_all = np.concatenate(pid_out), np.concatenate(d_out)
            for sign in (-1.0, 1.0):
                # d0_a > L - cutoff -> image at d0_a - L (sign +1), d0_a < -(L - cutoff) -> d0_a + L
                sel = sign * d_all[:, a] < -(length - cutoff)
                shifted = d_all[sel].copy()
                shifted[:, a] += sign * length
                pid_out.append(pid_all[sel])
                d_out.append(shifted)
        return np.concatenate(pid_out), np.concatenate(d_out)

    def pairs(self, positions: np.ndarray, env: forcing.Envelopes, quadrature_degree: int,
              candidates: list[np.ndarray] | None = None) -> PairSet:
        """All (quadrature point, particle image) pairs within each particle's cutoff.

        ``candidates`` are the particles' cells from :meth:`touched_cells` (recomputed if None).
        """
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        rule = self.rule(quadrature_degree)
        nq = rule.weights.size
        cand = self.touched_cells(positions, env) if candidates is None else candidates
        all_cells = np.concatenate(cand) if cand else np.zeros(0, dtype=np.int64)
        cells, inverse = np.unique(all_cells, return_inverse=True)
        pts = self.physical_points(cells, rule)  # (U,Q,3)
        weights = (self.volume[cells][:, None] * rule.weights[None, :]).reshape(-1)
        per = self.lengths > 0
        part_l, d_l, slot_l = [], [], []
        slot_particle = np.repeat(np.arange(len(cand), dtype=np.int64), [c.size for c in cand])
        start = 0
        for n, c in enumerate(cand):
            local = inverse[start:start + c.size]
            if c.size == 0:
                continue
            d0 = pts[local] - positions[n]  # (c,Q,3)
            d0[..., per] -= self.lengths[per] * np.round(d0[..., per] / self.lengths[per])
            # ids slot * Q + q: the images of a point keep its slot
            sid = ((start + np.arange(c.size))[:, None] * nq + np.arange(nq)[None, :]).reshape(-1)
            start += c.size
            sid, d = self.images(sid, d0.reshape(-1, 3), float(env.cutoff[n]))
            keep = np.einsum("pi,pi->p", d, d) < env.cutoff[n] ** 2
            slot_l.append(sid[keep])
            d_l.append(d[keep])
            part_l.append(np.full(int(keep.sum()), n, dtype=np.int64))
        if slot_l:
            sid = np.concatenate(slot_l)
            d = np.concatenate(d_l)
            particle = np.concatenate(part_l)
        else:
            sid, d, particle = np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64)
        slot, q = np.divmod(sid, nq)
        point = inverse[slot] * nq + q
        kernels = forcing.envelope_kernels(d, particle, env)
        return PairSet(rule, cells, point, particle, d, weights[point], weights, kernels, slot, inverse,
                       slot_particle)

    def stencil(self, pairs: PairSet, n: int, ndofs: int) -> DofStencil:
        """The sparse spreading/filtering matrices of a configuration from its pairs (reference route).

        Per slot (a particle and one of its cells) the weighted kernels at the cell's Q points
        are contracted with the Q x D basis table, then the slots' D local dofs are summed
        into (particle, dof) entries.  ``fused_stencil`` computes the same without pairs.
        """
        nq, nd = pairs.rule.basis.shape
        k = pairs.slot_cell.size
        sid = pairs.slot * nq + pairs.point % nq
        mono, grad = pairs.kernels
        columns = [pairs.weight * mono] + [pairs.weight * grad[:, j] for j in range(3)]
        # (K, Q) tables of each weighted kernel, then (K, D) by one BLAS product each
        per_slot = [np.bincount(sid, weights=c, minlength=k * nq).reshape(k, nq) @ pairs.rule.basis
                    for c in columns]
        mono_total = np.bincount(pairs.particle, weights=columns[0], minlength=n)
        grad_total = np.stack([np.bincount(pairs.particle, weights=c, minlength=n) for c in columns[1:]], axis=1)
        return self.assemble_stencil(per_slot[0], np.stack(per_slot[1:], axis=2), pairs.slot_particle,
                                     pairs.cells[pairs.slot_cell], mono_total, grad_total, n, ndofs)

    def fused_stencil(self, positions: np.ndarray, env: forcing.Envelopes, quadrature_degree: int,
                      candidates: list[np.ndarray], ndofs: int) -> DofStencil:
        """``stencil`` of a configuration in one numba pass over its candidate cells' points.

        positions (N,3); ``candidates`` from :meth:`touched_cells`.  Memory and time go with
        the (particle, cell) slots, with no per-point arrays.
        """
        positions = np.ascontiguousarray(positions, dtype=float).reshape(-1, 3)
        n = positions.shape[0]
        rule = self.rule(quadrature_degree)
        counts = np.array([c.size for c in candidates], dtype=np.int64)
        slot_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        slot_cell = np.concatenate(candidates).astype(np.int64) if n else np.zeros(0, np.int64)
        mono, grad, mono_total, grad_total = slot_stencils(
            np.ascontiguousarray(self.vertices[:, 0, :]), np.ascontiguousarray(self.jacobian), self.volume,
            np.ascontiguousarray(rule.points, dtype=float), np.ascontiguousarray(rule.weights, dtype=float),
            np.ascontiguousarray(rule.basis, dtype=float), slot_ptr, slot_cell, positions,
            np.ascontiguousarray(env.sigma), np.ascontiguousarray(env.sigma_dipole), np.ascontiguousarray(env.cutoff),
            np.ascontiguousarray(self.lengths, dtype=float))
        slot_particle = np.repeat(np.arange(n, dtype=np.int64), counts)
        return self.assemble_stencil(mono, grad, slot_particle, slot_cell, mono_total, grad_total, n, ndofs)

    def assemble_stencil(self, mono: np.ndarray, grad: np.ndarray, slot_particle: np.ndarray,
                         slot_cell: np.ndarray, mono_total: np.ndarray, grad_total: np.ndarray, n: int,
                         ndofs: int) -> DofStencil:
        """Sum per-slot stencils mono (K,D), grad (K,D,3) of slots (particle, mesh cell) into CSR matrices."""
        nd = mono.shape[1] if mono.ndim == 2 else self.cell_dofs.shape[1]
        rows = np.repeat(slot_particle, nd)
        cols = self.cell_dofs[slot_cell].reshape(-1)
        key, inv = np.unique(rows * ndofs + cols, return_inverse=True)
        row, col = np.divmod(key, ndofs)
        indptr = np.concatenate([[0], np.cumsum(np.bincount(row, minlength=n))])
        tables = [mono] + [grad[:, :, j] for j in range(3)]
        mats = [scipy.sparse.csr_matrix((np.bincount(inv, weights=t.reshape(-1), minlength=key.size), col, indptr),
                                        shape=(n, ndofs)) for t in tables]
        return DofStencil(mats[0], tuple(mats[1:]), mono_total, grad_total)

    def spread_stencil(self, st: DofStencil, force: np.ndarray | None,
                       dipole: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """``spread`` through the stencil: b (ndofs,3) local block contributions, and the net force (3,).

        b_{i,k} = sum_n mono[n,i] F_{n,k} + sum_{n,j} grad_j[n,i] G_{n,k,j} (eq 2-9 projected on
        phi_i); the net force is sum_n F_n mono_total_n + G_n grad_total_n.
        """
        b = np.zeros((st.mono.shape[1], 3))
        total = np.zeros(3)
        if force is not None:
            b += st.mono.T @ force
            total += st.mono_total @ force
        if dipole is not None:
            for j in range(3):
                b += st.grad[j].T @ dipole[:, :, j]
            total += np.einsum("nkj,nj->k", dipole, st.grad_total)
        return b, total

    def filter_stencil(self, st: DofStencil, u_blocks: np.ndarray, want_strain: bool) -> forcing.Moments:
        """``filter`` through the stencil: V = mono u, D_ij = -grad_j u_i, then Omega and E."""
        vel = st.mono @ u_blocks
        dmom = -np.stack([g @ u_blocks for g in st.grad], axis=2)  # (N,3,3), [n, i, j]
        omega, strain = forcing.velocity_gradient_moments_to(dmom)
        return forcing.Moments(vel, omega, strain if want_strain else None)

    # ------------------------------------------------------------------ operators
    def spread(self, pairs: PairSet, env: forcing.Envelopes, force: np.ndarray | None,
               dipole: np.ndarray | None, ndofs: int) -> tuple[np.ndarray, np.ndarray]:
        """Right-hand side b_{i,k} = sum_q w_q f_k(x_q) phi_i(x_q) of eq 2-9.

        Returns:
            b: (ndofs, 3) local contributions per velocity block (not yet summed across
                processes), ndofs the number of local blocks.
            total: (3,) sum_q w_q f(x_q), this process's part of the discrete net force.
        """
        nq = pairs.rule.weights.size
        f_pair = forcing.spread_with_kernels(pairs.particle, pairs.kernels, force, dipole)
        npts = pairs.cells.size * nq
        f_point = np.stack([np.bincount(pairs.point, weights=f_pair[:, k], minlength=npts) for k in range(3)],
                           axis=1)
        wf = (f_point * pairs.point_weight[:, None]).reshape(pairs.cells.size, nq, 3)
        # (U,D,3) as one (3U,Q) x (Q,D) product
        b_cell = (wf.transpose(0, 2, 1).reshape(-1, nq) @ pairs.rule.basis).reshape(
            pairs.cells.size, 3, -1).transpose(0, 2, 1)
        b = np.zeros((ndofs, 3))
        dofs = self.cell_dofs[pairs.cells].reshape(-1)
        for k in range(3):
            b[:, k] = np.bincount(dofs, weights=b_cell[:, :, k].reshape(-1), minlength=ndofs)
        return b, wf.sum(axis=(0, 1))

    def evaluate(self, pairs: PairSet, u_blocks: np.ndarray) -> np.ndarray:
        """Velocity at each pair's point from block values u_blocks (ndofs,3): (P,3)."""
        u_cell = u_blocks[self.cell_dofs[pairs.cells]]  # (U,D,3)
        nq, nd = pairs.rule.basis.shape
        u_point = (u_cell.transpose(0, 2, 1).reshape(-1, nd) @ pairs.rule.basis.T).reshape(
            -1, 3, nq).transpose(0, 2, 1).reshape(-1, 3)
        return u_point[pairs.point]

    def filter(self, pairs: PairSet, env: forcing.Envelopes, u_blocks: np.ndarray,
               want_strain: bool) -> forcing.Moments:
        """This process's part of V, Omega, E (eqs 2-13, 2-14, 2-11) of the field u_blocks."""
        return forcing.filter_with_kernels(pairs.particle, pairs.weight, self.evaluate(pairs, u_blocks),
                                           pairs.kernels, env.radius.size, want_strain=want_strain)

    def locate(self, points: np.ndarray, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
        """Owned cell containing each point and its reference coordinates.

        Returns:
            cell: (M,) cell index, -1 where no owned cell contains the point.
            xi: (M,3) reference coordinates in that cell.
        """
        points = self._wrap(np.asarray(points, dtype=float).reshape(-1, 3))
        cell = np.full(points.shape[0], -1, dtype=np.int64)
        xi = np.zeros_like(points)
        inv = np.linalg.inv(self.jacobian) if len(self.vertices) else None
        for m, x in enumerate(points):
            cand = self.candidate_cells(x, 0.0)
            if cand.size == 0:
                continue
            ref = np.einsum("cij,cj->ci", inv[cand], x - self.vertices[cand, 0, :])
            bary = np.concatenate([1.0 - ref.sum(axis=1, keepdims=True), ref], axis=1)
            best = int(np.argmax(bary.min(axis=1)))
            if bary[best].min() >= -tol:
                cell[m], xi[m] = cand[best], ref[best]
        return cell, xi

    def evaluate_at(self, cell: np.ndarray, xi: np.ndarray, u_blocks: np.ndarray) -> np.ndarray:
        """Field u_blocks (ndofs,3) at reference points xi (M,3) of cells (M,) (all >= 0): (M,3)."""
        tab = self._element.tabulate(0, xi)[0, :, :, 0]  # (M,D)
        return np.einsum("mi,mik->mk", tab, u_blocks[self.cell_dofs[cell]])


class StencilCache:
    """The ``DofStencil`` of the last configuration, rebuilt when the particles move.

    Every solve of a configuration (forces, the rigidity iteration's products, the background's
    moments) reuses it.  The quadrature degree is ``quadrature_degree``, or chosen from the
    longest edge of the touched cells (``automatic_degree``); ``work`` (a ``backend.WorkLog``)
    counts the builds and their seconds.
    """

    def __init__(self, quad: EnvelopeQuadrature, comm: MPI.Comm, truncation: float,
                 quadrature_degree: int | None, n_blocks: int, work):
        self.quad, self.comm, self.truncation = quad, comm, float(truncation)
        self.quadrature_degree, self.n_blocks, self.work = quadrature_degree, n_blocks, work
        self.degree_used: int | None = None
        self._key = None
        self._stencil = None

    def degree(self, cand: list[np.ndarray], env: forcing.Envelopes) -> int:
        """The quadrature degree for envelopes touching the cells ``cand`` (collective)."""
        if self.quadrature_degree is not None:
            return self.quadrature_degree
        touched = np.unique(np.concatenate(cand)) if cand else np.zeros(0, dtype=np.int64)
        h_loc = float(self.quad.max_edge[touched].max()) if touched.size else 0.0
        h = self.comm.allreduce(h_loc, op=MPI.MAX)
        return automatic_degree(h, float(env.sigma_dipole.min()), self.quad.element_degree)

    def pairs(self, positions: np.ndarray, radii: np.ndarray):
        """(Envelopes, PairSet) of particles at positions (N,3), built on every call."""
        env = forcing.Envelopes.from_radii(radii, self.truncation)
        cand = self.quad.touched_cells(positions, env)
        return env, self.quad.pairs(positions, env, self.degree(cand, env), cand)

    def get(self, positions: np.ndarray, radii: np.ndarray) -> DofStencil:
        """The stencil of particles at positions (N,3) with radii (N,) (collective when rebuilt)."""
        key = (positions.tobytes(), radii.tobytes())
        # the rebuild leads to a collective (the cell size), so every rank must take it together
        if self.comm.allreduce(key != self._key, op=MPI.LOR):
            t0 = time.perf_counter()
            env = forcing.Envelopes.from_radii(radii, self.truncation)
            cand = self.quad.touched_cells(positions, env)
            degree = self.degree(cand, env)
            self._stencil = self.quad.fused_stencil(positions, env, degree, cand, self.n_blocks)
            self._key = key
            self.degree_used = degree
            self.work.quadrature_s += time.perf_counter() - t0
            self.work.configurations += 1
        return self._stencil
