"""Stress tests of the ellipse projection (both methods): feasibility, idempotence, optimality."""

import numpy as np
import pytest

from orthofric.qp.ellipse import project_circle, project_ellipse, projection_residuals

METHODS = ["mu", "angle"]
EPS = np.finfo(float).eps


def _tangential_tol(method, a1, a2):
    """Optimality tolerance: round-off for mu; the angle method loses accuracy in proportion
    to the eccentricity (measured: ~1e-10 at 1e6, ~1e-8 at 1e8)."""
    if method == "mu":
        return 2e-15
    ecc = np.max(np.maximum(a1, a2) / np.minimum(a1, a2))
    return 1e-12 + 2 * EPS * ecc


def _check(x1, x2, a1, a2, g, c1=0.0, c2=0.0, method="mu"):
    x1, x2, a1, a2, g, c1, c2 = np.broadcast_arrays(x1, x2, a1, a2, g, c1, c2)
    tang_tol = _tangential_tol(method, a1, a2)
    p1, p2, info = project_ellipse(x1, x2, a1, a2, g, c1, c2, method=method)
    res = projection_residuals(x1, x2, p1, p2, a1, a2, g, c1, c2)
    # p - c cannot be represented better than eps |c| relative to the semi-axis
    with np.errstate(divide="ignore", invalid="ignore"):
        rep = np.where(g > 0, np.hypot(c1, c2) / (np.minimum(a1, a2) * g), 0.0)
    assert np.all(res["infeas"] <= 4 * EPS * (1 + rep))
    assert res["tangential"].max() <= tang_tol
    assert res["outward"].all()
    q1, q2, _ = project_ellipse(p1, p2, a1, a2, g, c1, c2, method=method)
    assert np.array_equal(q1, p1) and np.array_equal(q2, p2)  # exactly idempotent
    assert info.not_converged == 0
    return p1, p2, info


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("ecc", [1.0, 1e2, 1e4, 1e6, 1e8])
def test_random_points(method, ecc):
    rng = np.random.default_rng(3)
    n = 20000
    a1, a2 = np.ones(n), np.full(n, 1.0 / ecc)
    g = rng.uniform(0.1, 2.0, n)
    x1 = rng.normal(size=n) * 10 ** rng.uniform(-3, 3, n)
    x2 = rng.normal(size=n) * 10 ** rng.uniform(-3, 3, n)
    _check(x1, x2, a1, a2, g, method=method)
    # the other orientation (long axis along x2)
    _check(x1, x2, a2, a1, g, method=method)


@pytest.mark.parametrize("method", METHODS)
def test_special_points(method):
    ecc = 1e8
    a1, a2, g = 1.0, 1.0 / ecc, 1.0
    pts = np.array(
        [
            [0.0, 0.0],  # centre
            [1e-300, 1e-300],  # near the centre
            [0.5, 0.0],  # inside, on the long axis
            [1.0, 0.0],  # on the boundary (vertex)
            [0.0, 1e-8],  # on the boundary (co-vertex)
            [3.0, 0.0],  # outside, on the long axis
            [0.0, 5.0],  # outside, on the short axis
            [0.3, 5.0],  # outside, inside the evolute region
            [1e200, -1e200],  # very far
            [-1e-7, 1e-9],  # tiny scale
        ]
    )
    p1, p2, _ = _check(pts[:, 0], pts[:, 1], a1, a2, g, method=method)
    assert p1[0] == 0 and p2[0] == 0 and p1[2] == 0.5 and p1[3] == 1.0
    assert p1[5] == pytest.approx(1.0, rel=1e-15) and p2[5] == 0.0
    assert abs(p1[6]) <= 1e-16 and p2[6] == pytest.approx(1e-8, rel=1e-15)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("scale", [1e-150, 1e-8, 1.0, 1e8, 1e150])
def test_scale_invariance(method, scale):
    rng = np.random.default_rng(5)
    n = 2000
    a1, a2 = rng.uniform(0.5, 2, n), rng.uniform(0.5, 2, n) * 1e-3
    x1, x2 = rng.normal(size=(2, n)) * 3
    p1, p2, _ = project_ellipse(x1, x2, a1, a2, 1.0, method=method)
    s1, s2, _ = _check(scale * x1, scale * x2, a1, a2, scale, method=method)
    np.testing.assert_allclose(s1 / scale, p1, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(s2 / scale, p2, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("method", METHODS)
def test_translation(method):
    rng = np.random.default_rng(6)
    n = 2000
    a1, a2 = rng.uniform(0.5, 2, n), rng.uniform(0.5, 2, n) * 1e-3
    x1, x2 = rng.normal(size=(2, n)) * 3
    c1, c2 = rng.normal(size=(2, n)) * 10
    p1, p2, _ = project_ellipse(x1, x2, a1, a2, 1.0, method=method)
    q1, q2, _ = project_ellipse(x1 + c1, x2 + c2, a1, a2, 1.0, c1, c2, method=method)
    tol = 8 * EPS * np.hypot(c1, c2)  # representation error of x + c
    assert np.all(np.abs(q1 - c1 - p1) <= tol * 10 + 1e-15)
    assert np.all(np.abs(q2 - c2 - p2) <= tol * 10 + 1e-15)


@pytest.mark.parametrize("method", METHODS)
def test_zero_radius_and_methods_agree(method):
    rng = np.random.default_rng(7)
    n = 5000
    x1, x2 = rng.normal(size=(2, n))
    c1, c2 = rng.normal(size=(2, n))
    p1, p2, _ = project_ellipse(x1, x2, 1.0, 1e-3, 0.0, c1, c2, method=method)
    assert np.array_equal(p1, c1) and np.array_equal(p2, c2)
    a2 = 10 ** rng.uniform(-6, 0, n)
    m1, m2, _ = project_ellipse(x1, x2, 1.0, a2, 1.0, method="mu")
    t1, t2, _ = project_ellipse(x1, x2, 1.0, a2, 1.0, method="angle")
    np.testing.assert_allclose(m1, t1, atol=1e-12)
    np.testing.assert_allclose(m2, t2, atol=1e-12)


def test_circle_closed_form_matches_ellipse():
    rng = np.random.default_rng(9)
    x1, x2 = rng.normal(size=(2, 1000)) * 5
    r = rng.uniform(0, 2, 1000)
    p1, p2 = project_circle(x1, x2, r, 0.5, -0.5)
    q1, q2, info = project_ellipse(x1, x2, 1.0, 1.0, r, 0.5, -0.5)
    np.testing.assert_allclose(p1, q1, atol=1e-14)
    np.testing.assert_allclose(p2, q2, atol=1e-14)
    assert info.iterations_max <= 2  # Newton in mu is exact in one step for a circle


def test_bad_input():
    with pytest.raises(ValueError, match="semi-axes"):
        project_ellipse(1.0, 1.0, -1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="radius g"):
        project_ellipse(1.0, 1.0, 1.0, 1.0, -1.0)
    with pytest.raises(ValueError, match="method"):
        project_ellipse(1.0, 1.0, 1.0, 1.0, 1.0, method="newton")
    with pytest.raises(ValueError, match="radius"):
        project_circle(1.0, 1.0, np.nan)
