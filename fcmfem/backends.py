"""From a scene to its Stokes backend and to the ``model`` entry of results.json.

The one place where scene settings (``solver.*``) become backend arguments, so that the CLI,
the Python API (``run.run_table``) and the pictures build the same solver for a scene.  The FE
backend is imported only when a scene asks for it: the spectral path never loads DOLFINx.
"""

from __future__ import annotations

from .scene import Scene


def make_backend(scene: Scene):
    """The Stokes backend of a FCM scene: ``fem.FEMBackend`` or ``spectral.SpectralBackend``."""
    sol = scene.solver
    if sol["backend"] == "spectral":
        from .spectral import SpectralBackend

        return SpectralBackend(scene.size, scene.viscosity, tuple(sol["grid"]), truncation=sol["truncation"])
    from .fem import FEMBackend

    return FEMBackend(
        kind=scene.domain_kind,
        size=scene.size,
        viscosity=scene.viscosity,
        cells=tuple(sol["cells"]),
        mesh=sol.get("mesh"),
        degree=sol["degree"],
        linear=sol["linear"],
        rtol=sol["rtol"],
        petsc_options=sol.get("petsc_options"),
        truncation=sol["truncation"],
    )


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
        "background": "lees-edwards shear" if scene.domain_kind == "periodic" else "couette walls",
        "shear_rate": scene.shear_rate,
    }
