"""Large work arrays on transparent huge pages.

A solver's big arrays (the spectral backend's grids and transforms, the stencils' row tables)
are written for the first time in its first solve.  On the virtual machines this project runs
on, the first touch of a 4 KiB page costs about 4 us: 50 MB took 50 ms, so the first solve of a
4000-sphere 128^3 run spent ~0.17 s more than the next ones, most of it in page faults.  Mapped
with ``MADV_HUGEPAGE`` (Linux transparent huge pages, 'madvise' mode), the same 50 MB fault in
2 MiB pages in ~8 ms.  Where the advice is not available the arrays come from ``np.zeros``.
"""

from __future__ import annotations

import mmap

import numpy as np

#: Size of a transparent huge page on x86-64 and arm64 (4 KiB base pages).
HUGE_PAGE = 2 << 20
#: Arrays smaller than this come from np.zeros (at most a huge page is wasted per array).
MIN_BYTES = 1 << 20


def zeros(shape: tuple[int, ...] | int, dtype=np.float64) -> np.ndarray:
    """A zeroed C-contiguous array of this shape and dtype, on huge pages when large.

    The array starts on a huge-page boundary of an anonymous mapping advised MADV_HUGEPAGE, and
    keeps the mapping alive; it is unmapped when the array is freed.
    """
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape)) * dtype.itemsize
    if nbytes < MIN_BYTES or not hasattr(mmap, "MADV_HUGEPAGE"):
        return np.zeros(shape, dtype)
    try:
        region = mmap.mmap(-1, nbytes + HUGE_PAGE, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
        region.madvise(mmap.MADV_HUGEPAGE)
    except (OSError, ValueError, AttributeError):
        return np.zeros(shape, dtype)
    raw = np.frombuffer(region, dtype=np.uint8)
    skip = (-raw.ctypes.data) % HUGE_PAGE
    return raw[skip:skip + nbytes].view(dtype).reshape(shape)
