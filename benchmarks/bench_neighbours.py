"""Cost of the cell-list neighbour search against N, and against the all-pairs search.

Spheres of radius a = 1 at a fixed volume fraction in a Lees-Edwards box with a non-trivial
offset (so the shifted rows across y = Ly are exercised), cutoff 2.2 a (the lubrication range
of the thesis, section 3-5).  Linear growth shows as a flat time / N column.  Positions are
uniform random points (overlapping spheres do not change the search cost); the last table
times ``random_positions`` at phi = 0.40.  Times are the best CPU time of a few repeats.

Run:  /usr/bin/python3 benchmarks/bench_neighbours.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fcmfem.particles import PeriodicBox, brute_force_pairs, neighbour_pairs  # noqa: E402
from fcmfem.placement import random_positions  # noqa: E402

PHI = 0.3
CUTOFF = 2.2


def box_for(n: int, phi: float = PHI) -> PeriodicBox:
    """Cubic box holding n unit spheres at volume fraction phi, offset at 0.37 Lx."""
    side = (n * 4.0 / 3.0 * math.pi / phi) ** (1.0 / 3.0)
    return PeriodicBox(size=np.full(3, side), shear_rate=1.0, offset=0.37 * side)


def best_time(fn, repeats: int) -> float:
    """Smallest CPU time of this process over repeats calls.

    CPU time rather than wall time: the machine is shared, and waiting for a core is not
    the search's cost (single-threaded code, so CPU time <= wall time).
    """
    best = math.inf
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sizes, fewer repeats")
    args = parser.parse_args()
    sizes = [1000, 2000, 4000, 8000] if args.quick else [1000, 2000, 4000, 8000, 16000, 32000]
    brute_sizes = [250, 500, 1000] if args.quick else [250, 500, 1000, 2000]
    repeats = 3 if args.quick else 5
    rng = np.random.default_rng(0)

    warm = box_for(200)
    neighbour_pairs(warm, rng.random((200, 3)) * warm.size, CUTOFF)  # numba compile / cache load

    print(f"neighbour_pairs, phi = {PHI}, cutoff = {CUTOFF} a, Lees-Edwards offset 0.37 Lx")
    print(f"{'N':>7} {'pairs':>9} {'time [ms]':>10} {'us / particle':>14} {'ratio to N0':>12}")
    per0 = None
    for n in sizes:
        box = box_for(n)
        pos = rng.random((n, 3)) * box.size
        t = best_time(lambda: neighbour_pairs(box, pos, CUTOFF), repeats)
        pairs = neighbour_pairs(box, pos, CUTOFF)[0].size
        per = t / n
        per0 = per0 or per
        print(f"{n:>7} {pairs:>9} {1e3 * t:>10.2f} {1e6 * per:>14.3f} {per / per0:>12.2f}")

    print("\ncell list against all pairs (brute_force_pairs)")
    print(f"{'N':>7} {'cell [ms]':>10} {'brute [ms]':>11} {'speedup':>8}")
    for n in brute_sizes:
        box = box_for(n)
        pos = rng.random((n, 3)) * box.size
        tc = best_time(lambda: neighbour_pairs(box, pos, CUTOFF), repeats)
        tb = best_time(lambda: brute_force_pairs(box, pos, CUTOFF), max(1, repeats // 2))
        print(f"{n:>7} {1e3 * tc:>10.2f} {1e3 * tb:>11.1f} {tb / tc:>8.0f}")

    print("\nrandom_positions at phi = 0.40 (RSA + growth with overlap relaxation)")
    print(f"{'N':>7} {'species':>12} {'time [s]':>9}")
    random_positions(box_for(50, 0.4), np.ones(50), seed=0)  # compile / cache load
    for n in [500] if args.quick else [500, 2000]:
        box = box_for(n, 0.40)
        mono = np.ones(n)
        t = best_time(lambda: random_positions(box, mono, seed=1), 1)
        print(f"{n:>7} {'mono':>12} {t:>9.2f}")
        # radius ratio 2, equal volume fractions: n_small = 8 n_large, same total volume
        n_large = int(round(n * 0.5 / 8.0))
        bidisperse = np.concatenate([np.full(n_large, 2.0), np.full(int(round(n * 0.5)), 1.0)])
        t = best_time(lambda: random_positions(box, bidisperse, seed=1), 1)
        print(f"{bidisperse.size:>7} {'a, 2a':>12} {t:>9.2f}")


if __name__ == "__main__":
    main()
