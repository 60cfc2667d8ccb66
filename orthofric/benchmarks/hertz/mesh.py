"""The gmsh model of the Hertz line contact: a half-cylinder resting on a block, as a slice
one hexahedron thick along y.

In the x-z plane the cylinder is the lower half-disc of radius R centred at (0, R), its flat
top at z = R (``cylinder_top``), touching the block [-W, W] x [-D, 0] at the origin. Both
are meshed with quadrilaterals (gmsh frontal-Delaunay for quads, blossom recombination) and
extruded along y by t in one layer of hexahedra, so that every node lies on a y face: a
``components = ["y"]`` Dirichlet on the ``*_y_faces`` groups makes it plane strain, free
faces give plane stress.

The contact zone |x| ≤ x_c = ``zone`` a is cut into straight segments of one element each:
on the block top at x_i = -x_c + i h, on the cylinder's arc at the points (x_i, R - sqrt(R² -
x_i²)) of the circle, so that every slave node (cylinder) faces a master node (block) along
the block's normal z, as ``model.discretise._slave_master_contact`` pairs them. Outside the
zone the element size grows linearly with the distance from it (size h + growth·d, at most
``h_max``). ``matching=False`` spaces the cylinder's segments by ``slave_ratio`` h instead:
a non-matching pair for mortar contact (node-to-node pairing refuses it).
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
        growth: element size h + growth·d at a distance d from the contact zone.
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
    h_max: float | None = None
    matching: bool = True
    slave_ratio: float = 0.7

    def __post_init__(self) -> None:
        for name in ("R", "a", "zone", "block", "growth", "slave_ratio"):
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
            _build(self)
            import gmsh

            gmsh.write(str(path))
        return path


@contextlib.contextmanager
def _gmsh_session():
    """A fresh quiet gmsh model; gmsh finalised afterwards if it was started here."""
    import gmsh

    initialised_here = not gmsh.isInitialized()
    if initialised_here:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.clear()
        gmsh.model.add("hertz")
        yield
    finally:
        if initialised_here:
            gmsh.finalize()


def _build(m: HertzMesh) -> None:
    """The geometry, sizes, mesh and physical groups in the current gmsh model."""
    import gmsh

    geo = gmsh.model.geo
    R, W = m.R, m.block * m.a
    h_max = m.h_max if m.h_max is not None else 0.25 * R

    def point(x: float, z: float) -> int:
        return geo.addPoint(x, 0.0, z)

    def polyline(pts: list[int]) -> list[int]:
        return [geo.addLine(p, q) for p, q in zip(pts[:-1], pts[1:], strict=True)]

    # cylinder: left arc, contact segments, right arc, top (counter-clockwise in x-z)
    xs = m.contact_x("cylinder")
    centre = point(0.0, R)
    left, right = point(-R, R), point(R, R)
    arc_pts = [point(x, z) for x, z in zip(xs, m.arc_z(xs), strict=True)]
    cyl_contact = polyline(arc_pts)
    cyl_left = geo.addCircleArc(left, centre, arc_pts[0])
    cyl_right = geo.addCircleArc(arc_pts[-1], centre, right)
    cyl_top = geo.addLine(right, left)
    cyl_loop = [cyl_left, *cyl_contact, cyl_right, cyl_top]
    cyl_surface = geo.addPlaneSurface([geo.addCurveLoop(cyl_loop)])

    # block: bottom, right side, top right, contact segments (right to left), top left, left
    xb = m.contact_x("block")
    c0, c1, c2, c3 = point(-W, -W), point(W, -W), point(W, 0.0), point(-W, 0.0)
    top_pts = [point(x, 0.0) for x in xb[::-1]]
    blk_contact = polyline(top_pts)
    blk_bottom = geo.addLine(c0, c1)
    blk_loop = [blk_bottom, geo.addLine(c1, c2), geo.addLine(c2, top_pts[0]), *blk_contact,
                geo.addLine(top_pts[-1], c3), geo.addLine(c3, c0)]
    blk_surface = geo.addPlaneSurface([geo.addCurveLoop(blk_loop)])

    for c in cyl_contact + blk_contact:
        geo.mesh.setTransfiniteCurve(c, 2)
    # an even number of edges around each surface, so that blossom leaves no triangle: the
    # zone is even and the rest is left-right symmetric but for the cylinder's top and the
    # block's bottom, given an even number of elements of about h_max
    for c, length in ((cyl_top, 2.0 * R), (blk_bottom, 2.0 * W)):
        geo.mesh.setTransfiniteCurve(c, 2 * math.ceil(0.5 * length / h_max) + 1)
    for s in (cyl_surface, blk_surface):
        geo.mesh.setRecombine(2, s)
    ext = {s: geo.extrude([(2, s)], 0.0, m.t, 0.0, numElements=[1], recombine=True)
           for s in (cyl_surface, blk_surface)}
    geo.synchronize()

    def lateral(s: int, loop: list[int], curves: list[int]) -> list[int]:
        """The surfaces swept by ``curves`` of the loop of surface s (extrude lists them in
        the loop's order after the top face and the volume)."""
        swept = [tag for dim, tag in ext[s][2:] if dim == 2]
        if len(swept) != len(loop):
            raise RuntimeError(f"gmsh extrude gave {len(swept)} lateral surfaces for a loop "
                               f"of {len(loop)} curves")
        return [swept[loop.index(c)] for c in curves]

    # sizes: h in the zone, growing with the distance from it
    dist = gmsh.model.mesh.field.add("Distance")
    gmsh.model.mesh.field.setNumbers(dist, "CurvesList", cyl_contact + blk_contact)
    gmsh.model.mesh.field.setNumber(dist, "Sampling", 4)
    size = gmsh.model.mesh.field.add("MathEval")
    gmsh.model.mesh.field.setString(size, "F", f"min({h_max!r}, {m.h!r} + {m.growth!r} * F{dist})")
    gmsh.model.mesh.field.setAsBackgroundMesh(size)
    for name, value in (("Mesh.MeshSizeExtendFromBoundary", 0), ("Mesh.MeshSizeFromPoints", 0),
                        ("Mesh.MeshSizeFromCurvature", 0), ("Mesh.Algorithm", 5),
                        ("Mesh.RecombinationAlgorithm", 1), ("Mesh.RecombineAll", 1)):
        gmsh.option.setNumber(name, value)

    volume = {s: next(tag for dim, tag in ext[s] if dim == 3) for s in ext}
    top_face = {s: ext[s][0][1] for s in ext}
    add = gmsh.model.addPhysicalGroup
    add(3, [volume[cyl_surface]], name="cylinder")
    add(3, [volume[blk_surface]], name="block")
    add(2, lateral(cyl_surface, cyl_loop, [cyl_top]), name="cylinder_top")
    add(2, lateral(blk_surface, blk_loop, [blk_bottom]), name="block_bottom")
    add(2, lateral(cyl_surface, cyl_loop, cyl_contact), name="cylinder_contact")
    add(2, lateral(blk_surface, blk_loop, blk_contact), name="block_contact")
    add(2, [cyl_surface, top_face[cyl_surface]], name="cylinder_y_faces")
    add(2, [blk_surface, top_face[blk_surface]], name="block_y_faces")
    gmsh.model.mesh.generate(3)
    types = {int(t) for t in gmsh.model.mesh.getElementTypes(3)}
    if types != {5}:
        raise RuntimeError(f"the Hertz slice is not all hexahedra (gmsh element types "
                           f"{sorted(types)}): the quadrilateral recombination left triangles")
