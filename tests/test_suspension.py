"""Static random suspensions in shear (thesis fig 2-8a, fig 2-21), spectral FCM, small sizes."""

import numpy as np
import pytest

from benchmarks.static_suspensions import scene_for
from fcmfem.fcm_run import run_fcm_static_samples
from validation import check_close  # noqa: E402


def static_stats(phi, count, samples):
    scene = scene_for(phi, count, samples)
    return run_fcm_static_samples(scene, scene.particle_state())["statistics"]


def test_einstein_viscosity_at_one_percent():
    """One rigid sphere per periodic cell at phi = 1%: mu_eff = 1 + 2.5 phi + O(phi^(5/3))."""
    st = static_stats(0.01, 1, 1)
    # the lattice correction O(phi^(5/3)) = 5e-4 is 2% of the Einstein term 2.5 phi = 0.025
    check_close("spectral: Einstein viscosity, one sphere per cell at phi = 0.01", st["effective_viscosity"] - 1,
                2.5 * 0.01, rtol=0.05, reference="Einstein 1906: 2.5 phi",
                tolerance_from="lattice correction O(phi^(5/3)) = 2% of 2.5 phi")


@pytest.fixture(scope="module")
def two_fractions():
    return {phi: static_stats(phi, 16, 10) for phi in (0.05, 0.10)}


def test_velocity_fluctuations_grow_linearly_and_are_anisotropic(two_fractions):
    t5, t10 = (np.asarray(two_fractions[p]["T"]) for p in (0.05, 0.10))
    # 10 configurations x 16 spheres: about 160 correlated samples, ~15-20% statistical error on
    # each diagonal entry, so ratios are checked to 45%
    assert t10[1, 1] / t5[1, 1] == pytest.approx(2.0, rel=0.45)
    for t in (t5, t10):
        assert t[0, 0] / t[1, 1] == pytest.approx(1.0, rel=0.45)  # T11 = T22 (fig 2-8a)
        assert 2.0 < t[0, 0] / t[2, 2] < 8.0  # T33 about four times smaller


def test_viscosity_follows_batchelor_green_trend(two_fractions):
    """mu_eff - 1 - 2.5 phi > 0 and O(phi^2): K between 2 and 10 (Batchelor-Green K = 6.2)."""
    for phi, st in two_fractions.items():
        k = (st["effective_viscosity"] - 1 - 2.5 * phi) / phi**2
        assert 2.0 < k < 10.0, (phi, st["effective_viscosity"], k)
