"""Two spheres in simple shear: Batchelor-Green functions and relative trajectories.

Truths:
* Batchelor & Green (1972), thesis eqs 2-25/2-26: for two force-free, torque-free equal
  spheres in u = gamma y e_x with r = x2 - x1,

      V2 - V1 = E.r + w x r - [A r r / r^2 + B (I - r r / r^2)].E.r,
      Omega_i = w + C r^ x (E.r^),

  and the far-field forms of eq 2-29 (``theory.batchelor_green_ABC``).  For C the thesis prints
  25/(2 r^3); the leading term is 5/(2 r^3) (the vorticity of a rigid sphere's stresslet
  (20/3) pi mu a^3 E is 5 a^3 x x (E.x) / r^5, half of it a rotation rate), which theory.py
  uses (see docs/pairs.md).
* Stokes reversibility (thesis section 3-5, fig 2-19b): a pair moved by hydrodynamics alone,
  lubrication included, has a fore-aft symmetric relative trajectory; the repulsion barrier of
  eq 2-30 breaks the symmetry (fig 2-6).
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from benchmarks.pair_trajectories import relative_trajectory
from fcmfem.mobility import ShearFlow, solve_mobility
from fcmfem.spectral import SpectralBackend
from fcmfem.theory import batchelor_green_ABC
from validation import check_close  # noqa: E402

A_RADIUS, MU, GAMMA = 1.0, 1.0, 1.0
#: boxes (side / a, grid points) with the same spacing dx = 0.417a: sigma/dx = 1.35,
#: sigma'/dx = 1.09; the second one measures the periodic images of the first
BOXES = ((20.0, 48), (30.0, 72))
SEPARATIONS = (2.5, 3.0, 4.0, 6.0)
ORIENTATIONS = {
    "extensional (45 deg)": np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0),  # E.r || r: A only
    "flow (0 deg)": np.array([1.0, 0.0, 0.0]),  # r.E.r = 0: B only (and C)
    "oblique (1,1,1)": np.ones(3) / np.sqrt(3.0),  # both, out of the shear plane
}
STRAIN = 0.5 * GAMMA * np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


def pair_motion(size: float, grid: int, rvec: np.ndarray, dipole: str = "stresslet"):
    """FCM velocities and rotation rates (2,3) of a pair centred in a periodic box, r = x2 - x1."""
    backend = SpectralBackend([size] * 3, MU, (grid,) * 3, truncation=5.0)
    centre = np.full(3, 0.5 * size)
    x = np.array([centre - 0.5 * rvec, centre + 0.5 * rvec])
    res = solve_mobility(backend, x, A_RADIUS, None, None, ShearFlow(GAMMA, 0.5 * size), dipole, rtol=1e-10)
    return res.velocity, res.angular_velocity


def decompose(rvec: np.ndarray, velocity: np.ndarray, omega: np.ndarray) -> dict[str, float]:
    """A, B (eq 2-25) and C (eq 2-26) of one configuration; NaN where the orientation hides one.

    Also returns ``rest``: the part of the disturbance relative velocity that eq 2-25 does not
    allow (normal to both r and E.r), relative to gamma r.
    """
    r = np.linalg.norm(rvec)
    n = rvec / r
    er = STRAIN @ rvec
    # undisturbed relative velocity E.r + w x r = gamma r_y e_x
    vhat = velocity[1] - velocity[0] - np.array([GAMMA * rvec[1], 0.0, 0.0])
    radial = n @ er
    tang = er - radial * n
    out = {"A": np.nan, "B": np.nan, "C": np.nan}
    if abs(radial) > 1e-9 * GAMMA * r:
        out["A"] = -(vhat @ n) / radial
    if tang @ tang > 1e-18 * (GAMMA * r) ** 2:
        out["B"] = -(vhat @ tang) / (tang @ tang)
    rest = vhat - (vhat @ n) * n
    if not np.isnan(out["B"]):
        rest = rest + out["B"] * tang
    out["rest"] = float(np.linalg.norm(rest) / (GAMMA * r))
    axis = np.cross(n, STRAIN @ n)  # r^ x (E.r^), the same for both spheres (even in n)
    if axis @ axis > 1e-18:
        w_hat = omega - np.array([0.0, 0.0, -0.5 * GAMMA])
        out["C"] = float(np.mean(w_hat @ axis) / (axis @ axis))
    return out


@pytest.fixture(scope="module")
def abc_table():
    """{(box, orientation, r): decomposition} for every box, orientation and separation."""
    table = {}
    for size, grid in BOXES:
        for name, n in ORIENTATIONS.items():
            for r in SEPARATIONS:
                rvec = r * A_RADIUS * n
                table[size, name, r] = decompose(rvec, *pair_motion(size, grid, rvec))
    return table


def far_field_abc(r: float) -> dict[str, float]:
    """Far field A, B, C of eq 2-29 (C with the corrected 5/(2 r^3), see the module docstring).

    C's r^-6 term is left out: it is the size of C's tolerance below, and unverified.
    """
    a, b, _ = batchelor_green_ABC(r)
    return {"A": float(a), "B": float(b), "C": 2.5 / r**3}


def tolerance(key: str, r: float) -> float:
    """Allowed |FCM - far field| before the image bound.

    FCM with stresslets has the exact r^-3 physics (the stresslet (20/3) pi mu a^3 E and its
    far field), but its Gaussian envelopes only approximate the finite-size corrections that
    give the r^-5 terms of A and B (the rigid sphere's a^2/6 Laplacian Faxen term and degenerate
    quadrupole); C has no r^-5 term and its first correction is -25/(4 r^6).  The allowed error
    is the size of that first correction, so the test asserts that the leading order is exact
    and the remainder is of the order FCM does not resolve (fig 2-5: FCM within plotting
    accuracy of the exact values from gaps of 0.25a on).
    """
    return {"A": 8.0 / r**5, "B": 16.0 / (3.0 * r**5), "C": 25.0 / (4.0 * r**6)}[key]


@pytest.mark.parametrize("orientation", list(ORIENTATIONS))
@pytest.mark.parametrize("r", SEPARATIONS)
def test_fcm_stresslet_pair_matches_batchelor_green_far_field(abc_table, orientation, r):
    (small, _), (large, _) = BOXES
    got = abc_table[large, orientation, r]
    near = abc_table[small, orientation, r]
    truth = far_field_abc(r)
    # eq 2-25 is the general form of the relative velocity: nothing normal to r and E.r
    assert got["rest"] < 1e-8
    # B is pure r^-5 (finite size): its own test below fits it; a tolerance of its own size
    # here would pass anything from 0 to 2B
    for key in ("A", "C"):
        if np.isnan(got[key]):
            continue
        # periodic images: what is left at 30a is the change from 20a to 30a times
        # (1/30)/(1/20 - 1/30) = 2 if they decay as slowly as 1/L (measured changes, 16a to 40a
        # boxes, decay at least that fast; at r = 6: A 4.3e-4, B 2.3e-4, C 4.8e-4)
        images = 2.0 * abs(near[key] - got[key])
        assert abs(got[key] - truth[key]) <= tolerance(key, r) + images, (key, got[key], truth[key])


def test_B_is_the_finite_size_r5_term(abc_table):
    """B(r) of FCM with stresslets decays as r^-5 with Batchelor-Green's coefficient 16/3.

    B has no r^-3 term: it is the finite-size (Faxen and degenerate-quadrupole) physics that
    FCM's Gaussians only approximate.  The images are removed as in the test above (the 30a
    value minus twice its change from 20a, if they decay as slowly as 1/L), then B r^p is fitted
    over r = 2.5 .. 4a, where B is at least ten times its image correction.  Asserted: the
    exponent p within 0.5 of 5 (a wrong order, r^-3 or r^-7, is 2 away) and the coefficient
    within 15% of 16/3 (measured: p = 5.08, coefficient 4.63, -13%; fig 2-5 shows FCM within
    plotting accuracy of the exact B from gaps of 0.25a).
    """
    (small, _), (large, _) = BOXES
    rs = np.array([r for r in SEPARATIONS if r <= 4.0])
    b = np.array([abc_table[large, "flow (0 deg)", r]["B"] - 2.0 * (abc_table[small, "flow (0 deg)", r]["B"]
                                                                   - abc_table[large, "flow (0 deg)", r]["B"])
                  for r in rs])
    slope, intercept = np.polyfit(np.log(rs), np.log(b), 1)
    ref = "Batchelor & Green 1972: B = 16/(3 r^5) far field (eq 2-29)"
    check_close("FCM pair in shear: decay exponent of B(r)", -slope, 5.0, atol=0.5, reference=ref,
                tolerance_from="wrong orders (3 or 7) are 2 away; fitted over r = 2.5..4a")
    coefficient = float(np.exp(np.mean(np.log(b) + 5.0 * np.log(rs))))
    check_close("FCM pair in shear: r^-5 coefficient of B", coefficient, 16.0 / 3.0, rtol=0.15, reference=ref,
                tolerance_from="FCM's Gaussian finite-size terms vs exact B at r <= 4a (fig 2-5)")


def test_oblique_orientation_gives_the_same_functions(abc_table):
    # A and B depend on |r| only (isotropy): the out-of-plane pair must give the in-plane values.
    # The periodic lattice is not isotropic, so its images differ between orientations: allow
    # twice the larger image change (20a -> 30a) of the two, plus 1e-4 for the grid, whose
    # anisotropy at sigma/dx = 1.35 is of that order (spectral.py); measured differences <= 1.4e-4
    (small, _), (large, _) = BOXES
    for r in SEPARATIONS:
        oblique = [abc_table[size, "oblique (1,1,1)", r] for size in (small, large)]
        for key, plane in (("A", "extensional (45 deg)"), ("B", "flow (0 deg)")):
            inplane = [abc_table[size, plane, r] for size in (small, large)]
            images = 2.0 * max(abs(x[0][key] - x[1][key]) for x in (oblique, inplane))
            assert abs(oblique[1][key] - inplane[1][key]) <= images + 1e-4, (key, r)


def test_spheres_without_stresslets_follow_the_undisturbed_shear():
    # dipole="torque": a force-free, torque-free sphere without stresslet does not disturb the
    # fluid, so A = B = C = 0: the velocities are the background's to round-off
    size, grid = BOXES[0]
    for n in ORIENTATIONS.values():
        rvec = 3.0 * A_RADIUS * n
        v, w = pair_motion(size, grid, rvec, dipole="torque")
        assert v[1] - v[0] == pytest.approx([GAMMA * rvec[1], 0.0, 0.0], abs=1e-12)
        assert w == pytest.approx(np.tile([0.0, 0.0, -0.5 * GAMMA], (2, 1)), abs=1e-12)


# ---------------------------------------------------------------------------- trajectories

#: small setting: box 12.8a on 32^3 (sigma/dx = 1.41), start (-4a, 1a, 0), AB4 with dt gamma = 0.1
TRAJECTORY = dict(size=12.8, grid=32, start=(-4.0, 1.0), dt=0.1)


@pytest.fixture(scope="module")
def trajectories():
    """The barrier-only and the lubricated trajectory of the small setting."""
    logger = logging.getLogger("fcmfem.interactions")
    level = logger.level
    logger.setLevel(logging.ERROR)  # GMRES/overlap warnings would flood the log; gaps are asserted
    try:
        return {m: relative_trajectory(m, **TRAJECTORY) for m in ("barrier", "lubrication")}
    finally:
        logger.setLevel(level)


def test_barrier_breaks_fore_aft_symmetry_and_lubrication_keeps_it(trajectories):
    barrier, lub = trajectories["barrier"], trajectories["lubrication"]
    # reversibility: the hydrodynamic trajectory comes back to its offset.  What breaks it
    # numerically is the time step: the lubrication force switches on and off discontinuously
    # at r = 2.2a, where AB4 drops to first order.  Measured residue 0.0120a / 0.0077a / 0.0039a
    # at dt gamma = 0.1 / 0.05 / 0.025 (proportional to dt: it vanishes with the step), so the
    # bound is 0.2 a gamma dt = 0.02a at this dt (2% of the initial offset)
    tol = 0.2 * A_RADIUS * GAMMA * TRAJECTORY["dt"]
    assert abs(lub.net_offset) < tol
    # the barrier's drift does not depend on dt (0.7208a at dt 0.1, 0.7204a at 0.05): physics,
    # not a time-step error, and far above the lubricated residue
    assert barrier.net_offset > 10 * tol
    # both models keep the spheres apart (the barrier's F_ref of table 2-6 was chosen for that;
    # lubrication diverges at contact): measured min gaps 0.007a and 0.004a
    assert barrier.min_gap > 0 and lub.min_gap > 0
