#!/usr/bin/env bash
# What the benchmarks need beyond scripts/setup.sh: LAMMPS (Debian's `lammps`, binary `lmp`) for
# benchmarks/dps_lammps.py.  Idempotent: installs only when `lmp` is missing.  Needs root (apt-get).
set -euo pipefail
if command -v lmp >/dev/null 2>&1; then
    echo "lmp found: $(command -v lmp)"
    exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
    echo "lmp not found; installing Debian's lammps needs root: sudo apt-get install -y lammps" >&2
    exit 1
fi
apt-get install -y lammps || { apt-get update && apt-get install -y lammps; }
command -v lmp >/dev/null 2>&1 && echo "installed: $(command -v lmp)"
