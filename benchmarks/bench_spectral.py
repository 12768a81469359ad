"""Cost of a spectral FCM solve against the bare FFTs it needs, kernel by kernel and as a user's run sees it.

Scene (thesis section 2-2): 4000 spheres on a 128^3 grid with sigma = 1.5 dx, i.e.
a = 1.5 sqrt(pi) dx, in a cube of 128 dx: volume fraction 0.15, the thesis's "4000 particles at
15%".  One solve = spread F and G (eq 2-9), 3 forward real FFTs, the Stokes projection, 3 inverse
real FFTs, filter V, Omega, E (eqs 2-11, 2-13, 2-14).  The yardstick is the bare FFTs
(scipy.fft.rfftn + irfftn of the same (3, n, n, n) array, same worker count), which the backend
times itself at construction (``SpectralBackend.bare_fft_s``).

Tables:
  1. phases of one solve at 1 and 2 workers: a first solve (F and G, stencils built) and a
     rigidity-iteration product (G only, stencils cached), and their ratio to the bare FFTs,
     with the compiled kernels (fcmfem/native/spectral_simd.c) and the numba ones;
  2. the accuracy each truncation costs: max |error| of V, Omega, E over the particles relative
     to the RMS of the quantity, against a 9-sigma reference solve of the same scene (random F
     and G), for monopole truncations 6 (default), 5, 4 sigma and dipole balls of 6, 6.5, 7 sigma';
  3. spreading and filtering time against N on the same grid (linear: flat time per particle);
  2b. the total error of the default and of cheaper truncations against converged FCM (a grid
     twice as fine, 8 sigma): the grid's own error is in it;
  4. a user's run: ``fcmfem run benchmarks/spectral_cost.toml`` (a sheared random suspension,
     phi = 0.15, rigidity iteration) in a subprocess at NUMBA_NUM_THREADS = 1 and 2, reading
     timing.solve_s / solver.solves and the backend's phases and bare-FFT time from results.json.
     Each worker count runs three times with the default rigidity products (adaptive: cut
     envelopes and single-precision transforms where the iteration's inexact products allow,
     ``spectral.SpectralBackend``) and three times with exact ones, alternating;
  5. the floor: the FMA instructions of spreading and filtering at this CPU's peak rate
     (benchmarks/fma_rate.c) plus the measured FFTs and projection, against the bare FFTs;
  6. the answers of the user's run with adaptive and with exact products against the same run
     converged to a tolerance of 1e-10 with exact products;
  7. the transforms fused into the compiled kernels (``native/column_fft.h``, ``plane_fft.h``):
     the column transforms alone against pocketfft's z pass on the same float32 grid, a
     single-precision FFT pair with each, the plane stages against pocketfft's x-y passes with
     the projection, the fused solve's own transforms alone, and a G-only product of the user's
     kind fused with the plane stages, fused without them and not fused, alternating; (c) the
     user's median adaptive solve (table 4) over the fused solve's own transforms.

Every kernel time is the smallest of several repeats (the machine is shared; the minimum is the
least disturbed); the user's run is one run, as a user would see it.  Writes
docs/data/spectral_cost.json and docs/img/spectral_cost.png (``--quick``: both under --out).  Expected run time ~1 min
(``--quick``: 64^3, 500 particles, ~25 s).

Run:  .venv/bin/python benchmarks/bench_spectral.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fcmfem import defaults, spectral_kernels, spectral_native  # noqa: E402
from fcmfem.spectral import SpectralBackend  # noqa: E402
from fcmfem.spectral_fft import xy_into  # noqa: E402

SIGMA_OVER_DX = 1.5
TRUNCATIONS = ((6.0, None), (5.0, None), (4.0, None), (6.0, 6.0), (6.0, 6.5), (6.0, 7.0))
REFERENCE_TRUNCATION = 9.0
WORKERS = (1, 2)
PHASES = ("stencils", "spread", "forward_fft", "project", "inverse_fft", "filter", "other")
SCENE = ROOT / "benchmarks" / "spectral_cost.toml"


def scene(n_grid: int, count: int, seed: int = 0):
    """Box side, radius and random (positions, forces, dipoles) for count spheres, sigma = 1.5 dx."""
    rng = np.random.default_rng(seed)
    side = float(n_grid)  # dx = 1
    radius = SIGMA_OVER_DX * math.sqrt(math.pi)
    pos = rng.uniform(0.0, side, (count, 3))
    return side, radius, pos, rng.normal(size=(count, 3)), rng.normal(size=(count, 3, 3))


def max_error(a: np.ndarray, ref: np.ndarray, scale: np.ndarray | None = None) -> float:
    """max |a - ref| over particles relative to the RMS of scale (default: of ref)."""
    return float(np.abs(a - ref).max() / np.sqrt(np.mean((ref if scale is None else scale) ** 2)))


def moment_errors(m, ref) -> list[float]:
    """``max_error`` of V, Omega and E."""
    return [max_error(a, b) for a, b in ((m.velocity, ref.velocity), (m.angular_velocity, ref.angular_velocity),
                                         (m.strain, ref.strain))]


def min_phases(be: SpectralBackend, repeats: int, solve) -> dict[str, float]:
    """Per-phase minima over ``repeats`` calls of solve(); 'total' is their sum (the undisturbed solve)."""
    best: dict[str, float] = {}
    for _ in range(repeats):
        solve()
        for key, value in be.timings.as_dict().items():
            best[key] = min(best.get(key, math.inf), value)
    best["total"] = sum(best[k] for k in PHASES)
    return best


def phase_table(n_grid: int, count: int, repeats: int) -> list[dict]:
    """Phases of a first solve (F + G, stencils built) and of a cached G-only product, per worker
    count, with the compiled kernels (``spectral_native``) and the numba ones side by side."""
    side, radius, pos, force, dipole = scene(n_grid, count)
    radii = np.full(count, radius)
    print(f"\n1. one solve, {count} particles, {n_grid}^3 grid, truncation {defaults.TRUNCATION:.0f} sigma")
    print(f"{'kernels':>7} {'workers':>7} {'solve':>9} " + " ".join(f"{k:>8}" for k in PHASES)
          + f" {'total':>8} {'bare_fft':>8} {'ratio':>6}")
    rows = []
    for native, workers in [(n, w) for n in (True, False) for w in WORKERS]:
        be = SpectralBackend([side] * 3, 1.0, (n_grid,) * 3, workers=workers, native=native)
        kernels = be.report()["kernels"]

        moved = [pos, pos + 1e-9]  # alternating configurations: every solve rebuilds its stencils

        def first():
            moved.reverse()
            be.solve(moved[0], radii, force, dipole)

        for label, fn in (("F+G new", first), ("G cached", lambda: be.solve(pos, radii, None, dipole))):
            best = min_phases(be, repeats, fn)
            ratio = best["total"] / be.bare_fft_s
            print(f"{kernels:>7} {workers:>7} {label:>9} " + " ".join(f"{best[k]:>8.4f}" for k in PHASES)
                  + f" {best['total']:>8.4f} {be.bare_fft_s:>8.4f} {ratio:>6.2f}")
            rows.append({"kernels": kernels, "workers": workers, "solve": label, "phases_s": best,
                         "bare_fft_s": be.bare_fft_s, "ratio": ratio})
    return rows


def accuracy_table(n_grid: int, count: int, repeats: int) -> list[dict]:
    """Truncation error and cost of each cutoff against a REFERENCE_TRUNCATION solve of the same scene."""
    side, radius, pos, force, dipole = scene(n_grid, count)
    radii = np.full(count, radius)
    ref = SpectralBackend([side] * 3, 1.0, (n_grid,) * 3, truncation=REFERENCE_TRUNCATION, workers=2).solve(
        pos, radii, force, dipole)
    print(f"\n2. truncation error (max over particles / RMS), reference {REFERENCE_TRUNCATION:.0f} sigma; "
          "stencil points per particle; spread + filter of a cached G-only solve, 2 workers")
    print(f"{'trunc':>6} {'dipole':>7} {'mass_out':>9} {'V':>9} {'Omega':>9} {'E':>9} {'points':>7} {'dip_pts':>7} {'s+f_s':>7}")
    rows = []
    for trunc, dip in TRUNCATIONS:
        be = SpectralBackend([side] * 3, 1.0, (n_grid,) * 3, truncation=trunc, dipole_truncation=dip, workers=2)
        m = be.solve(pos, radii, force, dipole)
        best = min_phases(be, repeats, lambda: be.solve(pos, radii, None, dipole))
        st = be.stencils_for(pos, radii)
        mass_out = math.erfc(trunc / math.sqrt(2.0)) + math.sqrt(2.0 / math.pi) * trunc * math.exp(-0.5 * trunc**2)
        errs = moment_errors(m, ref)
        label = "-" if dip is None else f"{dip:.1f}'"
        print(f"{trunc:>6.1f} {label:>7} {mass_out:>9.1e} " + " ".join(f"{e:>9.1e}" for e in errs)
              + f" {st.points() / count:>7.0f} {st.dipole_points() / count:>7.0f} {best['spread'] + best['filter']:>7.4f}")
        rows.append({"truncation": trunc, "dipole_truncation": dip, "mass_out": mass_out, "error_V": errs[0],
                     "error_Omega": errs[1], "error_E": errs[2], "points_per_particle": st.points() / count,
                     "dipole_points_per_particle": st.dipole_points() / count,
                     "spread_filter_s": best["spread"] + best["filter"]})
    return rows


def linearity_table(n_grid: int, counts: list[int], repeats: int) -> list[dict]:
    """Spreading and filtering time of a G-only solve against N on a fixed grid, 1 worker."""
    print(f"\n3. spreading / filtering against N ({n_grid}^3 grid, truncation {defaults.TRUNCATION:.0f} sigma, 1 worker)")
    print(f"{'N':>6} {'spread_s':>9} {'filter_s':>9} {'spread_us/N':>12} {'filter_us/N':>12}")
    rows = []
    for count in counts:
        side, radius, pos, _, dipole = scene(n_grid, count, seed=count)
        be = SpectralBackend([side] * 3, 1.0, (n_grid,) * 3, workers=1)
        best = min_phases(be, repeats, lambda: be.solve(pos, np.full(count, radius), None, dipole))
        t_s, t_f = best["spread"], best["filter"]
        print(f"{count:>6} {t_s:>9.4f} {t_f:>9.4f} {1e6 * t_s / count:>12.1f} {1e6 * t_f / count:>12.1f}")
        rows.append({"count": count, "spread_s": t_s, "filter_s": t_f})
    return rows


#: User's runs per worker count and products setting with the compiled kernels (the VM's speed
#: drifts by +-30% between runs, so one run is not a measurement); one more with the numba kernels.
USER_RUNS = 3
#: The rigidity products exact (every solve at the scene's truncation, in double precision).
EXACT_PRODUCTS = ["--set", "solver.adaptive_truncation=false", "--set", "solver.adaptive_precision=false"]
#: Table 6's reference: the same run converged far below its tolerance, with exact products.
TIGHT_RTOL = 1e-10


def run_scene(cmd_base: list[str], out: Path, workers: int, native: bool = True, extra: list[str] = ()) -> dict:
    """One ``fcmfem run`` in a subprocess at NUMBA_NUM_THREADS = workers; its results.json."""
    env = dict(os.environ, NUMBA_NUM_THREADS=str(workers), FCMFEM_NATIVE="1" if native else "0")
    subprocess.run(cmd_base + list(extra) + ["--out", str(out)], check=True, env=env)
    return json.loads((out / "results.json").read_text())


def user_runs(n_grid: int, out_root: Path) -> list[dict]:
    """``fcmfem run`` of the sheared suspension at each worker count; the timings its results.json reports.

    Per worker count, USER_RUNS runs with the default (adaptive) rigidity products and USER_RUNS
    with exact ones, alternating, and one with FCMFEM_NATIVE=0; each ratio comes from its own
    run (its solves against its own bare-FFT timing)."""
    cmd_base = user_command(n_grid)
    print(f"\n4. a user's run: {' '.join(cmd_base[1:])} --out {out_root}/w<workers>..., NUMBA_NUM_THREADS = workers")
    print(f"{'kernels':>7} {'products':>8} {'workers':>7} {'N':>5} {'solves':>6} {'solve_s':>8} {'per_solve':>9} "
          f"{'backend':>8} {'bare_fft':>8} {'user_ratio':>10} {'own_fft_ratio':>13}  truncations / precisions")
    rows = []
    plan = [(w, "adaptive" if k % 2 == 0 else "exact", True, k) for w in WORKERS for k in range(2 * USER_RUNS)]
    plan += [(w, "adaptive", False, 0) for w in WORKERS]
    for workers, products, native, run in plan:
        out = out_root / f"w{workers}-{'native' if native else 'numba'}-{products}{run}"
        res = run_scene(cmd_base, out, workers, native, EXACT_PRODUCTS if products == "exact" else [])
        solver, timing = res["solver"], res["timing"]
        per_solve = timing["solve_s"] / solver["solves"]
        mean = solver["mean_timings_s"]
        row = {"kernels": solver["kernels"], "products": products, "workers": workers, "particles": len(res["radii"]),
               "solves": solver["solves"], "rigidity_iterations": solver["rigidity_iterations"],
               "solve_s": timing["solve_s"], "per_solve_s": per_solve, "backend_mean_s": mean["total"],
               "mean_timings_s": mean, "bare_fft_s": solver["bare_fft_s"],
               "user_ratio": per_solve / solver["bare_fft_s"], "backend_ratio": solver["solve_over_bare_fft"],
               "own_fft_ratio": per_solve / (mean["forward_fft"] + mean["inverse_fft"]),
               "truncation_solves": solver["truncation_solves"], "precision_solves": solver["precision_solves"],
               "fused_xy": bool(solver.get("fused_xy_transforms")), "out": str(out)}
        levels = " ".join(f"{k}:{v}" for k, v in row["truncation_solves"].items())
        print(f"{row['kernels']:>7} {products:>8} {workers:>7} {row['particles']:>5} {row['solves']:>6} "
              f"{row['solve_s']:>8.3f} {per_solve:>9.4f} {row['backend_mean_s']:>8.4f} {row['bare_fft_s']:>8.4f} "
              f"{row['user_ratio']:>10.2f} {row['own_fft_ratio']:>13.2f}  {levels} / "
              + " ".join(f"{k}:{v}" for k, v in row["precision_solves"].items() if v))
        rows.append(row)
    return rows


def user_command(n_grid: int) -> list[str]:
    """The ``fcmfem run`` command of the user's scene (on an n_grid^3 grid of the same resolution)."""
    exe = ROOT / ".venv" / "bin" / "fcmfem"
    cmd = [str(exe) if exe.exists() else "fcmfem", "run", str(SCENE), "-q", "--overwrite"]
    if n_grid != 128:
        cmd += ["--set", f"domain.size=[{n_grid}.0,{n_grid}.0,{n_grid}.0]", "--set", f"solver.grid=[{n_grid},{n_grid},{n_grid}]"]
    return cmd


def products_accuracy(n_grid: int, runs: list[dict], out_root: Path) -> list[dict]:
    """Table 6: the user's runs' answers against the same run converged to TIGHT_RTOL with exact products.

    Errors: max over particles of |V - V_ref| over the RMS of the disturbance velocity, likewise
    Omega and the stresslets; the first adaptive and the first exact run at 2 workers.
    """
    ref = run_scene(user_command(n_grid), out_root / "tight", 2, True,
                    EXACT_PRODUCTS + ["--set", f"solver.rigidity_rtol={TIGHT_RTOL}"])
    pos = np.array(ref["positions"])
    v_ref, w_ref, s_ref = (np.array(ref[k]) for k in ("velocity", "angular_velocity", "stresslet"))
    rate = tomllib.loads(SCENE.read_text())["domain"]["shear_rate"]
    dist = v_ref.copy()  # the disturbance: less the imposed shear about the mid-plane (the box is n_grid dx)
    dist[:, 0] -= rate * (pos[:, 1] - 0.5 * n_grid)
    print(f"\n6. the user's answers against the run converged to rtol {TIGHT_RTOL} with exact products "
          f"({ref['solver']['rigidity_iterations']} iterations): max error / RMS")
    print(f"{'products':>8} {'iterations':>10} {'V':>9} {'Omega':>9} {'S':>9}")
    rows = []
    for products in ("adaptive", "exact"):
        run = next(r for r in runs if r["workers"] == 2 and r["products"] == products and r["kernels"] == "native")
        res = json.loads((Path(run["out"]) / "results.json").read_text())
        err = {name: max_error(np.array(res[key]), ref_val, scale)
               for name, key, ref_val, scale in (("V", "velocity", v_ref, dist), ("Omega", "angular_velocity", w_ref, None),
                                                 ("S", "stresslet", s_ref, None))}
        rows.append({"products": products, "iterations": res["solver"]["rigidity_iterations"], **err})
        print(f"{products:>8} {rows[-1]['iterations']:>10} {err['V']:>9.2e} {err['Omega']:>9.2e} {err['S']:>9.2e}")
    return rows


def min_seconds(fn, repeats: int) -> float:
    """Smallest wall time of repeats calls of fn()."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def fused_table(n_grid: int, count: int, repeats: int) -> dict | None:
    """Table 7: where the fused transforms' saving comes from.

    (a) The transforms alone on a (3, n, n, n) float32 grid: pocketfft's z pass (scipy's binding)
    and the column transforms, each reading and writing the whole grid; a single-precision FFT
    pair (3 rfftn + 3 irfftn) by pocketfft and by pocketfft's x-y passes with the column z pass;
    pocketfft's x-y passes both ways with the numba projection between them, against the plane
    stages (``native/plane_fft.h``) doing the same; and the fused solve's transforms and
    projection alone (column z, plane stages, column z back).
    (b) A G-only product asked for 1e-2 (single precision, float sums, 4 sigma) of the scene: fused
    with the plane stages, fused with pocketfft's x-y passes, and not fused, alternating: phases,
    minimum over repeats.
    """
    if not spectral_native.fused_supported(n_grid):
        print("\n7. fused z transforms: not supported by this build (AVX2) or grid, skipped")
        return None
    from scipy.fft._pocketfft import pypocketfft as pocket

    nh = n_grid // 2 + 1
    x = np.random.default_rng(0).standard_normal((3, n_grid, n_grid, n_grid)).astype(np.float32)
    xh = np.zeros((3, n_grid, n_grid, nh), np.complex64)
    cols, spec = x.reshape(-1, n_grid), xh.reshape(-1, nh)
    k = SpectralBackend([float(n_grid)] * 3, 1.0, (n_grid,) * 3, time_fft=False).projection_wavenumbers(True)
    planes = spectral_native.plane_supported(n_grid, n_grid)

    def pocket_xy_project():
        xy_into(xh, xh, True, w)
        spectral_kernels.project(xh, *k)
        xy_into(xh, xh, False, w)

    def plane_stages():
        for stage in spectral_native.PLANE_STAGES:
            spectral_native.plane_fft(xh, stage, k, w)

    def own_pair():
        spectral_native.column_fft(cols, spec, False, w)
        plane_stages()
        spectral_native.column_fft(cols, spec, True, w)

    print(f"\n7. fused transforms, {n_grid}^3 float32 grid, min of {3 * repeats}: (a) the transforms alone")
    print(f"{'workers':>7} {'pocket_z_fwd':>12} {'column_z_fwd':>12} {'pocket_z_inv':>12} {'column_z_inv':>12} "
          f"{'pair_pocket':>11} {'pair_xy+col':>11} {'xy+proj_pkt':>11} {'plane_stages':>12} {'own_pair':>9}")
    alone = []
    for w in WORKERS:
        numba.set_num_threads(min(w, numba.config.NUMBA_NUM_THREADS))
        t = {
            "pocketfft_z_forward_s": lambda: pocket.r2c(x, (3,), True, 0, xh, w),
            "column_z_forward_s": lambda: spectral_native.column_fft(cols, spec, False, w),
            "pocketfft_z_inverse_s": lambda: pocket.c2r(xh, (3,), n_grid, False, 0, x, w),
            "column_z_inverse_s": lambda: spectral_native.column_fft(cols, spec, True, w),
            "pair_pocketfft_s": lambda: (pocket.r2c(x, (1, 2, 3), True, 0, xh, w),
                                         pocket.c2r(xh, (1, 2, 3), n_grid, False, 2, x, w)),
            "pair_xy_column_s": lambda: (spectral_native.column_fft(cols, spec, False, w),
                                         xy_into(xh, xh, True, w), xy_into(xh, xh, False, w),
                                         spectral_native.column_fft(cols, spec, True, w)),
            "xy_project_pocketfft_s": pocket_xy_project,
        }
        if planes:
            t.update(plane_stages_s=plane_stages, pair_own_s=own_pair)
        row = {"workers": w, **{key: min_seconds(fn, 3 * repeats) for key, fn in t.items()}}
        alone.append(row)
        print(f"{w:>7} " + " ".join(f"{row[key]:>12.4f}" for key in list(t)[:4])
              + f" {row['pair_pocketfft_s']:>11.4f} {row['pair_xy_column_s']:>11.4f}"
              + f" {row['xy_project_pocketfft_s']:>11.4f}"
              + (f" {row['plane_stages_s']:>12.4f} {row['pair_own_s']:>9.4f}" if planes else ""))
    side, radius, pos, _, dipole = scene(n_grid, count)
    radii = np.full(count, radius)
    print("(b) a G-only product asked for 1e-2: fused with the plane stages, fused with pocketfft's x-y passes,"
          " not fused (phases, min over repeats; with the plane stages the projection phase holds the x passes)")
    print(f"{'workers':>7} {'fused':>5} {'planes':>6} " + " ".join(f"{key:>8}" for key in PHASES) + f" {'total':>8}")
    variants = [(True, True)] * planes + [(True, False), (False, False)]
    products = []
    for w in WORKERS:
        bes = {}
        for fused, xy in variants:
            be = SpectralBackend([side] * 3, 1.0, (n_grid,) * 3, workers=w, time_fft=False)
            be.fused, be.fused_xy = fused, xy
            be.solve(pos, radii, None, dipole, rtol=1e-2)  # stencils and their level built
            bes[fused, xy] = be
        best = {v: {} for v in variants}
        for _ in range(repeats):
            for v, be in bes.items():
                be.solve(pos, radii, None, dipole, rtol=1e-2)
                for key, value in be.timings.as_dict().items():
                    best[v][key] = min(best[v].get(key, math.inf), value)
        for v in variants:
            b = best[v]
            b["total"] = sum(b[key] for key in PHASES)
            print(f"{w:>7} {'yes' if v[0] else 'no':>5} {'yes' if v[1] else 'no':>6} "
                  + " ".join(f"{b[key]:>8.4f}" for key in PHASES) + f" {b['total']:>8.4f}")
            products.append({"workers": w, "fused": v[0], "planes": v[1], "phases_s": b,
                             "precision_solves": dict(bes[v].precision_solves)})
    return {"alone": alone, "products": products}


REFERENCE_GRID_FACTOR = 2  # table 2b: the converged reference is this much finer per axis
GRID_ERROR_CASES = ((6.0, None), (6.0, 6.5), (6.0, 7.0), (5.5, None))


def grid_error_table(n_grid: int, count: int) -> list[dict]:
    """Total error of each truncation against converged FCM: a grid twice as fine, 8 sigma.

    Table 2 compares truncations on one grid; here the grid's own error is in too, which for
    Omega and E at sigma = 1.5 dx is larger than any truncation's.
    """
    side, radius, pos, force, dipole = scene(n_grid, count)
    radii = np.full(count, radius)
    fine = REFERENCE_GRID_FACTOR * n_grid
    ref = SpectralBackend([side] * 3, 1.0, (fine,) * 3, truncation=8.0, workers=2, time_fft=False).solve(
        pos, radii, force, dipole)
    print(f"\n2b. total error against converged FCM ({fine}^3, 8 sigma): max over particles / RMS")
    print(f"{'trunc':>6} {'dipole':>7} {'V':>9} {'Omega':>9} {'E':>9}")
    rows = []
    for trunc, dip in GRID_ERROR_CASES:
        m = SpectralBackend([side] * 3, 1.0, (n_grid,) * 3, truncation=trunc, dipole_truncation=dip, workers=2,
                            time_fft=False).solve(pos, radii, force, dipole)
        errs = moment_errors(m, ref)
        label = "-" if dip is None else f"{dip:.1f}'"
        print(f"{trunc:>6.1f} {label:>7} " + " ".join(f"{e:>9.1e}" for e in errs))
        rows.append({"truncation": trunc, "dipole_truncation": dip, "error_V": errs[0], "error_Omega": errs[1],
                     "error_E": errs[2]})
    return rows


#: FMA instructions (4 doubles) per 4-point block: the G-only spread adds b ezd + c ezz to 3
#: components (6), the filter sums u ezm, u ezd, u ezz for 3 components (9).
SPREAD_G_FMA, FILTER_FMA = 6, 9


def own_transforms_yardstick(runs: list[dict], fused: dict | None) -> list[dict]:
    """Table 7c: the user's adaptive solve (median run, table 4) over the fused solve's own transforms
    and projection alone (table 7a, ``pair_own_s``): what spreading, filtering, stencils and the
    rest add to the fastest transforms the package has, where the issue's yardstick is pocketfft's
    double-precision FFTs."""
    if not fused or "pair_own_s" not in fused["alone"][0]:
        return []
    print("(c) the user's adaptive solve (median of its runs, table 4) over the fused transforms and projection alone")
    print(f"{'workers':>7} {'per_solve':>9} {'own_pair':>9} {'ratio':>6}")
    rows = []
    for alone in fused["alone"]:
        w = alone["workers"]
        per = sorted(r["per_solve_s"] for r in runs if r["workers"] == w and r["kernels"] == "native"
                     and r["products"] == "adaptive")
        if not per:
            continue
        median = per[len(per) // 2]
        rows.append({"workers": w, "median_per_solve_s": median, "pair_own_s": alone["pair_own_s"],
                     "ratio": median / alone["pair_own_s"]})
        print(f"{w:>7} {median:>9.4f} {alone['pair_own_s']:>9.4f} {rows[-1]['ratio']:>6.2f}")
    return rows


def floor_table(phases: list[dict], points: float, out_dir: Path) -> dict | None:
    """The least a G-only product can cost here: its FFTs and projection as measured, plus the
    FMAs of spreading and filtering at this CPU's peak rate (``fma_rate.c``), over the bare FFTs."""
    cc = shutil.which(os.environ.get("CC", "cc"))
    if cc is None:
        print("\n5. floor: no C compiler, skipped")
        return None
    exe = out_dir / "fma_rate"
    out_dir.mkdir(parents=True, exist_ok=True)
    subprocess.run([cc, "-O2", "-march=native", str(ROOT / "benchmarks" / "fma_rate.c"), "-o", str(exe)], check=True)
    rate = float(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()[0])
    instr = points / 4.0 * (SPREAD_G_FMA + FILTER_FMA)
    print(f"\n5. floor of a G-only product: FMA rate {rate / 1e9:.2f} G instr/s per core; spreading + filtering "
          f"{points:.3g} points = {instr:.3g} FMA instructions per solve")
    print(f"{'workers':>7} {'fma_s':>7} {'kernels_s':>9} {'of_peak':>7} {'fft+proj':>8} {'bare_fft':>8} {'floor':>6} {'measured':>8}")
    rows = []
    for workers in WORKERS:
        ph = next(r for r in phases if r["kernels"] == "native" and r["workers"] == workers and r["solve"] == "G cached")
        b = ph["phases_s"]
        fma_s = instr / (rate * workers)
        kern = b["spread"] + b["filter"]
        fixed = b["forward_fft"] + b["inverse_fft"] + b["project"]
        floor = (fixed + fma_s) / ph["bare_fft_s"]
        print(f"{workers:>7} {fma_s:>7.4f} {kern:>9.4f} {fma_s / kern:>7.0%} {fixed:>8.4f} {ph['bare_fft_s']:>8.4f} "
              f"{floor:>6.2f} {ph['ratio']:>8.2f}")
        rows.append({"workers": workers, "fma_s": fma_s, "kernels_s": kern, "fraction_of_peak": fma_s / kern,
                     "fft_project_s": fixed, "bare_fft_s": ph["bare_fft_s"], "floor_ratio": floor,
                     "measured_ratio": ph["ratio"]})
    return {"fma_instructions_per_s": rate, "points": points, "fma_instructions": instr, "rows": rows}


def median_runs(runs: list[dict]) -> list[dict]:
    """Per worker count, the compiled-kernel run with the default (adaptive) products of median user ratio."""
    out = []
    for workers in WORKERS:
        mine = sorted((r for r in runs if r["workers"] == workers and r["kernels"] == "native"
                       and r.get("products", "adaptive") == "adaptive"),
                      key=lambda r: r["user_ratio"])
        if mine:
            out.append(mine[len(mine) // 2])
    return out


#: What the phases of a solve with fused z and x-y transforms hold.
FUSED_PHASE_LABELS = {"spread": "spread + z FFTs", "forward_fft": "y FFTs", "project": "x FFTs, projection, x FFTs",
                      "inverse_fft": "inverse y FFTs", "filter": "inverse z FFTs + filter"}


def chart(runs: list[dict], path: Path) -> None:
    """Mean phases of a user's solve (median run), stacked per worker count, with the bare FFTs beside."""
    runs = median_runs(runs)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.4, 3.6))
    x = np.arange(len(runs))
    bottom = np.zeros(len(runs))
    colours = plt.get_cmap("tab10").colors
    # a fused solve's phases hold other transforms than their names say (docs/spectral.md)
    labels = FUSED_PHASE_LABELS if all(r.get("fused_xy") for r in runs) else {}
    for k, phase in enumerate(PHASES):
        vals = np.array([r["mean_timings_s"][phase] for r in runs])
        ax.bar(x - 0.18, vals, 0.34, bottom=bottom, label=labels.get(phase, phase), color=colours[k])
        bottom += vals
    outside = np.array([r["per_solve_s"] - r["backend_mean_s"] for r in runs])
    ax.bar(x - 0.18, np.maximum(outside, 0.0), 0.34, bottom=bottom, label="outside the backend", color="0.8")
    ax.bar(x + 0.18, [r["bare_fft_s"] for r in runs], 0.34, color="k", label="bare FFTs (pocketfft, double)")
    for xi, r in zip(x, runs):
        ax.text(xi - 0.18, r["per_solve_s"], f"{r['user_ratio']:.2f}x", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, [f"{r['workers']} worker{'s' if r['workers'] > 1 else ''}" for r in runs])
    ax.set_ylabel("seconds per solve")
    ax.set_title(f"fcmfem run: {runs[0]['particles']} spheres, rigidity iteration (median run)", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="64^3 grid, 500 particles")
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "bench-spectral", help="folder of the user's runs")
    args = parser.parse_args()
    n_grid, count = (64, 500) if args.quick else (128, 4000)
    repeats = args.repeats or (3 if args.quick else 5)
    side, radius, _, _, _ = scene(n_grid, count)
    phi = count * 4.0 / 3.0 * math.pi * radius**3 / side**3
    command = "benchmarks/bench_spectral.py " + " ".join(sys.argv[1:])
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, numba {numba.__version__}"
    print(f"spectral FCM benchmark: {command}\nmachine: {machine}\n"
          f"a = {radius:.3f} dx (sigma = {SIGMA_OVER_DX} dx), phi = {phi:.3f}, workers {WORKERS}")
    SpectralBackend([side] * 3, 1.0, (16,) * 3).solve(np.zeros((1, 3)), [radius], np.ones((1, 3)), np.ones((1, 3, 3)))
    t0 = time.perf_counter()
    data = {
        "command": command, "machine": machine, "grid": n_grid, "particles": count, "phi": phi,
        "phases": phase_table(n_grid, count, repeats),
        "accuracy": accuracy_table(n_grid, count, repeats),
        "grid_error": grid_error_table(n_grid, count),
        "linearity": linearity_table(n_grid, [count // 8, count // 4, count // 2, count], repeats),
        "user_runs": user_runs(n_grid, args.out),
    }
    data["products_accuracy"] = products_accuracy(n_grid, data["user_runs"], args.out)
    data["fused"] = fused_table(n_grid, count, repeats)
    data["own_transforms"] = own_transforms_yardstick(data["user_runs"], data["fused"])
    default = next(r for r in data["accuracy"] if r["truncation"] == defaults.TRUNCATION and r["dipole_truncation"] is None)
    data["floor"] = floor_table(data["phases"], default["points_per_particle"] * count, args.out)
    print(f"\nbenchmark wall time {time.perf_counter() - t0:.0f} s")
    # the docs carry the full size only; --quick writes next to its runs
    data_path = args.out / "spectral_cost.json" if args.quick else ROOT / "docs" / "data" / "spectral_cost.json"
    image_path = args.out / "spectral_cost.png" if args.quick else ROOT / "docs" / "img" / "spectral_cost.png"
    data_path.parent.mkdir(parents=True, exist_ok=True)
    data_path.write_text(json.dumps(data, indent=1) + "\n")
    chart(data["user_runs"], image_path)
    print(f"wrote {data_path} and {image_path}")


if __name__ == "__main__":
    main()
