"""Run outputs: JSON-safe conversion, atomic writes, the progress bar and the MPI rank.

The bottom layer of the package: nothing here knows about particles or solvers.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def jsonable(value: Any) -> Any:
    """Convert numpy arrays/scalars (nested in dicts/lists) to JSON types; NaN/inf become None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Path):
        return str(value)
    return value


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: The mode every output file gets: what open() would give (mkstemp makes 0600 files).
FILE_MODE = 0o666 & ~_umask()


def write_json_atomic(path: str | os.PathLike, data: dict) -> None:
    """Write JSON next to ``path`` and rename it into place, so readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = str(path.parent / f".{path.name}.{os.getpid()}.tmp")  # created inside the try: see save_npz_atomic
    try:
        with open(tmp, "w") as fh:
            json.dump(jsonable(data), fh, indent=1)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_npz_atomic(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> None:
    """np.savez to a temporary file, then rename: a checkpoint is either old or new, never torn."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the temporary file is created inside the try (by savez), so that a Ctrl-C or SIGTERM at any
    # point leaves no temporary file behind (one created before the try could be orphaned by a
    # signal arriving between its creation and the try)
    tmp = str(path.parent / f".{path.name}.{os.getpid()}.tmp.npz")
    try:
        np.savez(tmp, **arrays)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def mpi_barrier() -> None:
    """Wait for every MPI process (nothing without MPI or with one process)."""
    try:
        from mpi4py import MPI
    except ImportError:  # pragma: no cover - mpi4py comes with DOLFINx
        return
    if MPI.COMM_WORLD.size > 1:
        MPI.COMM_WORLD.Barrier()


def mpi_rank() -> int:
    """This process's rank in MPI_COMM_WORLD (0 without MPI): only rank 0 writes files."""
    try:
        from mpi4py import MPI

        return MPI.COMM_WORLD.rank
    except ImportError:  # pragma: no cover - mpi4py comes with DOLFINx
        return 0


#: Seconds between the progress lines of a run whose stderr is not a terminal.
PROGRESS_INTERVAL = 10.0
progress_log = logging.getLogger("fcmfem.progress")


class Progress:
    """Progress of a long loop: a tqdm bar on a terminal, else a log line every PROGRESS_INTERVAL s.

    The lines (logger ``fcmfem.progress``, INFO; the CLI shows them unless ``-q``) give the
    step, the elapsed time, the ETA and whatever ``detail()`` returns (strain, solves).
    """

    def __init__(self, total: int, initial: int, desc: str, detail=None):
        self.total, self.n, self.desc, self.detail = int(total), int(initial), desc, detail
        self.start_n, self.t0 = self.n, time.perf_counter()
        self.last = self.t0
        self.bar = None
        if sys.stderr.isatty():
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, initial=initial, desc=desc, unit="step", mininterval=2.0, leave=False)
            except ImportError:  # pragma: no cover - tqdm comes from Debian
                pass

    def update(self, k: int = 1) -> None:
        self.n += k
        if self.bar is not None:
            self.bar.update(k)
            return
        now = time.perf_counter()
        if now - self.last >= PROGRESS_INTERVAL:
            self.last = now
            done = self.n - self.start_n
            eta = (now - self.t0) / done * (self.total - self.n) if done > 0 else float("nan")
            extra = self.detail() if self.detail is not None else ""
            progress_log.info("%s: step %d of %d%s, %.0f s elapsed, about %.0f s to go", self.desc, self.n,
                              self.total, f", {extra}" if extra else "", now - self.t0, eta)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def progress(total: int, initial: int, desc: str, detail=None) -> Progress:
    """A ``Progress`` of ``total`` steps starting at ``initial``."""
    return Progress(total, initial, desc, detail)


# ----------------------------------------------------------------------------------------
# Field files ParaView reads: legacy VTK structured points and a .pvd time collection
# ----------------------------------------------------------------------------------------
def write_vtk_grid(path: str | os.PathLike, spacing, vectors: dict[str, np.ndarray], origin=(0.0, 0.0, 0.0)) -> Path:
    """A legacy binary VTK STRUCTURED_POINTS file of vector fields on a uniform grid.

    vectors: name -> (nx, ny, nz, 3) values at the points origin + (i dx, j dy, k dz), the
    axis order of ``SpectralBackend.grid_points``.  ParaView, VisIt and meshio read it.
    """
    path = Path(path)
    fields = {k: np.asarray(v, dtype=">f8") for k, v in vectors.items()}
    nx, ny, nz = next(iter(fields.values())).shape[:3]
    head = (f"# vtk DataFile Version 3.0\nfcmfem field\nBINARY\nDATASET STRUCTURED_POINTS\n"
            f"DIMENSIONS {nx} {ny} {nz}\nORIGIN {origin[0]:.17g} {origin[1]:.17g} {origin[2]:.17g}\n"
            f"SPACING {spacing[0]:.17g} {spacing[1]:.17g} {spacing[2]:.17g}\nPOINT_DATA {nx * ny * nz}\n")
    with open(path, "wb") as fh:
        fh.write(head.encode())
        for name, arr in fields.items():
            fh.write(f"VECTORS {name} double\n".encode())
            # VTK runs x fastest: (nz, ny, nx, 3)
            fh.write(np.ascontiguousarray(arr.transpose(2, 1, 0, 3)).tobytes())
            fh.write(b"\n")
    os.chmod(path, FILE_MODE)
    return path


def write_pvd(path: str | os.PathLike, frames: list[tuple[float, str]]) -> Path:
    """A ParaView collection: the time series of frame files (time, relative file name)."""
    rows = "\n".join(f'    <DataSet timestep="{t:.10g}" part="0" file="{name}"/>' for t, name in frames)
    text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
            f"{rows}\n  </Collection>\n</VTKFile>\n")
    path = Path(path)
    path.write_text(text)
    os.chmod(path, FILE_MODE)
    return path
