"""Pair-block preconditioner of the rigidity condition (eq 2-11).

The rigidity matrix A maps stresslet coefficients c (N,5, ``forcing.TRACELESS_BASIS``) to minus
the filtered strain they cause, A c = -E5[S(c)]; it is symmetric positive definite.  Its
diagonal blocks are the isolated sphere's 1 / ((20/3) pi mu a^3) I (the thesis's rigid-sphere
stresslet; exact for the FCM envelopes of eq 2-6).  Its spectrum is spread by pairs whose
dipole envelopes overlap: in a Lees-Edwards run the spectral (and FE periodic) disturbance is
triply periodic (section 2-5), so a sphere near y = 0 can sit 0.4 a from the plain periodic
image of one near y = Ly that the sheared images put far away.  Measured on 200 spheres at
phi = 0.35 after 60 steps (docs/suspensions.md): cond(A) = 18.9, its five lowest eigenvalues
(0.12-0.21 of the diagonal) localised on one such pair; the bulk of the spectrum sits in
[0.36, 2.2].  Inverting the 10 x 10 block of that pair alone brings cond to 5.1, every pair
within 2.2 radii (a matching) to 4.8; near-field sparse approximations of A beyond that gain
little (cond 4.8 -> 4.1 at 50 spheres), the rest of the spread is collective.

``PairPreconditioner`` is block Jacobi over a matching of the closest pairs in the backend's
own geometry (each particle in at most one block, closest pairs first), the other particles
by their diagonal.  Each pair block is the two-sphere rigidity matrix of Gaussian envelopes in
unbounded fluid, a principal block of an SPD operator, so the preconditioner is SPD and PCG
stays valid.  The off-diagonal block at separation d = x_i - x_j,

    K_ab(d) = 1/(8 pi^3 mu) int dOmega_n [(B_a n).(B_b n) - (n.B_a n)(n.B_b n)] g(n.d),
    g(t) = int_0^inf q^2 exp(-q^2 s^2) cos(q t) dq = sqrt(pi)/(4 s^3) (1 - t^2/(2 s^2)) exp(-t^2/(4 s^2)),

with s^2 = (sigma'_i^2 + sigma'_j^2)/2, is the Fourier form of the filtered strain of a Gaussian
dipole (eqs 2-6, 2-9; the Stokes propagator (I - q q/q^2)/(mu q^2)); at d = 0 it gives the
isolated sphere's 1 / ((20/3) pi mu a^3), which the tests check, as they check K against the
spectral backend's own blocks.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .domains import CouetteSlab, PeriodicBox
from .forcing import TRACELESS_BASIS, dipole_sigma
from .particles import pair_cutoff_pairs

log = logging.getLogger(__name__)

#: Rigidity preconditioners (``solver.rigidity_preconditioner``).
PRECONDITIONERS = ("none", "pairs")
#: Pairs closer than this many mean radii (in the backend's geometry) may get a block.
PAIR_RANGE = 2.2

# Quadrature of the unit sphere of wave directions: Gauss-Legendre in cos(theta) (the
# integrand is smooth: g varies on the scale s ~ 0.45 a over |d| <= 2.2 a) and the trapezoid
# rule in phi, exact for the degree-4 trigonometric polynomials of the tensor part.
_COS, _COS_W = np.polynomial.legendre.leggauss(48)
_PHI = 2.0 * np.pi * np.arange(8) / 8


def self_response(radii: np.ndarray, viscosity: float) -> np.ndarray:
    """Diagonal of the rigidity matrix, 1 / ((20/3) pi mu a^3) per particle, (N,)."""
    return 1.0 / (20.0 / 3.0 * np.pi * viscosity * np.asarray(radii, dtype=float) ** 3)


def _frame_tensor_part() -> np.ndarray:
    """(Q, 5, 5) tensor part (B_a n).(B_b n) - (n.B_a n)(n.B_b n) of the integrand at the
    quadrature's wave directions n, in the frame whose third axis is the pair's."""
    sin = np.sqrt(1.0 - _COS**2)
    n = np.stack([sin[:, None] * np.cos(_PHI)[None, :], sin[:, None] * np.sin(_PHI)[None, :],
                  np.broadcast_to(_COS[:, None], (_COS.size, _PHI.size))], axis=-1).reshape(-1, 3)
    u = np.einsum("aij,qj->qai", TRACELESS_BASIS, n)  # B_a n
    nbn = np.einsum("qi,qai->qa", n, u)  # n . B_a n
    return np.einsum("qai,qbi->qab", u, u) - nbn[:, :, None] * nbn[:, None, :]


_TENSOR_PART = _frame_tensor_part()


def pair_block(d: np.ndarray, radius_i: np.ndarray, radius_j: np.ndarray, viscosity: float) -> np.ndarray:
    """Off-diagonal rigidity blocks K(d) (P,5,5) of pairs at separations d (P,3) in unbounded fluid.

    K_ab = -E5_a at sphere i per unit stresslet coefficient c_b at sphere j (module docstring);
    symmetric, even in d.  radius_i, radius_j: (P,) radii (they set the dipole widths).

    The integral is taken in each pair's frame (third axis along d), where the directions and
    the tensor part are the same for every pair (``_TENSOR_PART``) and only the weights g(n.d)
    depend on |d|; the block is then rotated to the lab: with R = (e1, e2, d/|d|), n = R n',
    B_a n . B_b n = n' . (R^T B_a R)(R^T B_b R) n' and R^T B_a R = sum_c T_ac B_c,
    T_ac = tr(B_c R^T B_a R) (the basis is orthonormal), so K = T K' T^T.
    """
    d = np.asarray(d, dtype=float).reshape(-1, 3)
    s2 = 0.5 * (dipole_sigma(np.asarray(radius_i, dtype=float)) ** 2 + dipole_sigma(np.asarray(radius_j, dtype=float)) ** 2)
    s2 = np.broadcast_to(s2, (d.shape[0],))
    r = np.linalg.norm(d, axis=1)
    axis = np.where(r[:, None] > 0.0, d / np.where(r > 0.0, r, 1.0)[:, None], np.array([0.0, 0.0, 1.0]))
    e1, e2 = _frame(axis)
    t = (r[:, None] * _COS[None, :])
    s = np.sqrt(s2)[:, None]
    g = np.sqrt(np.pi) / (4.0 * s**3) * (1.0 - t**2 / (2.0 * s**2)) * np.exp(-(t**2) / (4.0 * s**2))
    weight = (g * _COS_W[None, :])[:, :, None] * (2.0 * np.pi / _PHI.size)  # (P, ncos, 1)
    weight = np.broadcast_to(weight, (d.shape[0], _COS.size, _PHI.size)).reshape(d.shape[0], -1)
    k_frame = (weight @ _TENSOR_PART.reshape(_TENSOR_PART.shape[0], -1)).reshape(-1, 5, 5)
    rot = np.stack([e1, e2, axis], axis=2)  # (P, 3, 3), columns e1, e2, axis
    turned = np.einsum("pki,akl,plj->paij", rot, TRACELESS_BASIS, rot)  # R^T B_a R
    T = np.einsum("cij,paij->pac", TRACELESS_BASIS, turned)
    k = T @ k_frame @ T.transpose(0, 2, 1)
    return k / (8.0 * np.pi**3 * viscosity)


def _frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (P,3) completing each unit axis (P,3) to an orthonormal frame."""
    trial = np.where(np.abs(axis[:, :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    e1 = trial - np.einsum("pi,pi->p", trial, axis)[:, None] * axis
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    return e1, np.cross(axis, e1)


@dataclass
class PairPreconditioner:
    """Block-Jacobi inverse of the rigidity matrix: 10 x 10 pair blocks and 5 x 5 diagonals.

    Attributes:
        diagonal: (N,) the isolated sphere's response of every particle (see ``self_response``).
        i, j: (M,) particles of the blocked pairs (a matching: each particle at most once).
        inverse: (M,10,10) inverses of the pair blocks [[s_i I, K], [K, s_j I]].
    """

    diagonal: np.ndarray
    i: np.ndarray
    j: np.ndarray
    inverse: np.ndarray

    def apply(self, r: np.ndarray) -> np.ndarray:
        """z = M^-1 r for residuals r (N,5)."""
        z = r / self.diagonal[:, None]
        if self.i.size:
            rp = np.concatenate([r[self.i], r[self.j]], axis=1)  # (M,10)
            zp = np.einsum("pab,pb->pa", self.inverse, rp)
            z[self.i], z[self.j] = zp[:, :5], zp[:, 5:]
        return z

    def matrix(self) -> np.ndarray:
        """Dense M^-1 (5N,5N), for tests."""
        n = self.diagonal.size
        return np.stack([self.apply(e.reshape(n, 5)).reshape(-1) for e in np.eye(5 * n)], axis=1)


def backend_geometry(backend) -> "PeriodicBox | CouetteSlab | None":
    """The geometry the backend's disturbance flow lives in, for the pair search.

    Periodic backends (spectral; FE ``kind = "periodic"``) solve a plain triply periodic box (no
    Lees-Edwards images, section 2-5), a Couette FE backend a slab; bounded shapes get None
    (the pair blocks are those of unbounded fluid, which walls change: diagonal only).
    """
    size = getattr(backend, "size", None)
    kind = getattr(backend, "kind", "periodic")
    if size is None or kind not in ("periodic", "couette"):
        return None
    size = np.asarray(size, dtype=float).reshape(3)
    return PeriodicBox(size=size) if kind == "periodic" else CouetteSlab(size=size)


def positive_definite_above(blocks: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """(B,) True where the symmetric blocks (B,n,n) have their smallest eigenvalue above floor (B,).

    One batched Cholesky of blocks - floor I answers for all blocks when all pass (the usual
    case, 4x cheaper than the eigenvalues); the eigenvalues decide only when one fails.
    """
    shifted = blocks - floor[:, None, None] * np.eye(blocks.shape[1])
    try:
        np.linalg.cholesky(shifted)
        return np.ones(blocks.shape[0], dtype=bool)
    except np.linalg.LinAlgError:
        return np.linalg.eigvalsh(blocks)[:, 0] > floor


def pair_preconditioner(backend, positions: np.ndarray, radii: np.ndarray, viscosity: float,
                        range_radii: float = PAIR_RANGE) -> PairPreconditioner:
    """Block Jacobi over a greedy matching of the closest pairs (in mean radii) of the backend's geometry.

    positions: (N,3); radii: (N,).  Pairs closer than ``range_radii`` mean radii are taken
    closest first while both particles are free.
    """
    positions = np.asarray(positions, dtype=float)
    n = positions.shape[0]
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,))
    diagonal = self_response(radii, viscosity)
    geometry = backend_geometry(backend)
    empty = PairPreconditioner(diagonal, np.zeros(0, int), np.zeros(0, int), np.zeros((0, 10, 10)))
    if geometry is None or n < 2:
        return empty
    periodic = np.asarray(geometry.size)[[0, 1, 2] if geometry.kind == "periodic" else [0, 2]]
    if range_radii * float(radii.max()) >= 0.5 * float(periodic.min()):
        return empty  # a box this small has no well-defined nearest image
    i, j, d = pair_cutoff_pairs(geometry, positions, radii, range_radii)
    if i.size == 0:
        return empty
    closeness = np.linalg.norm(d, axis=1) / (0.5 * (radii[i] + radii[j]))
    free = np.ones(n, dtype=bool)
    keep = []
    for p in np.argsort(closeness, kind="stable"):
        if free[i[p]] and free[j[p]]:
            free[i[p]] = free[j[p]] = False
            keep.append(p)
    keep = np.asarray(keep, dtype=int)
    i, j, d = i[keep], j[keep], d[keep]
    k = pair_block(d, radii[i], radii[j], viscosity)
    blocks = np.zeros((keep.size, 10, 10))
    eye = np.eye(5)
    blocks[:, :5, :5] = diagonal[i, None, None] * eye
    blocks[:, 5:, 5:] = diagonal[j, None, None] * eye
    blocks[:, :5, 5:] = k
    blocks[:, 5:, :5] = np.transpose(k, (0, 2, 1))
    # SPD by construction (principal blocks of the unbounded two-sphere operator); the check
    # guards the quadrature for coincident centres
    ok = positive_definite_above(blocks, 1e-8 * diagonal[i])
    if not np.all(ok):
        log.debug("pair preconditioner: %d blocks not positive definite, left diagonal", int(np.sum(~ok)))
    return PairPreconditioner(diagonal, i[ok], j[ok], np.linalg.inv(blocks[ok]))
