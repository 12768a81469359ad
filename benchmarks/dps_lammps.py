"""The DPS against LAMMPS granular on the same sheared suspension, both run here and now.

System (bench_dps.py, thesis section 3.4): N spheres of radius a = 2 pi/48 in a periodic cube at
phi = 0.1515 (N = 4000: L = 2 pi), St = gamma tau_p = 5, e = 1, Lees-Edwards shear gamma = 1, hot
start at the ignited agitation of eq 3-35.  Both codes start from the same positions and
velocities and run ``--warm`` strain units of warm-up and ``--prod`` of production.

* DPS (fcmfem.dps): exact drag flights, event-driven hard-sphere collisions, one numba thread.
* LAMMPS (benchmarks/lammps/shear.in; Debian's ``lmp``, serial): Hookean normal contacts without
  damping and without friction, the same Stokes drag towards u = gamma (y - L/2) e_x by
  ``fix addforce``, ``fix deform ... remap v`` with the box flipped by hand.  The stiffness keeps
  the overlap at 1% of a for a head-on impact at the mean impact speed of a Maxwellian gas at
  the expected agitation, sqrt(pi T) (``lammps_parameters``); dt = t_c/50 with t_c = pi
  sqrt(m_eff/k_n).

Compared: the stepping time per strain unit after the warm-up (LAMMPS ``Loop time`` of the
production runs; the DPS's time inside ``simulate``), the whole-process wall time of each code
(a fresh process per code and N, start-up included), and the granular temperature each reaches
over the production (mean of the samples every 0.1 strain, with the standard error of its
per-strain-unit block means).

Run:  .venv/bin/python benchmarks/dps_lammps.py [--quick] [--sizes 500 1000 ...]
Writes docs/data/dps_lammps.json and docs/img/dps_lammps.png (not with --quick).  Without
``lmp`` on PATH it says so and runs the DPS alone (install: make bench-setup).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
INPUT = ROOT / "benchmarks" / "lammps" / "shear.in"
DATA = ROOT / "docs" / "data" / "dps_lammps.json"
IMG = ROOT / "docs" / "img" / "dps_lammps.png"
sys.path.insert(0, str(ROOT))

RADIUS = 2.0 * math.pi / 48.0
PHI = 4000 * 4.0 / 3.0 * math.pi / 48.0**3
STOKES = 5.0
#: LAMMPS: largest overlap allowed, as a fraction of a, at the reference impact speed
OVERLAP = 0.01
#: LAMMPS: time steps per contact time
STEPS_PER_CONTACT = 50
#: samples of the granular temperature per strain unit (both codes)
SAMPLES_PER_STRAIN = 10
LMP_MISSING = "lmp not found on PATH: LAMMPS is not installed (make bench-setup); running the DPS alone"


@dataclass
class System:
    """The sheared suspension: n spheres of radius a at volume fraction phi, St = gamma tau_p."""

    n: int
    radius: float = RADIUS
    phi: float = PHI
    stokes: float = STOKES
    shear_rate: float = 1.0
    seed: int = 1

    @property
    def side(self) -> float:
        return (self.n * 4.0 / 3.0 * math.pi * self.radius**3 / self.phi) ** (1.0 / 3.0)

    @property
    def tau(self) -> float:
        return self.stokes / self.shear_rate

    def expected_temperature(self) -> float:
        """T of the ignited state, eq 3-35, in absolute units (the hot start and the LAMMPS stiffness)."""
        from fcmfem import theory

        return theory.ignited_temperature(self.stokes, self.phi) * (self.shear_rate * self.radius) ** 2


def initial_condition(system: System):
    """(box, particles) of the DPS: random positions, the local flow plus Maxwellian agitation."""
    from fcmfem import dps
    from fcmfem.particles import Particles, PeriodicBox
    from fcmfem.placement import random_positions

    L = system.side
    box = PeriodicBox(size=[L, L, L], shear_rate=system.shear_rate)
    radii = np.full(system.n, system.radius)
    pos = random_positions(box, radii, seed=system.seed)
    vel = dps.initial_velocities(box, pos, system.expected_temperature(), seed=system.seed + 1)
    return box, Particles(pos, radii, velocities=vel)


# ----------------------------------------------------------------------------------------
# LAMMPS: data file, parameters, command line, log parser
# ----------------------------------------------------------------------------------------
def write_lammps_data(path: Path, side: float, positions: np.ndarray, velocities: np.ndarray,
                      radius: float, density: float = 1.0) -> None:
    """LAMMPS data file (atom_style sphere) of a triclinic cube of side ``side`` with tilt 0.

    positions, velocities (N,3); every sphere of diameter 2 radius and the given density.
    """
    n = positions.shape[0]
    lines = ["fcmfem DPS initial condition", "", f"{n} atoms", "1 atom types", "",
             f"0.0 {side!r} xlo xhi", f"0.0 {side!r} ylo yhi", f"0.0 {side!r} zlo zhi", "0.0 0.0 0.0 xy xz yz",
             "", "Atoms # sphere", ""]
    lines += [f"{k + 1} 1 {2.0 * radius!r} {density!r} {x!r} {y!r} {z!r}" for k, (x, y, z) in enumerate(positions)]
    lines += ["", "Velocities", ""]
    lines += [f"{k + 1} {u!r} {v!r} {w!r} 0.0 0.0 0.0" for k, (u, v, w) in enumerate(velocities)]
    path.write_text("\n".join(lines) + "\n")


def lammps_parameters(system: System, temperature: float | None = None) -> dict:
    """Stiffness, time step and steps per strain unit of the soft-sphere model.

    k_n = m_eff g^2 / (OVERLAP a)^2 puts the largest overlap of a head-on impact at speed g at
    OVERLAP a, with g = sqrt(pi T) the mean normal impact speed of a Maxwellian gas at
    temperature T (the expected one unless given) and m_eff = m/2; the contact lasts
    t_c = pi sqrt(m_eff/k_n) and dt = t_c/STEPS_PER_CONTACT, rounded down so that a strain unit
    is an even number of steps (the box flips every strain unit, the first after half of one).
    """
    T = system.expected_temperature() if temperature is None else float(temperature)
    mass = 4.0 / 3.0 * math.pi * system.radius**3
    m_eff = 0.5 * mass
    g = math.sqrt(math.pi * T)
    kn = m_eff * g**2 / (OVERLAP * system.radius) ** 2
    t_c = math.pi * math.sqrt(m_eff / kn)
    per_strain = 2 * math.ceil(1.0 / system.shear_rate / (t_c / STEPS_PER_CONTACT) / 2)
    dt = 1.0 / system.shear_rate / per_strain
    return {"kn": kn, "contact_time": t_c, "dt": dt, "steps_per_strain": per_strain, "impact_speed": g,
            "mass": mass}


def lammps_command(lmp: str, data: Path, log: Path, system: System, params: dict, warm: int, prod: int) -> list[str]:
    """The ``lmp`` command line for benchmarks/lammps/shear.in (serial, no screen output)."""
    every = max(1, params["steps_per_strain"] // SAMPLES_PER_STRAIN)
    values = {"data": str(data), "L": repr(system.side), "gamma": repr(system.shear_rate), "tau": repr(system.tau),
              "kn": repr(params["kn"]), "dt": repr(params["dt"]), "nstrain": str(params["steps_per_strain"]),
              "warm": str(warm), "prod": str(prod), "every": str(every), "skin": repr(0.5 * system.radius)}
    cmd = [lmp, "-in", str(INPUT), "-log", str(log), "-screen", "none", "-nocite"]
    for k, v in values.items():
        cmd += ["-var", k, v]
    return cmd


_LOOP = re.compile(r"^Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def parse_lammps_log(text: str) -> dict:
    """Thermo rows and loop times of a shear.in log, by phase ("warmup", "production").

    Returns {phase: {"loop_s": [...], "steps": [...], "thermo": array (K, 8) of step, time,
    Tgran, Txx, Tyy, Tzz, dmin, xy}}; the first thermo row of each run (its setup) is kept
    once, rows repeated at run boundaries are dropped.
    """
    out: dict = {}
    phase = None
    header = None
    seen: set = set()
    for line in text.splitlines():
        if line.startswith("PHASE "):
            phase = line.split()[1]
            out.setdefault(phase, {"loop_s": [], "steps": [], "thermo": []})
            header = None
            continue
        if phase is None or phase == "done":
            continue
        words = line.split()
        if words[:3] == ["Step", "Time", "v_Tgran"]:
            header = len(words)
            continue
        m = _LOOP.match(line)
        if m:
            out[phase]["loop_s"].append(float(m.group(1)))
            out[phase]["steps"].append(int(m.group(3)))
            header = None
            continue
        if header and len(words) == header:
            try:
                row = [float(w) for w in words]
            except ValueError:
                header = None
                continue
            if row[0] not in seen:
                seen.add(row[0])
                out[phase]["thermo"].append(row)
    for rec in out.values():
        rec["thermo"] = np.array(rec["thermo"]).reshape(-1, 8)
    return out


def find_lmp() -> str | None:
    """Path of the LAMMPS binary, or None (the benchmark then says so and runs the DPS alone)."""
    return shutil.which("lmp")


def lammps_version(lmp: str) -> str:
    """LAMMPS's own version line ("LAMMPS (7 Jan 2022)")."""
    try:
        text = subprocess.run([lmp, "-h"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    m = re.search(r"Large-scale Atomic/Molecular Massively Parallel Simulator - (.+)", text)
    return m.group(1).strip() if m else text.splitlines()[1].strip() if text.count("\n") > 1 else "unknown"


def run_lammps(lmp: str, system: System, warm: int, prod: int, workdir: Path) -> dict:
    """One serial LAMMPS run of the system; timings and the temperature series."""
    box, parts = initial_condition(system)
    data, log = workdir / f"data_{system.n}.lmp", workdir / f"log_{system.n}.lammps"
    write_lammps_data(data, system.side, parts.positions, parts.velocities, system.radius)
    params = lammps_parameters(system)
    cmd = lammps_command(lmp, data, log, system, params, warm, prod)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    process_s = time.perf_counter() - t0
    text = log.read_text() if log.exists() else ""
    if proc.returncode != 0:
        tail = "\n".join((text or proc.stdout + proc.stderr).splitlines()[-15:])
        raise RuntimeError(f"lmp failed (exit {proc.returncode}); the end of its log:\n{tail}")
    phases = parse_lammps_log(text)
    th = phases["production"]["thermo"]
    loop = float(np.sum(phases["production"]["loop_s"]))
    return {"code": "lammps", "n": system.n, "s_per_strain": loop / prod, "process_s": process_s,
            "strain": warm + prod + 0.5, "t": th[:, 1].tolist(), "T": (th[:, 2] / system.radius**2).tolist(),
            "max_overlap": float((2 * system.radius - np.min(th[:, 6])) / system.radius),
            "warm_loop_s": float(np.sum(phases["warmup"]["loop_s"])), "params": params,
            "command": " ".join(cmd)}


# ----------------------------------------------------------------------------------------
# DPS: one fresh process per N (``--dps-worker``), timing the production inside simulate
# ----------------------------------------------------------------------------------------
def dps_worker(n: int, warm: float, prod: float) -> dict:
    """Run the DPS on System(n): warm-up, then the timed production (in this process)."""
    from fcmfem import dps

    system = System(n)
    box, parts = initial_condition(system)
    cfg = dps.DPSConfig(relaxation_time=system.tau)
    state = dps.initial_state(box, parts, cfg)
    every = max(1, int(round(1.0 / (SAMPLES_PER_STRAIN * state.dt))))
    warm_steps = int(round(warm / state.dt))
    res = dps.simulate(box, parts, cfg, steps=warm_steps, sample_every=every, state=state)
    k0, c0 = res.state.series_t.size, res.state.n_collisions
    prod_steps = int(round(prod / state.dt))
    res = dps.simulate(box, parts, cfg, steps=warm_steps + prod_steps, sample_every=every, state=res.state)
    strain = prod_steps * state.dt * system.shear_rate
    return {"code": "dps", "n": n, "s_per_strain": res.timing["wall_s"] / strain, "dt": state.dt,
            "t": res.state.series_t[k0:].tolist(), "T": (res.state.series_T[k0:] / system.radius**2).tolist(),
            "collisions_per_strain": (res.state.n_collisions - c0) / strain,
            "rebuilds": res.timing["rebuilds"], "redone": res.timing["redone_steps"],
            "warm_s": None}


def run_dps(system: System, warm: float, prod: float) -> dict:
    """``dps_worker`` in a fresh process with one numba thread; adds its whole-process wall time."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--dps-worker", str(system.n),
           "--warm", str(warm), "--prod", str(prod)]
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    process_s = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"DPS worker failed:\n{proc.stderr[-3000:]}")
    rec = json.loads(proc.stdout.strip().splitlines()[-1])
    rec.update(process_s=process_s, strain=warm + prod, command=" ".join(cmd))
    return rec


# ----------------------------------------------------------------------------------------
# Statistics, table, chart
# ----------------------------------------------------------------------------------------
def temperature_summary(t: list[float], T: list[float]) -> dict:
    """Mean granular temperature over the production and the standard error of its mean.

    The error is the standard deviation of the per-strain-unit block means over sqrt(blocks):
    samples within a strain unit are correlated (the agitation relaxes over ~tau_p/2).
    """
    t, T = np.asarray(t), np.asarray(T)
    blocks = np.floor((t - t[0]) + 1e-9).astype(int)
    means = np.array([T[blocks == b].mean() for b in np.unique(blocks) if np.sum(blocks == b) > 1])
    err = float(means.std(ddof=1) / math.sqrt(means.size)) if means.size > 1 else float("nan")
    return {"mean": float(T.mean()), "stderr": err, "blocks": int(means.size), "samples": int(T.size)}


def chart(records: list[dict], path: Path) -> None:
    """Wall time per strain unit against N (log-log) and the granular temperatures reached."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    style = {"dps": ("o-", "C0", "DPS (event-driven, exact)"), "lammps": ("s-", "C3", "LAMMPS gran/hooke")}
    for code, (mark, color, label) in style.items():
        rows = sorted((r for r in records if r["code"] == code), key=lambda r: r["n"])
        if not rows:
            continue
        ns = [r["n"] for r in rows]
        ax1.loglog(ns, [r["s_per_strain"] for r in rows], mark, color=color, label=label)
        ax2.errorbar(ns, [r["temperature"]["mean"] for r in rows], yerr=[2 * r["temperature"]["stderr"] for r in rows],
                     fmt=mark[0], color=color, capsize=3, label=label)
    ax1.set_xlabel("N")
    ax1.set_ylabel("stepping wall time per strain unit (s)")
    ax1.set_title("one core, after the warm-up")
    ax1.legend()
    ax2.set_xscale("log")
    ax2.set_xlabel("N")
    ax2.set_ylabel(r"granular temperature $T/(\gamma a)^2$")
    ax2.set_title(r"$\phi$ = %.3f, St = %g, e = 1 (bars: 2 s.e.)" % (PHI, STOKES))
    ax2.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def print_table(records: list[dict]) -> None:
    print(f"{'N':>6} {'code':<7}{'s/strain':>10}{'process s':>11}{'strain':>8}{'T/(ga)^2':>10}{'+-':>7}"
          f"{'speed-up':>10}")
    by_n: dict = {}
    for r in records:
        by_n.setdefault(r["n"], {})[r["code"]] = r
    for n in sorted(by_n):
        pair = by_n[n]
        for code in ("lammps", "dps"):
            r = pair.get(code)
            if r is None:
                continue
            speed = (f"{pair['lammps']['s_per_strain'] / r['s_per_strain']:>10.1f}"
                     if code == "dps" and "lammps" in pair else "")
            T = r["temperature"]
            print(f"{n:>6} {code:<7}{r['s_per_strain']:>10.4f}{r['process_s']:>11.2f}{r['strain']:>8.1f}"
                  f"{T['mean']:>10.3f}{T['stderr']:>7.3f}{speed}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes, short runs; writes nothing under docs/")
    ap.add_argument("--sizes", type=int, nargs="*", default=None)
    ap.add_argument("--warm", type=float, default=None, help="warm-up strain units (integer for LAMMPS)")
    ap.add_argument("--prod", type=float, default=None, help="production strain units (integer for LAMMPS)")
    ap.add_argument("--dps-worker", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.dps_worker is not None:
        print(json.dumps(dps_worker(args.dps_worker, args.warm, args.prod)))
        return 0
    sizes = args.sizes or ([250, 500] if args.quick else [500, 1000, 2000, 4000, 8000])
    warm = int(args.warm if args.warm is not None else (1 if args.quick else 3))
    prod = int(args.prod if args.prod is not None else (1 if args.quick else 6))
    lmp = find_lmp()
    print(f"# machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"# command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    print(f"# system: phi = {PHI:.4f}, St = {STOKES}, e = 1, a = 2 pi/48, gamma = 1; "
          f"warm-up {warm} (+0.5 for LAMMPS) and production {prod} strain units")
    if lmp is None:
        print(LMP_MISSING)
    else:
        print(f"# LAMMPS: {lmp} ({lammps_version(lmp)}), serial; input {INPUT.relative_to(ROOT)}")
    records = []
    with tempfile.TemporaryDirectory(prefix="dps_lammps_") as tmp:
        for n in sizes:
            system = System(n)
            if lmp is not None:
                rec = run_lammps(lmp, system, warm, prod, Path(tmp))
                rec["temperature"] = temperature_summary(rec["t"], rec["T"])
                records.append(rec)
                print(f"  lammps N={n}: {rec['s_per_strain']:.3f} s/strain (dt {rec['params']['dt']:.3g}, "
                      f"{rec['params']['steps_per_strain']} steps/strain, max overlap {100 * rec['max_overlap']:.2f}% "
                      f"of a at the samples)", flush=True)
            rec = run_dps(system, warm, prod)
            rec["temperature"] = temperature_summary(rec["t"], rec["T"])
            records.append(rec)
            print(f"  dps    N={n}: {rec['s_per_strain']:.4f} s/strain ({rec['rebuilds']} list builds, "
                  f"{rec['collisions_per_strain']:.0f} collisions/strain)", flush=True)
    print()
    print_table(records)
    if args.quick:
        return 0
    meta = {"machine": f"{platform.node()} {platform.machine()} ({os.cpu_count()} cores)",
            "command": " ".join([Path(sys.executable).name, *sys.argv]),
            "lammps": None if lmp is None else lammps_version(lmp),
            "system": {**asdict(System(0)), "warm": warm, "prod": prod}, "records": records}
    DATA.parent.mkdir(parents=True, exist_ok=True)
    DATA.write_text(json.dumps(meta, indent=1))
    chart(records, IMG)
    print(f"\nwrote {DATA.relative_to(ROOT)} and {IMG.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
