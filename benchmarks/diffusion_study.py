"""The self-diffusion tensor of sheared inertial spheres: DPS D11, D12, D22, D33 against eqs 3-89..3-93,
and a bidisperse suspension with a drag relaxation time per species.

Part 1.  Elastic spheres (e = 1, a = 1, gamma = 1) at St = 5, 10 and phi = 0.05, 0.1, 0.2, 0.3,
started on the streamlines, 20 strains of warm-up and then the displacement record (x, y, z and
the non-affine xi = int (v_x - u) dt, ``dps_diffusion``) at every 0.2 strain.  D comes from the
moments over all time origins (``dps_diffusion.multi_origin_moments``), fitted over lags
[5, 15] / phi_a (phi_a = 1/tau_p + 2/(3 tau_c), the velocity decorrelation rate of eq 3-91; at
least 5 to 15 samples), in
4 blocks per run and 2 seeds: the error is the scatter of those 8.  The theory is eq 3-92 at the
DPS's own T_ij and collision time (as the D_iso column of the DPS table), so it tests the
diffusion closure, not the temperature; D12 is compared as the symmetric part (D12 + D21)/2,
the only part tracer dispersion measures.  The same records fitted the other way, <X^2> =
2 D11 t + 2 gamma D12 t^2 + (2/3) gamma^2 D22 t^3 (X relative to the advection at the starting
height), show why the estimator subtracts the advection along each path.

Part 2.  Radii 1 and 1.4 (tau_p = 5 and 9.8: a^2 at one density, St 5 at the reference radius
1), phi = 0.05 each: per-species T and D in shear; and the same spheres without shear at
phi = 0.01 and 0.1, from T0 = 1: each species' T(t) against the exact T0 exp(-2 t / tau_s) of
collision-free relaxation.

Writes docs/data/diffusion.json and docs/img/diffusion_tensor.png.  About 6 minutes on one core
(``--quick``: one seed, St = 5, phi = 0.1 and 0.3, 64 spheres, under a minute; writes under out/):

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/diffusion_study.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fcmfem import dps, dps_diffusion, dps_species, theory  # noqa: E402
from fcmfem.domains import PeriodicBox  # noqa: E402
from fcmfem.particles import Particles  # noqa: E402
from fcmfem.placement import random_positions  # noqa: E402

WARMUP, SAMPLE = 20.0, 0.2
BLOCKS = 4
KEYS = ("D11", "D12", "D22", "D33")


# ----------------------------------------------------------------------------------------
# Runs that keep the displacement record
# ----------------------------------------------------------------------------------------
def recorded_run(box: PeriodicBox, particles: Particles, cfg: dps.DPSConfig, strain: float) -> dict:
    """Run with statistics after WARMUP; returns the statistics, the record (K,N,4) of displacements
    and xi at every SAMPLE after the warm-up, and the starting heights (N,)."""
    cfg.warmup = WARMUP
    state = dps.initial_state(box, particles, cfg)
    every = max(1, round(SAMPLE / state.dt))
    rows, start = [], {}

    def keep(s: dps.DPSState, _sample: dict) -> None:
        if s.stats_started:
            if not rows:
                start["y"] = s.positions[:, 1].copy()
            rows.append(np.column_stack([s.displacement, s.nonaffine]))

    res = dps.simulate(box, particles, cfg, steps=int((WARMUP + strain) / state.dt), sample_every=every,
                       state=state, on_sample=keep)
    return {"stats": res.statistics, "record": np.array(rows), "y0": start["y"], "dt_sample": every * state.dt,
            "wall_s": res.timing["wall_s"]}


def block_estimates(run: dict, window: tuple[float, float], shear_rate: float, ly: float,
                    species: np.ndarray | None = None) -> list[dict]:
    """D per block of the record (multi-origin moments, ``fit_tensor`` over the lag window), with
    D11 also from the affine moment <X^2> (a cubic fit over the same window) for comparison."""
    rec, h = run["record"], run["dt_sample"]
    if species is not None:
        rec = rec[:, species]
    max_lag = int(math.ceil(window[1] / h))
    lags = h * np.arange(max_lag + 1)
    out = []
    for block in np.array_split(np.arange(rec.shape[0]), BLOCKS):
        part = rec[block]
        est = dps_diffusion.fit_tensor(lags, dps_diffusion.multi_origin_moments(part, max_lag), *window)
        y0 = (run["y0"] if species is None else run["y0"][species]) + part[:, :, 1] - 0.5 * ly
        xx = [np.mean((part[k:, :, 0] - part[:-k, :, 0] - shear_rate * y0[:-k] * lag) ** 2) if k else 0.0
              for k, lag in enumerate(lags)]
        sel = (lags >= window[0]) & (lags <= window[1])
        cubic = np.polyfit(lags[sel], np.asarray(xx)[sel], 3)
        est["D11_affine"] = 0.5 * cubic[2]
        out.append(est)
    return out


def summary(estimates: list[dict]) -> dict:
    """Mean and standard error of each key over independent estimates."""
    out = {}
    for key in estimates[0]:
        vals = np.array([e[key] for e in estimates])
        out[key] = float(vals.mean())
        out[key + "_stderr"] = float(vals.std(ddof=1) / math.sqrt(vals.size))
    return out


def lag_window(stats: dict, tau_p: float) -> tuple[float, float]:
    """[5, 15] velocity decorrelation times 1/phi_a (eq 3-91 at the run's collision time), and at
    least [5, 15] samples (dense hot runs decorrelate within one sample)."""
    phi_a = 1.0 / tau_p + 2.0 / (3.0 * stats["collision_time"])
    return max(5.0 / phi_a, 5 * SAMPLE), max(15.0 / phi_a, 15 * SAMPLE)


# ----------------------------------------------------------------------------------------
# Part 1: monodisperse, against eq 3-92
# ----------------------------------------------------------------------------------------
def sheared_case(St: float, phi: float, n: int, strain: float, seeds: list[int]) -> dict:
    runs, estimates = [], []
    for seed in seeds:
        side = (n * 4.0 / 3.0 * math.pi / phi) ** (1.0 / 3.0)
        box = PeriodicBox(size=[side] * 3, shear_rate=1.0)
        particles = Particles(random_positions(box, np.ones(n), seed=seed), np.ones(n))
        run = recorded_run(box, particles, dps.config_from_parameters(1.0, stokes_number=St), strain)
        runs.append(run)
        estimates += block_estimates(run, lag_window(run["stats"], St), 1.0, side)
    T = np.mean([r["stats"]["T"] for r in runs], axis=0)
    tau_c = float(np.mean([r["stats"]["collision_time"] for r in runs]))
    D_th = theory.diffusion_tensor(T, St, tau_c, phi, 1.0)
    D_kt = theory.diffusion_tensor(T, St, theory.collision_time(np.trace(T) / 3.0, phi, 1.0), phi, 1.0)
    theory_of = lambda D: {"D11": D[0, 0], "D22": D[1, 1], "D33": D[2, 2], "D12": 0.5 * (D[0, 1] + D[1, 0]),  # noqa: E731
                           "D12_fick": D[0, 1], "D21_fick": D[1, 0]}
    return {"St": St, "phi": phi, "n": n, "strain": strain, "seeds": seeds, "T": T.tolist(), "collision_time": tau_c,
            "window": list(lag_window(runs[0]["stats"], St)), "dps": summary(estimates),
            "theory": {k: float(v) for k, v in theory_of(D_th).items()},
            "theory_eq3_43_tau_c": {k: float(v) for k, v in theory_of(D_kt).items()},
            "single_origin": {k: runs[0]["stats"][k] for k in KEYS},
            "wall_s": float(sum(r["wall_s"] for r in runs))}


# ----------------------------------------------------------------------------------------
# Part 2: bidisperse, a relaxation time per species
# ----------------------------------------------------------------------------------------
RADII, TAU_REF = (1.0, 1.4), 5.0


def bidisperse_spheres(box: PeriodicBox, phi_each: float, seed: int) -> tuple[Particles, np.ndarray]:
    counts = [max(1, round(phi_each * box.volume() / (4.0 / 3.0 * math.pi * a**3))) for a in RADII]
    radii = np.concatenate([np.full(c, a) for c, a in zip(counts, RADII)])
    species = np.concatenate([np.full(c, k) for k, c in enumerate(counts)])
    taus = dps_species.particle_relaxation_times(species, dps_species.species_relaxation_times(RADII, TAU_REF))
    return Particles(random_positions(box, radii, seed=seed), radii, species=species), taus


def bidisperse_shear(side: float, strain: float) -> dict:
    box = PeriodicBox(size=[side] * 3, shear_rate=1.0)
    particles, taus = bidisperse_spheres(box, 0.05, seed=5)
    cfg = dps.DPSConfig(relaxation_time=TAU_REF, relaxation_times=taus)
    run = recorded_run(box, particles, cfg, strain)
    rows = []
    for k, a in enumerate(RADII):
        sel = particles.species == k
        tau = float(taus[sel][0])
        est = summary(block_estimates(run, lag_window(run["stats"], tau), 1.0, side, np.flatnonzero(sel)))
        T_s = np.asarray(run["stats"]["species"][k]["T"])
        D_th = theory.diffusion_tensor(T_s, tau, run["stats"]["collision_time"], 0.1, 1.0)
        rows.append({"radius": a, "count": int(sel.sum()), "relaxation_time": tau, "T": T_s.tolist(),
                     "granular_temperature": float(np.trace(T_s) / 3.0), "dps": est,
                     "monodisperse_closure": {"D11": D_th[0, 0], "D22": D_th[1, 1], "D33": D_th[2, 2],
                                              "D12": 0.5 * (D_th[0, 1] + D_th[1, 0])}})
    return {"phi": 0.1, "side": side, "strain": strain, "collision_time": run["stats"]["collision_time"],
            "species": rows, "wall_s": run["wall_s"]}


def quiescent_decay(phi: float, side: float, t_end: float = 4.0) -> dict:
    """T_s(t) of each species without shear from T0 = 1, against T0 exp(-2 t / tau_s)."""
    box = PeriodicBox(size=[side] * 3, shear_rate=0.0)
    particles, taus = bidisperse_spheres(box, phi / 2, seed=8)
    particles.velocities = dps.initial_velocities(box, particles.positions, 1.0, seed=9)
    taus = taus * (1.0 / TAU_REF)  # tau_p = 1 and 1.96
    cfg = dps.DPSConfig(relaxation_time=1.0, relaxation_times=taus, dt=0.02)
    series = []
    res = dps.simulate(box, particles, cfg, steps=int(t_end / cfg.dt), sample_every=5,
                       on_sample=lambda s, _: series.append((s.time, s.velocities.copy())))
    out = {"phi": phi, "n": int(particles.radii.size), "collisions": res.state.n_collisions, "t": [], "species": []}
    out["t"] = [t for t, _ in series]
    for k in range(len(RADII)):
        sel = particles.species == k
        tau = float(taus[sel][0])
        T0 = float(np.mean(series[0][1][sel] ** 2))
        T = np.array([np.mean(v[sel] ** 2) for _, v in series])
        exact = T0 * np.exp(-2.0 * np.array(out["t"]) / tau)
        out["species"].append({"radius": RADII[k], "relaxation_time": tau, "T": T.tolist(), "exact": exact.tolist(),
                               "max_rel_deviation": float(np.max(np.abs(T / exact - 1.0))),
                               "max_rel_deviation_first_tau": float(np.max(np.abs(T / exact - 1.0)[
                                   np.asarray(out["t"]) <= min(taus)]))})
    return out


# ----------------------------------------------------------------------------------------
# Table, picture and main
# ----------------------------------------------------------------------------------------
START, END = "<!-- diffusion-table -->", "<!-- /diffusion-table -->"


def table(data: dict) -> str:
    """The markdown table of docs/dps.md: DPS (block stderr) against eq 3-92, and the bidisperse runs."""
    lines = ["| St | phi | T11, T22, T33, T12 DPS | D11 DPS | eq 3-92 | D22 DPS | eq 3-92 | D33 DPS | eq 3-92 | "
             "(D12+D21)/2 DPS | eq 3-92 | stderr of D11: <xi^2> / cubic fit of <X^2> |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in data["sheared"]:
        d, th, T = c["dps"], c["theory"], np.asarray(c["T"])
        cells = " | ".join(f"{d[k]:.3g} +- {d[k + '_stderr']:.1g} | {th[k]:.3g}" for k in ("D11", "D22", "D33", "D12"))
        lines.append(f"| {c['St']:g} | {c['phi']:g} | {T[0, 0]:.3g}, {T[1, 1]:.3g}, {T[2, 2]:.3g}, {T[0, 1]:.3g} | "
                     f"{cells} | {d['D11_stderr']:.2g} / {d['D11_affine_stderr']:.2g} |")
    b = data["bidisperse_shear"]
    lines += ["", f"Bidisperse, phi = {b['phi']:g} in shear (St = 5 at a = 1), {b['strain']:g} strains:", "",
              "| a | tau_p | spheres | T DPS | D11 | D22 | D33 | (D12+D21)/2 |", "|---|---|---|---|---|---|---|---|"]
    for sp in b["species"]:
        d = sp["dps"]
        lines.append(f"| {sp['radius']:g} | {sp['relaxation_time']:.3g} | {sp['count']} | {sp['granular_temperature']:.3g} | "
                     + " | ".join(f"{d[k]:.3g} +- {d[k + '_stderr']:.1g}" for k in ("D11", "D22", "D33", "D12")) + " |")
    lines += ["", "Bidisperse without shear, from T0 = 1 (tau_p = 1 and 1.96): the largest |T_s(t)/(T0 exp(-2t/tau_s)) - 1|",
              "", "| phi | spheres | collisions | a = 1, t <= 4 | a = 1, t <= 1 | a = 1.4, t <= 4 | a = 1.4, t <= 1 |",
              "|---|---|---|---|---|---|---|"]
    for q in data["quiescent"]:
        s0, s1 = q["species"]
        lines.append(f"| {q['phi']:g} | {q['n']} | {q['collisions']} | {s0['max_rel_deviation']:.2g} | "
                     f"{s0['max_rel_deviation_first_tau']:.2g} | {s1['max_rel_deviation']:.2g} | "
                     f"{s1['max_rel_deviation_first_tau']:.2g} |")
    return "\n".join(lines)


def write_table(data: dict) -> None:
    page = ROOT / "docs" / "dps.md"
    text = page.read_text()
    if START not in text:
        return
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    page.write_text(head + START + "\n" + table(data) + "\n" + END + tail)


def plot(data: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    labels = {"D11": "D11", "D22": "D22", "D33": "D33", "D12": "(D12 + D21)/2"}
    for ax, key in zip(axes.flat[[0, 1, 2, 3]], ("D11", "D22", "D33", "D12")):
        for St, colour in ((5.0, "C0"), (10.0, "C1")):
            rows = [c for c in data["sheared"] if c["St"] == St]
            if not rows:
                continue
            phi = [c["phi"] for c in rows]
            ax.errorbar(phi, [c["dps"][key] for c in rows], yerr=[c["dps"][key + "_stderr"] for c in rows],
                        fmt="o", color=colour, label=f"DPS St = {St:g}")
            ax.plot(phi, [c["theory"][key] for c in rows], "--", color=colour, label=f"eq 3-92, St = {St:g}")
        ax.set_xlabel("phi")
        ax.set_ylabel(labels[key] + " / (gamma a^2)")
        if key == "D12":
            ax.axhline(0.0, color="0.8", lw=0.8)
        else:
            ax.set_yscale("log")
        ax.legend(fontsize=7)
    ax = axes.flat[4]
    for case, style in zip(data["quiescent"], ("-", ":")):
        for k, sp in enumerate(case["species"]):
            ax.semilogy(case["t"], sp["T"], style, color=f"C{k}",
                        label=f"a = {sp['radius']:g}, tau_p = {sp['relaxation_time']:.2f}, phi = {case['phi']:g}")
            ax.semilogy(case["t"], sp["exact"], "k", lw=0.6)
    ax.set_xlabel("t")
    ax.set_ylabel("T_s(t) (black: T0 exp(-2t/tau_s))")
    ax.legend(fontsize=7)
    ax = axes.flat[5]
    rows = data["sheared"]
    x = np.arange(len(rows))
    ax.bar(x - 0.2, [c["dps"]["D11_stderr"] / abs(c["dps"]["D11"]) for c in rows], 0.4, label="D11 from <xi^2>")
    ax.bar(x + 0.2, [c["dps"]["D11_affine_stderr"] / abs(c["dps"]["D11"]) for c in rows], 0.4,
           label="D11 from a cubic fit of <X^2>")
    ax.set_xticks(x, [f"St {c['St']:g}\nphi {c['phi']:g}" for c in rows], fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("relative standard error of D11")
    ax.legend(fontsize=7)
    fig.suptitle("Self-diffusion tensor of sheared inertial spheres (benchmarks/diffusion_study.py)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one seed, St = 5, phi = 0.1 and 0.3")
    parser.add_argument("--table-only", action="store_true",
                        help="rewrite the docs/dps.md table and the picture from docs/data/diffusion.json")
    args = parser.parse_args()
    if args.table_only:
        data = json.loads((ROOT / "docs" / "data" / "diffusion.json").read_text())
        write_table(data)
        plot(data, ROOT / "docs" / "img" / "diffusion_tensor.png")
        return
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}, python {platform.python_version()}")
    print("command:", " ".join([Path(sys.executable).name, *sys.argv]))
    t0 = time.perf_counter()
    if args.quick:
        cases, n, strain, seeds = [(5.0, 0.1), (5.0, 0.3)], 64, 100.0, [1]
    else:
        cases, n, strain, seeds = [(St, phi) for St in (5.0, 10.0) for phi in (0.05, 0.1, 0.2, 0.3)], 128, 300.0, [1, 2]
    data = {"command": " ".join(sys.argv), "quick": args.quick, "sheared": [], "quiescent": []}
    print("| St | phi | D11 DPS | eq 3-92 | D22 DPS | eq 3-92 | D33 DPS | eq 3-92 | (D12+D21)/2 DPS | eq 3-92 |"
          " D11 err <xi^2> / <X^2> fit |")
    for St, phi in cases:
        c = sheared_case(St, phi, n, strain, seeds)
        data["sheared"].append(c)
        d, th = c["dps"], c["theory"]
        cells = " | ".join(f"{d[k]:.3g} +- {d[k + '_stderr']:.2g} | {th[k]:.3g}" for k in ("D11", "D22", "D33", "D12"))
        print(f"| {St:g} | {phi:g} | {cells} | {d['D11_stderr']:.2g} / {d['D11_affine_stderr']:.2g} |", flush=True)
    data["bidisperse_shear"] = bidisperse_shear(side=22.0 if not args.quick else 16.0, strain=strain)
    for sp in data["bidisperse_shear"]["species"]:
        d = sp["dps"]
        print(f"bidisperse a = {sp['radius']:g} (tau_p {sp['relaxation_time']:.3g}, {sp['count']} spheres): "
              f"T = {sp['granular_temperature']:.3g}, " + ", ".join(f"{k} = {d[k]:.3g} +- {d[k + '_stderr']:.2g}"
                                                                  for k in ("D11", "D12", "D22", "D33")))
    for phi in (0.01, 0.1):
        q = quiescent_decay(phi, side=24.0)
        data["quiescent"].append(q)
        print(f"quiescent phi = {phi:g}: {q['n']} spheres, {q['collisions']} collisions; max |T_s/exact - 1| = "
              + ", ".join(f"{s['max_rel_deviation']:.2g} ({s['max_rel_deviation_first_tau']:.2g} for t <= 1; "
                          f"tau_p {s['relaxation_time']:.2f})" for s in q["species"]))
    data["wall_s"] = time.perf_counter() - t0
    # the quick check writes under out/, the study itself the files docs/dps.md shows
    data_path, image_path = ((ROOT / "out" / "diffusion-quick.json", ROOT / "out" / "diffusion_tensor-quick.png")
                             if args.quick else (ROOT / "docs" / "data" / "diffusion.json",
                                                 ROOT / "docs" / "img" / "diffusion_tensor.png"))
    data_path.parent.mkdir(parents=True, exist_ok=True)
    data_path.write_text(json.dumps(data, indent=1, default=float))
    plot(data, image_path)
    if not args.quick:
        write_table(data)
    print(f"wall {data['wall_s']:.0f} s; wrote {data_path.relative_to(ROOT)}, {image_path.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
