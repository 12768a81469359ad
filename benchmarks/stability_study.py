"""Where the FCM time stepping stops being trustworthy: AB4 with the barrier, and pairs at contact.

Part 1, the AB4 step against phi.  Random suspensions of N spheres (a = 1) in Lees-Edwards shear
(gamma = 1), spectral FCM with monopoles and torques (sigma = 1.2 dx, 5 sigma truncation), the
thesis's barrier (eq 2-30, F_ref = 17.6 mu gamma a^2 = table 2-6's 0.3 in scene units, R_ref =
2.2a).  Each (phi, seed) first runs at a small step (dt = 0.005) to record the estimated limit
(``stability.StabilityMonitor``: the barrier's stiffness with the backend's many-body mobility, by
power iteration; the cheaper pair-mobility and isolated-sphere estimates are recorded beside it),
then at multiples of it for 3 strain units.  A run counts as unstable when its deepest overlap
exceeds the small-step run's by more than 0.05a, or it diverges; the measured limit lies
between the largest stable and the smallest unstable multiple.

Part 2, pairs driven to contact.  Two spheres pushed together by equal and opposite forces,
without barrier and lubrication: FCM lets them pass through each other; the run reports the
overlap in its warnings.  With the barrier they stop at a gap.

Part 3, the DPS at low Stokes number.  Sheared inertial spheres (thesis chapter 3, e = 1) at
phi = 0.02, 0.05, 0.1 and St = 0.1-10, 10 strain units through the scene route: the share of
collisions that repeat the same pair's within one strain unit (``dps_stats.REPEAT_LIMIT``: above 0.5
the run warns that its collision statistics are not binary collisions), and the total and
first-encounter collision frequencies against the Smoluchowski rate 8 phi gamma / pi.

Part 4, under-resolved envelopes: the errors of V and Omega against the resolution, read from
the accuracy study's data (docs/data/accuracy_cost.json, benchmarks/accuracy_cost.py), with the
thresholds at which the backends warn (spectral: sigma'/dx < 1; FE: h > 2.5 sigma').

Part 5, a sphere at a wall: the FE mobility of a rigid FCM sphere at h = 1.05-3a from a plane
wall against Brenner's exact normal result (and Faxén's parallel one at h >= 2a), and where
the envelope-cut warning fires.  FCM has no lubrication with the wall: it is 0.4% off at 1.75a,
3.4% at 1.5a, 31% at 1.2a; the warning fires below 1.74a.

Writes docs/data/stability.json and docs/img/stability_ab4.png, stability_dps.png,
stability_resolution.png, stability_wall.png.  Run (~12
minutes on 2 cores; ``--parts dps`` reruns one part and keeps the others' data):

    .venv/bin/python benchmarks/stability_study.py [--quick] [--parts ab4 contact dps]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fcmfem.dynamics import FCMModel, TrajectoryState, advance  # noqa: E402
from fcmfem.particles import PeriodicBox, overlaps  # noqa: E402
from fcmfem.placement import random_positions  # noqa: E402
from fcmfem.repulsion import thesis_repulsion_force  # noqa: E402
from fcmfem.spectral import SpectralBackend  # noqa: E402
from fcmfem.stability import REFINE_ABOVE, STABILITY_INTERVAL, StabilityMonitor, UnstableRun  # noqa: E402

MULTIPLES = (0.5, 0.8, 1.0, 1.25, 1.6, 2.0)
OVERLAP_MARGIN = 0.05  # radii: deeper than the small-step run by this much is the instability


def suspension(phi: float, n: int, seed: int):
    """Box, spectral backend and positions of n spheres (a = 1) at phi."""
    side = (n * 4.0 / 3.0 * math.pi / phi) ** (1.0 / 3.0)
    box = PeriodicBox(size=[side] * 3, shear_rate=1.0)
    grid = int(2 * round(side / (1.0 / math.sqrt(math.pi) / 1.2) / 2))
    backend = SpectralBackend(box.size, 1.0, (grid,) * 3, truncation=5.0)
    return box, backend, random_positions(box, np.ones(n), seed=seed, min_gap=0.05)


def run(phi: float, n: int, seed: int, dt: float, strain: float, reference: bool = False) -> dict:
    """Integrate with AB4; deepest overlap (radii), the monitor's limit and whether it diverged."""
    box, backend, x = suspension(phi, n, seed)
    radii = np.ones(n)
    force = thesis_repulsion_force(1.0, 1.0, 1.0, 1.0)
    model = FCMModel(backend=backend, domain=box, radii=radii, viscosity=1.0, dipole="torque",
                     repulsion={"force": force, "range": 2.2})
    monitor = StabilityMonitor(dt, 4, "monopole")  # what a run uses: refined near the limit
    pair = StabilityMonitor(dt, 4, "monopole")
    isolated = StabilityMonitor(dt, 4, None)

    def mobility(f):
        return backend.solve(st.positions, radii, f, None, want_strain=False).velocity
    st = TrajectoryState(0, 0.0, x.copy(), np.zeros_like(x), np.zeros((0, n, 3)), box.offset)
    deepest, diverged = 0.0, False
    every = max(1, int(round(0.05 / dt)))
    try:
        for k in range(int(round(strain / dt))):
            ev = model.evaluate(st.positions, st.stresslet_guess)
            monitor.step(k, ev.mobility.disturbance_velocity, radii)
            if k % every == 0:
                monitor.sample(box, st.positions, radii, model.repulsion, 1.0, st.time, mobility,
                               0.0 if reference else REFINE_ABOVE)
                pair.sample(box, st.positions, radii, model.repulsion, 1.0, st.time)
                isolated.sample(box, st.positions, radii, model.repulsion, 1.0, st.time)
                found = overlaps(box, st.positions, radii)
                deepest = max([deepest] + [-g for _, _, g in found])
            advance(model, st, dt, 4, ev)
    except UnstableRun:
        diverged = True
    return {"phi": phi, "seed": seed, "dt": dt, "deepest_overlap": deepest, "diverged": diverged,
            "limit": monitor.limit, "limit_pair": pair.limit, "limit_isolated": isolated.limit,
            "max_step_radii": monitor.max_step_radii, "warned": bool(monitor.warnings())}


def ab4_study(phis, n: int, seeds, strain: float) -> list[dict]:
    rows = []
    for phi in phis:
        for seed in seeds:
            ref = run(phi, n, seed, 0.005, strain, reference=True)
            est = ref["limit"]
            cases = []
            for m in MULTIPLES:
                r = run(phi, n, seed, m * est, strain)
                r["multiple"] = m
                r["unstable"] = r["diverged"] or r["deepest_overlap"] > ref["deepest_overlap"] + OVERLAP_MARGIN
                cases.append(r)
                print(f"phi {phi:.2f} seed {seed} dt {r['dt']:.4f} ({m:.2f} x est {est:.4f}): overlap "
                      f"{r['deepest_overlap']:.3f} (ref {ref['deepest_overlap']:.3f}) "
                      f"{'UNSTABLE' if r['unstable'] else 'stable'}", flush=True)
            stable = [c["multiple"] for c in cases if not c["unstable"]]
            unstable = [c["multiple"] for c in cases if c["unstable"]]
            rows.append({"phi": phi, "seed": seed, "estimate": est, "estimate_pair": ref["limit_pair"],
                         "estimate_isolated": ref["limit_isolated"],
                         "reference_overlap": ref["deepest_overlap"],
                         "largest_stable": max(stable) if stable else None,
                         "smallest_unstable": min(unstable) if unstable else None, "runs": cases})
    return rows


def pyplot():
    """matplotlib's pyplot on the off-screen backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def contact_study() -> dict:
    """Two spheres pushed together, without and with the barrier: deepest overlap and warnings."""
    out = {}
    side = 12.0
    box = PeriodicBox(size=[side] * 3)
    backend = SpectralBackend(box.size, 1.0, (32,) * 3, truncation=5.0)
    x0 = np.array([[side / 2 - 1.5, side / 2, side / 2], [side / 2 + 1.5, side / 2, side / 2]])
    f = 6 * math.pi * np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    for name, rep in (("none", None), ("barrier", {"force": 6 * math.pi * 3.0, "range": 2.2})):
        model = FCMModel(backend=backend, domain=box, radii=np.ones(2), viscosity=1.0, force=f, dipole="torque",
                         repulsion=rep)
        st = TrajectoryState(0, 0.0, x0.copy(), np.zeros_like(x0), np.zeros((0, 2, 3)), 0.0)
        gaps = []
        for _ in range(200):
            ev = model.evaluate(st.positions)
            advance(model, st, 0.01, 4, ev)
            gaps.append(float(np.linalg.norm(box.displacement(st.positions[0], st.positions[1])) - 2.0))
        out[name] = {"min_gap": min(gaps), "gaps": gaps[::10]}
    return out


def dps_study(phis, stokes, strain: float) -> list[dict]:
    """Repeat fraction and collision frequencies of sheared DPS runs (scene route, e = 1)."""
    from fcmfem.dps_stats import REPEAT_LIMIT
    from fcmfem.run import run_table

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for phi in phis:
            for st in stokes:
                table = {"name": "dps-low-st", "domain": {"kind": "periodic", "size": [30.0] * 3, "shear_rate": 1.0},
                         "particles": {"radius": 1.0, "random": {"volume_fraction": phi, "seed": 3,
                                                                  "initial_temperature": 0.1}},
                         "model": {"kind": "dps", "stokes_number": st, "restitution": 1.0},
                         "time": {"steps": int(round(strain / min(0.01, 0.05 * st))), "warmup": 2.0},
                         "output": {"every": 50, "trajectory": False}}
                t0 = time.perf_counter()
                try:
                    _, res = run_table(table, Path(tmp) / f"{phi}-{st}")
                except RuntimeError as exc:  # the run stops on an event explosion: record where
                    rows.append({"phi": phi, "St": st, "stopped": str(exc).split(":")[1].strip(), "repeat_fraction": None,
                                 "seconds": time.perf_counter() - t0, "limit": REPEAT_LIMIT,
                                 "smoluchowski": 8 * phi / math.pi})
                    print(f"dps phi {phi} St {st}: stopped ({rows[-1]['stopped']})", flush=True)
                    continue
                stats = res["statistics"]
                rows.append({"phi": phi, "St": st, "repeat_fraction": stats.get("repeat_fraction"),
                             "collision_frequency": stats.get("collision_frequency"),
                             "first_collision_frequency": stats.get("first_collision_frequency"),
                             "smoluchowski": 8 * phi / math.pi, "seconds": time.perf_counter() - t0,
                             "warned": any("repeat the same pair" in w for w in res["warnings"]),
                             "limit": REPEAT_LIMIT})
                r = rows[-1]
                print(f"dps phi {phi} St {st}: repeats {r['repeat_fraction']}, collisions {r['collision_frequency']}, "
                      f"first {r['first_collision_frequency']} (Smoluchowski {r['smoluchowski']:.3f}), "
                      f"{r['seconds']:.1f} s{' WARNED' if r['warned'] else ''}", flush=True)
    return rows


def dps_figure(rows: list[dict], path: Path) -> None:
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    for k, phi in enumerate(sorted({r["phi"] for r in rows})):
        sel = [r for r in rows if r["phi"] == phi and r["repeat_fraction"] is not None]
        st = [r["St"] for r in sel]
        ax1.plot(st, [r["repeat_fraction"] for r in sel], "o-", color=f"C{k}", label=f"phi = {phi}")
        ax2.plot(st, [r["collision_frequency"] / r["smoluchowski"] for r in sel], "o-", color=f"C{k}",
                 label=f"all, phi = {phi}")
        ax2.plot(st, [r["first_collision_frequency"] / r["smoluchowski"] for r in sel], "s--", color=f"C{k}",
                 label=f"first encounters, phi = {phi}")
        stopped = [r["St"] for r in rows if r["phi"] == phi and r.get("stopped")]
        ax1.plot(stopped, [1.05] * len(stopped), "x", color=f"C{k}", ms=8)
    ax1.plot([], [], "kx", label="stopped: collisions collapse in finite time")
    ax1.axhline(rows[0]["limit"], color="k", ls=":", label="warning above")
    ax1.set_xscale("log")
    ax1.set_xlabel("St")
    ax1.set_ylabel("share of repeated collisions")
    ax1.legend(fontsize=7)
    ax2.set_xscale("log")
    ax2.set_yscale("log")
    ax2.set_xlabel("St")
    ax2.set_ylabel("collision frequency / (8 phi gamma / pi)")
    ax2.legend(fontsize=6)
    fig.suptitle("DPS at low Stokes number: repeated collisions of the same pair", fontsize=9)
    save(fig, path)


def wall_study(heights) -> list[dict]:
    """FE mobility of a rigid FCM sphere at centre distance h from a plane wall, normal (Brenner,
    exact at every h) and parallel (Faxén, h >= 2a), and whether the backend warns that the wall
    cuts its envelope (the set-up of tests/test_wall_mobility.py: 64a Couette cell, graded mesh,
    P2, LU)."""
    from fcmfem.fem import FEMBackend
    from fcmfem.mobility import solve_mobility
    from fcmfem.theory import normal_wall_mobility, parallel_wall_mobility
    from meshes.couette_graded import make_couette_mesh, sphere_near_wall_spec

    cell, rows = 64.0, []
    with tempfile.TemporaryDirectory() as tmp:
        for h in heights:
            spec, centre = sphere_near_wall_spec(h, cell)  # its 0.2a cells also fill the gap to the wall
            be = FEMBackend("couette", [cell] * 3, 1.0, mesh=str(make_couette_mesh(Path(tmp) / f"w{h}.msh", spec)),
                            linear="lu")
            res = solve_mobility(be, np.array([centre]), np.ones(1), force=np.array([[1.0, 1.0, 0.0]]),
                                 dipole="stresslet", rtol=1e-8)
            warned = any("wall" in w and "cut" in w for w in be.warnings(np.array([centre]), np.ones(1)))
            be.close()
            v = res.velocity[0] * 6.0 * math.pi
            rows.append({"h": h, "normal_fe": float(v[1]), "normal_exact": normal_wall_mobility(h),
                         "parallel_fe": float(v[0]), "parallel_faxen": parallel_wall_mobility(h) if h >= 2.0 else None,
                         "warned": warned})
            r = rows[-1]
            faxen = "" if r["parallel_faxen"] is None else f" vs Faxen {r['parallel_faxen']:.4f}"
            print(f"wall h = {h}a: normal FE {r['normal_fe']:.4f} vs Brenner {r['normal_exact']:.4f} "
                  f"({r['normal_fe'] / r['normal_exact'] - 1:+.1%}), parallel FE {r['parallel_fe']:.4f}{faxen}"
                  f"{' WARNED' if warned else ''}", flush=True)
    return rows


def wall_figure(rows: list[dict], path: Path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    h = [r["h"] for r in rows]
    ax.plot(h, [abs(r["normal_fe"] / r["normal_exact"] - 1) for r in rows], "o-", label="normal, against Brenner (exact)")
    par = [r for r in rows if r["parallel_faxen"] is not None]
    ax.plot([r["h"] for r in par], [abs(r["parallel_fe"] / r["parallel_faxen"] - 1) for r in par], "s--",
            label="parallel, against Faxén (h >= 2a)")
    warned = [r["h"] for r in rows if r["warned"]]
    if warned:
        ax.axvspan(min(h) - 0.02, max(warned), color="C3", alpha=0.12, label="the run warns: the wall cuts the envelope")
    ax.axhline(0.02, color="0.6", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("centre distance from the wall h/a")
    ax.set_ylabel("|FE FCM / rigid sphere - 1|")
    ax.set_title("A sphere at a wall: FCM (no lubrication) against the rigid sphere", fontsize=9)
    ax.legend(fontsize=7)
    save(fig, path)


def resolution_study() -> list[dict]:
    """Error against resolution from docs/data/accuracy_cost.json (benchmarks/accuracy_cost.py), with
    the warnings' thresholds: spectral sigma'/dx of the smallest sphere, FE h/sigma' (largest edge)."""
    from fcmfem.fem.options import RESOLUTION_LIMIT, ROTATION_LIMIT
    from fcmfem.forcing import dipole_sigma
    from fcmfem.spectral import MIN_POINTS_PER_SIGMA

    data = json.loads((ROOT / "docs" / "data" / "accuracy_cost.json").read_text())
    rows = []
    for pt in data["points"]:
        scene = data["scenes"][pt["scene"]]
        if pt["scene"] == "wall":
            continue
        sd = float(dipole_sigma(min(scene["keys"]["particles"]["radius"])))
        side = scene["keys"]["domain"]["size"][0]
        if pt["backend"] == "spectral":
            x, limit = sd / (side / pt["solver"]["grid"][0]), MIN_POINTS_PER_SIGMA
        else:
            x, limit = pt["h_max"] / sd, RESOLUTION_LIMIT
        rot = ROTATION_LIMIT.get(pt["solver"].get("degree", 2), limit) if pt["backend"] == "fem" else limit
        rows.append({"scene": pt["scene"], "family": pt["family"], "backend": pt["backend"], "x": x, "limit": limit,
                     "rotation_limit": rot, "warned": x < limit if pt["backend"] == "spectral" else x > limit,
                     "rotation_warned": x < limit if pt["backend"] == "spectral" else x > rot, **pt["error"]})
    return rows


def resolution_figure(rows: list[dict], path: Path) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, backend, xlabel in ((axes[0], "spectral", "sigma'/dx (grid points per dipole width)"),
                                (axes[1], "fem", "h/sigma' (largest cell edge near the sphere)")):
        for k, (scene, family) in enumerate(sorted({(r["scene"], r["family"]) for r in rows if r["backend"] == backend})):
            sel = sorted((r for r in rows if r["family"] == family and r["scene"] == scene), key=lambda r: r["x"])
            for q, mk in (("V", "o-"), ("Omega", "s--")):
                ax.plot([r["x"] for r in sel], [r[q] for r in sel], mk, color=f"C{k}", ms=4,
                        label=f"{q}, {scene}, {family}")
        lim = next(r["limit"] for r in rows if r["backend"] == backend)
        ax.axvline(lim, color="k", ls=":", label="warning " + ("below" if backend == "spectral" else "above"))
        ax.axhline(1e-2, color="0.6", lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("relative error")
        ax.legend(fontsize=5)
    fig.suptitle("Under-resolved envelopes: error against resolution (data: benchmarks/accuracy_cost.py)", fontsize=9)
    save(fig, path)


def figure(rows: list[dict], path: Path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for r in rows:
        for c in r["runs"]:
            ax.plot(r["phi"], c["dt"], "x" if c["unstable"] else "o", color="C3" if c["unstable"] else "C0", ms=5)
    phis = sorted({r["phi"] for r in rows})
    est = [np.mean([r["estimate"] for r in rows if r["phi"] == p]) for p in phis]
    ax.plot(phis, est, "k-", label="estimate with the FCM many-body mobility (what runs warn at)")
    pair = [np.mean([r["estimate_pair"] for r in rows if r["phi"] == p]) for p in phis]
    ax.plot(phis, pair, "k--", label="estimate with the FCM pair mobility (table 2-5)")
    iso = [np.mean([r["estimate_isolated"] for r in rows if r["phi"] == p]) for p in phis]
    ax.plot(phis, iso, "k:", label="with isolated-sphere mobilities (a lower bound)")
    ax.plot([], [], "o", color="C0", label="stable")
    ax.plot([], [], "x", color="C3", label="unstable (overlaps deepen or diverges)")
    ax.set_xlabel("volume fraction phi")
    ax.set_ylabel("AB4 time step dt (1/gamma)")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title("AB4 with the thesis barrier: stability limit against phi", fontsize=9)
    save(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--parts", nargs="*", default=["ab4", "contact", "dps", "resolution", "wall"],
                    choices=["ab4", "contact", "dps", "resolution", "wall"])
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    t0 = time.perf_counter()
    path = ROOT / "docs" / "data" / "stability.json"
    data = json.loads(path.read_text()) if path.exists() and not args.quick else {}
    phis, seeds, n, strain = ((0.2, 0.3), (1,), 40, 2.0) if args.quick else ((0.1, 0.2, 0.3, 0.4), (1, 2), 60, 3.0)
    if "ab4" in args.parts:
        data.update({"interval_ab4": STABILITY_INTERVAL[4], "n": n, "strain": strain,
                     "ab4": ab4_study(phis, n, seeds, strain)})
        figure(data["ab4"], ROOT / "docs" / "img" / "stability_ab4.png")
        for r in data["ab4"]:
            print(f"phi {r['phi']}: estimate {r['estimate']:.4f} (pair {r['estimate_pair']:.4f}, isolated "
                  f"{r['estimate_isolated']:.4f}), measured limit between {r['largest_stable']} and "
                  f"{r['smallest_unstable']} x estimate")
    if "contact" in args.parts:
        data["contact"] = contact_study()
        print(f"contact: min gap without barrier {data['contact']['none']['min_gap']:.3f}, with "
              f"{data['contact']['barrier']['min_gap']:.3f}")
    if "dps" in args.parts:
        st = (0.2, 1.0, 5.0) if args.quick else (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0)
        data["dps"] = dps_study((0.05,) if args.quick else (0.02, 0.05, 0.1), st, 4.0 if args.quick else 10.0)
        dps_figure(data["dps"], ROOT / "docs" / "img" / "stability_dps.png")
    if "wall" in args.parts:
        data["wall"] = wall_study((1.1, 2.0) if args.quick else (1.05, 1.1, 1.2, 1.35, 1.5, 1.75, 2.0, 3.0))
        wall_figure(data["wall"], ROOT / "docs" / "img" / "stability_wall.png")
    if "resolution" in args.parts:
        data["resolution"] = resolution_study()
        resolution_figure(data["resolution"], ROOT / "docs" / "img" / "stability_resolution.png")
    data.update({"command": "benchmarks/stability_study.py" + (" --quick" if args.quick else ""),
                 "machine": f"{platform.node()} ({platform.machine()}, 2 cores)", "date": time.strftime("%Y-%m-%d"),
                 "seconds_last_parts": time.perf_counter() - t0})
    if not args.quick:
        path.write_text(json.dumps(data, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
