"""The structured two-beam mesh in closed form (``BeamLattice``), so that any part of it is
made without the rest: a rank's subdomains (``piece``), the cells along the boundary that
rank 0 checks a problem on (``boundary_layer``), or the whole mesh (``whole``, what
``benchmarks.two_beams.mesh.build_mesh`` returns). The conventions (body boxes, face names, vertex
order,
10 cells per subdomain edge) are those of ``benchmarks.two_beams.mesh``.
"""

from __future__ import annotations

import itertools

import numpy as np

from orthofric.benchmarks.two_beams.cases import (
    BODY_BOXES,
    CELLS_PER_EDGE,
    CONTACT_FACES,
    FACE_NAMES,
    check_level,
)
from orthofric.fem.mesh import CELL_FACES

_VERTEX_BITS = np.array([[i & 1, (i >> 1) & 1, i >> 2] for i in range(8)])
"""Lattice offsets (x, y, z) of the 8 vertices of a cell from its vertex 0, dolfinx order."""


class BeamLattice:
    """The structured two-beam mesh in closed form, so that any part of it is made without the
    rest: every body box is a block of the lattice of spacing h = 1/(10 k), and each node,
    cell and number follows from lattice coordinates (integers, z fastest).

    - subdomain s: body i (0-based, bodies in ascending order) and cube c, numbered body by
      body with x fastest (``_subdomain_boxes``); its 10³ cells in lattice order;
    - primal node (``BodyNumbering``): offset of body i + the node's index in its box;
    - mesh node (the conforming mesh, Γc shared): the number of lattice nodes of the union of
      the boxes before it, by inclusion-exclusion over the boxes (``mesh_node``).

    ``whole()`` is the whole mesh (``build_mesh``), ``piece(subdomains)`` a rank's cells on
    the body numbering, ``boundary_layer()`` the cells touching a body's boundary (where the
    named faces and Γc are), for checking a problem without the volume.
    """

    def __init__(self, level: int) -> None:
        check_level(level, structured=True)
        self.level = int(level)
        self.n = CELLS_PER_EDGE * self.level  # cells per metre
        corners = np.array([BODY_BOXES[b] for b in sorted(BODY_BOXES)])  # (n_bodies, 2, 3)
        self.origin = corners[:, 0].min(axis=0)
        self.boxes = np.rint((corners - self.origin) * self.n).astype(np.int64)
        if not np.allclose(self.boxes / self.n + self.origin, corners, rtol=0.0, atol=1e-12):
            raise ValueError(f"BODY_BOXES: corners must lie on the grid of spacing 1/(10 k) "
                             f"at level {level}")
        self.node_shape = self.boxes[:, 1] - self.boxes[:, 0] + 1  # nodes per axis of a box
        self.cubes = (self.boxes[:, 1] - self.boxes[:, 0]) // CELLS_PER_EDGE  # cubes per axis
        box_nodes = np.prod(self.node_shape, axis=1)
        self.node_offsets = np.concatenate([[0], np.cumsum(box_nodes)])  # primal, per body
        self.sub_offsets = np.concatenate([[0], np.cumsum(np.prod(self.cubes, axis=1))])

    @property
    def n_bodies(self) -> int:
        return len(self.boxes)

    @property
    def n_subdomains(self) -> int:
        return int(self.sub_offsets[-1])

    @property
    def n_primal_nodes(self) -> int:
        return int(self.node_offsets[-1])

    @property
    def subdomain_body(self) -> np.ndarray:
        """(n_subdomains,) body index (0-based) of each subdomain."""
        return np.repeat(np.arange(self.n_bodies), np.diff(self.sub_offsets))

    def body_of_primal(self, primal: np.ndarray) -> np.ndarray:
        """Body index of primal nodes."""
        return np.searchsorted(self.node_offsets, primal, side="right") - 1

    def primal(self, body: np.ndarray, lattice: np.ndarray) -> np.ndarray:
        """Primal node of lattice nodes (k, 3) as nodes of ``body`` (k,) or a scalar."""
        body = np.broadcast_to(np.asarray(body), (len(lattice),))
        local = lattice - self.boxes[body, 0]
        shape = self.node_shape[body]
        return self.node_offsets[body] + (local[:, 0] * shape[:, 1] + local[:, 1]) * shape[:, 2] \
            + local[:, 2]

    def lattice_of(self, primal: np.ndarray) -> np.ndarray:
        """(k, 3) lattice coordinates of primal nodes."""
        body = self.body_of_primal(primal)
        local = np.asarray(primal) - self.node_offsets[body]
        shape = self.node_shape[body]
        z = local % shape[:, 2]
        y = (local // shape[:, 2]) % shape[:, 1]
        x = local // (shape[:, 2] * shape[:, 1])
        return np.stack([x, y, z], axis=1) + self.boxes[body, 0]

    def points(self, lattice: np.ndarray) -> np.ndarray:
        """Coordinates (m) of lattice nodes."""
        return lattice / self.n + self.origin

    def mesh_node(self, lattice: np.ndarray) -> np.ndarray:
        """Conforming-mesh node of lattice nodes of the union of the boxes: how many of its
        nodes come before, in lattice order (inclusion-exclusion over the boxes, whose
        intersections are boxes too)."""
        count = np.zeros(len(lattice), dtype=np.int64)
        for r in range(1, self.n_bodies + 1):
            for subset in itertools.combinations(range(self.n_bodies), r):
                lo = self.boxes[list(subset), 0].max(axis=0)
                hi = self.boxes[list(subset), 1].min(axis=0)
                if np.any(hi < lo):
                    continue
                count += (-1) ** (r + 1) * _box_nodes_before(lo, hi, lattice)
        return count

    def cells(self, subdomains: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The cells of the given subdomains, subdomain by subdomain, each in lattice order:
        (lattice coordinates of vertex 0 (k, 3), body (k,), subdomain (k,))."""
        subdomains = np.asarray(subdomains, dtype=np.int64)
        body = self.body_of_subdomain(subdomains)
        local = subdomains - self.sub_offsets[body]
        nx, ny = self.cubes[body, 0], self.cubes[body, 1]
        cube = np.stack([local % nx, (local // nx) % ny, local // (nx * ny)], axis=1)
        corner = self.boxes[body, 0] + CELLS_PER_EDGE * cube  # (n_sub, 3)
        m = np.arange(CELLS_PER_EDGE)
        offsets = np.stack(np.meshgrid(m, m, m, indexing="ij"), axis=-1).reshape(-1, 3)
        first = (corner[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
        per = len(offsets)
        return first, np.repeat(body, per), np.repeat(subdomains, per)

    def body_of_subdomain(self, subdomains: np.ndarray) -> np.ndarray:
        return np.searchsorted(self.sub_offsets, subdomains, side="right") - 1

    def corner_offsets(self, body: np.ndarray) -> np.ndarray:
        """(k, 8) primal-node offsets of the 8 vertices of a cell from its vertex 0 (dolfinx
        order) in the box of each ``body``."""
        bits = _VERTEX_BITS[None]
        shape = self.node_shape[body]
        return (bits[..., 0] * shape[:, 1, None] + bits[..., 1]) * shape[:, 2, None] \
            + bits[..., 2]

    def primal_cells(self, first: np.ndarray, body: np.ndarray) -> np.ndarray:
        """(k, 8) primal nodes of cells given by vertex 0 and body."""
        return self.primal(body, first)[:, None] + self.corner_offsets(body)

    def named_facets(self, first: np.ndarray, body: np.ndarray, cells: np.ndarray
                     ) -> dict[str, np.ndarray]:
        """The named faces ("<body><face>", "contact" for Γc) among the faces of the given
        cells (vertex 0, body, and their (k, 8) vertices in any numbering), in cell order."""
        facets: dict[str, np.ndarray] = {}
        for i, b in enumerate(sorted(BODY_BOXES)):
            mine = body == i
            for face in FACE_NAMES:
                name = "contact" if (b, face) in CONTACT_FACES else f"{b}{face}"
                if name in facets:
                    continue
                axis, side = "xyz".index(face[0]), int(face[1])
                plane = self.boxes[i, side, axis]
                on = mine & (first[:, axis] + side == plane)
                local = CELL_FACES["hexahedron"][2 * (2 - axis) + side]  # that side of a cell
                facets[name] = cells[on][:, local]
        return facets

    def vertices(self, first: np.ndarray) -> np.ndarray:
        """(k, 8, 3) lattice coordinates of the vertices of cells given by vertex 0."""
        return first[:, None, :] + _VERTEX_BITS[None, :, :]

    def piece(self, subdomains: np.ndarray) -> dict[str, object]:
        """The arrays of a ``decomposition.MeshPiece`` of the given subdomains (contiguous,
        ascending), made from their lattice coordinates alone."""
        first, body, cell_subdomain = self.cells(subdomains)
        cells = self.primal_cells(first, body)
        del first
        nodes = np.unique(cells)
        lattice = self.lattice_of(nodes)
        subdomains = np.asarray(subdomains, dtype=np.int64)
        return dict(cell_type="hexahedron", cells=cells, cell_subdomain=cell_subdomain,
                    nodes=nodes, points=self.points(lattice),
                    node_body=self.body_of_primal(nodes), node_mesh=self.mesh_node(lattice),
                    subdomains=subdomains,
                    subdomain_body=self.subdomain_body[subdomains],
                    n_subdomains=self.n_subdomains, n_primal_nodes=self.n_primal_nodes)

    def whole(self) -> dict[str, object]:
        """The whole conforming mesh as the arrays of a ``TwoBeamMesh`` (bodies 1, 2)."""
        first, body, cell_subdomain = self.cells(np.arange(self.n_subdomains))
        shape = self.boxes[:, 1].max(axis=0) + 1
        is_node = np.zeros(tuple(shape), dtype=bool)
        for lo, hi in self.boxes:
            is_node[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1] = True
        # mesh nodes by a table over the bounding lattice (5x faster here than ``mesh_node``
        # on every vertex; the tests check the two agree)
        renumber = np.cumsum(is_node.ravel()) - 1
        corners = np.ravel_multi_index(self.vertices(np.zeros((1, 3), dtype=np.int64))[0].T,
                                       tuple(shape))
        cells = renumber[np.ravel_multi_index(first.T, tuple(shape))[:, None] + corners]
        del renumber
        facets = self.named_facets(first, body, cells)
        points = self.points(np.argwhere(is_node))  # lattice order
        return dict(level=self.level, cell_type="hexahedron", points=points, cells=cells,
                    cell_subdomain=cell_subdomain.astype(np.int32),
                    subdomain_body=(self.subdomain_body + 1).astype(np.int32), facets=facets)

    def boundary_layer(self) -> dict[str, object]:
        """The cells with a vertex on the boundary of their body's box (every cell that
        touches a named face or Γc), on their own node numbering ordered as the mesh's:
        cell_subdomain (global), cell_body, cells, points, primal_cells (the cells on the
        body numbering), named facets."""
        firsts, bodies = [], []
        for i, (lo, hi) in enumerate(self.boxes):
            ranges = [np.arange(lo[a], hi[a]) for a in range(3)]
            x, y, z = np.meshgrid(*ranges, indexing="ij", sparse=True)
            on = ((x == lo[0]) | (x == hi[0] - 1) | (y == lo[1]) | (y == hi[1] - 1)
                  | (z == lo[2]) | (z == hi[2] - 1))
            firsts.append(np.argwhere(on) + lo)
            bodies.append(np.full(len(firsts[-1]), i))
        first, body = np.concatenate(firsts), np.concatenate(bodies)
        local = (first - self.boxes[body, 0]) // CELLS_PER_EDGE
        nx, ny = self.cubes[body, 0], self.cubes[body, 1]
        sub = self.sub_offsets[body] + local[:, 0] + nx * (local[:, 1] + ny * local[:, 2])
        order = np.lexsort((*(first[:, a] for a in (2, 1, 0)), sub))  # as ``cells`` orders
        first, body, sub = first[order], body[order], sub[order]
        vertices = self.vertices(first).reshape(-1, 3)
        nodes, cells = np.unique(self.mesh_node(vertices), return_inverse=True)
        cells = cells.reshape(-1, 8)  # numbered as the mesh's nodes, in the mesh's order
        lattice = np.empty((len(nodes), 3), dtype=np.int64)
        lattice[cells.ravel()] = vertices
        return dict(cell_subdomain=sub, cells=cells, points=self.points(lattice),
                    cell_body=body, primal_cells=self.primal_cells(first, body),
                    facets=self.named_facets(first, body, cells))


def _box_nodes_before(lo: np.ndarray, hi: np.ndarray, lattice: np.ndarray) -> np.ndarray:
    """Nodes of the lattice box [lo, hi] (inclusive) before each node in lattice order (x
    slowest, z fastest)."""
    size = hi - lo + 1
    below = np.clip(lattice - lo, 0, size)  # per axis: box coordinates less than the node's
    inside = (lattice >= lo) & (lattice <= hi)
    return below[:, 0] * size[1] * size[2] + inside[:, 0] * (
        below[:, 1] * size[2] + inside[:, 1] * below[:, 2])
