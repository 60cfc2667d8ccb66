"""The coarse space (orthofric.coarse.CoarseSpace) against dense linear algebra.

- Every factorisation (dense, MUMPS, CHOLMOD, PETSc; redundant and, on 2 ranks, distributed
  MUMPS) solves G Gᵀ z = y as numpy's dense solve does; the projector P is idempotent and
  symmetric and G P = 0 to round-off; the least-norm solution is Gᵀ(GGᵀ)⁻¹e, and the one
  restricted to free rows is supported there and solves G x = e.
- A singular G Gᵀ is refused (full rank required) or flagged (restricted), with a condition
  estimate that tells round-off pivots from a well-conditioned matrix.
- On the level-1 dual: the coarse space of the dual is the sparse G Gᵀ of B R, the recovery's
  rigid coefficients solve the gluing and Dirichlet rows.
- The Lanczos norm estimate against the exact largest eigenvalue (a small SPD matrix and the
  projected level-1 dual P F P, dense).
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp

from orthofric.feti.dual import _aij
from orthofric.qp.coarse import DENSE_MAX, SINGULAR_CONDITION, CoarseSpace
from orthofric.qp.problem import estimate_norm

COMM = MPI.COMM_WORLD
CONFIGS = [("dense", "redundant"), ("mumps", "redundant"), ("cholmod", "redundant"),
           ("petsc", "redundant"), ("mumps", "distributed"), ("auto", "redundant")]


def distributed_gt(gt: sp.csr_matrix) -> PETSc.Mat:
    """Rows of a global scipy Gᵀ split in contiguous blocks over COMM."""
    rows = local_rows(gt.shape[0])
    coo = gt[rows].tocoo()
    return _aij(coo.row, coo.col, coo.data, (rows.start, rows.stop), gt.shape, PETSc.DECIDE,
                COMM)


def block_gt(n_sub: int = 12, rows_per_pair: int = 9, seed: int = 0) -> sp.csr_matrix:
    """Gᵀ of a chain of n_sub subdomains (6 columns each): gluing rows between neighbours
    (v on s, -v on s + 1) and rows on the first subdomain (its 'Dirichlet' end); full column
    rank, sparse G Gᵀ; without the Dirichlet rows the chain floats (6-dim kernel)."""
    rng = np.random.default_rng(seed)
    blocks = []
    for s in range(n_sub):
        for t in ([s + 1] if s + 1 < n_sub else []) + ([] if s else [None]):
            rows = np.zeros((rows_per_pair, 6 * n_sub))
            rows[:, 6 * s: 6 * s + 6] = rng.normal(size=(rows_per_pair, 6))
            if t is not None:  # gluing: the same rigid motion of s and t costs nothing
                rows[:, 6 * t: 6 * t + 6] = -rows[:, 6 * s: 6 * s + 6]
            blocks.append(rows)
    return sp.csr_matrix(np.vstack(blocks))


def local_rows(n: int) -> slice:
    return slice((n * COMM.rank) // COMM.size, (n * (COMM.rank + 1)) // COMM.size)


def to_vec(a: np.ndarray, like: PETSc.Vec) -> PETSc.Vec:
    v = like.duplicate()
    lo, hi = v.getOwnershipRange()
    v.getArray()[:] = a[lo:hi]
    return v


def gather(v: PETSc.Vec) -> np.ndarray:
    return np.concatenate(COMM.allgather(v.getArray(readonly=True).copy()))


@pytest.mark.mpi
@pytest.mark.parametrize("solver,layout", CONFIGS)
def test_solve_projector_and_least_norm_against_dense(solver, layout):
    gt_global = block_gt()
    n, n_eq = gt_global.shape
    e = np.random.default_rng(3).normal(size=n_eq)
    gt = distributed_gt(gt_global)
    if layout == "distributed" and COMM.size == 1:
        layout = "redundant"  # one rank: the distributed factor is the sequential one
    space = CoarseSpace(gt, e, solver=solver, layout=layout)
    assert space.solver == (solver if solver != "auto" else "cholmod")
    ggt = (gt_global.T @ gt_global).toarray()
    # the sparse matrix is G Gᵀ
    rows = space.matrix.getOwnershipRange()
    ai, aj, av = space.matrix.getValuesCSR()
    local = sp.csr_matrix((av, aj, ai), shape=(rows[1] - rows[0], n_eq)).toarray()
    assert np.allclose(local, ggt[rows[0]:rows[1]], rtol=0, atol=1e-13 * np.abs(ggt).max())
    # solve against numpy's dense solve
    y = np.random.default_rng(4).normal(size=n_eq)
    yv, zv = to_vec(y, space.create_vec()), space.create_vec()
    space.solve(yv, zv)
    z_ref = np.linalg.solve(ggt, y)
    assert np.linalg.norm(gather(zv) - z_ref) <= 1e-11 * np.linalg.norm(z_ref)
    # projector: idempotent, symmetric, G P = 0, and Q = I - P the dense Gᵀ(GGᵀ)⁻¹G
    rng = np.random.default_rng(5)
    x, w = rng.normal(size=n), rng.normal(size=n)
    xv, wv = to_vec(x, gt.createVecLeft()), to_vec(w, gt.createVecLeft())
    px, ppx, pw = xv.duplicate(), xv.duplicate(), wv.duplicate()
    space.project(xv, px)
    space.project(px, ppx)
    space.project(wv, pw)
    scale = np.linalg.norm(x)
    assert np.linalg.norm(gather(ppx) - gather(px)) <= 1e-13 * scale
    assert abs(wv.dot(px) - xv.dot(pw)) <= 1e-13 * scale * np.linalg.norm(w)
    gp = space.create_vec()
    space.G(px, gp)
    assert gp.norm() <= 1e-13 * scale * np.abs(gt_global).max()
    q_ref = gt_global @ np.linalg.solve(ggt, gt_global.T @ x)
    assert np.linalg.norm(x - gather(px) - q_ref) <= 1e-12 * scale
    space.project(xv, xv)  # in place
    assert np.linalg.norm(gather(xv) - gather(px)) <= 1e-15 * scale
    # least-norm solution of G x = e
    ln = gt.createVecLeft()
    space.least_norm(ln)
    ln_ref = gt_global @ np.linalg.solve(ggt, e)
    assert np.linalg.norm(gather(ln) - ln_ref) <= 1e-11 * np.linalg.norm(ln_ref)
    assert space.residual_norm(ln) <= 1e-11 * np.linalg.norm(e)
    # restricted to the free rows (all but 2 of the 9 rows gluing subdomains 2, 3)
    free = np.ones(n, dtype=bool)
    free[30:32] = False
    space.least_norm(ln, free[local_rows(n)])
    g_f = gt_global[np.flatnonzero(free)]
    ref = np.zeros(n)
    ref[free] = g_f @ np.linalg.solve((g_f.T @ g_f).toarray(), e)
    assert np.linalg.norm(gather(ln) - ref) <= 1e-11 * np.linalg.norm(ref)
    assert np.all(gather(ln)[~free] == 0.0)
    assert space.residual_norm(ln) <= 1e-11 * np.linalg.norm(e)
    # the restricted space is built once per mask
    assert space.restricted(free[local_rows(n)]) is space.restricted(free[local_rows(n)])
    for v in (yv, zv, xv, wv, px, ppx, pw, gp, ln):
        v.destroy()
    space.destroy()
    gt.destroy()


@pytest.mark.mpi
def test_scaled_and_restricted_spaces_share_gt():
    """A space with row weights (``scaled``, as the circular variables need) and its
    restriction to free rows solve with G diag(w) and its row subset as dense algebra does,
    while every space holds the one Gt it was given (no copy)."""
    gt_global = block_gt(seed=2)
    n, n_eq = gt_global.shape
    e = np.random.default_rng(6).normal(size=n_eq)
    w = 1.0 + np.random.default_rng(7).uniform(size=n)
    gt = distributed_gt(gt_global)
    base = CoarseSpace(gt, e)
    space = base.scaled(w[local_rows(n)])
    free = np.ones(n, dtype=bool)
    free[30:32] = False
    sub = space.restricted(free[local_rows(n)])
    assert base.Gt.handle == space.Gt.handle == sub.Gt.handle == gt.handle
    gw = sp.diags(w) @ gt_global  # (G diag(w))ᵀ
    for sp_, g_ref, mask in ((space, gw, None), (sub, gw[np.flatnonzero(free)], free)):
        ggt = (g_ref.T @ g_ref).toarray()
        ln = gt.createVecLeft()
        sp_.least_norm(ln)
        ref = np.zeros(n)
        sel = np.arange(n) if mask is None else np.flatnonzero(mask)
        ref[sel] = g_ref @ np.linalg.solve(ggt, e)
        assert np.linalg.norm(gather(ln) - ref) <= 1e-11 * np.linalg.norm(ref)
        assert sp_.residual_norm(ln) <= 1e-11 * np.linalg.norm(e)
        x = np.random.default_rng(8).normal(size=n)
        xv, px = to_vec(x, gt.createVecLeft()), gt.createVecLeft()
        sp_.project(xv, px)
        full = np.zeros((n, n_eq))
        full[sel] = g_ref.toarray()
        q_ref = full @ np.linalg.solve(ggt, full.T @ x)
        assert np.linalg.norm(x - gather(px) - q_ref) <= 1e-12 * np.linalg.norm(x)
        for v in (ln, xv, px):
            v.destroy()
    sub.destroy()
    space.destroy()
    base.destroy()
    assert gt.getSize() == (n, n_eq)  # still alive: the spaces did not own it
    gt.destroy()


@pytest.mark.mpi
@pytest.mark.parametrize("solver", ["dense", "mumps", "cholmod", "petsc"])
def test_singular_refused_or_flagged(solver):
    """The first subdomain's Dirichlet rows removed: the chain floats, G Gᵀ has a 6-dim
    kernel (to round-off). Refused with full rank required; flagged as restricted."""
    gt_global = block_gt()
    n, n_eq = gt_global.shape
    ggt = (gt_global.T @ gt_global).toarray()
    eig = np.linalg.eigvalsh(ggt)
    gt = distributed_gt(gt_global)
    e = np.random.default_rng(8).normal(size=n_eq)
    space = CoarseSpace(gt, e, solver=solver)
    # the estimate is a lower bound of ||GGᵀ||_∞ / λ_min, and near the 2-norm condition
    assert eig[-1] / eig[0] / 10 < space.condition <= np.abs(ggt).sum(axis=1).max() / eig[0]
    assert not space.singular
    # rows coupling s with s+1 come first (9 Dirichlet rows of subdomain 0 after the first 9)
    keep = np.ones(n, dtype=bool)
    keep[9:18] = False
    g_k = gt_global[np.flatnonzero(keep)]
    assert np.linalg.matrix_rank((g_k.T @ g_k).toarray()) == n_eq - 6  # the floating chain
    restricted = space.restricted(keep[local_rows(n)])
    assert restricted.singular and restricted.condition > SINGULAR_CONDITION
    with pytest.raises(ValueError, match="singular"):
        restricted.solve(restricted.create_vec(), restricted.create_vec())
    ln = gt.createVecLeft()
    space.least_norm(ln, keep[local_rows(n)])  # falls back to the full least-norm solution
    ln_ref = gt_global @ np.linalg.solve(ggt, e)
    assert np.linalg.norm(gather(ln) - ln_ref) <= 1e-11 * np.linalg.norm(ln_ref)
    gt_f = distributed_gt(g_k)
    with pytest.raises(ValueError, match="Gt: G Gᵀ is singular"):
        CoarseSpace(gt_f, solver=solver)
    gt_f.destroy()
    ln.destroy()
    space.destroy()
    gt.destroy()


def test_bad_input_refused():
    gt = distributed_gt(block_gt(3))
    with pytest.raises(ValueError, match="e: expected a replicated array of shape"):
        CoarseSpace(gt, np.zeros(5))
    with pytest.raises(ValueError, match="solver: expected one of"):
        CoarseSpace(gt, solver="lapack")
    with pytest.raises(ValueError, match="solver: dense only up to DENSE_MAX = 600"):
        CoarseSpace(distributed_gt(block_gt(DENSE_MAX // 6 + 1)), solver="dense")
    with pytest.raises(ValueError, match="rows: expected a local mask"):
        CoarseSpace(gt, rows=np.ones(2, dtype=bool))
    if COMM.size > 1:
        with pytest.raises(ValueError, match="layout: distributed needs solver mumps"):
            CoarseSpace(gt, solver="cholmod", layout="distributed")
    gt.destroy()


@pytest.fixture(scope="module")
def dual_a(scene1):
    from orthofric.benchmarks.two_beams.cases import get_friction_case
    from orthofric.feti.dual import DualProblem

    dual = DualProblem(scene1.solvers, scene1.rows_of(get_friction_case("a")))
    yield dual
    dual.destroy()


def dense_gt(dual) -> np.ndarray:
    ai, aj, av = dual.Gt.getValuesCSR()
    local = sp.csr_matrix((av, aj, ai), shape=(dual.Gt.getLocalSize()[0], dual.coarse.n_eq))
    return np.vstack(COMM.allgather(local.toarray()))


@pytest.mark.mpi
def test_dual_coarse_space_and_rigid_coefficients(dual_a):
    """The dual's coarse space is G Gᵀ of B R; the rigid coefficients of the recovery solve
    the gluing and Dirichlet rows: G_E G_Eᵀ α = G_E (Fλ - d), as a dense solve gives."""
    dual = dual_a
    gt = dense_gt(dual)
    e_rows = np.concatenate(COMM.allgather(dual.equality_rows()))  # leading rows per rank
    assert e_rows.sum() == dual.n_equality_rows
    x = dual.create_vec()
    lo, hi = x.getOwnershipRange()
    x.getArray()[:] = np.sin(np.arange(lo, hi) * 0.37)
    alpha = dual.rigid_coefficients(x)
    r = dual.create_vec()
    dual.F.mult(x, r)
    r.axpy(-1.0, dual.d)
    g_e = gt[e_rows]
    ref = np.linalg.solve(g_e.T @ g_e, g_e.T @ gather(r)[e_rows])
    assert np.linalg.norm(alpha - ref) <= 1e-10 * np.linalg.norm(ref)
    assert not dual.coarse.restricted(dual.equality_rows()).singular
    # P annihilates range Gᵀ: P Gᵀ y = 0
    y = dual.coarse.create_vec()
    y.getArray()[:] = 1.0
    gy, pgy = dual.create_vec(), dual.create_vec()
    dual.coarse.Gt_mult(y, gy)
    dual.coarse.project(gy, pgy)
    assert pgy.norm() <= 1e-13 * gy.norm()
    for v in (x, r, y, gy, pgy):
        v.destroy()


def test_lanczos_norm_of_a_small_spd_matrix():
    """Against eigvalsh: an upper bound of λ_max within the relative tolerance asked, in at
    most 20 applications, counted; the zero operator gives 0 after one."""
    n = 200
    rng = np.random.default_rng(7)
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    ev = np.concatenate([np.linspace(0.01, 1.0, n - 3), [1.5, 1.9, 2.0]])
    a = (q * ev) @ q.T
    A = PETSc.Mat().createDense((n, n), array=a.copy(), comm=PETSc.COMM_SELF)
    A.assemble()
    b = A.createVecLeft()
    calls = []

    def mult(x, y):
        calls.append(1)
        A.mult(x, y)

    for rtol in (1e-2, 1e-4, 1e-8):
        calls.clear()
        est, its = estimate_norm(mult, b, 50, rtol)
        assert its == len(calls) <= 30
        assert 2.0 <= est <= 2.0 * (1 + rtol)
    est, its = estimate_norm(mult, b, 20, 1e-4)
    assert its <= 20 and 2.0 <= est <= 2.0 * (1 + 1e-4)
    zero = PETSc.Mat().createDense((n, n), array=np.zeros((n, n)), comm=PETSc.COMM_SELF)
    zero.assemble()
    assert estimate_norm(zero.mult, b) == (0.0, 1)
    indefinite = PETSc.Mat().createDense((n, n), array=-a.copy(), comm=PETSc.COMM_SELF)
    indefinite.assemble()
    est, its = estimate_norm(indefinite.mult, b)
    assert est < 0 and its == 1
    for m in (A, zero, indefinite):
        m.destroy()


def test_lanczos_norm_of_the_level1_dual(dual_a):
    """‖P F P‖ of the level-1 dual (config A, case a, 1683 multipliers) against eigvalsh of
    the dense P F P: the default estimate (20 steps, rtol 1e-4) is an upper bound within
    1e-4, as the former 50-step power iteration's Rayleigh quotient was a lower one."""
    if COMM.size > 1:
        pytest.skip("dense F of the whole dual: serial")
    dual = dual_a
    w = dual.create_vec()

    def pfp(x, y):
        dual.coarse.project(x, w)
        dual.F.mult(w, y)
        dual.coarse.project(y, y)

    n = dual.d.getSize()
    dense = np.zeros((n, n))
    x, y = dual.create_vec(), dual.create_vec()
    for j in range(n):
        x.set(0.0)
        x.getArray()[j] = 1.0
        pfp(x, y)
        dense[:, j] = y.getArray()
    lam_max = scipy.linalg.eigvalsh(0.5 * (dense + dense.T))[-1]
    est, its = estimate_norm(pfp, dual.d, 20, 1e-4)
    assert its <= 20
    assert lam_max * (1 - 1e-12) <= est <= lam_max * (1 + 1e-4)
    for v in (w, x, y):
        v.destroy()


def test_recovery_of_a_body_held_in_z_by_contact_only(tmp_path):
    """The stacked boxes with the upper box fixed in x and y at x = 1 only, pressed onto the
    lower one: its z translation is fixed by no Dirichlet row (G_E G_Eᵀ singular), so the
    recovery adds the normal contact rows in contact. u against the primal Clarabel
    reference (frictionless, Dirichlet dofs eliminated); without a pressure the contact rows
    are open and the recovery refuses, naming lam."""
    from orthofric.fem.elasticity import assemble_primal
    from orthofric.friction.reference import solve_tresca_clarabel
    from orthofric.model.discretise import discretise
    from orthofric.model.problem import Body, Contact, Dirichlet, Problem, Traction
    from orthofric.run import solve_model
    from tests.model_helpers import stacked_geo

    geo = stacked_geo(tmp_path / "stacked.geo", 2)

    def problem(pressure: float) -> Problem:
        return Problem(geo, (Body("lower", 2.0e11, 0.3, 2), Body("upper", 7.0e10, 0.33, 2)),
                       dirichlet=(Dirichlet("lower_x0"),
                                  Dirichlet("upper_x1", (0.0, 0.0, 0.0), ("x", "y"))),
                       tractions=(Traction("upper_top", pressure=pressure),),
                       contacts=(Contact(group="interface", law="frictionless"),))

    model = discretise(problem(1e8), MPI.COMM_SELF)
    run, _, _ = solve_model(model, MPI.COMM_SELF, monitor=False)
    assert run.result.converged
    assert run.dual.coarse.restricted(run.dual.equality_rows()).singular
    u = run.dual.recover(run.lam)
    rows = model.contact_rows
    primal = assemble_primal(model.decomp, model.loads, rows.t1, rows.t2)
    k, f, n_op = primal.K, primal.f, primal.N
    dofs, values, free = primal.dirichlet_dofs, primal.dirichlet_values, primal.free_dofs
    ref = solve_tresca_clarabel(k[free][:, free], f[free] - k[free][:, dofs] @ values,
                                n_op[:, free])
    u_ref = np.zeros(len(f))
    u_ref[dofs], u_ref[free] = values, ref.u
    assert np.linalg.norm(u.ravel() - u_ref) < 1e-4 * np.linalg.norm(u_ref)
    run.lam.destroy()
    run.dual.destroy()
    model = discretise(problem(0.0), MPI.COMM_SELF)  # λ = 0: nothing holds the upper box
    with pytest.raises(ValueError, match="lam: the rigid motions of the subdomains are not"):
        solve_model(model, MPI.COMM_SELF, monitor=False)
