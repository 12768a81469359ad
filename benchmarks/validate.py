"""`make validate`: regenerate docs/validation.md, the project's one validation report.

What it does, in order:

1. runs the test suite with ``FCMFEM_VALIDATION_LOG`` set, so that every test that compares a
   measured value with an independent reference (``tests/validation.py``: ``check_close``,
   ``check_bound``) records the comparison: case, reference, measured, expected, tolerance and
   where the tolerance comes from, pass/fail, and the test's node id;
2. runs every study in ``STUDIES`` (each a benchmark command that writes its data under
   ``docs/data/`` and its figures under ``docs/img/``), unless ``--reuse-data``: then the committed
   data files are read as they are;
3. reads each study's data through its ``rows`` function into the same table (a study row whose
   reference carries no tolerance is reported with pass/fail "reported"), and writes
   ``docs/validation.md``: a summary, the table, and every study's figures with their commands.

Run:
    .venv/bin/python benchmarks/validate.py                # everything (see the minutes in STUDIES)
    .venv/bin/python benchmarks/validate.py --reuse-data   # the tests + the committed study data (~5 min)
    .venv/bin/python benchmarks/validate.py --only vessels --reuse-data

The page states the machine, the date and the command.  Numbers elsewhere in docs/ come from the
same studies' data files, so they agree with this page.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "data"
PAGE = ROOT / "docs" / "validation.md"


def row(case: str, reference: str, measured, expected=None, tolerance: str = "", passed=None,
        tolerance_from: str = "", source: str = "") -> dict:
    """One line of the table; ``passed`` None means the value is reported without a pass/fail claim."""
    return {"case": case, "reference": reference, "measured": measured, "expected": expected,
            "tolerance": tolerance, "tolerance_from": tolerance_from, "passed": passed, "test": source}


# ----------------------------------------------------------------------------------------------
# Study adapters: each reads one data file into table rows
# ----------------------------------------------------------------------------------------------


def vessel_rows(d: dict) -> list[dict]:
    out = []
    rate = d["poiseuille"]["rate"]
    out.append(row("pipe: Poiseuille flow, velocity convergence rate", "exact Poiseuille profile", rate, 2.0,
                   ">= 1.6", rate >= 1.6, "polygonal wall O(h^2/R)"))
    for r in d["bohlin"]["rows"]:
        out.append(row(f"pipe: sphere on the axis, a/R = {r['lambda']}, h_sphere = {r['h_sphere']}", "Bohlin 1960", r["fcm"], r["bohlin"],
                       "2% rel", abs(r["error"]) <= 0.02, "FCM vs rigid sphere O(lambda^3) + mesh"))
    for r in d["container"]["rows"]:
        out.append(row(f"spherical container: centred sphere, a/R = {r['lambda']}", "concentric spheres (exact)",
                       r["fcm"], r["exact"], "2% rel", abs(r["error"]) <= 0.02, "FCM vs rigid sphere O(lambda^3)"))
    c = d["couette"]["rows"][-1]
    out.append(row(f"annulus: inner torque at h = {c['h']}", "-4 pi mu B H (exact)", c["inner_torque_error"], 0.0,
                   "1% rel", abs(c["inner_torque_error"]) <= 0.01, "O(h^2) polygonal radii"))
    return out


def sedimentation_rows(d: dict) -> list[dict]:
    out = []
    for phi, fit in d["box_size_fits"].items():
        rz = (1 - float(phi)) ** 5.1
        out.append(row(f"hindered settling U/U0 at phi = {phi}, N -> infinity", "Richardson-Zaki (1 - phi)^5.1 "
                       "(an experimental correlation)", fit["U_inf"], rz,
                       f"stderr {fit['U_inf_stderr']:.3f}", None, "no lubrication; reported, not asserted"))
    return out


def inelastic_rows(d: list) -> list[dict]:
    out = []
    for r in d:
        dev_derived = r["T"] / r["derived"] - 1
        dev_printed = r["T"] / r["printed"] - 1
        out.append(row(f"DPS granular temperature, St = {r['St']:g}, phi = {r['phi']:g}, e = {r['e']:g}",
                       "eq 3-37 as derived from 3-32..3-34 (printed form beside)", r["T"], r["derived"],
                       f"DPS/derived - 1 = {dev_derived:+.1%}, DPS/printed - 1 = {dev_printed:+.1%}",
                       None if r["phi"] > 0.2 else abs(dev_derived) <= abs(dev_printed) + 2 * r["T_stderr"] / r["T"],
                       "the form nearer the DPS within 2 stderr (phi <= 0.2; Grad's closure fails above)"))
    return out


def viscosity_rows(d: dict) -> list[dict]:
    out = []
    for r in d["rows"]:
        case = f"DPS particulate viscosity, St = {r['St']:g}, phi = {r['phi']:g}, e = 1"
        out.append(row(f"{case}: total", "eqs 3-63 + 3-69 (full moment solution; Boussinesq model beside)",
                       r["dps"]["total"], r["full"]["total"],
                       f"DPS/full - 1 = {r['dps']['total'] / r['full']['total'] - 1:+.1%}, "
                       f"DPS/model - 1 = {r['dps']['total'] / r['boussinesq']['total'] - 1:+.1%}", None,
                       f"block stderr {r['dps_stderr']['total']:.2g}; reported (the theory fails in the quenched state)"))
        bal = r["energy_balance_steady"]
        out.append(row(f"{case}: shear work / (drag dissipation + dE/dt)", "fluctuation energy balance (exact, e = 1)",
                       bal, 1.0, "2% rel", abs(bal - 1) <= 0.02,
                       "sampling of T_ij every 0.25 strain units + end-point T noise (0.4% at St = 10)"))
    return out


def restitution_rows(d: dict) -> list[dict]:
    out = []
    for r in d["impact"]["rows"]:
        tol = 3 * (r["mean_e_stderr"] ** 2 + r["mean_e_derived_spread"] ** 2) ** 0.5
        dev = r["mean_e"] - r["mean_e_derived"]
        out.append(row(f"DPS impact-law restitution (beta = {d['impact']['beta']:g}), St = {r['St']:g}, "
                       f"phi = {d['impact']['phi']:g}: <e_pp>", "eq 3-107 as derived, at the run's own T "
                       f"(printed eq 3-106 gives {r['mean_e_printed']:.4f})", r["mean_e"], r["mean_e_derived"],
                       f"3 stderr = {tol:.2g}", abs(dev) <= tol if r["St"] >= 20 else None,
                       "block errors + eq 3-107 over T's error; asserted where T >> (gamma a)^2 (St >= 20)"))
    c = d["constant"]
    for r in c["rows"]:
        out.append(row(f"DPS granular temperature, St = {c['St']:g}, phi = {c['phi']:g}, e = {r['e']:g} (fig 3-25a)",
                       "eq 3-37 (ignited)", r["T"], r["T_theory"], f"DPS/theory - 1 = {r['T'] / r['T_theory'] - 1:+.1%}",
                       None, "reported: the ignited theory needs T >> (gamma a)^2"))
    return out


def diffusion_rows(d: dict) -> list[dict]:
    out = []
    for c in d["sheared"]:
        for key, name in (("D11", "D11"), ("D22", "D22"), ("D33", "D33"), ("D12", "(D12 + D21)/2")):
            m, err, th = c["dps"][key], c["dps"][key + "_stderr"], c["theory"][key]
            out.append(row(f"DPS self-diffusion {name}, St = {c['St']:g}, phi = {c['phi']:g}, e = 1",
                           "eq 3-92 at the run's own T_ij and collision time", m, th,
                           f"DPS/theory - 1 = {m / th - 1:+.1%} ({(m - th) / err:+.1f} stderr)", None,
                           "block stderr of 2 seeds x 4 blocks; reported (a kinetic-theory closure)"))
    for q in d["quiescent"]:
        if q["collisions"] == 0:
            for s in q["species"]:
                out.append(row(f"DPS bidisperse quiescent decay, phi = {q['phi']:g}, a = {s['radius']:g}: "
                               "max |T_s/exact - 1|", "T_s(0) exp(-2t/tau_s), tau_s = tau_ref (a/a_ref)^2",
                               s["max_rel_deviation"], 0.0, "1e-10 abs", s["max_rel_deviation"] <= 1e-10,
                               "exact flights without collisions: round-off"))
    return out


def couette_rows(d: dict) -> list[dict]:
    c, p = d["couette"], d["periodic"]
    return [row(f"Couette FE vs Lees-Edwards spectral, phi = {d['phi']}: effective viscosity",
                "spectral Lees-Edwards run of the same suspension", c["effective_viscosity"], p["effective_viscosity"],
                "reported", None, "walls change the structure near them (docs/couette.md)"),
            row("Couette FE: wall viscosity = particle stress viscosity", "eq 2-56 vs wall traction",
                c["wall_viscosity"], c["effective_viscosity"], "reported", None, "sampling of a dynamic run")]


def stability_rows(d: dict) -> list[dict]:
    out = []
    for r in d["ab4"]:
        lo, hi = r["largest_stable"], r["smallest_unstable"]
        out.append(row(f"AB4 + barrier, phi = {r['phi']}, seed {r['seed']}: measured stability limit / estimate",
                       "stability.StabilityMonitor: linear limit with the many-body FCM mobility",
                       f"{lo} .. {hi}", 1.0, "stable up to >= 1.0 x, unstable by 2.5 x",
                       lo is not None and hi is not None and lo >= 1.0 and hi <= 2.5,
                       "the warning fires above 1.0 x: conservative, never late"))
    for r in d.get("dps", []):
        case = f"DPS, phi = {r['phi']}, St = {r['St']:g}, e = 1: "
        if r.get("stopped"):
            out.append(row(case + "run stops (collisions collapse in finite time)", "drag-damped rebounds of pairs "
                           "pressed by the shear", r["stopped"], None, "stops with a clear message", True,
                           "tests/test_stability.py pins the message"))
            continue
        out.append(row(case + "share of repeated collisions", "warning above dps_stats.REPEAT_LIMIT", r["repeat_fraction"],
                       r["limit"], "warned iff above", r["warned"] == (r["repeat_fraction"] > r["limit"]),
                       "binary-collision theory does not describe chattering pairs"))
    for r in d.get("resolution", []):
        if r["scene"] != "sphere" and r["backend"] == "spectral":
            continue
        knob = "sigma'/dx" if r["backend"] == "spectral" else "h/sigma'"
        for q, warned in (("V", r["warned"]), ("Omega", r.get("rotation_warned", r["warned"]))):
            out.append(row(f"under-resolved envelope, {r['scene']}, {r['family']}, {knob} = {r['x']:.2f}: {q} error",
                           "converged solve (accuracy study)", r[q], None, "warned" if warned else "no warning",
                           None if warned else r[q] <= 0.02, "a result without a warning should be within ~2%"))
    for r in d.get("wall", []):
        dev = r["normal_fe"] / r["normal_exact"] - 1
        out.append(row(f"FE sphere at h = {r['h']}a from a wall, normal mobility", "Brenner 1961 (exact, with "
                       "lubrication at contact)", r["normal_fe"], r["normal_exact"],
                       "warned" if r["warned"] else "1.7% without a warning",
                       True if r["warned"] else abs(dev) <= 0.017, "FCM has no wall lubrication; the envelope-cut "
                       "warning fires below h = 1.74a"))
    c = d["contact"]
    out.append(row("two spheres pushed together, no barrier: deepest overlap (radii)", "FCM spheres interpenetrate; "
                   "the run must report it", c["none"]["min_gap"], None, "< 0 (detected)", c["none"]["min_gap"] < 0,
                   "tests/test_stability.py pins the warning"))
    out.append(row("two spheres pushed together, thesis-like barrier: smallest gap (radii)", "the barrier keeps a gap",
                   c["barrier"]["min_gap"], None, "> 0", c["barrier"]["min_gap"] > 0, ""))
    return out


def lammps_rows(d: dict) -> list[dict]:
    out = []
    by = {(r["code"], r["n"]): r for r in d["records"]}
    for n in sorted({r["n"] for r in d["records"]}):
        lmp, dps = by.get(("lammps", n)), by.get(("dps", n))
        if not (lmp and dps):
            continue
        speed = lmp["s_per_strain"] / dps["s_per_strain"]
        out.append(row(f"DPS vs LAMMPS granular, N = {n}: speed-up per strain unit (same run, one core)",
                       "LAMMPS gran/hooke, benchmarks/lammps/shear.in", speed, 15.0, ">= 15", speed >= 15.0,
                       "the issue's target"))
        tl, td = lmp["temperature"], dps["temperature"]
        sig = (tl["stderr"] ** 2 + td["stderr"] ** 2) ** 0.5
        out.append(row(f"DPS vs LAMMPS granular, N = {n}: granular temperature T/(gamma a)^2", "LAMMPS soft spheres",
                       td["mean"], tl["mean"], f"2 sigma = {2 * sig:.2f}", None,
                       "soft contacts run ~2% cooler; reported"))
    return out


def rigidity_rows(d: dict) -> list[dict]:
    out = []
    for r in d["suspensions"] + d["dense"]:
        if r["scheme"] != "coupled" or r["preconditioner"] != "pairs":
            continue
        phi = r["volume_fraction"]
        it = r["rigidity_iterations_per_evaluation"]
        target = phi > 0.3
        out.append(row(f"rigidity iteration with lubrication and barrier, phi = {phi:.2f}, {r['steps']} steps: "
                       "iterations per evaluation", "the issue's target at phi = 0.35 (the nested scheme took "
                       "96-99)", it, None, "<= 20" if target else "reported", (it <= 20) if target else None,
                       "benchmarks/rigidity_study.py, unconverged evaluations: %d" % r["unconverged"]))
    return out


def accuracy_rows(d: dict) -> list[dict]:
    out = []
    ref = d["scenes"]["sphere"]["reference"]
    out.append(row("spectral reference, periodic sphere: V against Hasimoto", "Hasimoto 1959 (10 digits)",
                   ref["reference_vs_hasimoto"]["V"], 0.0, "< 1e-7", ref["reference_vs_hasimoto"]["V"] < 1e-7,
                   "grid and 8-sigma truncation"))
    wall = d["scenes"]["wall"]["reference"].get("analytic", {})
    for kind, exact in (("parallel", "parallel_faxen"), ("normal", "normal_brenner")):
        fe, ex = wall.get(f"{kind}_fe"), wall.get(exact)
        if fe is not None and ex is not None:
            out.append(row(f"finest FE (P3), sphere at h = {wall['h_over_a']:g}a from a wall, {kind} mobility",
                           "Faxen series" if kind == "parallel" else "Brenner 1961 exact series", fe, ex, "2% rel",
                           abs(fe / ex - 1) <= 0.02, "FCM's envelope vs a rigid sphere ~1%, images 0.5%"))
    return out


def spectral_cost_rows(d: dict) -> list[dict]:
    out = []
    for r in d["user_runs"]:
        if r.get("kernels", "native") != "native" or r.get("products", "adaptive") != "adaptive":
            continue  # the numba fallback's and the exact products' runs are beside them in the data, not cases
        out.append(row(f"spectral solve / bare FFTs in a user's fcmfem run, {r['particles']} spheres, "
                       f"{d['grid']}^3, {r['workers']} worker(s), compiled kernels, default products",
                       "3 rfftn + 3 irfftn of the grid, same run",
                       r["user_ratio"], 1.5, "<= 1.5 (the issue's target)", r["user_ratio"] <= 1.5,
                       (f"over its own FFT phases {r['own_fft_ratio']:.2f}x; " if "own_fft_ratio" in r else "")
                       + "the machine's speed drifts +-30% between the bare-FFT timing and the solves: docs/spectral.md"))
    for r in d.get("own_transforms", []):
        out.append(row(f"spectral solve (median user run) / the fused solve's own transforms and projection alone, "
                       f"{d['grid']}^3, {r['workers']} worker(s)", "column z + plane stages + column z back, same "
                       "benchmark (bench_spectral table 7c)", r["ratio"], None,
                       "reported: what the solve adds to the package's fastest transforms", None))
    acc = {r["products"]: r for r in d.get("products_accuracy", [])}
    if "adaptive" in acc and "exact" in acc:
        for q in ("V", "Omega", "S"):
            a, e = acc["adaptive"][q], acc["exact"][q]
            out.append(row(f"user's fcmfem run with adaptive rigidity products: {q} error against the run converged "
                           "to 1e-10", "the same run with exact products (today's default accuracy)", a, e,
                           "<= 1.1x the exact products' error", a <= 1.1 * e,
                           "max over particles / RMS; both are the rigidity tolerance's error"))
    return out


def auto_rows(d: dict) -> list[dict]:
    def chose(r: dict) -> str:
        static = r.get("accuracy_chosen", r["chosen"])
        if static == r["chosen"]:
            return f"chose {static}"
        return (f"chose {static} (error {r.get('static_error', r['error']):.2g}), {r['chosen']} in the timed run "
                f"(its cost; error {r.get('timed_choice_error', r['error']):.2g})")

    return [row(f"model.auto on the {r['demo']} demo: velocity error against the full model", "the full model at "
                "the reference resolution, separate run", r["error"], 0.0, f"<= {r['accuracy']:g}", r["passed"],
                f"{chose(r)}; {r['full_step_s']:.3g} -> {r['auto_step_s']:.3g} s per step, run "
                f"{r['full_s']:.1f} -> {r['auto_s']:.1f} s with the pilot") for r in d["rows"]]


def dynamic_rows(d: dict) -> list[dict]:
    """The dynamic study (phi = 10%): each group's mean +- standard error over its seeds against the
    thesis's tables 2-2/2-3, reported (one box per group; the thesis's box is larger)."""
    thesis = d["thesis"]
    pairs = [("sqrt_T22", thesis["sqrt_T22"], "table 2-3 sqrt(T22)"), ("M2", thesis["M2"], "table 2-3 M2"),
             ("T_c1_R22", thesis["T_c1"], "table 2-2 T_c1"), ("T_L2_to_8.8", thesis["T_L"], "table 2-2 T_L"),
             ("D22_R_to_8.8", thesis["D22"], "tables 2-2/2-3 T22 T_L"), ("D22_msd_late", thesis["D22"],
                                                                        "tables 2-2/2-3 T22 T_L"),
             ("D33_R_to_8.8", None, "")]
    out = []
    for name, g in d["groups"].items():
        for key, ref, what in pairs:
            s = g["summary"][key]
            err = f" +- {s['stderr']:.2g} (standard error of {g['members']} seeds)" if s["stderr"] else " (one run)"
            out.append(row(f"dynamic FCM study, phi = 0.1, {name} ({g['particles']} spheres, {g['strain_units']:.0f} "
                           f"strain units): {key}", f"thesis {what}" if ref is not None else "reported",
                           s["mean"], ref, "reported" + err, None, source="benchmarks/dynamic_seeds.py"))
    return out


@dataclass
class Study:
    """A benchmark command whose data file the report reads (``minutes``: its run time here)."""

    name: str
    command: list[str]
    data: str
    rows: Callable[[object], list[dict]]
    figures: list[str] = field(default_factory=list)
    page: str = ""
    minutes: float = 1.0


STUDIES = [
    Study("vessels", ["benchmarks/vessel_study.py"], "vessels.json", vessel_rows, [], "vessels.md", 20),
    Study("sedimentation", ["benchmarks/sedimentation_study.py", "--seeds", "8", "--count", "128"],
          "sedimentation.json", sedimentation_rows, ["hindered_settling.png"], "sedimentation.md", 3),
    Study("inelastic", ["benchmarks/inelastic_study.py"], "inelastic.json", inelastic_rows, [], "dps.md", 10),
    Study("restitution", ["benchmarks/restitution_study.py"], "restitution.json", restitution_rows,
          ["restitution_dissipation.png", "restitution_pdf.png"], "dps.md", 6),
    Study("viscosity", ["benchmarks/viscosity_study.py"], "particulate_viscosity.json", viscosity_rows,
          ["particulate_viscosity.png"], "dps.md", 5),
    Study("diffusion", ["benchmarks/diffusion_study.py"], "diffusion.json", diffusion_rows,
          ["diffusion_tensor.png"], "dps.md", 6),
    Study("stability", ["benchmarks/stability_study.py"], "stability.json", stability_rows,
          ["stability_ab4.png", "stability_dps.png", "stability_resolution.png", "stability_wall.png"],
          "validation.md", 13),
    Study("dps-lammps", ["benchmarks/dps_lammps.py"], "dps_lammps.json", lammps_rows, ["dps_lammps.png"], "dps.md", 15),
    Study("accuracy-cost", ["benchmarks/accuracy_cost.py"], "accuracy_cost.json", accuracy_rows,
          ["accuracy_cost_sphere.png", "accuracy_cost_suspension.png", "accuracy_cost_wall.png"], "accuracy.md", 9),
    Study("spectral-cost", ["benchmarks/bench_spectral.py"], "spectral_cost.json", spectral_cost_rows,
          ["spectral_cost.png"], "spectral.md", 5),
    Study("rigidity", ["benchmarks/rigidity_study.py"], "rigidity.json", rigidity_rows, ["rigidity_iterations.png"],
          "suspensions.md", 30),
    Study("auto", ["benchmarks/auto_study.py"], "auto.json", auto_rows, [], "validation.md", 10),
    Study("dynamic-seeds", ["benchmarks/dynamic_seeds.py", "--run"], "dynamic_seeds.json", dynamic_rows,
          ["dynamic_seeds.png"], "suspensions.md", 90),
    Study("couette", ["benchmarks/couette_study.py"], "couette_study.json", couette_rows,
          ["couette_profiles.png", "couette_flow_midplane.png"], "couette.md", 30),
]


# ----------------------------------------------------------------------------------------------
# Running
# ----------------------------------------------------------------------------------------------


def run_tests(python: str, log: Path, pytest_args: list[str]) -> tuple[int, list[dict]]:
    """The suite with the validation log on; returns pytest's exit code and the recorded rows."""
    env = dict(os.environ, **{"FCMFEM_VALIDATION_LOG": str(log)})
    # a command started in the background (nohup, &) inherits an ignored SIGINT, which would fail the
    # tests that interrupt a run with Ctrl-C: give the suite the default disposition back
    code = subprocess.run([python, "-m", "pytest", "-q", "-p", "no:cacheprovider", *pytest_args], cwd=ROOT,
                          env=env, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)).returncode
    rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()] if log.exists() else []
    return code, rows


def run_study(python: str, study: Study) -> bool:
    print(f"\n=== study {study.name}: {' '.join(study.command)} (~{study.minutes:g} min)", flush=True)
    return subprocess.run([python, *study.command], cwd=ROOT).returncode == 0


def study_rows(study: Study) -> list[dict]:
    path = DATA / study.data
    if not path.exists():
        return [row(f"{study.name}: no data", "", None, passed=False, source=" ".join(study.command))]
    rows = study.rows(json.loads(path.read_text()))
    for r in rows:
        r["test"] = " ".join(study.command)
    return rows


# ----------------------------------------------------------------------------------------------
# The page
# ----------------------------------------------------------------------------------------------


def fmt(x) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def verdict(passed) -> str:
    return {True: "pass", False: "**FAIL**", None: "reported"}[passed]


def table(rows: list[dict]) -> list[str]:
    lines = ["| case | reference | measured | expected | tolerance (from) | result | command |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        tol = r["tolerance"] + (f" ({r['tolerance_from']})" if r.get("tolerance_from") else "")
        cmd = r["test"]
        cmd = f"`pytest {cmd}`" if cmd.startswith("tests/") else f"`{cmd}`"
        lines.append(f"| {r['case']} | {r['reference']} | {fmt(r['measured'])} | {fmt(r['expected'])} | "
                     f"{tol.replace('|', '/')} | {verdict(r['passed'])} | {cmd} |")
    return lines


def write_page(test_rows: list[dict], studies: list[Study], code: int, command: str, seconds: float) -> None:
    srows = [r for s in studies for r in study_rows(s)]
    rows = test_rows + srows
    failed = sum(r["passed"] is False for r in rows)
    lines = [
        "# Validation report",
        "",
        f"Generated by `{command}` on {platform.node()} ({platform.machine()}, {os.cpu_count()} cores), "
        f"{time.strftime('%Y-%m-%d %H:%M')}, in {seconds / 60:.1f} minutes. Do not edit by hand: rerun the command.",
        "",
        f"The test suite exited with code {code} ({'all passed' if code == 0 else 'FAILURES: see the run log'}). "
        f"{len(test_rows)} comparisons come from the tests (each asserts its tolerance; the tolerance's source is "
        f"beside it), {len(srows)} from the studies. {failed} failed.",
        "",
        "## Every validation case",
        "",
        *table(rows),
        "",
        "## Studies and their figures",
        "",
    ]
    for s in studies:
        lines += [f"### {s.name}", "", f"Command: `.venv/bin/python {' '.join(s.command)}` (about {s.minutes:g} "
                  f"minutes here); data `docs/data/{s.data}`" + (f"; page `docs/{s.page}`." if s.page else "."), ""]
        lines += [f"![{f}](img/{f})" for f in s.figures if (ROOT / "docs" / "img" / f).exists()]
        lines.append("")
    PAGE.write_text("\n".join(lines))
    print(f"wrote {PAGE.relative_to(ROOT)}: {len(rows)} cases, {failed} failed")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reuse-data", action="store_true", help="read the committed study data instead of rerunning")
    ap.add_argument("--only", nargs="*", help="studies to include (default: all)")
    ap.add_argument("--pytest", nargs=argparse.REMAINDER, default=[], help="extra pytest arguments (e.g. a file)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    python = sys.executable
    studies = [s for s in STUDIES if not args.only or s.name in args.only]
    with tempfile.TemporaryDirectory() as tmp:
        code, test_rows = run_tests(python, Path(tmp) / "cases.jsonl", args.pytest)
    ok = True
    if not args.reuse_data:
        ok = all([run_study(python, s) for s in studies])
    command = "make validate" if not (args.reuse_data or args.only or args.pytest) else \
        "benchmarks/validate.py " + " ".join(argv if argv is not None else sys.argv[1:])
    write_page(test_rows, studies, code, command, time.perf_counter() - t0)
    return 0 if code == 0 and ok else 1


if __name__ == "__main__":
    sys.exit(main())
