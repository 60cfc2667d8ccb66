"""Baselines of the work-precision benchmark: SPG and FISTA inside QPSolver / SMALSE-M against
Clarabel on random small QPs; the condensed-dual Clarabel solve against the primal one."""

import numpy as np
import pytest

import orthofric.qp.smalsem
from orthofric.friction.fixed_point import coulomb_fixed_point
from orthofric.friction.reference import solve_condensed_clarabel
from orthofric.qp.firstorder import fista, inner_solver, spg
from orthofric.qp.kprgp import ConvergedReason, kprgp
from orthofric.qp.solver import QPSolver
from orthofric.qp.testing import clarabel_solve, gather, random_contact, random_qp, to_petsc


@pytest.mark.parametrize("inner", ["spg", "fista"])
@pytest.mark.parametrize("n_eq", [0, 5], ids=["kprgp-slot", "smalsem"])
def test_first_order_against_clarabel(inner, n_eq):
    gq = random_qp(n_free=30, m=20, seed=3, cond=30.0, ecc=10.0, n_eq=n_eq)
    ref = clarabel_solve(gq)
    qp = to_petsc(gq)
    solver = QPSolver(qp)
    solver.rtol = 1e-9
    solver.max_it = 200000
    x = qp.create_vec()
    with inner_solver(inner):
        res = solver.solve(x)
    assert orthofric.qp.smalsem.kprgp is kprgp  # restored
    assert res.reason == ConvergedReason.CONVERGED_RTOL
    assert res.n_cg == res.n_proportioning == 0 and res.n_expansion == res.iterations
    xg = gather(x)
    assert np.linalg.norm(xg - ref) <= 1e-6 * np.linalg.norm(ref)


def test_inner_solver_signature_and_restore():
    with pytest.raises(ValueError, match="inner solver"):
        with inner_solver("cg"):
            pass
    with inner_solver("spg"):
        assert orthofric.qp.smalsem.kprgp is spg
    with inner_solver("fista"):
        assert orthofric.qp.smalsem.kprgp is fista
    assert orthofric.qp.smalsem.kprgp is kprgp


@pytest.mark.parametrize("polygon", [None, 8])
def test_condensed_dual_matches_primal(polygon):
    from orthofric.friction.reference import solve_tresca_clarabel
    from orthofric.io.fclib import condense_contact

    K, f, N, T1, T2 = random_contact()
    m = N.shape[0]
    slip = np.linspace(0.2, 2.0, m)
    F1, F2 = 0.5, 0.1
    primal = solve_tresca_clarabel(K, f, N, T1, T2, slip=slip, F1=F1, F2=F2, polygon=polygon)
    cp = condense_contact(K, f, N, T1, T2, F1, F2)
    dual = solve_condensed_clarabel(cp.W_unscaled, cp.q_unscaled, slip, F1, F2, tol=1e-10,
                                    polygon=polygon)
    assert "Solved" in dual.status
    scale = np.abs(primal.lam_n).max()
    # the interior-point accuracy of both
    np.testing.assert_allclose(dual.lam_n, primal.lam_n, atol=1e-5 * scale)
    np.testing.assert_allclose(dual.lam_t, primal.lam_t, atol=1e-5 * scale)


def test_coulomb_fixed_point_contraction():
    """A scalar contraction λ_ν(s) = 1 + s/2 has the fixed point 2; the cap is honoured."""

    class Sol:
        def __init__(self, s):
            self.lam_n = 1.0 + 0.5 * s

    out = coulomb_fixed_point(Sol, 3, rtol=1e-10)
    assert out.converged and not out.capped
    np.testing.assert_allclose(out.solution.lam_n, 2.0, rtol=1e-9)
    capped = coulomb_fixed_point(Sol, 3, rtol=1e-10, time_limit=0.0)
    assert capped.capped and not capped.converged and capped.steps == 1
