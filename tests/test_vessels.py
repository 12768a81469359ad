"""FCM in bounded shapes against closed-form Stokes flows: pipe, Taylor-Couette annulus, sphere container.

* The particle-free flows: Poiseuille in a pipe and u_theta = A r + B / r between turning
  cylinders, reproduced to the discretisation error with the rate fitted over meshes, and the
  torque on the cylinders (what a rheometer measures).
* A sphere pushed along the axis of a sealed pipe (Bohlin / Haberman & Sayre), and at the centre
  of a spherical container given as a gmsh mesh (the exact concentric-sphere solution).
* A free sphere at mid-gap of an annulus moves and spins with the local flow.

P2 contains both particle-free profiles exactly on straight-sided cells, so their error is the
geometric one of the inscribed polygonal walls, O(h^2).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("dolfinx")

from fcmfem import theory  # noqa: E402
from fcmfem.fem import FEMBackend, shapes  # noqa: E402
from fcmfem.mobility import background_flow, solve_mobility  # noqa: E402
from fcmfem.vessels import Annulus, MeshDomain, Pipe  # noqa: E402
from validation import check_bound, check_close  # noqa: E402


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("meshes")


def fitted_rate(h, err) -> float:
    """Slope of log(err) against log(h), least squares."""
    return float(np.polyfit(np.log(h), np.log(err), 1)[0])


def pipe_backend(cache, dom: Pipe, h: float, refine=(), linear: str = "lu", **kw) -> FEMBackend:
    path = shapes.cached_shape("pipe", cache, h=h, radius=dom.radius, length=dom.length, refine=refine)
    flux = {0: dom.flux * dom.length} if dom.flux else None
    return FEMBackend("pipe", dom.size, 1.0, mesh=str(path), periodic=dom.periodic_lengths, flux=flux,
                      linear=linear, **kw)


def annulus_backend(cache, dom: Annulus, h: float, refine=(), linear: str = "lu", **kw) -> FEMBackend:
    path = shapes.cached_shape("annulus", cache, h=h, inner_radius=dom.inner_radius,
                               outer_radius=dom.outer_radius, height=dom.height, refine=refine)
    walls = {k: m for k, m in dom.wall_motions.items() if m.moves()}
    return FEMBackend("annulus", dom.size, 1.0, mesh=str(path), periodic=dom.periodic_lengths, walls=walls,
                      linear=linear, **kw)


def interior_points(dom, n: int, margin: float, seed: int = 0) -> np.ndarray:
    """n random points of the fluid at least ``margin`` from the walls."""
    rng = np.random.default_rng(seed)
    pts = dom.lower + dom.size * rng.random((20 * n, 3))
    gap, _ = dom.wall_distance(pts)
    return pts[dom.contains(pts) & (gap > margin)][:n]


def test_pipe_reproduces_poiseuille_at_second_order(cache):
    dom = Pipe(radius=2.0, length=4.0, flux=1.0)
    pts = interior_points(dom, 300, 0.1)
    exact = dom.background_velocity(pts)
    hs, errs, wall = [1.0, 0.7, 0.5], [], []
    for h in hs:
        be = pipe_backend(cache, dom, h)
        u = be.sample_velocity(pts, background=True)
        errs.append(np.sqrt(np.mean(np.sum((u - exact) ** 2, axis=1))) / np.abs(exact).max())
        wall.append(be.wall_loads(background=True)["wall"]["force"][0])
        be.close()
    # the inscribed polygonal wall moves the no-slip condition inwards by O(h^2/R): rate 2
    check_bound("pipe: Poiseuille flow, convergence rate in h", fitted_rate(hs, errs), above=1.6,
                reference="Poiseuille profile (exact)", tolerance_from="polygonal wall O(h^2/R): rate 2")
    assert errs[-1] < 5e-3, errs
    # the wall carries the pressure drop of the imposed flow: 8 pi mu U L (Poiseuille)
    exact_force = 8 * np.pi * dom.mean_velocity * dom.length
    wall_err = np.abs(np.array(wall) / exact_force - 1)
    assert wall_err[-1] < 1e-2 and wall_err[-1] < wall_err[0], wall


def test_annulus_reproduces_the_couette_flow_and_its_torque(cache):
    dom = Annulus(inner_radius=4.0, outer_radius=8.0, height=4.0, inner_angular_velocity=1.0)
    pts = interior_points(dom, 300, 0.1)
    exact = dom.background_velocity(pts)
    torque = theory.couette_cylinder_torque(1.0, 4.0, 8.0, 1.0, 0.0, 4.0)
    hs, errs, t_in, t_out = [1.4, 1.0, 0.7], [], [], []
    for h in hs:
        be = annulus_backend(cache, dom, h)
        u = be.sample_velocity(pts, background=True)
        errs.append(np.sqrt(np.mean(np.sum((u - exact) ** 2, axis=1))) / np.abs(exact).max())
        loads = be.wall_loads(background=True)
        t_in.append(loads["inner"]["torque"][2])
        t_out.append(loads["outer"]["torque"][2])
        be.close()
    assert fitted_rate(hs, errs) > 1.6, errs
    assert errs[-1] < 3e-3, errs
    # the torque of the true traction on each cylinder, -/+ 4 pi mu B H, to O(h^2) of the
    # polygonal radii (measured 0.3% at h = 0.7): 1% here; the two cylinders balance
    check_close("annulus 4/8: inner cylinder torque", t_in[-1], torque, rtol=1e-2,
                reference="Couette torque -4 pi mu B H (exact)", tolerance_from="O(h^2) polygonal radii, 0.3% at h = 0.7")
    assert abs(t_out[-1] / -torque - 1) < 1e-2, (t_in, t_out, torque)
    assert abs(t_in[-1] + t_out[-1]) < 1e-2 * abs(torque)


@pytest.mark.parametrize("lam", [0.2, 0.3])
def test_sphere_on_the_axis_of_a_sealed_pipe_follows_bohlin(cache, lam):
    a = 1.0
    radius = a / lam
    dom = Pipe(radius=radius, length=3 * radius)
    centre = np.array([[0.5 * dom.length, 0.0, 0.0]])
    be = pipe_backend(cache, dom, 1.0, refine=[(tuple(centre[0]), 2.5 * a, 0.4)], linear="fieldsplit", rtol=1e-8)
    m = be.solve(centre, np.array([a]), np.array([[1.0, 0.0, 0.0]]), None)
    ratio = m.velocity[0, 0] * 6 * np.pi * a
    # the bound, 2%; measured -0.35% (lam 0.2) and -0.7% (0.3): FCM's Gaussian differs
    # from a rigid sphere at O(lam^3) in the wall reflection, and the mesh adds O(h^2).
    # Images one period away (3R) are screened by the wall, as exp(-4.5 x / R).
    check_close(f"pipe: sphere on the axis, mobility at a/R = {lam}", ratio, theory.bohlin_pipe_mobility(lam),
                rtol=0.02, reference="Bohlin 1960 series", tolerance_from="FCM vs rigid sphere O(lam^3) + mesh O(h^2)")
    assert abs(ratio / theory.haberman_sayre_pipe_mobility(lam) - 1) < 0.02, ratio
    # on the axis, symmetry leaves no sideways drift; the unstructured mesh is not symmetric, so
    # some is left, a discretisation error like the 0.35-0.7% of V itself (gmsh meshes differ
    # between runs: measured 0.4e-4 to 1.0e-4 of V): bound 1e-3
    assert np.abs(m.velocity[0, 1:]).max() < 1e-3 * m.velocity[0, 0]
    be.close()


def test_sphere_at_the_centre_of_a_spherical_container(cache, tmp_path):
    a, radius = 1.0, 5.0
    path = shapes.write_shape("ball", tmp_path / "container.msh", h=1.2, radius=radius,
                              refine=[((0.0, 0.0, 0.0), 2.5 * a, 0.4)])
    dom = MeshDomain.read(path)
    be = FEMBackend("mesh", dom.size, 1.0, mesh=str(path), periodic=np.zeros(3), linear="fieldsplit", rtol=1e-8)
    assert be.net_force == "walls"  # a closed container: nothing but the walls can balance a force
    m = be.solve(np.zeros((1, 3)), np.array([a]), np.array([[0.0, 0.0, 1.0]]), None)
    ratio = m.velocity[0, 2] * 6 * np.pi * a
    # the exact concentric-sphere result; 2% as the issue asks (FCM differs at O(lam^3))
    check_close("spherical container R = 5a: centred sphere mobility", ratio,
                theory.concentric_sphere_mobility(a / radius), rtol=0.02,
                reference="concentric spheres (exact, Happel & Brenner)", tolerance_from="FCM vs rigid sphere O(lam^3)")
    # the container holds the sphere's whole force (the walls' load balances it to the solve)
    force = be.wall_loads()["wall"]["force"]
    np.testing.assert_allclose(force, [0.0, 0.0, 1.0], atol=2e-3)
    be.close()


def test_free_sphere_at_mid_gap_moves_and_spins_with_the_flow(cache):
    dom = Annulus(inner_radius=4.0, outer_radius=12.0, height=6.0, inner_angular_velocity=1.0)
    a, r0 = 1.0, 8.0
    centre = np.array([[r0, 0.0, 3.0]])
    be = annulus_backend(cache, dom, 1.0, refine=[(tuple(centre[0]), 2.5 * a, 0.4)], linear="fieldsplit", rtol=1e-8)
    res = solve_mobility(be, centre, np.array([a]), background=background_flow(dom, be), dipole="stresslet")
    local = be.background_moments(centre, np.array([a]))
    u_theta = dom.background_velocity(centre)[0, 1]
    A, B = dom.coefficients()
    # Against the same mesh's particle-free flow: only the wall effect on a free sphere in
    # shear, d = 4a from each wall: (5/16)(a/d)^3 = 0.5% of the velocity relative to each
    # wall (Goldman, Cox & Brenner 1967, far field), +0.7% net here; measured -0.35%.  1.5%.
    assert abs(res.velocity[0, 1] / local.velocity[0, 1] - 1) < 0.015, (res.velocity[0], local.velocity[0])
    # Against u_theta = A r + B / r (harmonic, so the Gaussian filter leaves it unchanged): the
    # coarse mesh's polygonal cylinders add O(h^2) = 1.0% at h = 1 (0.6% at 0.8, 2.1% at 1.5).
    assert abs(res.velocity[0, 1] / u_theta - 1) < 0.025, (res.velocity[0], u_theta)
    assert abs(res.velocity[0, 0]) < 0.02 * abs(u_theta)  # no radial migration of one sphere at Re = 0
    # the spin follows the local vorticity, (1/2) curl u = A e_z, to the same wall and mesh effects
    check_close("annulus: free sphere spin at mid-gap", res.angular_velocity[0, 2], A, rtol=0.03,
                reference="local vorticity (1/2) curl u = A (Couette)", tolerance_from="walls O((a/d)^3) + mesh O(h^2)")
    # and the sphere resists the local strain e_r_theta = -B / r^2 with S = (20/3) pi mu a^3 E,
    # raised by the walls at O((a/d)^3): 5%
    s_rigid = 20.0 / 3.0 * np.pi * a**3 * (-B / r0**2)
    assert abs(res.stresslet[0, 0, 1] / s_rigid - 1) < 0.05, (res.stresslet[0], s_rigid)
    be.close()


RANDOM_PIPE = """
name = "random-pipe"
[domain]
kind = "pipe"
radius = 3.5
length = 10.0
flow = {{ mean_velocity = 1.0 }}
[particles]
radius = 1.0
random = {{ count = 6, seed = 5, min_gap = 0.3 }}
[model]
dipole = "stresslet"
repulsion = {{ range = 2.2 }}
[solver]
mesh_size = 0.9
rigidity_rtol = 1e-4
[time]
steps = {steps}
dt = 0.1
[output]
every = 2
fields = {fields}
"""


@pytest.mark.parametrize("steps", [0, 8])
def test_random_suspension_in_a_pipe_runs_from_the_cli(tmp_path, steps):
    """Random spheres carried by Poiseuille flow: the CLI run, its statistics and field file;
    8 steps of dt 0.1 at the wall shear rate 4U/R = 1.1 are about one strain unit."""
    import json

    from fcmfem.cli import main
    from fcmfem.scene import load_scene
    from fcmfem.trajectory import read_trajectory

    path = tmp_path / "s.toml"
    path.write_text(RANDOM_PIPE.format(steps=steps, fields="true" if steps == 0 else "false"))
    assert main(["check", str(path)]) == 0
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    dom = load_scene(path).domain()
    pos, radii = np.asarray(res["positions"]), np.asarray(res["radii"])
    gap, _ = dom.wall_distance(pos)
    assert np.all(gap > radii), gap  # the barrier keeps every sphere off the wall
    # carried down the pipe near the local Poiseuille velocity (within the shear over a radius)
    local = dom.background_velocity(pos)[:, 0]
    assert np.all(np.abs(np.asarray(res["velocity"])[:, 0] - local) < dom.rate_scale * radii), res["velocity"]
    assert res["model"]["background"].startswith("poiseuille")
    prof = res["statistics"]["radial_profile"]
    assert len(prof["r"]) == len(prof["volume_fraction"]) and prof["velocity_component"] == "x"
    # the radial profile holds every sphere once per sample: sum phi(r) dV = N v_p
    volume = np.pi * np.diff(np.linspace(0.0, dom.radius, len(prof["r"]) + 1) ** 2) * dom.length
    assert abs(np.sum(np.asarray(prof["volume_fraction"]) * volume) / (len(radii) * 4 / 3 * np.pi) - 1) < 1e-9
    if steps:
        traj = read_trajectory(tmp_path / "out" / "trajectory.xyz")
        assert traj["positions"].shape[0] == steps // 2 + 1
    else:
        import h5py

        with h5py.File(tmp_path / "out" / "fields.h5", "r") as f:
            names = set(f["Function"])
        assert {"velocity", "pressure", "background_velocity"} <= names, names


def test_annulus_scene_reports_the_rheometer_torque(tmp_path):
    """One free sphere at mid-gap: the torque on the cylinders and the viscosity it gives."""
    import json

    from fcmfem.cli import main

    path = tmp_path / "s.toml"
    path.write_text("""
name = "annulus-torque"
[domain]
kind = "annulus"
inner_radius = 3.0
outer_radius = 6.0
height = 4.0
inner_angular_velocity = 1.0
[particles]
radius = 1.0
positions = [[4.5, 0.0, 2.0]]
[solver]
mesh_size = 0.8
""")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    st = json.loads((tmp_path / "out" / "results.json").read_text())["statistics"]
    torque = st["wall_torque"]
    # the particle-free FE torque matches -4 pi mu B H to the polygonal-radius error (1%)
    assert abs(torque["particle_free_inner"] / torque["newtonian_inner"] - 1) < 0.01, torque
    assert abs(torque["inner"] + torque["outer"]) < 1e-2 * abs(torque["inner"])  # Stokes: no net torque
    # one sphere in 339 a^3 of fluid, phi = 0.0124: Einstein's 1 + 2.5 phi = 1.031 for a dilute
    # suspension; one sphere in a narrow gap is no dilute suspension, so only the sign and size:
    # more viscous, by less than 3 Einstein increments
    phi = 4 / 3 * np.pi / (np.pi * (36 - 9) * 4)
    assert 1.0 < st["wall_viscosity"] < 1 + 3 * 2.5 * phi, st["wall_viscosity"]


def test_container_turning_rigidly_carries_a_free_sphere_exactly(tmp_path):
    """kind = "mesh" with a moving wall, from the CLI: a spherical container turning at Omega about
    z holds the fluid in rigid rotation u = Omega x x (no strain, uniform pressure).  The flow is
    linear, so P2 holds it exactly on any mesh, and a free sphere must move at Omega x Y and spin
    at Omega with no stresslet.  What is left is the envelope quadrature's error in the first
    moments of the Gaussians on this coarse mesh (h / sigma = 3.3, warned): measured 5e-5 of
    |V|; asserted at 1e-3."""
    import json

    from fcmfem.cli import main

    mesh = shapes.write_shape("ball", tmp_path / "container.msh", h=0.9, radius=4.0)
    path = tmp_path / "s.toml"
    path.write_text(f"""
name = "turning-container"
[domain]
kind = "mesh"
mesh = "{mesh}"
[domain.walls.wall]
angular_velocity = [0.0, 0.0, 1.0]
[particles]
radius = 1.0
positions = [[1.5, 0.0, 0.3], [-1.0, 0.5, -1.2]]
[solver]
rtol = 1e-10
rigidity_rtol = 1e-8
""")
    assert main(["check", str(path)]) == 0
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    pos = np.asarray(res["positions"])
    np.testing.assert_allclose(res["velocity"], np.cross([0.0, 0.0, 1.0], pos), atol=1e-3)
    np.testing.assert_allclose(res["angular_velocity"], [[0.0, 0.0, 1.0]] * 2, atol=1e-3)
    # against the stresslet of a rigid sphere in a unit strain, (20/3) pi a^3 = 21
    np.testing.assert_allclose(res["stresslet"], 0.0, atol=1e-3 * 20 / 3 * np.pi)
    assert res["model"]["background"] == "moving walls" and res["solver"]["net_force"] == "walls"
    # a rigid rotation exerts no load on its container: against the torque 8 pi mu R^3 Omega of
    # the fluid on a sphere of the container's size turning in unbounded fluid, 1e-3
    loads = res["statistics"]["wall_loads"]["wall"]
    np.testing.assert_allclose(loads["force"] + loads["torque"], 0.0, atol=1e-3 * 8 * np.pi * 4.0**3)
