"""Separable convex constraint sets of problem (2.1): lower bounds, circles and ellipses.

Every block addresses the vector through **process-local** index arrays (indices into the
local array of a PETSc Vec, ``vec.array``), so all operations here are process-local numpy
work; global reductions (norms, the minimum feasible step) are done by the caller.
:class:`ProductSet` combines disjoint blocks into Λ = Λ_1 x ... x Λ_2m of (2.1); variables
not addressed by any block are free.

What KPRGP needs from a set: the projection P_Λ, the active set A(x), the reduced gradient
r^red = (x - P_Λ(x - α r))/α and its free / chopped parts φ, ψ, and the largest feasible
step along -p.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

from orthofric.profiling import timed
from orthofric.qp.ellipse import METHODS, project_circle, project_ellipse

logger = logging.getLogger(__name__)


#: Above this many runs of unconstrained entries, ``free_dot`` gathers them by index instead.
_MAX_RUNS = 64

#: Relative tolerance of the ellipse active test ||(x - c)/(g a)|| >= 1 - ACTIVE_RTOL.
ACTIVE_RTOL = 1e-12


def _as_index(idx: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(idx)
    if arr.ndim != 1 or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name}: expected a 1-D integer array of local indices")
    return arr.astype(np.int64)


def _as_data(value: np.ndarray | float, size: int, name: str) -> np.ndarray:
    val = np.asarray(value, dtype=float)
    if val.shape not in ((), (1,), (size,)):
        raise ValueError(
            f"{name}: expected a scalar or {size} values (one per index), got shape {val.shape}"
        )
    arr = np.array(np.broadcast_to(val, (size,)))
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values")
    return arr


class ConvexSet(ABC):
    """A family of independent closed convex blocks on process-local indices."""

    @property
    @abstractmethod
    def indices(self) -> np.ndarray:
        """All local indices the blocks constrain."""

    @abstractmethod
    def project(self, x: np.ndarray) -> None:
        """Project the local array x onto the set, in place."""

    @abstractmethod
    def active(self, x: np.ndarray, mask: np.ndarray, rtol: float = ACTIVE_RTOL) -> None:
        """Set mask[i] = True for every index i of an active block at feasible x (within the
        relative distance ``rtol`` of the boundary, where the set has a scale)."""

    @abstractmethod
    def feasible_step(self, x: np.ndarray, p: np.ndarray) -> float:
        """Largest α >= 0 with x - α p in the set (local; np.inf if unbounded)."""

    @abstractmethod
    def violation(self, x: np.ndarray) -> float:
        """Largest constraint violation at x (local, absolute, 0 if feasible)."""

    @abstractmethod
    def shifted(self, shift: np.ndarray) -> ConvexSet:
        """The set translated by the local vector ``shift`` (radii shared, not copied)."""

    @abstractmethod
    def extent(self) -> float:
        """A length scale of the set: its largest |coordinate| bound (local, 0 if empty)."""

    def sliding(self, x: np.ndarray, r: np.ndarray, active: np.ndarray,  # noqa: B027
                mask: np.ndarray) -> None:
        """Set mask[i] = True on the active curved blocks that the descent direction -r
        pushes outward (rᵀn < 0, n the outer normal): they can only slide along the boundary,
        so MPGP's splitting counts their reduced gradient as free (Dostál and Kozubek 2012).
        Blocks without curvature (bounds) have a zero reduced gradient there: nothing to do."""

    def tangents(self, x: np.ndarray, r: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, ...]:
        """The sliding blocks' tangent lines and curvatures (see :class:`Face`): index arrays
        i1, i2, unit tangents t1, t2 and κ = μ tᵀ∇²c t (none for blocks without curvature)."""
        empty = np.zeros(0)
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), empty, empty, empty


class BoundSet(ConvexSet):
    """Lower bounds x[idx] >= lower.

    Args:
        idx: local indices.
        lower: lower limits l (scalar or one per index).
    """

    def __init__(self, idx: np.ndarray, lower: np.ndarray | float = 0.0) -> None:
        self.idx = _as_index(idx, "idx")
        self.lower = _as_data(lower, self.idx.size, "lower")

    @property
    def indices(self) -> np.ndarray:
        return self.idx

    def project(self, x: np.ndarray) -> None:
        x[self.idx] = np.maximum(x[self.idx], self.lower)

    def active(self, x: np.ndarray, mask: np.ndarray, rtol: float = ACTIVE_RTOL) -> None:
        mask[self.idx] = x[self.idx] <= self.lower  # no scale of its own: exact

    def feasible_step(self, x: np.ndarray, p: np.ndarray) -> float:
        pi = p[self.idx]
        pos = pi > 0
        if not np.any(pos):
            return np.inf
        return float(np.min(np.maximum(x[self.idx][pos] - self.lower[pos], 0.0) / pi[pos]))

    def violation(self, x: np.ndarray) -> float:
        return float(np.max(self.lower - x[self.idx], initial=0.0))

    def shifted(self, shift: np.ndarray) -> BoundSet:
        return BoundSet(self.idx, self.lower + shift[self.idx])

    def extent(self) -> float:
        return float(np.max(np.abs(self.lower), initial=0.0))


class EllipseSet(ConvexSet):
    """Ellipses ((x[idx1]-c1)/a1)^2 + ((x[idx2]-c2)/a2)^2 <= g^2, one per index pair.

    g = 0 is the degenerate ellipse {c}. The radii are held in one array that shifted copies
    share, so :meth:`set_radius` on the original also changes every copy (used when the
    Coulomb fixed point changes the slip bounds between SMALSE-M calls).

    Args:
        idx1, idx2: local indices of the two components of each block.
        a1, a2: semi-axis factors (> 0).
        g: radii (>= 0).
        c1, c2: centres.
        method: ellipse projection method, ``"mu"`` or ``"angle"`` (see orthofric.qp.ellipse).
    """

    def __init__(
        self,
        idx1: np.ndarray,
        idx2: np.ndarray,
        a1: np.ndarray | float,
        a2: np.ndarray | float,
        g: np.ndarray | float,
        c1: np.ndarray | float = 0.0,
        c2: np.ndarray | float = 0.0,
        method: str = "mu",
    ) -> None:
        self.idx1 = _as_index(idx1, "idx1")
        self.idx2 = _as_index(idx2, "idx2")
        if self.idx1.size != self.idx2.size:
            raise ValueError("idx1, idx2: expected arrays of equal length")
        m = self.idx1.size
        self.a1, self.a2 = _as_data(a1, m, "a1"), _as_data(a2, m, "a2")
        if np.any(self.a1 <= 0) or np.any(self.a2 <= 0):
            raise ValueError("a1, a2: expected positive semi-axis factors")
        self.g = _as_data(g, m, "g")
        if np.any(self.g < 0):
            raise ValueError("g: expected non-negative radii")
        self.c1, self.c2 = _as_data(c1, m, "c1"), _as_data(c2, m, "c2")
        if method not in METHODS:
            raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
        self.method = method

    @property
    def indices(self) -> np.ndarray:
        return np.concatenate([self.idx1, self.idx2])

    def set_radius(self, g: np.ndarray | float) -> None:
        """Change the radii g in place (shared with shifted copies)."""
        new = _as_data(g, self.g.size, "g")
        if np.any(new < 0):
            raise ValueError("g: expected non-negative radii")
        self.g[:] = new

    def _radius2(self, x: np.ndarray) -> np.ndarray:
        """((x1-c1)/(g a1))^2 + ((x2-c2)/(g a2))^2 (inf off-centre for g = 0)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            r2 = ((x[self.idx1] - self.c1) / (self.g * self.a1)) ** 2 + (
                (x[self.idx2] - self.c2) / (self.g * self.a2)
            ) ** 2
        return np.where(np.isnan(r2), np.inf, r2)

    def _project_pairs(self, x1: np.ndarray, x2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p1, p2, _ = project_ellipse(
            x1, x2, self.a1, self.a2, self.g, self.c1, self.c2, method=self.method
        )
        return p1, p2

    def project(self, x: np.ndarray) -> None:
        x[self.idx1], x[self.idx2] = self._project_pairs(x[self.idx1], x[self.idx2])

    def active(self, x: np.ndarray, mask: np.ndarray, rtol: float = ACTIVE_RTOL) -> None:
        act = (self.g == 0) | (self._radius2(x) >= (1.0 - rtol) ** 2)
        mask[self.idx1] = act
        mask[self.idx2] = act

    def feasible_step(self, x: np.ndarray, p: np.ndarray) -> float:
        # largest root of A α^2 - 2 B α + C = 0, with d = (x - c)/(g a), q = p/(g a)
        with np.errstate(divide="ignore", invalid="ignore"):
            s1, s2 = self.g * self.a1, self.g * self.a2
            d1, d2 = (x[self.idx1] - self.c1) / s1, (x[self.idx2] - self.c2) / s2
            q1, q2 = p[self.idx1] / s1, p[self.idx2] / s2
        moving = (p[self.idx1] != 0) | (p[self.idx2] != 0)
        if not np.any(moving):
            return np.inf
        if np.any(moving & (self.g == 0)):
            return 0.0
        d1, d2, q1, q2 = d1[moving], d2[moving], q1[moving], q2[moving]
        aa = q1 * q1 + q2 * q2
        bb = d1 * q1 + d2 * q2
        cc = np.minimum(d1 * d1 + d2 * d2 - 1.0, 0.0)
        sq = np.sqrt(np.maximum(bb * bb - aa * cc, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            alpha = np.where(bb >= 0, (bb + sq) / aa, -cc / (sq - bb))
        alpha = np.where(np.isfinite(alpha), alpha, 0.0)
        return float(np.min(np.maximum(alpha, 0.0)))

    def sliding(self, x: np.ndarray, r: np.ndarray, active: np.ndarray,  # noqa: B027
                mask: np.ndarray) -> None:
        # outer normal of ((x - c)/(g a))² = 1: ∝ (x - c)/(g a)²; g = 0 (a point) never slides
        with np.errstate(divide="ignore", invalid="ignore"):
            s1, s2 = (self.g * self.a1) ** 2, (self.g * self.a2) ** 2
            rn = (r[self.idx1] * (x[self.idx1] - self.c1) / s1
                  + r[self.idx2] * (x[self.idx2] - self.c2) / s2)
        sl = active[self.idx1] & (self.g > 0) & (rn < 0)
        mask[self.idx1] |= sl
        mask[self.idx2] |= sl

    def tangents(self, x: np.ndarray, r: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, ...]:
        # c(x) = ½(||(x - c)/(g a)||² - 1), n = ∇c = (x - c)/(g a)², ∇²c = diag(1/(g a)²);
        # the multiplier of r + μ n = 0 (least squares) is μ = -rᵀn / nᵀn > 0 on sliding blocks
        mask = np.zeros(x.size, dtype=bool)
        self.sliding(x, r, active, mask)
        sl = mask[self.idx1]
        i1, i2 = self.idx1[sl], self.idx2[sl]
        s1, s2 = (self.g[sl] * self.a1[sl]) ** 2, (self.g[sl] * self.a2[sl]) ** 2
        n1, n2 = (x[i1] - self.c1[sl]) / s1, (x[i2] - self.c2[sl]) / s2
        nn = n1 * n1 + n2 * n2
        mu = -(r[i1] * n1 + r[i2] * n2) / nn
        norm = np.sqrt(nn)
        t1, t2 = -n2 / norm, n1 / norm
        kappa = mu * (t1 * t1 / s1 + t2 * t2 / s2)
        return i1, i2, t1, t2, kappa

    def violation(self, x: np.ndarray) -> float:
        # (||(x - c)/a|| - g)_+ min(a): a lower bound of the distance to the ellipse
        amin = np.minimum(self.a1, self.a2)
        rn = np.hypot((x[self.idx1] - self.c1) / self.a1, (x[self.idx2] - self.c2) / self.a2)
        return float(np.max(np.maximum(rn - self.g, 0.0) * amin, initial=0.0))

    def extent(self) -> float:
        return float(max(np.max(np.abs(self.c1) + self.g * self.a1, initial=0.0),
                         np.max(np.abs(self.c2) + self.g * self.a2, initial=0.0)))

    def shifted(self, shift: np.ndarray) -> EllipseSet:
        new = EllipseSet(
            self.idx1,
            self.idx2,
            self.a1,
            self.a2,
            0.0,
            self.c1 + shift[self.idx1],
            self.c2 + shift[self.idx2],
            method=self.method,
        )
        new.g = self.g  # shared radii
        return new


class CircleSet(EllipseSet):
    """Discs ||(x[idx1], x[idx2]) - c|| <= radius with the closed-form projection (2.4).

    Args:
        idx1, idx2: local indices of the two components of each block.
        radius: radii (>= 0).
        c1, c2: centres.
    """

    def __init__(
        self,
        idx1: np.ndarray,
        idx2: np.ndarray,
        radius: np.ndarray | float,
        c1: np.ndarray | float = 0.0,
        c2: np.ndarray | float = 0.0,
    ) -> None:
        radius = _as_data(radius, np.asarray(idx1).size, "radius")
        if np.any(radius < 0):
            raise ValueError("radius: expected non-negative radii")
        super().__init__(idx1, idx2, 1.0, 1.0, radius, c1, c2)

    def _project_pairs(self, x1: np.ndarray, x2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return project_circle(x1, x2, self.g, self.c1, self.c2)

    def shifted(self, shift: np.ndarray) -> CircleSet:
        new = CircleSet(
            self.idx1, self.idx2, 0.0, self.c1 + shift[self.idx1], self.c2 + shift[self.idx2]
        )
        new.g = self.g
        return new


class Face:
    """The curved face of a feasible x: the free variables and the tangent lines of the sliding
    blocks (active ellipses that -r pushes outward), with the curvature of the Lagrangian.

    Moving along the face and back onto the ellipses by the projection, q changes to second
    order as the quadratic with the Hessian Πᵀ(A + D)Π: Π the orthogonal projector onto the
    face (identity on free variables, t tᵀ on a sliding block, 0 elsewhere) and D = μ ∇²c on
    the sliding blocks (the Lagrangian's Hessian; in the tangent coordinate the scalar κ). A
    CG solve with this Hessian is the Newton step of the problem restricted to the face, which
    is what lets sliding blocks move by more than one gradient step per A application.

    Args:
        free: mask of the free variables (in no active block).
        i1, i2, t1, t2, kappa: sliding blocks' indices, unit tangents and curvatures κ >= 0.
    """

    def __init__(self, free: np.ndarray, i1: np.ndarray, i2: np.ndarray, t1: np.ndarray,
                 t2: np.ndarray, kappa: np.ndarray) -> None:
        self.free, self.i1, self.i2, self.t1, self.t2 = free, i1, i2, t1, t2
        self.kappa = kappa

    @property
    def n_sliding(self) -> int:
        """Number of sliding blocks (process-local)."""
        return int(self.i1.size)

    def project(self, v: np.ndarray) -> np.ndarray:
        """Π v: v on free variables, its tangential part on sliding blocks, 0 elsewhere."""
        out = np.where(self.free, v, 0.0)
        s = v[self.i1] * self.t1 + v[self.i2] * self.t2
        out[self.i1], out[self.i2] = s * self.t1, s * self.t2
        return out

    def curvature(self, v: np.ndarray) -> np.ndarray:
        """D v for v on the face: κ times the tangential part on sliding blocks, 0 elsewhere."""
        out = np.zeros_like(v)
        s = self.kappa * (v[self.i1] * self.t1 + v[self.i2] * self.t2)
        out[self.i1], out[self.i2] = s * self.t1, s * self.t2
        return out


class ProductSet:
    """The product Λ of disjoint blocks on a local array of length n_local; the rest is free.

    Args:
        blocks: the constraint blocks (their index sets must be disjoint).
        n_local: length of the local array.
    """

    def __init__(self, blocks: Sequence[ConvexSet], n_local: int) -> None:
        self.blocks = tuple(blocks)
        self.n_local = int(n_local)
        idx = (
            np.concatenate([b.indices for b in self.blocks])
            if self.blocks
            else np.zeros(0, dtype=np.int64)
        )
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_local):
            raise ValueError(f"blocks: local indices must lie in [0, {self.n_local})")
        if np.unique(idx).size != idx.size:
            raise ValueError("blocks: index sets of the constraint blocks must be disjoint")
        self.constrained = np.sort(idx)
        self._scratch: np.ndarray | None = None
        # the unconstrained entries as runs [start, stop): the TFETI dual keeps each rank's
        # contact rows last, so these are one or a few slices (no gather); many runs: indices
        free = np.ones(self.n_local, dtype=np.int8)
        free[self.constrained] = 0
        edges = np.diff(np.concatenate([[0], free, [0]]))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        self._free_runs = list(zip(starts.tolist(), stops.tolist(), strict=True))
        self._free_index = (None if len(self._free_runs) <= _MAX_RUNS else
                            np.setdiff1d(np.arange(self.n_local), self.constrained))

    @timed("projection")
    def project(self, x: np.ndarray) -> None:
        """Project the local array onto Λ in place."""
        for b in self.blocks:
            b.project(x)

    def active_mask(self, x: np.ndarray) -> np.ndarray:
        """Boolean mask of the active set A(x) over the local array."""
        mask = np.zeros(self.n_local, dtype=bool)
        for b in self.blocks:
            b.active(x, mask)
        return mask

    def feasible_step(self, x: np.ndarray, p: np.ndarray) -> float:
        """Largest α with x - α p in Λ (process-local; the caller takes the global min)."""
        return min((b.feasible_step(x, p) for b in self.blocks), default=np.inf)

    def sliding_mask(self, x: np.ndarray, r: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Mask of the active curved blocks that -r pushes outward (see ConvexSet.sliding)."""
        mask = np.zeros(self.n_local, dtype=bool)
        for b in self.blocks:
            b.sliding(x, r, active, mask)
        return mask

    def face(self, x: np.ndarray, r: np.ndarray, active: np.ndarray) -> Face:
        """The curved face of x (free variables and sliding blocks' tangents, see Face)."""
        parts = [b.tangents(x, r, active) for b in self.blocks]
        cat = [np.concatenate([p[k] for p in parts]) if parts else np.zeros(0)
               for k in range(5)]
        return Face(~active, cat[0].astype(np.int64), cat[1].astype(np.int64), *cat[2:])

    def violation(self, x: np.ndarray) -> float:
        """Largest violation over the blocks (process-local)."""
        return max((b.violation(x) for b in self.blocks), default=0.0)

    def free_dot(self, u: np.ndarray, v: np.ndarray) -> float:
        """Σ u_i v_i over the unconstrained entries (process-local)."""
        if self._free_index is not None:
            return float(np.dot(u[self._free_index], v[self._free_index]))
        return float(sum(np.dot(u[a:b], v[a:b]) for a, b in self._free_runs))

    def projected_step_constrained(self, x: np.ndarray, r: np.ndarray,
                                   alpha: float) -> np.ndarray:
        """P_Λ(x - α r) on the constrained entries only (in ``constrained`` order): the work of
        the blocks, no full-length array (the blocks read and write their own entries of a
        scratch array only)."""
        if self._scratch is None:
            self._scratch = np.zeros(self.n_local)
        c, buf = self.constrained, self._scratch
        buf[c] = x[c] - alpha * r[c]
        self.project(buf)
        return buf[c]

    def projected_step(self, x: np.ndarray, r: np.ndarray, alpha: float) -> np.ndarray:
        """P_Λ(x - α r) (free variables exactly x - α r)."""
        y = x - alpha * r
        self.project(y)
        return y

    def reduced_gradient(
        self, x: np.ndarray, r: np.ndarray, alpha: float, y: np.ndarray | None = None
    ) -> np.ndarray:
        """r^red = (x - P_Λ(x - α r))/α; exactly r on free variables.

        Args:
            x: feasible local array.
            r: local gradient.
            alpha: the fixed step α > 0.
            y: P_Λ(x - α r) if already computed.
        """
        if y is None:
            y = self.projected_step(x, r, alpha)
        red = r.copy()
        c = self.constrained
        red[c] = (x[c] - y[c]) / alpha
        return red

    def extent(self) -> float:
        """Largest extent of the blocks (process-local; 0 without blocks)."""
        return max((b.extent() for b in self.blocks), default=0.0)

    def shifted(self, shift: np.ndarray) -> ProductSet:
        """Λ translated by the local vector ``shift`` (radii shared with the original)."""
        return ProductSet([b.shifted(shift) for b in self.blocks], self.n_local)
