"""The transforms fused into the compiled kernels (fcmfem/native/column_fft.h, plane_fft.h).

A single-precision solve on a grid whose z extent is a power of two transforms its columns along z
inside the spreading and filtering tiles; where nx and ny are powers of two too, its x and y passes
and the projection run in the compiled plane stages, otherwise in pocketfft and numba.  Independent
truths: numpy's FFT for the column and plane transforms; pocketfft with the numba projection for
the plane stages together; the unfused single-precision solve (pocketfft for all three axes) for
the moments and the fields, to float32 round-off.
"""

from __future__ import annotations

import numpy as np
import pytest

from fcmfem import spectral_kernels, spectral_native
from fcmfem.spectral import FLOAT_SUMS_ERROR, SINGLE_PRECISION_ERROR, SpectralBackend
from fcmfem.spectral_fft import xy_into

pytestmark = pytest.mark.skipif(not spectral_native.fused_supported(16), reason="no AVX2 build of the kernels")

#: float32 round-off of a transform of length n: ~ log2(n) * 6e-8 relative to the largest
#: coefficient; 1e-6 covers n <= 256 with room for the sums' growth.
FFT_ROUND_OFF = 1e-6


@pytest.mark.parametrize("n", [16, 64, 128, 256])
@pytest.mark.parametrize("ncol", [1, 13, 64])
def test_column_transforms_equal_numpy(n, ncol):
    rng = np.random.default_rng(n + ncol)
    x = rng.standard_normal((ncol, n)).astype(np.float32)
    xh = np.zeros((ncol, n // 2 + 1), np.complex64)
    spectral_native.column_fft(x, xh, threads=2)
    ref = np.fft.rfft(x.astype(np.float64), axis=1)
    assert np.abs(xh - ref).max() <= FFT_ROUND_OFF * np.abs(ref).max()
    # the inverse is unnormalised (n x) and, as pocketfft's, ignores Im X_0 and Im X_n/2
    junk = xh.copy()
    junk[:, 0] += 1j
    junk[:, -1] -= 2j
    y = np.zeros_like(x)
    spectral_native.column_fft(y, junk, inverse=True, threads=1)
    assert np.abs(y / n - x).max() <= FFT_ROUND_OFF * np.abs(x).max()


def test_column_transforms_refuse_lengths_they_do_not_take():
    assert not spectral_native.fused_supported(48) and not spectral_native.fused_supported(8)
    x, xh = np.zeros((3, 48), np.float32), np.zeros((3, 25), np.complex64)
    with pytest.raises(ValueError, match="n = 48"):
        spectral_native.column_fft(x, xh)
    assert SpectralBackend([8.0] * 3, 1.0, (16, 16, 48), time_fft=False).fused is False


def random_spectra(shape, seed):
    rng = np.random.default_rng(seed)
    return (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)).astype(np.complex64)


def wavenumbers(grid, size):
    """kx, ky, kz, 1/k^2 and 1/mu of the projection as a backend builds them, in float32."""
    be = SpectralBackend(size, 2.0, grid, time_fft=False)
    return be.projection_wavenumbers(True)


# (8, 16, 16): nz/2 + 1 = 9 kz, one full group of 8 and one lane padded; (32, 8, 64): 33 kz
@pytest.mark.parametrize("grid", [(8, 16, 16), (32, 8, 64), (64, 32, 32)])
def test_plane_transforms_equal_numpy(grid):
    nx, ny, nz = grid
    fh = random_spectra((3, nx, ny, nz // 2 + 1), sum(grid))
    ref = np.fft.fft(fh.astype(np.complex128), axis=2)
    k = wavenumbers(grid, np.array(grid, dtype=float))
    y = fh.copy()
    spectral_native.plane_fft(y, "forward_y", k, threads=2)
    assert rel_max(y, ref) <= FFT_ROUND_OFF
    back = y.copy()
    spectral_native.plane_fft(back, "inverse_y", k, threads=1)  # unnormalised: ny x
    assert rel_max(back / ny, fh) <= FFT_ROUND_OFF
    # with no wavenumbers and 1/k^2 = 1 the projection is the identity: x forward, then back (nx x)
    zero = tuple(np.zeros_like(a) for a in k[:3]) + (np.ones_like(k[3]), np.float32(1.0))
    x = fh.copy()
    spectral_native.plane_fft(x, "x_project", zero, threads=2)
    assert rel_max(x / nx, fh) <= FFT_ROUND_OFF


@pytest.mark.parametrize("grid", [(16, 16, 16), (32, 64, 32)])
def test_plane_stages_equal_pocketfft_and_the_projection(grid):
    nx, ny, nz = grid
    size = np.array([9.0, 11.0, 13.0])
    fh = random_spectra((3, nx, ny, nz // 2 + 1), nx + ny)
    k = wavenumbers(grid, size)
    want = fh.copy()
    xy_into(want, want, True, 2)
    spectral_kernels.project(want, *k)
    xy_into(want, want, False, 2)
    got = fh.copy()
    for stage in spectral_native.PLANE_STAGES:
        spectral_native.plane_fft(got, stage, k, threads=2)
    assert rel_max(got, want) <= FFT_ROUND_OFF


def test_plane_transforms_refuse_extents_they_do_not_take():
    assert not spectral_native.plane_supported(12, 16) and spectral_native.plane_supported(8, 16)
    fh = np.zeros((3, 12, 16, 9), np.complex64)
    with pytest.raises(ValueError, match="12 x 16"):
        spectral_native.plane_fft(fh, "forward_y", wavenumbers((12, 16, 16), np.ones(3)), threads=1)
    be = SpectralBackend([8.0] * 3, 1.0, (24, 16, 32), time_fft=False)
    assert be.fused and not be.fused_xy


def scene(size, n, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(0.0, 1.0, (n, 3)) * size, rng.choice([0.9, 1.2], n), rng.standard_normal((n, 3)),
            rng.standard_normal((n, 3, 3)))


def pair(size, grid, planes, workers=2):
    """A fused backend (with its plane stages where planes) and one that is not, otherwise the same."""
    fused = SpectralBackend(size, 1.0, grid, workers=workers, time_fft=False, adaptive_truncation=False)
    plain = SpectralBackend(size, 1.0, grid, workers=workers, time_fft=False, adaptive_truncation=False)
    plain.fused = False
    if not planes:
        fused.fused_xy = False
    assert fused.fused and fused.fused_xy == planes
    return fused, plain


def rel_max(a, ref):
    return float(np.abs(a - ref).max() / np.abs(ref).max())


# (28, 20, 32): tiles whose y extent is not a multiple of the 8 columns a vector holds, and no
# plane stages (28 and 20 are not powers of two)
@pytest.mark.parametrize("grid, planes", [((32, 32, 32), True), ((32, 32, 32), False), ((28, 20, 32), False)])
@pytest.mark.parametrize("precision, rtol", [("single", 2.0 * SINGLE_PRECISION_ERROR),
                                             ("single_sums", 10.0 * FLOAT_SUMS_ERROR)])
def test_fused_solve_equals_the_unfused_one(grid, planes, precision, rtol):
    size = np.array(grid, dtype=float) * 0.6
    pos, rad, f, g = scene(size, 30, 4)
    fused, plain = pair(size, grid, planes)
    got, want = fused.solve(pos, rad, f, g, rtol=rtol), plain.solve(pos, rad, f, g, rtol=rtol)
    assert fused.precision_solves[precision] == 1 and plain.precision_solves[precision] == 1
    # both in float32, rounded differently: within the precision's own bound of each other
    bound = SINGLE_PRECISION_ERROR if precision == "single" else FLOAT_SUMS_ERROR
    for a, b in ((got.velocity, want.velocity), (got.angular_velocity, want.angular_velocity),
                 (got.strain, want.strain)):
        assert rel_max(a, b) <= bound
    # the fields: the force density spread again (the same float sums), the velocity transformed back
    assert np.array_equal(fused.force_density, plain.force_density)
    u, v = fused.velocity_field(), plain.velocity_field()
    assert rel_max(u, v) <= FFT_ROUND_OFF
    pts = np.array([[1.0, 2.0, 3.0], [0.3 * size[0], 0.9 * size[1], 0.5 * size[2]]])
    assert rel_max(fused.sample_velocity(pts), plain.sample_velocity(pts)) <= 10 * FFT_ROUND_OFF


def test_fused_solve_is_independent_of_the_thread_count():
    size = np.array([19.2, 19.2, 19.2])
    pos, rad, f, g = scene(size, 40, 6)
    out = []
    for workers in (1, 2):
        be = SpectralBackend(size, 1.0, (32, 32, 32), workers=workers, time_fft=False)
        assert be.fused and be.fused_xy
        m = be.solve(pos, rad, None, g, rtol=1e-2)
        assert be.precision_solves["single_sums"] == 1
        out.append(m)
    for name in ("velocity", "angular_velocity", "strain"):
        assert np.array_equal(getattr(out[0], name), getattr(out[1], name))
