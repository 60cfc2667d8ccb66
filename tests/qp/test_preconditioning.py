"""Preconditioning in face (qp.preconditioning, ``-qps_pc``): the same solution as without, in
fewer iterations where the Hessian is badly scaled; refused where it cannot apply."""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import numpy as np
import pytest

from orthofric.qp.solver import QPSolver
from orthofric.qp.testing import clarabel_solve, gather, random_qp, to_petsc

PREFIX = "pctest_"


def _scaled_qp(n_eq: int = 0):
    """A random contact-type QP whose Hessian S A S is badly scaled (S log-spaced over 1e2:
    condition ~1e5 where A's is 10), so that the Jacobi M⁻¹ = diag(S A S)⁻¹ helps; its
    ellipses have radius 0 (the tangential variables held at their centres), so that CG
    steps do the work (the curved face's Newton steps keep their own preconditioner)."""
    gq = random_qp(n_free=30, m=15, seed=3, cond=10.0, ecc=5.0, n_eq=n_eq, zero_g=1.0)
    s = np.logspace(0, 2, gq.b.size)
    np.random.default_rng(0).shuffle(s)
    gq.A = s[:, None] * gq.A * s[None, :]
    gq.b = s * gq.b
    return gq


def _jacobi(qp) -> PETSc.Mat:
    d = qp.A.getDiagonal()
    d.reciprocal()
    n = qp.A.getSizes()[0]
    m = PETSc.Mat().createAIJ((n, n), nnz=1, comm=qp.A.comm)
    m.setDiagonal(d)
    m.assemble()
    return m


def _solve(gq, pc: str, rtol: float = 1e-9, circular: bool = False):
    qp = to_petsc(gq)
    qp.preconditioners = {"jacobi": lambda: _jacobi(qp)}
    opts = PETSc.Options(PREFIX)
    opts["qps_pc"] = pc
    opts["qps_max_it"] = 100000
    opts["qps_circular"] = circular
    try:
        solver = QPSolver(qp, PREFIX)
        solver.set_from_options()
    finally:
        for k in ("qps_pc", "qps_max_it", "qps_circular"):
            opts.delValue(k)
    solver.rtol = rtol
    x = qp.create_vec()
    res = solver.solve(x)
    return gather(x), res


@pytest.mark.mpi
@pytest.mark.parametrize("n_eq,circular", [(0, False), (3, False), (3, True)],
                         ids=["kprgp", "smalsem", "smalsem-circular"])
def test_same_solution_fewer_iterations(n_eq, circular):
    """With and without M⁻¹ the solve converges to Clarabel's solution; in face with Jacobi
    it takes under a third of the A applications (measured 312 → 39 for KPRGP alone, 701 →
    150 for SMALSE-M, where M⁻¹ is projected: P M⁻¹ P + Q/ρ, 743 → 148 in the circular
    variables, where it is D⁻¹ M⁻¹ D⁻¹)."""
    gq = _scaled_qp(n_eq)
    ref = clarabel_solve(gq)
    x0, r0 = _solve(gq, "none", circular=circular)
    x1, r1 = _solve(gq, "jacobi", circular=circular)
    assert r0.converged and r1.converged
    scale = np.linalg.norm(ref)
    assert np.linalg.norm(x0 - ref) <= 1e-5 * scale
    assert np.linalg.norm(x1 - ref) <= 1e-5 * scale
    assert r1.hessian_multiplications < r0.hessian_multiplications / 3, (
        r1.hessian_multiplications, r0.hessian_multiplications)


def test_refused_names():
    """A name the problem does not offer, or an inner solver other than KPRGP, is refused
    before any work, naming qps_pc."""
    gq = random_qp(n_free=4, m=2, seed=1)
    qp = to_petsc(gq, comm=MPI.COMM_WORLD)
    solver = QPSolver(qp, PREFIX)
    solver.pc = "dirichlet"
    with pytest.raises(ValueError, match="qps_pc: expected one of \\['auto', 'none'\\]"):
        solver.set_up()
    qp.preconditioners = {"jacobi": lambda: _jacobi(qp)}
    solver.pc, solver.type = "jacobi", "spg"
    with pytest.raises(ValueError, match="qps_pc: preconditioning in face needs the kprgp"):
        solver.set_up()
