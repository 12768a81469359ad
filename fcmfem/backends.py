"""From a scene to its Stokes backend and to the ``model`` entry of results.json.

The one place where scene settings (``solver.*``) become backend arguments, so that the CLI,
the Python API (``run.run_table``) and the pictures build the same solver for a scene.  The FE
backend is imported only when a scene asks for it: the spectral path never loads DOLFINx.
"""

from __future__ import annotations

from .scene import Scene
from .scene_checks import available_memory, estimate_memory, named_radii
from .scene_domains import mesh_sizes

#: ``solver.linear = "auto"`` keeps a factorisation for the run when it replaces at least this
#: many solves (docs/fem.md: at 113k dofs the MUMPS factorisation costs as much as ~200
#: repeated solves, each then 3x cheaper than MINRES) ...
LU_MIN_SOLVES = 200
#: ... and its estimated memory fits in this budget (the project's peak target on 24 GB) and
#: in half the memory available.
LU_MEMORY_BUDGET = 4e9
#: Solves per configuration of a sheared FCM suspension with stresslets: the first solve and
#: ~4 rigidity CG products (benchmarks/bench_fem_dynamics.py); an RK4 start-up step has four.
SOLVES_PER_CONFIGURATION = 5


def expected_solves(scene: Scene) -> int:
    """Rough number of Stokes solves a scene's run will make."""
    tim = scene.time
    if tim["mode"] == "static":
        configurations = tim["samples"]
    elif tim["steps"] == 0:
        configurations = 1
    else:
        configurations = tim["steps"] + 1 + 3 * min(tim["steps"], 3)
    return SOLVES_PER_CONFIGURATION * configurations


def choose_linear(scene: Scene) -> tuple[str, str]:
    """The FE linear solver of a scene and why: ``solver.linear``, or for "auto" LU when its
    factorisation fits the memory budget and the run makes enough solves to repay it."""
    sol = scene.solver
    if sol["linear"] != "auto":
        return sol["linear"], f"solver.linear = {sol['linear']!r}"
    if sol.get("mesh") is not None or scene.vessel is not None:
        return "fieldsplit", "auto: fieldsplit (a mesh's size is not known before it is read or made)"
    lu_bytes = estimate_memory(scene.model, {**sol, "linear": "lu"})
    budget = min(LU_MEMORY_BUDGET, 0.5 * available_memory())
    solves = expected_solves(scene)
    if lu_bytes <= budget and solves >= LU_MIN_SOLVES:
        return "lu", (f"auto: lu (factorisation ~{lu_bytes / 1e9:.1f} GB within {budget / 1e9:.1f} GB, "
                      f"kept for ~{solves} solves)")
    why = (f"LU would need ~{lu_bytes / 1e9:.1f} GB > {budget / 1e9:.1f} GB" if lu_bytes > budget
           else f"~{solves} solves do not repay a factorisation")
    return "fieldsplit", f"auto: fieldsplit ({why})"


def shape_mesh(scene: Scene, comm) -> str:
    """The gmsh file of a bounded scene: built (and cached) for a pipe or annulus, the user's for "mesh"."""
    if scene.domain_kind == "mesh":
        return scene.vessel["mesh"]
    from .fem import shapes

    h, h_wall = mesh_sizes(scene.domain_kind, scene.vessel, scene.solver, named_radii(scene.radius, scene.random))
    params = {k: scene.vessel[k] for k in (("radius", "length") if scene.domain_kind == "pipe"
                                            else ("inner_radius", "outer_radius", "height"))}
    path = None
    if comm.rank == 0:
        path = str(shapes.cached_shape(scene.domain_kind, shapes.default_cache_dir(), h=h, h_wall=h_wall, **params))
    return comm.bcast(path, root=0)


def bounded_arguments(scene: Scene, comm) -> dict:
    """The FEMBackend arguments of a pipe, annulus or mesh scene: mesh, periods, wall motions, flux."""
    dom = scene.domain()
    return {
        "mesh": shape_mesh(scene, comm),
        "periodic": dom.periodic_lengths,
        "walls": {name: motion for name, motion in dom.wall_motions.items() if motion.moves()},
        "wall_centres": {name: motion.center for name, motion in dom.wall_motions.items()},
        "flux": {0: dom.flux * dom.length} if scene.domain_kind == "pipe" and dom.flux else None,
        "wall_distance": lambda points: dom.wall_distance(points)[0],
    }


def make_backend(scene: Scene):
    """The Stokes backend of a FCM scene: ``fem.FEMBackend`` or ``spectral.SpectralBackend``."""
    sol = scene.solver
    if sol["backend"] == "spectral":
        from .spectral import SpectralBackend

        return SpectralBackend(scene.size, scene.viscosity, tuple(sol["grid"]), truncation=sol["truncation"],
                               adaptive_truncation=sol["adaptive_truncation"],
                               adaptive_precision=sol["adaptive_precision"])
    from mpi4py import MPI

    from .fem import FEMBackend

    linear, reason = choose_linear(scene)
    extra = bounded_arguments(scene, MPI.COMM_WORLD) if scene.vessel is not None else {"mesh": sol.get("mesh")}
    backend = FEMBackend(
        kind=scene.domain_kind,
        size=scene.size,
        viscosity=scene.viscosity,
        cells=tuple(sol["cells"]),
        degree=sol["degree"],
        linear=linear,
        rtol=sol["rtol"],
        petsc_options=sol.get("petsc_options"),
        truncation=sol["truncation"],
        **extra,
    )
    backend.linear_selection = reason
    return backend


BACKGROUNDS = {"periodic": "lees-edwards shear", "couette": "couette walls", "pipe": "poiseuille (imposed flux)",
               "annulus": "taylor-couette cylinders", "mesh": "moving walls"}


def model_description(scene: Scene) -> dict:
    """The ``model`` entry of results.json: what was active."""
    mod = scene.model
    if mod["kind"] == "dps":
        return {"kind": "dps", "restitution": mod["restitution"], "stokes_number": mod.get("stokes_number"),
                "relaxation_time": mod.get("relaxation_time")}
    return {
        "kind": "fcm",
        "monopole": True,
        "dipole": mod["dipole"],
        "repulsion": mod.get("repulsion") is not None,
        "lubrication": mod.get("lubrication") is not None,
        "background": BACKGROUNDS[scene.domain_kind],
        "shear_rate": scene.shear_rate,
    }
