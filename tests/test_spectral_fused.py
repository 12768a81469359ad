"""The z transforms fused into the compiled tile kernels (fcmfem/native/column_fft.h).

A single-precision solve on a grid whose z extent is a power of two transforms its columns along z
inside the spreading and filtering tiles, and leaves the x and y passes to pocketfft.  Independent
truths: numpy's FFT for the column transforms; the unfused single-precision solve (pocketfft for
all three axes) for the moments and the fields, to float32 round-off.
"""

from __future__ import annotations

import numpy as np
import pytest

from fcmfem import spectral_native
from fcmfem.spectral import FLOAT_SUMS_ERROR, SINGLE_PRECISION_ERROR, SpectralBackend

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


def scene(size, n, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(0.0, 1.0, (n, 3)) * size, rng.choice([0.9, 1.2], n), rng.standard_normal((n, 3)),
            rng.standard_normal((n, 3, 3)))


def pair(size, grid, workers=2):
    """A fused backend and one that is not, otherwise the same."""
    fused = SpectralBackend(size, 1.0, grid, workers=workers, time_fft=False, adaptive_truncation=False)
    plain = SpectralBackend(size, 1.0, grid, workers=workers, time_fft=False, adaptive_truncation=False)
    plain.fused = False
    assert fused.fused
    return fused, plain


def rel_max(a, ref):
    return float(np.abs(a - ref).max() / np.abs(ref).max())


# (28, 20, 32): tiles whose y extent is not a multiple of the 8 columns a vector holds
@pytest.mark.parametrize("grid", [(32, 32, 32), (28, 20, 32)])
@pytest.mark.parametrize("precision, rtol", [("single", 2.0 * SINGLE_PRECISION_ERROR),
                                             ("single_sums", 10.0 * FLOAT_SUMS_ERROR)])
def test_fused_solve_equals_the_unfused_one(grid, precision, rtol):
    size = np.array(grid, dtype=float) * 0.6
    pos, rad, f, g = scene(size, 30, 4)
    fused, plain = pair(size, grid)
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
        assert be.fused
        m = be.solve(pos, rad, None, g, rtol=1e-2)
        assert be.precision_solves["single_sums"] == 1
        out.append(m)
    for name in ("velocity", "angular_velocity", "strain"):
        assert np.array_equal(getattr(out[0], name), getattr(out[1], name))
