"""Small gmsh models with physical groups for the model tests (written as .geo, meshed on load).

- ``stacked_geo``: two boxes [0,1]x[0,1]x[0,.5] ("lower") and [0,1]x[0,1]x[.5,1] ("upper"),
  fragmented (conforming, the interface "interface" shared), Q1 hexahedra n per edge or P1
  tetrahedra; surfaces lower_x0, lower_z0, upper_x1, upper_top.
- ``punch_geo``: a slab [0,1]x[0,1]x[0,.25] and a punch [.25,.75]^2 x [.25+gap, .5+gap],
  separate volumes (own nodes), Q1 hexahedra on matching grids: surfaces slab_bottom,
  slab_top, punch_bottom, punch_top.
- ``blocks_geo``: the two boxes of ``stacked_geo`` meshed separately with their own sizes
  (non-matching at z = .5), for the mortar patch test.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

from orthofric.model.problem import Body, Contact, Dirichlet, Problem, SolverSettings

STACKED = """
SetFactory("OpenCASCADE");
Box(1) = {{0, 0, 0, 1, 1, 0.5}};
Box(2) = {{0, 0, 0.5, 1, 1, 0.5}};
BooleanFragments{{ Volume{{1}}; Delete; }}{{ Volume{{2}}; Delete; }}
e = 1e-6;
Physical Volume("lower") = {{1}};
Physical Volume("upper") = {{2}};
Physical Surface("lower_x0") = Surface In BoundingBox{{-e, -e, -e, e, 1+e, 0.5+e}};
Physical Surface("lower_z0") = Surface In BoundingBox{{-e, -e, -e, 1+e, 1+e, e}};
Physical Surface("upper_x1") = Surface In BoundingBox{{1-e, -e, 0.5-e, 1+e, 1+e, 1+e}};
Physical Surface("upper_top") = Surface In BoundingBox{{-e, -e, 1-e, 1+e, 1+e, 1+e}};
Physical Surface("interface") = Surface In BoundingBox{{-e, -e, 0.5-e, 1+e, 1+e, 0.5+e}};
{meshing}
"""
HEX = """
Transfinite Curve{{:}} = {n1};
Transfinite Surface{{:}};
Recombine Surface{{:}};
Transfinite Volume{{:}};
"""
TET = """
Mesh.MeshSizeMin = {h};
Mesh.MeshSizeMax = {h};
"""

PUNCH = """
SetFactory("OpenCASCADE");
g = {gap};
n = {n_half};
Rectangle(1) = {{0, 0, 0, 1, 1}};
Rectangle(2) = {{0.25, 0.25, 0.25 + g, 0.5, 0.5}};
Transfinite Curve{{1:4}} = 2 * n + 1;
Transfinite Curve{{5:8}} = n + 1;
Transfinite Surface{{1, 2}};
Recombine Surface{{1, 2}};
slab[] = Extrude{{0, 0, 0.25}}{{ Surface{{1}}; Layers{{n}}; Recombine; }};
punch[] = Extrude{{0, 0, 0.25}}{{ Surface{{2}}; Layers{{n}}; Recombine; }};
e = 1e-6;
Physical Volume("slab") = {{slab[1]}};
Physical Volume("punch") = {{punch[1]}};
Physical Surface("slab_bottom") = {{1}};
Physical Surface("slab_top") = {{slab[0]}};
Physical Surface("punch_bottom") = {{2}};
Physical Surface("punch_top") = {{punch[0]}};
"""


def stacked_geo(path: Path, n: int = 4, h: float | None = None) -> Path:
    """Write the stacked boxes: hexahedra n per edge (z edges n/2), or tetrahedra of size h."""
    meshing = HEX.format(n1=n + 1) if h is None else TET.format(h=h)
    path.write_text(textwrap.dedent(STACKED.format(meshing=meshing)))
    return path


TWO_PUNCHES = """
SetFactory("OpenCASCADE");
Rectangle(1) = {0, 0, 0, 1, 1};
Rectangle(2) = {0.1, 0.3, 0.25, 0.3, 0.4};
Rectangle(3) = {0.6, 0.3, 0.25, 0.3, 0.4};
Transfinite Curve{1:4} = 11;
Transfinite Curve{5, 7, 9, 11} = 4;
Transfinite Curve{6, 8, 10, 12} = 5;
Transfinite Surface{1, 2, 3};
Recombine Surface{1, 2, 3};
slab[] = Extrude{0, 0, 0.25}{ Surface{1}; Layers{3}; Recombine; };
a[] = Extrude{0, 0, 0.2}{ Surface{2}; Layers{2}; Recombine; };
b[] = Extrude{0, 0, 0.2}{ Surface{3}; Layers{2}; Recombine; };
Physical Volume("slab") = {slab[1]};
Physical Volume("a") = {a[1]};
Physical Volume("b") = {b[1]};
Physical Surface("slab_bottom") = {1};
Physical Surface("slab_top") = {slab[0]};
Physical Surface("a_bottom") = {2};
Physical Surface("a_top") = {a[0]};
Physical Surface("b_bottom") = {3};
Physical Surface("b_top") = {b[0]};
"""


def two_punches_geo(path: Path) -> Path:
    """Write a slab [0,1]² x [0,.25] (10 x 10 x 3 hexahedra) and two punches 0.3 x 0.4 x 0.2 on
    it at x = 0.1 and 0.6 (own nodes, facing slab nodes): surfaces slab_bottom, slab_top,
    a_bottom, a_top, b_bottom, b_top."""
    path.write_text(textwrap.dedent(TWO_PUNCHES))
    return path


def two_punches_problem(geo: Path, rtol: float) -> Problem:
    """The problem of ``two_punches_geo``: the slab clamped, both punches pushed down and
    sideways from their tops, orthotropic friction (0.5, 0.1) under punch a (axis (1, 1, 0)),
    isotropic 0.3 under punch b."""
    return Problem(
        geo, (Body("slab", 7e10, 0.33), Body("a", 2.1e11, 0.3), Body("b", 2.1e11, 0.3)),
        dirichlet=(Dirichlet("slab_bottom"), Dirichlet("a_top", (3e-5, 0.0, -1e-4)),
                   Dirichlet("b_top", (2e-5, 2e-5, -1e-4))),
        contacts=(Contact(slave="a_bottom", master="slab_top", friction=(0.5, 0.1),
                          axis=(1.0, 1.0, 0.0)),
                  Contact(slave="b_bottom", master="slab_top", friction=0.3)),
        solver=SolverSettings(rtol=rtol))


def punch_geo(path: Path, n_half: int = 2, gap: float = 0.0) -> Path:
    """Write slab and punch: slab 2 n_half cells per edge in x, y (n_half in z), punch n_half
    per edge, so the punch's bottom nodes face slab nodes."""
    path.write_text(textwrap.dedent(PUNCH.format(n_half=n_half, gap=gap)))
    return path


def problem_toml(path: Path, text: str) -> Path:
    """Write a problem file."""
    path.write_text(textwrap.dedent(text))
    return path


def partitioned_msh(geo: Path, parts: int) -> Path:
    """Mesh a .geo, partition it with gmsh's own partitioner into ``parts`` and write the
    partitioned .msh beside it (elements stored on the partition entities)."""
    import gmsh

    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(geo))
        gmsh.model.mesh.generate(3)
        gmsh.model.mesh.partition(parts)
        msh = geo.with_suffix(f".p{parts}.msh")
        gmsh.write(str(msh))
    finally:
        gmsh.finalize()
    return msh


BLOCKS = """
SetFactory("OpenCASCADE");
Box(1) = {{0, 0, 0, 1, 1, 0.5}};
Box(2) = {{0, 0, 0.5, 1, 1, 0.5}};
lower[] = Boundary{{ Volume{{1}}; }};
upper[] = Boundary{{ Volume{{2}}; }};
Physical Volume("lower") = {{1}};
Physical Volume("upper") = {{2}};
Physical Surface("lower_x0") = {{lower[0]}};
Physical Surface("lower_y0") = {{lower[2]}};
Physical Surface("lower_bottom") = {{lower[4]}};
Physical Surface("lower_top") = {{lower[5]}};
Physical Surface("upper_x0") = {{upper[0]}};
Physical Surface("upper_y0") = {{upper[2]}};
Physical Surface("upper_bottom") = {{upper[4]}};
Physical Surface("upper_top") = {{upper[5]}};
{meshing}
"""
BLOCKS_HEX = """
Transfinite Curve{{1:12}} = {n1};
Transfinite Curve{{13:24}} = {n2};
Transfinite Surface{{:}};
Recombine Surface{{:}};
Transfinite Volume{{:}};
"""
BLOCKS_TET = """
MeshSize{{ PointsOf{{ Volume{{1}}; }} }} = {h1};
MeshSize{{ PointsOf{{ Volume{{2}}; }} }} = {h2};
"""


def blocks_geo(path: Path, lower: float, upper: float, cells: str = "hex") -> Path:
    """Write two boxes [0,1]² x [0,.5] ("lower") and [0,1]² x [.5,1] ("upper") meshed
    separately (own nodes, non-matching at z = .5 unless the sizes agree): Q1 hexahedra with
    ``lower``, ``upper`` cells per edge, or P1 tetrahedra of those sizes. Surfaces lower_x0,
    lower_y0, lower_bottom, lower_top and the same for upper."""
    meshing = (BLOCKS_HEX.format(n1=int(lower) + 1, n2=int(upper) + 1) if cells == "hex"
               else BLOCKS_TET.format(h1=lower, h2=upper))
    path.write_text(textwrap.dedent(BLOCKS.format(meshing=meshing)))
    return path
