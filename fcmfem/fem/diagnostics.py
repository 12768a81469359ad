"""Diagnostics and output of the FE backend: resolution and wall warnings, field sampling, XDMF.

Plain functions of the envelope quadrature (``quadrature.EnvelopeQuadrature``) and of the
DOLFINx solution Functions; ``backend.FEMBackend`` calls them for its last solve.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import ufl
from mpi4py import MPI
from scipy.special import erf

from dolfinx import fem, io

from .. import forcing
from .options import NET_FORCE_TEXT, RESOLUTION_LIMIT, ROTATION_LIMIT, WALL_MASS_LIMIT
from .quadrature import EnvelopeQuadrature


def wall_mass_fraction(y: float, ly: float, sigma: float) -> float:
    """Mass of a Gaussian of width sigma centred at height y that lies in 0 <= y <= ly."""
    s = np.sqrt(2.0) * sigma
    return float(0.5 * (erf((ly - y) / s) + erf(y / s)))


def mesh_size(quad: EnvelopeQuadrature, comm: MPI.Comm) -> float:
    """h: the longest cell edge of the mesh (over all processes)."""
    h = float(quad.max_edge.max()) if quad.max_edge.size else 0.0
    return comm.allreduce(h, op=MPI.MAX)


def half_space_mass(distance: float, sigma: float) -> float:
    """Mass of a Gaussian of width sigma on the fluid side of a plane at ``distance`` from its centre."""
    return float(0.5 * (1.0 + erf(distance / (np.sqrt(2.0) * sigma))))


def envelope_warnings(quad: EnvelopeQuadrature, comm: MPI.Comm, positions: np.ndarray, radii: np.ndarray,
                      truncation: float, wall_gap: float | None = None, wall_distance=None) -> list[str]:
    """Resolution and wall warnings for particles at positions (N,3) with radii (N,).

    Resolution: the longest edge h of the cells within one sigma of a centre must not
    exceed RESOLUTION_LIMIT * sigma' (see its comment for the measured error), nor, for the
    rotation rates and stresslets, ROTATION_LIMIT[degree] * sigma' (a softer warning).  Walls at
    y = 0 and y = ``wall_gap`` (Couette; None: no walls): the fraction of the monopole
    envelope's mass inside the gap is reported when more than WALL_MASS_LIMIT of it lies
    beyond a wall (that part is cut off, not spread).  A curved wall at distance
    ``wall_distance(positions)`` (N,) is taken as its tangent plane (the envelope is small
    against the wall's radius of curvature).
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    n = positions.shape[0]
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,))
    env = forcing.Envelopes.from_radii(radii, truncation)
    out = []
    coarse = []  # (h / sigma', particle, h)
    gradients = []  # the same, for the cells too coarse for the rotation rates and stresslets only
    rotation_limit = ROTATION_LIMIT.get(quad.element_degree, RESOLUTION_LIMIT)
    for i in range(n):
        cells = quad.candidate_cells(positions[i], float(env.sigma[i]))
        h_loc = float(quad.max_edge[cells].max()) if cells.size else 0.0
        h = comm.allreduce(h_loc, op=MPI.MAX)
        if h > RESOLUTION_LIMIT * env.sigma_dipole[i]:
            coarse.append((h / env.sigma_dipole[i], i, h))
        elif h > rotation_limit * env.sigma_dipole[i]:
            gradients.append((h / env.sigma_dipole[i], i, h))
    if coarse:
        ratio, worst, h = max(coarse)
        who = f"particle {worst}" if len(coarse) == 1 else f"{len(coarse)} of {n} particles (worst: particle {worst})"
        out.append(f"mesh under-resolves the envelopes of {who}: local cell edge h = {h:.3g} = {ratio:.2f} sigma' > "
                   f"{RESOLUTION_LIMIT} sigma' (sigma' = {env.sigma_dipole[worst]:.3g}); refine the mesh to "
                   f"h <= {RESOLUTION_LIMIT * env.sigma_dipole[worst]:.3g} there (solver.cells, solver.mesh_size)")
    if gradients:
        ratio, worst, h = max(gradients)
        who = (f"particle {worst}" if len(gradients) == 1
               else f"{len(gradients)} of {n} particles (worst: particle {worst})")
        out.append(f"mesh resolves the velocities but not the rotation rates and stresslets of {who}: local cell edge "
                   f"h = {h:.3g} = {ratio:.2f} sigma' > {rotation_limit} sigma' (P{quad.element_degree}; their errors "
                   f"reach 2-10% between {rotation_limit} and {RESOLUTION_LIMIT} sigma', docs/validation.md); refine to "
                   f"h <= {rotation_limit * env.sigma_dipole[worst]:.3g} there if they matter")
    cut = []  # (monopole mass inside, particle, dipole mass inside)
    if wall_gap is not None:
        for i in range(n):
            inside = wall_mass_fraction(positions[i, 1], wall_gap, float(env.sigma[i]))
            if 1.0 - inside > WALL_MASS_LIMIT:
                cut.append((inside, i, wall_mass_fraction(positions[i, 1], wall_gap, float(env.sigma_dipole[i]))))
    if wall_distance is not None and n:
        gaps = np.asarray(wall_distance(positions), dtype=float).reshape(n)
        for i in range(n):
            inside = half_space_mass(gaps[i], float(env.sigma[i]))
            if 1.0 - inside > WALL_MASS_LIMIT:
                cut.append((inside, i, half_space_mass(gaps[i], float(env.sigma_dipole[i]))))
    if cut:
        inside, worst, inside_d = min(cut)
        who = f"particle {worst}" if len(cut) == 1 else f"{len(cut)} of {n} particles (worst: particle {worst})"
        out.append(f"a wall cuts the envelopes of {who}: {inside:.4f} of the monopole and {inside_d:.4f} of the "
                   "dipole envelope mass lie inside the fluid (the rest is not spread)")
    return out


def sample_velocity(quad: EnvelopeQuadrature, comm: MPI.Comm, u_blocks: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Velocity with local dof values u_blocks (n_blocks,3) at points (M,3): (M,3); NaN outside the mesh.

    Each point is evaluated on the process whose owned cells contain it; a point on a shared
    face is averaged over the processes that find it.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    cell, xi = quad.locate(points)
    found = cell >= 0
    val = np.zeros((points.shape[0], 3))
    if np.any(found):
        val[found] = quad.evaluate_at(cell[found], xi[found], u_blocks)
    count = found.astype(float)
    tot, cnt = np.empty_like(val), np.empty_like(count)
    comm.Allreduce(val, tot, op=MPI.SUM)
    comm.Allreduce(count, cnt, op=MPI.SUM)
    with np.errstate(invalid="ignore", divide="ignore"):
        return tot / cnt[:, None]


def write_fields(path: str | Path, msh, comm: MPI.Comm, uh: fem.Function, ph: fem.Function,
                 extra: tuple[str, np.ndarray] | None = None) -> None:
    """Write velocity uh and pressure ph on msh (both interpolated to P1) to an XDMF file for ParaView.

    ``extra``: (name, local values in uh's space) of another velocity field (a background
    flow), written under its own name.
    """
    path = Path(path)
    v1 = fem.FunctionSpace(msh, ufl.VectorElement("Lagrange", msh.ufl_cell(), 1))
    u1 = fem.Function(v1, name="velocity")
    u1.interpolate(uh)
    # XDMF wants the mesh's degree, P1 (for P2-P1 the pressure's interpolation is a copy)
    q1 = fem.FunctionSpace(msh, ufl.FiniteElement("Lagrange", msh.ufl_cell(), 1))
    p = fem.Function(q1, name="pressure")
    p.interpolate(ph)
    with io.XDMFFile(comm, str(path), "w") as xdmf:
        xdmf.write_mesh(msh)
        xdmf.write_function(u1)
        xdmf.write_function(p)
        if extra is not None:
            field = fem.Function(uh.function_space)
            field.x.array[:] = extra[1]
            e1 = fem.Function(v1, name=extra[0])
            e1.interpolate(field)
            xdmf.write_function(e1)


class FieldSeries:
    """An XDMF time series of the velocity (and pressure, and a background flow) for ParaView.

    One file, opened once: the mesh is written at the first frame and every ``write`` adds the
    fields at time t (P1 interpolants, as ``write_fields``).  Collective.
    """

    def __init__(self, path: str | Path, msh, comm: MPI.Comm):
        self.msh, self.comm = msh, comm
        self.file = io.XDMFFile(comm, str(path), "w")
        self.file.write_mesh(msh)
        cell = msh.ufl_cell()
        self.u1 = fem.Function(fem.FunctionSpace(msh, ufl.VectorElement("Lagrange", cell, 1)), name="velocity")
        self.p1 = fem.Function(fem.FunctionSpace(msh, ufl.FiniteElement("Lagrange", cell, 1)), name="pressure")
        self.b1 = None

    def write(self, t: float, uh: fem.Function, ph: fem.Function, background: np.ndarray | None = None) -> None:
        self.u1.interpolate(uh)
        self.p1.interpolate(ph)
        self.file.write_function(self.u1, t)
        self.file.write_function(self.p1, t)
        if background is not None:
            if self.b1 is None:
                self.b1 = fem.Function(self.u1.function_space, name="background_velocity")
                field = fem.Function(uh.function_space)
                field.x.array[:] = background
                self.b1.interpolate(field)
            self.file.write_function(self.b1, t)

    def close(self) -> None:
        self.file.close()


def report(be) -> dict:
    """The results.json ``solver`` entry of an ``FEMBackend``: discretisation, solver, counts."""
    out = {
        "backend": "fem",
        "kind": be.kind,
        "dofs": int(be.dofs),
        "degree": be.degree,
        "elements": f"P{be.degree}-P{be.degree - 1}",
        "linear": be.linear,
        "linear_selection": be.linear_selection,
        "iterations": int(be.stats.iterations),
        "residual": float(be.stats.residual),
        "setup_s": float(be.setup_seconds),
        "solve_s": float(be.stats.seconds),
        "solves": int(be.solves),
        "solve_s_total": float(be.solve_seconds),
        "mesh_size": be.mesh_size(),
        "quadrature_degree": be.quadrature_degree_used,
        "net_force": be.net_force,
        "periodic_axes": ["xyz"[a] for a in be.periodic_axes],
        "net_force_convention": NET_FORCE_TEXT[be.net_force],
        "processes": be.comm.size,
    }
    if be.cells is not None:
        out["cells"] = list(be.cells)
    else:
        out["mesh"] = be.mesh_path
    return out
