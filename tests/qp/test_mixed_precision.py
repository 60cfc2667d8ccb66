"""Mixed precision in SMALSE-M (``QPProblem.A_fast``): search directions by a float32 A, the
gradient replaced by the float64 A's before a passed KKT test; against float64 and Clarabel."""

from petsc4py import PETSc

import numpy as np
import pytest

from orthofric.qp.kprgp import ConvergedReason, Counters
from orthofric.qp.problem import QPProblem
from orthofric.qp.solver import QPSolver
from orthofric.qp.testing import clarabel_solve, gather, random_qp, to_petsc


class _Float32:
    """A applied in float32 (products and sums): the rounding of F with float32 S."""

    def __init__(self, a: np.ndarray, lo: int, hi: int) -> None:
        self.rows = np.ascontiguousarray(a[lo:hi], dtype=np.float32)
        self.calls: list[int] = []  # one entry per application

    def mult(self, mat: PETSc.Mat, x: PETSc.Vec, y: PETSc.Vec) -> None:
        self.calls.append(1)
        y.array[:] = self.rows @ gather(x).astype(np.float32)


def _problem(gq, fast: str | None) -> QPProblem:
    """The QP with A in float64 (fast None), A_fast in float32 ("mixed"), or A itself in
    float32 ("single")."""
    qp = to_petsc(gq)
    lo, hi = qp.b.getOwnershipRange()
    if fast is None:
        return qp
    a32 = PETSc.Mat().createPython(qp.A.getSizes(), _Float32(gq.A, lo, hi), comm=qp.comm)
    a32.setUp()
    if fast == "single":
        return QPProblem(a32, qp.b, qp.sets, coarse=qp.eq)
    return QPProblem(qp.A, qp.b, qp.sets, coarse=qp.eq, A_fast=a32)


def _solve(qp: QPProblem, rtol: float, max_it: int = 3000):
    solver = QPSolver(qp)
    solver.rtol, solver.max_it = rtol, max_it
    x = qp.create_vec()
    res = solver.solve(x)
    return gather(x), res


@pytest.mark.mpi
def test_mixed_precision_reaches_the_double_accuracy():
    # cond 1e3: a float32 A's gradient recurrence drifts from the true gradient, so A itself
    # in float32 "converges" 17x off (err 9.3e-7 against 5.4e-8; 100x at cond 1e4); mixed
    # precision decides the test on the float64 gradient and meets the float64 error
    gq = random_qp(seed=31, n_free=60, m=40, cond=1e3, ecc=10.0, n_eq=6)
    ref = clarabel_solve(gq)
    x64, r64 = _solve(_problem(gq, None), 1e-9)
    xmx, rmx = _solve(_problem(gq, "mixed"), 1e-9)
    x32, _ = _solve(_problem(gq, "single"), 1e-9)
    assert r64.reason == rmx.reason == ConvergedReason.CONVERGED_RTOL
    assert r64.n_replacements == 0 < rmx.n_replacements < rmx.hessian_multiplications // 10
    assert rmx.norm_reduced_gradient <= 1e-9 * rmx.scale  # the float64 gradient's
    err = {k: np.linalg.norm(x - ref) / np.linalg.norm(ref)
           for k, x in (("double", x64), ("mixed", xmx), ("single", x32))}
    assert err["double"] <= 1e-7
    assert err["mixed"] <= 1.1 * err["double"]
    assert err["single"] >= 5 * err["double"]  # the drift this guards against
    assert rmx.hessian_multiplications <= 1.5 * r64.hessian_multiplications


def test_refresh_option_sets_how_often_the_gradient_is_replaced():
    """-qps_smalsem_refresh: a larger factor replaces the gradient more often (same accuracy);
    a value outside (0, 1) is refused naming the option."""
    gq = random_qp(seed=32, n_free=40, m=20, cond=1e2, ecc=10.0, n_eq=4)
    counts = {}
    opts = PETSc.Options("mixed_")
    for refresh in (0.01, 0.5):
        opts["qps_smalsem_refresh"] = refresh
        solver = QPSolver(_problem(gq, "mixed"), "mixed_")
        try:
            solver.set_from_options()
        finally:
            opts.delValue("qps_smalsem_refresh")
        solver.rtol = 1e-8
        x = solver.qp.create_vec()
        res = solver.solve(x)
        assert res.reason == ConvergedReason.CONVERGED_RTOL
        counts[refresh] = res.n_replacements
    assert counts[0.5] > counts[0.01] >= 1
    solver = QPSolver(_problem(gq, "mixed"), "mixed_")
    solver.impl.refresh = 1.0
    with pytest.raises(ValueError, match="qps_smalsem_refresh: expected a value in"):
        solver.set_up()


@pytest.mark.mpi
def test_norm_estimate_by_the_float32_a():
    """Under mixed precision ||PAP|| is estimated with A_fast (every set-up application a
    float32 one) and agrees with the float64 estimate to float32 rounding, both within the
    Lanczos bound of the dense λ_max(PAP)."""
    gq = random_qp(seed=33, n_free=50, m=30, cond=1e3, ecc=10.0, n_eq=5)
    g = np.asarray(gq.Gt).T
    p = np.eye(len(gq.b)) - g.T @ np.linalg.solve(g @ g.T, g)
    exact = np.linalg.eigvalsh(p @ np.asarray(gq.A) @ p)[-1]
    estimates = {}
    for fast in (None, "mixed"):
        qp = _problem(gq, fast)
        calls = []
        if fast is not None:
            qp.A_fast.getPythonContext().calls = calls
        solver = QPSolver(qp)
        solver.counters_setup = Counters()  # as set_up makes it
        estimates[fast] = solver.norm_estimate(qp)
        assert len(calls) == (0 if fast is None else solver.counters_setup.hessian_multiplications)
        assert exact * (1 - 1e-4) <= estimates[fast] <= exact * (1 + 1e-3)
    assert abs(estimates["mixed"] - estimates[None]) <= 1e-5 * estimates[None]
