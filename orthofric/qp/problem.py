"""The QP problem object of (2.1) with optional equality constraints G x = e.

min ½ xᵀA x - bᵀx  subject to  x ∈ Λ (bounds, circles, ellipses),  G x = e.

A is any PETSc Mat (AIJ, dense or shell), applied only through ``A.mult``. G is given by its
transpose Gt, a PETSc AIJ Mat with n rows distributed like x and n_eq columns; e is a numpy
array replicated on every rank; G Gᵀ is assembled sparse and factorised once, in a
``coarse.CoarseSpace``. The circular transformation of Remark 2.1 is a wrapper that builds the
transformed problem and maps solutions back.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import scipy.linalg

from orthofric.qp.coarse import CoarseSpace
from orthofric.qp.sets import ConvexSet, ProductSet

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


class QPProblem:
    """QP data: A (PETSc Mat), b (PETSc Vec), constraint blocks, optional Gt and e.

    Collective (validates that all input is finite).

    Args:
        A: symmetric positive (semi)definite operator, applied with ``A.mult``.
        b: linear term.
        blocks: constraint blocks on local indices of b's layout (or a ProductSet).
        Gt: transpose of the equality matrix G (n x n_eq, rows distributed like b), or None.
        e: right-hand side of G x = e (replicated numpy); zeros if None and Gt is given.
        coarse: the coarse space of G x = e already built (e.g. ``DualProblem.coarse``),
            instead of Gt and e: its factor is shared, not recomputed.
        preconditioners: the approximate inverses M⁻¹ of A the problem offers, by name, each
            a callable that builds it (a Mat applied by ``mult``; built only when the solver's
            ``qps_pc`` names it, applied in face by KPRGP).
        default_preconditioner: what ``qps_pc auto`` (the default) takes: "none" or one of
            ``preconditioners`` (the TFETI dual's ``DualProblem.suggested_preconditioner``).
        A_fast: a cheaper, less accurate application of the same A (``DualProblem.F_single``:
            F with float32 S), or None. SMALSE-M then takes its search directions with it and
            recomputes the gradient at the iterate with A before each stopping test it passes
            (mixed precision, ``smalsem``); the norm estimate ||PAP|| uses A_fast (float32
            rounding, far below the estimate's tolerance), the homogenisation A. Under
            ``qps_circular`` the transformed problem has no A_fast (solved with A alone).

    Attributes:
        eq: the ``CoarseSpace`` of G x = e, or None.
        Gt: the matrix of ``eq`` (G = Gtᵀ diag(eq.weights) where the space has weights).
    """

    def __init__(
        self,
        A: PETSc.Mat,
        b: PETSc.Vec,
        blocks: Sequence[ConvexSet] | ProductSet = (),
        Gt: PETSc.Mat | None = None,
        e: np.ndarray | None = None,
        coarse: CoarseSpace | None = None,
        preconditioners: Mapping[str, Callable[[], PETSc.Mat]] | None = None,
        A_fast: PETSc.Mat | None = None,
        default_preconditioner: str = "none",
    ) -> None:
        n_loc = b.getLocalSize()
        for name, mat in (("A", A), ("A_fast", A_fast)):
            if mat is not None and mat.getLocalSize() != (n_loc, n_loc):
                raise ValueError(f"{name}: expected local size ({n_loc}, {n_loc}) matching b, "
                                 f"got {mat.getLocalSize()}")
        _check_finite_vec(b, "b")
        self.A, self.b, self.A_fast = A, b, A_fast
        self.comm = b.getComm().tompi4py()
        self.sets = blocks if isinstance(blocks, ProductSet) else ProductSet(blocks, n_loc)
        if self.sets.n_local != n_loc:
            raise ValueError("blocks: ProductSet built for a different local size than b")
        if coarse is not None and (Gt is not None or e is not None):
            raise ValueError("coarse: given together with Gt or e (it holds both)")
        if e is not None and Gt is None:
            raise ValueError("e: given without Gt")
        if coarse is not None:
            Gt = coarse.Gt
        if Gt is not None and Gt.getLocalSize()[0] != n_loc:
            raise ValueError("Gt: expected rows distributed like b")
        self.Gt = Gt
        self.eq: CoarseSpace | None = coarse
        self.preconditioners = dict(preconditioners or {})
        if default_preconditioner != "none" and default_preconditioner not in self.preconditioners:
            raise ValueError(f"default_preconditioner: expected 'none' or one of "
                             f"{list(self.preconditioners)}, got {default_preconditioner!r}")
        self.default_preconditioner = default_preconditioner
        if Gt is not None and coarse is None:
            self.eq = CoarseSpace(Gt, e)

    def create_vec(self) -> PETSc.Vec:
        """A zero vector in the layout of b."""
        v = self.b.duplicate()
        v.set(0.0)
        return v


def estimate_norm(mult, template: PETSc.Vec, max_it: int = 20, rtol: float = 1e-4) -> tuple[
    float, int
]:
    """Estimate ||A|| = λ_max of a symmetric PSD operator by Lanczos (full reorthogonalisation).

    Collective. Starts from a deterministic pseudo-random vector (same on any number of
    ranks). After step j the largest Ritz value θ of the tridiagonal T_j has the residual
    bound r = β_j |s_j| (s the Ritz vector in the Lanczos basis): an eigenvalue of A lies in
    [θ - r, θ + r], and θ ≤ λ_max. Stops when r <= rtol θ (or the basis spans an invariant
    subspace) and returns θ + r, an upper bound of λ_max once θ approximates it, so that
    α = 1.9 / estimate stays below 2 / ||A||. Returns the estimate and the number of
    operator applications. A negative estimate is a Rayleigh quotient xᵀAx < -√ε ||Ax|| met
    on the way (returned at once): proof that A is not positive semidefinite. 0 means A x = 0
    for the start vector.

    Args:
        mult: callable mult(x, y) computing y = A x.
        template: a vector in the layout of A.
        max_it: most Lanczos steps (applications of A).
        rtol: relative residual bound r / θ at which to stop.
    """
    comm = template.getComm().tompi4py()
    v = template.duplicate()
    w = template.duplicate()
    lo, hi = v.getOwnershipRange()
    if v.getSize() == 0:  # an empty problem (e.g. a dual without rows): A = 0
        v.destroy()
        w.destroy()
        return 0.0, 0
    v.array[:] = 1.0 + 0.5 * np.sin(np.arange(lo, hi) * 1.2345 + 0.1)
    v.scale(1.0 / vec_norm(v))
    # the Lanczos vectors as rows of one buffer: pages of unused rows are never touched
    basis = np.empty((max_it, hi - lo))
    alphas: list[float] = []
    betas: list[float] = []
    estimate, its = 0.0, 0
    try:
        for its in range(1, max_it + 1):  # noqa: B007
            basis[its - 1] = v.getArray(readonly=True)
            mult(v, w)
            wa = w.getArray()
            a = comm.allreduce(float(basis[its - 1] @ wa), op=MPI.SUM)
            nw = vec_norm(w)
            if nw == 0.0 and its == 1:
                return 0.0, its
            if a < -np.sqrt(np.finfo(float).eps) * nw:
                return float(a), its
            alphas.append(a)
            V = basis[:its]  # a view, no copy
            for _ in range(2):  # full reorthogonalisation, twice is enough
                wa -= comm.allreduce(V @ wa, op=MPI.SUM) @ V
            beta = vec_norm(w)
            theta, s = scipy.linalg.eigh_tridiagonal(np.array(alphas), np.array(betas))
            estimate = float(theta[-1])
            bound = beta * abs(float(s[-1, -1]))
            if bound <= rtol * abs(estimate) or beta <= np.finfo(float).eps * abs(estimate):
                estimate += bound
                break
            betas.append(beta)
            w.copy(v)
            v.scale(1.0 / beta)
        else:
            estimate += bound
    finally:
        v.destroy()
        w.destroy()
    return float(estimate), its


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
