"""Tests of the dual mortar operators (orthofric.fem.mortar) on flat surfaces built in numpy.

- The dual basis is biorthogonal to the shape functions on triangles and quadrilaterals.
- Clipping: the overlap of two squares.
- Two non-matching meshes of the unit square (quadrilaterals on quadrilaterals, triangles on
  quadrilaterals, distorted triangles on triangles): Σ_k M_jk = D_jj (partition of unity),
  Σ_j D_jj = area = overlap area, and M reproduces linear fields (Σ_k M_jk x_k = D_jj x_j),
  all to rounding.
- Matching meshes: M = diag(D) on the facing nodes, the node-to-node rows.
"""

import numpy as np
import pytest
import scipy.spatial

from orthofric.fem.mortar import (
    TRIANGLE_RULE,
    clip_polygon,
    dual_coefficients,
    inverse_map,
    mortar_coupling,
    polygon_area,
    shape_functions,
)


def quad_grid(n: int, z: float = 0.0, offset: int = 0, skew: float = 0.0):
    """Points and quadrilaterals (dolfinx order) of an n x n grid of the unit square at z;
    ``skew`` moves the interior grid lines (still a valid, non-parallelogram mesh)."""
    s = np.linspace(0.0, 1.0, n + 1)
    x, y = np.meshgrid(s, s, indexing="ij")
    x = x + skew * np.sin(np.pi * x) * np.sin(2 * np.pi * y)
    pts = np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]], axis=-1)
    return pts, quads.reshape(-1, 4) + offset


def tri_mesh(n: int, z: float = 0.0, offset: int = 0, seed: int = 0):
    """A Delaunay triangulation of the unit square with jittered interior points."""
    s = np.linspace(0.0, 1.0, n + 1)
    x, y = (a.ravel() for a in np.meshgrid(s, s, indexing="ij"))
    inner = (x > 0) & (x < 1) & (y > 0) & (y < 1)
    rng = np.random.default_rng(seed)
    x[inner] += rng.uniform(-0.3, 0.3, inner.sum()) / n
    y[inner] += rng.uniform(-0.3, 0.3, inner.sum()) / n
    tri = scipy.spatial.Delaunay(np.c_[x, y]).simplices
    return np.c_[x, y, np.full(x.size, z)], tri + offset


def pair(slave, master, gap: float = 0.0):
    """Slave above (outward -z) and master below (outward +z): one point array."""
    (ps, fs), (pm, fm) = slave, master
    pts = np.concatenate([ps + [0, 0, gap], pm])
    fm = fm + len(ps)
    down, up = np.tile([0.0, 0.0, -1.0], (len(fs), 1)), np.tile([0.0, 0.0, 1.0], (len(fm), 1))
    return pts, mortar_coupling(pts, fs, down, fm, up)


@pytest.mark.parametrize(("vertices", "tol"), [
    (np.array([[0.0, 0.0], [2.0, 0.1], [0.3, 1.5]]), 1e-13),
    (np.array([[0.0, 0.0], [1.0, 0.2], [0.1, 0.9], [1.1, 1.1]]), 1e-13),  # parallelogram
    (np.array([[0.0, 0.0], [1.0, 0.2], [0.1, 0.9], [1.3, 1.4]]), 1e-4)])  # not: quadrature
def test_dual_basis_is_biorthogonal(vertices, tol):
    A, lumped = dual_coefficients(vertices)
    n = len(vertices)
    # ∫ Φ_j N_k on the facet by a finer rule: fan triangles of the boundary from the centre
    order = [0, 1, 2] if n == 3 else [0, 1, 3, 2]
    poly, c = vertices[order], vertices.mean(axis=0)
    xi, w = TRIANGLE_RULE
    total = np.zeros((n, n))
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        area = 0.5 * abs((a - c)[0] * (b - c)[1] - (a - c)[1] * (b - c)[0])
        x = c + xi[:, :1] * (a - c) + xi[:, 1:] * (b - c)
        N = shape_functions(inverse_map(vertices, x), n)
        total += (N @ A.T).T @ ((w * area)[:, None] * N)
    assert np.allclose(total, np.diag(lumped), rtol=0, atol=tol * lumped.sum())
    assert lumped.sum() == pytest.approx(abs(polygon_area(poly)), rel=1e-13)


def test_clip_of_two_squares():
    a = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    b = a * 0.8 + [0.5, 0.6]
    assert polygon_area(clip_polygon(b, a)) == pytest.approx(0.5 * 0.4)
    assert len(clip_polygon(a + [2.0, 0.0], a)) == 0


MESHES = {
    "quad3_on_quad4": (quad_grid(3), quad_grid(4)),
    "skewed_quad5_on_quad3": (quad_grid(5, skew=0.04), quad_grid(3)),
    "tri_on_quad": (tri_mesh(4, seed=1), quad_grid(3)),
    "tri_on_tri": (tri_mesh(5, seed=2), tri_mesh(3, seed=3)),
}


@pytest.mark.parametrize("name", MESHES)
def test_non_matching_square_partition_of_unity_and_area(name):
    slave, master = MESHES[name]
    pts, c = pair(slave, master, gap=0.01)
    assert c.overlap_area == pytest.approx(1.0, abs=1e-13)
    assert c.slave_area == pytest.approx(1.0, abs=1e-13)
    # exact for flat triangles and parallelograms; the skewed quadrilaterals' dual basis is
    # not polynomial in the plane, so the degree-5 rules are only close there (2e-9, 1e-8)
    tol = 1e-7 if "skewed" in name else 1e-13
    assert np.allclose(np.asarray(c.M.sum(axis=1)).ravel(), c.D, rtol=0, atol=tol * c.D.max())
    # linear fields are reproduced: Σ_k M_jk x_k = D_jj x_j (x, y of the nodes)
    xm, xs = pts[c.master_nodes, :2], pts[c.slave_nodes, :2]
    assert np.allclose(c.M @ xm, c.D[:, None] * xs, rtol=0, atol=tol * c.D.max())


def test_matching_meshes_give_the_node_to_node_coupling():
    slave, master = quad_grid(3), quad_grid(3)
    pts, c = pair(slave, master)
    # slave node j faces master node j (same grid): M = diag(D) and D = the lumped weights
    assert np.allclose(c.M.toarray(), np.diag(c.D), rtol=0, atol=1e-14)
    assert np.allclose(c.D[[0, 1, 5]], [1 / 36, 1 / 18, 1 / 9])
    tri = tri_mesh(3, seed=4)
    pts, c = pair(tri, tri)
    assert np.allclose(c.M.toarray(), np.diag(c.D), rtol=0, atol=1e-14)


def test_partial_overlap_area():
    ps, fs = quad_grid(2)
    pm, fm = quad_grid(3)
    pm = pm * [0.5, 0.5, 1.0] + [0.25, 0.5, 0.0]  # [.25, .75] x [.5, 1]
    pts = np.concatenate([ps, pm])
    down, up = np.tile([0.0, 0.0, -1.0], (len(fs), 1)), np.tile([0.0, 0.0, 1.0], (len(fm), 1))
    c = mortar_coupling(pts, fs, down, fm + len(ps), up)
    assert c.overlap_area == pytest.approx(0.25, abs=1e-14)
    assert c.M.sum() == pytest.approx(0.25, abs=1e-14)  # Σ_j Φ_j = 1 over the overlap


def test_refuses_facets_of_a_wrong_shape():
    pts, quads = quad_grid(1)
    with pytest.raises(ValueError, match="master_facets: expected"):
        mortar_coupling(pts, quads, np.tile([0, 0, -1.0], (1, 1)), quads[:, :2],
                        np.tile([0, 0, 1.0], (1, 1)))
