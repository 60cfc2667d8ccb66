"""Euclidean projection onto ellipses, vectorised over many independent blocks.

The set of one block is {x in R^2 : ((x1 - c1)/a1)^2 + ((x2 - c2)/a2)^2 <= g^2}, i.e. an
ellipse with centre c and semi-axes e_i = g a_i. Two methods are provided:

- ``"mu"``: Newton in the Lagrange multiplier mu of the projection (docs/DESIGN.md §3).
  With y = x - c the projection is p_i = e_i^2 y_i / (e_i^2 + mu), mu >= 0 the root of
  h(mu) = ||(e_i y_i / (e_i^2 + mu))_i|| = 1. Newton on q(mu) = 1/h(mu) - 1 is exact in one
  step for a circle and monotone from mu_lo = max(0, max_i(e_i |y_i| - e_i^2)).
- ``"angle"``: the paper's Newton + bisection in the angle t of the parametrisation
  e(t) = c + (e1 cos t, e2 sin t), solving the orthogonality condition (2.5). The root is
  bracketed in the first quadrant (after reflecting y there) by the angles at which the
  foot point satisfies p_i <= |y_i|; on that bracket the root is unique (mu >= 0), which is
  how the right one of the up to four roots of (2.5) is recognised.

Both return points inside the set (up to a relative 8 eps in the squared radius) unchanged,
bit-exactly, so projecting twice is exactly idempotent; g = 0 gives the centre.
All functions are process-local (pure numpy, no communication).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

logger = logging.getLogger(__name__)


METHODS = ("mu", "angle")


_EPS = float(np.finfo(float).eps)


#: Points with ||(x - c)/(g a)||^2 <= 1 + _INSIDE_RTOL are returned unchanged.
_INSIDE_RTOL = 8 * _EPS


@dataclass(frozen=True)
class ProjectionInfo:
    """Work statistics of one vectorised projection call.

    Attributes:
        n_projected: number of points that were outside and had to be projected.
        iterations_max: largest number of Newton/bisection iterations of a point.
        iterations_mean: mean number of iterations over the projected points.
        bisections_max: largest number of bisection steps of a point (angle method).
        not_converged: number of points that hit the iteration limit.
    """

    n_projected: int
    iterations_max: int
    iterations_mean: float
    bisections_max: int
    not_converged: int


def _check_inputs(a1: np.ndarray, a2: np.ndarray, g: np.ndarray) -> None:
    if np.any(~np.isfinite(a1)) or np.any(~np.isfinite(a2)) or np.any(a1 <= 0) or np.any(a2 <= 0):
        raise ValueError("semi-axes a1, a2: expected finite positive values")
    if np.any(~np.isfinite(g)) or np.any(g < 0):
        raise ValueError("radius g: expected finite non-negative values")


def _mu_newton(
    y1: np.ndarray, y2: np.ndarray, e1: np.ndarray, e2: np.ndarray, tol: float, max_it: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Foot points of |y| (first quadrant, outside, scaled so that max(e) = 1) by Newton in mu.

    Returns p1, p2 (not yet rescaled onto the boundary) and the iteration counts.
    """
    e1s, e2s = e1 * e1, e2 * e2
    ey1, ey2 = e1 * y1, e2 * y2
    mu = np.maximum(0.0, np.maximum(ey1 - e1s, ey2 - e2s))
    # upper bound: h(mu) <= ||e*y|| / (min(e)^2 + mu) <= 1
    hi = np.maximum(mu, np.hypot(ey1, ey2) - np.minimum(e1s, e2s)) * (1.0 + 1e-10)
    lo = mu.copy()
    its = np.zeros(y1.shape, dtype=np.int64)
    work = np.arange(y1.size)
    for _ in range(max_it):
        if work.size == 0:
            break
        m = mu[work]
        d1, d2 = e1s[work] + m, e2s[work] + m
        w1, w2 = ey1[work] / d1, ey2[work] / d2
        h = np.hypot(w1, w2)
        # dh/dmu = -(w1^2/d1 + w2^2/d2)/h ; q = 1/h - 1, dq/dmu = -h'/h^2
        dq = (w1 * w1 / d1 + w2 * w2 / d2) / (h * h * h)
        q = 1.0 / h - 1.0
        lo_w, hi_w = lo[work], hi[work]
        lo_w = np.where(q <= 0.0, np.maximum(lo_w, m), lo_w)
        hi_w = np.where(q >= 0.0, np.minimum(hi_w, m), hi_w)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = -q / dq
        new = m + step
        bad = ~np.isfinite(new) | (new < lo_w) | (new > hi_w)
        new = np.where(bad, 0.5 * (lo_w + hi_w), new)
        lo[work], hi[work] = lo_w, hi_w
        mu[work] = new
        its[work] += 1
        done = (np.abs(new - m) <= tol * np.maximum(new, 1e-300)) | (np.abs(q) <= 4 * _EPS)
        done |= hi_w - lo_w <= tol * np.maximum(hi_w, 1e-300)
        work = work[~done]
    p1 = e1s * y1 / (e1s + mu)
    p2 = e2s * y2 / (e2s + mu)
    return p1, p2, its


def _angle_newton_bisection(
    y1: np.ndarray, y2: np.ndarray, e1: np.ndarray, e2: np.ndarray, tol: float, max_it: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Foot points of |y| (first quadrant, outside) by Newton + bisection in the angle t.

    f(t) = (y - e(t))^T e'(t) = -e1 y1 sin t + e2 y2 cos t + (e1^2 - e2^2) sin t cos t.
    Returns p1, p2, iteration counts and bisection counts.
    """
    de = e1 * e1 - e2 * e2
    lo = np.arccos(np.minimum(1.0, y1 / e1))  # p1 <= y1   <=>  t >= lo
    hi = np.arcsin(np.minimum(1.0, y2 / e2))  # p2 <= y2   <=>  t <= hi
    # arccos/arcsin are ill-conditioned near 1: where round-off moved an end past the root,
    # fall back to the paper's quadrant bracket [0, pi/2] on that side.
    a, b = e1 * y1, e2 * y2
    s, c = np.sin(lo), np.cos(lo)
    lo = np.where(-a * s + b * c + de * s * c < 0.0, 0.0, lo)
    s, c = np.sin(hi), np.cos(hi)
    hi = np.where(-a * s + b * c + de * s * c > 0.0, 0.5 * np.pi, hi)
    t = np.clip(np.arctan2(y2 / e2, y1 / e1), lo, hi)
    its = np.zeros(y1.shape, dtype=np.int64)
    bis = np.zeros(y1.shape, dtype=np.int64)
    work = np.arange(y1.size)
    for _ in range(max_it):
        if work.size == 0:
            break
        tw, lo_w, hi_w = t[work], lo[work], hi[work]
        s, c = np.sin(tw), np.cos(tw)
        a, b, d = e1[work] * y1[work], e2[work] * y2[work], de[work]
        f = -a * s + b * c + d * s * c
        df = -a * c - b * s + d * (c * c - s * s)
        lo_w = np.where(f >= 0.0, np.maximum(lo_w, tw), lo_w)
        hi_w = np.where(f <= 0.0, np.minimum(hi_w, tw), hi_w)
        with np.errstate(divide="ignore", invalid="ignore"):
            new = tw - f / df
        bad = ~np.isfinite(new) | (new < lo_w) | (new > hi_w)
        new = np.where(bad, 0.5 * (lo_w + hi_w), new)
        bis[work] += bad
        its[work] += 1
        t[work], lo[work], hi[work] = new, lo_w, hi_w
        fscale = a + b + np.abs(d)
        done = (np.abs(new - tw) <= tol) | (np.abs(f) <= 4 * _EPS * fscale) | (hi_w - lo_w <= tol)
        work = work[~done]
    return e1 * np.cos(t), e2 * np.sin(t), its, bis


def project_ellipse(
    x1: np.ndarray,
    x2: np.ndarray,
    a1: np.ndarray,
    a2: np.ndarray,
    g: np.ndarray,
    c1: np.ndarray | float = 0.0,
    c2: np.ndarray | float = 0.0,
    method: str = "mu",
    tol: float = 1e-15,
    max_it: int = 100,
) -> tuple[np.ndarray, np.ndarray, ProjectionInfo]:
    """Project points onto ellipses ((x1-c1)/a1)^2 + ((x2-c2)/a2)^2 <= g^2, one per point.

    Process-local. Arrays broadcast against each other; the result has the shape of x1.
    The projected points are rescaled radially onto the boundary at the end, so the result
    is feasible to round-off whatever the iteration accuracy.

    Args:
        x1, x2: coordinates of the points.
        a1, a2: semi-axis factors (> 0).
        g: radii (>= 0); g = 0 is the degenerate ellipse {c}.
        c1, c2: centres.
        method: ``"mu"`` (robust Newton in the multiplier) or ``"angle"`` (the paper's
            Newton + bisection in the angle t).
        tol: relative stopping tolerance of the scalar iteration.
        max_it: iteration limit per point.

    Returns:
        The projected coordinates (p1, p2) and a :class:`ProjectionInfo`.
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    x1, x2, a1, a2, g, c1, c2 = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (x1, x2, a1, a2, g, c1, c2))
    )
    _check_inputs(a1, a2, g)
    y1, y2 = x1 - c1, x2 - c2
    p1, p2 = np.array(x1, dtype=float), np.array(x2, dtype=float)
    zero = g == 0.0
    p1[zero], p2[zero] = c1[zero], c2[zero]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.hypot(y1 / (a1 * g), y2 / (a2 * g))
    # points within round-off of the boundary count as inside: exact idempotence
    out = np.flatnonzero(~zero & (r > 1.0 + 0.5 * _INSIDE_RTOL))
    its = np.zeros(0, dtype=np.int64)
    bis = np.zeros(0, dtype=np.int64)
    if out.size:
        e1, e2 = (a1 * g).ravel()[out], (a2 * g).ravel()[out]
        s = np.maximum(e1, e2)  # scale so that max(e) = 1: no overflow/underflow in squares
        e1, e2 = e1 / s, e2 / s
        z1, z2 = y1.ravel()[out] / s, y2.ravel()[out] / s
        u1, u2 = np.abs(z1), np.abs(z2)
        if method == "mu":
            q1, q2, its = _mu_newton(u1, u2, e1, e2, tol, max_it)
            bis = np.zeros_like(its)
        else:
            q1, q2, its, bis = _angle_newton_bisection(u1, u2, e1, e2, tol, max_it)
        # radial rescale onto the boundary (feasibility to round-off)
        rho = np.hypot(q1 / e1, q2 / e2)
        q1, q2 = q1 / rho, q2 / rho
        p1.ravel()[out] = c1.ravel()[out] + s * np.copysign(q1, z1)
        p2.ravel()[out] = c2.ravel()[out] + s * np.copysign(q2, z2)
    info = ProjectionInfo(
        n_projected=int(out.size),
        iterations_max=int(its.max()) if its.size else 0,
        iterations_mean=float(its.mean()) if its.size else 0.0,
        bisections_max=int(bis.max()) if bis.size else 0,
        not_converged=int(np.count_nonzero(its >= max_it)),
    )
    return p1, p2, info


def project_circle(
    x1: np.ndarray,
    x2: np.ndarray,
    radius: np.ndarray,
    c1: np.ndarray | float = 0.0,
    c2: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Project points onto discs ||x - c|| <= radius by the closed form (2.4). Process-local."""
    x1, x2, radius, c1, c2 = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (x1, x2, radius, c1, c2))
    )
    if np.any(~np.isfinite(radius)) or np.any(radius < 0):
        raise ValueError("radius: expected finite non-negative values")
    y1, y2 = x1 - c1, x2 - c2
    nrm = np.hypot(y1, y2)
    out = nrm > radius * (1.0 + 4 * _EPS)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(out, radius / nrm, 1.0)
    p1 = np.where(out, c1 + scale * y1, x1)
    p2 = np.where(out, c2 + scale * y2, x2)
    return p1, p2


def projection_residuals(
    x1: np.ndarray,
    x2: np.ndarray,
    p1: np.ndarray,
    p2: np.ndarray,
    a1: np.ndarray,
    a2: np.ndarray,
    g: np.ndarray,
    c1: np.ndarray | float = 0.0,
    c2: np.ndarray | float = 0.0,
) -> dict[str, np.ndarray]:
    """Check a projection p of x: feasibility, optimality (normal cone) and scale.

    Returns per point: ``infeas`` = max(0, ||(p-c)/(g a)|| - 1); ``angle`` = |sin| of the
    angle between x - p and the outward normal n = ((p-c)/e^2) (0 for inside points);
    ``outward`` = False where x - p points into the ellipse (a violation).
    """
    x1, x2, p1, p2, a1, a2, g, c1, c2 = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (x1, x2, p1, p2, a1, a2, g, c1, c2))
    )
    e1, e2 = a1 * g, a2 * g
    s = np.maximum(e1, e2)
    pos = s > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        q1, q2 = (p1 - c1) / s, (p2 - c2) / s
        f1, f2 = e1 / s, e2 / s
        infeas = np.where(pos, np.maximum(0.0, np.hypot(q1 / f1, q2 / f2) - 1.0), 0.0)
        n1, n2 = q1 / (f1 * f1), q2 / (f2 * f2)
        d1, d2 = (x1 - p1) / s, (x2 - p2) / s
        nn, dn = np.hypot(n1, n2), np.hypot(d1, d2)
        scale = np.maximum(np.hypot(x1 - c1, x2 - c2) / s, 1.0)
        cross = np.abs(n1 * d2 - n2 * d1) / (nn * scale)
        dot = n1 * d1 + n2 * d2
    moved = pos & (dn > 0)
    tangential = np.where(moved, cross, 0.0)
    outward = np.where(moved, dot >= 0, True)
    return {"infeas": infeas, "tangential": tangential, "outward": outward}
