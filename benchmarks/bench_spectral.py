"""Cost of one spectral FCM solve against the bare FFTs it needs, at the thesis's scale.

Scene (thesis section 2-2): 4000 spheres on a 128^3 grid with sigma = 1.5 dx, i.e.
a = 1.5 sqrt(pi) dx, in a cube of 128 dx: volume fraction 0.15, the thesis's "4000 particles at
15%".  One solve = spread F and G (eq 2-9), 3 forward real FFTs, the Stokes projection, 3 inverse
real FFTs, filter V, Omega, E (eqs 2-11, 2-13, 2-14).  The target is a solve within 2x the bare
FFTs (scipy.fft.rfftn + irfftn of the same (3, n, n, n) array, same worker count) measured in
the same run.  Positions are uniform random (overlaps do not change the cost).

Tables:
  1. phases of one solve and the ratio to the bare FFTs, for envelope truncations 6 (default),
     5 and 4 sigma;
  2. the accuracy each truncation costs: max |error| of V, Omega, E over the particles relative to
     the RMS of the quantity, against a 9-sigma reference solve of the same scene;
  3. spreading and filtering time against N on the same grid (linear: flat time per particle).

Every time is the smallest of several repeats (the machine is shared; the minimum is the least
disturbed).  Expected run time ~1.5 min (``--quick``: 64^3, 500 particles, ~15 s).

Run:  /usr/bin/python3 benchmarks/bench_spectral.py [--quick] [--workers 2]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numba
import numpy as np
import scipy.fft

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fcmfem import defaults, forcing  # noqa: E402
from fcmfem.spectral import SpectralBackend  # noqa: E402

SIGMA_OVER_DX = 1.5
TRUNCATIONS = (6.0, 5.0, 4.0)
REFERENCE_TRUNCATION = 9.0


def best_time(fn, repeats: int) -> float:
    """Smallest wall time of ``repeats`` calls."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def scene(n_grid: int, count: int, seed: int = 0):
    """Box side, radius and random (positions, forces, dipoles) for count spheres, sigma = 1.5 dx."""
    rng = np.random.default_rng(seed)
    side = float(n_grid)  # dx = 1
    radius = SIGMA_OVER_DX * math.sqrt(math.pi)
    pos = rng.uniform(0.0, side, (count, 3))
    return side, radius, pos, rng.normal(size=(count, 3)), rng.normal(size=(count, 3, 3))


def bare_fft_time(n_grid: int, workers: int, repeats: int) -> float:
    """3 forward + 3 inverse real FFTs of n^3, as the solve calls them."""
    x = np.random.default_rng(1).normal(size=(3, n_grid, n_grid, n_grid))

    def pair():
        xh = scipy.fft.rfftn(x, axes=(1, 2, 3), workers=workers)
        scipy.fft.irfftn(xh, s=x.shape[1:], axes=(1, 2, 3), workers=workers)

    return best_time(pair, repeats)


def phase_table(n_grid: int, count: int, workers: int, repeats: int) -> dict[float, object]:
    """Per-phase minima of one monopole + dipole solve for each truncation; returns the moments."""
    side, radius, pos, force, dipole = scene(n_grid, count)
    t_fft = bare_fft_time(n_grid, workers, repeats)
    print(f"\n1. one solve, {count} particles, {n_grid}^3 grid, {workers} worker(s); bare FFTs {t_fft:.3f} s")
    print(f"{'trunc':>6} {'spread':>8} {'fwd_fft':>8} {'project':>8} {'inv_fft':>8} {'filter':>8} {'total':>8} {'ratio':>6}")
    moments = {}
    for trunc in TRUNCATIONS:
        be = SpectralBackend([side] * 3, 1.0, (n_grid,) * 3, truncation=trunc, workers=workers)
        best: dict[str, float] = {}
        for _ in range(repeats):
            moments[trunc] = be.solve(pos, np.full(count, radius), force, dipole)
            for key, value in be.report()["last_timings_s"].items():
                best[key] = min(best.get(key, math.inf), value)
        phases = ("spread", "forward_fft", "project", "inverse_fft", "filter")
        total = sum(best[k] for k in phases)  # sum of per-phase minima: the undisturbed solve
        print(f"{trunc:>6.1f} " + " ".join(f"{best[k]:>8.3f}" for k in phases) + f" {total:>8.3f} {total / t_fft:>6.2f}")
    return moments


def accuracy_table(n_grid: int, count: int, workers: int, moments: dict[float, object]) -> None:
    """Truncation error of each cutoff against a REFERENCE_TRUNCATION solve of the same scene."""
    side, radius, pos, force, dipole = scene(n_grid, count)
    be = SpectralBackend([side] * 3, 1.0, (n_grid,) * 3, truncation=REFERENCE_TRUNCATION, workers=workers)
    ref = be.solve(pos, np.full(count, radius), force, dipole)
    print(f"\n2. truncation error (max over particles / RMS), reference {REFERENCE_TRUNCATION:.0f} sigma;"
          " Gaussian mass beyond the cutoff for comparison")
    print(f"{'trunc':>6} {'mass_out':>9} {'V':>9} {'Omega':>9} {'E':>9}")
    for trunc, m in moments.items():
        mass_out = math.erfc(trunc / math.sqrt(2.0)) + math.sqrt(2.0 / math.pi) * trunc * math.exp(-0.5 * trunc**2)
        errs = [np.abs(a - b).max() / np.sqrt(np.mean(b**2))
                for a, b in ((m.velocity, ref.velocity), (m.angular_velocity, ref.angular_velocity), (m.strain, ref.strain))]
        print(f"{trunc:>6.1f} {mass_out:>9.1e} " + " ".join(f"{e:>9.1e}" for e in errs))


def linearity_table(n_grid: int, counts: list[int], workers: int, repeats: int) -> None:
    """Spreading and filtering time against N on a fixed grid."""
    print(f"\n3. spreading / filtering against N ({n_grid}^3 grid, truncation {defaults.TRUNCATION:.0f} sigma)")
    print(f"{'N':>6} {'spread_s':>9} {'filter_s':>9} {'spread_us/N':>12} {'filter_us/N':>12}")
    numba.set_num_threads(min(workers, numba.config.NUMBA_NUM_THREADS))
    for count in counts:
        side, radius, pos, force, dipole = scene(n_grid, count, seed=count)
        be = SpectralBackend([side] * 3, 1.0, (n_grid,) * 3, workers=workers)
        pos = be.wrap_positions(pos)
        pos = np.ascontiguousarray(pos[be.spatial_order(pos)])  # as solve() orders them
        env = forcing.Envelopes.from_radii(np.full(count, radius))
        gs = -dipole / env.sigma_dipole[:, None, None] ** 2
        t_s = best_time(lambda: be.spread_to_grid(pos, env, force, gs), repeats)
        u = be.force_density.copy()
        t_f = best_time(lambda: be.filter_grid(u, pos, env), repeats)
        print(f"{count:>6} {t_s:>9.3f} {t_f:>9.3f} {1e6 * t_s / count:>12.1f} {1e6 * t_f / count:>12.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="64^3 grid, 500 particles")
    parser.add_argument("--workers", type=int, default=2, help="FFT and numba threads")
    parser.add_argument("--repeats", type=int, default=None)
    args = parser.parse_args()
    n_grid, count = (64, 500) if args.quick else (128, 4000)
    repeats = args.repeats or (3 if args.quick else 5)
    side, radius, _, _, _ = scene(n_grid, count)
    phi = count * 4.0 / 3.0 * math.pi * radius**3 / side**3
    print(f"spectral FCM benchmark: a = {radius:.3f} dx (sigma = {SIGMA_OVER_DX} dx), phi = {phi:.3f}, "
          f"numba threads {min(args.workers, numba.config.NUMBA_NUM_THREADS)}")
    SpectralBackend([side] * 3, 1.0, (16,) * 3).solve(np.zeros((1, 3)), [radius], np.ones((1, 3)), np.ones((1, 3, 3)))  # compile
    moments = phase_table(n_grid, count, args.workers, repeats)
    accuracy_table(n_grid, count, args.workers, moments)
    linearity_table(n_grid, [count // 8, count // 4, count // 2, count], args.workers, repeats)


if __name__ == "__main__":
    main()
