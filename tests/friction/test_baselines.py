"""Baselines of the work-precision benchmark: SPG and FISTA inside QPSolver / SMALSE-M against
Clarabel on random small QPs; the condensed-dual Clarabel solve against the primal one."""

from petsc4py import PETSc

import numpy as np
import pytest

from orthofric.friction.fixed_point import bound_factor, contraction_factor, coulomb_fixed_point
from orthofric.friction.reference import solve_condensed_clarabel
from orthofric.qp.kprgp import ConvergedReason
from orthofric.qp.solver import QPSolver
from orthofric.qp.testing import clarabel_solve, gather, random_contact, random_qp, to_petsc


def _set_from(values: dict[str, str], qp=None, prefix: str = "bl_", n_eq: int = 0
              ) -> QPSolver:
    """A solver of ``qp`` (default a small random QP with ``n_eq`` equality constraints)
    after set_from_options with ``values`` in the options database (removed afterwards)."""
    if qp is None:
        qp = to_petsc(random_qp(n_free=6, m=4, seed=4, n_eq=n_eq))
    opts = PETSc.Options()
    for k, v in values.items():
        opts[k] = v
    try:
        solver = QPSolver(qp, prefix)
        solver.set_from_options()
    finally:
        for k in values:
            opts.delValue(k)
    return solver


@pytest.mark.parametrize("inner", ["spg", "fista"])
@pytest.mark.parametrize("n_eq", [0, 5], ids=["kprgp-slot", "smalsem"])
def test_first_order_against_clarabel(inner, n_eq):
    """SPG and FISTA alone (-qps_type, where KPRGP would run) and inside SMALSE-M
    (-qps_smalsem_inner_qps_type), chosen by option."""
    gq = random_qp(n_free=30, m=20, seed=3, cond=30.0, ecc=10.0, n_eq=n_eq)
    ref = clarabel_solve(gq)
    qp = to_petsc(gq)
    option = "bl_qps_type" if n_eq == 0 else "bl_qps_smalsem_inner_qps_type"
    solver = _set_from({option: inner}, qp)
    assert solver.impl.describe() == (inner if n_eq == 0 else f"smalsem (inner {inner})")
    solver.rtol = 1e-9
    solver.max_it = 200000
    x = qp.create_vec()
    res = solver.solve(x)
    assert res.reason == ConvergedReason.CONVERGED_RTOL
    assert res.n_cg == res.n_proportioning == 0 and res.n_expansion == res.iterations
    xg = gather(x)
    assert np.linalg.norm(xg - ref) <= 1e-6 * np.linalg.norm(ref)


def test_unknown_option_refused_by_name():
    with pytest.raises(ValueError, match=r"option -bl_qps_kprgp_gama is an unknown option; "
                                         r"this solver is kprgp"):
        _set_from({"bl_qps_kprgp_gama": "2"})


def test_option_of_another_type_refused():
    with pytest.raises(ValueError, match=r"option -bl_qps_smalsem_rho belongs to type smalsem; "
                                         r"this solver is kprgp"):
        _set_from({"bl_qps_type": "kprgp", "bl_qps_smalsem_rho": "2"})
    # KPRGP's options are refused when SMALSE-M runs SPG inside, accepted with KPRGP inside
    with pytest.raises(ValueError, match=r"option -bl_qps_kprgp_gamma belongs to type kprgp; "
                                         r"this solver is smalsem \(inner spg\)"):
        _set_from({"bl_qps_smalsem_inner_qps_type": "spg", "bl_qps_kprgp_gamma": "2"}, n_eq=2)
    solver = _set_from({"bl_qps_kprgp_gamma": "2", "bl_qps_smalsem_rho": "2"}, n_eq=2)
    assert solver.impl.inner.gamma == 2.0 and solver.impl.rho_factor == 2.0
    # the step alpha is every inner type's
    assert _set_from({"bl_qps_type": "fista", "bl_qps_kprgp_alpha": "1"}).impl.alpha_factor == 1


def test_options_of_another_prefix_ignored():
    """Only -<prefix>qps_* options are checked: another solver's are its business."""
    solver = _set_from({"other_qps_smalsem_rho": "2", "qps_smalsem_rho": "2",
                        "bl_other_qps_foo": "1"})
    assert solver.impl.describe() == "kprgp"
    assert _set_from({"bl_qps_smalsem_rho": "2"}, prefix="").impl.name == "kprgp"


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


def test_coulomb_fixed_point_error_bound():
    """``contraction``: on the linear contraction λ_ν(s) = ρ s + c (fixed point c / (1 - ρ))
    the test on the bound ρ/(1 - ρ) · change stops earlier than the test on the change,
    with the true error still within rtol (the bound holds); where ρ ≥ ½ both tests are the
    same (the bound is never looser than the change, and then not an error bound)."""
    c = np.linspace(1.0, 2.0, 4)
    for rho, fewer in ((0.1, True), (0.6, False)):

        class Sol:
            def __init__(self, s, rho=rho):
                self.lam_n = rho * s + c

        star = c / (1 - rho)
        plain = coulomb_fixed_point(Sol, 4, rtol=1e-6)
        bound = coulomb_fixed_point(Sol, 4, rtol=1e-6, contraction=True)
        assert plain.converged and bound.converged
        assert (bound.steps < plain.steps) == fewer and bound.steps <= plain.steps
        if fewer:  # the bound is exact for a linear map (up to ‖λ_ν^k‖ against ‖λ_ν^*‖)
            err = np.linalg.norm(bound.solution.lam_n - star) / np.linalg.norm(star)
            assert err <= 1.01e-6


def test_contraction_factor_and_bound():
    """ρ is the larger of the last two ratios of changes (none before three changes); the
    bound per unit change is ρ/(1 - ρ) below ρ = ½ and 1 from there."""
    assert contraction_factor([1.0, 0.1]) is None
    assert contraction_factor([1.0, 0.1, 0.02]) == pytest.approx(0.2)
    assert contraction_factor([5.0, 1.0, 0.1, 0.05]) == pytest.approx(0.5)
    assert bound_factor(None) == 1.0 and bound_factor(0.6) == 1.0
    assert bound_factor(0.2) == pytest.approx(0.25)
