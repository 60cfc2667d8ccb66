"""Coulomb friction on the level-1 two-beam TFETI dual (issue 5), against an independent
solver and against the discrete friction law.

- Case (b) (isotropic F = 0.3) in configuration B (Ω¹ clamped at x = 0, Ω² at x = 2), where
  friction changes the normal forces: the exact fixed point (each Tresca problem by SMALSE-M
  to a tight tolerance, warm started) agrees with solve_coulomb_clarabel (Clarabel, primal, on
  the untorn dolfinx-assembled K, on every Tresca step of the same fixed point) to 1e-5 in
  max_nodes |u - u_ref| / max |u_ref|; the one-loop (inexact) variant reaches the same u
  within its tolerance; B needs several fixed-point updates while the mirror-symmetric
  configuration A (normal and tangential parts decouple, docs/DESIGN.md §1) stops after one.
- The discrete Signorini and friction conditions of Remark 3.2 at every contact node: in the
  circular variables μ = F⁻¹λ_t, w = F u_t (u_t = (u¹ - u²)·(t1, t2), the rows of B), a node
  inside its ellipse sticks (w = 0), a slipping node lies on it with μ = λ_ν w / ‖w‖: the
  tangential stress on Ω¹, -λ_t/ω, opposes F u_t. For case (b) and the orthotropic case (d)
  (rotated axes) with exact ellipses and with the circular transformation, which agree.

The level-1 scene (15,972 primal dofs, 4 subdomains) is set up once per module; configuration
A reuses its factorisations (TFETI's subdomain matrices do not depend on the clamping).
"""

from __future__ import annotations

from mpi4py import MPI

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.cases import get_configuration, get_friction_case
from orthofric.benchmarks.two_beams.study import Scene
from orthofric.feti.dual import DualProblem
from orthofric.friction.contact_qp import QP_RTOL_PER_ERROR, STICK_MARGIN, ContactQP
from tests.friction_helpers import (
    Solved,
    assert_coulomb_conditions,
    clarabel_coulomb,
    rel_max,
    solve_case,
)

COMM = MPI.COMM_WORLD
FP_RTOL = 1e-7
"""Fixed-point tolerance of the tight solves (relative change of λ_ν)."""
QP_RTOL = 1e-9
"""SMALSE-M KKT tolerance of the tight exact solves."""


def _say(msg: str) -> None:
    if COMM.rank == 0:
        print(f"\n[friction] {msg}")


@pytest.fixture(scope="module")
def scene_b(scene1_b) -> Scene:
    return scene1_b


@pytest.fixture(scope="module")
def scene_a(scene_b) -> Scene:
    return scene_b.with_config(get_configuration("A"))


@pytest.fixture(scope="module")
def exact_b(scene_b) -> Solved:
    """Case (b), configuration B, exact variant, tight tolerances."""
    return solve_case(scene_b, get_friction_case("b"), rtol=FP_RTOL, qp_rtol=QP_RTOL,
                      adaptive=False)


@pytest.fixture(scope="module")
def clarabel_b(scene_b):
    return clarabel_coulomb(scene_b, get_friction_case("b"), rtol=1e-7)


@pytest.fixture(scope="module")
def orthotropic_d(scene_b) -> dict[str, Solved]:
    """Case (d) (F1 = 0.5, F2 = 0.1, axes rotated by -45°) in configuration B, both forms."""
    case = get_friction_case("d")
    return {c: solve_case(scene_b, case, constraints=c, rtol=1e-6) for c in ("ellipse", "circle")}


# --------------------------------------------------------------------------- case (b)
def test_coulomb_b_against_clarabel(exact_b, clarabel_b):
    """Exact fixed point on the dual = Clarabel's fixed point on the primal, to 1e-5."""
    res, ref = exact_b.result, clarabel_b
    assert res.converged, f"{res.reason}, history {res.history}"
    assert res.reason == "CONVERGED_FIXED_POINT"
    d_u = rel_max(exact_b.u, ref.u)
    norm, norm_ref = (np.linalg.norm(v, axis=1).max() for v in (exact_b.u, ref.u))
    d_norm = abs(norm - norm_ref) / norm_ref
    scale = np.abs(ref.lam_n).max()
    d_n = np.abs(exact_b.lam_n - ref.lam_n).max() / scale
    d_t = np.abs(exact_b.lam_t - ref.lam_t).max() / scale
    _say(f"case b, config B: dual {res.steps} fixed-point steps, {res.outer_iterations} outer, "
         f"{res.hessian_multiplications} F-mults; Clarabel {ref.steps} steps; "
         f"max|Δu|/max|u| {d_u:.2e}, Δmax|u| {d_norm:.2e}, max|Δλ_ν| {d_n:.2e}, "
         f"max|Δλ_t| {d_t:.2e} (of max λ_ν)")
    assert d_u <= 1e-5
    assert d_norm <= 1e-5
    assert d_n <= 1e-5 and d_t <= 1e-5
    # friction matters here: the frictionless contact would be far away
    assert np.abs(ref.lam_t).max() > 0.1 * 0.3 * scale
    # both fixed points need several updates of the slip bound (B couples ν and t)
    assert res.steps > 2 and ref.steps > 2 and abs(res.steps - ref.steps) <= 3
    # friction redistributes the normal forces in B: the first step (s = 0, frictionless
    # tangential behaviour) differs from the fixed point by far more than the tolerance
    assert res.history[1][-1] > 1e-2


def test_coulomb_b_friction_law(exact_b):
    stats = assert_coulomb_conditions(exact_b, u_tol=1e-5, slip_tol=1e-4, label="case b, B",
                                      law_tol=1e-3)
    # B separates part of the face and has both stick and slip nodes
    assert stats["separated"] > 0 and stats["slipping"] > 0 and stats["inside"] > 0
    s = exact_b.summary
    assert s["converged"] is True and s["cone_constraints"] == 231 and s["constraints"] == "circle"


CLARABEL_FLOOR = 5e-7
"""max|Δu|/max|u| below which the Clarabel Coulomb reference of case b on B is not accurate."""


def test_inexact_variant_same_solution(scene_b, clarabel_b):
    """The paper's one-loop variant (one SMALSE-M outer iteration per update of the slip
    bound) converges to the same u: its error shrinks with its tolerance like the exact
    variant's (the KKT test is relative to ‖d‖; at level 1 in B, max|Δu|/max|u| is about
    2e3 rtol for both variants)."""
    err = {}
    for rtol in (1e-6, 1e-8):
        o = solve_case(scene_b, get_friction_case("b"), variant="inexact", rtol=rtol)
        r = o.result
        d = err[rtol] = rel_max(o.u, clarabel_b.u)
        _say(f"inexact rtol {rtol:g}: {r.reason}, {r.steps} steps = outer its "
             f"{r.outer_iterations}, {r.hessian_multiplications} F-mults; max|Δu|/max|u| vs "
             f"Clarabel {d:.2e}")
        assert r.converged and r.reason == "CONVERGED_FIXED_POINT"
        assert r.steps == r.outer_iterations  # one loop: one outer iteration per update
        assert r.steps > 2
        assert d <= 1e4 * rtol
        if rtol == 1e-8:
            assert_coulomb_conditions(o, u_tol=1e-4, slip_tol=1e-3, label="inexact 1e-8")
    assert err[1e-8] <= 1e-4
    # down to the reference's own accuracy: at rtol 1e-8 this run stops 2.57e-7 from the
    # Clarabel fixed point with the Lanczos norm estimate and 2.58e-7 with the former power
    # iteration (whose 1e-6 run was 4.3e-6 off, this one's 1.5e-6): that is Clarabel's error
    assert err[1e-8] <= max(0.1 * err[1e-6], CLARABEL_FLOOR)


def test_configuration_a_decouples(scene_a, exact_b):
    """A is mirror-symmetric about z = 1: friction does not change λ_ν, so the fixed point
    stops after one update (two Tresca solves: g = 0, then g = λ_ν), while B needs several.
    (A: fixed-point rtol 1e-4 with Tresca solves to 1e-8, so that the solver's own error
    in λ_ν stays below the fixed-point test.)"""
    b = get_friction_case("b")
    a = solve_case(scene_a, b, rtol=1e-4, qp_rtol=1e-8, adaptive=False)
    r = a.result
    changes = [h[-1] for h in r.history]
    changes_b = [h[-1] for h in exact_b.result.history]
    _say(f"config A case b: {r.reason}, {r.steps} steps, |Δλ_ν|/|λ_ν| {changes}; config B: "
         f"{exact_b.result.steps} steps, {changes_b}")
    assert r.converged
    assert r.steps == 2  # g = 0, then one update g = λ_ν that changes nothing
    assert changes[1] <= 1e-4
    assert exact_b.result.steps > 2
    assert changes_b[1] > 1e-2  # in B the first update moves λ_ν by far more
    assert_coulomb_conditions(a, u_tol=1e-4, slip_tol=1e-3, label="case b, A")


# --------------------------------------------------------------------------- case (d)
@pytest.mark.parametrize("constraints", ["ellipse", "circle"])
def test_orthotropic_friction_law(orthotropic_d, constraints):
    out = orthotropic_d[constraints]
    assert out.result.converged, out.result.reason
    assert out.summary["constraints"] == constraints
    assert out.summary["cone_constraints"] == 231
    assert_coulomb_conditions(out, u_tol=1e-3, slip_tol=1e-2,
                              label=f"case d, B, {constraints}")
    # orthotropy: the friction force along t2 never exceeds F2 λ_ν (F2 = 0.1 < F1 = 0.5), to
    # the fixed point's accuracy: the last ellipses' radius s is the previous λ_ν, and the
    # test passed at ‖λ_ν - s‖ ≤ rtol ‖λ_ν‖ (rtol 1e-6; was 1e-6 of each λ_ν, which the
    # rounding of another CPU's BLAS exceeded at one node: 7.5e-6 of its F2 λ_ν, 5.4e-8 of max λ_ν)
    slack = 1e-6 * np.linalg.norm(out.lam_n)
    assert np.all(np.abs(out.lam_t[:, 1]) <= 0.1 * (out.lam_n + slack))


def test_orthotropic_ellipse_equals_circle(orthotropic_d):
    """Exact ellipses and the circular transformation of Remark 2.1 solve the same problem."""
    e, c = orthotropic_d["ellipse"], orthotropic_d["circle"]
    d = rel_max(c.u, e.u)
    scale = np.abs(e.lam_n).max()
    dl = max(np.abs(c.lam_n - e.lam_n).max(), np.abs(c.lam_t - e.lam_t).max()) / scale
    _say(f"case d ellipse vs circle: max|Δu|/max|u| {d:.2e}, max|Δλ| {dl:.2e}; steps "
         f"{e.result.steps}/{c.result.steps}, F-mults {e.result.hessian_multiplications}/"
         f"{c.result.hessian_multiplications}")
    # both solved to fixed-point rtol 1e-6 (KKT 1e-7 relative to ‖d‖): u to ~2e-4
    assert d <= 1e-3
    assert dl <= 3e-3


# --------------------------------------------------------------------------- warm starts
@pytest.mark.parametrize("carry", [True, False])
def test_default_tolerance_with_and_without_carry(scene_b, clarabel_b, carry):
    """At the default rtol 1e-4 the exact fixed point reaches Clarabel's u within the
    calibrated band (err_u <= 6.5 rtol, contact_qp.QP_RTOL_PER_ERROR) whether the sliding
    pairs are carried onto the new ellipses between steps or not, and its last solve meets
    the final KKT tolerance."""
    run = solve_case(scene_b, get_friction_case("b"), rtol=1e-4, carry=carry)
    err = rel_max(run.u, clarabel_b.u)
    _say(f"case b, config B, rtol 1e-4, carry {carry}: {run.result.steps} steps, "
         f"{run.result.hessian_multiplications} F-mults, err_u {err:.2e}")
    assert run.result.converged and err <= 6.5e-4
    # the last solve meets the final KKT tolerance (asked for, or met by a loose solve)
    last = run.result.last
    assert last.norm_reduced_gradient <= QP_RTOL_PER_ERROR * 1e-4 * last.scale


def test_carry_sliding_scales_the_sliding_pairs(scene_b):
    """ContactQP.carry_sliding: a pair on its old ellipse (radius s_old) lands on the new one,
    ‖F⁻¹λ_t‖ = s_new, with its direction kept; pairs inside and pairs of s_old = 0 keep λ_t;
    λ_ν is untouched."""
    case = get_friction_case("b")
    dual = DualProblem(scene_b.solvers, scene_b.rows_of(case))
    cqp = ContactQP(dual, case, qp_rtol=1e-8)
    lam = dual.create_vec()
    cqp.solve_coulomb(lam, rtol=1e-6, monitor=False)
    s_old = cqp.normal(lam)
    cqp.solve_tresca(lam, s_old, x0=lam)  # λ_t exactly in the ellipses of radius s_old
    f = cqp.friction
    before_t, before_n = cqp.tangential(lam), cqp.normal(lam)
    rel = np.hypot(before_t[:, 0] / f[:, 0], before_t[:, 1] / f[:, 1])
    on = (s_old > 0) & (rel >= (1 - STICK_MARGIN) * s_old)
    inside = ~on
    s_new = np.where(np.arange(s_old.size) % 2 == 0, 1.5, 0.5) * s_old
    cqp.carry_sliding(lam, s_old, s_new)
    after_t = cqp.tangential(lam)
    assert COMM.allreduce(int(np.count_nonzero(on)), op=MPI.SUM) > 0
    assert COMM.allreduce(int(np.count_nonzero(inside & (s_old > 0))), op=MPI.SUM) > 0
    scale = np.divide(s_new, s_old, out=np.ones_like(s_old), where=s_old > 0)
    np.testing.assert_allclose(after_t[on], before_t[on] * scale[on, None], rtol=1e-14)
    np.testing.assert_array_equal(after_t[inside], before_t[inside])
    np.testing.assert_array_equal(cqp.normal(lam), before_n)
    with pytest.raises(ValueError, match="s_new"):
        cqp.carry_sliding(lam, s_old, s_new[:-1])
    lam.destroy()
    dual.destroy()


def test_bounded_tightening_and_error_bound_save_f_applications(scene_a, monkeypatch):
    """Case (c), configuration A, default rtol 1e-4: with each step's KKT tolerance at most
    ADAPTIVE_MAX_TIGHTEN times tighter than the step before's and the slip test on the fixed
    point's error bound (CONTRACTION_TEST) the exact fixed point takes fewer F applications
    than without them (measured 101 against 111, main da42ca0's count), both within the
    calibrated band (err_u <= 6.5 rtol) of a tight solve."""
    from orthofric.friction import contact_qp

    case = get_friction_case("c")
    tight = solve_case(scene_a, case, rtol=FP_RTOL, qp_rtol=QP_RTOL, adaptive=False)
    now = solve_case(scene_a, case, rtol=1e-4)
    monkeypatch.setattr(contact_qp, "ADAPTIVE_MAX_TIGHTEN", 0.0)
    monkeypatch.setattr(contact_qp, "CONTRACTION_TEST", False)
    before = solve_case(scene_a, case, rtol=1e-4)
    for name, run in (("now", now), ("before", before)):
        err = rel_max(run.u, tight.u)
        _say(f"case c, config A, rtol 1e-4, {name}: {run.result.steps} steps, "
             f"{run.result.hessian_multiplications} F-mults, err_u {err:.2e}")
        assert run.result.converged and err <= 6.5e-4
    assert now.result.hessian_multiplications < before.result.hessian_multiplications
