"""FE mobility of a sphere near a plane wall against the exact rigid-sphere results.

Truths (a sphere of radius a, centre at distance h from one plane wall, mu0 = 1/(6 pi mu a)):

* **normal** to the wall: Brenner (1961, Chem. Eng. Sci. 16:242), exact in
  bispherical coordinates, alpha = arccosh(h/a),

      beta = F / (6 pi mu a V) = (4/3) sinh(alpha) sum_{n>=1} n(n+1) / ((2n-1)(2n+3))
             [ (2 sinh((2n+1) alpha) + (2n+1) sinh(2 alpha))
               / (4 sinh^2((n+1/2) alpha) - (2n+1)^2 sinh^2(alpha)) - 1 ],

  mobility V / (mu0 F) = 1 / beta; its reflection form is beta = 1 + (9/8)(a/h) + (9/8 a/h)^2
  + O((a/h)^3) (Lorentz 1907 for the first term; checked below).
* **parallel** to the wall, torque-free: the method of reflections of Faxén (1923), as
  quoted by Goldman, Cox & Brenner (1967, Chem. Eng. Sci. 22:637) and, as the self-mobility
  of a torque-free sphere, by Swan & Brady (2007, Phys. Fluids 19:113306),

      V / (mu0 F) = 1 - (9/16)(a/h) + (1/8)(a/h)^3 - (45/256)(a/h)^4 - (1/16)(a/h)^5,

  a reflection series: its last retained term, (1/16)(a/h)^5, is 0.2% at h = 2a, the size
  of its truncation error there.

The FE cell (``kind="couette"``, no shear) has two walls and is periodic in x and z; the
sphere sits at distance h from y = 0 in a cell with Lx = Ly = Lz = 64a, on a gmsh mesh
refined around it (``meshes/couette_graded.py``).  What separates the FE answer from the
one-wall truth, each part measured or bounded (the cell sizes by this set-up in larger and
smaller cells, the FCM distance on finer meshes by benchmarks/accuracy_cost.py; docs/accuracy.md):

* FCM is not a rigid sphere: its Gaussian monopole has the Faxén term sigma^2/2 = a^2/(2 pi)
  where a rigid sphere has a^2/6, so the (a/h)^3 coefficients of both series come out
  3/pi = 0.955 of the rigid ones (1 - 3/pi = 4.5% of 1/2 (a/h)^3 normal, of 1/8 (a/h)^3
  parallel: 0.3% and 0.07% at h = 2a), and the rigidity iteration's stresslet, spread with
  sigma' instead of a rigid surface, changes the (a/h)^4 terms by a similar fraction
  (<= 0.2% at h = 2a).  FCM_MODEL = 1% covers both with margin at h >= 2a.
* Mesh: the P2 error of this graded mesh, measured against P3 on a finer one: < 0.4%
  (MESH = 0.5%).
* Second wall and periodic images.  Normal: the force goes into the walls and the flow
  decays exponentially along the walls; the far wall sees the one-wall flow's h^2/r^3 far
  field, a correction ~ (a/H)(h/H)^2 < 0.01%; cells of 16a to 64a gave the same mobility to
  0.2% (IMAGES = 0.2%).  Parallel: the flux gauge (docs/fem.md) keeps the net flow zero,
  like an unbounded channel; the far wall sees the one-wall flow's h/r^2 far field, ~ a h/H^2,
  and the periodic images of the channel's 1/r^2 far field add ~ 1/L^2: in cells of 32a, 48a
  and 64a the parallel mobility at h = 4a was 0.8474, 0.8551, 0.8571 (P2, same local mesh),
  i.e. -c/L^2 with c = 10.5 a^2 (7 at h = 3a, 3 at h = 2a), extrapolating to 0.8597 against
  Faxén's 0.8606; at L = 64a that is 0.25% (IMAGES = 0.5%).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("dolfinx")
pytest.importorskip("dolfinx_mpc")

from fcmfem.fem import FEMBackend  # noqa: E402
from fcmfem.theory import brenner_drag, normal_wall_mobility as normal_mobility  # noqa: E402
from fcmfem.theory import parallel_wall_mobility as parallel_mobility  # noqa: E402
from fcmfem.mobility import solve_mobility  # noqa: E402
from meshes.couette_graded import make_couette_mesh, sphere_near_wall_spec  # noqa: E402
from validation import check_close  # noqa: E402

A = 1.0
CELL = 64.0 * A
FCM_MODEL, MESH = 0.01, 0.005
IMAGES = {"normal": 0.002, "parallel": 0.005}


def test_brenner_series_matches_its_table_and_reflections():
    # the table of Brenner's paper (1961), beta at alpha = 0.5 ... 2.5, 4 decimals printed
    for alpha, beta in ((0.5, 9.2518), (1.0, 3.0361), (1.5, 1.8375), (2.0, 1.4129), (2.5, 1.2220)):
        assert brenner_drag(math.cosh(alpha)) == pytest.approx(beta, abs=1e-4)
    # far from the wall the reflection form holds to O((a/h)^3): the remainder times (h/a)^3
    # stays bounded (it tends to the coefficient of (a/h)^3 as h grows)
    remainders = []
    for h in (20.0, 40.0, 80.0):
        x = 1.0 / h
        remainders.append((brenner_drag(h) - (1.0 + 9.0 / 8.0 * x + (9.0 / 8.0 * x) ** 2)) / x**3)
    assert np.ptp(remainders) < 0.2 * np.max(np.abs(remainders))
    # the parallel series' leading reflection is half the normal one (Lorentz 1907)
    h = 1e4
    assert (1 - parallel_mobility(h)) / (brenner_drag(h) - 1) == pytest.approx(0.5, rel=1e-3)


@pytest.fixture(scope="module", params=[2.0, 3.0, 4.0], ids=lambda h: f"h{h:g}a")
def wall_sphere(request, tmp_path_factory):
    """(h/a, V 6 pi mu a / |F| per axis) of a rigid FCM sphere at distance h from the wall y = 0.

    One solve with the force (1, 1, 0): the mobility of a sphere between parallel walls is
    diagonal (x <-> -x, z <-> -z symmetries), so V_x is the parallel and V_y the normal one.
    """
    h = request.param
    spec, centre = sphere_near_wall_spec(h, CELL, A)
    path = make_couette_mesh(tmp_path_factory.mktemp("wall") / f"wall_{h:g}.msh", spec)
    be = FEMBackend("couette", [CELL] * 3, 1.0, mesh=str(path), linear="lu")
    res = solve_mobility(be, np.array([centre]), np.array([A]), force=np.array([[1.0, 1.0, 0.0]]),
                         dipole="stresslet", rtol=1e-8)
    be.close()
    return h, res.velocity[0] * 6.0 * math.pi * A


@pytest.mark.parametrize("direction, axis, truth", [("normal", 1, normal_mobility),
                                                    ("parallel", 0, parallel_mobility)])
def test_wall_mobility(wall_sphere, direction, axis, truth):
    h, v = wall_sphere
    # tolerance: FCM model (1%) + mesh (0.5%) + second wall and images (module docstring)
    tol = FCM_MODEL + MESH + IMAGES[direction]
    check_close(f"FE sphere {direction} to a plane wall, h = {h:g}a (P2, graded mesh, 64a cell)", v[axis],
                truth(h), rtol=tol,
                reference="Brenner 1961 exact series" if direction == "normal" else
                "Faxén series (Goldman, Cox & Brenner 1967; Swan & Brady 2007)",
                tolerance_from="FCM Gaussian vs rigid sphere 1% + P2 mesh 0.5% + second wall/periodic images")
    assert abs(v[2]) < 1e-3  # no motion across the force plane beyond the mesh's asymmetry


@pytest.mark.parametrize("h, warned", [(1.5, True), (1.75, False)])
def test_the_wall_warning_marks_where_fcm_leaves_the_rigid_sphere(tmp_path, h, warned):
    """Towards the wall FCM has no lubrication: its normal mobility stays finite at contact.  The
    study (benchmarks/stability_study.py part 5) finds it 0.4% off Brenner at h = 1.75a and 3.4%
    at 1.5a (31% at 1.2a); the envelope-cut warning (monopole mass beyond the wall > 1e-3, i.e.
    h < 1.74a) falls in between."""
    spec, centre = sphere_near_wall_spec(h, CELL, A)
    be = FEMBackend("couette", [CELL] * 3, 1.0, mesh=str(make_couette_mesh(tmp_path / "w.msh", spec)), linear="lu")
    res = solve_mobility(be, np.array([centre]), np.array([A]), force=np.array([[0.0, 1.0, 0.0]]),
                         dipole="stresslet", rtol=1e-8)
    w = be.warnings(np.array([centre]), np.array([A]))
    be.close()
    deviation = abs(res.velocity[0, 1] * 6.0 * math.pi * A / normal_mobility(h) - 1.0)
    assert any("a wall cuts the envelopes" in s for s in w) == warned
    # warned: beyond the 1.7% the h >= 2a test allows; not warned: within it
    assert (deviation > FCM_MODEL + MESH + IMAGES["normal"]) == warned, deviation
