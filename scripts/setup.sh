#!/usr/bin/env bash
# Installs what fcmfem needs, skipping whatever is already there: Debian packages (the
# FEniCSx stack comes from Debian: there is no DOLFINx on PyPI here), then the virtual environment .venv made
# from Debian's /usr/bin/python3 with --system-site-packages, then the package itself, then the
# compiled spectral kernels (gcc with OpenMP; cached under ~/.cache/fcmfem, see fcmfem/spectral_native.py).
# Safe to repeat; a second call costs a few seconds.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(python3-dolfinx-real python3-dolfinx-mpc python3-gmsh python3-meshio python3-pytest
  python3-venv python3-pip python3-scipy python3-h5py python3-numba python3-matplotlib python3-tqdm
  openmpi-bin libosmesa6 libopenblas0-pthread gcc libgomp1)

missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv from /usr/bin/python3"
  /usr/bin/python3 -m venv --system-site-packages .venv
fi

# numpy must stay Debian's: DOLFINx is built against it and pyvista would pull numpy 2.
NUMPY=$(/usr/bin/python3 -c "import numpy; print(numpy.__version__)")
echo "numpy==${NUMPY}" > .venv/constraints.txt

stamp=.venv/.stamp-install
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ scripts/setup.sh -nt "$stamp" ]; then
  echo "setup: installing fcmfem and pip packages into .venv"
  .venv/bin/python -m pip install -q --disable-pip-version-check -c .venv/constraints.txt -e ".[viz]"
  touch "$stamp"
fi

# the spectral kernels in C: compiled once per source and CPU (a no-op when cached)
.venv/bin/python -m fcmfem.spectral_native
