"""The contact interface Γc: node pairs, normal ν, cubature weights ω_r, the tangent frames
(t1, t2) from the orthotropy axes, and the pairing of two surfaces.

Contact pair r couples a node of the slave surface with the node of the master surface facing
it (on a mesh shared at Γc: the two copies of one node), or, on non-matching surfaces, with
several master nodes by the dual mortar weights (``mortar_interface``). The frame of every
pair is checked to be orthonormal with t1, t2 in the tangent plane (``check_axes``).

Mortar rows. With the dual basis Φ_j on the slave side (``fem.mortar``) the constraint of
slave node j is ν_j · (Σ_k M_jk u_k − D_jj u_j) ≤ g̃_j with D diagonal; each row is divided by
D_jj (by Σ_k M_jk, which equals D_jj where the master covers the node's support, partition of
unity), so that pair r reads ν_r · (Σ_k c_rk u_k − u_r) ≤ g_r with Σ_k c_rk = 1. On matching
meshes M = D = diag and c_rk = δ: exactly the node-to-node row. The scaling keeps λ_r the
nodal force on the slave node (Bᵀλ puts −λ_r ν_r on it, ``weights`` ω_r = D_jj = ∫ N_j ds as
for node-to-node pairs), so the Coulomb bounds and ellipses, and stresses λ_r / ω_r, mean what
they did; and it keeps B's rows well conditioned: every contact row has the coefficient 1
(times the unit ν, t1 or t2) on its own slave node, and the three orthonormal rows of a slave
node are the only rows of the contact on its columns, so the contact block has full row rank
with singular values ≥ 1 (B_c B_cᵀ = I + M_c M_cᵀ, M_c its master part) whatever the master
coefficients (bounded: |c_rk| ≤ Σ_k |M_rk| / Σ_k M_rk, at most a few for the dual basis,
``COVERAGE_MIN``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from orthofric.fem.mesh import BodyNumbering, facet_cells
from orthofric.fem.mortar import MortarCoupling

COVERAGE_MIN = 0.5
"""A slave node gets a mortar pair when the master covers at least this part of its weight
(Σ_k M_jk ≥ COVERAGE_MIN D_jj): nodes at the edge of the overlap, where the dual basis
function's integral over the covered part can be small or negative, are left out."""

ROUNDING = 1e-12
"""Mortar weights |M_jk| below this part of D_jj are rounding (zero)."""


def check_axes(normal: np.ndarray, t1: np.ndarray, t2: np.ndarray, tol: float = 1e-10) -> None:
    """Check that (t1, t2) are orthonormal and lie in the plane orthogonal to the normal ν.

    Arrays are (3,) or (m, 3) (one frame per contact node). Raises ValueError otherwise.
    """
    nu, a, b = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (normal, t1, t2))
    for name, v in (("t1", a), ("t2", b)):
        if v.shape[-1] != 3 or not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite 3-vectors, got shape {v.shape}")
        if np.any(np.abs(np.linalg.norm(v, axis=1) - 1.0) > tol):
            raise ValueError(f"{name} must have unit length (orthonormal axes)")
        if np.any(np.abs(np.sum(v * nu, axis=1)) > tol):
            raise ValueError(f"{name} must lie in the contact plane (orthogonal to ν)")
    if np.any(np.abs(np.sum(a * b, axis=1)) > tol):
        raise ValueError("t1 and t2 must be orthogonal (orthonormal axes)")


def facet_node_weights(points: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """∫ φ_i ds over the facets for every node i (lumped cubature weights), (n_nodes,).

    Exact for triangles (area / 3 per vertex) and parallelogram quadrilaterals (area / 4),
    which is what the two-beam meshes have. Facets in dolfinx vertex order.
    """
    p = points[facets]
    if facets.shape[1] == 3:
        area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    elif facets.shape[1] == 4:  # tensor-product order: 0-1 and 0-2 span the parallelogram
        area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    else:
        raise ValueError(f"facets must have 3 or 4 vertices, got {facets.shape[1]}")
    w = np.zeros(len(points))
    np.add.at(w, facets.ravel(), np.repeat(area / facets.shape[1], facets.shape[1]))
    return w


def nodal_normals(points: np.ndarray, facets: np.ndarray, towards: np.ndarray) -> np.ndarray:
    """Area-weighted averages of the facet normals at the facet nodes, unit, (n_nodes, 3).

    Each facet normal is oriented along ``towards``: one direction (3,) for all facets, or one
    per facet (n_facets, 3), e.g. from the centroid of the cell inside to the facet's. Nodes
    of no facet get 0. On a curved surface this is the usual averaged nodal normal.
    """
    p = points[facets]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n *= np.where(np.sum(n * towards, axis=-1) >= 0.0, 1.0, -1.0)[:, None]
    acc = np.zeros_like(points)
    np.add.at(acc, facets.ravel(), np.repeat(n, facets.shape[1], axis=0))
    norm = np.linalg.norm(acc, axis=1)
    return np.divide(acc, norm[:, None], out=np.zeros_like(acc), where=norm[:, None] > 0)


@dataclass(frozen=True)
class ContactInterface:
    """Contact node pairs of Γc in contact-pair numbering r = 0..m-1.

    Attributes:
        mesh_node: (m,) node at pair r of the mesh the pairs were found on (the conforming
            mesh, or the boundary layer of a structured one: ``benchmarks.two_beams.problem``).
        primal1, primal2: (m,) two-body primal node of the Ω¹ and Ω² copy.
        points: (m, 3) coordinates a_r.
        normal: (m, 3) unit outward normal ν of Ω¹.
        weights: (m,) cubature weights ω_r = ∫_Γc φ_r ds.
        faces: (n_faces, 4 or 3) contact face cells in pair numbering (for output).
        gap: (m,) initial normal gap g_r (m), non-penetration (u¹ - u²)·ν ≤ g; None is 0.
        master_ptr, master_nodes, master_coef: mortar pairs (None: node to node, u¹ at
            ``primal1``): u¹ at pair r is Σ c_k u[k] over k in master_nodes[ptr[r]:ptr[r+1]]
            (Ω¹ primal nodes) with c = master_coef (summing to 1; ``primal1`` is the node of
            the largest c, for the body and the rank of the pair).
        covered: (m,) the part Σ_k M_rk of ω_r facing Ω¹ (mortar; None: all of ω_r); their
            sum is the overlap area.
    """

    mesh_node: np.ndarray
    primal1: np.ndarray
    primal2: np.ndarray
    points: np.ndarray
    normal: np.ndarray
    weights: np.ndarray
    faces: np.ndarray
    gap: np.ndarray | None = None
    master_ptr: np.ndarray | None = None
    master_nodes: np.ndarray | None = None
    master_coef: np.ndarray | None = None
    covered: np.ndarray | None = None

    @property
    def size(self) -> int:
        """Number of contact pairs m."""
        return len(self.mesh_node)

    @property
    def is_mortar(self) -> bool:
        """Whether a pair may couple several Ω¹ nodes (mortar weights)."""
        return self.master_ptr is not None

    def coupling(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ptr (m+1,), Ω¹ primal nodes, coefficients): u¹ at pair r is
        Σ coef[e] u[nodes[e]] over e in ptr[r]:ptr[r+1]; node to node: ``primal1``, 1."""
        if self.master_ptr is None:
            return np.arange(self.size + 1), self.primal1, np.ones(self.size)
        return self.master_ptr, self.master_nodes, self.master_coef

    def mortar_pairs(self) -> np.ndarray:
        """(m,) the pairs that couple other than one Ω¹ node with weight 1."""
        ptr, _, coef = self.coupling()
        single = np.diff(ptr) == 1
        single[single] = coef[ptr[:-1][single]] == 1.0
        return ~single

    def entry_pair(self) -> np.ndarray:
        """The pair of each Ω¹ entry of ``coupling``."""
        return np.repeat(np.arange(self.size), np.diff(self.coupling()[0]))

    def overlap_weights(self) -> np.ndarray:
        """(m,) the part of each ω_r facing Ω¹ (``covered``, or ``weights``)."""
        return self.weights if self.covered is None else self.covered

    def master_values(self, values: np.ndarray) -> np.ndarray:
        """Σ_k c_rk v_k per pair (m, ...) from values (n_entries, ...) at the Ω¹ entries."""
        if self.master_ptr is None:
            return values
        coef = self.master_coef
        out = np.zeros((self.size,) + values.shape[1:])
        np.add.at(out, self.entry_pair(), coef.reshape((-1,) + (1,) * (values.ndim - 1))
                  * values)
        return out

    def axes(self, t1: np.ndarray | None = None,
             t2: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Orthotropy axes per pair, (m, 3) each, checked orthonormal and in the contact plane.

        Args:
            t1, t2: (3,) (the same at every pair) or (m, 3); default e1, e2.
        """
        t1 = np.array([1.0, 0.0, 0.0]) if t1 is None else np.asarray(t1, dtype=float)
        t2 = np.array([0.0, 1.0, 0.0]) if t2 is None else np.asarray(t2, dtype=float)
        t1, t2 = (np.broadcast_to(t, (self.size, 3)).copy() for t in (t1, t2))
        check_axes(self.normal, t1, t2)
        return t1, t2

    def operators(self, n_primal_nodes: int, t1: np.ndarray | None = None,
                  t2: np.ndarray | None = None) -> tuple[sp.csr_matrix, ...]:
        """N, T1, T2 (m x 3 n_primal_nodes, scipy CSR) on the two-body dofs 3 p + c."""
        t1, t2 = self.axes(t1, t2)
        _, nodes, coef = self.coupling()
        pair = self.entry_pair()
        rows = np.r_[np.repeat(pair, 3), np.repeat(np.arange(self.size), 3)]
        cols = np.r_[(3 * nodes[:, None] + np.arange(3)).ravel(),
                     (3 * self.primal2[:, None] + np.arange(3)).ravel()]
        shape = (self.size, 3 * n_primal_nodes)
        ops = []
        for d in (self.normal, t1, t2):
            vals = np.r_[(coef[:, None] * d[pair]).ravel(), -d.ravel()]
            op = sp.csr_matrix((vals, (rows, cols)), shape=shape)
            op.eliminate_zeros()
            ops.append(op)
        return tuple(ops)

    def jumps(self, u: np.ndarray, t1: np.ndarray | None = None,
              t2: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Relative displacements (N u, T1 u, T2 u) at the pairs from primal nodal u (n_p, 3)."""
        return self.project(self.master_values(u[self.coupling()[1]]) - u[self.primal2], t1, t2)

    def project(self, jump: np.ndarray, t1: np.ndarray | None = None,
                t2: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ν·j, t1·j, t2·j) of relative displacements j = u¹ - u² (m, 3) at the pairs."""
        t1, t2 = self.axes(t1, t2)
        return tuple(np.sum(jump * d, axis=1) for d in (self.normal, t1, t2))


def tangent_frames(normal: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthotropy axes per node: t1 the projection of ``axis`` onto the tangent plane of each
    unit normal (normalised), t2 = ν x t1. Raises ValueError where ``axis`` is along ν."""
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    t1 = axis - (normal @ axis)[:, None] * normal
    norm = np.linalg.norm(t1, axis=1)
    if np.any(norm < 1e-6):
        raise ValueError(f"axis: {axis.tolist()} is along the contact normal at "
                         f"{int(np.sum(norm < 1e-6))} node(s); expected a direction with a "
                         f"tangential part")
    t1 /= norm[:, None]
    return t1, np.cross(normal, t1)


def shared_surface_interface(points: np.ndarray, cells: np.ndarray, cell_type: str,
                             cell_body: np.ndarray, numbering: BodyNumbering,
                             facets: np.ndarray, gap: float = 0.0) -> ContactInterface:
    """Contact pairs of a surface shared by two bodies in a conforming mesh.

    Pair r couples the two copies of the surface's r-th node (sorted); Ω¹ is the body with
    the lower index, ν its outward normal: area-averaged facet normals, each oriented away
    from the Ω¹ cell on the facet (curved surfaces included). ``gap``: uniform initial gap.
    Raises ValueError unless every facet lies between the same two bodies.
    """
    nodes = np.unique(facets)
    adj = facet_cells(cells, cell_type, facets)
    if np.any(adj < 0):
        raise ValueError("facets: expected faces shared by two cells (a conforming interface)")
    bodies = cell_body[adj]
    pairs = set(map(tuple, np.sort(bodies, axis=1).tolist()))
    if len(pairs) != 1 or any(a == b for a, b in pairs):
        raise ValueError(f"facets: expected an interface between two bodies, got body pairs "
                         f"{sorted(pairs)}")
    b1, b2 = pairs.pop()
    cell1 = np.where(bodies[:, 0] == b1, adj[:, 0], adj[:, 1])
    towards = points[facets].mean(axis=1) - points[cells[cell1]].mean(axis=1)
    return ContactInterface(
        mesh_node=nodes,
        primal1=numbering.primal_node(b1, nodes),
        primal2=numbering.primal_node(b2, nodes),
        points=points[nodes],
        normal=nodal_normals(points, facets, towards)[nodes],
        weights=facet_node_weights(points, facets)[nodes],
        faces=np.searchsorted(nodes, facets),
        gap=np.full(len(nodes), float(gap)),
    )


def mortar_interface(points: np.ndarray, coupling: MortarCoupling, slave_facets: np.ndarray,
                     slave_primal: np.ndarray, master_primal: np.ndarray,
                     gap: float = 0.0) -> ContactInterface:
    """Mortar pairs of a slave surface on a master surface (Ω¹ the master, as node to node).

    Pair r is a slave node covered by the master (``COVERAGE_MIN``): u² at the node itself,
    u¹ = Σ_k c_rk u_k with c_rk = M_rk / Σ_k M_rk (the scaled mortar row, module docstring),
    ν = minus the slave nodal normal (area-averaged facet normals: the outward normal of the
    master side), ω_r = D_rr, and the weighted gap g_r = ν·(x_r − Σ_k c_rk x_k) + ``gap``
    (n_j·(Σ_k M_jk x_k − D_jj x_j) / D_jj with the nodal normal n_j = −ν_r).

    Args:
        points: (n, 3) mesh coordinates; ``slave_facets`` the slave facets (mesh nodes).
        coupling: D and M (``mortar.mortar_coupling``).
        slave_primal, master_primal: the two-body primal nodes of ``coupling.slave_nodes``
            and ``coupling.master_nodes``.
    """
    M = sp.csr_matrix(coupling.M)
    rounding = np.abs(M.data) <= ROUNDING * np.repeat(coupling.D, np.diff(M.indptr))
    M.data[rounding] = 0.0  # e.g. the neighbours of a facing node on matching meshes
    M.eliminate_zeros()
    covered = np.asarray(M.sum(axis=1)).ravel()
    keep = covered >= COVERAGE_MIN * coupling.D
    if not np.any(keep):
        raise ValueError("the master surface covers no slave node")
    M, covered = M[np.flatnonzero(keep)], covered[keep]
    ptr, master = M.indptr.astype(np.int64), M.indices.astype(np.int64)
    coef = M.data / np.repeat(covered, np.diff(ptr))
    slave = coupling.slave_nodes[keep]
    normal = -nodal_normals(points, slave_facets, coupling.facet_normal)[slave]
    mean = np.zeros((len(slave), 3))
    np.add.at(mean, np.repeat(np.arange(len(slave)), np.diff(ptr)),
              coef[:, None] * points[coupling.master_nodes[master]])
    largest = ptr[:-1] + np.array([int(np.argmax(coef[a:b])) for a, b in
                                   zip(ptr[:-1], ptr[1:], strict=True)], dtype=np.int64)
    whole = np.all(np.isin(slave_facets, slave), axis=1)  # output faces of kept nodes only
    return ContactInterface(
        mesh_node=slave, primal1=master_primal[master[largest]],
        primal2=slave_primal[keep], points=points[slave], normal=normal,
        weights=coupling.D[keep], faces=np.searchsorted(slave, slave_facets[whole]),
        gap=np.sum(normal * (points[slave] - mean), axis=1) + float(gap),
        master_ptr=ptr, master_nodes=master_primal[master], master_coef=coef,
        covered=covered)
