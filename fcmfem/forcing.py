"""Gaussian FCM envelopes: the particle model shared by every Stokes backend.

Each particle n of radius a at Y is a force density on the fluid (thesis eq 2-9)

    f_i(x) = F_i Delta(x - Y) + G_ij d/dx_j Delta'(x - Y),
    G_ij   = S_ij + (1/2) eps_ijk T_k,

with Gaussian envelopes Delta (width sigma) and Delta' (width sigma') of eq 2-6.  The widths
follow Maxey & Patel: sigma = a / sqrt(pi) (from eq 2-20; the thesis text misprints it as
a sqrt(pi)) and sigma' = a / (6 sqrt(pi))**(1/3), which give an isolated sphere exactly
V = F / (6 pi mu a) and Omega = T / (8 pi mu a^3).

The particle moments are filtered back from a velocity field u (eqs 2-11, 2-13, 2-14, the
last with the factor 1/2 the thesis drops):

    V_i     = int u_i Delta
    D_ij    = int (du_i/dx_j) Delta'  = - int u_i d/dx_j Delta'     (by parts)
    E       = sym(D),   Omega_k = (1/2) eps_kij D_ji.

Writing the gradient moments in the "by parts" form uses the same kernels for spreading and
filtering, so on one set of quadrature points the discrete operators are exact adjoints:
sum_q w_q u(x_q).f(x_q) = F.V + T.Omega - S:E for every u.  The mobility matrix mapping
(F, T, -S) to (V, Omega, E) is therefore symmetric, which the tests check.

Sign convention: with f = S.grad Delta', a rigid sphere in a pure strain E gets the
stresslet S = +(20/3) pi mu a^3 E (it resists the strain).

This module is pure numpy and never imports DOLFINx: both the finite-element quadrature
(``stokes.py``) and the spectral grid (``spectral.py``) evaluate the same functions below.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import defaults

SQRT_PI = np.sqrt(np.pi)
#: a / sigma' (Lomholt & Maxey 2003)
DIPOLE_RATIO = (6.0 * SQRT_PI) ** (1.0 / 3.0)

LEVI_CIVITA = np.zeros((3, 3, 3))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    LEVI_CIVITA[_i, _j, _k] = 1.0
    LEVI_CIVITA[_j, _i, _k] = -1.0


def monopole_sigma(radius: np.ndarray | float) -> np.ndarray:
    """Monopole envelope width sigma = a / sqrt(pi) (eq 2-20). Shape of ``radius``."""
    return np.asarray(radius, dtype=float) / SQRT_PI


def dipole_sigma(radius: np.ndarray | float) -> np.ndarray:
    """Dipole envelope width sigma' = a / (6 sqrt(pi))^(1/3). Shape of ``radius``."""
    return np.asarray(radius, dtype=float) / DIPOLE_RATIO


@dataclass(frozen=True)
class Envelopes:
    """Envelope widths of N particles.

    Attributes:
        radius: (N,) particle radii a.
        sigma: (N,) monopole widths.
        sigma_dipole: (N,) dipole widths.
        cutoff: (N,) truncation radius of both envelopes (``truncation * sigma``).
    """

    radius: np.ndarray
    sigma: np.ndarray
    sigma_dipole: np.ndarray
    cutoff: np.ndarray

    @classmethod
    def from_radii(cls, radius: np.ndarray, truncation: float = defaults.TRUNCATION) -> "Envelopes":
        radius = np.asarray(radius, dtype=float).reshape(-1)
        sigma = monopole_sigma(radius)
        return cls(radius, sigma, dipole_sigma(radius), truncation * sigma)


def gaussian(d: np.ndarray, sigma: np.ndarray | float) -> np.ndarray:
    """Normalised Gaussian envelope of eq 2-6 at displacements d (P,3); sigma scalar or (P,)."""
    sigma = np.asarray(sigma, dtype=float)
    r2 = np.einsum("pi,pi->p", d, d)
    return (2.0 * np.pi * sigma**2) ** -1.5 * np.exp(-0.5 * r2 / sigma**2)


def gaussian_gradient(d: np.ndarray, sigma: np.ndarray | float) -> np.ndarray:
    """Gradient of the Gaussian envelope with respect to x at d = x - Y. Shape (P,3)."""
    sigma = np.asarray(sigma, dtype=float)
    return -(d / np.reshape(sigma**2, (-1, 1))) * gaussian(d, sigma)[:, None]


def dipole_tensor(torque: np.ndarray | None, stresslet: np.ndarray | None, n: int) -> np.ndarray:
    """G_ij = S_ij + (1/2) eps_ijk T_k (eq 2-9, 2-12). Returns (n,3,3); None means zero."""
    g = np.zeros((n, 3, 3))
    if stresslet is not None:
        g += np.asarray(stresslet, dtype=float).reshape(n, 3, 3)
    if torque is not None:
        g += 0.5 * np.einsum("ijk,nk->nij", LEVI_CIVITA, np.asarray(torque, dtype=float).reshape(n, 3))
    return g


def spread(
    d: np.ndarray,
    particle: np.ndarray,
    env: Envelopes,
    force: np.ndarray | None,
    dipole: np.ndarray | None,
) -> np.ndarray:
    """Force density at a list of point/particle pairs (eq 2-9).

    Args:
        d: (P,3) displacement x_q - Y_n of each pair (minimum image already applied).
        particle: (P,) particle index n of each pair.
        env: the particles' envelopes.
        force: (N,3) monopoles F, or None.
        dipole: (N,3,3) dipole tensors G, or None.

    Returns:
        (P,3) contribution of particle n to f(x_q); sum it over pairs sharing a point q.
    """
    f = np.zeros_like(d)
    if force is not None:
        f += force[particle] * gaussian(d, env.sigma[particle])[:, None]
    if dipole is not None:
        grad = gaussian_gradient(d, env.sigma_dipole[particle])
        f += np.einsum("pij,pj->pi", dipole[particle], grad)
    return f


@dataclass
class Moments:
    """Filtered particle quantities of a velocity field (eqs 2-11, 2-13, 2-14).

    Attributes:
        velocity: (N,3) V.
        angular_velocity: (N,3) Omega (with the factor 1/2 of the rotation rate).
        strain: (N,3,3) symmetric filtered strain rate E, or None when not requested.
    """

    velocity: np.ndarray
    angular_velocity: np.ndarray
    strain: np.ndarray | None = None

    def __add__(self, other: "Moments") -> "Moments":
        strain = None
        if self.strain is not None and other.strain is not None:
            strain = self.strain + other.strain
        return Moments(self.velocity + other.velocity, self.angular_velocity + other.angular_velocity, strain)


def velocity_gradient_moments_to(d_moment: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Omega, E) from D_ij = int du_i/dx_j Delta'. (N,3,3) -> (N,3), (N,3,3)."""
    strain = 0.5 * (d_moment + np.swapaxes(d_moment, 1, 2))
    omega = 0.5 * np.einsum("kij,nji->nk", LEVI_CIVITA, d_moment)
    return omega, strain


def filter_points(
    d: np.ndarray,
    particle: np.ndarray,
    weight: np.ndarray,
    u: np.ndarray,
    env: Envelopes,
    want_strain: bool = True,
) -> Moments:
    """Filter a velocity sampled at quadrature points (the adjoint of :func:`spread`).

    Args:
        d: (P,3) displacements x_q - Y_n.
        particle: (P,) particle index of each pair.
        weight: (P,) quadrature weight of the point of each pair (volume element).
        u: (P,3) velocity at the point of each pair.
        env: envelopes of the N particles.
        want_strain: also return E (skipped when the scene needs no stresslets).
    """
    n = env.radius.size
    wu = u * weight[:, None]
    vel = np.zeros((n, 3))
    np.add.at(vel, particle, wu * gaussian(d, env.sigma[particle])[:, None])
    grad = gaussian_gradient(d, env.sigma_dipole[particle])
    dmom = np.zeros((n, 3, 3))
    np.add.at(dmom, particle, -np.einsum("pi,pj->pij", wu, grad))
    omega, strain = velocity_gradient_moments_to(dmom)
    return Moments(vel, omega, strain if want_strain else None)


# Five-component basis of symmetric traceless 3x3 tensors, orthonormal under A:B, used by
# the rigidity iteration to work with independent stresslet unknowns.
_B = np.zeros((5, 3, 3))
_B[0] = np.diag([1.0, -1.0, 0.0]) / np.sqrt(2.0)
_B[1] = np.diag([1.0, 1.0, -2.0]) / np.sqrt(6.0)
for _m, (_i, _j) in enumerate(((0, 1), (0, 2), (1, 2)), start=2):
    _B[_m, _i, _j] = _B[_m, _j, _i] = 1.0 / np.sqrt(2.0)
TRACELESS_BASIS = _B


def to_traceless5(t: np.ndarray) -> np.ndarray:
    """Components of the symmetric traceless part of t (N,3,3) in TRACELESS_BASIS: (N,5)."""
    return np.einsum("mij,nij->nm", TRACELESS_BASIS, t)


def from_traceless5(c: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_traceless5`: (N,5) -> (N,3,3)."""
    return np.einsum("mij,nm->nij", TRACELESS_BASIS, c)


# Kernel-cached forms of spread() and filter_points(), for backends that reuse one set of
# point/particle pairs over many solves (the FE backend during a rigidity iteration): the
# Gaussians are evaluated once per configuration, the formulas are exactly those above.


def envelope_kernels(d: np.ndarray, particle: np.ndarray, env: Envelopes) -> tuple[np.ndarray, np.ndarray]:
    """Delta(d) (P,) and grad Delta'(d) (P,3) of each pair (d = x_q - Y_n, eq 2-6)."""
    return gaussian(d, env.sigma[particle]), gaussian_gradient(d, env.sigma_dipole[particle])


def spread_with_kernels(particle: np.ndarray, kernels: tuple[np.ndarray, np.ndarray],
                        force: np.ndarray | None, dipole: np.ndarray | None) -> np.ndarray:
    """:func:`spread` with the kernels of :func:`envelope_kernels`: (P,3)."""
    mono, grad = kernels
    f = np.zeros_like(grad)
    if force is not None:
        f += force[particle] * mono[:, None]
    if dipole is not None:
        f += np.einsum("pij,pj->pi", dipole[particle], grad)
    return f


def filter_with_kernels(particle: np.ndarray, weight: np.ndarray, u: np.ndarray,
                        kernels: tuple[np.ndarray, np.ndarray], n: int, want_strain: bool = True) -> Moments:
    """:func:`filter_points` with the kernels of :func:`envelope_kernels`, for n particles."""
    mono, grad = kernels
    wu = u * weight[:, None]
    vel = np.stack([np.bincount(particle, weights=wu[:, k] * mono, minlength=n) for k in range(3)], axis=1)
    outer = -np.einsum("pi,pj->pij", wu, grad).reshape(-1, 9)
    dmom = np.stack([np.bincount(particle, weights=outer[:, m], minlength=n) for m in range(9)],
                    axis=1).reshape(n, 3, 3)
    omega, strain = velocity_gradient_moments_to(dmom)
    return Moments(vel, omega, strain if want_strain else None)
