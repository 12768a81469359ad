"""Exact FCM moments in a triply periodic box by direct Fourier sums (an independent truth).

For Gaussian envelopes the periodic FCM problem is diagonal in Fourier space: with
Delta^(k) = exp(-k^2 sigma^2 / 2), the force density of eq 2-9 is

    f^(k) = sum_n [F_n Delta^(k) + i G_n.k Delta'^(k)] exp(-i k.Y_n),

u^(k) = (I - k k / k^2) f^(k) / (mu k^2) for k != 0 and u^(0) = 0 (mean force removed, zero
mean velocity), and the filtered moments are sums over the lattice.  The Gaussian factors make
the sums converge to machine precision by |k| sigma' ~ 6.5.  No FFT, no mesh: used by the FE
tests as the truth for periodic scenes.
"""

from __future__ import annotations

import numpy as np

from fcmfem import forcing


def wavevectors(size, sigma_min: float, reach: float = 6.5) -> np.ndarray:
    """All k = 2 pi m / L != 0 with |k| sigma_min <= reach: (K,3)."""
    size = np.asarray(size, dtype=float)
    kmax = reach / sigma_min
    axes = [2 * np.pi / L * np.arange(-int(kmax * L / (2 * np.pi)) - 1, int(kmax * L / (2 * np.pi)) + 2)
            for L in size]
    k = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    k2 = np.einsum("ki,ki->k", k, k)
    return k[(k2 > 0) & (k2 <= kmax**2)]


def fluid_modes(size, mu, positions, radii, force, dipole):
    """u^(k) (K,3) of the scene and the wavevectors (K,3)."""
    env = forcing.Envelopes.from_radii(radii)
    k = wavevectors(size, float(env.sigma_dipole.min()))
    k2 = np.einsum("ki,ki->k", k, k)
    fk = np.zeros((k.shape[0], 3), dtype=complex)
    for n in range(len(env.radius)):
        phase = np.exp(-1j * k @ positions[n])
        if force is not None:
            fk += np.outer(np.exp(-0.5 * k2 * env.sigma[n] ** 2) * phase, force[n])
        if dipole is not None:
            fk += 1j * (k @ dipole[n].T) * (np.exp(-0.5 * k2 * env.sigma_dipole[n] ** 2) * phase)[:, None]
    proj = fk - k * (np.einsum("ki,ki->k", k, fk) / k2)[:, None]
    return k, proj / (mu * k2)[:, None], env


def moments(size, mu, positions, radii, force=None, dipole=None) -> forcing.Moments:
    """V (N,3), Omega (N,3), E (N,3,3) of the periodic FCM disturbance (eqs 2-13, 2-14, 2-11)."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    k, uk, env = fluid_modes(size, mu, positions, radii, force, dipole)
    k2 = np.einsum("ki,ki->k", k, k)
    vol = float(np.prod(size))
    n = positions.shape[0]
    vel, dmom = np.zeros((n, 3)), np.zeros((n, 3, 3))
    for m in range(n):
        phase = np.exp(1j * k @ positions[m])
        g = np.exp(-0.5 * k2 * env.sigma[m] ** 2) * phase
        gd = np.exp(-0.5 * k2 * env.sigma_dipole[m] ** 2) * phase
        vel[m] = np.real(uk.T @ g) / vol
        dmom[m] = np.real(np.einsum("ki,kj,k->ij", uk, 1j * k, gd)) / vol
    omega, strain = forcing.velocity_gradient_moments_to(dmom)
    return forcing.Moments(vel, omega, strain)


def field(size, mu, positions, radii, points, force=None, dipole=None) -> np.ndarray:
    """The periodic disturbance velocity at points (M,3): (M,3)."""
    k, uk, _ = fluid_modes(size, mu, np.asarray(positions, float).reshape(-1, 3), radii, force, dipole)
    phase = np.exp(1j * np.asarray(points, float) @ k.T)  # (M,K)
    return np.real(phase @ uk) / float(np.prod(size))
