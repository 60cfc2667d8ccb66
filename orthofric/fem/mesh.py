"""Mesh utilities every layer uses: the arrays of a mesh cut into subdomains
(``SubdomainMesh``), the faces of cells (``FaceIndex``, ``facet_cells``, ``cells_touching``),
sorted lookups, and the body numbering of the bodies torn apart at their contact surfaces
(``body_numbering``: each body its own copy of a shared node; ``PartNumbering`` the same
lookups for a part of a mesh).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class SubdomainMesh:
    """The arrays of a mesh cut into subdomains that the TFETI path reads (the base of
    ``SubdomainMesh`` and ``orthofric.model.mesh.MeshRecord``); see those for their meaning."""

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
class BodyNumbering:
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
    """The lookups of a ``BodyNumbering`` for a part of a mesh on the part's own node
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


def body_numbering(mesh: SubdomainMesh) -> BodyNumbering:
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
    return BodyNumbering(np.concatenate(mesh_node), np.concatenate(body), cells)
