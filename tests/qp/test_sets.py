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
    phi, psi = ProductSet.split(red, act)
    np.testing.assert_array_equal(phi + psi, red)
    assert np.all(phi[act] == 0) and np.all(psi[~act] == 0)
    # the expansion and proportioning points are feasible
    assert sets.violation(x - alpha * phi) <= 1e-12
    assert sets.violation(x - alpha * psi) <= 1e-12
    # the reduced gradient is a descent direction: r^T red >= ||red||^2 * alpha / alpha
    assert r @ red >= red @ red - 1e-12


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
