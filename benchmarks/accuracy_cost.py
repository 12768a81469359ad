"""Accuracy against cost of the FE and spectral FCM backends: one mobility solve, three scenes.

A *mobility solve* is one ``mobility.solve_mobility`` call (thesis section 2-1): spread the
forces F, torques T and stresslets S, solve Stokes, filter V, Omega and the strain E, and
iterate on S until the particles are rigid (eq 2-11, rigidity CG to RIGIDITY_RTOL).  For each
backend and resolution this script measures

    error  = |X - X_ref| / |X_ref|   (2-norm over particles) for X = V', Omega', S, where V' and
             Omega' are the disturbance parts (the background shear removed),
    first  = seconds to build the backend (mesh read, assembly, multigrid set-up or MUMPS
             factorisation; spectral: grid and wavenumbers) plus its first mobility solve,
    repeat = seconds of the same mobility solve again on the built backend: the minimum over
             ``--repeats`` (more for cheap solves, as many as fit in REPEAT_BUDGET_S, up to 50;
             one for solves over SLOW_S); the configuration's envelope stencils are kept, as
             in a rigidity iteration or the stages of a time step.

Scenes (docs/accuracy.md lists the keys; the JSON holds everything needed to rerun a point):
  sphere      one sphere (a = 1) in a periodic box L = 2 pi with a force, a torque and shear rate
              1.  Truth: Hasimoto's periodic drag V 6 pi mu a / F = 1 - 2.8373 a/L + 4 (a/L)^3,
              Omega 8 pi mu a^3 / T = 1 - (4 pi/3)(a/L)^3 (spectral module docstring; exact for
              FCM up to exponentially small terms); S from the finest spectral solve, whose
              distance to the unbounded (20/3) pi mu a^3 E is reported (the periodic images).
  suspension  20 random spheres (a = 1 and 0.8, phi = 0.12) in a periodic box L = 8, random
              forces and torques, shear rate 1.  Truth: the finest spectral solve.
  wall        one sphere at h = 2a from the wall y = 0 of a Couette cell 64a x 64a x 64a (FE
              only, graded gmsh meshes refined around the sphere, meshes/couette_graded.py),
              a force along and across the wall and a torque, no shear.  Truth: the finest FE
              solve (P3); the FCM-versus-rigid-sphere distance (Brenner 1961 normal, Faxén
              parallel, tests/test_wall_mobility.py) is drawn as the level below which
              refining the FE mesh no longer improves the physics.

Expected run time on 2 loaded cores: 10-15 min (``--quick``: ~1 min).  One process; the FE
backends run serially, the spectral ones on numba's threads.

Run:  .venv/bin/python benchmarks/accuracy_cost.py [--quick] [--repeats 3] [--scenes sphere wall]
writes docs/data/accuracy_cost.json and docs/img/accuracy_cost_<scene>.png
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".venv" / "numba-cache"))

from fcmfem.domains import PeriodicBox  # noqa: E402
from fcmfem.mobility import MobilityResult, ShearFlow, solve_mobility  # noqa: E402
from fcmfem.placement import random_positions  # noqa: E402
from fcmfem.spectral import SpectralBackend  # noqa: E402

SCHEMA = "fcmfem.accuracy_cost/1"
VISCOSITY = 1.0
#: rigidity tolerance of every solve: below every error charted, so the CG does not set the floor
RIGIDITY_RTOL = 1e-8
#: FE Krylov tolerance (fieldsplit MINRES); LU is exact either way
FE_RTOL = 1e-9
#: the reference solves' truncation (Gaussian mass outside 8 sigma: 1e-14)
REFERENCE_TRUNCATION = 8.0
#: Hasimoto (1959) constant to ten digits (2.8373 drops 3e-6 of it, 5e-7 of V at a/L = 1/2 pi)
HASIMOTO = 2.837297479
SLOW_S = 10.0
REPEAT_BUDGET_S = 2.0
STRESSLET_RIGID = 20.0 / 3.0 * math.pi  # S = (20/3) pi mu a^3 E of a rigid sphere in a linear flow
WALL_CELL, WALL_H = 64.0, 2.0
#: wall meshes (meshes/couette_graded.py): cell size 0.3 s (1 + distance to the sphere) up to 16a,
#: so that a scale s refines the whole envelope (the grading too), dofs ~ 1/s^3
GRADED_H, GRADED_BULK = 0.3, 16.0


# ---- Scenes -----------------------------------------------------------------------------------
@dataclass
class Scene:
    """One benchmark scene: a box, spheres with forces and torques, a background shear.

    positions (N,3), radii (N,), force (N,3), torque (N,3); ``kind`` "periodic" or "couette"
    (walls at y = 0 and Ly); the shear is u = shear_rate (y - Ly/2) e_x.
    """

    name: str
    kind: str
    size: tuple[float, float, float]
    positions: np.ndarray
    radii: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    shear_rate: float
    description: str

    @property
    def background(self) -> ShearFlow:
        return ShearFlow(self.shear_rate, 0.5 * self.size[1])

    def keys(self) -> dict:
        """The scene-file tables (docs/contract.md) that reproduce this scene."""
        return {
            "fluid": {"viscosity": VISCOSITY},
            "domain": {"kind": self.kind, "size": list(self.size), "shear_rate": self.shear_rate},
            "particles": {"positions": self.positions.tolist(), "radius": self.radii.tolist(),
                          "force": self.force.tolist(), "torque": self.torque.tolist()},
            "model": {"kind": "fcm", "dipole": "stresslet"},
            "solver": {"rigidity_rtol": RIGIDITY_RTOL},
        }


def sphere_scene() -> Scene:
    """One sphere slightly off the box centre (off the mesh's symmetry planes)."""
    length = 2.0 * math.pi
    centre = np.array([[length / 2 + 0.3, length / 2 + 0.1, length / 2 - 0.2]])
    return Scene("sphere", "periodic", (length,) * 3, centre, np.array([1.0]), np.array([[0.6, 0.8, 0.0]]), np.array([[0.0, 0.3, 1.0]]), 1.0,
                 "one sphere a = 1 in a periodic box L = 2 pi, force, torque, shear rate 1")


def suspension_scene() -> Scene:
    """Twenty spheres of two sizes, placed by ``placement.random_positions`` (seeded)."""
    length = 8.0
    radii = np.repeat([1.0, 0.8], 10)
    pos = random_positions(PeriodicBox((length,) * 3), radii, seed=3, min_gap=0.1)
    rng = np.random.default_rng(4)
    return Scene("suspension", "periodic", (length,) * 3, pos, radii, rng.normal(size=(20, 3)),
                 rng.normal(size=(20, 3)), 1.0,
                 "20 random spheres (a = 1, 0.8; phi = 0.12) in a periodic box L = 8, random F and T, shear rate 1")


def wall_scene() -> Scene:
    """One sphere near the wall y = 0 of a wide Couette cell (the far wall and images < 0.3%)."""
    c = WALL_CELL
    return Scene("wall", "couette", (c, c, c), np.array([[c / 2, WALL_H, c / 2]]), np.array([1.0]),
                 np.array([[1.0, 1.0, 0.0]]), np.array([[0.0, 0.0, 0.5]]), 0.0,
                 f"one sphere a = 1 at h = {WALL_H:g}a from the wall y = 0 of a Couette cell {c:g}^3, "
                 "force along x (parallel) and y (normal), torque along z, no shear")


SCENES = {"sphere": sphere_scene, "suspension": suspension_scene, "wall": wall_scene}


# ---- Methods ----------------------------------------------------------------------------------
@dataclass
class Method:
    """A backend at one resolution: ``solver`` holds the scene's [solver] keys, ``graded`` the
    meshes/couette_graded.py parameters of a wall mesh (None: structured ``cells``)."""

    family: str
    solver: dict
    graded: dict | None = None

    @property
    def backend(self) -> str:
        return self.solver["backend"]


def fe(degree: int, linear: str, cells: int) -> Method:
    return Method(f"FE P{degree} {linear}", {"backend": "fem", "cells": [cells] * 3, "degree": degree,
                                              "linear": linear, "rtol": FE_RTOL, "truncation": 6.0})


def fe_graded(degree: int, linear: str, scale: float) -> Method:
    m = fe(degree, linear, 0)
    del m.solver["cells"]
    m.graded = {"scale": scale, "h_point": GRADED_H * scale, "grading": GRADED_H * scale, "h_bulk": GRADED_BULK}
    return m


def spectral(grid: int, truncation: float) -> Method:
    return Method(f"spectral trunc {truncation:g} sigma",
                  {"backend": "spectral", "grid": [grid] * 3, "truncation": truncation})


def methods(scene: str, quick: bool) -> tuple[list[Method], Method | None]:
    """The resolutions charted for a scene, and its reference (None: an analytic one only)."""
    if scene == "sphere":
        if quick:
            return [fe(2, "fieldsplit", 6), fe(2, "lu", 6), fe(2, "lu", 8), fe(3, "lu", 4),
                    *(spectral(g, 6.0) for g in (12, 16, 24)), spectral(16, 4.0)], spectral(64, REFERENCE_TRUNCATION)
        return ([*(fe(2, "fieldsplit", n) for n in (6, 8, 10, 12, 16)), *(fe(2, "lu", n) for n in (6, 8, 10, 12)),
                 *(fe(3, "lu", n) for n in (4, 6, 8)), *(fe(3, "fieldsplit", n) for n in (4, 6)),
                 *(spectral(g, 6.0) for g in (12, 16, 24, 32, 48)), *(spectral(g, 4.0) for g in (16, 24, 32))],
                spectral(96, REFERENCE_TRUNCATION))
    if scene == "suspension":
        if quick:
            return [fe(2, "lu", 8), *(spectral(g, 6.0) for g in (24, 32)), spectral(32, 4.0)], \
                spectral(96, REFERENCE_TRUNCATION)
        return ([*(fe(2, "fieldsplit", n) for n in (8, 10, 12, 16)), *(fe(2, "lu", n) for n in (8, 10, 12)),
                 *(fe(3, "lu", n) for n in (4, 6)), fe(3, "fieldsplit", 6),
                 *(spectral(g, 6.0) for g in (24, 32, 48, 64)), *(spectral(g, 4.0) for g in (32, 48))],
                spectral(128, REFERENCE_TRUNCATION))
    if quick:
        return [fe_graded(2, "lu", 1.4), fe_graded(2, "fieldsplit", 1.4), fe_graded(2, "lu", 1.0)], \
            fe_graded(2, "lu", 0.65)
    return ([*(fe_graded(2, "lu", s) for s in (1.4, 1.0, 0.8, 0.65)),
             *(fe_graded(2, "fieldsplit", s) for s in (1.4, 1.0, 0.8)),
             *(fe_graded(3, "lu", s) for s in (1.4, 1.0))], fe_graded(3, "lu", 0.8))


# ---- Building and timing ----------------------------------------------------------------------
def graded_mesh(scene: Scene, spec: dict, folder: Path) -> Path:
    """The gmsh Couette mesh of ``spec`` refined around the scene's spheres (meshes/couette_graded.py)."""
    from meshes.couette_graded import CouetteMesh, make_couette_mesh

    mesh = CouetteMesh(scene.size, h_bulk=spec["h_bulk"], h_wall=spec["h_bulk"], grading=spec["grading"],
                       points=[tuple(p) for p in scene.positions], h_point=spec["h_point"])
    return make_couette_mesh(folder / f"{scene.name}_{spec['scale']:g}.msh", mesh)


def build(method: Method, scene: Scene, folder: Path):
    """(backend, seconds spent making a mesh file) of a method for a scene."""
    s = method.solver
    if method.backend == "spectral":
        return SpectralBackend(scene.size, VISCOSITY, tuple(s["grid"]), truncation=s["truncation"]), 0.0
    from fcmfem.fem import FEMBackend

    mesh, mesh_s = None, 0.0
    if method.graded is not None:
        t0 = time.perf_counter()
        mesh = str(graded_mesh(scene, method.graded, folder))
        mesh_s = time.perf_counter() - t0
    cells = tuple(s.get("cells", (1, 1, 1)))
    return FEMBackend(scene.kind, scene.size, VISCOSITY, cells=cells, mesh=mesh, degree=s["degree"],
                      linear=s["linear"], rtol=s["rtol"], truncation=s["truncation"]), mesh_s


def mobility(backend, scene: Scene, force=None, torque=None) -> MobilityResult:
    """The scene's rigid-sphere mobility solve (its own forces and torques unless given)."""
    return solve_mobility(backend, scene.positions, scene.radii, scene.force if force is None else force,
                          scene.torque if torque is None else torque, scene.background, dipole="stresslet",
                          rtol=RIGIDITY_RTOL)


def disturbance(res: MobilityResult, scene: Scene) -> dict[str, np.ndarray]:
    """V', Omega' (the background shear removed) and S of a solve."""
    bg = scene.background.moments(scene.positions)
    return {"V": res.velocity - bg.velocity, "Omega": res.angular_velocity - bg.angular_velocity,
            "S": res.stresslet}


def relative_errors(got: dict, ref: dict) -> dict[str, float]:
    return {k: float(np.linalg.norm(got[k] - ref[k]) / np.linalg.norm(ref[k])) for k in ref}


@dataclass
class Measured:
    """A method's answer and its costs (seconds), with the backend kept open for extra solves."""

    method: Method
    backend: object
    answer: dict
    result: MobilityResult
    first_s: float
    repeat_s: float
    setup_s: float
    mesh_s: float
    info: dict = field(default_factory=dict)


def measure(method: Method, scene: Scene, repeats: int, folder: Path) -> Measured:
    t0 = time.perf_counter()
    backend, mesh_s = build(method, scene, folder)
    t1 = time.perf_counter()
    res = mobility(backend, scene)
    t2 = time.perf_counter()
    times = []
    # a mobility solve slower than SLOW_S is timed once more: its noise is a small fraction of it;
    # cheap ones are repeated for about REPEAT_BUDGET_S, so that their minimum finds a quiet moment
    count = 1 if t2 - t1 >= SLOW_S else max(repeats, min(50, int(REPEAT_BUDGET_S / max(t2 - t1, 1e-3))))
    for _ in range(count):
        t = time.perf_counter()
        mobility(backend, scene)
        times.append(time.perf_counter() - t)
    if method.backend == "spectral":
        info = {"unknowns": 3 * int(np.prod(backend.grid)), "grid_points": int(np.prod(backend.grid)),
                "sigma_dipole_over_dx": float(np.min(scene.radii) / (6 * math.sqrt(math.pi)) ** (1 / 3)
                                              / np.max(backend.spacing))}
    else:
        info = {"unknowns": int(backend.dofs), "dofs": int(backend.dofs), "h_max": float(backend.mesh_size()),
                "warnings": backend.warnings(scene.positions, scene.radii)}
    return Measured(method, backend, disturbance(res, scene), res, t2 - t0 - mesh_s, min(times), t1 - t0 - mesh_s,
                    mesh_s, info)


def close(m: Measured) -> None:
    if hasattr(m.backend, "close"):
        m.backend.close()


def warm_up(scene: Scene, folder: Path) -> None:
    """Compile what is compiled once per process or machine (numba kernels, FFCx forms) untimed."""
    if scene.kind == "periodic":  # the whole scene: few and many particles take different kernels
        mobility(SpectralBackend(scene.size, VISCOSITY, (16, 16, 16)), scene)
    from fcmfem.fem import FEMBackend

    cells = (2, 2, 2) if scene.kind == "periodic" else (2, 4, 2)
    for degree in (2, 3):
        for linear in ("lu", "fieldsplit"):
            FEMBackend(scene.kind, scene.size, VISCOSITY, cells=cells, degree=degree, linear=linear).close()


# ---- References -------------------------------------------------------------------------------
def sphere_truth(scene: Scene) -> dict[str, np.ndarray]:
    """Hasimoto's periodic V and Omega of the single sphere (spectral module docstring)."""
    a, length = float(scene.radii[0]), float(scene.size[0])
    x = a / length
    v = scene.force / (6 * math.pi * VISCOSITY * a) * (1 - HASIMOTO * x + 4 * x**3)
    om = scene.torque / (8 * math.pi * VISCOSITY * a**3) * (1 - 4 * math.pi / 3 * x**3)
    return {"V": v, "Omega": om}


def wall_check(ref: Measured, scene: Scene) -> dict:
    """The reference FE's force-only mobility against the one-wall rigid-sphere series."""
    sys.path.insert(0, str(ROOT / "tests"))
    from fcmfem.theory import normal_wall_mobility as normal_mobility
    from fcmfem.theory import parallel_wall_mobility as parallel_mobility

    res = mobility(ref.backend, scene, force=np.array([[1.0, 1.0, 0.0]]), torque=np.zeros((1, 3)))
    v = res.velocity[0] * 6 * math.pi * VISCOSITY * scene.radii[0]
    h = float(scene.positions[0, 1] / scene.radii[0])
    out = {"h_over_a": h, "parallel_fe": float(v[0]), "parallel_faxen": parallel_mobility(h),
           "normal_fe": float(v[1]), "normal_brenner": normal_mobility(h)}
    out["parallel_deviation"] = out["parallel_fe"] / out["parallel_faxen"] - 1
    out["normal_deviation"] = out["normal_fe"] / out["normal_brenner"] - 1
    return out


def reference(scene: Scene, ref_method: Method, folder: Path) -> tuple[dict, dict, Measured]:
    """(truth per quantity, description, the reference's measurement)."""
    ref = measure(ref_method, scene, 1, folder)
    truth = dict(ref.answer)
    solve = "the reference solve"
    desc = {"method": ref_method.family, "solver": ref_method.solver, "graded_mesh": ref_method.graded,
            "truth": {"V": solve, "Omega": solve, "S": solve}, **ref.info}
    if scene.name == "sphere":
        exact = sphere_truth(scene)
        desc["reference_vs_hasimoto"] = relative_errors(ref.answer, exact)
        truth.update(exact)
        desc["truth"]["V"] = f"Hasimoto 1959: V 6 pi mu a / F = 1 - {HASIMOTO} a/L + 4 (a/L)^3"
        desc["truth"]["Omega"] = "Omega 8 pi mu a^3 / T = 1 - (4 pi / 3)(a/L)^3"
        e = scene.background.moments(scene.positions).strain
        rigid = STRESSLET_RIGID * VISCOSITY * scene.radii[0] ** 3 * e
        desc["truth"]["S"] = "the reference solve (periodic images change S from (20/3) pi mu a^3 E)"
        desc["S_vs_unbounded_rigid"] = float(np.linalg.norm(truth["S"] - rigid) / np.linalg.norm(rigid))
    if scene.name == "wall":
        desc["analytic"] = wall_check(ref, scene)
    return truth, desc, ref


# ---- Output -----------------------------------------------------------------------------------
def machine() -> dict:
    """What ran the benchmark: CPU, cores, load, versions, commit."""
    cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else ""
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    import numba

    try:
        import dolfinx

        dolfinx_version = dolfinx.__version__
    except ImportError:
        dolfinx_version = None
    return {"cpu": cpu, "cores": os.cpu_count(), "load_average": list(os.getloadavg()), "host": platform.node(),
            "python": platform.python_version(), "numpy": np.__version__, "dolfinx": dolfinx_version,
            "numba_threads": numba.config.NUMBA_NUM_THREADS, "processes": 1, "commit": commit}


def point_record(m: Measured, scene: Scene, truth: dict) -> dict:
    errors = relative_errors(m.answer, truth)
    s = m.method.solver
    resolution = m.method.graded["scale"] if m.method.graded else (s.get("grid") or s.get("cells"))[0]
    rec = {"scene": scene.name, "backend": m.method.backend, "family": m.method.family, "solver": s,
           "graded_mesh": m.method.graded, "resolution": resolution, "error": errors,
           "seconds": {"first": m.first_s, "repeated": m.repeat_s, "setup": m.setup_s, "mesh": m.mesh_s},
           "stokes_solves": m.result.solves, "rigidity_iterations": m.result.iterations}
    rec.update({k: v for k, v in m.info.items() if k != "warnings"})
    rec["warnings"] = m.info.get("warnings", [])
    return rec


FAMILY_STYLE = {"FE P2 fieldsplit": ("C0", "o"), "FE P2 lu": ("C1", "s"), "FE P3 lu": ("C2", "D"),
                "FE P3 fieldsplit": ("C3", "^"), "spectral trunc 6 sigma": ("C4", "*"),
                "spectral trunc 4 sigma": ("C5", "v")}


def plot(scene: Scene, points: list[dict], desc: dict, path: Path, command: str) -> None:
    """Three log-log panels (V, Omega, S): error against seconds per mobility solve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6), constrained_layout=True)
    for ax, q in zip(axes, ("V", "Omega", "S")):
        for fam in dict.fromkeys(p["family"] for p in points):
            color, marker = FAMILY_STYLE.get(fam, ("k", "x"))
            pts = [p for p in points if p["family"] == fam]
            err = [max(p["error"][q], 1e-16) for p in pts]
            ax.loglog([p["seconds"]["repeated"] for p in pts], err, marker=marker, color=color,
                      label=f"{fam}, repeated")
            ax.loglog([p["seconds"]["first"] for p in pts], err, marker=marker, color=color, ls="--", mfc="none",
                      alpha=0.7, label=f"{fam}, first")
        if scene.name == "wall" and q == "V":
            a = desc["analytic"]
            level = max(abs(a["parallel_deviation"]), abs(a["normal_deviation"]))
            ax.axhline(level, color="0.4", ls=":", label="finest FE vs Brenner/Faxén")
        ax.set_xlabel("seconds per mobility solve")
        ax.set_ylabel(f"relative error of {q}")
        ax.set_title({"V": "velocity V'", "Omega": "rotation Omega'", "S": "stresslet S"}[q])
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{scene.description}\nreference: {desc['method']}; {command}", fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_scene(name: str, quick: bool, repeats: int, folder: Path, say) -> tuple[dict, list[dict], Scene]:
    scene = SCENES[name]()
    t0 = time.perf_counter()
    warm_up(scene, folder)
    say(f"\n(warm-up {time.perf_counter() - t0:.1f} s)")
    charted, ref_method = methods(name, quick)
    truth, desc, ref = reference(scene, ref_method, folder)
    close(ref)
    say(f"\n## {name}: {scene.description}\nreference {desc['method']} "
        f"({', '.join(f'{k} {v}' for k, v in ref.info.items() if k != 'warnings')}): first {ref.first_s:.2f} s")
    for key in ("reference_vs_hasimoto", "S_vs_unbounded_rigid", "analytic"):
        if key in desc:
            say(f"  {key}: {desc[key]}")
    say(f"{'family':>24} {'resolution':>18} {'size':>9} {'first_s':>8} {'repeat_s':>8} {'solves':>6} "
        f"{'err V':>8} {'err Om':>8} {'err S':>8}")
    points = []
    for method in charted:
        m = measure(method, scene, repeats, folder)
        close(m)
        rec = point_record(m, scene, truth)
        points.append(rec)
        res = m.method.solver.get("grid") or m.method.solver.get("cells") or m.method.graded["scale"]
        res = f"graded s = {res}" if m.method.graded else "x".join(map(str, res))
        size = rec["unknowns"]
        e = rec["error"]
        sec = rec["seconds"]
        say(f"{rec['family']:>24} {res:>18} {size:>9} {sec['first']:>8.3f} {sec['repeated']:>8.3f} "
            f"{rec['stokes_solves']:>6} {e['V']:>8.1e} {e['Omega']:>8.1e} {e['S']:>8.1e}")
        if rec["warnings"]:
            say(f"{'':>24} {len(rec['warnings'])} warning(s), first: {rec['warnings'][0][:110]}")
    return {"description": scene.description, "keys": scene.keys(), "reference": desc}, points, scene


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="a few coarse points per scene (~1 min)")
    p.add_argument("--repeats", type=int, default=3, help="repeated solves timed per point (the minimum is kept)")
    p.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    p.add_argument("--json", type=Path, default=ROOT / "docs" / "data" / "accuracy_cost.json")
    p.add_argument("--img", type=Path, default=ROOT / "docs" / "img", help="folder of accuracy_cost_<scene>.png")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    command = "benchmarks/accuracy_cost.py " + " ".join(sys.argv[1:] if argv is None else argv)
    say = print
    info = machine()
    say(f"# accuracy against cost per mobility solve; {command}\n# machine: {info}")
    t0 = time.perf_counter()
    out = {"schema": SCHEMA, "command": command.strip(), "created": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
           "machine": info, "settings": {"rigidity_rtol": RIGIDITY_RTOL, "fe_rtol": FE_RTOL, "repeats": a.repeats,
                                          "quick": a.quick},
           "scenes": {}, "points": []}
    with tempfile.TemporaryDirectory(prefix="accuracy_cost_") as tmp:
        for name in a.scenes:
            desc, points, scene = run_scene(name, a.quick, a.repeats, Path(tmp), say)
            out["scenes"][name] = desc
            out["points"].extend(points)
            plot(scene, points, desc["reference"], a.img / f"accuracy_cost_{name}.png", command.strip())
    out["machine"]["load_average_end"] = list(os.getloadavg())
    out["wall_seconds"] = time.perf_counter() - t0
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(out, indent=1) + "\n")
    say(f"\nwrote {a.json} and {a.img}/accuracy_cost_<scene>.png in {out['wall_seconds']:.0f} s")


if __name__ == "__main__":
    main()
