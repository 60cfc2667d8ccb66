"""Robustness of the QP solver (issue 9, point 4): one test per degenerate or bad input.

Each test builds a random QP of the form (2.1) with the helpers of orthofric.qp.testing and breaks
one assumption: A = 0, A negative definite, A indefinite, A non-symmetric, a huge b, data
arrays shorter than their index arrays, and the circular transformation of Remark 2.1 on
eccentric ellipses. The solver tests also run on 2 ranks (the probes and norms are collective).
"""

from mpi4py import MPI

import numpy as np
import pytest

from orthofric.qp.kprgp import ConvergedReason
from orthofric.qp.problem import estimate_norm, global_norm
from orthofric.qp.sets import BoundSet, CircleSet, EllipseSet
from orthofric.qp.solver import QPSolver
from orthofric.qp.testing import clarabel_solve, random_qp, to_petsc
from orthofric.qp.testing import solve as _solve


def _true_residual(gq, x, alpha):
    """||r^red(x)|| / ||b|| in the original variables, computed from the global data."""
    qp = to_petsc(gq, comm=MPI.COMM_SELF)
    red = qp.sets.reduced_gradient(x, gq.A @ x - gq.b, alpha)
    return global_norm(red) / global_norm(gq.b)


@pytest.mark.mpi
def test_zero_hessian():
    """A = 0 (PSD): on a bounded Λ the minimiser of -bᵀx is the support point of each block,
    in closed form; with free variables the problem is unbounded and says so."""
    gq = random_qp(n_free=0, m=20, seed=31, ecc=1e2, zero_g=0.2)
    gq.A = np.zeros_like(gq.A)
    idx, lower = gq.bounds
    gq.b[idx] = -np.abs(gq.b[idx])  # pushes ν onto its lower bound
    x, res, solver = _solve(gq)
    assert res.reason == ConvergedReason.CONVERGED_RTOL
    assert solver.norm_A > 0 and np.isfinite(solver.alpha)
    i1, i2, a1, a2, g, c1, c2 = gq.ellipses
    b1, b2 = gq.b[i1], gq.b[i2]
    s = np.hypot(a1 * b1, a2 * b2)
    exact = np.zeros_like(x)
    exact[idx] = lower
    exact[i1] = c1 + g * a1 * a1 * b1 / s
    exact[i2] = c2 + g * a2 * a2 * b2 / s
    assert np.abs(x - exact).max() <= 1e-6 * np.abs(exact).max()
    # free variables with b != 0: unbounded below, reported as such
    free = random_qp(n_free=5, m=20, seed=31, ecc=1e2)
    free.A = np.zeros_like(free.A)
    _, res, _ = _solve(free)
    assert res.reason == ConvergedReason.DIVERGED_INDEFINITE_MAT


@pytest.mark.mpi
def test_negative_definite_refused():
    """A negative definite: the power iteration meets xᵀAx < 0, set_up refuses A."""
    gq = random_qp(n_free=10, m=10, seed=32, cond=100.0)
    gq.A = -gq.A
    qp = to_petsc(gq)
    with pytest.raises(ValueError, match="A: expected a positive semidefinite"):
        QPSolver(qp).set_up()


@pytest.mark.mpi
def test_indefinite_cg_direction():
    """A with one negative eigenvalue (dominant positive, so the norm estimate accepts it):
    the first CG direction -b is that eigenvector, on a bounded face (0 inside Λ), and
    pᵀAp = -||p||² gives DIVERGED_INDEFINITE_MAT instead of a silent step to the boundary."""
    gq = random_qp(n_free=10, m=20, seed=33, ecc=10.0, zero_g=0.0)
    n = gq.b.size
    rng = np.random.default_rng(33)
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    eig = np.logspace(0, 2, n)
    eig[0] = -1.0
    gq.A = (q * eig) @ q.T
    gq.b = 10.0 * q[:, 0]
    idx, _ = gq.bounds
    gq.bounds = (idx, -np.ones(idx.size))
    i1, i2, a1, a2, g, _, _ = gq.ellipses
    gq.ellipses = (i1, i2, a1, a2, g, np.zeros(i1.size), np.zeros(i1.size))
    _, res, solver = _solve(gq)
    assert solver.norm_A > 50  # the estimate saw the dominant positive eigenvalue 100
    assert res.reason == ConvergedReason.DIVERGED_INDEFINITE_MAT and res.iterations == 0


@pytest.mark.mpi
def test_nonsymmetric_refused_and_probe_cost():
    """A + skew part is refused by the symmetry probe, which costs two A applications."""
    gq = random_qp(n_free=10, m=10, seed=34, cond=100.0)
    qp = to_petsc(gq)
    solver = QPSolver(qp)
    solver.set_up()
    _, its = estimate_norm(qp.A.mult, qp.b, solver.norm_its)
    assert solver.counters_setup.hessian_multiplications == its + 2
    rng = np.random.default_rng(34)
    k = rng.normal(size=gq.A.shape)
    gq.A = gq.A + 1e-3 * 100.0 * (k - k.T) / np.linalg.norm(k - k.T, 2)
    with pytest.raises(ValueError, match="A: expected a symmetric operator"):
        QPSolver(to_petsc(gq)).set_up()


@pytest.mark.mpi
def test_huge_b_is_not_converged_at_start():
    """max|b| = 1e160: sqrt(bᵀb) overflows, the safe norm does not; no false convergence."""
    gq = random_qp(n_free=10, m=10, seed=35, cond=100.0, ecc=10.0)
    gq.b *= 1e160 / np.abs(gq.b).max()
    x, res, solver = _solve(gq)
    assert np.isfinite(res.norm_b)
    assert res.norm_b == pytest.approx(1e160 * np.linalg.norm(gq.b / 1e160), rel=1e-14)
    if res.converged:
        assert _true_residual(gq, x, solver.alpha) <= 1e-8
    else:  # pᵀAp overflows: reported as such, not as an indefinite A
        assert res.reason == ConvergedReason.DIVERGED_NANORINF


def test_short_data_arrays_named():
    """Data shorter than its index array: one ValueError naming the parameter and length."""
    idx = np.arange(5)
    with pytest.raises(ValueError, match=r"lower: expected a scalar or 5 values"):
        BoundSet(idx, np.zeros(3))
    for kw in ("a1", "a2", "g", "c1", "c2"):
        args = dict(a1=1.0, a2=0.5, g=1.0, c1=0.0, c2=0.0)
        args[kw] = np.ones(4)
        with pytest.raises(ValueError, match=rf"{kw}: expected a scalar or 5 values"):
            EllipseSet(idx, idx + 5, **args)
    with pytest.raises(ValueError, match=r"radius: expected a scalar or 5 values"):
        CircleSet(idx, idx + 5, np.ones(2))


@pytest.mark.mpi
def test_circular_transform_honest_or_refused():
    """qps_circular (Remark 2.1): converged means the original residual, measured here from
    the global data with the exact ||A||, meets rtol (the circular one was up to 5x off);
    where the recovery r_x = D⁻¹ r_y has round-off above the tolerance, it is refused."""
    gq = random_qp(n_free=60, m=40, seed=11, cond=100.0, ecc=1e2)
    ref = clarabel_solve(gq)
    x, res, _ = _solve(gq, circular=True)
    assert res.converged
    alpha = 1.9 / np.linalg.norm(gq.A, 2)
    assert res.norm_reduced_gradient <= 1e-8 * res.norm_b
    assert res.norm_b == pytest.approx(np.linalg.norm(gq.b), rel=1e-14)  # ||b||, not ||D b||
    assert _true_residual(gq, x, alpha) <= 1.05e-8
    assert np.linalg.norm(x - ref) <= 1e-6 * np.linalg.norm(ref)
    with pytest.raises(ValueError, match="qps_circular: ellipses of eccentricity up to"):
        _solve(random_qp(n_free=10, m=10, seed=36, ecc=1e8), circular=True)
