"""Closed-form single-sphere fields used as truth by the FE tests.

* :func:`gaussian_oseen`: the Gaussian-regularised Oseen tensor O_ij(x, sigma) of thesis eq 2-8
  (Maxey & Patel 2001), the free-space FCM field of a monopole, u_i = O_ij F_j.  The thesis
  prints the last term as sigma^4 Delta / (8 pi mu r^2); with Delta normalised as in eq 2-6
  the field is divergence-free and has the right centre value F / (3 sqrt(2) pi^(3/2) mu sigma)
  only with sigma^4 Delta / (2 mu r^2), which is what is used here (checked in the tests).
* :func:`fcm_stresslet_field`: the free-space FCM field of a dipole f_i = S_ij d_j Delta',
  u_i = S_lj d/dx_j O_il(x, sigma'), by central differences of eq 2-8.
* :func:`rigid_sphere_strain_disturbance`: the exact disturbance of a rigid sphere in a pure
  strain E (Batchelor & Green 1972, thesis eq 2-24).
"""

from __future__ import annotations

import numpy as np
from scipy.special import erf

from fcmfem import forcing


def gaussian_oseen(x: np.ndarray, sigma: float, mu: float) -> np.ndarray:
    """O_ij(x, sigma) of eq 2-8 at points x (M,3): (M,3,3); x = 0 excluded."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    r = np.linalg.norm(x, axis=1)
    e = erf(r / (sigma * np.sqrt(2.0)))
    delta = forcing.gaussian(x, sigma)
    eye = np.eye(3)[None]
    xx = np.einsum("mi,mj->mij", x, x)
    term1 = (eye / r[:, None, None] + xx / r[:, None, None] ** 3) * e[:, None, None] / (8 * np.pi * mu)
    bracket = sigma**2 * e / (8 * np.pi * mu * r**3) - sigma**4 * delta / (2 * mu * r**2)
    term2 = (eye - 3 * xx / r[:, None, None] ** 2) * bracket[:, None, None]
    return term1 + term2


def fcm_stresslet_field(x: np.ndarray, stresslet: np.ndarray, sigma_dipole: float, mu: float,
                        step: float = 1e-4) -> np.ndarray:
    """u_i = S_lj d_j O_il(x, sigma') at points x (M,3) for a (3,3) dipole S: (M,3)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    u = np.zeros_like(x)
    for j in range(3):
        dx = np.zeros(3)
        dx[j] = step
        d_o = (gaussian_oseen(x + dx, sigma_dipole, mu) - gaussian_oseen(x - dx, sigma_dipole, mu)) / (2 * step)
        u += np.einsum("mil,l->mi", d_o, stresslet[:, j])
    return u


def rigid_sphere_strain_disturbance(x: np.ndarray, strain: np.ndarray, a: float) -> np.ndarray:
    """Eq 2-24: disturbance u^ (M,3) of a rigid sphere of radius a at the origin in strain E (3,3)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    r = np.linalg.norm(x, axis=1)
    ex = x @ strain.T  # E_ij X_j
    xex = np.einsum("mi,mi->m", x, ex)
    radial = xex / r**2 * (-2.5 * a**3 / r**3 + 2.5 * a**5 / r**5)
    return -ex * (a**5 / r**5)[:, None] + x * radial[:, None]
