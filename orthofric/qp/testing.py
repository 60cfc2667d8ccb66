"""Random strictly convex QPs of the contact-dual kind and a Clarabel reference, for the
tests and studies.

The global layout is a list of segments [free variables | contact triples (ν, t1, t2)];
under MPI the segments are split between ranks at a segment boundary, so every constraint
block is rank-local and the global problem is the same on any number of ranks (1 or 2).
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from orthofric._blas import BLAS_THREADS
from orthofric.qp.problem import QPProblem
from orthofric.qp.sets import BoundSet, CircleSet, EllipseSet
from orthofric.qp.solver import QPSolver


@dataclass
class GlobalQP:
    """Global (replicated) data of a random test QP."""

    A: np.ndarray | sp.csr_matrix
    b: np.ndarray
    bounds: tuple[np.ndarray, np.ndarray]  # (idx, lower)
    ellipses: tuple[np.ndarray, ...]  # (idx1, idx2, a1, a2, g, c1, c2)
    circle: bool
    ranges: list[tuple[int, int]]  # ownership range per rank for 2 ranks
    Gt: np.ndarray | None = None
    e: np.ndarray | None = None


def random_spd(n: int, cond: float, rng: np.random.Generator, rank_def: int = 0) -> np.ndarray:
    """Dense symmetric matrix with eigenvalues log-spaced in [1, cond] (rank_def zeros). Built
    with one OpenBLAS thread: the rounding of the QR and the product depends on the thread
    count, and with it the problem (issue 21's random QP: 887 A applications to rtol 1e-8
    built with one thread, 803 with two; the solve itself runs with one, ``QPSolver``)."""
    eig = np.logspace(0, np.log10(cond), n)
    eig[:rank_def] = 0.0
    with BLAS_THREADS(1):
        q, _ = np.linalg.qr(rng.normal(size=(n, n)))
        return (q * eig) @ q.T


def random_qp(
    n_free: int,
    m: int,
    seed: int,
    cond: float = 10.0,
    ecc: float = 1.0,
    circle: bool = False,
    zero_g: float = 0.1,
    rank_def: int = 0,
    sparse: bool = False,
    n_eq: int = 0,
) -> GlobalQP:
    """Random QP: two segments of [n_free free | m triples], bounds on ν, ellipses on (t1, t2).

    The minimiser of the unconstrained problem lies outside Λ, so many constraints are active.
    """
    rng = np.random.default_rng(seed)
    seg = n_free + 3 * m
    n = 2 * seg
    if sparse:
        main = 2.0 + rng.uniform(0, 1, n)
        A = sp.diags([-np.ones(n - 1), main, -np.ones(n - 1)], [-1, 0, 1]).tocsr() * 1.0
        A = (A + sp.diags(np.full(n, 1.0 / cond))).tocsr()
    else:
        A = random_spd(n, cond, rng, rank_def)
    b = rng.normal(size=n) * 10.0
    nu, t1, t2 = [], [], []
    for s in range(2):
        base = s * seg + n_free
        nu.append(base + 3 * np.arange(m))
        t1.append(base + 3 * np.arange(m) + 1)
        t2.append(base + 3 * np.arange(m) + 2)
    nu, t1, t2 = (np.concatenate(v) for v in (nu, t1, t2))
    k = nu.size
    lower = rng.uniform(-1, 1, k)
    ratio = np.exp(rng.uniform(0, np.log(ecc), k)) if ecc > 1 else np.ones(k)
    a1 = rng.uniform(0.5, 2.0, k)
    a2 = a1 if circle else a1 / ratio
    swap = rng.uniform(size=k) < 0.5
    if not circle:
        a1, a2 = np.where(swap, a2, a1), np.where(swap, a1, a2)
    g = rng.uniform(0.1, 2.0, k)
    g[rng.uniform(size=k) < zero_g] = 0.0
    c1, c2 = rng.normal(size=k), rng.normal(size=k)
    Gt = e = None
    if n_eq:
        Gt = rng.normal(size=(n, n_eq))
        x_feas = rng.normal(size=n)
        x_feas[nu] = lower + 1.0
        x_feas[t1], x_feas[t2] = c1, c2
        e = Gt.T @ x_feas
    return GlobalQP(
        A, b, (nu, lower), (t1, t2, a1, a2, g, c1, c2), circle, [(0, seg), (seg, n)], Gt, e
    )


def _local_range(gq: GlobalQP, comm: MPI.Comm) -> tuple[int, int]:
    if comm.size == 1:
        return 0, gq.b.size
    if comm.size != 2:
        raise ValueError("comm: tests support 1 or 2 ranks")
    return gq.ranges[comm.rank]


def to_petsc(gq: GlobalQP, comm: MPI.Comm = MPI.COMM_WORLD, method: str = "mu") -> QPProblem:
    """Distribute the global QP (A as AIJ, b as Vec, local blocks, Gt as AIJ)."""
    lo, hi = _local_range(gq, comm)
    n, nloc = gq.b.size, hi - lo
    As = sp.csr_matrix(gq.A)[lo:hi]
    A = PETSc.Mat().createAIJ(((nloc, n), (nloc, n)), comm=comm)
    A.setPreallocationCSR((As.indptr, As.indices, As.data))
    A.assemble()
    b = PETSc.Vec().createMPI((nloc, n), comm=comm)
    b.array[:] = gq.b[lo:hi]
    idx, lower = gq.bounds
    own = (idx >= lo) & (idx < hi)
    blocks = [BoundSet(idx[own] - lo, lower[own])]
    i1, i2, a1, a2, g, c1, c2 = gq.ellipses
    own = (i1 >= lo) & (i1 < hi)
    if gq.circle:
        blocks.append(CircleSet(i1[own] - lo, i2[own] - lo, a1[own] * g[own], c1[own], c2[own]))
    else:
        blocks.append(
            EllipseSet(
                i1[own] - lo, i2[own] - lo, a1[own], a2[own], g[own], c1[own], c2[own], method
            )
        )
    Gt = None
    if gq.Gt is not None:
        Gs = sp.csr_matrix(gq.Gt[lo:hi])
        n_eq = gq.Gt.shape[1]
        Gt = PETSc.Mat().createAIJ(((nloc, n), (PETSc.DECIDE, n_eq)), comm=comm)
        Gt.setPreallocationCSR((Gs.indptr, Gs.indices, Gs.data))
        Gt.assemble()
    return QPProblem(A, b, blocks, Gt, gq.e)


TESTING_PREFIX = "testing_"
"""The options prefix of :func:`solve`'s solvers."""


def solve(gq: GlobalQP, rtol: float = 1e-8, method: str = "mu", **options):
    """Solve the QP with a QPSolver: (global x, result, solver). Each keyword is an option
    without its ``qps_`` (``kprgp_split="mpgp"`` is ``-qps_kprgp_split mpgp``), read by
    ``set_from_options`` under :data:`TESTING_PREFIX` (and removed again)."""
    qp = to_petsc(gq, method=method)
    solver = QPSolver(qp, TESTING_PREFIX)
    opts = PETSc.Options(TESTING_PREFIX)
    for k, v in options.items():
        opts[f"qps_{k}"] = v
    try:
        solver.set_from_options()
    finally:
        for k in options:
            opts.delValue(f"qps_{k}")
    solver.rtol = rtol
    x = qp.create_vec()
    res = solver.solve(x)
    return gather(x), res, solver


def gather(v: PETSc.Vec) -> np.ndarray:
    """The global array of a distributed Vec on every rank."""
    comm = v.getComm().tompi4py()
    return np.concatenate(comm.allgather(v.getArray(readonly=True).copy()))


def clarabel_solve(gq: GlobalQP, tol: float = 1e-11) -> np.ndarray:
    """Reference solution by Clarabel: bounds as a nonnegative cone, ellipses as SOCs."""
    import clarabel  # the test extra: an independent interior-point reference

    n = gq.b.size
    P = sp.triu(sp.csc_matrix(gq.A)).tocsc()
    q = -gq.b
    rows, blocks_b, cones = [], [], []
    idx, lower = gq.bounds
    k = idx.size
    rows.append(sp.csr_matrix((-np.ones(k), (np.arange(k), idx)), shape=(k, n)))
    blocks_b.append(-lower)
    cones.append(clarabel.NonnegativeConeT(k))
    if gq.Gt is not None:
        rows.insert(0, sp.csr_matrix(gq.Gt.T))
        blocks_b.insert(0, gq.e)
        cones.insert(0, clarabel.ZeroConeT(gq.Gt.shape[1]))
    i1, i2, a1, a2, g, c1, c2 = gq.ellipses
    for j in range(i1.size):
        # s = (g, (x1 - c1)/a1, (x2 - c2)/a2) in SOC  <=>  s = h - G x
        rows.append(
            sp.csr_matrix(
                ([-1.0 / a1[j], -1.0 / a2[j]], ([1, 2], [i1[j], i2[j]])), shape=(3, n)
            )
        )
        blocks_b.append(np.array([g[j], -c1[j] / a1[j], -c2[j] / a2[j]]))
        cones.append(clarabel.SecondOrderConeT(3))
    Amat = sp.vstack(rows).tocsc()
    # Clarabel 0.11 may stop at the tightest tolerances with "AlmostSolved", returning an
    # earlier, ~1e-8 accurate iterate: take the tightest tolerance that is really "Solved".
    for t in (tol, 10 * tol, 100 * tol, 1000 * tol):
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = settings.tol_gap_rel = t
        settings.tol_feas = settings.tol_ktratio = t
        settings.max_iter = 400
        solver = clarabel.DefaultSolver(P, q, Amat, np.concatenate(blocks_b), cones, settings)
        sol = solver.solve()
        if str(sol.status) == "Solved":
            return np.asarray(sol.x)
    raise RuntimeError(f"clarabel_solve: no tolerance down to {tol:g} gave Solved "
                       f"(last status {sol.status})")


def objective(gq: GlobalQP, x: np.ndarray) -> float:
    """q(x) = ½xᵀAx - bᵀx."""
    return float(0.5 * x @ (gq.A @ x) - gq.b @ x)


def random_contact(n=40, m=6, seed=0):
    """A random primal contact problem: SPD K (n x n, CSC), f, and dense-random N, T1, T2
    (m x n, CSR), for the primal Clarabel solvers."""
    rng = np.random.default_rng(seed)
    Q = rng.standard_normal((n, n))
    K = sp.csc_matrix(Q @ Q.T + n * np.eye(n))
    f = rng.standard_normal(n)
    N, T1, T2 = (sp.csr_matrix(rng.standard_normal((m, n))) for _ in range(3))
    return K, f, N, T1, T2
