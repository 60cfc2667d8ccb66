"""Constraint sets: projection, active set, reduced gradient split, largest feasible step."""

import numpy as np
import pytest

from orthofric.qp.sets import BoundSet, CircleSet, EllipseSet, ProductSet


def _product(rng, m=50, g_zero=0.2):
    n = 3 * m + 7
    g = rng.uniform(0.5, 2, m)
    g[: int(g_zero * m)] = 0.0
    blocks = [
        BoundSet(np.arange(m), rng.normal(size=m)),
        EllipseSet(m + np.arange(m), 2 * m + np.arange(m), 1.0, rng.uniform(1e-3, 1, m), g,
                   rng.normal(size=m), rng.normal(size=m)),
    ]  # fmt: skip
    return ProductSet(blocks, n), n


def test_product_projection_and_active():
    rng = np.random.default_rng(0)
    sets, n = _product(rng)
    x = rng.normal(size=n) * 5
    sets.project(x)
    assert sets.violation(x) <= 1e-14
    y = x.copy()
    sets.project(y)
    assert np.array_equal(x, y)
    act = sets.active_mask(x)
    assert act[:50].sum() > 0 and act[50:].sum() > 0 and not act[150:].any()
    assert np.all(act[50:100] == act[100:150])  # ellipse blocks are active as pairs


def test_reduced_gradient_split():
    rng = np.random.default_rng(1)
    sets, n = _product(rng)
    x = rng.normal(size=n) * 5
    sets.project(x)
    r = rng.normal(size=n)
    alpha = 0.3
    red = sets.reduced_gradient(x, r, alpha)
    np.testing.assert_array_equal(red[150:], r[150:])  # free variables
    act = sets.active_mask(x)
    phi, psi = np.where(act, 0.0, red), np.where(act, red, 0.0)  # free and chopped parts
    np.testing.assert_array_equal(phi + psi, red)
    assert np.all(phi[act] == 0) and np.all(psi[~act] == 0)
    # the expansion and proportioning points are feasible
    assert sets.violation(x - alpha * phi) <= 1e-12
    assert sets.violation(x - alpha * psi) <= 1e-12
    # the reduced gradient is a descent direction: r^T red >= ||red||^2 * alpha / alpha
    assert r @ red >= red @ red - 1e-12


@pytest.mark.parametrize("scattered", [False, True])
def test_free_dot_and_constrained_step(scattered):
    """The sums KPRGP takes over the unconstrained entries (a few runs, or more than
    _MAX_RUNS: by index) and the projected step on the constrained entries only equal those
    of the full arrays."""
    rng = np.random.default_rng(3)
    m = 80
    n = 3 * m + 200
    where = rng.permutation(n)[:3 * m] if scattered else 100 + np.arange(3 * m)
    blocks = [BoundSet(where[:m], rng.normal(size=m)),
              EllipseSet(where[m:2 * m], where[2 * m:], 1.0, rng.uniform(1e-3, 1, m),
                         rng.uniform(0.5, 2, m), rng.normal(size=m), rng.normal(size=m))]
    sets = ProductSet(blocks, n)
    free = np.ones(n, dtype=bool)
    free[where] = False
    assert (sets._free_index is not None) == scattered  # many runs: gathered by index
    u, v = rng.normal(size=n), rng.normal(size=n)
    assert sets.free_dot(u, v) == pytest.approx(u[free] @ v[free], rel=1e-14)
    x = rng.normal(size=n) * 5
    sets.project(x)
    np.testing.assert_array_equal(sets.projected_step_constrained(x, u, 0.3),
                                  sets.projected_step(x, u, 0.3)[sets.constrained])


def test_feasible_step_is_largest():
    rng = np.random.default_rng(2)
    sets, n = _product(rng, g_zero=0.0)
    x = rng.normal(size=n)
    sets.project(x)
    x = 0.5 * x + 0.5 * np.where(np.arange(n) < 50, x + 1.0, x)  # move bounds inside
    sets.project(x)
    p = rng.normal(size=n)
    a = sets.feasible_step(x, p)
    assert 0 <= a < np.inf
    assert sets.violation(x - a * p) <= 1e-10
    assert sets.violation(x - a * (1 + 1e-6) * p) > 0


def test_zero_radius_ellipse_blocks_never_move():
    ell = EllipseSet([0], [1], 1.0, 1e-3, 0.0, 2.0, 3.0)
    x = np.array([2.0, 3.0])
    assert ell.feasible_step(x, np.array([1.0, 0.0])) == 0.0
    mask = np.zeros(2, dtype=bool)
    ell.active(x, mask)
    assert mask.all()


def test_circle_and_shift_share_radius():
    c = CircleSet([0], [1], 1.0)
    s = c.shifted(np.array([1.0, 0.0]))
    c.set_radius(2.0)
    x = np.array([5.0, 0.0])
    s.project(x)
    np.testing.assert_allclose(x, [3.0, 0.0])


def test_bad_input():
    with pytest.raises(ValueError, match="disjoint"):
        ProductSet([BoundSet([0, 1]), BoundSet([1])], 3)
    with pytest.raises(ValueError, match="local indices"):
        ProductSet([BoundSet([5])], 3)
    with pytest.raises(ValueError, match="a1, a2"):
        EllipseSet([0], [1], 0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="g:"):
        EllipseSet([0], [1], 1.0, 1.0, -1.0)
    with pytest.raises(ValueError, match="lower"):
        BoundSet([0], np.nan)
    with pytest.raises(ValueError, match="idx1, idx2"):
        EllipseSet([0, 2], [1], 1.0, 1.0, 1.0)


def test_face_tangent_and_curvature():
    """The curved face of a sliding ellipse: t is the unit tangent, Π projects onto it (and
    keeps free variables), and κ is the second derivative of rᵀP_Λ(x + s t) at s = 0 (the
    Lagrangian's curvature along the projected tangent line); a block that -r pushes inward
    or a bound is not sliding."""
    a1, a2, g, c1, c2, th = 2.0, 0.5, 1.5, 0.3, -0.2, 0.7
    ell = EllipseSet([0, 2], [1, 3], a1, a2, g, c1, c2)
    ps = ProductSet([ell, BoundSet([4], 0.0)], 6)
    x = np.array([c1 + g * a1 * np.cos(th), c2 + g * a2 * np.sin(th), 0.0, 0.0, 0.0, 1.0])
    n = np.array([(x[0] - c1) / (g * a1) ** 2, (x[1] - c2) / (g * a2) ** 2])
    tan = np.array([-n[1], n[0]]) / np.linalg.norm(n)
    r = np.array([*(-2.0 * n + 0.3 * tan), 0.5, 0.0, 1.0, 0.7])  # block 2 at its centre
    face = ps.face(x, r, ps.active_mask(x))
    assert face.n_sliding == 1
    np.testing.assert_allclose([face.t1[0], face.t2[0]], tan, rtol=1e-14)
    v = np.arange(1.0, 7.0)
    pv = face.project(v)
    np.testing.assert_allclose(pv[:2], (v[:2] @ tan) * tan, rtol=1e-14)
    np.testing.assert_array_equal(pv[2:], [3.0, 4.0, 0.0, 6.0])  # free, free, bound, free

    def f(s):
        y = x.copy()
        y[:2] += s * tan
        ps.project(y)
        return r @ y

    h = 1e-3
    second = (f(h) + f(-h) - 2 * f(0.0)) / h**2
    np.testing.assert_allclose(face.kappa[0], second, rtol=1e-5)
    np.testing.assert_allclose(face.curvature(v)[:2], face.kappa[0] * pv[:2], rtol=1e-14)
    inward = r.copy()
    inward[:2] = 2.0 * n
    assert ps.face(x, inward, ps.active_mask(x)).n_sliding == 0
