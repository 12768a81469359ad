"""`make bench`: every benchmark in its quick form, one after another (`--full` for the real sizes).

Each script prints its own table and the ratios measured within its run.
"""

import subprocess
import sys
from pathlib import Path

SCRIPTS = ["bench_neighbours.py", "bench_spectral.py", "bench_levels.py", "bench_dps.py", "bench_fem_solver.py", "bench_fem_dynamics.py",
           "compare_backends.py", "static_suspensions.py", "pair_trajectories.py"]


def main() -> int:
    here = Path(__file__).resolve().parent
    extra = [] if "--full" in sys.argv else ["--quick"]
    failed = []
    for name in SCRIPTS:
        print(f"\n=== {name} {' '.join(extra)}", flush=True)
        if subprocess.run([sys.executable, str(here / name), *extra]).returncode != 0:
            failed.append(name)
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
