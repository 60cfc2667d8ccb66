"""The mesh record: a gmsh model with named physical groups, read into replicated arrays.

gmsh runs on rank 0 only (a .geo is meshed in 3D on load) and the arrays are broadcast
(collective). Cells are Q1 hexahedra or P1 tetrahedra in dolfinx vertex order; each physical
volume is a set of cells, each physical surface a set of facets (node indices into
``points``). Nodes are those of the file: a conforming (fragmented) model shares the nodes of
an interface between volumes, separate volumes have their own nodes.

``MeshRecord`` has the attributes of :class:`orthofric.benchmarks.two_beams.mesh.TwoBeamMesh` that
the TFETI
path reads (points, cells, cell_subdomain, subdomain_body, facets), so the same decomposition,
tearing and dual serve both.
"""

from __future__ import annotations

from mpi4py import MPI

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph

from orthofric.fem.mesh import CELL_FACES, FaceIndex, SubdomainMesh
from orthofric.model.problem import Group, ProblemError

log = logging.getLogger(__name__)

GMSH_TYPES = {5: ("hexahedron", 3, 8), 4: ("tetrahedron", 3, 4), 3: ("quadrilateral", 2, 4),
              2: ("triangle", 2, 3)}
"""gmsh element type -> (cell type, dimension, vertices) of the cells orthofric reads."""
GMSH_CODE = {name: code for code, (name, _, _) in GMSH_TYPES.items()}
"""Cell type -> gmsh element type."""
GMSH_TO_DOLFINX = {"hexahedron": np.array([0, 1, 3, 2, 4, 5, 7, 6]),
                   "quadrilateral": np.array([0, 1, 3, 2]),
                   "tetrahedron": np.arange(4), "triangle": np.arange(3)}
"""gmsh -> dolfinx vertex order (tensor-product order for quadrilaterals/hexahedra); each is
its own inverse, so it also takes dolfinx's order to gmsh's."""
FACET_TYPE = {"hexahedron": "quadrilateral", "tetrahedron": "triangle"}


@dataclass(frozen=True)
class PhysicalGroup:
    """A physical group of the gmsh model: name ("" if unnamed), dimension and number."""

    name: str
    dim: int
    tag: int

    @property
    def label(self) -> str:
        """The name, or the number when the group has no name."""
        return self.name or str(self.tag)


@dataclass(frozen=True)
class GmshModel:
    """The arrays of a gmsh model with physical groups (replicated).

    Attributes:
        cell_type: "hexahedron" or "tetrahedron".
        points: (n_nodes, 3) coordinates of the nodes used by the cells.
        cells: (n_cells, 8 or 4) node indices, dolfinx vertex order.
        cell_entity: (n_cells,) gmsh volume entity of each cell.
        groups: the physical groups (dimension 3 and 2).
        group_cells: physical volume label -> sorted cell indices.
        group_facets: physical surface label -> (n_facets, 4 or 3) node indices.
    """

    cell_type: str
    points: np.ndarray
    cells: np.ndarray
    cell_entity: np.ndarray
    groups: tuple[PhysicalGroup, ...]
    group_cells: dict[str, np.ndarray]
    group_facets: dict[str, np.ndarray]

    def group(self, ref: Group, dim: int, where: str) -> PhysicalGroup:
        """The physical group named or numbered ``ref`` of dimension ``dim``, or a one-line
        ProblemError naming ``where`` (unknown group, or a group of another dimension)."""
        what = {3: "a physical volume", 2: "a physical surface"}[dim]
        for by_name in (True, False):
            found = [g for g in self.groups
                     if (g.name == ref if by_name else (isinstance(ref, int) and g.tag == ref))]
            if by_name and not isinstance(ref, str):
                continue
            for g in found:
                if g.dim == dim:
                    return g
            if found:
                raise ProblemError(f"{where}: group {ref!r} has dimension {found[0].dim}; "
                                   f"expected {what}")
        known = sorted(g.label for g in self.groups if g.dim == dim)
        raise ProblemError(f"{where}: unknown group {ref!r}; expected {what} of the mesh, one "
                           f"of {known}")

    @property
    def facet_type(self) -> str:
        """Cell type of the facets."""
        return FACET_TYPE[self.cell_type]

    def groups_only(self) -> GmshModel:
        """The same model without its arrays (zero-size): what a discretised model keeps for
        looking groups up, the cells and facets being in its ``MeshRecord``."""
        empty = np.zeros((0, self.cells.shape[1]), dtype=self.cells.dtype)
        return GmshModel(self.cell_type, np.zeros((0, 3)), empty,
                         np.zeros(0, dtype=self.cell_entity.dtype), self.groups, {}, {})


def _read(path: Path) -> dict:
    """Read (and for a .geo, mesh) the gmsh model on this rank; return the arrays."""
    import gmsh

    initialised_here = not gmsh.isInitialized()
    if initialised_here:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.clear()
        try:
            gmsh.open(str(path))
            if path.suffix == ".geo":
                gmsh.model.mesh.generate(3)
        except Exception as exc:  # gmsh raises a bare Exception with its last error
            raise ProblemError(f"mesh: file: gmsh cannot read {str(path)!r} ({exc})") from None
        node_tags, coords, _ = gmsh.model.mesh.getNodes()
        index = np.zeros(int(node_tags.max(initial=0)) + 1, dtype=np.int64)
        index[node_tags.astype(np.int64)] = np.arange(len(node_tags))
        points = coords.reshape(-1, 3)
        groups = []
        for dim, tag in gmsh.model.getPhysicalGroups():
            if dim in (2, 3):
                groups.append(PhysicalGroup(gmsh.model.getPhysicalName(dim, tag), dim, tag))
        entity_elements: dict[tuple[int, int], tuple[int, np.ndarray]] = {}

        def elements(dim: int, entity: int) -> tuple[int, np.ndarray]:
            if (dim, entity) not in entity_elements:
                types, _, nodes = gmsh.model.mesh.getElements(dim, entity)
                if len(types) == 0:
                    entity_elements[dim, entity] = (-1, np.zeros((0, 0), dtype=np.int64))
                elif len(types) > 1 or int(types[0]) not in GMSH_TYPES:
                    raise ProblemError(f"mesh: file: expected linear hexahedra or tetrahedra "
                                       f"(and their quadrilateral or triangle facets), got "
                                       f"gmsh element types {list(map(int, types))} on "
                                       f"entity ({dim}, {entity})")
                else:
                    name, _, nv = GMSH_TYPES[int(types[0])]
                    conn = index[nodes[0].astype(np.int64)].reshape(-1, nv)
                    entity_elements[dim, entity] = (int(types[0]), conn[:, GMSH_TO_DOLFINX[name]])
            return entity_elements[dim, entity]

        cell_blocks, entity_of, volume_entities = [], [], {}
        for g in groups:
            if g.dim == 3:
                volume_entities[g] = [int(e) for e in
                                      gmsh.model.getEntitiesForPhysicalGroup(3, g.tag)]
        for ent in sorted({e for ents in volume_entities.values() for e in ents}):
            gtype, conn = elements(3, ent)
            cell_blocks.append((gtype, conn))
            entity_of.append(np.full(len(conn), ent, dtype=np.int32))
        cell_types = {t for t, c in cell_blocks if len(c)}
        if len(cell_types) != 1:
            raise ProblemError(f"mesh: file: expected one 3D cell type (hexahedra or "
                               f"tetrahedra) in the physical volumes, got gmsh types "
                               f"{sorted(cell_types)}")
        cell_type = GMSH_TYPES[cell_types.pop()][0]
        # a partitioned file lists the parent volume (no elements) beside its partitions
        cells = np.concatenate([c for _, c in cell_blocks if len(c)])
        cell_entity = np.concatenate(entity_of)
        starts = np.cumsum([0] + [len(c) for _, c in cell_blocks])
        entity_start = dict(zip(sorted({e for v in volume_entities.values() for e in v}),
                                starts, strict=False))
        group_cells = {}
        for g, ents in volume_entities.items():
            group_cells[g.label] = np.sort(np.concatenate(
                [np.arange(entity_start[e], entity_start[e] + len(elements(3, e)[1]))
                 for e in ents] + [np.zeros(0, dtype=np.int64)]))
        group_facets = {}
        nv_facet = CELL_FACES[cell_type].shape[1]
        for g in groups:
            if g.dim != 2:
                continue
            parts = [elements(2, int(e))[1]
                     for e in gmsh.model.getEntitiesForPhysicalGroup(2, g.tag)]
            parts = [p for p in parts if len(p)]
            if any(p.shape[1] != nv_facet for p in parts):
                raise ProblemError(f"mesh: file: surface group {g.label!r} has facets that are "
                                   f"not {FACET_TYPE[cell_type]}s of the {cell_type} cells; "
                                   f"expected the surface meshed like the volume's faces "
                                   f"(e.g. recombined for hexahedra)")
            group_facets[g.label] = (np.concatenate(parts) if parts
                                     else np.zeros((0, nv_facet), dtype=np.int64))
    finally:
        if initialised_here:
            gmsh.finalize()
    used = np.unique(cells)
    renumber = np.full(len(points), -1, dtype=np.int64)
    renumber[used] = np.arange(len(used))
    facets = {}
    for name, f in group_facets.items():
        f = renumber[f]
        if np.any(f < 0):
            raise ProblemError(f"mesh: file: surface group {name!r} has nodes that belong to "
                               f"no cell of a physical volume; expected a surface of a body "
                               f"(put its volume in a Physical Volume, or leave the surface "
                               f"out)")
        facets[name] = f
    return dict(cell_type=cell_type, points=points[used], cells=renumber[cells],
                cell_entity=cell_entity, groups=tuple(groups), group_cells=group_cells,
                group_facets=facets)


def read_gmsh(path: Path | str, comm: MPI.Comm = MPI.COMM_WORLD) -> GmshModel:
    """Read a gmsh .msh (or mesh a .geo) with its physical groups (collective; gmsh on rank 0).

    Refusals (ProblemError) are raised on every rank.
    """
    path = Path(path)
    data, error = None, None
    if comm.rank == 0:
        if not path.is_file():
            error = f"mesh: file: no such file {str(path)!r}"
        else:
            try:
                data = _read(path)
            except ProblemError as exc:
                error = str(exc)
    data, error = comm.bcast((data, error), root=0)
    if error is not None:
        raise ProblemError(error)
    return GmshModel(**data)


# ---- faces, adjacency, partitions -----------------------------------------------------------
def _cell_graph(index: FaceIndex, mask: np.ndarray) -> sp.csr_matrix:
    """Adjacency of the cells in ``mask`` through shared faces (in their own numbering)."""
    adj = index.cells
    keep = (adj[:, 1] >= 0) & mask[np.maximum(adj[:, 0], 0)] & mask[np.maximum(adj[:, 1], 0)]
    local = np.cumsum(mask) - 1
    a, b = local[adj[keep, 0]], local[adj[keep, 1]]
    n = int(mask.sum())
    g = sp.coo_matrix((np.ones(2 * len(a)), (np.r_[a, b], np.r_[b, a])), shape=(n, n))
    return g.tocsr()


SCOTCH_THREADS = "SCOTCH_PTHREAD_NUMBER"
"""The environment variable of SCOTCH 7's thread count. With more than one thread its
partition changes from run to run despite the fixed seed (seen on examples/punch: 8,667, 8,685
and 8,700 primal dofs, 491-981 F applications, from one problem file), so one thread is the
default; a value set by the user is kept."""


def partition_cells(graph: sp.csr_matrix, n_parts: int) -> np.ndarray:
    """Part 0..n_parts-1 of each vertex of ``graph`` by the SCOTCH partitioner dolfinx ships,
    deterministic: one SCOTCH thread unless ``$SCOTCH_PTHREAD_NUMBER`` says otherwise."""
    if n_parts == 1 or graph.shape[0] == 0:
        return np.zeros(graph.shape[0], dtype=np.int64)
    os.environ.setdefault(SCOTCH_THREADS, "1")
    import dolfinx.cpp.graph
    import dolfinx.graph

    adjacency = dolfinx.cpp.graph.AdjacencyList_int64(graph.indices.astype(np.int64),
                                                      graph.indptr.astype(np.int32))
    parts = dolfinx.graph.partitioner_scotch(seed=0)(MPI.COMM_SELF, n_parts, adjacency, False)
    return np.asarray(parts.array, dtype=np.int64)


def box_parts(centroids: np.ndarray, boxes: tuple[int, int, int], lo: np.ndarray,
              hi: np.ndarray) -> np.ndarray:
    """Part of each cell by the box of its centroid: the body's bounding box [lo, hi] cut
    into nx x ny x nz equal boxes, numbered x fastest, empty boxes dropped and the rest
    renumbered 0.. in that order. Deterministic; on a structured mesh whose cell faces lie on
    the box boundaries the parts are translates of each other."""
    n = np.asarray(boxes, dtype=np.int64)
    span = np.where(hi > lo, hi - lo, 1.0)
    ijk = np.clip(np.floor((centroids - lo) / span * n).astype(np.int64), 0, n - 1)
    flat = ijk[:, 0] + n[0] * (ijk[:, 1] + n[1] * ijk[:, 2])
    return np.unique(flat, return_inverse=True)[1].ravel()


def connected_parts(graph: sp.csr_matrix, parts: np.ndarray) -> np.ndarray:
    """Split every part into its face-connected pieces (a subdomain must be connected for
    its kernel to be the six rigid modes); parts renumbered 0.. in order of first vertex."""
    same = parts[graph.tocoo().row] == parts[graph.tocoo().col]
    coo = graph.tocoo()
    g = sp.coo_matrix((np.ones(same.sum()), (coo.row[same], coo.col[same])), shape=graph.shape)
    _, labels = scipy.sparse.csgraph.connected_components(g, directed=False)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    return rank[inverse]


@dataclass(frozen=True)
class MeshRecord(SubdomainMesh):
    """The cells of the bodies cut into subdomains, with the facet groups (replicated).

    Attributes:
        cell_type: "hexahedron" or "tetrahedron".
        points: (n_nodes, 3) coordinates; nodes shared by bodies in a conforming model.
        cells: (n_cells, 8 or 4) node indices (dolfinx order), cells of the bodies only.
        cell_subdomain: (n_cells,) subdomain of each cell; subdomains of body 0 first.
        subdomain_body: (n_subdomains,) body index (order of ``Problem.bodies``).
        facets: surface group label -> (n_facets, 4 or 3) node indices.
        body_names: label of the physical volume of each body.
    """

    body_names: tuple[str, ...]
    level: int | None = None


def mesh_record(model: GmshModel, body_groups: list[PhysicalGroup],
                subdomains: list[int | str]) -> MeshRecord:
    """Cut each body (a physical volume) into subdomains: ``n`` parts by the graph
    partitioner, ``"mesh"``: one per geometric volume of the group, or (nx, ny, nz): boxes of
    the body's bounding box (``box_parts``); disconnected parts are split. Cells of no body
    are left out (serial; call with the same data on every rank)."""
    cell_body = np.full(len(model.cells), -1, dtype=np.int64)
    for b, g in enumerate(body_groups):
        sel = model.group_cells[g.label]
        if np.any(cell_body[sel] >= 0):
            other = body_groups[int(cell_body[sel][cell_body[sel] >= 0][0])].label
            raise ProblemError(f"body {g.label!r}: group: shares cells with body {other!r}; "
                               f"expected disjoint physical volumes")
        cell_body[sel] = b
    keep = np.flatnonzero(cell_body >= 0)
    cells, cell_body, entity = model.cells[keep], cell_body[keep], model.cell_entity[keep]
    index = FaceIndex.build(cells, model.cell_type)
    cell_sub = np.zeros(len(cells), dtype=np.int64)
    subdomain_body, offset = [], 0
    for b, n in enumerate(subdomains):
        mask = cell_body == b
        graph = _cell_graph(index, mask)
        if n == "mesh":
            parts = np.unique(entity[mask], return_inverse=True)[1].ravel()
        elif isinstance(n, tuple):
            corners = model.points[cells[mask]]  # (cells, nodes per cell, 3)
            parts = box_parts(corners.mean(axis=1), n, corners.min(axis=(0, 1)),
                              corners.max(axis=(0, 1)))
        else:
            if n > mask.sum():
                raise ProblemError(f"body {body_groups[b].label!r}: subdomains: expected at "
                                   f"most the {int(mask.sum())} cells of the body, got {n}")
            parts = partition_cells(graph, int(n))
        parts = connected_parts(graph, parts)
        n_parts = int(parts.max()) + 1
        cell_sub[mask] = offset + parts
        subdomain_body += [b] * n_parts
        offset += n_parts
    used = np.unique(cells)
    renumber = np.full(len(model.points), -1, dtype=np.int64)
    renumber[used] = np.arange(len(used))
    facets = {}
    for name, f in model.group_facets.items():
        f = renumber[f]
        facets[name] = f[np.all(f >= 0, axis=1)]
    return MeshRecord(model.cell_type, model.points[used], renumber[cells], cell_sub,
                      np.array(subdomain_body, dtype=np.int64), facets,
                      tuple(g.label for g in body_groups))
