"""The QP problem object of (2.1) with optional equality constraints G x = e.

min ½ xᵀA x - bᵀx  subject to  x ∈ Λ (bounds, circles, ellipses),  G x = e.

A is any PETSc Mat (AIJ, dense or shell), applied only through ``A.mult``. G is given by its
transpose Gt, a PETSc AIJ Mat with n rows distributed like x and n_eq columns; e is a numpy
array replicated on every rank. The circular transformation of Remark 2.1 is a wrapper that
builds the transformed problem and maps solutions back.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
from collections.abc import Sequence

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from orthofric.profiling import timed
from orthofric.sets import BoundSet, CircleSet, ConvexSet, EllipseSet, ProductSet

logger = logging.getLogger(__name__)


#: Sums of squares below this are recomputed scaled (their squares may have underflowed).
_TINY_SUM = 1e-250


def global_norm(a: np.ndarray, comm: MPI.Comm | None = None) -> float:
    """Overflow- and underflow-safe 2-norm: of a distributed array (a = the local part, the
    sum over ``comm``) or of a replicated one (comm None).

    Collective when comm is given. The plain sum of squares is kept when it is finite and
    not tiny (one reduction); otherwise the entries are first divided by the global max|a|,
    so that the norm is right whenever it is representable, where sqrt(aᵀa) gives inf from
    entries of about 1e155 on and 0 below about 1e-162.
    """
    ss = float(np.dot(a, a))
    if comm is not None:
        ss = comm.allreduce(ss, op=MPI.SUM)
    if np.isfinite(ss) and ss > _TINY_SUM:
        return float(np.sqrt(ss))
    s = float(np.max(np.abs(a), initial=0.0))
    if comm is not None:
        s = comm.allreduce(s, op=MPI.MAX)
    if s == 0.0 or not np.isfinite(s):
        return s
    ss = float(np.dot(a / s, a / s))
    if comm is not None:
        ss = comm.allreduce(ss, op=MPI.SUM)
    return s * float(np.sqrt(ss))


def vec_norm(v: PETSc.Vec) -> float:
    """Overflow-safe 2-norm of a PETSc Vec (collective), see :func:`global_norm`."""
    return global_norm(v.getArray(readonly=True), v.getComm().tompi4py())


def _check_finite_vec(v: PETSc.Vec, name: str) -> None:
    bad = int(np.count_nonzero(~np.isfinite(v.getArray(readonly=True))))
    if v.getComm().tompi4py().allreduce(bad, op=MPI.SUM):
        raise ValueError(f"{name}: expected finite entries, found non-finite values")


class EqualityConstraints:
    """G x = e with G given by its transpose Gt; G Gᵀ factorised once (small, replicated).

    Collective. Provides G x (replicated numpy), Gᵀ y (local numpy), the orthonormalised
    Ĝ = L⁻¹ G with G Gᵀ = L Lᵀ, and the projector P = I - Gᵀ(G Gᵀ)⁻¹G onto ker G.
    """

    def __init__(self, Gt: PETSc.Mat, e: np.ndarray) -> None:
        comm = Gt.getComm().tompi4py()
        self.comm = comm
        n_eq = Gt.getSize()[1]
        e = np.asarray(e, dtype=float)
        if e.shape != (n_eq,):
            raise ValueError(f"e: expected a replicated array of shape ({n_eq},), got {e.shape}")
        if not np.all(np.isfinite(e)):
            raise ValueError("e: expected finite entries")
        self.e = e.copy()
        self.n_eq = n_eq
        if Gt.getType() in (PETSc.Mat.Type.DENSE, PETSc.Mat.Type.SEQDENSE, PETSc.Mat.Type.MPIDENSE):
            Gt = Gt.convert(PETSc.Mat.Type.AIJ)
        ai, aj, av = Gt.getValuesCSR()
        nloc = Gt.getLocalSize()[0]
        self.Gt_loc = sp.csr_matrix((av, aj, ai), shape=(nloc, n_eq))
        if not np.all(np.isfinite(self.Gt_loc.data)):
            raise ValueError("Gt: expected finite entries")
        self.G_loc = self.Gt_loc.T.tocsr()  # G x by rows: 5x faster than Gt_loc.T @ x
        GGt = np.asarray((self.G_loc @ self.Gt_loc).todense())
        GGt = comm.allreduce(GGt, op=MPI.SUM)
        try:
            self.L = np.linalg.cholesky(GGt)
        except np.linalg.LinAlgError as err:
            raise ValueError("Gt: G Gᵀ is singular, expected G of full row rank") from err

    def G(self, x: np.ndarray) -> np.ndarray:
        """G x, replicated (collective)."""
        return self.comm.allreduce(self.G_loc @ x, op=MPI.SUM)

    def Gt(self, y: np.ndarray) -> np.ndarray:
        """Gᵀ y for replicated y, local part."""
        return self.Gt_loc @ y

    def solve_L(self, y: np.ndarray) -> np.ndarray:
        """L⁻¹ y (triangular solve; process-local work)."""
        return scipy.linalg.solve_triangular(self.L, y, lower=True, check_finite=False)

    def solve_Lt(self, y: np.ndarray) -> np.ndarray:
        """L⁻ᵀ y (triangular solve; process-local work)."""
        return scipy.linalg.solve_triangular(self.L, y, lower=True, trans="T",
                                             check_finite=False)

    @timed("coarse")
    def solve_GGt(self, y: np.ndarray) -> np.ndarray:
        """(G Gᵀ)⁻¹ y (replicated, process-local work)."""
        return self.solve_Lt(self.solve_L(y))

    def G_hat(self, x: np.ndarray) -> np.ndarray:
        """Ĝ x = L⁻¹ G x, replicated (collective)."""
        return self.solve_L(self.G(x))

    def G_hat_t(self, mu: np.ndarray) -> np.ndarray:
        """Ĝᵀ μ = Gᵀ L⁻ᵀ μ, local part."""
        return self.Gt(self.solve_Lt(mu))

    def Q(self, x: np.ndarray) -> np.ndarray:
        """Q x = Gᵀ(G Gᵀ)⁻¹ G x, the projector onto range Gᵀ (collective)."""
        return self.Gt(self.solve_GGt(self.G(x)))

    def least_norm(self, free: np.ndarray | None = None) -> np.ndarray:
        """λ_im = Gᵀ(G Gᵀ)⁻¹ e, the least-norm solution of G x = e (local part).

        With a local boolean mask ``free`` (the unconstrained entries), the least-norm solution
        supported on those entries only, G_fᵀ(G_f G_fᵀ)⁻¹ e, when G_f has full row rank (for the
        TFETI dual: the gluing and Dirichlet multipliers). Then λ_im has zero contact part,
        the homogenisation shifts no bound or ellipse centre, and x̃ = 0 is feasible for every
        set containing 0. Falls back to the full least-norm solution otherwise. Collective.
        """
        if free is not None:
            gf = self.Gt_loc[np.flatnonzero(free)]
            ggt = self.comm.allreduce(np.asarray((gf.T @ gf).todense()), op=MPI.SUM)
            try:
                chol = np.linalg.cholesky(ggt)
                cond_ok = np.min(np.diag(chol)) > 1e-8 * np.max(np.diag(chol))
            except np.linalg.LinAlgError:
                cond_ok = False
            if cond_ok:
                y = scipy.linalg.cho_solve((chol, True), self.e)
                out = np.zeros(self.Gt_loc.shape[0])
                out[np.flatnonzero(free)] = gf @ y
                return out
        return self.Gt(self.solve_GGt(self.e))


class QPProblem:
    """QP data: A (PETSc Mat), b (PETSc Vec), constraint blocks, optional Gt and e.

    Collective (validates that all input is finite).

    Args:
        A: symmetric positive (semi)definite operator, applied with ``A.mult``.
        b: linear term.
        blocks: constraint blocks on local indices of b's layout (or a ProductSet).
        Gt: transpose of the equality matrix G (n x n_eq, rows distributed like b), or None.
        e: right-hand side of G x = e (replicated numpy); zeros if None and Gt is given.
    """

    def __init__(
        self,
        A: PETSc.Mat,
        b: PETSc.Vec,
        blocks: Sequence[ConvexSet] | ProductSet = (),
        Gt: PETSc.Mat | None = None,
        e: np.ndarray | None = None,
    ) -> None:
        n_loc = b.getLocalSize()
        if A.getLocalSize() != (n_loc, n_loc):
            raise ValueError(
                f"A: expected local size ({n_loc}, {n_loc}) matching b, got {A.getLocalSize()}"
            )
        _check_finite_vec(b, "b")
        self.A, self.b = A, b
        self.comm = b.getComm().tompi4py()
        self.sets = blocks if isinstance(blocks, ProductSet) else ProductSet(blocks, n_loc)
        if self.sets.n_local != n_loc:
            raise ValueError("blocks: ProductSet built for a different local size than b")
        if e is not None and Gt is None:
            raise ValueError("e: given without Gt")
        self.Gt = Gt
        self.eq: EqualityConstraints | None = None
        if Gt is not None:
            if Gt.getLocalSize()[0] != n_loc:
                raise ValueError("Gt: expected rows distributed like b")
            self.eq = EqualityConstraints(Gt, np.zeros(Gt.getSize()[1]) if e is None else e)

    def create_vec(self) -> PETSc.Vec:
        """A zero vector in the layout of b."""
        v = self.b.duplicate()
        v.set(0.0)
        return v


class _ScaledOperator:
    """Shell context for D A D with D diagonal (a PETSc Vec)."""

    def __init__(self, A: PETSc.Mat, D: PETSc.Vec) -> None:
        self.A, self.D = A, D
        self.work = D.duplicate()

    def mult(self, mat: PETSc.Mat, x: PETSc.Vec, y: PETSc.Vec) -> None:
        self.work.pointwiseMult(self.D, x)
        self.A.mult(self.work, y)
        y.pointwiseMult(y, self.D)


class CircularTransform:
    """Remark 2.1: y = D⁻¹x with D = diag(1, ..., a) turns ellipses into circles.

    The transformed problem has Hessian D A D (a shell Mat), linear term D b, Gt scaled to
    D Gt, bounds unchanged and circles of radius g (shared with the original ellipses, so
    radius changes propagate) centred at c/a. Collective.

    Args:
        qp: the problem with ellipse blocks.
    """

    def __init__(self, qp: QPProblem) -> None:
        self.original = qp
        D = qp.create_vec()
        D.set(1.0)
        d = D.array
        blocks: list[ConvexSet] = []
        self.eccentricity = 1.0  # largest semi-axis ratio (local)
        for blk in qp.sets.blocks:
            if isinstance(blk, EllipseSet) and not isinstance(blk, CircleSet):
                d[blk.idx1], d[blk.idx2] = blk.a1, blk.a2
                ratio = np.maximum(blk.a1 / blk.a2, blk.a2 / blk.a1)
                self.eccentricity = max(self.eccentricity, float(np.max(ratio, initial=1.0)))
                circ = CircleSet(blk.idx1, blk.idx2, 0.0, blk.c1 / blk.a1, blk.c2 / blk.a2)
                circ.g = blk.g
                blocks.append(circ)
            elif isinstance(blk, (BoundSet, CircleSet)):
                blocks.append(blk)
            else:
                raise ValueError(f"qp: block type {type(blk).__name__} has no circular form")
        self.D = D
        A = PETSc.Mat().createPython(
            (qp.A.getSizes()[0], qp.A.getSizes()[1]), _ScaledOperator(qp.A, D), comm=qp.A.comm
        )
        A.setUp()
        b = qp.b.duplicate()
        b.pointwiseMult(qp.b, D)
        Gt = None
        if qp.Gt is not None:
            Gt = qp.Gt.copy()
            Gt.diagonalScale(L=D)
        e = qp.eq.e if qp.eq is not None else None
        self.problem = QPProblem(A, b, ProductSet(blocks, qp.sets.n_local), Gt, e)

    def to_original(self, y: PETSc.Vec, x: PETSc.Vec) -> None:
        """x = D y."""
        x.pointwiseMult(self.D, y)

    def to_transformed(self, x: PETSc.Vec, y: PETSc.Vec) -> None:
        """y = D⁻¹ x."""
        y.pointwiseDivide(x, self.D)


def estimate_norm(mult, template: PETSc.Vec, max_it: int = 50, rtol: float = 1e-4) -> tuple[
    float, int
]:
    """Estimate ||A|| = λ_max of a symmetric PSD operator by power iteration.

    Collective. Starts from a deterministic pseudo-random vector (same on any number of
    ranks). Returns the estimate and the number of operator applications. A negative
    estimate is a Rayleigh quotient xᵀAx < -√ε ||x|| ||Ax|| met on the way (returned at once):
    proof that A is not positive semidefinite. 0 means A x = 0 for the start vector.

    Args:
        mult: callable mult(x, y) computing y = A x.
        template: a vector in the layout of A.
        max_it: iteration limit.
        rtol: stop when the Rayleigh quotient changes by less than rtol (relative).
    """
    x = template.duplicate()
    y = template.duplicate()
    lo, hi = x.getOwnershipRange()
    x.array[:] = 1.0 + 0.5 * np.sin(np.arange(lo, hi) * 1.2345 + 0.1)
    x.scale(1.0 / vec_norm(x))
    lam, its = 0.0, 0
    try:
        for its in range(1, max_it + 1):  # noqa: B007
            mult(x, y)
            new = x.dot(y)
            ny = vec_norm(y)
            if ny == 0.0:
                return 0.0, its
            if new < -np.sqrt(np.finfo(float).eps) * ny:
                return float(new), its
            y.copy(x)
            x.scale(1.0 / ny)
            if abs(new - lam) <= rtol * abs(new):
                lam = new
                break
            lam = new
    finally:
        x.destroy()
        y.destroy()
    return float(lam), its


def check_symmetric(A: PETSc.Mat, template: PETSc.Vec, rtol: float = 1e-6) -> int:
    """Refuse a visibly non-symmetric A: compare xᵀAy with yᵀAx for two deterministic
    pseudo-random vectors (the same on any number of ranks), relative to
    max(||Ax|| ||y||, ||Ay|| ||x||) <= ||A|| ||x|| ||y||.

    Collective. Costs two applications of A (returned). The tolerance leaves room for
    operators that are symmetric only to the accuracy of an inner solve.

    Raises:
        ValueError: naming ``A`` when the relative asymmetry exceeds rtol.
    """
    x, y = template.duplicate(), template.duplicate()
    ax, ay = template.duplicate(), template.duplicate()
    lo, hi = x.getOwnershipRange()
    i = np.arange(lo, hi)
    x.array[:] = np.sin(i * 0.7071 + 0.3)
    y.array[:] = np.cos(i * 1.6180 + 0.2) * (1.0 + 0.5 * np.sin(i * 0.1234))
    try:
        A.mult(x, ax)
        A.mult(y, ay)
        xay, yax = x.dot(ay), y.dot(ax)
        scale = max(vec_norm(ax) * vec_norm(y), vec_norm(ay) * vec_norm(x))
    finally:
        for v in (x, y, ax, ay):
            v.destroy()
    if abs(xay - yax) > rtol * scale:
        raise ValueError(
            f"A: expected a symmetric operator, but xᵀAy = {xay:.6e} and yᵀAx = {yax:.6e} "
            f"for two test vectors (relative difference {abs(xay - yax) / scale:.1e} > {rtol:g})"
        )
    return 2
