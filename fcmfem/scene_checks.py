"""Checks of a scene beyond its schema: resolution, names, memory, PETSc values, resumable checkpoints.

``scene.parse_scene`` runs them (each problem one line, ``SceneError``); the CLI uses the
checkpoint fingerprint (``check_resume``) before a ``--resume``.  Each refusal says what the
program's own error estimate or resource estimate is, and what to change.
"""

from __future__ import annotations

import difflib
import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from . import defaults
from .forcing import dipole_sigma, monopole_sigma

log = logging.getLogger(__name__)


#: Scene files beyond this size are refused before they are parsed.
MAX_SCENE_BYTES = 16_000_000


class SceneError(ValueError):
    """Invalid scene; ``problems`` holds one human-readable line per problem."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))



#: Viscosities outside this range make velocities (1/mu) or their covariances (1/mu^2) overflow.
VISCOSITY_RANGE = (1e-100, 1e100)
#: Initial temperatures (velocity variances) beyond this overflow the statistics' squares.
MAX_TEMPERATURE = 1e100
#: Below this sigma'/dx a spectral grid's relative error exp(-pi^2 (sigma'/dx)^2) exceeds 8%:
#: refused (between it and ``spectral.MIN_POINTS_PER_SIGMA`` the run warns).
SPECTRAL_REFUSE_POINTS = 0.5
#: Above this h / sigma' (h the longest edge of a box mesh's tetrahedra, the cube diagonal) the
#: FE envelope falls between the quadrature points of a cell: refused.  The measured errors at
#: h / sigma' = 4 are 1.2% in V and 9.6% in Omega (fem.RESOLUTION_LIMIT's comment).
FEM_REFUSE_H_SIGMA = 8.0


#: ``name`` becomes the default output folder out/<name>: a plain name of at most this length.
MAX_NAME_LENGTH = 100


#: The loosest accuracy ``model.auto`` accepts: beyond it the velocities are not an FCM result.
MAX_AUTO_ACCURACY = 0.5


def check_auto(mod: dict, given: dict, problems: list[str]) -> None:
    """model.auto and model.accuracy: FCM only, accuracy in (0, 0.5], accuracy only with auto."""
    if mod.get("auto") and mod.get("kind") == "dps":
        problems.append("model.auto chooses among FCM models and resolutions; the DPS has none to choose: remove it")
    if "accuracy" in given and not mod.get("auto"):
        problems.append("model.accuracy is the target of model.auto = true; set model.auto = true or remove it")
    acc = mod.get("accuracy")
    if isinstance(acc, (int, float)) and not 0.0 < acc <= MAX_AUTO_ACCURACY:
        problems.append(f"model.accuracy = {acc}: a relative velocity error in (0, {MAX_AUTO_ACCURACY}]")


def check_name(name, problems: list[str]) -> None:
    if not isinstance(name, str):
        return  # its type error is reported already
    bad = [c for c in ("/", "\\", "\0") if c in name]
    if not name.strip() or name in (".", "..") or bad or name.startswith("-") or len(name) > MAX_NAME_LENGTH:
        problems.append(f"name = {name[:60]!r}{'...' if len(name) > 60 else ''}: the default output folder is "
                        f"out/<name>, so give a plain name of 1 to {MAX_NAME_LENGTH} characters without '/' "
                        "(or choose the folder with --out)")


def fingerprint(scene: Any) -> dict:
    """What a checkpoint must share with the scene that resumes it: the whole scene table except
    ``time.steps`` (a resume may extend the run), the output settings and the name."""
    table = {k: v for k, v in scene.table.items() if k not in ("output", "name")}
    if isinstance(table.get("time"), dict):
        table["time"] = {k: v for k, v in table["time"].items() if k != "steps"}
    return json.loads(json.dumps(table, sort_keys=True, default=str))


def fingerprint_differences(old: dict, new: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two fingerprints (``fingerprint``)."""
    out = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        name = f"{prefix}{key}"
        if isinstance(a, dict) and isinstance(b, dict):
            out += fingerprint_differences(a, b, name + ".")
        elif a != b:
            out.append(f"{name} ({_short(a)} in the checkpoint, {_short(b)} now)")
    return out


def checkpoint_identity(scene: Any, step: int) -> dict[str, np.ndarray]:
    """Arrays every checkpoint carries so that ``check_resume`` can refuse another scene's."""
    return {"scene_fingerprint": np.array(json.dumps(fingerprint(scene), sort_keys=True)),
            "scene_step": np.array(int(step))}


def check_resume(scene: Any, checkpoint: Path) -> int:
    """The step a checkpoint holds, after checking that it belongs to this scene (SceneError if not)."""
    try:
        with np.load(checkpoint, allow_pickle=False) as data:
            stored = json.loads(str(data["scene_fingerprint"])) if "scene_fingerprint" in data.files else None
            step = int(data["scene_step"]) if "scene_step" in data.files else None
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise SceneError([f"--resume: {checkpoint} is not a readable checkpoint (empty or corrupt: "
                          f"{type(exc).__name__}); start again with --overwrite"]) from None
    if stored is None:
        raise SceneError([f"--resume: {checkpoint} carries no scene fingerprint (written by an older fcmfem), "
                          "so it cannot be matched to this scene; start again with --overwrite"])
    diff = fingerprint_differences(stored, fingerprint(scene))
    if diff:
        raise SceneError([f"--resume: {checkpoint} belongs to another scene: " + "; ".join(diff[:6])
                          + (f"; and {len(diff) - 6} more" if len(diff) > 6 else "")])
    if step is not None and step > scene.time["steps"]:
        raise SceneError([f"--resume: the checkpoint is at step {step}, beyond time.steps = {scene.time['steps']}: "
                          f"give time.steps >= {step}"])
    return int(step or 0)


def _short(v) -> str:
    text = "unset" if v is None else json.dumps(v)
    return text if len(text) <= 40 else text[:37] + "..."


def named_radii(radius, random) -> np.ndarray:
    """The radii a scene names before placement (explicit, the random radius, or per species)."""
    if random and random.get("species"):
        return np.array([float(sp["radius"]) for sp in random["species"]
                         if isinstance(sp, dict) and isinstance(sp.get("radius"), (int, float))])
    return np.atleast_1d(np.asarray(radius if radius is not None else [], dtype=float))


def check_resolution(sol: dict, size: np.ndarray | None, radii: np.ndarray, problems: list[str]) -> None:
    """Refuse grids and box meshes on which the smallest sphere's envelope is meaningless."""
    if radii.size == 0 or not np.all(np.isfinite(radii)):
        return
    sigma_d = float(dipole_sigma(radii.min()))
    if sol.get("backend") == "spectral" and size is not None:
        grid = np.asarray(sol.get("grid", defaults.SPECTRAL_GRID), dtype=float)
        if np.any(grid < 4):
            problems.append(f"solver.grid = {sol.get('grid')}: the FFT solver needs at least 4 points per axis")
            return
        dx = float(np.max(size / grid))
        ratio = sigma_d / dx
        if ratio < SPECTRAL_REFUSE_POINTS:
            need = np.ceil(size * 1.5 / float(monopole_sigma(radii.min()))).astype(int)
            problems.append(f"solver.grid = {sol.get('grid')} cannot resolve spheres of radius {radii.min():g}: "
                            f"sigma'/dx = {ratio:.3g}, relative errors ~ exp(-pi^2 (sigma'/dx)^2) = "
                            f"{math.exp(-(math.pi * ratio) ** 2):.2g}; use grid >= {need.tolist()} "
                            "(sigma = 1.5 dx, as in the thesis)")
    elif sol.get("backend", "fem") == "fem" and size is not None and sol.get("mesh") is None:
        cells = np.asarray(sol.get("cells", defaults.FEM_CELLS), dtype=float)
        h = float(np.max(size / cells)) * math.sqrt(3.0)
        if h / sigma_d > FEM_REFUSE_H_SIGMA:
            need = np.ceil(size * math.sqrt(3.0) / (2.5 * sigma_d)).astype(int)
            problems.append(f"solver.cells = {sol.get('cells')} cannot resolve spheres of radius {radii.min():g}: "
                            f"cell edge h = {h:.3g} is {h / sigma_d:.3g} sigma' (at most {FEM_REFUSE_H_SIGMA:g}; "
                            f"errors reach 10% at 4); use cells >= {need.tolist()} for 2.5 sigma'")


def check_box_mesh(mesh: str, size: np.ndarray, problems: list[str]) -> None:
    """A box scene's mesh file must be a gmsh mesh spanning [0, size]."""
    from .vessels import mesh_bounds

    try:
        lo, hi = mesh_bounds(mesh)
    except ValueError as exc:
        problems.append(f"solver.mesh: {exc}")
        return
    tol = 1e-6 * float(np.max(size))
    if np.any(np.abs(lo) > tol) or np.any(np.abs(hi - size) > tol):
        problems.append(f"solver.mesh = {mesh!r} spans {np.round(lo, 6).tolist()} .. {np.round(hi, 6).tolist()}, "
                        f"not the box [0, {size.tolist()}] of domain.size")


#: PETSc option suffixes whose values name a PETSc type, and the petsc4py class listing them.
PETSC_TYPE_OPTIONS = {"ksp_type": "KSP", "pc_type": "PC", "mat_solver_type": "Mat.SolverType"}


def check_petsc_values(popts: dict, problems: list[str]) -> None:
    """Refuse PETSc option values PETSc would reject only in the middle of the set-up."""
    typed = {k: v for k, v in popts.items() if any(k.endswith(s) for s in PETSC_TYPE_OPTIONS)}
    for key, value in popts.items():
        if not isinstance(value, (str, int, float, bool)):
            problems.append(f"solver.petsc_options.{key} = {value!r}: give a string, number or boolean")
    if not typed:
        return
    from petsc4py import PETSc

    for key, value in typed.items():
        suffix = next(s for s in PETSC_TYPE_OPTIONS if key.endswith(s))
        holder = PETSc
        for part in PETSC_TYPE_OPTIONS[suffix].split("."):
            holder = getattr(holder, part)
        holder = getattr(holder, "Type", holder)
        known = sorted({v for k, v in vars(holder).items() if not k.startswith("_") and isinstance(v, str)})
        if str(value) not in known:
            guess = difflib.get_close_matches(str(value), known, n=1)
            hint = f"; did you mean {guess[0]!r}?" if guess else f"; PETSc knows {', '.join(known[:12])}, ..."
            problems.append(f"solver.petsc_options.{key} = {value!r} is not a PETSc {suffix.replace('_', ' ')}{hint}")


def available_memory() -> float:
    """Bytes of memory available now (MemAvailable), or 8 GB where /proc/meminfo is unreadable."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    return 8e9


def estimate_memory(mod: dict, sol: dict, dofs: float | None = None) -> float:
    """Rough peak memory (bytes) of the Stokes solver a scene asks for.

    FE: about 25 n^3 dofs for P2-P1 on n^3 cubes of six tetrahedra (or ``dofs``, a bounded
    shape's estimate, ``scene_domains.estimated_dofs``); fieldsplit/AMG needs about
    8 kB per dof (matrix, hierarchy, nest blocks), MUMPS LU about 60 kB per dof at 50k dofs
    and growing like dofs^(1/3) (3-D fill-in).  Spectral: about 30 real arrays of the grid.
    """
    if mod.get("kind") == "dps":
        return 0.0
    if sol.get("backend") == "spectral":
        return 30 * 8.0 * float(np.prod(sol.get("grid", defaults.SPECTRAL_GRID)))
    if sol.get("mesh") is not None and dofs is None:
        return 0.0
    k = sol.get("degree", defaults.FEM_DEGREE)
    if dofs is None:
        cells = np.asarray(sol.get("cells", defaults.FEM_CELLS), dtype=float)
        dofs = 3 * np.prod(k * cells + 1) + np.prod((k - 1) * cells + 1)
    elif k == 3:
        dofs *= 3.2  # P3-P2 has about 3.2 times the P2-P1 dofs of the same tetrahedra
    if sol.get("linear") == "lu":
        return 60e3 * dofs * (dofs / 5e4) ** (1.0 / 3.0)
    return 8e3 * dofs


#: Bytes per particle beyond the solver: state, neighbour lists, statistics buffers and, for the
#: FCM, its envelope stencils (per grid point or quadrature point an envelope touches, below).
BYTES_PER_PARTICLE = {"dps": 600.0, "fcm": 4000.0}
BYTES_PER_STENCIL_POINT = 40.0
#: Random placement runs at about this many spheres per second here (2 cores), so a long one
#: is announced.
PLACEMENT_RATE = 5e4


def random_count(random: dict | None, radius, volume: float) -> int:
    """How many spheres a [particles.random] table asks for (before placement)."""
    if not random:
        return 0
    specs = random.get("species") or [{"radius": float(np.atleast_1d(radius)[0]) if radius is not None else 1.0,
                                      **{k: random[k] for k in ("count", "volume_fraction") if random.get(k)}}]
    total = 0
    for sp in specs:
        if "count" in sp:
            total += int(sp["count"])
        elif "volume_fraction" in sp:
            total += int(round(float(sp["volume_fraction"]) * volume / (4.0 / 3.0 * math.pi * float(sp["radius"]) ** 3)))
    return total


def particle_memory_problems(mod: dict, sol: dict, count: int, size: np.ndarray, radii: np.ndarray) -> list[str]:
    """Refuse particle counts whose state and stencils cannot fit the memory; announce long placements."""
    kind = mod.get("kind", "fcm")
    per = BYTES_PER_PARTICLE.get(kind, 4000.0)
    if kind == "fcm" and radii.size and sol.get("backend") == "spectral":
        dx = float(np.max(size / np.asarray(sol.get("grid", defaults.SPECTRAL_GRID), dtype=float)))
        reach = 2.0 * float(sol.get("truncation", defaults.TRUNCATION)) * float(monopole_sigma(radii.max()))
        per += BYTES_PER_STENCIL_POINT * (reach / dx + 1.0) ** 3
    need, have = count * per, available_memory()
    if need > 0.9 * have:
        return [f"particles: {count:.3g} spheres need about {need / 1e9:.1f} GB for their state and stencils, more "
                f"than the {have / 1e9:.1f} GB available: use fewer, larger spheres"]
    if count / PLACEMENT_RATE > 10.0:
        log.warning("placing %d spheres at random takes about %.0f s", count,
                                            count / PLACEMENT_RATE)
    return []


def memory_problems(mod: dict, sol: dict, dofs: float | None = None) -> list[str]:
    need = estimate_memory(mod, sol, dofs)
    have = available_memory()
    if need > 0.9 * have:
        what = f"solver.grid = {sol.get('grid')}" if sol.get("backend") == "spectral" else f"solver.cells = {sol.get('cells')} ({sol.get('linear')})"
        if dofs is not None:
            what = f"the mesh of this shape (about {dofs:.2g} dofs; solver.mesh_size = {sol.get('mesh_size')})"
        return [f"{what} needs about {need / 1e9:.1f} GB, more than the {have / 1e9:.1f} GB available: use a coarser mesh/grid"]
    return []
