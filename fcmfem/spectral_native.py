"""The compiled (C, AVX2) spreading and filtering of the spectral FCM, and its build.

``native/spectral_simd.c`` computes what ``spectral_kernels.spread`` and ``spectral_kernels.filter``
compute, from the same stencils, with 4-wide vectors along the grid's z rows and one cached tile
buffer per thread (the file's header says why).  It is compiled once per machine with the C
compiler DOLFINx already needs (``cc``, OpenMP) into a cache directory keyed by the source, the
flags and the CPU, and loaded with ctypes.  Where it cannot be built (no compiler) the backend
keeps the numba kernels and says so once in the log; ``FCMFEM_NATIVE=0`` chooses them on purpose.

Environment:
    FCMFEM_NATIVE: "0" to use the numba kernels.
    FCMFEM_CACHE: cache directory (default ``$XDG_CACHE_HOME/fcmfem`` or ``~/.cache/fcmfem``).
    CC: the C compiler (default ``cc``).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from .spectral_stencils import Stencils

log = logging.getLogger(__name__)

SOURCE = Path(__file__).resolve().parent / "native" / "spectral_simd.c"
#: The headers the source includes (part of the cache key).
HEADERS = tuple(SOURCE.parent / h for h in ("column_fft.h", "plane_fft.h", "spectral_rows.h", "stencil_rows.h"))
FLAGS = ("-O3", "-march=native", "-fopenmp", "-shared", "-fPIC", "-std=c11")
#: Libraries, after the source on the command line.
LIBS = ("-lm",)
#: The interface version the source declares (``fcm_native_version``).
VERSION = 12

_P = ctypes.c_void_p
_I = ctypes.c_int64


#: Stencils arrays the C struct points into, in its field order, with the element types it reads.
_ARRAYS = {"tile_start": (np.int64,), "tile_particles": (np.int64,), "start": (np.int64,), "count": (np.int64,),
           "index": (np.int64,), "disp": (np.float64,), "mono": (np.float64,), "dip": (np.float64,),
           "dipz": (np.float64,), "norm_m": (np.float64,), "norm_d": (np.float64,), "rows": (np.uint8, np.int16),
           "span": (np.int64,), "zprof32": (np.float32,)}


class _Stencil(ctypes.Structure):
    """Mirror of the C ``Stencil`` struct: grid sizes and pointers into a :class:`Stencils`."""

    _fields_ = [(name, _I) for name in ("nx", "ny", "nz", "n", "m", "tx", "ty", "ntiles")] + [
        (name, _P) for name in _ARRAYS] + [("row_bytes", _I)]


_LIB: ctypes.CDLL | None = None
_TRIED = False


def cache_dir() -> Path:
    """Where compiled kernels are kept."""
    if os.environ.get("FCMFEM_CACHE"):
        return Path(os.environ["FCMFEM_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fcmfem"


def _cpu_key() -> str:
    """The CPU's model and flags (``-march=native`` code is only valid on the CPU it was built for)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
        lines = [ln for ln in text.splitlines() if ln.startswith(("model name", "flags"))]
        return "\n".join(sorted(set(lines)))
    except OSError:
        return platform.processor() or platform.machine()


def library_path(compiler: str) -> Path:
    """Cache path of the library built from this source with these flags on this CPU."""
    key = hashlib.sha256()
    for part in (SOURCE.read_bytes(), *(h.read_bytes() for h in HEADERS), " ".join((compiler,) + FLAGS + LIBS).encode(),
                 _cpu_key().encode()):
        key.update(part)
    return cache_dir() / f"spectral_simd-{key.hexdigest()[:16]}.so"


def build(compiler: str | None = None) -> Path:
    """Compile the kernels (if not cached) and return the library's path; raises RuntimeError on failure."""
    cc = compiler or os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise RuntimeError(f"no C compiler {cc!r} on PATH")
    path = library_path(cc)
    if path.exists():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    # build beside the target and rename: concurrent processes (mpirun) never load half a file
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=path.parent)
    os.close(fd)
    try:
        proc = subprocess.run([cc, *FLAGS, str(SOURCE), "-o", tmp, *LIBS], capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"{cc} failed on {SOURCE.name}: {proc.stderr.strip()[:2000]}")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    log.info("compiled %s -> %s", SOURCE.name, path)
    return path


def _load() -> ctypes.CDLL:
    lib = ctypes.CDLL(str(build()))
    if lib.fcm_native_version() != VERSION:
        raise RuntimeError(f"{SOURCE.name} declares interface {lib.fcm_native_version()}, expected {VERSION}")
    sp = ctypes.POINTER(_Stencil)
    lib.fcm_scratch_doubles.argtypes = [sp]
    lib.fcm_scratch_doubles.restype = _I
    c_int = ctypes.c_int
    lib.fcm_spread.argtypes = [sp, _P, _P, c_int, c_int, _P, c_int, c_int, _P, _P, c_int]
    lib.fcm_spread.restype = c_int
    lib.fcm_filter.argtypes = [sp, _P, _P, ctypes.c_double, _P, c_int, c_int, c_int, _P, _P, _P, _P, _P, c_int]
    lib.fcm_filter.restype = c_int
    lib.fcm_fused_supported.argtypes = [_I]
    lib.fcm_fused_supported.restype = c_int
    lib.fcm_column_fft.argtypes = [_I, _I, _P, _P, c_int, c_int]
    lib.fcm_column_fft.restype = c_int
    lib.fcm_plane_fft.argtypes = [_P, _I, _I, _I, _P, _P, _P, _P, ctypes.c_float, c_int, c_int]
    lib.fcm_plane_fft.restype = c_int
    lib.fcm_plane_supported.argtypes = [_I]
    lib.fcm_plane_supported.restype = c_int
    lib.fcm_level_rows.argtypes = [sp, _P, _P, _P, ctypes.c_double, _P, _P, c_int]
    lib.fcm_level_rows.restype = None
    return lib


def library() -> ctypes.CDLL | None:
    """The loaded kernels, or None where they are switched off or cannot be built (logged once)."""
    global _LIB, _TRIED
    if not _TRIED:
        _TRIED = True
        if os.environ.get("FCMFEM_NATIVE", "1") == "0":
            log.info("FCMFEM_NATIVE=0: spectral spreading and filtering use the numba kernels")
        else:
            try:
                _LIB = _load()
            except (OSError, RuntimeError) as exc:
                log.warning("compiled spectral kernels unavailable (%s); using the numba kernels", exc)
    return _LIB


def available() -> bool:
    """True when the compiled kernels are in use."""
    return library() is not None


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


def stencil_struct(st: Stencils, grid: tuple[int, int, int]) -> _Stencil:
    """The C view of st on a grid (no copies: st must outlive the call)."""
    for name, types in _ARRAYS.items():
        a = getattr(st, name)
        if not a.flags.c_contiguous or a.dtype not in [np.dtype(t) for t in types]:
            raise ValueError(f"stencil array {name} must be C-contiguous {' or '.join(t.__name__ for t in types)}")
    if st.disp.shape[2] % 4:
        raise ValueError(f"stencil window width {st.disp.shape[2]} must be a multiple of 4")
    s = _Stencil(grid[0], grid[1], grid[2], st.n, st.disp.shape[2], st.tile_shape[0], st.tile_shape[1],
                 st.tile_start.size - 1)
    for name in _ARRAYS:
        setattr(s, name, _ptr(getattr(st, name)))
    s.row_bytes = st.rows.dtype.itemsize
    return s


class Scratch:
    """Per-thread tile buffers and index lists, kept between calls (a backend owns one)."""

    def __init__(self) -> None:
        self.buffers = np.empty(0)
        self.lists = np.empty(0, np.int64)

    def get(self, s: _Stencil, threads: int) -> tuple[np.ndarray, np.ndarray]:
        """Buffers for ``threads`` threads on stencil s, grown when too small."""
        need = int(library().fcm_scratch_doubles(ctypes.byref(s))) * threads
        if self.buffers.size < need:
            self.buffers = np.zeros(need)  # zeros: lanes a block masks out still read finite values
        if self.lists.size < 2 * s.m * threads:
            self.lists = np.empty(2 * s.m * threads, np.int64)
        return self.buffers, self.lists


def spread(st: Stencils, force: np.ndarray, gs: np.ndarray, use_f: bool, use_g: bool, f: np.ndarray,
           threads: int, scratch: Scratch) -> None:
    """f (3,nx,ny,nz), float64 or float32 = eq 2-9 from force (N,3) and gs (N,3,3) = -G/sigma'^2 in kernel order,
    summed in the grid's precision."""
    _spread(st, force, gs, use_f, use_g, f, f.shape[1:], _grid_is_f32(f), False, threads, scratch)


def fused_supported(nz: int) -> bool:
    """Whether the kernels fuse the z transforms of single-precision solves on grids of nz points along z."""
    lib = library()
    return lib is not None and bool(lib.fcm_fused_supported(int(nz)))


def spread_spectra(st: Stencils, force: np.ndarray, gs: np.ndarray, use_f: bool, use_g: bool, fh: np.ndarray,
                   threads: int, scratch: Scratch) -> None:
    """fh (3,nx,ny,nz/2+1) complex64 = the real FFT along z of the force density ``spread`` makes in float32.

    The z transforms run in the tiles (``native/column_fft.h``), unnormalised as ``scipy.fft.rfft``'s.
    """
    nz = 2 * (fh.shape[3] - 1)
    _check_spectra(fh, nz)
    _spread(st, force, gs, use_f, use_g, fh, fh.shape[1:3] + (nz,), 1, True, threads, scratch)


def _spread(st, force, gs, use_f, use_g, f, grid, f32, fused, threads, scratch) -> None:
    force, gs = np.ascontiguousarray(force, dtype=float), np.ascontiguousarray(gs, dtype=float)
    s = stencil_struct(st, tuple(grid))
    buf, lists = scratch.get(s, threads)
    if not library().fcm_spread(ctypes.byref(s), _ptr(force), _ptr(gs), int(use_f), int(use_g), _ptr(f), f32,
                                int(fused), _ptr(buf), _ptr(lists), int(threads)):
        raise MemoryError("the fused z transforms could not allocate their scratch")


def _check_spectra(a: np.ndarray, nz: int) -> None:
    if not a.flags.c_contiguous or a.dtype != np.complex64 or a.ndim != 4 or a.shape[0] != 3:
        raise ValueError("z spectra must be C-contiguous complex64 (3, nx, ny, nz/2+1)")
    if not fused_supported(nz):
        raise ValueError(f"the fused z transforms do not take nz = {nz} (powers of two from 16, AVX2)")


def column_fft(x: np.ndarray, xh: np.ndarray, inverse: bool = False, threads: int = 1) -> None:
    """xh (C, n/2+1) complex64 = the real FFTs of the rows of x (C, n) float32 (inverse: x = the
    unnormalised inverse of xh): the fused solve's z transforms on their own."""
    n = x.shape[-1]
    if x.dtype != np.float32 or xh.dtype != np.complex64 or not (x.flags.c_contiguous and xh.flags.c_contiguous):
        raise ValueError("column_fft takes C-contiguous float32 columns and complex64 spectra")
    if xh.shape != x.shape[:-1] + (n // 2 + 1,):
        raise ValueError(f"spectra of shape {xh.shape} do not match columns of shape {x.shape}")
    if not fused_supported(n) or not library().fcm_column_fft(x.size // n, n, _ptr(x), _ptr(xh), int(inverse),
                                                             int(threads)):
        raise ValueError(f"the column transforms do not take n = {n} here (powers of two from 16, AVX2)")


def level_rows(st: Stencils, cut: np.ndarray, cut_d: np.ndarray, rows: np.ndarray, span: np.ndarray,
               threads: int) -> None:
    """``spectral_kernels.level_rows`` in C (``native/stencil_rows.h``), bitwise the same table: rows
    (N,M,M,4) (zeroed) and span (N,2,2) of the balls cut (N,), cut_d (N,) in the windows of st."""
    if rows.shape != st.rows.shape or rows.dtype != st.rows.dtype or span.shape != st.span.shape:
        raise ValueError("the level's arrays must have the shapes and types of the stencils' own")
    if not (rows.flags.c_contiguous and span.flags.c_contiguous and span.dtype == np.int64):
        raise ValueError("level arrays must be C-contiguous (span int64)")
    cut, cut_d = (np.ascontiguousarray(np.broadcast_to(c, (st.n,)), dtype=float) for c in (cut, cut_d))
    pos = np.ascontiguousarray(st.pos, dtype=float)
    s = stencil_struct(st, (1, 1, 1))  # the struct's grid is not read here
    library().fcm_level_rows(ctypes.byref(s), _ptr(pos), _ptr(cut), _ptr(cut_d), float(st.hz), _ptr(rows),
                             _ptr(span), int(threads))


def plane_supported(nx: int, ny: int) -> bool:
    """Whether the kernels run the x and y passes of fused solves on nx x ny planes (powers of two from 8)."""
    lib = library()
    return lib is not None and bool(lib.fcm_plane_supported(int(nx))) and bool(lib.fcm_plane_supported(int(ny)))


#: The stages of ``plane_fft``, in the order a solve runs them.
PLANE_STAGES = ("forward_y", "x_project", "inverse_y")


def plane_fft(fh: np.ndarray, stage: str, k: tuple, threads: int) -> None:
    """In place on fh (3,nx,ny,nz/2+1) complex64, z spectra (``native/plane_fft.h``): the stage of a
    fused solve's x and y passes, unnormalised as pocketfft's c2c.  "forward_y": the y transforms;
    "x_project": the x transforms, the projection of ``spectral_kernels.project`` with
    k = (kx (nx), ky (ny), kz (nzh), inv_k2 (nx,ny,nzh), inv_mu), all float32, and the inverse x
    transforms; "inverse_y": the inverse y transforms."""
    if not fh.flags.c_contiguous or fh.dtype != np.complex64 or fh.ndim != 4 or fh.shape[0] != 3:
        raise ValueError("z spectra must be C-contiguous complex64 (3, nx, ny, nz/2+1)")
    nx, ny, nzh = fh.shape[1:]
    if not plane_supported(nx, ny):
        raise ValueError(f"the plane transforms do not take {nx} x {ny} here (powers of two from 8, AVX2)")
    kx, ky, kz, inv_k2, inv_mu = k
    arrays = [np.ascontiguousarray(a, dtype=np.float32) for a in (kx, ky, kz, inv_k2)]
    if [a.shape for a in arrays] != [(nx,), (ny,), (nzh,), (nx, ny, nzh)]:
        raise ValueError("wavenumbers do not match the spectra")
    if not library().fcm_plane_fft(_ptr(fh), nx, ny, nzh, *(_ptr(a) for a in arrays), float(inv_mu),
                                   PLANE_STAGES.index(stage), int(threads)):
        raise MemoryError("the plane transforms could not allocate their scratch")


def _grid_is_f32(a: np.ndarray) -> int:
    """1 for a float32 grid, 0 for float64; raises for anything the kernels cannot read or write."""
    if not a.flags.c_contiguous or a.dtype not in (np.float64, np.float32):
        raise ValueError("grids must be C-contiguous float64 or float32")
    return int(a.dtype == np.float32)


def filter(st: Stencils, u: np.ndarray, weight: float, vel: np.ndarray, amom: np.ndarray, threads: int,
           scratch: Scratch, float_sums: bool = False) -> None:
    """vel (N,3) = V, amom (N,3,3) = A of ``spectral_kernels.filter`` for the grid velocity u (3,nx,ny,nz),
    float64 or float32, summed in double; with float_sums (a float32 grid) each window slab's rows
    are summed in float (``spectral.FLOAT_SUMS_ERROR``)."""
    f32 = _grid_is_f32(u)
    if float_sums and not f32:
        raise ValueError("float sums are for float32 grids")
    _filter(st, u, u.shape[1:], f32, bool(float_sums), False, weight, vel, amom, threads, scratch)


def filter_spectra(st: Stencils, uh: np.ndarray, weight: float, vel: np.ndarray, amom: np.ndarray, threads: int,
                   scratch: Scratch, float_sums: bool = False) -> None:
    """``filter`` of the float32 velocity whose real FFT along z is uh (3,nx,ny,nz/2+1) complex64: the
    inverse z transforms run in the tiles, unnormalised (weight takes the 1/nz)."""
    nz = 2 * (uh.shape[3] - 1)
    _check_spectra(uh, nz)
    _filter(st, uh, uh.shape[1:3] + (nz,), 1, bool(float_sums), True, weight, vel, amom, threads, scratch)


def _filter(st, u, grid, f32, float_sums, fused, weight, vel, amom, threads, scratch) -> None:
    s = stencil_struct(st, tuple(grid))
    buf, lists = scratch.get(s, threads)
    part = np.empty((st.tile_particles.size, 12))
    if not library().fcm_filter(ctypes.byref(s), _ptr(st.particle_start), _ptr(st.particle_entries), float(weight),
                                _ptr(u), f32, int(float_sums), int(fused), _ptr(part), _ptr(vel), _ptr(amom),
                                _ptr(buf), _ptr(lists), int(threads)):
        raise MemoryError("the fused z transforms could not allocate their scratch")


if __name__ == "__main__":
    # scripts/setup.sh: build (or find) the library now, so that no run pays for the compiler
    logging.basicConfig(level=logging.INFO, format="setup: %(message)s")
    print(f"setup: compiled spectral kernels at {build()}")
