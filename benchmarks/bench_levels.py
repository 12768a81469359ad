"""Building the truncation levels of one configuration: the numba row table against the compiled one.

A rigidity iteration with adaptive products cuts its envelopes at up to four smaller truncations
per configuration (``spectral_stencils.Stencils.at``); each level is a new row table (the z ranges
of every window row inside the smaller ball and dipole ball).  The scene is that of
``bench_spectral.py`` (4000 spheres, 128^3, sigma = 1.5 dx, 6 sigma); per level of the ladder,
in the order an iteration visits them, the time of ``spectral_kernels.level_rows`` (numba) and of
``spectral_native.level_rows`` (C, ``native/stencil_rows.h``) into the same zeroed arrays, the two
alternating, minimum over repeats, at 1 and 2 threads; and whether the tables are equal bit for bit.

Run:  .venv/bin/python benchmarks/bench_levels.py [--repeats 5] [--quick]   (about 10 s)
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fcmfem import spectral_native  # noqa: E402
from fcmfem.spectral import TRUNCATION_LADDER  # noqa: E402
from fcmfem.spectral_stencils import build_stencils, numba_level_rows  # noqa: E402

log = logging.getLogger("bench_levels")

SIGMA_OVER_DX, GRID, COUNT = 1.5, 128, 4000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="2 repeats (make bench)")
    args = parser.parse_args()
    if args.quick:
        args.repeats = 2
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if not spectral_native.available():
        log.info("the compiled kernels are not available here: nothing to compare")
        return
    rng = np.random.default_rng(0)
    radius = SIGMA_OVER_DX * math.sqrt(math.pi)
    st = build_stencils(rng.uniform(0.0, GRID, (COUNT, 3)), np.full(COUNT, radius), np.full(3, float(GRID)),
                        (GRID,) * 3, 6.0, None)
    rows, span = np.zeros_like(st.rows), np.zeros_like(st.span)
    other = np.zeros_like(st.rows)
    log.info(f"level row tables, {COUNT} spheres on {GRID}^3 (sigma = {SIGMA_OVER_DX} dx), min of {args.repeats}")
    log.info(f"{'threads':>7} {'level':>5} {'numba_s':>8} {'C_s':>8} {'ratio':>6} equal")
    for threads in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
        numba.set_num_threads(threads)
        for level in TRUNCATION_LADDER[::-1]:
            cut, cut_d = st.level_balls(level)
            best = {"numba": math.inf, "C": math.inf}
            for _ in range(args.repeats):
                for name in best:
                    out = rows if name == "numba" else other
                    out.fill(0)
                    t0 = time.perf_counter()
                    if name == "numba":
                        numba_level_rows(st, cut, cut_d, out, span)
                    else:
                        spectral_native.level_rows(st, cut, cut_d, out, span, threads)
                    best[name] = min(best[name], time.perf_counter() - t0)
            equal = np.array_equal(rows, other)
            log.info(f"{threads:>7} {level:>5g} {best['numba']:>8.4f} {best['C']:>8.4f} "
                     f"{best['numba'] / best['C']:>6.2f} {'yes' if equal else 'NO'}")


if __name__ == "__main__":
    main()
