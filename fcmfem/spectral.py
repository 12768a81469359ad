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
multiplications over contiguous z runs.  Everything that depends on the configuration alone
(order, windows, 1D factors, row ranges, tile lists: ``spectral_stencils``) is built once per
configuration and reused by every solve there, which is what the rigidity iteration does
(``mobility.solve_mobility``: one configuration, tens of solves).  Spreading and filtering run in
parallel over tiles of grid columns small enough to stay in a core's cache.

A sampled Gaussian of width sigma >= ~1.5 dx integrates to 1 to many digits (the trapezoid rule
on a periodic grid is spectrally accurate: relative error ~ exp(-2 pi^2 sigma^2 / dx^2)), and the
modes lost beyond the Nyquist wavenumber weigh ~ exp(-pi^2 sigma^2 / dx^2): results converge
exponentially with the grid (tests/test_spectral.py fits that rate).  The dipole envelope
sigma' = 0.81 sigma converges more slowly than the monopole, so sigma'/dx sets the resolution.

Truncation (4000 spheres at phi = 0.15, sigma = 1.5 dx, benchmarks/bench_spectral.py table 2,
max error over particles relative to the RMS, against 9 sigma): the default 6 sigma
(``defaults.TRUNCATION``) costs 4e-7 in V and 1e-7 in Omega and E; 5 sigma costs 8e-5 /
2e-5 / 3e-5 for 0.58 of the stencil points; 4 sigma 6e-3 / 2e-3 / 3e-3 for 0.30 of them.  A
dipole ball of its own (``dipole_truncation``) of 6 sigma' raises the Omega and E errors to 2e-6,
6.5 sigma' to 2e-7; 7 sigma' keeps them for 0.83 of the dipole points (the default stays 6 sigma).

Inexact solves: a solve asked for a relative accuracy rtol (the rigidity iteration's products)
runs in single precision where its round-off fits, cuts its envelopes to the smallest truncation
whose error bound is within what is left (``truncation_for``, built as a level of the
configuration's stencils), and sums its filter in float where that costs no larger truncation
(``SpectralBackend.plan``).  A single-precision solve on a grid whose z extent is a power of two
does its z transforms in the compiled kernels' tiles (``native/column_fft.h``), which saves the
two passes over the grid pocketfft's z transforms make; pocketfft does the x and y passes.

Cost (docs/spectral.md, benchmarks/bench_spectral.py): ``report()['solve_over_bare_fft']`` is a
solve against the bare FFTs it needs (3 rfftn + 3 irfftn in double, scipy's pocketfft, timed by
the backend at construction, ``report()['bare_fft_s']``); the stencils cover the grid 5.8 times
at 6 sigma (3054 points per sphere) and spreading and filtering an exact product cost about half
the six FFTs.

Single-sphere truths the tests use (cubic box of side L, exact up to exponentially small terms):
V 6 pi mu a / F = 1 - 2.8373 a/L + 4 (a/L)^3 (Hasimoto's constant; the cubic term is the k = 0
mode of the Gaussian's exp(-k^2 sigma^2) - 1), Omega 8 pi mu a^3 / T = 1 - (4 pi/3)(a/L)^3.
"""

from __future__ import annotations

import functools
import logging
import time
from dataclasses import dataclass, fields

import numba
import numpy as np
from numpy.typing import ArrayLike

from . import defaults, forcing, spectral_kernels, spectral_native
from .forcing import Moments, velocity_gradient_moments_to
from .spectral_fft import (bare_fft_seconds, irfftn_into, keep_large_arrays_on_the_heap, rfftn_into,
                           transform_buffers, xy_into, z_irfft_into)
from .spectral_stencils import Stencils, build_stencils

log = logging.getLogger(__name__)

#: sigma/dx below which an envelope counts as under-resolved (the thesis used sigma = 1.5 dx).
MIN_POINTS_PER_SIGMA = 1.0
#: sigma/dx of the thesis's runs, quoted in warnings as the recommended resolution.
THESIS_POINTS_PER_SIGMA = 1.5
#: Truncations (monopole sigmas) an inexact solve may cut its envelopes to, smallest first.
TRUNCATION_LADDER = (4.0, 4.5, 5.0, 5.5)
#: Measured prefactor of the truncation error bound (``truncation_error``).
TRUNCATION_ERROR_SCALE = 5.0
#: Bound on the relative error a single-precision solve (float32 grids and transforms, spreading
#: summed in float by the compiled kernels) adds to V, Omega and E: measured 4e-7 to 8e-7, max over
#: particles relative to the RMS, on 32^3 to 64^3 (tests/test_spectral_levels.py).
SINGLE_PRECISION_ERROR = 2e-6
#: Bound on the relative error of a single-precision solve whose filter also sums in float (the
#: compiled kernels, ``spectral_native.filter``): measured 4e-7 to 1.6e-6, largest in E, where the
#: sums cancel (tests/test_spectral_levels.py).
FLOAT_SUMS_ERROR = 1e-5


#: Error bound of each precision of a solve (``SpectralBackend.plan``).
PRECISION_ERROR = {"double": 0.0, "single": SINGLE_PRECISION_ERROR, "single_sums": FLOAT_SUMS_ERROR}


# ----------------------------------------------------------------------------------------------
# Truncation of inexact solves
# ----------------------------------------------------------------------------------------------


def truncation_error(n: float) -> float:
    """Bound on the relative error of V, Omega and E from envelopes cut at n sigma: 5 n exp(-n^2/2).

    n exp(-n^2/2) is how the mass of a 3D Gaussian beyond n sigma falls for large n
    (sqrt(2/pi) n exp(-n^2/2) + erfc(n/sqrt(2))); the factor is measured.  Against 9 sigma, the
    largest error of the three moments (max over particles relative to their RMS) was 6.4e-3,
    8.1e-5 and 3.7e-7 at 4, 5 and 6 sigma (benchmarks/bench_spectral.py table 2, 4000 spheres,
    sigma = 1.5 dx), under the bound's 6.7e-3, 9.3e-5 and 4.6e-7;
    tests/test_spectral_levels.py measures the errors again on its own scene, below the bound
    and above a tenth of it.
    """
    return TRUNCATION_ERROR_SCALE * n * float(np.exp(-0.5 * n * n))


def truncation_for(rtol: float | None, base: float) -> float:
    """The smallest truncation of ``TRUNCATION_LADDER`` below ``base`` whose error bound is within
    rtol, else ``base`` (rtol None: an exact solve is asked for)."""
    if rtol is None:
        return base
    for n in TRUNCATION_LADDER:
        if n < base and truncation_error(n) <= rtol:
            return n
    return base


def plan_solve(rtol: float | None, base: float, adaptive_truncation: bool = True, adaptive_precision: bool = True,
               float_sums: bool = True) -> tuple[str, float]:
    """The precision and the truncation (monopole sigmas) of a solve asked for a relative accuracy rtol
    of its moments (None: exact, in double at the scene's truncation ``base``).

    Precisions: "double"; "single" (float32 grids and transforms, spreading summed in float,
    filtering in double); "single_sums" (the filter's sums in float too: the compiled kernels,
    ``float_sums``).  Their error bounds (``PRECISION_ERROR``) and the truncation's
    (``truncation_error``) add up to within rtol, chosen in the order of what they save: the
    transforms' precision first (the FFTs are most of a solve; single where rtol allows its
    round-off), then the smallest truncation of the ladder within what is left
    (``truncation_for``), then float sums where their larger error leaves that truncation as it
    is.  Not adaptive in one: double, or the scene's truncation.
    """
    if rtol is None:
        return "double", base

    def level(error: float) -> float:
        return truncation_for(rtol - error, base) if adaptive_truncation else base

    if not adaptive_precision or rtol < SINGLE_PRECISION_ERROR:
        return "double", level(0.0)
    cut = level(SINGLE_PRECISION_ERROR)
    if float_sums and rtol >= FLOAT_SUMS_ERROR and level(FLOAT_SUMS_ERROR) == cut:
        return "single_sums", cut
    return "single", cut


def resolution_warnings(size: np.ndarray, h: float, truncation: float, radii: ArrayLike) -> list[str]:
    """Warnings for spheres of these radii on a grid of largest spacing h in a box of lengths size (3,):
    under-resolved envelopes (sigma/dx below ``MIN_POINTS_PER_SIGMA``) and cutoffs past half the box."""
    radii = np.atleast_1d(np.asarray(radii, dtype=float))
    out: list[str] = []
    if radii.size == 0:
        return out
    a_min = float(radii.min())
    for name, sig in (("sigma", float(forcing.monopole_sigma(a_min))), ("sigma'", float(forcing.dipole_sigma(a_min)))):
        ratio = sig / h
        if ratio < MIN_POINTS_PER_SIGMA:
            need = np.ceil(size * THESIS_POINTS_PER_SIGMA / sig).astype(int)
            out.append(
                f"grid under-resolves the envelope {name} = {sig:.4g} of radius {a_min:.4g}: "
                f"{name}/dx = {ratio:.2f} < {MIN_POINTS_PER_SIGMA}; relative errors ~ "
                f"exp(-pi^2 ({name}/dx)^2) = {np.exp(-(np.pi * ratio) ** 2):.1e}. Need at least "
                f"{MIN_POINTS_PER_SIGMA} point per {name} ({THESIS_POINTS_PER_SIGMA} as in the thesis: "
                f"grid >= {need.tolist()})"
            )
    cut = truncation * float(forcing.monopole_sigma(radii.max()))
    if cut > 0.5 * float(size.min()):
        out.append(
            f"envelope cutoff {cut:.4g} ({truncation} sigma of radius {radii.max():.4g}) exceeds half the "
            f"smallest box length {0.5 * size.min():.4g}: the envelope is cut at the minimum image"
        )
    return out


# ----------------------------------------------------------------------------------------------
# Timings
# ----------------------------------------------------------------------------------------------


@dataclass
class SolveTimings:
    """Wall-clock seconds of the phases of a solve (or their sums over solves)."""

    stencils: float = 0.0
    spread: float = 0.0
    forward_fft: float = 0.0
    project: float = 0.0
    inverse_fft: float = 0.0
    filter: float = 0.0
    other: float = 0.0

    @property
    def total(self) -> float:
        return sum(getattr(self, f.name) for f in fields(self))

    def add(self, other: "SolveTimings") -> None:
        for f in fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))

    def as_dict(self, scale: float = 1.0) -> dict[str, float]:
        out = {f.name: scale * getattr(self, f.name) for f in fields(self)}
        out["total"] = scale * self.total
        return out


_WARM = False


def warm_kernels() -> None:
    """Load (or compile) the numba kernels once per process with a one-particle solve on an 8^3 grid.

    A backend calls it at construction, so the one-time JIT cost lands in the run's set-up rather
    than in its first solve.
    """
    global _WARM
    if not _WARM:
        _WARM = True
        be = SpectralBackend([4.0] * 3, 1.0, (8, 8, 8), time_fft=False)
        for rtol in (None, 1.0):  # the exact solve, and a cut one (``Stencils.at``)
            be.solve(np.full((1, 3), 2.0), [0.5], np.ones((1, 3)), np.ones((1, 3, 3)), rtol=rtol)


# ----------------------------------------------------------------------------------------------
# The backend
# ----------------------------------------------------------------------------------------------


def transform_and_project(grid: np.ndarray, fh: np.ndarray, u: np.ndarray, k: tuple, fused: str, workers: int,
                          threads: int) -> tuple[float, float]:
    """The forward transforms, the projection u_hat = (I - k k/k^2) f_hat / (mu k^2) (eq 2-10) and the
    inverse transforms of one solve; returns the clock (``time.perf_counter``) after the first two.

    fused "none": grid (3,nx,ny,nz) -> fh (3,nx,ny,nz//2+1) -> u (3,nx,ny,nz) by pocketfft; "z": fh
    holds z spectra (the tiles did the z transforms) and pocketfft does the x-y passes in place;
    "planes": the compiled plane stages do those and the projection (``spectral_native.plane_fft``;
    the x passes are timed with the projection).  k: ``SpectralBackend.projection_wavenumbers``.
    """
    if fused == "planes":
        spectral_native.plane_fft(fh, "forward_y", k, threads)
    elif fused == "z":
        xy_into(fh, fh, True, workers)
    else:
        rfftn_into(grid, fh, workers)
    t_forward = time.perf_counter()
    if fused == "planes":
        spectral_native.plane_fft(fh, "x_project", k, threads)
    else:
        spectral_kernels.project(fh, *k)
    t_project = time.perf_counter()
    if fused == "planes":
        spectral_native.plane_fft(fh, "inverse_y", k, threads)
    elif fused == "z":
        xy_into(fh, fh, False, workers)  # fh: the z spectra of u
    else:
        irfftn_into(fh, u, workers)
    return t_forward, t_project


class SpectralBackend:
    """Triply periodic FFT Stokes solver implementing :class:`fcmfem.mobility.StokesBackend`.

    Args:
        size: (3,) box lengths Lx, Ly, Lz; the box is [0,Lx) x [0,Ly) x [0,Lz).
        viscosity: dynamic viscosity mu.
        grid: (nx, ny, nz) grid points.
        truncation: envelope cutoff in monopole sigmas (``defaults.TRUNCATION``).
        dipole_truncation: cutoff of the dipole terms in dipole sigmas (None: the monopole's
            cutoff ``truncation * sigma``; never larger than it).
        workers: threads for the FFTs and the numba kernels (None: numba's default count).
        time_fft: time the bare FFTs once at construction for :meth:`report` (and load the
            numba kernels then, not in the first solve).
        native: spread and filter with the compiled kernels (``spectral_native``); None: where
            they can be built, else the numba kernels.
        adaptive_truncation: a solve asked for a relative accuracy ``rtol`` (the rigidity
            iteration's inexact products) cuts the envelopes at the smallest truncation that
            meets it (``truncation_for``); False: every solve at ``truncation``.
        adaptive_precision: such a solve runs in single precision where rtol allows its
            round-off (:meth:`plan`); False: every solve in double.

    The grid, wavenumbers and buffers are built once, the stencils once per configuration;
    each :meth:`solve` spreads, transforms, projects, transforms back and filters.  Attribute
    ``fused``: single-precision solves do their z transforms in the compiled kernels' tiles
    (AVX2, nz a power of two from 16; set it False to compare); ``fused_xy``: such solves run
    their x and y passes and the projection in the compiled kernels too (``native/plane_fft.h``;
    nx and ny powers of two from 8; set it False to run them in pocketfft and numba).
    """

    def __init__(
        self,
        size: ArrayLike,
        viscosity: float,
        grid: tuple[int, int, int],
        truncation: float = defaults.TRUNCATION,
        dipole_truncation: float | None = None,
        workers: int | None = None,
        time_fft: bool = True,
        native: bool | None = None,
        adaptive_truncation: bool = True,
        adaptive_precision: bool = True,
    ) -> None:
        self.size = np.asarray(size, dtype=float).reshape(3)
        self.viscosity = float(viscosity)
        self.grid = tuple(int(n) for n in grid)
        if len(self.grid) != 3 or min(self.grid) < 2:
            raise ValueError(f"grid must be three integers >= 2, got {grid!r}")
        if np.any(self.size <= 0.0) or self.viscosity <= 0.0:
            raise ValueError("size and viscosity must be positive")
        self.truncation = float(truncation)
        self.dipole_truncation = None if dipole_truncation is None else float(dipole_truncation)
        if self.truncation <= 0.0 or (self.dipole_truncation is not None and self.dipole_truncation <= 0.0):
            raise ValueError("truncations must be positive")
        self.workers = int(workers) if workers is not None else numba.config.NUMBA_NUM_THREADS
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers!r}")
        self.threads = min(self.workers, numba.config.NUMBA_NUM_THREADS)
        self.adaptive_truncation = bool(adaptive_truncation)
        self.adaptive_precision = bool(adaptive_precision)
        self.truncation_solves: dict[str, int] = {}
        if native and not spectral_native.available():
            raise RuntimeError("the compiled spectral kernels were asked for but cannot be built (see the log)")
        self.native = spectral_native.available() if native is None else bool(native)
        self._scratch = spectral_native.Scratch() if self.native else None
        self._level_rows = functools.partial(spectral_native.level_rows, threads=self.threads) if self.native else None
        self.spacing = self.size / np.asarray(self.grid)
        nx, ny, nz = self.grid
        self._kx = 2.0 * np.pi * np.fft.fftfreq(nx, d=self.spacing[0])
        self._ky = 2.0 * np.pi * np.fft.fftfreq(ny, d=self.spacing[1])
        self._kz = 2.0 * np.pi * np.fft.rfftfreq(nz, d=self.spacing[2])
        keep = tuple(_non_nyquist(n, full) for n, full in zip(self.grid, (True, True, False)))
        self._inv_k2 = spectral_kernels.inverse_k2(self._kx, self._ky, self._kz, *keep)
        # the three large arrays of a solve, reused by every solve: on this VM a first touch costs
        # ~4 us per 4 KiB page, and the first solve of a 128^3 run spent 0.34 s (0.17 s after it)
        self._force_grid, self._u_hat, self._u = transform_buffers(self.grid)
        self._single: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # allocated when first used
        self._k32: tuple | None = None
        self._last: _LastSolve | None = None
        #: single-precision solves transform along z in the compiled kernels' tiles
        self.fused = self.native and spectral_native.fused_supported(self.grid[2])
        #: fused solves run their x and y passes and the projection in the compiled kernels too
        self.fused_xy = self.fused and spectral_native.plane_supported(nx, ny)
        self.precision_solves = {p: 0 for p in PRECISION_ERROR}
        self._stencils: Stencils | None = None
        self.solves = 0
        self.stencil_builds = 0
        self.timings = SolveTimings()
        self.timings_sum = SolveTimings()
        self.bare_fft_s = None
        keep_large_arrays_on_the_heap()
        if time_fft:
            warm_kernels()
            # on this backend's own buffers, which the timing touches first (set-up, not the solves)
            self.bare_fft_s = bare_fft_seconds(self.grid, self.workers, work=(self._force_grid, self._u_hat, self._u))
            if self.adaptive_precision:
                for a in self._work_arrays(True):
                    a.fill(0.0)  # their pages too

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

        The FFT solve is exact to round-off; what an accuracy ``rtol`` (relative, of the moments)
        buys is single precision and a smaller truncation of the envelopes (:meth:`plan`), each
        where this backend is adaptive in it.
        """
        t0 = time.perf_counter()
        numba.set_num_threads(self.threads)
        built = self._stencils
        st = self.stencils_for(positions, radii)
        rebuilt = st is not built
        precision, level = self.plan(rtol)
        single = precision != "double"
        if level < self.truncation:
            rebuilt = rebuilt or level not in st.levels
            st = st.at(level, fill=self._level_rows)
        key = f"{level:g}"
        self.truncation_solves[key] = self.truncation_solves.get(key, 0) + 1
        grid, fh, u = self._work_arrays(single)
        self.precision_solves[precision] += 1
        t1 = time.perf_counter()
        n = st.n
        use_f, use_g = force is not None, dipole is not None
        f_arr = np.ascontiguousarray(np.asarray(force, dtype=float).reshape(n, 3)[st.order]) if use_f else np.zeros((n, 3))
        gs = np.zeros((n, 3, 3))
        if use_g:
            g = np.asarray(dipole, dtype=float).reshape(n, 3, 3)[st.order]
            gs = np.ascontiguousarray(-g / st.env.sigma_dipole[:, None, None] ** 2)
        # fused: the z transforms run in the tiles (spectral_native.spread_spectra, filter_spectra)
        fused, sums = single and self.fused, precision == "single_sums"
        t2 = time.perf_counter()
        if fused:
            spectral_native.spread_spectra(st, f_arr, gs, use_f, use_g, fh, self.threads, self._scratch)
        else:
            self.spread_to_grid(st, f_arr, gs, use_f, use_g, out=grid)
        t3 = time.perf_counter()
        mode = "planes" if fused and self.fused_xy else "z" if fused else "none"
        t4, t5 = transform_and_project(grid, fh, u, self.projection_wavenumbers(single), mode, self.workers,
                                       self.threads)
        self._last = _LastSolve(None if fused else grid, fh, None if fused else u, fused, (st, f_arr, gs, use_f, use_g))
        t6 = time.perf_counter()
        if fused:
            moments = self.filter_spectra(fh, st, want_strain, float_sums=sums)
        else:
            moments = self.filter_grid(u, st, want_strain, float_sums=sums)
        t7 = time.perf_counter()
        moments = _unpermute(moments, st.inverse)
        t8 = time.perf_counter()

        self.timings = SolveTimings(stencils=(t1 - t0) if rebuilt else 0.0, spread=t3 - t2, forward_fft=t4 - t3,
                                    project=t5 - t4, inverse_fft=t6 - t5, filter=t7 - t6,
                                    other=(t2 - t1) + (t8 - t7) + (0.0 if rebuilt else t1 - t0))
        self.timings_sum.add(self.timings)
        self.solves += 1
        log.debug("spectral solve %d: %d particles, %s", self.solves, n, self.timings)
        return moments

    def plan(self, rtol: float | None) -> tuple[str, float]:
        """The precision and truncation of a solve asked for a relative accuracy rtol (``plan_solve``)."""
        return plan_solve(rtol, self.truncation, self.adaptive_truncation, self.adaptive_precision, self.native)

    def report(self) -> dict:
        """Solver description for results.json, with the cost of a solve against the bare FFTs.

        ``mean_timings_s`` are the phases averaged over this backend's solves (the stencils
        phase counts only the solves that rebuilt them; a fused solve's z transforms are in its
        spread and filter phases, and with ``fused_xy`` its x transforms in its projection phase,
        which leaves the y passes as its FFT phases); ``bare_fft_s`` the 3 forward + 3 inverse FFTs alone, timed at
        construction; ``solve_over_bare_fft`` their ratio.
        ``solve_over_own_fft`` is the mean solve over the mean of its own FFT phases (the same
        six transforms, timed inside the same solves): on a machine whose speed drifts between
        the construction and the solves it is the steadier measure of what the solve adds.
        """
        mean = self.timings_sum.as_dict(1.0 / self.solves) if self.solves else SolveTimings().as_dict()
        ratio = mean["total"] / self.bare_fft_s if self.solves and self.bare_fft_s else None
        own_fft = mean["forward_fft"] + mean["inverse_fft"]
        own = mean["total"] / own_fft if self.solves and own_fft > 0.0 else None
        return {
            "backend": "spectral",
            "grid": list(self.grid),
            "points": int(np.prod(self.grid)),
            "size": self.size.tolist(),
            "truncation_sigmas": self.truncation,
            "dipole_truncation_sigmas": self.dipole_truncation,
            "adaptive_truncation": self.adaptive_truncation,
            "adaptive_precision": self.adaptive_precision,
            "truncation_solves": dict(self.truncation_solves),
            "precision_solves": dict(self.precision_solves),
            "fused_z_transforms": self.fused,
            "fused_xy_transforms": self.fused_xy,
            "workers": self.workers,
            "kernels": "native" if self.native else "numba",
            "solves": self.solves,
            "stencil_builds": self.stencil_builds,
            "last_timings_s": self.timings.as_dict(),
            "mean_timings_s": mean,
            "bare_fft_s": self.bare_fft_s,
            "solve_over_bare_fft": ratio,
            "solve_over_own_fft": own,
        }

    def warnings(self, positions: np.ndarray, radii: np.ndarray) -> list[str]:
        """Resolution and box-size warnings for particles of these radii (positions unused: uniform grid)."""
        return resolution_warnings(self.size, float(self.spacing.max()), self.truncation, radii)

    # -- fields ------------------------------------------------------------------------------

    @property
    def force_density(self) -> np.ndarray:
        """(3, nx, ny, nz) force density of the last spreading (eq 2-9), a view of the work grid
        (float32 after a single-precision solve; spread again after a fused one, which kept only
        its z transform)."""
        last = self._last
        if last is None:
            return self._force_grid
        if last.force is None:
            last.force = self.spread_to_grid(*last.spread, out=self._work_arrays(True)[0])
        return last.force

    def velocity_field(self) -> np.ndarray:
        """Disturbance velocity of the last solve on the grid, shape (3, nx, ny, nz), float64: the work
        array, overwritten by the next solve (copy it to keep it)."""
        last = self._last
        if last is None:
            raise RuntimeError("no solve yet")
        if last.velocity is None:  # a fused solve: the z spectra are unnormalised in x, y and z
            last.velocity = z_irfft_into(last.spectrum, self._work_arrays(True)[2], 1.0 / np.prod(self.grid),
                                         self.workers)
        return np.asarray(last.velocity, dtype=np.float64)

    def _velocity_spectrum(self) -> np.ndarray:
        """u_hat (3,nx,ny,nz//2+1) of the last solve, unnormalised (a fused solve's transformed again in x, y)."""
        last = self._last
        if not last.xy_inverted:
            return last.spectrum
        uh = xy_into(last.spectrum, np.empty_like(last.spectrum), True, self.workers)
        uh /= self.grid[0] * self.grid[1]
        return uh

    def projection_wavenumbers(self, single: bool) -> tuple:
        """kx (nx,), ky (ny,), kz (nz//2+1,), 1/k^2 (nx,ny,nz//2+1) and 1/mu of the projection
        (``spectral_kernels.project``, ``spectral_native.plane_fft``), in float32 for a
        single-precision solve (mixed with float64 the projection ran 20% slower than in double)."""
        if not single:
            return self._kx, self._ky, self._kz, self._inv_k2, 1.0 / self.viscosity
        if self._k32 is None:
            self._k32 = tuple(a.astype(np.float32) for a in (self._kx, self._ky, self._kz, self._inv_k2)) + (
                np.float32(1.0 / self.viscosity),)
        return self._k32

    def _work_arrays(self, single: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The force grid, its transform and the velocity grid of a solve in double or single precision."""
        if not single:
            return self._force_grid, self._u_hat, self._u
        if self._single is None:
            nx, ny, nz = self.grid
            self._single = (np.zeros((3, nx, ny, nz), np.float32), np.zeros((3, nx, ny, nz // 2 + 1), np.complex64),
                            np.zeros((3, nx, ny, nz), np.float32))
        return self._single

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
        if self._last is None:
            raise RuntimeError("no solve yet")
        return trig_sample(self._velocity_spectrum(), (self._kx, self._ky, self._kz), self.grid[2], points)

    # -- building blocks (public for tests and benchmarks) -------------------------------------

    def stencils_for(self, positions: np.ndarray, radii: np.ndarray) -> Stencils:
        """The stencils of this configuration: the cached ones if positions and radii are unchanged."""
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        radii = np.broadcast_to(np.asarray(radii, dtype=float), positions.shape[:1])
        if self._stencils is None or not self._stencils.matches(positions, radii):
            self._stencils = build_stencils(positions, radii, self.size, self.grid, self.truncation,
                                            self.dipole_truncation)
            self.stencil_builds += 1
        return self._stencils

    def spread_to_grid(self, st: Stencils, force: np.ndarray, gs: np.ndarray, use_f: bool = True,
                       use_g: bool = True, out: np.ndarray | None = None) -> np.ndarray:
        """Force density of eq 2-9 on the grid, (3,nx,ny,nz), in out (float64 or float32; None: the
        reused double buffer).

        force (N,3) and gs (N,3,3) = -G / sigma'^2 in the stencils' order.  The grid's tiles
        run in parallel on this backend's threads; the result does not depend on their number.
        The compiled kernels sum in the grid's precision; the numba kernels sum in double and
        round onto a float32 grid.
        """
        out = self._force_grid if out is None else out
        if st.n == 0 or not (use_f or use_g):
            out.fill(0.0)
        elif self.native:
            spectral_native.spread(st, force, gs, use_f, use_g, out, self.threads, self._scratch)
        else:
            spectral_kernels.spread(st.tile_start, st.tile_particles, st.tile_shape, st.span, st.disp, st.mono,
                                    st.dip, st.dipz, st.index, st.rows, st.norm_m, st.norm_d, force, gs, use_f,
                                    use_g, self._force_grid)
            if out is not self._force_grid:
                np.copyto(out, self._force_grid, casting="same_kind")
        return out

    def filter_grid(self, u: np.ndarray, st: Stencils, want_strain: bool = True, float_sums: bool = False) -> Moments:
        """Moments V, Omega, E of a grid velocity u (3,nx,ny,nz) at the stencils' particles (their order).

        The compiled kernels read float32 grids as they are, and with float_sums sum their rows in
        float; everything else is read as float64 and summed in double.
        """
        vel = np.zeros((st.n, 3))
        amom = np.zeros((st.n, 3, 3))
        weight = float(np.prod(self.spacing))
        u = np.ascontiguousarray(u, dtype=np.float32 if self.native and u.dtype == np.float32 else np.float64)
        if st.n and self.native:
            spectral_native.filter(st, u, weight, vel, amom, self.threads, self._scratch,
                                   float_sums=float_sums and u.dtype == np.float32)
        elif st.n:
            spectral_kernels.filter(st.tile_start, st.tile_particles, st.tile_shape, st.particle_start,
                                    st.particle_entries, st.span, st.disp, st.mono, st.dip, st.dipz, st.index,
                                    st.rows, st.norm_m, st.norm_d, weight, u, vel, amom)
        return _moments(vel, amom, st, want_strain)

    def filter_spectra(self, uh: np.ndarray, st: Stencils, want_strain: bool = True,
                       float_sums: bool = False) -> Moments:
        """``filter_grid`` of the velocity whose z spectra, unnormalised in x, y and z, are uh
        (3,nx,ny,nz//2+1) complex64: the compiled kernels transform each tile's columns back."""
        vel, amom = np.zeros((st.n, 3)), np.zeros((st.n, 3, 3))
        if st.n:
            weight = float(np.prod(self.spacing) / np.prod(self.grid))
            spectral_native.filter_spectra(st, uh, weight, vel, amom, self.threads, self._scratch, float_sums)
        return _moments(vel, amom, st, want_strain)


@dataclass
class _LastSolve:
    """What the last solve leaves the field accessors, views of the work arrays (None: not made).

    force: the force density on the grid; spectrum: u_hat, or with xy_inverted its inverse in x
    and y (the z spectra a fused filter reads); velocity: u on the grid; spread: the stencils and
    arguments of the spreading, to spread again.
    """

    force: np.ndarray | None
    spectrum: np.ndarray
    velocity: np.ndarray | None
    xy_inverted: bool
    spread: tuple


def _moments(vel: np.ndarray, amom: np.ndarray, st: Stencils, want_strain: bool) -> Moments:
    """V, Omega, E from the filtered V (N,3) and A (N,3,3) (the dipole moment over sigma'^2)."""
    omega, strain = velocity_gradient_moments_to(amom / st.env.sigma_dipole[:, None, None] ** 2)
    return Moments(vel, omega, strain if want_strain else None)


def trig_sample(uh: np.ndarray, k: tuple[np.ndarray, np.ndarray, np.ndarray], nz: int, points: ArrayLike) -> np.ndarray:
    """(M,3) the field of unnormalised rfft coefficients uh (3,nx,ny,nz//2+1) at points (M,3), k the
    wavenumbers kx (nx,), ky (ny,), kz (nz//2+1,): its trigonometric interpolant."""
    pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
    weight_z = np.full(k[2].size, 2.0)  # a half-spectrum mode stands for its conjugate pair ...
    weight_z[0] = 1.0  # ... but k_z = 0 and the Nyquist mode stand for themselves
    if nz % 2 == 0:
        weight_z[-1] = 1.0
    out = np.empty_like(pts)
    spectral_kernels.trig_interpolate(np.asarray(uh, dtype=np.complex128), *k, weight_z.astype(complex), pts,
                                      1.0 / (uh.shape[1] * uh.shape[2] * nz), out)
    return out


def _unpermute(m: Moments, inverse: np.ndarray) -> Moments:
    """Moments of particles in kernel order back in the caller's order (``inverse`` of the order)."""
    strain = None if m.strain is None else m.strain[inverse]
    return Moments(m.velocity[inverse], m.angular_velocity[inverse], strain)


def _non_nyquist(n: int, full: bool) -> np.ndarray:
    """Mask of the retained modes along one axis: all but the Nyquist index n/2 (even n)."""
    m = n if full else n // 2 + 1
    keep = np.ones(m, dtype=np.bool_)
    if n % 2 == 0:
        keep[n // 2] = False
    return keep
