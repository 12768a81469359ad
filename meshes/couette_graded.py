"""Tetrahedral Couette meshes graded towards the walls and refined around chosen points.

The box [0,Lx] x [0,Ly] x [0,Lz] has walls at y = 0 and y = Ly and is periodic in x and z.
The faces x = Lx and z = Lz are gmsh periodic copies of x = 0 and z = 0, so every node on an
upper face has an exact partner on the lower one: the FE backend ties them with dolfinx_mpc
constraints that match degrees of freedom geometrically.

Cell size (a background field, the minimum of):
    h_wall + grading * distance to the nearer wall,
    h_point + grading * distance to each refinement point (e.g. particle positions),
    h_bulk.

Run:
    python3 meshes/couette_graded.py --size 8 4 8 --h-bulk 0.8 --h-wall 0.3 \
        --point 4 2 4 --h-point 0.3 --out meshes/couette_8x4x8.msh

Physical groups: volume 1, wall y = 0 tag 2, wall y = Ly tag 3.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)


@dataclass
class CouetteMesh:
    """Parameters of a graded Couette mesh (lengths in the scene's units).

    Attributes:
        size: (Lx, Ly, Lz).
        h_bulk: largest cell size.
        h_wall: cell size on the walls.
        grading: growth of the cell size per unit distance from a wall or a point.
        points: refinement centres [(x, y, z), ...].
        h_point: cell size at the refinement centres.
    """

    size: tuple[float, float, float] = (8.0, 4.0, 8.0)
    h_bulk: float = 0.8
    h_wall: float = 0.3
    grading: float = 0.3
    points: list[tuple[float, float, float]] = field(default_factory=list)
    h_point: float = 0.3


def _periodic_pair(gmsh, axis: int, size, eps: float) -> None:
    """Make each face at x_axis = L_axis a translated copy of its partner at x_axis = 0."""
    lo = [-eps] * 3
    hi = [s + eps for s in size]
    lo_face, hi_face = list(lo), list(hi)
    hi_face[axis] = eps
    masters = gmsh.model.getEntitiesInBoundingBox(*lo_face, *hi_face, 2)
    affine = [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]
    affine[4 * axis + 3] = size[axis]
    for dim, tag in masters:
        bb = gmsh.model.getBoundingBox(dim, tag)
        shifted = list(bb)
        shifted[axis] += size[axis]
        shifted[axis + 3] += size[axis]
        partners = gmsh.model.getEntitiesInBoundingBox(
            shifted[0] - eps, shifted[1] - eps, shifted[2] - eps,
            shifted[3] + eps, shifted[4] + eps, shifted[5] + eps, 2)
        for pdim, ptag in partners:
            pbb = gmsh.model.getBoundingBox(pdim, ptag)
            if all(abs(pbb[i] - shifted[i]) < eps for i in range(6)):
                gmsh.model.mesh.setPeriodic(2, [ptag], [tag], affine)


def _size_fields(gmsh, spec: CouetteMesh) -> None:
    lx, ly, lz = spec.size
    g = spec.grading
    fields = []
    for expr in (f"{spec.h_wall} + {g} * y", f"{spec.h_wall} + {g} * ({ly} - y)"):
        f = gmsh.model.mesh.field.add("MathEval")
        gmsh.model.mesh.field.setString(f, "F", expr)
        fields.append(f)
    for px, py, pz in spec.points:
        f = gmsh.model.mesh.field.add("MathEval")
        gmsh.model.mesh.field.setString(
            f, "F", f"{spec.h_point} + {g} * Sqrt((x - {px})^2 + (y - {py})^2 + (z - {pz})^2)")
        fields.append(f)
    bulk = gmsh.model.mesh.field.add("MathEval")
    gmsh.model.mesh.field.setString(bulk, "F", f"{spec.h_bulk}")
    fields.append(bulk)
    fmin = gmsh.model.mesh.field.add("Min")
    gmsh.model.mesh.field.setNumbers(fmin, "FieldsList", fields)
    gmsh.model.mesh.field.setAsBackgroundMesh(fmin)
    for opt in ("Mesh.MeshSizeExtendFromBoundary", "Mesh.MeshSizeFromPoints", "Mesh.MeshSizeFromCurvature"):
        gmsh.option.setNumber(opt, 0)


def make_couette_mesh(path: str | Path, spec: CouetteMesh) -> Path:
    """Generate the mesh of ``spec`` and write it to ``path`` (.msh, format 4.1). Returns the path."""
    import gmsh

    path = Path(path)
    lx, ly, lz = spec.size
    eps = 1e-6 * max(spec.size)
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("couette")
        box = gmsh.model.occ.addBox(0.0, 0.0, 0.0, lx, ly, lz)
        gmsh.model.occ.synchronize()
        _periodic_pair(gmsh, 0, spec.size, eps)
        _periodic_pair(gmsh, 2, spec.size, eps)
        walls = []
        for y in (0.0, ly):
            walls.append([t for _, t in gmsh.model.getEntitiesInBoundingBox(
                -eps, y - eps, -eps, lx + eps, y + eps, lz + eps, 2)])
        gmsh.model.addPhysicalGroup(3, [box], 1)
        gmsh.model.addPhysicalGroup(2, walls[0], 2)
        gmsh.model.addPhysicalGroup(2, walls[1], 3)
        _size_fields(gmsh, spec)
        gmsh.model.mesh.generate(3)
        path.parent.mkdir(parents=True, exist_ok=True)
        gmsh.write(str(path))
        ntet = len(gmsh.model.mesh.getElementsByType(4)[0])
        log.info("wrote %s: %d tetrahedra", path, ntet)
    finally:
        gmsh.finalize()
    return path


def sphere_near_wall_spec(h: float, cell: float = 64.0, radius: float = 1.0) -> tuple[CouetteMesh, tuple]:
    """The mesh of a sphere of ``radius`` centred at distance h from the wall y = 0 in a cubic cell
    of side ``cell``, and its centre: 0.2a cells at the sphere, growing by 0.25 per unit distance,
    16a in the bulk and on the walls (tests/test_wall_mobility.py, benchmarks/stability_study.py;
    its P2 error against P3 on a finer mesh is below 0.4%)."""
    centre = (cell / 2, h * radius, cell / 2)
    spec = CouetteMesh((cell, cell, cell), h_bulk=16.0 * radius, h_wall=16.0 * radius, grading=0.25,
                       points=[centre], h_point=0.2 * radius)
    return spec, centre


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=float, nargs=3, default=[8.0, 4.0, 8.0])
    p.add_argument("--h-bulk", type=float, default=0.8)
    p.add_argument("--h-wall", type=float, default=0.3)
    p.add_argument("--grading", type=float, default=0.3)
    p.add_argument("--point", type=float, nargs=3, action="append", default=[],
                   help="refinement centre x y z (repeatable)")
    p.add_argument("--h-point", type=float, default=0.3)
    p.add_argument("--out", type=Path, default=Path("meshes/couette_graded.msh"))
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    spec = CouetteMesh(tuple(a.size), a.h_bulk, a.h_wall, a.grading, [tuple(x) for x in a.point], a.h_point)
    make_couette_mesh(a.out, spec)


if __name__ == "__main__":
    main()
