"""Scene files: the TOML schema of the user contract (docs/contract.md), defaults, validation and ``--set`` overrides.

A scene is read in three steps, each of which may only fail with a :class:`SceneError`
listing every problem found (one line each, naming the key and the fix):

1. ``load_table`` parses TOML and applies dotted ``--set KEY=VALUE`` overrides;
2. ``parse_scene`` checks keys, types, shapes and ranges against :data:`SCHEMA` and builds
   the typed :class:`Scene`;
3. ``Scene.particle_state`` (called by ``check`` and ``run`` before any work) places random
   particles and checks overlaps and walls.

Units are the user's own: nothing here assumes a = 1 or mu = 1.
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import defaults
from .placement import PHI_MAX_RANDOM
from .dps_species import check_species_relaxation
from .restitution import restitution_problems
from .scene_checks import (MAX_SCENE_BYTES, MAX_TEMPERATURE, VISCOSITY_RANGE, SceneError, check_auto, check_box_mesh, check_name,
                           check_petsc_values, check_resolution, memory_problems, named_radii, particle_memory_problems,
                           random_count)
from .scene_domains import check_bounded, check_domain, estimated_dofs, make_vessel


# --------------------------------------------------------------------------------------
# Schema: section -> key -> (kind, default).  Kinds: "float+", "float0+" (>= 0), "float",
# "int+", "int0+", "str:<a|b>", "bool", "vec3+", "ivec3+", "table", "any".
REQUIRED = object()

SCHEMA: dict[str, dict[str, tuple[str, Any]]] = {
    "": {"name": ("str", "scene")},
    "fluid": {"viscosity": ("float+", 1.0)},
    "domain": {
        "kind": ("str:periodic|couette|pipe|annulus|mesh", "periodic"),
        "size": ("vec3+", None),
        "shear_rate": ("float", 0.0),
        # pipe
        "radius": ("float+", None),
        "length": ("float+", None),
        "flow": ("table", None),
        # annulus
        "inner_radius": ("float+", None),
        "outer_radius": ("float+", None),
        "height": ("float+", None),
        "inner_angular_velocity": ("float", 0.0),
        "outer_angular_velocity": ("float", 0.0),
        # mesh
        "mesh": ("str", None),
        "walls": ("table", None),
    },
    "particles": {
        "radius": ("radius", None),
        "positions": ("any", None),
        "force": ("any", None),
        "torque": ("any", None),
        "velocity": ("any", None),
        "random": ("table", None),
    },
    "particles.random": {
        "count": ("int+", None),
        "volume_fraction": ("float+", None),
        "seed": ("int0+", 0),
        "species": ("any", None),
        "initial_temperature": ("float0+", 0.0),
        "min_gap": ("float0+", 0.0),
    },
    "model": {
        "kind": ("str:fcm|dps", "fcm"),
        "dipole": ("str:none|torque|stresslet", "stresslet"),
        "repulsion": ("table", None),
        "lubrication": ("table", None),
        "stokes_number": ("float+", None),
        "relaxation_time": ("float+", None),
        "restitution": ("any", 1.0),  # dps: e, or a law table (fcmfem.restitution.restitution_problems)
        "auto": ("bool", False),  # fcm: the cheapest model and resolution within model.accuracy (fcmfem.auto)
        "accuracy": ("float+", 1e-2),  # relative error of the particle velocities auto may accept
    },
    # force None: the thesis's barrier (table 2-6) in the scene's units, see _default_repulsion
    "model.repulsion": {"force": ("float+", None), "range": ("float+", 2.2)},
    "model.lubrication": {"range": ("float+", 2.2)},
    "solver": {
        "backend": ("str:fem|spectral", "fem"),
        "cells": ("ivec3+", list(defaults.FEM_CELLS)),
        "mesh": ("str", None),
        "mesh_size": ("float+", None),
        "wall_mesh_size": ("float+", None),
        "degree": ("int+", defaults.FEM_DEGREE),
        "linear": ("str:fieldsplit|lu|auto", defaults.FEM_LINEAR),
        "rtol": ("float+", defaults.FEM_RTOL),
        "grid": ("ivec3+", list(defaults.SPECTRAL_GRID)),
        "truncation": ("float+", defaults.TRUNCATION),
        # spectral: inexact rigidity products cut their envelopes, and transform in single
        # precision, as far as the accuracy they are asked for allows (spectral.SpectralBackend)
        "adaptive_truncation": ("bool", True),
        "adaptive_precision": ("bool", True),
        "petsc_options": ("table", None),
        "rigidity_rtol": ("float+", defaults.RIGIDITY_RTOL),
        "rigidity_maxiter": ("int+", defaults.RIGIDITY_MAXITER),
        "rigidity_scheme": ("str:nested|coupled", defaults.RIGIDITY_SCHEME),
        "rigidity_preconditioner": ("str:none|pairs", defaults.RIGIDITY_PRECONDITIONER),
    },
    "time": {
        "steps": ("int0+", 0),
        "dt": ("float+", None),  # None: defaults.FCM_DT for fcm; dps picks its own
        "scheme": ("str:ab4|ab2|euler", "ab4"),
        "mode": ("str:dynamic|static", "dynamic"),
        "samples": ("int+", 1),
        "warmup": ("float0+", 0.0),  # dps: time before the statistics start accumulating
    },
    "output": {
        "every": ("int+", 10),
        "fields": ("bool", False),
        "trajectory": ("bool", True),
        "max_lag": ("int+", 256),
        "msd_stride": ("int+", 1),
    },
}
FREE_TABLES = {"solver.petsc_options", "domain.flow", "domain.walls"}




# --------------------------------------------------------------------------------------
@dataclass
class Scene:
    """A validated scene.  Arrays are resolved; random placement happens in ``particle_state``."""

    name: str
    viscosity: float
    domain_kind: str
    size: np.ndarray  # (3,)
    shear_rate: float
    radius: np.ndarray | None  # (N,) for explicit positions, or the radius for random ones
    positions: np.ndarray | None  # (N,3) or None for random placement
    force: np.ndarray | None  # (N,3)
    torque: np.ndarray | None  # (N,3)
    velocity: np.ndarray | None  # (N,3) initial velocities (dps)
    random: dict | None
    model: dict
    solver: dict
    time: dict
    output: dict
    table: dict = field(repr=False, default_factory=dict)
    source: Path | None = None
    vessel: dict | None = None  # the parameters of a bounded domain (pipe, annulus, mesh)

    # -- derived -----------------------------------------------------------------------
    def domain(self):
        """The domain of this scene, a new one per call: ``domains.PeriodicBox`` or
        ``domains.CouetteSlab``, or a ``vessels`` shape (``Pipe``, ``Annulus``, ``MeshDomain``)."""
        from .domains import make_domain

        if self.vessel is not None:
            return make_vessel(self.domain_kind, self.vessel)
        return make_domain(self.domain_kind, self.size.copy(), self.shear_rate)

    @property
    def volume(self) -> float:
        """The fluid volume of the domain."""
        return float(np.prod(self.size)) if self.vessel is None else self.domain().volume()

    @property
    def has_background(self) -> bool:
        """Whether the fluid moves without particles (shear, moving walls, an imposed flow)."""
        if self.vessel is None:
            return self.shear_rate != 0.0
        dom = self.domain()
        return bool(dom.flux != 0.0 or any(m.moves() for m in dom.wall_motions.values()))

    @property
    def dt(self) -> float:
        """The FCM time step: ``time.dt``, or ``defaults.FCM_DT`` when the scene gives none."""
        return self.time["dt"] if self.time.get("dt") is not None else defaults.FCM_DT

    def particle_state(self):
        """Place the particles (random placement if asked) and check overlaps and walls.

        Returns a ``particles.Particles``; raises SceneError naming overlapping pairs, particles
        outside the box and placements that cannot be made.
        """
        from . import placement
        from .particles import Particles

        domain = self.domain()
        problems: list[str] = []
        if self.positions is not None:
            radii = self.radius
            pos = self.positions
            species = np.unique(radii, return_inverse=True)[1].astype(int)
        else:
            radii, species = placement.species_radii(domain, _species_table(self))
            try:
                pos = placement.random_positions(
                    domain, radii, seed=int(self.random["seed"]), min_gap=float(self.random["min_gap"])
                )
            except placement.PlacementError as exc:
                raise SceneError([f"particles.random: {exc}"]) from None
        problems += _geometry_problems(domain, pos, radii)
        if problems:
            raise SceneError(problems)
        state = Particles(positions=pos, radii=radii, species=species)
        if self.velocity is not None:
            state.velocities = self.velocity.copy()
        return state

    @property
    def kind(self) -> str:
        return self.model["kind"]

    def particle_forces(self, state, key: str = "force") -> np.ndarray | None:
        """External forces (``key="force"``) or torques (N,3) of the placed particles ``state``.

        One row of ``particles.force`` applies to every particle; random species may carry
        their own (``particles.random.species[k].force``), which win over it.  None when no
        particle has any.
        """
        given = self.force if key == "force" else self.torque
        n = state.n
        out = np.zeros((n, 3))
        if given is not None:
            out[:] = given if given.shape[0] == n else given[0]
        species = (self.random or {}).get("species") or []
        for k, spec in enumerate(species):
            if key in spec:
                out[state.species == k] = np.asarray(spec[key], dtype=float)
        if given is None and not any(key in spec for spec in species):
            return None
        return out


def _species_table(scene: Scene) -> list[dict]:
    """``placement.species_radii``'s species list for a [particles.random] table."""
    rnd = scene.random
    if rnd.get("species"):
        return rnd["species"]
    key = "count" if rnd.get("count") is not None else "volume_fraction"
    return [{"radius": float(scene.radius[0]), key: rnd[key]}]


def _geometry_problems(domain, pos: np.ndarray, radii: np.ndarray) -> list[str]:
    """Overlapping pairs, particles outside the box and particles crossing a wall."""
    from .particles import overlaps, wall_violations

    problems: list[str] = []
    if getattr(domain, "box", True):
        size = domain.size
        for i in np.nonzero(np.any((pos < 0.0) | (pos > size), axis=1))[0][:10]:
            problems.append(
                f"particles.positions[{i}] = {pos[i].tolist()} lies outside the box [0, {size.tolist()}]: move it inside"
            )
        y = pos[:, 1]
        for i, _ in wall_violations(domain, pos, radii)[:10]:
            problems.append(
                f"particles.positions[{i}]: sphere of radius {radii[i]:g} at y = {y[i]:g} crosses a wall "
                f"(needs {radii[i]:g} <= y <= {size[1] - radii[i]:g})"
            )
    else:
        gap, _ = domain.wall_distance(pos) if pos.shape[0] else (np.zeros(0), None)
        inside = domain.contains(pos) if pos.shape[0] else np.zeros(0, dtype=bool)
        for i, _ in wall_violations(domain, pos, radii)[:10]:
            where = (f"its centre is {gap[i]:.4g} from the wall, less than its radius {radii[i]:g}" if inside[i]
                     else f"its centre lies outside the fluid, {abs(gap[i]):.4g} beyond the wall")
            problems.append(f"particles.positions[{i}] = {pos[i].tolist()}: the sphere crosses a wall ({where}): "
                            "move it inside")
    if pos.shape[0] > 1:
        found = overlaps(domain, pos, radii)
        for i, j, gap in found[:10]:
            problems.append(
                f"particles {i} and {j} overlap (gap {gap:.4g}, i.e. centres {radii[i] + radii[j] + gap:.4g} apart "
                f"for contact at {radii[i] + radii[j]:.4g}): move them apart"
            )
        if len(found) > 10:
            problems.append(f"... and {len(found) - 10} more overlapping pairs")
    return problems


# --------------------------------------------------------------------------------------


def load_table(path: str | os.PathLike, overrides: list[str] | None = None) -> dict:
    """Parse a TOML scene file and apply ``--set KEY=VALUE`` overrides (dotted keys)."""
    path = Path(path)
    problems: list[str] = []
    if not path.exists():
        raise SceneError([f"scene file {str(path)!r} does not exist"])
    if not path.is_file():
        raise SceneError([f"scene file {str(path)!r} is not a regular file"])
    try:
        if path.stat().st_size > MAX_SCENE_BYTES:
            raise SceneError([f"scene file {str(path)!r} is {path.stat().st_size / 1e6:.0f} MB; a scene is a few kB "
                              "(give particle positions of large scenes as particles.random)"])
        text = path.read_text()
    except OSError as exc:
        raise SceneError([f"scene file {str(path)!r} cannot be read: {exc.strerror}"]) from None
    try:
        table = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SceneError([f"{path}: not valid TOML: {exc}"]) from None
    except RecursionError:
        raise SceneError([f"{path}: arrays or tables nested too deeply to be a scene"]) from None
    for item in overrides or []:
        try:
            apply_override(table, item)
        except SceneError as exc:
            problems += exc.problems
    if problems:
        raise SceneError(problems)
    return table


def apply_override(table: dict, item: str) -> None:
    """Set ``a.b.c=VALUE`` in a nested table; VALUE is TOML, or a bare string."""
    if "=" not in item:
        raise SceneError([f"--set {item!r}: expected KEY=VALUE, e.g. --set time.steps=10"])
    key, raw = item.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    parts = key.split(".")
    node = table
    for p in parts[:-1]:
        if not isinstance(node.setdefault(p, {}), dict):
            raise SceneError([f"--set {key}: {p!r} is not a table"])
        node = node[p]
    node[parts[-1]] = value


def parse_scene(table: dict, source: Path | None = None) -> Scene:
    """Validate a raw table against SCHEMA and build a :class:`Scene` (SceneError on problems)."""
    problems: list[str] = []
    values = {sec: _section(table, sec, problems) for sec in SCHEMA}

    top = values[""]
    for sub in ("model.repulsion", "model.lubrication"):
        parent, key = sub.split(".")
        raw = values[parent].get(key)
        values[parent][key] = values[sub] if isinstance(raw, dict) else None
    dom, par, rnd_in, mod, sol, tim, out = (
        values["domain"], values["particles"], values["particles.random"], values["model"],
        values["solver"], values["time"], values["output"],
    )
    check_name(top.get("name"), problems)
    size, vessel = check_domain(dom, table.get("domain", {}) if isinstance(table.get("domain"), dict) else {},
                                 problems)

    radius, positions, force, torque, velocity, random = None, None, None, None, None, None
    has_random = isinstance(par.get("random"), dict)
    if par.get("positions") is not None and has_random:
        problems.append("particles: give either positions or a [particles.random] table, not both")
    if par.get("positions") is not None:
        positions = _array(par["positions"], (-1, 3), "particles.positions", problems)
        n = 0 if positions is None else positions.shape[0]
        if par.get("radius") is None:
            if "radius" not in table.get("particles", {}):
                problems.append("particles.radius is required: one value, or one per particle")
        else:
            r = np.atleast_1d(np.asarray(par["radius"], dtype=float))
            if r.size == 1:
                r = np.full(n, float(r[0]))
            if r.size != n:
                problems.append(f"particles.radius has {r.size} values for {n} particles: give one or {n}")
            radius = r
        for key in ("force", "torque", "velocity"):
            if par.get(key) is not None:
                arr = _array(par[key], (-1, 3), f"particles.{key}", problems)
                if arr is not None and arr.shape[0] != n and not (arr.shape[0] == 1 and key != "velocity"):
                    problems.append(f"particles.{key} has {arr.shape[0]} rows for {n} particles: "
                                    f"give one row (for every particle) or {n}")
                    arr = None
                if key == "force":
                    force = arr
                elif key == "torque":
                    torque = arr
                else:
                    velocity = arr
    elif has_random:
        random = rnd_in
        _check_random(random, par, table.get("particles", {}), problems)
        if par.get("radius") is not None:
            radius = np.atleast_1d(np.asarray(par["radius"], dtype=float))
        if par.get("velocity") is not None:
            problems.append("particles.velocity needs explicit positions; random particles start with "
                            "particles.random.initial_temperature")
        for key in ("force", "torque"):
            if par.get(key) is not None:
                arr = _array(par[key], (-1, 3), f"particles.{key}", problems)
                if arr is not None and arr.shape[0] != 1:
                    problems.append(f"particles.{key} has {arr.shape[0]} rows: random particles take one row, "
                                    "applied to every particle (or a force per species in particles.random.species)")
                    arr = None
                if key == "force":
                    force = arr
                else:
                    torque = arr
    else:
        positions = np.zeros((0, 3))
        radius = np.zeros(0)

    _check_model(mod, dom, torque, problems)
    problems += check_species_relaxation(random, mod)
    check_auto(mod, table.get("model") if isinstance(table.get("model"), dict) else {}, problems)
    if mod.get("kind") == "dps" and (force is not None or torque is not None):
        problems.append("particles.force and particles.torque apply to model.kind = \"fcm\"; the DPS has drag "
                        "and collisions only")
    if vessel is not None:
        check_bounded(dom["kind"], mod, sol, problems)
    if isinstance(mod.get("repulsion"), dict) and mod["repulsion"].get("force") is None:
        rate = dom.get("shear_rate") if vessel is None else make_vessel(dom["kind"], vessel).rate_scale
        _default_repulsion(mod["repulsion"], values["fluid"].get("viscosity", 1.0), rate, radius, random, problems)
    _check_solver(sol, dom, problems)
    if size is not None and mod.get("kind") != "dps":
        check_resolution(sol, size if vessel is None else None, named_radii(radius, random), problems)
    if mod.get("kind") != "dps" and tim.get("warmup"):
        problems.append("time.warmup applies to model.kind = \"dps\"; FCM statistics start at the first sample "
                        "(discard a start-up with time.steps and a later run)")
    t0 = (random or {}).get("initial_temperature")
    if isinstance(t0, (int, float)) and t0 > MAX_TEMPERATURE:
        problems.append(f"particles.random.initial_temperature = {t0:g}: the statistics square velocity variances, "
                        f"which overflow beyond {MAX_TEMPERATURE:g}; give it in the scene's units (e.g. "
                        "(shear_rate * radius)^2)")
    visc = values["fluid"].get("viscosity")
    if isinstance(visc, float) and not VISCOSITY_RANGE[0] <= visc <= VISCOSITY_RANGE[1]:
        problems.append(f"fluid.viscosity = {visc:g}: velocities scale as 1/mu and their covariances as 1/mu^2, "
                        f"which overflow outside {VISCOSITY_RANGE[0]:g} .. {VISCOSITY_RANGE[1]:g}: choose units "
                        "closer to the scene's (e.g. mu = 1)")
    volume = None
    if size is not None:
        volume = float(np.prod(size)) if vessel is None else make_vessel(dom["kind"], vessel).volume()
    if size is not None and positions is None and random is not None and not problems:
        _check_fraction(random, radius, size if vessel is None else None, volume, problems)
    if not problems and size is not None:
        dofs = estimated_dofs(dom["kind"], vessel, sol, named_radii(radius, random)) if vessel is not None else None
        problems += memory_problems(mod, sol, dofs)
        count = positions.shape[0] if positions is not None else random_count(random, radius, volume)
        problems += particle_memory_problems(mod, sol, count, size, named_radii(radius, random))
    if problems:
        raise SceneError(problems)
    return Scene(
        name=str(top["name"]), viscosity=float(values["fluid"]["viscosity"]), domain_kind=dom["kind"],
        size=size, shear_rate=float(dom["shear_rate"]), radius=radius, positions=positions, force=force,
        torque=torque, velocity=velocity, random=random, model=mod, solver=sol, time=tim, output=out,
        table=table, source=source, vessel=vessel,
    )


def load_scene(path: str | os.PathLike, overrides: list[str] | None = None) -> Scene:
    """Read, override and validate a scene file (SceneError on any problem)."""
    return parse_scene(load_table(path, overrides), Path(path))


# --------------------------------------------------------------------------------------
def _section(table: dict, sec: str, problems: list[str]) -> dict:
    node: Any = table
    for part in sec.split(".") if sec else []:
        node = node.get(part, {}) if isinstance(node, dict) else {}
    if not isinstance(node, dict):
        problems.append(f"[{sec}] must be a table")
        return {k: d for k, (_, d) in SCHEMA[sec].items() if d is not REQUIRED}
    spec = SCHEMA[sec]
    # top-level keys that are sections are validated as sections of their own
    subsections = {s for s in SCHEMA if s and "." not in s} if not sec else set()
    out: dict[str, Any] = {}
    prefix = f"{sec}." if sec else ""
    for key, value in node.items():
        if key in subsections and key not in spec:
            continue
        if key not in spec:
            guess = difflib.get_close_matches(key, list(spec) + list(subsections), n=1)
            hint = f"; did you mean {prefix}{guess[0]}?" if guess else f"; valid keys: {', '.join(sorted(spec))}"
            problems.append(f"unknown key {prefix}{key}{hint}")
            continue
        kind = spec[key][0]
        if f"{prefix}{key}" in FREE_TABLES:
            if not isinstance(value, dict):
                what = "PETSc options" if key == "petsc_options" else "settings"
                problems.append(f"{prefix}{key} must be a table of {what}")
            out[key] = value
            continue
        err = _type_error(kind, value)
        if err:
            problems.append(f"{prefix}{key} = {value!r}: {err}")
            continue
        out[key] = value
    for key, (kind, default) in spec.items():
        if key not in out:
            if default is REQUIRED:
                continue
            if kind == "table" and f"{prefix}{key}" not in FREE_TABLES and isinstance(node.get(key), dict):
                out[key] = node[key]
            elif key not in node:
                out[key] = default
    return out


def _type_error(kind: str, v: Any) -> str | None:
    num = isinstance(v, (int, float)) and not isinstance(v, bool)
    if kind == "float":
        return None if num and math.isfinite(v) else "must be a number"
    if kind == "float+":
        return None if num and v > 0 and math.isfinite(v) else "must be a positive number"
    if kind == "float0+":
        return None if num and v >= 0 and math.isfinite(v) else "must be a number >= 0"
    if kind == "int+":
        return None if isinstance(v, int) and not isinstance(v, bool) and v > 0 else "must be a positive integer"
    if kind == "int0+":
        return None if isinstance(v, int) and not isinstance(v, bool) and v >= 0 else "must be an integer >= 0"
    if kind == "bool":
        return None if isinstance(v, bool) else "must be true or false"
    if kind == "str":
        return None if isinstance(v, str) else "must be a string"
    if kind.startswith("str:"):
        opts = kind[4:].split("|")
        return None if v in opts else f"must be one of {', '.join(repr(o) for o in opts)}"
    if kind in ("vec3+", "ivec3+"):
        ok_type = int if kind == "ivec3+" else (int, float)
        if (
            isinstance(v, list) and len(v) == 3
            and all(isinstance(x, ok_type) and not isinstance(x, bool) and x > 0 and math.isfinite(x) for x in v)
        ):
            return None
        return "must be a list of three positive finite " + ("integers" if kind == "ivec3+" else "numbers")
    if kind == "radius":
        vals = v if isinstance(v, list) else [v]
        if vals and all(isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 and math.isfinite(x)
                        for x in vals):
            return None
        return "must be a positive finite number or a list of them"
    if kind == "table":
        return None if isinstance(v, dict) else "must be a table"
    return None


def _array(value: Any, shape: tuple[int, int], key: str, problems: list[str]) -> np.ndarray | None:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        problems.append(f"{key} must be a list of [x, y, z] triples of numbers")
        return None
    if arr.ndim != 2 or arr.shape[1] != shape[1]:
        problems.append(f"{key} must be a list of [x, y, z] triples (got shape {list(arr.shape)})")
        return None
    if not np.all(np.isfinite(arr)):
        problems.append(f"{key} contains non-finite numbers")
        return None
    return arr


def _check_random(rnd: dict, par: dict, table_particles: dict, problems: list[str]) -> None:
    raw = table_particles.get("random", {}) if isinstance(table_particles.get("random"), dict) else {}
    # keys given with a bad value were reported already; they still count as given
    given = [k for k in ("count", "volume_fraction", "species") if rnd.get(k) is not None or k in raw]
    if len(given) != 1:
        problems.append("particles.random: give exactly one of count, volume_fraction or species")
        return
    if rnd.get(given[0]) is None:
        return
    if rnd.get("species") is not None:
        sp = rnd["species"]
        if not isinstance(sp, list) or not sp or not all(isinstance(s, dict) for s in sp):
            problems.append("particles.random.species must be a list of {radius = ..., volume_fraction = ...} tables")
            return
        for k, s in enumerate(sp):
            extra = set(s) - {"radius", "volume_fraction", "count", "force", "torque", "relaxation_time"}
            for key in ("force", "torque"):
                if key in s and _array([s[key]], (-1, 3), f"particles.random.species[{k}].{key}", problems) is None:
                    pass  # _array has reported it
            if extra:
                problems.append(f"particles.random.species[{k}]: unknown key(s) {sorted(extra)}")
            if _type_error("float+", s.get("radius")):
                problems.append(f"particles.random.species[{k}].radius must be a positive number")
            if ("volume_fraction" in s) == ("count" in s):
                problems.append(f"particles.random.species[{k}]: give one of volume_fraction or count")
            elif "volume_fraction" in s and _type_error("float+", s["volume_fraction"]):
                problems.append(f"particles.random.species[{k}].volume_fraction must be a positive number")
            elif "count" in s and _type_error("int+", s["count"]):
                problems.append(f"particles.random.species[{k}].count must be a positive integer")
    elif par.get("radius") is None:
        if "radius" not in table_particles:
            problems.append("particles.radius is required with particles.random.count or volume_fraction")
    elif isinstance(par["radius"], list) and len(par["radius"]) != 1:
        problems.append("particles.radius: random placement takes one radius (use particles.random.species for several)")


#: One rule for how dense a random placement may be: ``placement.PHI_MAX_RANDOM`` (0.60), on
#: the volume fraction of the spheres inflated by min_gap / 2, checked here as the placement
#: itself checks it (it was a separate nominal 0.55 before; random close packing is about 0.64).
MAX_PLACEABLE_FRACTION = PHI_MAX_RANDOM


def _check_fraction(rnd: dict, radius, size: np.ndarray | None, vol: float, problems: list[str]) -> None:
    if rnd.get("species"):
        phi = 0.0
        for s in rnd["species"]:
            if "volume_fraction" in s:
                phi += float(s.get("volume_fraction", 0))
            elif isinstance(s.get("count"), int) and isinstance(s.get("radius"), (int, float)):
                phi += s["count"] * 4.0 / 3.0 * math.pi * s["radius"] ** 3 / vol
        amax = max(float(s.get("radius", 0) or 0) for s in rnd["species"])
    elif radius is not None and radius.size:
        a = float(radius[0])
        amax = a
        phi = rnd["volume_fraction"] if rnd.get("volume_fraction") is not None else rnd["count"] * 4 / 3 * math.pi * a**3 / vol
    else:
        return
    if size is not None and 2 * amax > float(np.min(size)) / 2:
        # the root cause: no fraction of such spheres fits
        problems.append(f"particles: diameter {2 * amax:g} exceeds half the smallest box side {np.min(size):g}: "
                        "enlarge domain.size")
        return
    gap = float(rnd.get("min_gap") or 0.0)
    # the fraction the placement attempts: radii inflated by min_gap / 2
    inflated = phi * ((amax + 0.5 * gap) / amax) ** 3 if amax > 0 else phi
    if inflated > MAX_PLACEABLE_FRACTION:
        problems.append(
            f"particles.random: volume fraction {phi:.3f} ({inflated:.3f} with min_gap/2 added to the radii) cannot "
            f"be placed at random without overlaps (at most {MAX_PLACEABLE_FRACTION}); lower it or enlarge "
            "domain.size"
        )



def _check_model(mod: dict, dom: dict, torque, problems: list[str]) -> None:
    problems += restitution_problems(mod.get("restitution", 1.0))
    if mod.get("kind") == "dps":
        if mod.get("stokes_number") is None and mod.get("relaxation_time") is None:
            problems.append("model: dps needs stokes_number (with domain.shear_rate != 0) or relaxation_time")
        if mod.get("stokes_number") is not None and mod.get("relaxation_time") is not None:
            problems.append("model: give stokes_number or relaxation_time, not both")
        if mod.get("stokes_number") is not None and dom.get("shear_rate", 0.0) == 0.0:
            problems.append("model.stokes_number needs domain.shear_rate != 0 (St = shear_rate*tau_p); use relaxation_time")
    else:
        for key in ("repulsion", "lubrication"):
            rng = (mod.get(key) or {}).get("range")
            if isinstance(rng, (int, float)) and rng <= 2.0:
                problems.append(f"model.{key}.range = {rng}: counted in radii, it must exceed contact (2.0)")
        if torque is not None and mod.get("dipole") == "none":
            problems.append("particles.torque needs model.dipole = \"torque\" or \"stresslet\" (dipole = \"none\" drops torques)")


def _default_repulsion(rep: dict, viscosity, rate, radius, random, problems: list[str]) -> None:
    """F_ref of thesis table 2-6 converted to the scene's units (mu |gamma| a^2 / a_thesis^2);
    gamma is the shear rate, or a bounded shape's largest background shear rate."""
    from .interactions import thesis_repulsion_force

    radii = []
    if radius is not None and np.size(radius):
        radii = list(np.atleast_1d(radius))
    elif random and random.get("species"):
        radii = [float(s["radius"]) for s in random["species"] if isinstance(s.get("radius"), (int, float))]
    if not rate or not radii:
        problems.append("model.repulsion.force is required here: the default (thesis table 2-6 in the scene's "
                        "units) scales with a nonzero shear rate (domain.shear_rate, or moving walls) and the "
                        "particle radius")
        return
    a_small, a_large = min(radii), max(radii)
    ratio = min(max(a_large / a_small, 1.0), 2.5)
    rep["force"] = thesis_repulsion_force(ratio, float(viscosity), float(rate), a_small)


def _check_solver(sol: dict, dom: dict, problems: list[str]) -> None:
    if sol.get("backend") == "spectral" and dom.get("kind") == "couette":
        problems.append('solver.backend = "spectral" solves periodic boxes only; use backend = "fem" for couette walls')
    if sol.get("degree", 2) not in (2, 3):
        problems.append(f"solver.degree = {sol.get('degree')}: use 2 (Taylor-Hood P2-P1) or 3 (P3-P2)")
    popts = sol.get("petsc_options") or {}
    if str(popts.get("fieldsplit_u_pc_type", "mg")) == "mg" and str(popts.get("fieldsplit_u_pc_mg_levels", 2)) != "2":
        problems.append(f"solver.petsc_options.fieldsplit_u_pc_mg_levels = {popts['fieldsplit_u_pc_mg_levels']!r}: "
                        "the velocity multigrid is two-level (P2 -> P1); leave it at 2 or choose another "
                        "fieldsplit_u_pc_type")
    mesh = sol.get("mesh")
    if mesh is not None and not Path(mesh).is_file():
        problems.append(f"solver.mesh = {mesh!r}: file not found")
    elif mesh is not None and dom.get("kind") in ("periodic", "couette") and dom.get("size") is not None:
        check_box_mesh(mesh, np.asarray(dom["size"], dtype=float), problems)
    check_petsc_values(popts, problems)


