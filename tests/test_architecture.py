"""The package's imports run one way: every module imports only modules of lower layers.

The layers are those of docs/architecture.md.  Imports are read from the source (top-level and
deferred ones inside functions alike), so a new upward import, a circle or a private name used
across modules fails here before it reaches a reader.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "fcmfem"

#: Bottom first.  A module may import any module of a strictly lower layer.  Package
#: ``__init__`` files re-export their own children and are listed with them.
LAYERS: list[list[str]] = [
    ["defaults", "output", "theory", "trajectory", "restitution"],     # closed forms, file output
    ["particulate_viscosity"],                                         # closed forms built on theory
    ["cells", "spectral_kernels", "spectral_fft"],                     # numba kernels; the spectral transforms
    ["domains", "vessels", "dps_kernels", "dps_lists", "encounters", "dps_species"],  # boxes, shapes, DPS kernels
    ["particles"],
    ["placement"],
    ["forcing"],                                                       # Gaussian envelopes, eq 2-6, 2-9
    ["spectral_stencils"],                                             # per-configuration grid stencils
    ["spectral_native"],                                               # compiled spreading/filtering (C)
    ["fem.options", "fem.meshes", "fem.shapes", "fem.constraints", "fem.stencil_kernels", "fem.walls",
     "fem.gauge"],
    ["fem.quadrature"],
    ["fem.operator", "fem.diagnostics"],
    ["fem.backend", "spectral"],                                       # the two Stokes backends
    ["fem"],
    ["stokes"],                                                        # the FE backend's historical name
    ["preconditioner"],                                                # pair blocks of the rigidity matrix
    ["mobility"],                                                      # rigidity iteration, eq 2-11
    ["pairs"],
    ["repulsion", "lubrication"],
    ["coupled"],                                                       # rigidity + lubrication in one GMRES
    ["interactions", "stability"],                                     # pair forces; the barrier's time-step limit
    ["stats.estimators", "stats.pairs", "stats.diffusion", "stats.viscosity", "stats.sums", "stats.vessel"],
    ["stats.accumulator"],
    ["stats"],
    ["dps_diffusion"],                                                 # D11, D12 and per-species DPS statistics
    ["dps_stats"],                                                     # a DPS run's samples and statistics
    ["dynamics", "dps"],                                               # the integrators
    ["scene_domains", "scene_checks"],                                 # the [domain] table; checks
    ["scene"],
    ["backends", "results"],
    ["fcm_run", "dps_run"],                                            # the scene runners
    ["auto"],                                                          # model.auto: the pilot that picks the model
    ["run"],
    ["viz"],                                                           # pictures
    ["demos", "demos.couette", "demos.dps_shear", "demos.periodic_shear", "demos.pipe_sedimentation",
     "demos.sedimentation", "demos.sedimenting_pair", "demos.taylor_couette"],
    ["cli"],
    ["__main__"],
]
LAYER = {name: k for k, names in enumerate(LAYERS) for name in names}


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def package_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py")) if module_name(p)}


def imports_of(name: str, path: Path, known: set[str]) -> list[tuple[str, str]]:
    """(imported module, imported name) of every fcmfem import in a module's source."""
    is_package = path.name == "__init__.py"
    here = name.split(".") if is_package else name.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - (node.level - 1)] if node.level > 1 else here
                target = ".".join(base + ([node.module] if node.module else []))
            elif node.module and node.module.startswith("fcmfem"):
                target = node.module[len("fcmfem."):] if node.module != "fcmfem" else ""
            else:
                continue
            for alias in node.names:
                full = f"{target}.{alias.name}".strip(".")
                found.append((full if full in known else target, alias.name))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("fcmfem."):
                    found.append((alias.name[len("fcmfem."):], ""))
    return [(t, n) for t, n in found if t != name]


def test_every_module_has_a_layer():
    unplaced = sorted(set(package_modules()) - set(LAYER) - {""})
    assert not unplaced, f"modules missing from LAYERS (and docs/architecture.md): {unplaced}"


@pytest.mark.parametrize("name", sorted(package_modules()))
def test_imports_point_down(name):
    modules = package_modules()
    for target, imported in imports_of(name, modules[name], set(modules)):
        if target == "":
            continue  # ``from fcmfem import __version__``: the package root, which imports nothing eagerly
        own_child = target.startswith(name + ".") and modules[name].name == "__init__.py"
        assert own_child or LAYER[target] < LAYER[name], (
            f"{name} (layer {LAYER[name]}) imports {target} (layer {LAYER[target]}): imports must point down")
        assert not imported.startswith("_") or imported.startswith("__"), (
            f"{name} imports the private name {imported} from {target}")
