"""Meshes of the two-beam benchmark, decomposed into cubic subdomains.

Each body (``problem.BODY_BOXES``) is cut into 2k x k x k cubes of edge H = 1/k, the
subdomains; the clamped faces, loaded faces and the contact face Γc are named. Two meshes:

- structured (``build_mesh(k)``, k in ``STRUCTURED_LEVELS``): 10 x 10 x 10 trilinear hexahedra
  per cube, H/h = 10, the paper's discretisation (Table 1). The mesh is known in closed form
  (``orthofric.lattice.BeamLattice``): every node, cell, subdomain and node number follows
  from integer lattice coordinates, so any rank makes the piece of its subdomains alone,
  with no communication and without the rest of the mesh (``model.two_beams.LatticeSource``;
  half of level 8 in 0.8 s); ``BeamLattice.whole()`` is the whole mesh. gmsh is bypassed because meshing even
  one transfinite box per body and reading its nodes and hexahedra back took 8.4 s at level 8
  (before the subdomains and faces are found), and the OCC fragment of 2k³ cube volumes it
  replaces (``_generate``, kept for the test that checks both give the same mesh) took 3.7 s
  at level 4 and 30 s at level 6 (BENCHMARKS.md, "Scaling to level 8"). gmsh still writes the
  .msh when one is asked for (``_write_msh``: discrete entities, one volume per subdomain,
  the same physical groups);
- unstructured (``build_mesh(k, h=...)``): P1 tetrahedra of size about h, the paper's
  formulation, by the gmsh OCC fragment of the cubes (rank 0; the arrays are broadcast).

The mesh is conforming at subdomain interfaces and at Γc: the two bodies share the nodes of
Γc. The two-body (torn at Γc) node numbering is derived from it by ``two_body_numbering``.
"""

from __future__ import annotations

from mpi4py import MPI

import contextlib
import logging
import time
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from orthofric.problem import BODY_BOXES, CONTACT_FACES, FACE_NAMES

log = logging.getLogger(__name__)

STRUCTURED_LEVELS = tuple(range(1, 9))
"""Decomposition levels k of the structured mesh: the paper's Table 1 (1-4) and up to level 8
(8.18M primal dofs, 2,048 subdomains)."""
CELLS_PER_EDGE = 10
"""Hexahedra per subdomain edge in the structured mesh (H/h = 10)."""

_GMSH_HEX, _GMSH_TET, _GMSH_QUAD, _GMSH_TRI = 5, 4, 3, 2
# gmsh -> dolfinx vertex order (dolfinx uses tensor-product order for quadrilaterals/hexahedra)
_HEX_PERM = np.array([0, 1, 3, 2, 4, 5, 7, 6])
_QUAD_PERM = np.array([0, 1, 3, 2])


@dataclass(frozen=True)
class SubdomainMesh:
    """The arrays of a mesh cut into subdomains that the TFETI path reads (the base of
    ``TwoBeamMesh`` and ``orthofric.model.mesh.MeshRecord``); see those for their meaning."""

    cell_type: str
    points: np.ndarray
    cells: np.ndarray
    cell_subdomain: np.ndarray
    subdomain_body: np.ndarray
    facets: dict[str, np.ndarray]

    @property
    def n_subdomains(self) -> int:
        """Number of subdomains of all bodies."""
        return len(self.subdomain_body)

    @property
    def cell_body(self) -> np.ndarray:
        """(n_cells,) body of each cell."""
        return self.subdomain_body[self.cell_subdomain]

    @property
    def facet_type(self) -> str:
        """Cell type of the boundary faces ("quadrilateral" or "triangle")."""
        return "quadrilateral" if self.cell_type == "hexahedron" else "triangle"


@dataclass(frozen=True)
class TwoBeamMesh(SubdomainMesh):
    """A conforming mesh of both bodies with subdomain and face labels (replicated arrays).

    Attributes:
        level: decomposition level k (subdomain edge H = 1/k).
        cell_type: "hexahedron" or "tetrahedron".
        points: (n_nodes, 3) node coordinates (m); nodes on Γc are shared by both bodies here.
        cells: (n_cells, 8 or 4) node indices in dolfinx vertex order.
        cell_subdomain: (n_cells,) subdomain index of each cell; body 1 subdomains come first.
        subdomain_body: (n_subdomains,) body (1 or 2) of each subdomain.
        facets: boundary faces by name, (n_facets, 4 or 3) node indices in dolfinx order:
            "<body><face>" (e.g. "1x0", "2z1") for the outer faces and "contact" for Γc.
    """

    level: int

    def face_nodes(self, body: int, face: str) -> np.ndarray:
        """Sorted node indices (conforming mesh) on one face of one body."""
        name = "contact" if (body, face) in CONTACT_FACES else f"{body}{face}"
        return np.unique(self.facets[name])


CELL_FACES = {  # faces of a cell in dolfinx vertex order
    "hexahedron": np.array([[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 4, 5], [2, 3, 6, 7],
                            [0, 2, 4, 6], [1, 3, 5, 7]]),
    "tetrahedron": np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]),
}


@dataclass(frozen=True)
class FaceIndex:
    """The faces of all cells: unique sorted node tuples and the (up to) two cells of each.

    Faces are sorted by the key (a n + b, c) of their three smallest nodes a < b < c (n the
    node count), which identifies a face of a conforming mesh; sorting two int64 keys
    (``np.lexsort``) is an order of magnitude faster than ``np.unique(axis=0)`` on the rows,
    and ``lookup`` is a binary search on them, checked against the full rows.
    """

    faces: np.ndarray  # (n_faces, k) sorted node indices, in key order
    cells: np.ndarray  # (n_faces, 2) adjacent cells, -1 where there is none

    @staticmethod
    def _keys(rows: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        return rows[:, 0] * n + rows[:, 1], rows[:, 2].copy()

    @cached_property
    def _sorted_keys(self) -> tuple[np.ndarray, np.ndarray, int]:
        n = int(self.faces.max(initial=0)) + 1
        return (*self._keys(self.faces, n), n)

    @classmethod
    def build(cls, cells: np.ndarray, cell_type: str) -> FaceIndex:
        local = CELL_FACES[cell_type]
        f = np.sort(cells[:, local].reshape(-1, local.shape[1]), axis=1).astype(np.int64)
        k1, k2 = cls._keys(f, int(f.max(initial=0)) + 1)
        order = np.lexsort((k2, k1))
        k1, k2 = k1[order], k2[order]
        first = np.r_[True, (k1[1:] != k1[:-1]) | (k2[1:] != k2[:-1])] if len(f) else \
            np.zeros(0, dtype=bool)
        face_of = np.cumsum(first) - 1  # unique face of each sorted entry
        cs = order // len(local)  # its cell
        adj = np.full((int(first.sum()), 2), -1, dtype=np.int64)
        adj[face_of[first], 0] = cs[first]
        adj[face_of[~first], 1] = cs[~first]
        return cls(f[order[first]], adj)

    def lookup(self, facets: np.ndarray) -> np.ndarray:
        """Face index of each facet (n_facets,), -1 for a facet that is no cell face."""
        if len(facets) == 0 or len(self.faces) == 0:
            return np.full(len(facets), -1, dtype=np.int64)
        q = np.sort(facets, axis=1).astype(np.int64)
        k1, k2, n = self._sorted_keys
        out = np.full(len(q), -1, dtype=np.int64)
        ok = q[:, 2] < n  # a node beyond the mesh's is on no face
        q1, q2 = self._keys(q[ok], n)
        lo = np.searchsorted(k1, q1, side="left")
        hi = np.searchsorted(k1, q1, side="right")
        found = np.full(len(q1), -1, dtype=np.int64)
        for j in range(int((hi - lo).max(initial=0))):  # faces sharing a, b: a few at most
            at = np.minimum(lo + j, len(k1) - 1)
            hit = (lo + j < hi) & (k2[at] == q2) & (found < 0)
            found[hit] = at[hit]
        sel = np.flatnonzero(ok)
        good = found >= 0
        match = np.zeros(len(found), dtype=bool)
        match[good] = np.all(self.faces[found[good]] == q[sel[good]], axis=1)
        out[sel[match]] = found[match]
        return out

    @property
    def boundary(self) -> np.ndarray:
        """(n_boundary, k) sorted nodes of the faces with one cell."""
        return self.faces[self.cells[:, 1] < 0]


def cells_touching(cells: np.ndarray, facet_arrays) -> np.ndarray:
    """Sorted indices of the cells with a node on any of the given facets (arrays of node
    indices), by a lookup table on the nodes, not np.isin's sort of all cells."""
    facet_arrays = list(facet_arrays)
    n = max([int(cells.max(initial=-1))] + [int(f.max(initial=-1)) for f in facet_arrays]) + 1
    on = np.zeros(n, dtype=bool)
    for f in facet_arrays:
        on[np.asarray(f).ravel()] = True
    return np.flatnonzero(on[cells].any(axis=1))


def facet_cells(cells: np.ndarray, cell_type: str, facets: np.ndarray) -> np.ndarray:
    """(k, 2) cells on each facet (-1 where there is none: a boundary facet; both -1 for a
    facet that is no cell face). Indexes only the cells touching the facets."""
    near = cells_touching(cells, [facets])
    index = FaceIndex.build(cells[near], cell_type)
    face = index.lookup(facets)
    adj = np.where(face[:, None] >= 0, index.cells[np.maximum(face, 0)], -1)
    return np.where(adj >= 0, near[np.maximum(adj, 0)], -1)


def sorted_lookup(keys: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pos, found): the index of each value in the sorted array ``keys`` and whether it is
    there (``pos`` is meaningful only where ``found``)."""
    values = np.asarray(values)
    if len(keys) == 0:
        return np.zeros(len(values), dtype=np.int64), np.zeros(len(values), dtype=bool)
    pos = np.minimum(np.searchsorted(keys, values), len(keys) - 1)
    return pos, keys[pos] == values


@dataclass(frozen=True)
class TwoBodyNumbering:
    """Node numbering of the two bodies torn apart at Γc (the primal, untorn-by-TFETI mesh).

    Primal node p is mesh node ``mesh_node[p]`` of body ``body[p]``; body 1 nodes come first.
    Nodes of Γc appear twice, once per body. Primal dof of component c at node p is 3 p + c.
    """

    mesh_node: np.ndarray
    body: np.ndarray
    cells: np.ndarray

    def primal_node(self, body: int, mesh_nodes: np.ndarray) -> np.ndarray:
        """Primal node indices of the given mesh nodes as nodes of ``body``."""
        sel = np.flatnonzero(self.body == body)
        pos, found = sorted_lookup(self.mesh_node[sel], mesh_nodes)
        if not np.all(found):
            raise ValueError(f"mesh_nodes: some nodes do not belong to body {body}")
        return sel[pos]

    def body_of(self, primal: np.ndarray) -> np.ndarray:
        """Body of primal nodes."""
        return self.body[primal]


@dataclass(frozen=True)
class PartNumbering:
    """The lookups of a ``TwoBodyNumbering`` for a part of a mesh on the part's own node
    numbering (the cells rank 0 keeps to check a problem: ``model.discretise.surface_layer``,
    ``BeamLattice.boundary_layer``): the primal node of each (body, node) of the part."""

    n_nodes: int  # nodes of the part
    keys: np.ndarray  # sorted body * n_nodes + node, one per (body, node) of the part
    key_primal: np.ndarray  # the primal node of each key
    primal: np.ndarray  # the part's primal nodes, sorted
    primal_body: np.ndarray  # the body of each

    @classmethod
    def of_cells(cls, cells: np.ndarray, primal_cells: np.ndarray,
                 primal_body: np.ndarray) -> PartNumbering:
        """From the part's cells on its node numbering, the same cells on the primal
        numbering, and the body of each vertex of ``primal_cells`` (same shape)."""
        primal, first = np.unique(primal_cells.ravel(), return_index=True)
        node, body = cells.ravel()[first], np.asarray(primal_body).ravel()[first]
        n = int(cells.max(initial=-1)) + 1
        keys = body.astype(np.int64) * n + node
        order = np.argsort(keys)
        return cls(n, keys[order], primal[order], primal, body)

    def primal_node(self, body: int, mesh_nodes: np.ndarray) -> np.ndarray:
        """Primal node indices of the part's nodes as nodes of ``body``."""
        pos, found = sorted_lookup(self.keys, body * self.n_nodes + np.asarray(mesh_nodes))
        if not np.all(found):
            raise ValueError(f"mesh_nodes: some nodes do not belong to body {body}")
        return self.key_primal[pos]

    def body_of(self, primal: np.ndarray) -> np.ndarray:
        """Body of primal nodes of the part."""
        pos, found = sorted_lookup(self.primal, primal)
        if not np.all(found):
            raise ValueError("primal: some nodes are not in the part")
        return self.primal_body[pos]


def two_body_numbering(mesh: TwoBeamMesh) -> TwoBodyNumbering:
    """Tear the conforming mesh between bodies: each body gets its own copy of the nodes it
    shares with another (any mesh with ``cells`` and ``cell_body``; bodies in ascending
    order)."""
    cell_body = mesh.cell_body
    mesh_node, body, cells = [], [], np.empty_like(mesh.cells)
    offset = 0
    n_nodes = int(mesh.cells.max(initial=-1)) + 1
    for b in np.unique(cell_body):
        sel = cell_body == b
        body_cells = mesh.cells[sel]
        used = np.zeros(n_nodes, dtype=bool)  # sorted nodes of the body without a sort
        used[body_cells.ravel()] = True
        nodes = np.flatnonzero(used)
        cells[sel] = (np.cumsum(used) - 1)[body_cells] + offset
        mesh_node.append(nodes)
        body.append(np.full(len(nodes), b, dtype=np.int32))
        offset += len(nodes)
    return TwoBodyNumbering(np.concatenate(mesh_node), np.concatenate(body), cells)


def check_level(level: int, structured: bool) -> None:
    """Refuse a level that is no integer >= 1 (or, structured, not in ``STRUCTURED_LEVELS``)."""
    if not isinstance(level, int | np.integer) or isinstance(level, bool):
        raise ValueError(f"level must be an integer, got {level!r}")
    if structured and level not in STRUCTURED_LEVELS:
        raise ValueError(f"level k must be one of {STRUCTURED_LEVELS} for the structured "
                         f"hexahedral mesh, got {level}")
    if level < 1:
        raise ValueError(f"level k must be >= 1, got {level}")


def _subdomain_boxes(level: int) -> list[tuple[int, tuple[float, float, float]]]:
    """(body, lower corner) of every cube, body 1 first, x fastest."""
    edge = 1.0 / level
    boxes = []
    for b in sorted(BODY_BOXES):
        lo, hi = BODY_BOXES[b]
        nx, ny, nz = (round((hi[i] - lo[i]) * level) for i in range(3))
        for iz in range(nz):
            for iy in range(ny):
                for ix in range(nx):
                    boxes.append((b, (lo[0] + ix * edge, lo[1] + iy * edge, lo[2] + iz * edge)))
    return boxes


def _face_box(body: int, face: str, eps: float) -> tuple[float, ...]:
    lo, hi = (list(c) for c in BODY_BOXES[body])
    axis, side = "xyz".index(face[0]), int(face[1])
    value = (lo, hi)[side][axis]
    lo[axis] = hi[axis] = value
    return (*(v - eps for v in lo), *(v + eps for v in hi))


@contextlib.contextmanager
def _gmsh_model():
    """A fresh gmsh model "two_beams", quiet; gmsh finalised afterwards if started here."""
    import gmsh

    initialised_here = not gmsh.isInitialized()
    if initialised_here:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("two_beams")
        yield
    finally:
        if initialised_here:
            gmsh.finalize()


def _generate(level: int, h: float | None, msh_path: Path | None) -> dict[str, object]:
    """Build and mesh the gmsh OCC fragment of the cubes (rank 0 only): P1 tetrahedra of size
    h, or (h None) transfinite hexahedra per cube, the structured generator before
    ``_tensor_mesh`` (kept for the test that compares the two). Returns the mesh arrays."""
    import gmsh

    structured = h is None
    edge = 1.0 / level
    eps = 1e-6 * edge
    with _gmsh_model():
        occ = gmsh.model.occ
        boxes = _subdomain_boxes(level)
        tags = [occ.addBox(*corner, edge, edge, edge) for _, corner in boxes]
        _, out_map = occ.fragment([(3, tags[0])], [(3, t) for t in tags[1:]])
        occ.synchronize()
        volumes = [m[0][1] for m in out_map]
        body_of = np.array([b for b, _ in boxes], dtype=np.int32)
        for s, v in enumerate(volumes):
            gmsh.model.addPhysicalGroup(3, [v], tag=s + 1, name=f"subdomain_{s}")
        face_tags: dict[str, list[int]] = {}
        for b in sorted(BODY_BOXES):
            for face in FACE_NAMES:
                name = "contact" if (b, face) in CONTACT_FACES else f"{b}{face}"
                if name in face_tags:
                    continue
                ents = gmsh.model.getEntitiesInBoundingBox(*_face_box(b, face, eps), dim=2)
                face_tags[name] = [t for _, t in ents]
        for i, (name, surfs) in enumerate(sorted(face_tags.items())):
            gmsh.model.addPhysicalGroup(2, surfs, tag=i + 1, name=name)

        if structured:
            for _, c in gmsh.model.getEntities(1):
                gmsh.model.mesh.setTransfiniteCurve(c, CELLS_PER_EDGE + 1)
            for _, s in gmsh.model.getEntities(2):
                gmsh.model.mesh.setTransfiniteSurface(s)
                gmsh.model.mesh.setRecombine(2, s)
            for _, v in gmsh.model.getEntities(3):
                gmsh.model.mesh.setTransfiniteVolume(v)
        else:
            gmsh.option.setNumber("Mesh.MeshSizeMin", h)
            gmsh.option.setNumber("Mesh.MeshSizeMax", h)
        gmsh.model.mesh.generate(3)
        if msh_path is not None:
            msh_path.parent.mkdir(parents=True, exist_ok=True)
            gmsh.write(str(msh_path))

        node_tags, coords, _ = gmsh.model.mesh.getNodes()
        index = np.zeros(int(node_tags.max()) + 1, dtype=np.int64)
        index[node_tags.astype(np.int64)] = np.arange(len(node_tags))
        points = coords.reshape(-1, 3)
        cell_type, vtype, ftype = (("hexahedron", _GMSH_HEX, _GMSH_QUAD) if structured
                                   else ("tetrahedron", _GMSH_TET, _GMSH_TRI))
        cells, cell_sub = [], []
        for s, v in enumerate(volumes):
            nodes = gmsh.model.mesh.getElementsByType(vtype, v)[1]
            c = index[nodes.astype(np.int64)].reshape(-1, 8 if structured else 4)
            cells.append(c[:, _HEX_PERM] if structured else c)
            cell_sub.append(np.full(len(c), s, dtype=np.int32))
        facets = {}
        for name, surfs in face_tags.items():
            parts = [index[gmsh.model.mesh.getElementsByType(ftype, t)[1].astype(np.int64)]
                     for t in surfs]
            f = np.concatenate(parts).reshape(-1, 4 if structured else 3)
            facets[name] = f[:, _QUAD_PERM] if structured else f
    used = np.unique(np.concatenate([c.ravel() for c in cells]))
    renumber = np.full(len(points), -1, dtype=np.int64)
    renumber[used] = np.arange(len(used))
    return dict(
        level=level,
        cell_type=cell_type,
        points=points[used],
        cells=renumber[np.concatenate(cells)],
        cell_subdomain=np.concatenate(cell_sub),
        subdomain_body=body_of,
        facets={k: renumber[v] for k, v in facets.items()},
    )


def _tensor_mesh(level: int) -> dict[str, object]:
    """The structured hexahedral mesh as numpy arrays (no gmsh): ``lattice.BeamLattice``."""
    from orthofric.lattice import BeamLattice  # it builds on this module's conventions

    return BeamLattice(level).whole()


def _write_msh(data: dict[str, object], path: Path) -> None:
    """Write a structured mesh's arrays as a gmsh .msh: one discrete volume and physical group
    per subdomain ("subdomain_<s>"), one discrete surface and physical group per named face,
    as the OCC path names them."""
    import gmsh

    points, cells = data["points"], data["cells"]
    with _gmsh_model():
        n_sub = len(data["subdomain_body"])
        order = np.argsort(data["cell_subdomain"], kind="stable")
        bounds = np.searchsorted(data["cell_subdomain"][order], np.arange(n_sub + 1))
        for s in range(n_sub):
            gmsh.model.addDiscreteEntity(3, s + 1)
        gmsh.model.mesh.addNodes(3, 1, np.arange(1, len(points) + 1), points.ravel())
        for s in range(n_sub):
            sel = order[bounds[s]:bounds[s + 1]]
            gmsh.model.mesh.addElementsByType(s + 1, _GMSH_HEX, sel + 1,
                                              (cells[sel][:, _HEX_PERM] + 1).ravel())
            gmsh.model.addPhysicalGroup(3, [s + 1], tag=s + 1, name=f"subdomain_{s}")
        next_cell = len(cells) + 1
        for i, (name, f) in enumerate(sorted(data["facets"].items())):
            gmsh.model.addDiscreteEntity(2, i + 1)
            gmsh.model.mesh.addElementsByType(i + 1, _GMSH_QUAD,
                                              np.arange(next_cell, next_cell + len(f)),
                                              (f[:, _QUAD_PERM] + 1).ravel())
            next_cell += len(f)
            gmsh.model.addPhysicalGroup(2, [i + 1], tag=i + 1, name=name)
        path.parent.mkdir(parents=True, exist_ok=True)
        gmsh.write(str(path))


def build_mesh(
    level: int,
    h: float | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
    msh_path: Path | str | None = None,
) -> TwoBeamMesh:
    """Mesh the two beams decomposed at level k (collective for tetrahedra: gmsh runs on
    rank 0 and the arrays are broadcast; the structured mesh is computed on every rank).

    Args:
        level: decomposition level k; each body is cut into 2k x k x k cubes of edge 1/k.
        h: None for the structured Q1 mesh (10^3 hexahedra per cube, k in
            ``STRUCTURED_LEVELS``); a positive size for unstructured P1 tetrahedra.
        comm: communicator over which the arrays are broadcast (tetrahedra), or whose rank 0
            writes ``msh_path``.
        msh_path: optional path to write the gmsh .msh file (with physical groups).

    Returns:
        The replicated mesh arrays.
    """
    check_level(level, structured=h is None)
    if h is not None and not (np.isfinite(h) and 0.0 < h <= 1.0 / level):
        raise ValueError(f"h must be a positive mesh size <= the subdomain edge 1/k = "
                         f"{1.0 / level:g}, got {h!r}")
    start = time.perf_counter()
    if h is None:  # the same arrays on every rank, computed where they are needed
        data = _tensor_mesh(level)
        if msh_path is not None and comm.rank == 0:
            _write_msh(data, Path(msh_path))
    else:
        data = None
        if comm.rank == 0:
            data = _generate(level, h, None if msh_path is None else Path(msh_path))
        data = comm.bcast(data, root=0)
    log.info("mesh: level %d, %d nodes, %d %s cells in %.2f s", level, len(data["points"]),
             len(data["cells"]), data["cell_type"], time.perf_counter() - start)
    return TwoBeamMesh(**data)
