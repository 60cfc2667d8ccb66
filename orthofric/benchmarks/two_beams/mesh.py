"""Meshes of the two-beam benchmark, decomposed into cubic subdomains.

Each body (``problem.BODY_BOXES``) is cut into 2k x k x k cubes of edge H = 1/k, the
subdomains; the clamped faces, loaded faces and the contact face Γc are named. Two meshes:

- structured (``build_mesh(k)``, k in ``STRUCTURED_LEVELS``): 10 x 10 x 10 trilinear hexahedra
  per cube, H/h = 10, the paper's discretisation (Table 1). The mesh is known in closed form
  (``benchmarks.two_beams.lattice.BeamLattice``): every node, cell, subdomain and node number
  follows
  from integer lattice coordinates, so any rank makes the piece of its subdomains alone,
  with no communication and without the rest of the mesh
  (``benchmarks.two_beams.problem.LatticeSource``;
  half of level 8 in 0.8 s); ``BeamLattice.whole()`` is the whole mesh. gmsh is bypassed
  because meshing even
  one transfinite box per body and reading its nodes and hexahedra back took 8.4 s at level 8
  (before the subdomains and faces are found), and the OCC fragment of 2k³ cube volumes it
  replaces (``_generate``, kept for the test that checks both give the same mesh) took 3.7 s
  at level 4 and 30 s at level 6 (BENCHMARKS.md, "Scaling to level 8"). gmsh still writes the
  .msh when one is asked for (``_write_msh``: discrete entities, one volume per subdomain,
  the same physical groups);
- unstructured (``build_mesh(k, h=...)``): P1 tetrahedra of size about h, the paper's
  formulation, by the gmsh OCC fragment of the cubes (rank 0; the arrays are broadcast).

The mesh is conforming at subdomain interfaces and at Γc: the two bodies share the nodes of
Γc. The two-body (torn at Γc) node numbering is derived from it by ``body_numbering``.
"""

from __future__ import annotations

from mpi4py import MPI

import contextlib
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import dolfinx
import numpy as np

from orthofric.benchmarks.two_beams.cases import (
    BODY_BOXES,
    CELLS_PER_EDGE,
    CONTACT_FACES,
    FACE_NAMES,
    check_level,
)
from orthofric.fem.elasticity import create_dolfinx_mesh, node_facet_tags
from orthofric.fem.mesh import (
    SubdomainMesh,
    body_numbering,
)
from orthofric.model.mesh import GMSH_CODE, GMSH_TO_DOLFINX

log = logging.getLogger(__name__)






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
        cell_type, facet_type = (("hexahedron", "quadrilateral") if structured
                                 else ("tetrahedron", "triangle"))
        vtype, ftype = GMSH_CODE[cell_type], GMSH_CODE[facet_type]
        cells, cell_sub = [], []
        for s, v in enumerate(volumes):
            nodes = gmsh.model.mesh.getElementsByType(vtype, v)[1]
            c = index[nodes.astype(np.int64)].reshape(-1, 8 if structured else 4)
            cells.append(c[:, GMSH_TO_DOLFINX["hexahedron"]] if structured else c)
            cell_sub.append(np.full(len(c), s, dtype=np.int32))
        facets = {}
        for name, surfs in face_tags.items():
            parts = [index[gmsh.model.mesh.getElementsByType(ftype, t)[1].astype(np.int64)]
                     for t in surfs]
            f = np.concatenate(parts).reshape(-1, 4 if structured else 3)
            facets[name] = f[:, GMSH_TO_DOLFINX["quadrilateral"]] if structured else f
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
    from orthofric.benchmarks.two_beams.lattice import BeamLattice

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
            to_gmsh = GMSH_TO_DOLFINX["hexahedron"]  # its own inverse
            gmsh.model.mesh.addElementsByType(s + 1, GMSH_CODE["hexahedron"], sel + 1,
                                              (cells[sel][:, to_gmsh] + 1).ravel())
            gmsh.model.addPhysicalGroup(3, [s + 1], tag=s + 1, name=f"subdomain_{s}")
        next_cell = len(cells) + 1
        for i, (name, f) in enumerate(sorted(data["facets"].items())):
            gmsh.model.addDiscreteEntity(2, i + 1)
            gmsh.model.mesh.addElementsByType(i + 1, GMSH_CODE["quadrilateral"],
                                              np.arange(next_cell, next_cell + len(f)),
                                              (f[:, GMSH_TO_DOLFINX["quadrilateral"]] + 1).ravel())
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

def tagged_dolfinx_mesh(
    mesh: TwoBeamMesh,
) -> tuple[dolfinx.mesh.Mesh, dolfinx.mesh.MeshTags, dolfinx.mesh.MeshTags, dict[str, int]]:
    """The two-body mesh (torn at Γc) as a serial dolfinx mesh with subdomain and face tags.

    Cells are tagged subdomain + 1; facets by face name, tag i + 1 for the i-th name in sorted
    order (returned as a legend); "contact" facets are those of Ω¹'s side of Γc. Node order
    of the input is ``body_numbering(mesh)``.
    """
    numbering = body_numbering(mesh)
    msh = create_dolfinx_mesh(mesh.cell_type, mesh.points[numbering.mesh_node], numbering.cells)
    tdim = msh.topology.dim
    cell_tags = dolfinx.mesh.meshtags(
        msh, tdim, np.arange(len(mesh.cells), dtype=np.int32),
        (mesh.cell_subdomain[np.asarray(msh.topology.original_cell_index)] + 1).astype(np.int32))
    names = sorted(mesh.facets)
    entities, values = [], []
    for i, name in enumerate(names):
        body = 1 if name == "contact" else int(name[0])
        facets = mesh.facets[name]
        entities.append(numbering.primal_node(body, facets.ravel()).reshape(facets.shape))
        values.append(np.full(len(facets), i + 1, dtype=np.int32))
    facet_tags = node_facet_tags(msh, len(numbering.mesh_node), np.concatenate(entities),
                                 np.concatenate(values))
    cell_tags.name, facet_tags.name = "subdomains", "faces"
    return msh, cell_tags, facet_tags, {name: i + 1 for i, name in enumerate(names)}

