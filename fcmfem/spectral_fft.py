"""The transforms of a spectral solve, written into arrays the backend keeps, and their yardstick.

scipy's own pocketfft binding writes into given arrays (``scipy.fft`` allocates its results);
the backend's transform arrays are allocated once and reused by every solve (``transform_buffers``),
because on this VM a first touch costs ~4 us per 4 KiB page.  ``bare_fft_seconds`` times the
transforms alone, the yardstick a solve's cost is reported against.  A fused single-precision
solve (``spectral.SpectralBackend``) does its z transforms in the tile kernels
(``spectral_native.spread_spectra``) and only the x and y passes here (``xy_into``).
"""

from __future__ import annotations

import ctypes
import time

import numpy as np
import scipy.fft

try:  # scipy's own pocketfft binding, which writes into given arrays (scipy.fft allocates its results)
    from scipy.fft._pocketfft import pypocketfft as _pocketfft
except ImportError:  # pragma: no cover - a scipy without it: the public functions, and a copy
    _pocketfft = None

#: Repeats of the bare-FFT timing a backend takes at construction (the minimum is reported).
BARE_FFT_REPEATS = 3


def rfftn_into(x: np.ndarray, out: np.ndarray, workers: int) -> np.ndarray:
    """out (3,nx,ny,nz//2+1) = scipy.fft.rfftn(x, axes=(1, 2, 3)) of x (3,nx,ny,nz), no allocation."""
    if _pocketfft is None:  # pragma: no cover
        out[...] = scipy.fft.rfftn(x, axes=(1, 2, 3), workers=workers)
        return out
    return _pocketfft.r2c(x, (1, 2, 3), True, 0, out, workers)


def irfftn_into(xh: np.ndarray, out: np.ndarray, workers: int) -> np.ndarray:
    """out (3,nx,ny,nz) = scipy.fft.irfftn(xh, s=out.shape[1:], axes=(1, 2, 3)); xh is left as it was."""
    if _pocketfft is None:  # pragma: no cover
        out[...] = scipy.fft.irfftn(xh, s=out.shape[1:], axes=(1, 2, 3), workers=workers)
        return out
    return _pocketfft.c2r(xh, (1, 2, 3), out.shape[3], False, 2, out, workers)


def transform_buffers(grid: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The force grid (3,nx,ny,nz), its transform (3,nx,ny,nz//2+1) and the velocity grid (3,nx,ny,nz), zeroed."""
    nx, ny, nz = grid
    return np.zeros((3, nx, ny, nz)), np.zeros((3, nx, ny, nz // 2 + 1), np.complex128), np.zeros((3, nx, ny, nz))


_BARE_FFT_SECONDS: dict[tuple[tuple[int, int, int], int], float] = {}


def bare_fft_seconds(grid: tuple[int, int, int], workers: int, repeats: int = BARE_FFT_REPEATS,
                     work: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> float:
    """Smallest wall time of ``repeats`` pairs (3 rfftn + 3 irfftn of a (3, *grid) array) with these workers.

    The FFTs a solve cannot avoid, timed the way the solve calls them (``rfftn_into``,
    ``irfftn_into``), on ``work`` (``transform_buffers``; new ones if None); measured once per grid
    and worker count in a process.
    """
    key = (tuple(grid), int(workers))
    if key not in _BARE_FFT_SECONDS:
        x, xh, u = work if work is not None else transform_buffers(key[0])
        x[...] = 1.0  # written, as a spread writes it (an untouched mapping reads as one zero page)
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            rfftn_into(x, xh, workers)
            irfftn_into(xh, u, workers)
            best = min(best, time.perf_counter() - t0)
        _BARE_FFT_SECONDS[key] = best
    return _BARE_FFT_SECONDS[key]


_HEAP_KEPT: bool | None = None
#: glibc mallopt parameters: M_TRIM_THRESHOLD, M_MMAP_THRESHOLD.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def keep_large_arrays_on_the_heap() -> bool:
    """Ask glibc to serve large arrays from its heap and keep freed memory there (once per process).

    Every solve's transforms are new 25-50 MB arrays; glibc maps each above 32 MB afresh and
    returns it on free, so each solve page-faults its way through them again.  Kept on the heap
    they are reused: a 128^3 solve of 4000 spheres went from 0.23 to 0.18 s (mean of 8, 2 workers)
    and the bare FFTs from 0.09-0.14 to 0.064-0.070 s.  The process keeps the memory it peaked
    at.  Returns False where there is no glibc.
    """
    global _HEAP_KEPT
    if _HEAP_KEPT is None:
        try:
            libc = ctypes.CDLL("libc.so.6")
            _HEAP_KEPT = bool(libc.mallopt(_M_MMAP_THRESHOLD, 1 << 30) and libc.mallopt(_M_TRIM_THRESHOLD, 1 << 30))
        except (OSError, AttributeError):
            _HEAP_KEPT = False
    return _HEAP_KEPT


def xy_into(xh: np.ndarray, out: np.ndarray, forward: bool, workers: int) -> np.ndarray:
    """out (3,nx,ny,m) = the unnormalised complex FFT of xh (3,nx,ny,m) over x and y (axes 1, 2);
    out may be xh (in place)."""
    if _pocketfft is None:  # pragma: no cover
        f = scipy.fft.fftn if forward else scipy.fft.ifftn
        out[...] = f(xh, axes=(1, 2), norm="backward" if forward else "forward", workers=workers)
        return out
    return _pocketfft.c2c(xh, (1, 2), forward, 0, out, workers)


def z_irfft_into(xh: np.ndarray, out: np.ndarray, scale: float, workers: int) -> np.ndarray:
    """out (3,nx,ny,nz) = scale * the unnormalised inverse real FFT along z of xh (3,nx,ny,nz//2+1)."""
    if _pocketfft is None:  # pragma: no cover
        out[...] = scale * out.shape[3] * scipy.fft.irfft(xh, n=out.shape[3], axis=3, workers=workers)
        return out
    _pocketfft.c2r(xh, (3,), out.shape[3], False, 0, out, workers)
    out *= scale
    return out
