"""The compiled spectral kernels (fcmfem/spectral_native.py, fcmfem/native/spectral_simd.c).

Independent truths: the numba kernels (``spectral_kernels``), themselves checked against the
particle model's definition in ``forcing`` (tests/test_spectral.py, which runs both kernel sets);
round-off is the only difference allowed.  Plus the build's contract: cached per source and CPU,
a clear error where no compiler works, and the numba kernels where the compiled ones are off.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from fcmfem import spectral_native
from fcmfem.spectral import SpectralBackend
from fcmfem.spectral_stencils import row_dtype

MU = 0.9


def random_scene(seed: int, n: int, size: np.ndarray):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 1.0, (n, 3)) * size
    radii = rng.choice([0.7, 1.0, 1.3], n)  # three sizes: windows of different widths
    return pos, radii, rng.normal(size=(n, 3)), rng.normal(size=(n, 3, 3))


def test_the_compiled_kernels_are_built_on_this_machine():
    """setup.sh installs a C compiler, so a fresh install must use the compiled kernels."""
    assert spectral_native.available(), "the compiled spectral kernels could not be built (see the log)"
    assert spectral_native.library_path(os.environ.get("CC", "cc")).exists()


@pytest.mark.parametrize("grid, workers", [((40, 36, 44), 1), ((40, 36, 44), 2), ((24, 20, 10), 2)])
def test_native_solve_equals_numba_solve(grid, workers):
    """Moments and grids of a polydisperse suspension, F and G, equal the numba kernels' to round-off.

    (24, 20, 10): a z extent shorter than the stencil window, the ghosts' general path.  The
    sums run in other orders (4-wide partial sums), so equality is to 1e-13 of the largest value.
    """
    size = np.array(grid, dtype=float) * 0.5
    pos, radii, force, dipole = random_scene(5, 40, size)
    out = {}
    for native in (True, False):
        be = SpectralBackend(size, MU, grid, workers=workers, time_fft=False, native=native)
        m = be.solve(pos, radii, force, dipole)
        g_only = be.solve(pos, radii, None, dipole)
        out[native] = (be.force_density.copy(), m, g_only)
    for a, b in zip(out[True], out[False]):
        if isinstance(a, np.ndarray):
            assert np.abs(a - b).max() <= 1e-13 * np.abs(b).max()
            continue
        for x, y in ((a.velocity, b.velocity), (a.angular_velocity, b.angular_velocity), (a.strain, b.strain)):
            assert np.abs(x - y).max() <= 1e-13 * np.abs(y).max()


def test_report_names_the_kernels():
    be = SpectralBackend([8.0] * 3, MU, (16, 16, 16), time_fft=False, native=False)
    assert be.report()["kernels"] == "numba"
    assert SpectralBackend([8.0] * 3, MU, (16, 16, 16), time_fft=False).report()["kernels"] == "native"


def test_switched_off_by_the_environment():
    """FCMFEM_NATIVE=0: a new process uses the numba kernels and says so in the report."""
    code = ("import json; from fcmfem.spectral import SpectralBackend; "
            "print(json.dumps(SpectralBackend([8.0] * 3, 1.0, (16, 16, 16), time_fft=False).report()['kernels']))")
    env = dict(os.environ, FCMFEM_NATIVE="0")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == "numba"


def test_a_broken_compiler_gives_a_clear_error(tmp_path, monkeypatch):
    """A compiler that fails raises RuntimeError naming it; nothing half-written is left in the cache."""
    monkeypatch.setenv("FCMFEM_CACHE", str(tmp_path))
    with pytest.raises(RuntimeError, match="no C compiler"):
        spectral_native.build("no-such-compiler-here")
    with pytest.raises(RuntimeError, match="false failed"):
        spectral_native.build("false")
    assert list(tmp_path.iterdir()) == []


def test_build_is_cached_by_source_flags_and_cpu(tmp_path, monkeypatch):
    monkeypatch.setenv("FCMFEM_CACHE", str(tmp_path))
    path = spectral_native.build()
    assert path.parent == tmp_path and path.exists()
    stamp = path.stat().st_mtime_ns
    assert spectral_native.build() == path and path.stat().st_mtime_ns == stamp  # not rebuilt
    assert spectral_native.library_path("cc") != spectral_native.library_path("gcc")


def test_asking_for_native_kernels_that_cannot_load_fails(monkeypatch):
    monkeypatch.setattr(spectral_native, "_TRIED", True)
    monkeypatch.setattr(spectral_native, "_LIB", None)
    with pytest.raises(RuntimeError, match="compiled spectral kernels"):
        SpectralBackend([8.0] * 3, MU, (16, 16, 16), time_fft=False, native=True)
    assert SpectralBackend([8.0] * 3, MU, (16, 16, 16), time_fft=False).native is False


def test_the_portable_build_without_avx2_equals_numba(tmp_path, monkeypatch):
    """The source's scalar branches (a CPU without AVX2) give the numba kernels' moments too."""
    monkeypatch.setenv("FCMFEM_CACHE", str(tmp_path))
    monkeypatch.setattr(spectral_native, "FLAGS", tuple("-march=x86-64" if f == "-march=native" else f
                                                       for f in spectral_native.FLAGS))
    monkeypatch.setattr(spectral_native, "_TRIED", False)
    monkeypatch.setattr(spectral_native, "_LIB", None)
    size = np.array([20.0, 18.0, 11.0])
    pos, radii, force, dipole = random_scene(9, 25, size)
    portable = SpectralBackend(size, MU, (40, 36, 22), workers=2, time_fft=False, native=True)
    assert spectral_native.library_path(os.environ.get("CC", "cc")).parent == tmp_path
    got = portable.solve(pos, radii, force, dipole)
    want = SpectralBackend(size, MU, (40, 36, 22), workers=2, time_fft=False, native=False).solve(pos, radii, force, dipole)
    for x, y in ((got.velocity, want.velocity), (got.angular_velocity, want.angular_velocity), (got.strain, want.strain)):
        assert np.abs(x - y).max() <= 1e-13 * np.abs(y).max()


def test_row_tables_of_two_byte_entries_give_the_same_moments():
    """Windows over 255 points store the row table as int16; the compiled kernels read both widths.

    Such windows need a sphere over 40 grid points wide, so the int16 table of a small scene is
    made by converting its uint8 one: the same ranges, the other code path.
    """
    assert row_dtype(255) is np.uint8 and row_dtype(256) is np.int16
    with pytest.raises(ValueError, match="exceed"):
        row_dtype(40000)
    size = np.array([20.0, 18.0, 11.0])
    pos, radii, force, dipole = random_scene(4, 25, size)
    be = SpectralBackend(size, MU, (40, 36, 22), workers=2, time_fft=False, native=True)
    narrow = be.solve(pos, radii, force, dipole)
    st = be.stencils_for(pos, radii)
    assert st.rows.dtype == np.uint8
    st.rows = st.rows.astype(np.int16)
    wide = be.solve(pos, radii, force, dipole)
    for x, y in ((wide.velocity, narrow.velocity), (wide.angular_velocity, narrow.angular_velocity),
                 (wide.strain, narrow.strain)):
        assert np.array_equal(x, y)
