"""FFT Stokes solver of the FCM disturbance flow in a triply periodic box.

This is the solver the thesis used (section 2-2, point 4): the force density of eq 2-9,

    f_i(x) = sum_n F_i Delta(x - Y_n) + G_ij d/dx_j Delta'(x - Y_n),

is sampled on a uniform grid of nx x ny x nz points x_q = (i dx, j dy, k dz), transformed by real
FFTs, and the Stokes equations (2-1, 2-2) are solved mode by mode,

    u_hat(k) = (I - k k / k^2) f_hat(k) / (mu k^2),     u_hat(0) = 0,

i.e. the mean force density is removed and the disturbance has zero mean velocity (the
convention every periodic backend of this project reports).  The particle moments V, Omega, E
(eqs 2-11, 2-13, 2-14) are filtered back with the *same* truncated kernels at the *same* grid
points, weight dx dy dz, as :func:`fcmfem.forcing.filter_points` defines them.  Spreading and
filtering are then exact adjoints and the discrete operator is real symmetric (the Nyquist planes
are zeroed so that every retained mode k has its partner -k), hence a symmetric mobility matrix.

Spreading and filtering loop over particles and over the grid points inside each particle's
cutoff sphere (``truncation * sigma``), with periodic wrap: cost O(N (cutoff/dx)^3), linear in N.
The Gaussians are separable, so per particle only 1D exponentials are evaluated; the 3D loop is
multiplications.  Spreading runs in parallel over (x, y) blocks coloured so that no two blocks
of one colour touch the same grid points; filtering runs in parallel over particles.

A sampled Gaussian of width sigma >= ~1.5 dx integrates to 1 to many digits (the trapezoid rule
on a periodic grid is spectrally accurate: relative error ~ exp(-2 pi^2 sigma^2 / dx^2)), and the
modes lost beyond the Nyquist wavenumber weigh ~ exp(-pi^2 sigma^2 / dx^2): results converge
exponentially with the grid (tests/test_spectral.py fits that rate).  The dipole envelope
sigma' = 0.81 sigma converges more slowly than the monopole, so sigma'/dx sets the resolution.

Truncation (4000 spheres at phi = 0.15, sigma = 1.5 dx, benchmarks/bench_spectral.py table 2,
max error over particles relative to the RMS, against 9 sigma): the default 6 sigma
(``defaults.TRUNCATION``) costs 4e-7 in V and 1e-7 in Omega and E; 5 sigma costs 8e-5 /
2e-5 / 3e-5 for 0.58 of the stencil points; 4 sigma 6e-3 / 2e-3 / 3e-3 for 0.30 of them.

Cost: the stencils of a dense suspension cover the grid several times over (at the thesis scale,
3054 points per particle x 4000 particles = 5.8 x 128^3), and each point costs about 12
multiply-adds to spread and again to filter, comparable to the per-point work of the six FFTs.

Single-sphere truths the tests use (cubic box of side L, exact up to exponentially small terms):
V 6 pi mu a / F = 1 - 2.8373 a/L + 4 (a/L)^3 (Hasimoto's constant; the cubic term is the k = 0
mode of the Gaussian's exp(-k^2 sigma^2) - 1), Omega 8 pi mu a^3 / T = 1 - (4 pi/3)(a/L)^3.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numba
import numpy as np
import scipy.fft
from numpy.typing import ArrayLike

from . import defaults, forcing, spectral_kernels
from .forcing import Envelopes, Moments, velocity_gradient_moments_to

log = logging.getLogger(__name__)

#: sigma/dx below which an envelope counts as under-resolved (the thesis used sigma = 1.5 dx).
MIN_POINTS_PER_SIGMA = 1.0
#: sigma/dx of the thesis's runs, quoted in warnings as the recommended resolution.
THESIS_POINTS_PER_SIGMA = 1.5


# ----------------------------------------------------------------------------------------------
# The backend
# ----------------------------------------------------------------------------------------------


@dataclass
class SolveTimings:
    """Wall-clock seconds of the phases of the last solve."""

    spread: float = 0.0
    forward_fft: float = 0.0
    project: float = 0.0
    inverse_fft: float = 0.0
    filter: float = 0.0

    @property
    def total(self) -> float:
        return self.spread + self.forward_fft + self.project + self.inverse_fft + self.filter


@dataclass
class SpreadingBlocks:
    """Particles sorted into (x, y) blocks for race-free parallel spreading."""

    order: np.ndarray
    starts: np.ndarray
    colors: np.ndarray


class SpectralBackend:
    """Triply periodic FFT Stokes solver implementing :class:`fcmfem.mobility.StokesBackend`.

    Args:
        size: (3,) box lengths Lx, Ly, Lz; the box is [0,Lx) x [0,Ly) x [0,Lz).
        viscosity: dynamic viscosity mu.
        grid: (nx, ny, nz) grid points.
        truncation: envelope cutoff in monopole sigmas (``defaults.TRUNCATION``).
        workers: threads for the FFTs and the numba kernels (None: numba's default count).

    The grid, wavenumbers and buffers are built once; each :meth:`solve` spreads, transforms,
    projects, transforms back and filters.
    """

    def __init__(
        self,
        size: ArrayLike,
        viscosity: float,
        grid: tuple[int, int, int],
        truncation: float = defaults.TRUNCATION,
        workers: int | None = None,
    ) -> None:
        self.size = np.asarray(size, dtype=float).reshape(3)
        self.viscosity = float(viscosity)
        self.grid = tuple(int(n) for n in grid)
        if len(self.grid) != 3 or min(self.grid) < 2:
            raise ValueError(f"grid must be three integers >= 2, got {grid!r}")
        if np.any(self.size <= 0.0) or self.viscosity <= 0.0:
            raise ValueError("size and viscosity must be positive")
        self.truncation = float(truncation)
        self.workers = int(workers) if workers is not None else numba.config.NUMBA_NUM_THREADS
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers!r}")
        self.spacing = self.size / np.asarray(self.grid)
        nx, ny, nz = self.grid
        self._kx = 2.0 * np.pi * np.fft.fftfreq(nx, d=self.spacing[0])
        self._ky = 2.0 * np.pi * np.fft.fftfreq(ny, d=self.spacing[1])
        self._kz = 2.0 * np.pi * np.fft.rfftfreq(nz, d=self.spacing[2])
        self._keep = tuple(_non_nyquist(n, full) for n, full in zip(self.grid, (True, True, False)))
        self._force_grid = np.zeros((3, nx, ny, nz))
        self._u_hat: np.ndarray | None = None
        self._u: np.ndarray | None = None
        self.solves = 0
        self.timings = SolveTimings()

    # -- protocol ----------------------------------------------------------------------------

    def solve(
        self,
        positions: np.ndarray,
        radii: np.ndarray,
        force: np.ndarray | None,
        dipole: np.ndarray | None,
        want_strain: bool = True,
        rtol: float | None = None,
    ) -> Moments:
        """Disturbance moments V (N,3), Omega (N,3), E (N,3,3) of the flow forced by F (N,3), G (N,3,3).

        The FFT solve is exact to round-off, so an accuracy ``rtol`` the caller would accept is
        not needed here.
        """
        pos = self.wrap_positions(positions)
        n = pos.shape[0]
        # Particles are visited in a space-filling-curve order: neighbours share grid cache lines,
        # 1.5-2x faster spreading/filtering for a large random suspension (measured at 128^3).
        order = self.spatial_order(pos)
        pos = np.ascontiguousarray(pos[order])
        radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,))[order]
        env = Envelopes.from_radii(radii, self.truncation)
        use_f, use_g = force is not None, dipole is not None
        f_arr = np.zeros((n, 3))
        if use_f:
            f_arr = np.ascontiguousarray(np.asarray(force, dtype=float).reshape(n, 3)[order])
        gs = np.zeros((n, 3, 3))
        if use_g:
            g = np.asarray(dipole, dtype=float).reshape(n, 3, 3)[order]
            gs = np.ascontiguousarray(-g / env.sigma_dipole[:, None, None] ** 2)
        numba.set_num_threads(min(self.workers, numba.config.NUMBA_NUM_THREADS))

        t0 = time.perf_counter()
        self.spread_to_grid(pos, env, f_arr, gs, use_f, use_g)
        t1 = time.perf_counter()
        fh = scipy.fft.rfftn(self._force_grid, axes=(1, 2, 3), workers=self.workers)
        t2 = time.perf_counter()
        spectral_kernels.project(fh, self._kx, self._ky, self._kz, 1.0 / self.viscosity, *self._keep)
        t3 = time.perf_counter()
        self._u_hat = fh
        self._u = scipy.fft.irfftn(fh, s=self.grid, axes=(1, 2, 3), workers=self.workers)
        t4 = time.perf_counter()
        moments = _unpermute(self.filter_grid(self._u, pos, env, want_strain), order)
        t5 = time.perf_counter()

        self.timings = SolveTimings(t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)
        self.solves += 1
        log.debug("spectral solve %d: %d particles, %s", self.solves, n, self.timings)
        return moments

    def report(self) -> dict:
        """Solver description for results.json."""
        t = self.timings
        return {
            "backend": "spectral",
            "grid": list(self.grid),
            "points": int(np.prod(self.grid)),
            "size": self.size.tolist(),
            "truncation_sigmas": self.truncation,
            "solves": self.solves,
            "last_timings_s": {
                "spread": t.spread,
                "forward_fft": t.forward_fft,
                "project": t.project,
                "inverse_fft": t.inverse_fft,
                "filter": t.filter,
                "total": t.total,
            },
        }

    def warnings(self, positions: np.ndarray, radii: np.ndarray) -> list[str]:
        """Resolution and box-size warnings for particles of these radii (positions unused: uniform grid)."""
        radii = np.atleast_1d(np.asarray(radii, dtype=float))
        out: list[str] = []
        if radii.size == 0:
            return out
        h = float(self.spacing.max())
        a_min = float(radii.min())
        for name, sig in (("sigma", float(forcing.monopole_sigma(a_min))), ("sigma'", float(forcing.dipole_sigma(a_min)))):
            ratio = sig / h
            if ratio < MIN_POINTS_PER_SIGMA:
                need = np.ceil(self.size * THESIS_POINTS_PER_SIGMA / sig).astype(int)
                out.append(
                    f"grid under-resolves the envelope {name} = {sig:.4g} of radius {a_min:.4g}: "
                    f"{name}/dx = {ratio:.2f} < {MIN_POINTS_PER_SIGMA}; relative errors ~ "
                    f"exp(-pi^2 ({name}/dx)^2) = {np.exp(-(np.pi * ratio) ** 2):.1e}. Need at least "
                    f"{MIN_POINTS_PER_SIGMA} point per {name} ({THESIS_POINTS_PER_SIGMA} as in the thesis: "
                    f"grid >= {need.tolist()})"
                )
        cut = self.truncation * float(forcing.monopole_sigma(radii.max()))
        if cut > 0.5 * float(self.size.min()):
            out.append(
                f"envelope cutoff {cut:.4g} ({self.truncation} sigma of radius {radii.max():.4g}) exceeds half the "
                f"smallest box length {0.5 * self.size.min():.4g}: the envelope is cut at the minimum image"
            )
        return out

    # -- fields ------------------------------------------------------------------------------

    @property
    def force_density(self) -> np.ndarray:
        """(3, nx, ny, nz) force density of the last spreading (eq 2-9), a view of the work grid."""
        return self._force_grid

    def velocity_field(self) -> np.ndarray:
        """Disturbance velocity of the last solve on the grid, shape (3, nx, ny, nz)."""
        if self._u is None:
            raise RuntimeError("no solve yet")
        return self._u

    def grid_points(self) -> np.ndarray:
        """Coordinates of the grid points, shape (nx, ny, nz, 3): x_q = (i dx, j dy, k dz)."""
        axes = [np.arange(n) * h for n, h in zip(self.grid, self.spacing)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)

    def sample_velocity(self, points: np.ndarray) -> np.ndarray:
        """Disturbance velocity of the last solve at points (M,3), by trigonometric interpolation.

        Exact (to round-off) at grid points; elsewhere it is the band-limited field of the solve,
        whose error is that of the solve itself (spectrally small when sigma is resolved).
        Cost O(M nx ny nz / 2).
        """
        if self._u_hat is None:
            raise RuntimeError("no solve yet")
        pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        nz = self.grid[2]
        weight_z = np.full(self._kz.size, 2.0)
        weight_z[0] = 1.0
        if nz % 2 == 0:
            weight_z[-1] = 1.0
        out = np.empty_like(pts)
        spectral_kernels.trig_interpolate(self._u_hat, self._kx, self._ky, self._kz, weight_z.astype(complex), pts,
                                          1.0 / np.prod(self.grid), out)
        return out

    # -- building blocks (public for tests and benchmarks) -------------------------------------

    def spread_to_grid(
        self,
        pos,
        env: Envelopes,
        force,
        gs,
        use_f: bool = True,
        use_g: bool = True,
        parallel: bool | None = None,
        clear: bool = True,
    ) -> np.ndarray:
        """Force density of eq 2-9 on the grid, (3,nx,ny,nz), in the reused buffer.

        pos (N,3) wrapped into the box, force (N,3), gs (N,3,3) = -G / sigma'^2.  ``parallel``:
        use the coloured blocks (default: when numba has more than one thread and the box holds
        at least 2 x 2 blocks two stencils wide).  ``clear=False`` adds to the buffer.
        """
        f = self._force_grid
        if clear:
            f.fill(0.0)
        if not (use_f or use_g) or pos.shape[0] == 0:
            return f
        h = tuple(float(x) for x in self.spacing)
        if parallel is None:
            parallel = numba.get_num_threads() > 1
        blocks = self.spreading_blocks(pos, float(env.cutoff.max())) if parallel else None
        args = (pos, env.sigma, env.sigma_dipole, env.cutoff, force, gs, h, self.grid, f, use_f, use_g)
        if blocks is None:
            spectral_kernels.spread_serial(*args)
        else:
            spectral_kernels.spread_colored(blocks.order, blocks.starts, blocks.colors, *args)
        return f

    def filter_grid(self, u: np.ndarray, pos: np.ndarray, env: Envelopes, want_strain: bool = True) -> Moments:
        """Moments V, Omega, E of a grid velocity u (3,nx,ny,nz) at particles pos (N,3) (wrapped)."""
        n = pos.shape[0]
        vel = np.zeros((n, 3))
        amom = np.zeros((n, 3, 3))
        h = tuple(float(x) for x in self.spacing)
        spectral_kernels.filter(pos, env.sigma, env.sigma_dipole, env.cutoff, h, self.grid, u, want_strain, vel, amom)
        return _moments(vel, amom, env, want_strain)

    # -- helpers -----------------------------------------------------------------------------

    def spatial_order(self, pos: np.ndarray) -> np.ndarray:
        """Permutation (N,) of particles pos (N,3) along a Morton (Z-order) curve of grid cells 8 points wide."""
        cells = (pos / (8.0 * self.spacing)).astype(np.int64)
        key = np.zeros(pos.shape[0], dtype=np.int64)
        for bit in range(20):
            for axis in range(3):
                key |= ((cells[:, axis] >> bit) & 1) << (3 * bit + axis)
        return np.argsort(key, kind="stable")

    def wrap_positions(self, positions: np.ndarray) -> np.ndarray:
        """Positions (N,3) wrapped into the box [0, L), as contiguous float64."""
        pos = np.asarray(positions, dtype=float).reshape(-1, 3)
        return np.ascontiguousarray(np.mod(pos, self.size))

    def spreading_blocks(self, pos: np.ndarray, cutoff: float) -> SpreadingBlocks | None:
        """Colour (x, y) blocks at least 2 stencils wide; None when the box is too small for 2 x 2."""
        nb = []
        for axis in range(2):
            width = 2 * (math.ceil(cutoff / self.spacing[axis]) + 1) + 1
            count = self.grid[axis] // width
            nb.append(count - count % 2)
        if min(nb) < 2:
            return None
        bx = np.minimum((pos[:, 0] / self.size[0] * nb[0]).astype(np.int64), nb[0] - 1)
        by = np.minimum((pos[:, 1] / self.size[1] * nb[1]).astype(np.int64), nb[1] - 1)
        block = bx * nb[1] + by
        order = np.argsort(block, kind="stable")
        starts = np.searchsorted(block[order], np.arange(nb[0] * nb[1] + 1))
        ids = np.arange(nb[0] * nb[1])
        colour = (ids // nb[1]) % 2 * 2 + (ids % nb[1]) % 2
        # nb[0], nb[1] even: each colour holds the same number of blocks
        colors = np.stack([ids[colour == c] for c in range(4)]).astype(np.int64)
        return SpreadingBlocks(order.astype(np.int64), starts.astype(np.int64), colors)


def _moments(vel: np.ndarray, amom: np.ndarray, env: Envelopes, want_strain: bool) -> Moments:
    """Moments from the kernel sums: D = A / sigma'^2 of the envelope filtered (N,3,3)."""
    omega, strain = velocity_gradient_moments_to(amom / env.sigma_dipole[:, None, None] ** 2)
    return Moments(vel, omega, strain if want_strain else None)


def _unpermute(m: Moments, order: np.ndarray) -> Moments:
    """Moments of particles listed in ``order`` back in the caller's order."""
    inv = np.empty_like(order)
    inv[order] = np.arange(order.size)
    strain = None if m.strain is None else m.strain[inv]
    return Moments(m.velocity[inv], m.angular_velocity[inv], strain)


def _non_nyquist(n: int, full: bool) -> np.ndarray:
    """Mask of the retained modes along one axis: all but the Nyquist index n/2 (even n)."""
    m = n if full else n // 2 + 1
    keep = np.ones(m, dtype=np.bool_)
    if n % 2 == 0:
        keep[n // 2] = False
    return keep
