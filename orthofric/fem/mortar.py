"""Dual mortar operators of a slave/master contact surface pair: D, M and the overlap.

The Lagrange multiplier lives on the slave surface in the dual (biorthogonal) basis of
Wohlmuth: on each slave facet e, Φ_j = Σ_l A_jl N_l with A = D_e M_e⁻¹ (D_e = diag ∫_e N_j,
M_e = ∫_e N_j N_l), so that ∫_e Φ_j N_l ds = δ_jl ∫_e N_l ds (Popp, Gee and Wall 2009, 2010 for
3D; Dostál et al., "Scalable Algorithms for Contact Problems", for TFETI). Then

- D_jk = ∫ Φ_j N_k ds is diagonal, D_jj = ∫ N_j ds (the lumped weight of node j), and
- M_jk = ∫ Φ_j N^m_k ds over the slave/master overlap,

and the mortar constraint of slave node j involves that node alone on the slave side:
n_j · (D_jj u_j − Σ_k M_jk u_k) (``fem.contact`` makes the rows of it).

The overlap is integrated segment by segment (Puso and Laursen; Popp et al.): for each slave
facet and each master facet near it and facing it, both are projected along the slave facet's
normal onto its plane (through its centroid; the facet's own plane for a flat facet), the
projected master polygon is clipped by the slave one (Sutherland–Hodgman), the clip polygon
is cut into triangles from its centroid, and a degree-5 Gauss rule on each triangle evaluates
Φ_j N^m_k with the facets' parametric coordinates found by inverse mapping. Exact (to
rounding) for flat triangles and parallelograms, whose integrands are polynomials of degree
four at most in the plane. D_e and M_e are integrated on the same projected slave facet, so
that with a fully covered slave facet Σ_k M_jk = D_jj to rounding (partition of unity).

Facets are triangles (P1 tetrahedra) or quadrilaterals (Q1 hexahedra) in dolfinx vertex
order (a quadrilateral's vertices (0,0), (1,0), (0,1), (1,1) of its reference square).
Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.spatial

_A5, _B5 = (6.0 - np.sqrt(15.0)) / 21.0, (6.0 + np.sqrt(15.0)) / 21.0
TRIANGLE_RULE = (
    np.array([[1 / 3, 1 / 3], [_A5, _A5], [1 - 2 * _A5, _A5], [_A5, 1 - 2 * _A5],
              [_B5, _B5], [1 - 2 * _B5, _B5], [_B5, 1 - 2 * _B5]]),
    np.r_[9 / 40, np.full(3, (155 - np.sqrt(15.0)) / 1200),
          np.full(3, (155 + np.sqrt(15.0)) / 1200)],
)
"""Dunavant's 7-point rule on the reference triangle, exact to degree 5 (weights sum to 1:
multiply by the triangle's area)."""

_G3 = np.array([0.5 - np.sqrt(0.15), 0.5, 0.5 + np.sqrt(0.15)])
_W3 = np.array([5.0, 8.0, 5.0]) / 18.0
QUAD_RULE = (np.stack(np.meshgrid(_G3, _G3, indexing="ij"), axis=-1).reshape(-1, 2),
             np.outer(_W3, _W3).ravel())
"""3 x 3 Gauss–Legendre on the unit square [0, 1]², exact to degree 5 per direction."""

FACING_MIN = 0.1
"""A master facet faces a slave facet when n_s · n_m < -FACING_MIN (at most 84° from
opposite): steeper ones would project onto the slave's plane as slivers."""

CLIP_TOL = 1e-12
"""Clip polygons smaller than this fraction of the slave facet's area are no overlap."""


def shape_functions(xi: np.ndarray, n_vertices: int) -> np.ndarray:
    """N_i at reference points xi (p, 2): (p, 3) for a triangle, (p, 4) for a quadrilateral."""
    s, t = xi[:, 0], xi[:, 1]
    if n_vertices == 3:
        return np.stack([1 - s - t, s, t], axis=1)
    if n_vertices == 4:
        return np.stack([(1 - s) * (1 - t), s * (1 - t), (1 - s) * t, s * t], axis=1)
    raise ValueError(f"facets must have 3 or 4 vertices, got {n_vertices}")


def _shape_gradients(xi: np.ndarray, n_vertices: int) -> np.ndarray:
    """∂N_i/∂(s, t) at xi, (p, n_vertices, 2)."""
    if n_vertices == 3:
        return np.broadcast_to(np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]]),
                               (len(xi), 3, 2))
    s, t = xi[:, 0], xi[:, 1]
    g = np.empty((len(xi), 4, 2))
    g[:, 0, 0], g[:, 0, 1] = t - 1, s - 1
    g[:, 1, 0], g[:, 1, 1] = 1 - t, -s
    g[:, 2, 0], g[:, 2, 1] = -t, 1 - s
    g[:, 3, 0], g[:, 3, 1] = t, s
    return g


def inverse_map(vertices: np.ndarray, x: np.ndarray, iterations: int = 20) -> np.ndarray:
    """Reference coordinates (p, 2) of plane points x (p, 2) in a facet of 2D ``vertices``
    (3 or 4, dolfinx order): affine for a triangle, Newton on the bilinear map of a
    quadrilateral (exact in one step for a parallelogram)."""
    n = len(vertices)
    if n == 3:
        jac = np.stack([vertices[1] - vertices[0], vertices[2] - vertices[0]], axis=1)
        return np.linalg.solve(jac, (x - vertices[0]).T).T
    xi = np.full((len(x), 2), 0.5)
    tol = 1e-15 * np.abs(vertices).max()
    for _ in range(iterations):
        r = shape_functions(xi, n) @ vertices - x
        if np.abs(r).max() <= tol:
            break
        jac = np.einsum("pia,ib->pba", _shape_gradients(xi, n), vertices)
        xi -= np.linalg.solve(jac, r[..., None])[..., 0]
    return xi


def polygon_area(poly: np.ndarray) -> float:
    """Signed area of a 2D polygon (k, 2), positive counter-clockwise (shoelace)."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(x[:-1] @ y[1:] - y[:-1] @ x[1:] + x[-1] * y[0] - y[-1] * x[0])


def clip_polygon(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland–Hodgman: the part of polygon ``subject`` inside the convex counter-clockwise
    polygon ``clip`` (both (k, 2)); (0, 2) if they do not overlap. Plain floats inside: the
    polygons have a handful of vertices."""
    out = [tuple(p) for p in subject.tolist()]
    corners = clip.tolist()
    for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1], strict=True):
        if not out:
            break
        ex, ey = bx - ax, by - ay
        side = [ex * (y - ay) - ey * (x - ax) for x, y in out]  # >= 0: inside
        kept = []
        for i, (qx, qy) in enumerate(out):
            (px, py), sp_, sq = out[i - 1], side[i - 1], side[i]
            if (sq >= 0) != (sp_ >= 0):  # the edge p-q crosses the clip line
                t = sp_ / (sp_ - sq)
                kept.append((px + t * (qx - px), py + t * (qy - py)))
            if sq >= 0:
                kept.append((qx, qy))
        out = kept
    return np.array(out, dtype=float).reshape(-1, 2)


def _boundary_order(n_vertices: int) -> np.ndarray:
    """Vertex order around a facet (dolfinx quadrilaterals are in tensor-product order)."""
    return np.array([0, 1, 2]) if n_vertices == 3 else np.array([0, 1, 3, 2])


def facet_normals(points: np.ndarray, facets: np.ndarray, towards: np.ndarray) -> np.ndarray:
    """Unit normal of each facet at its centre, (k, 3), oriented along ``towards`` (k, 3)."""
    p = points[facets]
    if facets.shape[1] == 3:
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    else:  # the diagonals 0-3 and 1-2
        n = np.cross(p[:, 3] - p[:, 0], p[:, 2] - p[:, 1])
    n /= np.linalg.norm(n, axis=1)[:, None]
    return n * np.where(np.sum(n * towards, axis=1) >= 0, 1.0, -1.0)[:, None]


def _plane(normal: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal in-plane axes e1, e2 with (e1, e2, normal) right-handed."""
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    e1 = np.cross(helper, normal)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(normal, e1)])


def dual_coefficients(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A (n, n) of the dual basis Φ = A N on a 2D facet and D_e = ∫_e N_j (n,) of its
    vertices (dolfinx order): A = D_e M_e⁻¹ with the facet's mass matrix M_e."""
    n = len(vertices)
    xi, w = TRIANGLE_RULE if n == 3 else QUAD_RULE
    jac = np.einsum("pia,ib->pba", _shape_gradients(xi, n), vertices)
    wdet = w * np.abs(np.linalg.det(jac)) * (0.5 if n == 3 else 1.0)
    shape = shape_functions(xi, n)
    mass = shape.T @ (wdet[:, None] * shape)
    lumped = mass.sum(axis=1)
    return np.linalg.solve(mass.T, np.diag(lumped)).T, lumped


@dataclass(frozen=True)
class MortarCoupling:
    """The dual mortar operators of a slave surface on a master surface.

    Attributes:
        slave_nodes, master_nodes: sorted mesh nodes of the two surfaces (rows, columns).
        D: (n_slave,) diagonal D_jj = ∫ Φ_j N_j ds = ∫ N_j ds over the slave surface.
        M: (n_slave x n_master) CSR, M_jk = ∫ Φ_j N^m_k ds over the overlap.
        facet_normal: (k, 3) unit normal of each slave facet at its centre, outward of the
            slave body (the direction of projection).
        overlap_area: area of the slave/master overlap (m²), projected onto the slave facets.
        slave_area: Σ_j D_jj, the slave surface's area (m², of its projected facets).
    """

    slave_nodes: np.ndarray
    master_nodes: np.ndarray
    D: np.ndarray
    M: sp.csr_matrix
    facet_normal: np.ndarray
    overlap_area: float
    slave_area: float


def mortar_coupling(points: np.ndarray, slave_facets: np.ndarray, slave_towards: np.ndarray,
                    master_facets: np.ndarray, master_towards: np.ndarray,
                    search: float | None = None) -> MortarCoupling:
    """D, M and the overlap of slave facets on master facets by segment integration.

    Args:
        points: (n, 3) mesh coordinates.
        slave_facets, master_facets: (k, 3 or 4) mesh nodes of each facet (dolfinx order).
        slave_towards, master_towards: (k, 3) a direction out of the body of each facet
            (e.g. from the centroid of the cell inside to the facet's), orienting the normals.
        search: how far (m) a master facet may be from a slave facet to be a candidate
            (beyond their sizes: centroids closer than both facets' radii plus this), if it
            faces it (``FACING_MIN``) and their projections' bounding boxes overlap; default
            the largest facet diameter of the two surfaces.
    """
    slave_facets, master_facets = np.asarray(slave_facets), np.asarray(master_facets)
    for name, f in (("slave_facets", slave_facets), ("master_facets", master_facets)):
        if f.ndim != 2 or f.shape[1] not in (3, 4) or len(f) == 0:
            raise ValueError(f"{name}: expected (k, 3) triangles or (k, 4) quadrilaterals, "
                             f"got shape {f.shape}")
    ns, nm = np.unique(slave_facets), np.unique(master_facets)
    n_s = facet_normals(points, slave_facets, slave_towards)
    n_m = facet_normals(points, master_facets, master_towards)
    cs, cm = points[slave_facets].mean(axis=1), points[master_facets].mean(axis=1)
    r_s, r_m = (np.linalg.norm(points[f] - c[:, None], axis=2).max(axis=1)
                for f, c in ((slave_facets, cs), (master_facets, cm)))
    search = 2.0 * max(r_s.max(), r_m.max()) if search is None else float(search)
    near = scipy.spatial.cKDTree(cm).query_ball_point(cs, r_s + r_m.max() + search)
    order_s, order_m = _boundary_order(slave_facets.shape[1]), _boundary_order(
        master_facets.shape[1])
    xi_t, w_t = TRIANGLE_RULE
    D = np.zeros(len(ns))
    rows, cols, vals = [], [], []
    overlap = 0.0
    for e, facet in enumerate(slave_facets):
        axes = _plane(n_s[e])
        vs = (points[facet] - cs[e]) @ axes.T  # projected slave facet, 2D
        A, lumped = dual_coefficients(vs)
        js = np.searchsorted(ns, facet)
        D[js] += lumped
        clip = vs[order_s]
        if polygon_area(clip) < 0:
            clip = clip[::-1]
        tol = CLIP_TOL * abs(polygon_area(clip))
        cand = np.asarray(near[e], dtype=np.int64)
        cand = cand[n_m[cand] @ n_s[e] < -FACING_MIN]
        proj = (points[master_facets[cand]] - cs[e]) @ axes.T  # (c, nv, 2)
        lo, hi = vs.min(axis=0), vs.max(axis=0)
        boxed = np.all((proj.max(axis=1) > lo) & (proj.min(axis=1) < hi), axis=1)
        for f, vm in zip(cand[boxed], proj[boxed], strict=True):
            subject = vm[order_m]
            if polygon_area(subject) < 0:
                subject = subject[::-1]
            poly = clip_polygon(subject, clip)
            if len(poly) < 3 or polygon_area(poly) <= tol:
                continue
            overlap += polygon_area(poly)
            centre = poly.mean(axis=0)
            a, b = poly, np.roll(poly, -1, axis=0)
            area = 0.5 * np.abs((a[:, 0] - centre[0]) * (b[:, 1] - centre[1])
                                - (a[:, 1] - centre[1]) * (b[:, 0] - centre[0]))
            x = (centre + xi_t[:, 0, None, None] * (a - centre)
                 + xi_t[:, 1, None, None] * (b - centre)).reshape(-1, 2)
            w = (w_t[:, None] * area[None, :]).ravel()
            phi = shape_functions(inverse_map(vs, x), len(vs)) @ A.T
            nmst = shape_functions(inverse_map(vm, x), len(vm))
            local = phi.T @ (w[:, None] * nmst)
            rows.append(np.repeat(js, len(vm)))
            cols.append(np.tile(np.searchsorted(nm, master_facets[f]), len(vs)))
            vals.append(local.ravel())
    cat = (lambda parts, dtype: np.concatenate(parts).astype(dtype) if parts
           else np.zeros(0, dtype=dtype))
    M = sp.csr_matrix((cat(vals, float), (cat(rows, np.int64), cat(cols, np.int64))),
                      shape=(len(ns), len(nm)))
    M.sum_duplicates()
    return MortarCoupling(ns, nm, D, M, n_s, overlap, float(D.sum()))
