"""The FE backend under MPI: two processes give the one-process answer to solver tolerance."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dolfinx")
pytest.importorskip("dolfinx_mpc")

import mpi_scene  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.mpi
@pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not installed")
def test_two_processes_match_one(tmp_path):
    out = tmp_path / "mpi.json"
    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", "2", sys.executable,
           str(ROOT / "tests" / "mpi_scene.py"), str(out)]
    run = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    par = json.loads(out.read_text())
    assert par["processes"] == 2
    for kind, linear in mpi_scene.CASES:
        ser = mpi_scene.scene(kind, linear)
        case = f"{kind}-{linear}"
        for key in ("velocity", "angular_velocity"):
            a, b = np.array(par[case][key]), np.array(ser[key])
            # the partition changes the MINRES/AMG path (or the MUMPS pivoting), not the
            # discrete problem: MINRES stops at rtol 1e-11 and LU is exact to rounding, so the
            # answers agree far below the discretisation error
            np.testing.assert_allclose(a, b, atol=1e-8 * np.abs(b).max(), err_msg=f"{case} {key}")
