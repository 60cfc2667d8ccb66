"""The gmsh model of the Hertz line contact: a half-cylinder resting on a block, as a slice
one hexahedron thick along y.

In the x-z plane the cylinder is the lower half-disc of radius R centred at (0, R), its flat
top at z = R (``cylinder_top``), touching the block [-W, W] x [-W, 0] at the origin. gmsh
meshes this section with quadrilaterals: a structured patch on each side of the contact zone
(columns h wide, layers growing from h), the rest unstructured (frontal-Delaunay for quads,
blossom recombination, then gmsh's subdivision into four, so that no triangle is left; the
geometry is meshed at twice the sizes for it), the element size growing linearly with the
distance from the patches (h + growth·d, at most ``h_max``). The section is extruded along
y by t into one layer of hexahedra, written as discrete gmsh entities (``read_gmsh`` reads
them), so that every node lies on a y face: a ``components = ["y"]`` Dirichlet on the
``*_y_faces`` groups makes it plane strain, free faces give plane stress.

The contact zone |x| ≤ x_c = ``zone`` a has nodes at x_i = -x_c + i h on the block's top
and at (x_i, R - sqrt(R² - x_i²)) on the cylinder's arc, so that every slave node
(cylinder) faces a master node (block) along the block's normal z, as
``model.discretise._slave_master_contact`` pairs them. ``matching=False`` spaces the
cylinder's nodes by about ``slave_ratio`` h instead: a non-matching pair, which gets mortar
rows (``fem.mortar``).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

VOLUMES = ("cylinder", "block")
"""The physical volumes (the bodies)."""
SURFACES = ("cylinder_top", "block_bottom", "cylinder_contact", "block_contact",
            "cylinder_y_faces", "block_y_faces")
"""The physical surfaces: the loaded top of the cylinder and the supported bottom of the
block, the contact surfaces (cylinder: slave, block: master) and the two y faces of each
body (y = 0 and y = t)."""


@dataclass(frozen=True)
class HertzMesh:
    """The geometry and mesh sizes of the slice (m).

    Attributes:
        R: cylinder radius.
        a: the half-width of contact the mesh is made for (the load should give about it).
        n: elements across 2a in the contact zone (h = 2a/n).
        zone: the contact zone, where the segments are one element each, is |x| ≤ zone·a
            (rounded up to whole elements).
        block: block half-width W and depth D, in units of a.
        thickness: t of the slice; None: h.
        growth: element size h + growth·d at a distance d from the patches.
        patch: depth of the structured patches above and below the zone, in units of a:
            columns of h-wide quadrilaterals, their height growing from h by patch_growth.
        patch_growth: ratio of the heights of successive layers of a patch (>= 1).
        h_max: the largest element size; None: R/4.
        matching: the cylinder's nodes face the block's (False: spaced by slave_ratio·h).
        slave_ratio: spacing of the cylinder's nodes in the zone over h when not matching.
    """

    R: float = 0.05
    a: float = 2.5e-3
    n: int = 20
    zone: float = 1.5
    block: float = 24.0
    thickness: float | None = None
    growth: float = 0.3
    patch: float = 0.75
    patch_growth: float = 1.1
    h_max: float | None = None
    matching: bool = True
    slave_ratio: float = 0.7

    def __post_init__(self) -> None:
        for name in ("R", "a", "zone", "block", "growth", "patch", "patch_growth",
                     "slave_ratio"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"HertzMesh: {name}: expected a positive number, got {v!r}")
        for name in ("thickness", "h_max"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"HertzMesh: {name}: expected a positive number or None, "
                                 f"got {v!r}")
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 2:
            raise ValueError(f"HertzMesh: n: expected an integer >= 2, got {self.n!r}")
        if self.patch_growth < 1.0:
            raise ValueError(f"HertzMesh: patch_growth: expected a ratio >= 1, got "
                             f"{self.patch_growth!r}")
        if self.zone < 1.0:
            raise ValueError(f"HertzMesh: zone: expected >= 1 (the zone covers the contact "
                             f"strip |x| <= a), got {self.zone!r}")
        if self.x_c >= 0.5 * self.R:
            raise ValueError(f"HertzMesh: a: the contact zone {self.x_c!r} m is not small "
                             f"against R = {self.R!r} m; expected zone a < R/2")
        if self.block * self.a <= self.x_c:
            raise ValueError(f"HertzMesh: block: expected the block wider than the contact "
                             f"zone ({self.block!r} a <= {self.zone!r} a)")

    @property
    def patch_layers(self) -> int:
        """Layers of a patch (even): k with h (r^k - 1)/(r - 1) ≥ patch a, r = patch_growth,
        rounded up to even (the coarse mesh's layers are split in two)."""
        r, d = self.patch_growth, self.patch * self.a / self.h
        k = d if r == 1 else math.log(1 + d * (r - 1)) / math.log(r)
        return 2 * max(1, math.ceil(k / 2))

    @property
    def h(self) -> float:
        """Element size in the contact zone (along x)."""
        return 2.0 * self.a / self.n

    @property
    def t(self) -> float:
        """Thickness of the slice (along y)."""
        return self.h if self.thickness is None else float(self.thickness)

    @property
    def segments(self) -> int:
        """Elements of the block's contact zone (even: x = 0 is a node)."""
        return 2 * math.ceil(self.zone * self.n / 2.0)

    @property
    def x_c(self) -> float:
        """Half-width of the contact zone."""
        return 0.5 * self.segments * self.h

    @property
    def slave_segments(self) -> int:
        """Elements of the cylinder's contact zone (even)."""
        if self.matching:
            return self.segments
        return max(2, 2 * round(0.5 * self.segments / self.slave_ratio))

    def contact_x(self, side: str = "block") -> np.ndarray:
        """x of the nodes of the contact zone on the ``side`` "block" or "cylinder"."""
        if side not in ("block", "cylinder"):
            raise ValueError(f"side: expected 'block' or 'cylinder', got {side!r}")
        k = self.segments if side == "block" else self.slave_segments
        return np.linspace(-self.x_c, self.x_c, k + 1)

    def arc_z(self, x: np.ndarray) -> np.ndarray:
        """z of the cylinder's lower arc above x: R - sqrt(R² - x²) (the initial gap)."""
        return self.R - np.sqrt(self.R ** 2 - np.asarray(x, dtype=float) ** 2)

    def write(self, path: Path | str) -> Path:
        """Mesh with gmsh and write the .msh (model.mesh.read_gmsh reads it); returns path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with _gmsh_session():
            section = _section(self)
            _write_slice(section, self.t, path)
        return path


@contextlib.contextmanager
def _gmsh_session():
    """A quiet gmsh session; gmsh finalised afterwards if it was started here."""
    import gmsh

    initialised_here = not gmsh.isInitialized()
    if initialised_here:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        yield
    finally:
        if initialised_here:
            gmsh.finalize()


@dataclass(frozen=True)
class _Section:
    """The quadrilateral mesh of the x-z section: points (k, 2) as (x, z), the quadrilaterals
    of each body (gmsh order) and the edges (pairs of points) of each named boundary."""

    points: np.ndarray
    quads: dict[str, np.ndarray]
    edges: dict[str, np.ndarray]


def _section(m: HertzMesh) -> _Section:
    """Mesh the section with gmsh: a mesh twice as coarse (contact segments 2h, patches of
    2h-wide columns), recombined into quadrilaterals and split into four each (gmsh's
    subdivision, so that no triangle is left); the nodes the split adds on the cylinder's
    contact chords are put back on the arc."""
    import gmsh

    gmsh.clear()
    gmsh.model.add("hertz_section")
    geo = gmsh.model.geo
    R, W = m.R, m.block * m.a
    h_max = m.h_max if m.h_max is not None else 0.25 * R

    def point(x: float, z: float) -> int:
        return geo.addPoint(x, 0.0, z)

    def polyline(pts: list[int]) -> list[int]:
        return [geo.addLine(p, q) for p, q in zip(pts[:-1], pts[1:], strict=True)]

    layers = m.patch_layers // 2

    def progression(curve: int) -> None:  # the patch's sides, growing from the contact
        geo.mesh.setTransfiniteCurve(curve, layers + 1, "Progression", m.patch_growth ** 2)

    depth = m.patch * m.a
    # cylinder: the patch between the contact arc and the line z = arc_z(x_c) + depth, and
    # the rest: left arc, patch side, patch top, patch side, right arc, top
    xs = m.contact_x("cylinder")[::2]
    centre = point(0.0, R)
    left, right = point(-R, R), point(R, R)
    arc_pts = [point(x, z) for x, z in zip(xs, m.arc_z(xs), strict=True)]
    far_z = float(m.arc_z(m.x_c)) + depth
    t0, t1 = point(xs[0], far_z), point(xs[-1], far_z)
    cyl_contact = polyline(arc_pts)
    cyl_far, cyl_side0, cyl_side1 = (geo.addLine(t0, t1), geo.addLine(arc_pts[0], t0),
                                     geo.addLine(arc_pts[-1], t1))
    cyl_left = geo.addCircleArc(left, centre, arc_pts[0])
    cyl_right = geo.addCircleArc(arc_pts[-1], centre, right)
    cyl_top = geo.addLine(right, left)
    cyl_patch = geo.addPlaneSurface([geo.addCurveLoop(
        [*cyl_contact, cyl_side1, -cyl_far, -cyl_side0])])
    cyl_rest = geo.addPlaneSurface([geo.addCurveLoop(
        [cyl_left, cyl_side0, cyl_far, -cyl_side1, cyl_right, cyl_top])])
    geo.mesh.setTransfiniteCurve(cyl_far, len(xs))
    geo.mesh.setTransfiniteSurface(cyl_patch, cornerTags=[arc_pts[0], arc_pts[-1], t1, t0])

    # block: the patch [-x_c, x_c] x [-depth, 0] under the contact, and the rest: bottom,
    # right side, top right, patch side, patch bottom, patch side, top left, left side
    xb = m.contact_x("block")[::2]
    c0, c1, c2, c3 = point(-W, -W), point(W, -W), point(W, 0.0), point(-W, 0.0)
    top_pts = [point(x, 0.0) for x in xb]
    b0, b1 = point(xb[0], -depth), point(xb[-1], -depth)
    blk_contact = polyline(top_pts)
    blk_far, blk_side0, blk_side1 = (geo.addLine(b0, b1), geo.addLine(top_pts[0], b0),
                                     geo.addLine(top_pts[-1], b1))
    blk_bottom = geo.addLine(c0, c1)
    blk_patch = geo.addPlaneSurface([geo.addCurveLoop(
        [blk_far, -blk_side1, *[-c for c in blk_contact[::-1]], blk_side0])])
    blk_rest = geo.addPlaneSurface([geo.addCurveLoop(
        [blk_bottom, geo.addLine(c1, c2), geo.addLine(c2, top_pts[-1]), blk_side1, -blk_far,
         -blk_side0, geo.addLine(top_pts[0], c3), geo.addLine(c3, c0)])])
    geo.mesh.setTransfiniteCurve(blk_far, len(xb))
    geo.mesh.setTransfiniteSurface(blk_patch, cornerTags=[b0, b1, top_pts[-1], top_pts[0]])

    for c in cyl_contact + blk_contact:
        geo.mesh.setTransfiniteCurve(c, 2)
    for c in (cyl_side0, cyl_side1, blk_side0, blk_side1):
        progression(c)
    for s in (cyl_patch, cyl_rest, blk_patch, blk_rest):
        geo.mesh.setRecombine(2, s)
    geo.synchronize()

    # sizes (of the coarse mesh, twice the final ones): h near the patches, growing away
    field = gmsh.model.mesh.field
    dist = field.add("Distance")
    field.setNumbers(dist, "CurvesList", [cyl_far, cyl_side0, cyl_side1, blk_far, blk_side0,
                                          blk_side1])
    field.setNumber(dist, "Sampling", 8)
    size = field.add("MathEval")
    field.setString(size, "F", f"2 * min({h_max!r}, {m.h!r} + {m.growth!r} * F{dist})")
    field.setAsBackgroundMesh(size)
    for name, value in (("Mesh.MeshSizeExtendFromBoundary", 0), ("Mesh.MeshSizeFromPoints", 0),
                        ("Mesh.MeshSizeFromCurvature", 0), ("Mesh.Algorithm", 8),
                        ("Mesh.RecombinationAlgorithm", 1), ("Mesh.RecombineAll", 1),
                        ("Mesh.SubdivisionAlgorithm", 1)):
        gmsh.option.setNumber(name, value)
    gmsh.model.mesh.generate(2)

    tags, coords, _ = gmsh.model.mesh.getNodes()
    index = np.zeros(int(tags.max()) + 1, dtype=np.int64)
    index[tags.astype(np.int64)] = np.arange(len(tags))
    points = coords.reshape(-1, 3)[:, [0, 2]].copy()

    def elements(dim: int, entities: list[int], code: int, nv: int) -> np.ndarray:
        found = []
        for e in entities:
            types = [int(t) for t in gmsh.model.mesh.getElementTypes(dim, e)]
            if types != [code]:
                raise RuntimeError(f"the Hertz section: gmsh element types {types} on entity "
                                   f"({dim}, {e}); expected only type {code}")
            found.append(index[gmsh.model.mesh.getElementsByType(code, e)[1].astype(
                np.int64)].reshape(-1, nv))
        return np.concatenate(found)

    quads = {"cylinder": elements(2, [cyl_patch, cyl_rest], 3, 4),
             "block": elements(2, [blk_patch, blk_rest], 3, 4)}
    edges = {"cylinder_top": elements(1, [cyl_top], 1, 2),
             "block_bottom": elements(1, [blk_bottom], 1, 2),
             "cylinder_contact": elements(1, cyl_contact, 1, 2),
             "block_contact": elements(1, blk_contact, 1, 2)}
    on_arc = np.unique(edges["cylinder_contact"])
    points[on_arc, 1] = m.arc_z(points[on_arc, 0])  # the split's chord midpoints -> the arc
    gmsh.clear()
    return _Section(points, quads, edges)


def _write_slice(section: _Section, t: float, path: Path) -> None:
    """Extrude the section by t along y into one layer of hexahedra and write it as a gmsh
    model of discrete entities: a volume per body, a surface per named boundary (its edges
    swept) and per body's y faces (its quadrilaterals at y = 0 and y = t)."""
    import gmsh

    from orthofric.model.mesh import GMSH_CODE

    k = len(section.points)
    xz = section.points
    points = np.concatenate([np.c_[xz[:, 0], np.zeros(k), xz[:, 1]],
                             np.c_[xz[:, 0], np.full(k, t), xz[:, 1]]])
    gmsh.model.add("hertz")
    gmsh.model.addDiscreteEntity(3, 1)
    gmsh.model.mesh.addNodes(3, 1, np.arange(1, 2 * k + 1), points.ravel())
    next_element, next_entity = 1, 1

    def add(dim: int, name: str, kind: str, conn: np.ndarray) -> None:
        nonlocal next_element, next_entity
        tag = next_entity if dim == 2 else {"cylinder": 1, "block": 2}[name]
        if dim == 2:
            next_entity += 1
        if not (dim == 3 and tag == 1):
            gmsh.model.addDiscreteEntity(dim, tag)
        gmsh.model.mesh.addElementsByType(tag, GMSH_CODE[kind],
                                          np.arange(next_element, next_element + len(conn)),
                                          (conn + 1).ravel())
        next_element += len(conn)
        gmsh.model.addPhysicalGroup(dim, [tag], name=name)

    for body, quads in section.quads.items():
        p = xz[quads]  # orient every quadrilateral so that its hexahedron has volume > 0
        turn = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 3, 1] - p[:, 0, 1])
                - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 3, 0] - p[:, 0, 0]))
        quads = np.where((turn > 0)[:, None], quads[:, ::-1], quads)  # x-z clockwise: +y
        add(3, body, "hexahedron", np.c_[quads, quads + k])
        add(2, f"{body}_y_faces", "quadrilateral", np.r_[quads, quads + k])
    for name, edges in section.edges.items():
        add(2, name, "quadrilateral", np.c_[edges, edges[:, ::-1] + k])
    gmsh.write(str(path))
