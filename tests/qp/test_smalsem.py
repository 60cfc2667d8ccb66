"""SMALSE-M + KPRGP against Clarabel on QPs with bounds, ellipses and equalities G x = e."""

from mpi4py import MPI

import numpy as np
import pytest

from orthofric.qp.kprgp import ConvergedReason
from orthofric.qp.solver import QPSolver
from orthofric.qp.testing import clarabel_solve, gather, objective, random_qp, to_petsc
from tests.marks import parallel_only


def _solver(gq, rtol=1e-8, **attrs):
    qp = to_petsc(gq)
    solver = QPSolver(qp)
    solver.rtol = rtol
    for k, v in attrs.items():
        setattr(solver, k, v)
    return qp, solver


def _local(qp, x_global):
    v = qp.create_vec()
    lo, hi = v.getOwnershipRange()
    v.array[:] = x_global[lo:hi]
    return v


CASES = {
    "mild-ecc1e3": dict(n_free=50, m=40, cond=10.0, ecc=1e3, n_eq=5),
    "circle": dict(n_free=50, m=40, cond=10.0, circle=True, n_eq=8),
    "harsh-ecc1e6": dict(n_free=40, m=30, cond=1e3, ecc=1e6, n_eq=6),
    "semidefinite": dict(n_free=50, m=30, cond=10.0, ecc=10.0, n_eq=6, rank_def=6),
}


@pytest.mark.parametrize("name", list(CASES))
def test_against_clarabel(name):
    gq = random_qp(seed=21, **CASES[name])
    ref = clarabel_solve(gq)
    qp, solver = _solver(gq)
    x = qp.create_vec()
    res = solver.solve(x)
    xg = gather(x)
    assert res.reason == ConvergedReason.CONVERGED_RTOL
    assert res.norm_reduced_gradient <= 1e-8 * res.scale  # the test is relative to ||P b~||
    assert res.norm_equality <= 1e-8 * res.scale
    assert res.outer_iterations >= 1
    if CASES[name].get("rank_def"):
        Ax, Aref = gq.A @ xg, gq.A @ ref
        assert np.linalg.norm(Ax - Aref) <= 1e-6 * np.linalg.norm(Aref)
    else:
        assert np.linalg.norm(xg - ref) <= 1e-6 * np.linalg.norm(ref)
    assert abs(objective(gq, xg) - objective(gq, ref)) <= 1e-7 * abs(objective(gq, ref))


def test_circular_transform_with_equalities():
    gq = random_qp(seed=22, n_free=40, m=30, cond=10.0, ecc=1e2, n_eq=5)
    ref = clarabel_solve(gq)
    qp, solver = _solver(gq, circular=True)
    x = qp.create_vec()
    res = solver.solve(x)
    assert res.converged
    assert np.linalg.norm(gather(x) - ref) <= 1e-6 * np.linalg.norm(ref)


def test_warm_start_one_step_and_radius_change():
    gq = random_qp(seed=23, n_free=40, m=30, cond=10.0, ecc=1e2, n_eq=5)
    qp, solver = _solver(gq)
    x = qp.create_vec()
    cold = solver.solve(x)
    assert cold.converged
    # warm start from the solution and its multipliers: (almost) no work
    warm = solver.solve(qp.create_vec(), x0=x, mu0=cold.mu)
    assert warm.converged and warm.iterations <= 3 and warm.outer_iterations <= 2
    # one outer iteration at a time from the converged state, after changing the radii
    ell = qp.sets.blocks[1]
    ell.set_radius(ell.g * 1.05)
    gq.ellipses = gq.ellipses[:4] + (gq.ellipses[4] * 1.05,) + gq.ellipses[5:]
    ref = clarabel_solve(gq)
    solver.initialise(x, cold.mu)
    steps = []
    for _ in range(200):
        r = solver.step()
        steps.append(r)
        if r.reason != ConvergedReason.ITERATING:
            break
    assert steps[-1].reason == ConvergedReason.CONVERGED_RTOL
    assert all(s.outer_iterations == 1 for s in steps)
    out = qp.create_vec()
    solver.impl.smalsem.solution(out)
    assert np.linalg.norm(gather(out) - ref) <= 1e-6 * np.linalg.norm(ref)
    # fewer F applications than a cold solve of the changed problem
    _, fresh = _solver(gq)
    cold2 = fresh.solve(qp.create_vec())
    assert sum(s.hessian_multiplications for s in steps) < cold2.hessian_multiplications


def test_iteration_limit_is_a_reason():
    gq = random_qp(seed=24, n_free=20, m=10, cond=10.0, ecc=10.0, n_eq=3)
    qp, solver = _solver(gq, max_it=4)
    res = solver.solve(qp.create_vec())
    assert res.reason == ConvergedReason.DIVERGED_ITS and res.iterations <= 4


def test_bad_input():
    gq = random_qp(seed=25, n_free=10, m=5, n_eq=3)
    qp, solver = _solver(gq)
    solver.type = "kprgp"
    with pytest.raises(ValueError, match="qps_type"):
        solver.set_up()
    solver.type = "smalsem"
    solver.impl.beta = 1.0
    with pytest.raises(ValueError, match="qps_smalsem_beta"):
        solver.set_up()
    solver.impl.beta = 2.0
    with pytest.raises(ValueError, match="mu0"):
        solver.solve(qp.create_vec(), mu0=np.ones(2))


@pytest.mark.mpi
@parallel_only
def test_distributed_equals_serial():
    gq = random_qp(seed=26, n_free=30, m=20, cond=100.0, ecc=1e3, n_eq=5)
    qp, solver = _solver(gq, rtol=1e-10)
    x = qp.create_vec()
    res = solver.solve(x)
    xg = gather(x)
    qps = to_petsc(gq, comm=MPI.COMM_SELF)
    serial = QPSolver(qps)
    serial.rtol = 1e-10
    xs = qps.create_vec()
    rs = serial.solve(xs)
    assert res.converged and rs.converged
    np.testing.assert_allclose(xg, xs.getArray(), rtol=0, atol=1e-8 * np.abs(xg).max())


def test_two_beams_frictionless_level1(scene1):
    """SMALSE-M + KPRGP on the frictionless TFETI dual at k = 1 against a primal Clarabel solve."""
    from orthofric.fem.elasticity import assemble_primal
    from orthofric.feti.dual import DualProblem
    from orthofric.feti.tearing import ContactRows
    from orthofric.friction.reference import solve_tresca_clarabel
    from orthofric.qp.problem import QPProblem
    from orthofric.qp.sets import BoundSet

    scene = scene1
    dual = DualProblem(scene.solvers, ContactRows(False))
    qp = QPProblem(dual.F, dual.d, [BoundSet(dual.normal_idx, 0.0)], dual.Gt, dual.e)
    solver = QPSolver(qp)
    solver.rtol = 1e-10
    lam = dual.create_vec()
    res = solver.solve(lam)
    assert res.reason == ConvergedReason.CONVERGED_RTOL
    u = dual.recover(lam)
    primal = assemble_primal(scene.decomp, scene.loads)
    free = primal.free_dofs
    ref = solve_tresca_clarabel(
        primal.K[free][:, free], primal.f[free], primal.N[:, free], tol=1e-12
    )
    u_ref = np.zeros(len(primal.f))
    u_ref[free] = ref.u
    u_ref = u_ref.reshape(-1, 3)
    assert np.linalg.norm(u - u_ref) <= 1e-6 * np.linalg.norm(u_ref)
    dual.destroy()
