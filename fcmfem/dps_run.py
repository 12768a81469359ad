"""Scene glue for the DPS: a ``model.kind = "dps"`` scene run through ``dps.simulate``.

Checkpoints (``checkpoint.npz``, the full ``DPSState``), ``results.json`` and the extended-XYZ
trajectory are written at every sample (``output.every`` steps), so a killed run loses at
most one sample interval and ``--resume`` continues the same trajectory.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

import numpy as np

from . import dps, dps_species
from .restitution import parse_restitution
from .backends import model_description
from .output import progress, save_npz_atomic, write_json_atomic
from .scene_checks import checkpoint_identity
from .results import run_results, run_timing
from .trajectory import TrajectoryWriter

log = logging.getLogger(__name__)


def run_dps_scene(scene, state, out: Path, resume: bool = False) -> dict:
    """Run a DPS scene to ``time.steps`` and write results.json (docs/contract.md keys)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    domain = scene.domain()
    law = parse_restitution(scene.model["restitution"])
    cfg = dps.config_from_parameters(
        scene.shear_rate, stokes_number=scene.model.get("stokes_number"),
        relaxation_time=scene.model.get("relaxation_time"), restitution=law.e_max,
        dt=scene.time.get("dt"),
    )
    cfg.warmup = float(scene.time.get("warmup", 0.0))
    cfg.impact_beta = law.beta
    # tau_p of the model refers to species 0; each species' tau_p scales as a^2 (``dps_species``)
    a_ref = dps_species.reference_radius(state.species, state.radii)
    cfg = dataclasses.replace(
        cfg, particle_density=dps.particle_density_from_relaxation_time(cfg.relaxation_time, scene.viscosity, a_ref),
        relaxation_times=dps_species.scene_relaxation_times((scene.random or {}).get("species"), state.species,
                                                            state.radii, cfg.relaxation_time),
        viscosity=scene.viscosity,
    )
    ckpt = out / "checkpoint.npz"
    traj = TrajectoryWriter(out / "trajectory.xyz") if scene.output["trajectory"] else None
    if resume:
        with np.load(ckpt) as data:
            dstate = dps.DPSState.from_dict({k[4:]: data[k] for k in data.files if k.startswith("dps_")})
            traj_bytes = int(data["traj_bytes"])
        if dstate.positions.shape[0] != state.n:
            raise ValueError(f"checkpoint has {dstate.positions.shape[0]} particles, scene {state.n}")
        if traj is not None:
            traj.truncate(traj_bytes)
        log.info("resuming DPS at step %d of %d", dstate.step, scene.time["steps"])
    else:
        if traj is not None and traj.path.exists():
            traj.path.unlink()
        if state.velocities is None:
            temp = float((scene.random or {}).get("initial_temperature", 0.0))
            seed = int((scene.random or {}).get("seed", 0))
            state.velocities = dps.initial_velocities(domain, state.positions, temp, seed=seed + 1)
        dstate = dps.initial_state(domain, state, cfg)
    t0 = time.perf_counter()

    def snapshot(ds: dps.DPSState) -> dict:
        stats = dps.statistics(ds, domain, state.radii, cfg, state.species)
        model = {**model_description(scene), "relaxation_time": cfg.relaxation_time, "reference_radius": a_ref,
                 "particle_density": cfg.particle_density, "restitution_law": dataclasses.asdict(law)}
        timing = {**run_timing(0.0, time.perf_counter() - t0, ds.step, None), "dt": ds.dt}
        solver = {"backend": "dps", "event_driven": True, "dt": ds.dt, "collisions": ds.n_collisions,
                  "wall_collisions": ds.n_wall_collisions}
        return run_results(ds.positions, state.radii, model, stats, timing, solver, [], ds.velocities,
                           time=ds.time, lees_edwards_offset=ds.offset)

    steps = scene.time["steps"]
    bar = progress(steps, dstate.step, scene.name) if steps > dstate.step else None

    def on_sample(ds: dps.DPSState, sample: dict) -> None:
        if bar is not None:
            bar.update(ds.step - bar.n)
        if traj is not None:
            frame_domain = dataclasses.replace(domain, offset=ds.offset) if not domain.walls else domain
            traj.append(ds.time, frame_domain, state.species, ds.positions, state.radii, ds.velocities,
                        np.zeros_like(ds.velocities))
        arrays = {f"dps_{k}": v for k, v in ds.to_dict().items()}
        arrays["traj_bytes"] = np.array(traj.size() if traj is not None else 0)
        arrays.update(checkpoint_identity(scene, ds.step))
        save_npz_atomic(ckpt, arrays)
        write_json_atomic(out / "results.json", snapshot(ds))

    result = dps.simulate(domain, state, cfg, scene.time["steps"], scene.output["every"], state=dstate,
                          on_sample=on_sample)
    if bar is not None:
        bar.close()
    final = snapshot(result.state)
    final["statistics"] = result.statistics
    final["timing"].update(result.timing)
    final["warnings"] = list(result.warnings)
    return final
