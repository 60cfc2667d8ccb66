"""Numerical stability suite (issue 6) at CI sizes: the whole solver chain on degenerate data.

Every scenario builds the TFETI dual on a coarse unstructured tetrahedral two-beam mesh
(level 1, h = 0.5: 540 primal dofs, 21 contact pairs, 4 subdomains; cheap to set up) and solves
it with SMALSE-M / KPRGP, Coulomb friction by the successive approximations of the slip bound.
Each run must converge (or say why), have no NaN in λ, u or the summary, and satisfy the
physics that has a closed form or an invariant:

- extreme friction ratios F1/F2 = 1e2, 1e3, 1e4: exact ellipses and the circular
  transformation of Remark 2.1 solve the same QP, so they must give the same u;
- slip bound s = 0 everywhere: the friction set is {0}, so λ_t = 0 and the solution is the
  *frictionless* one (the stick limit is s → ∞, tested separately: zero tangential jump);
  s = 1e-12 λ_ν is frictionless up to 1e-12; a mixture of zero and positive radii with
  per-node rotated axes is checked against an independent primal Clarabel solve;
- rotated axes (uniform 0.3 rad, and a different angle at every node); a 90° rotation with F1
  and F2 swapped describes the same physical ellipse, hence the same u;
- a load pulling the upper body up opens the contact everywhere: λ = 0 on Γc, the bodies move
  apart, the lower body does not move, and the fixed point stops after one step;
- positive homogeneity of zero-gap contact with Coulomb friction: u(σ p) = σ u(p) and
  u(E) ∝ 1/E, with about the same iteration counts.

All compared data are replicated on every rank, so assertions agree across ranks under MPI.
"""

from __future__ import annotations

from mpi4py import MPI

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.cases import FaceTraction, get_configuration, get_friction_case
from orthofric.benchmarks.two_beams.study import Scene, build_scene
from orthofric.feti.dual import DualProblem
from orthofric.feti.tearing import ContactRows, clamped_pairs
from orthofric.friction.contact_qp import ContactQP, FrictionResult, tolerances
from orthofric.friction.law import FrictionLaw
from orthofric.friction.solve import CaseRun
from orthofric.post import run_summary

COMM = MPI.COMM_WORLD
H = 0.5
"""Mesh size of the coarse tetrahedral mesh (level 1)."""
RTOL = 1e-4
"""Fixed-point tolerance of the Coulomb runs (SMALSE-M gets 0.1 RTOL, as in study.run_case)."""


@pytest.fixture(scope="module")
def beams() -> Scene:
    """Configuration A (both bodies clamped at x = 0, traction (0, 0, -p) on top), p = 1e6."""
    return build_scene(1, "A", h=H, comm=COMM)


@pytest.fixture(scope="module")
def reference_c(beams):
    """Coulomb case c (F = 0.5, 0.1, axes x, y) on the base load: the scaling reference."""
    return solve(beams, get_friction_case("c"))


# --------------------------------------------------------------------------- helpers
@dataclass
class Outcome:
    """A solved scene, every array replicated on all ranks (contact-pair numbering)."""

    result: FrictionResult
    summary: dict
    u: np.ndarray  # (n_primal_nodes, 3)
    lam_n: np.ndarray  # (m,)
    lam_t: np.ndarray  # (m, 2)
    un: np.ndarray  # (m,) (u¹ - u²)·ν
    ut: np.ndarray  # (m, 2) (u¹ - u²)·t1, ·t2
    weights: np.ndarray
    lam_finite: bool


def _allgather_pairs(pairs: np.ndarray, values: np.ndarray, m: int) -> np.ndarray:
    """Scatter the local per-pair values into a replicated (m, ...) array."""
    parts = COMM.allgather((np.asarray(pairs), np.asarray(values)))
    out = np.zeros((m,) + np.asarray(values).shape[1:])
    for p, v in parts:
        out[p] = v
    return out


def solve(beams: Scene, case: FrictionLaw, constraints: str = "ellipse",
          scene: ContactRows | None = None, slip: np.ndarray | None = None,
          rtol: float = RTOL, qp_rtol: float | None = None) -> Outcome:
    """Coulomb (slip None) or Tresca (slip = nodal bounds per contact pair r) solve. Collective."""
    scene = scene or beams.rows_of(case)
    dual = DualProblem(beams.solvers, scene)
    if qp_rtol is None:
        qp_rtol = tolerances(rtol, "exact", case.frictionless).qp_rtol
    cqp = ContactQP(dual, case, constraints, qp_rtol=qp_rtol)
    lam = dual.create_vec()
    if slip is None:
        result = cqp.solve_coulomb(lam, rtol=rtol, monitor=False)
    else:
        result = cqp.solve_tresca(lam, slip[dual.contact_pairs])
    run = CaseRun(case, cqp.kind, dual, cqp, lam, result)
    u = dual.recover(lam)
    summary = COMM.bcast(run_summary(run, u, beams.setup_time, 0.0, **beams.summary_entries),
                         root=0)
    m = beams.decomp.contact.size
    un, ut1, ut2 = dual.contact_jumps(u)
    lam_finite = COMM.allreduce(bool(np.all(np.isfinite(lam.getArray(readonly=True)))),
                                op=MPI.LAND)
    out = Outcome(result, summary, u,
                  _allgather_pairs(dual.contact_pairs, cqp.normal(lam), m),
                  _allgather_pairs(dual.contact_pairs, cqp.tangential(lam), m),
                  un, np.stack([ut1, ut2], axis=1), beams.decomp.contact.weights, lam_finite)
    lam.destroy()
    dual.destroy()
    return out


def _finite_summary(summary: dict) -> list[str]:
    bad = []
    for k, v in summary.items():
        if isinstance(v, float | np.floating) and not math.isfinite(v):
            bad.append(k)
    return bad


def assert_sane(out: Outcome) -> None:
    """Converged, and nothing non-finite anywhere (λ, u, jumps, summary)."""
    res = out.result
    assert res.converged, f"not converged: {res.reason}, history {res.history}"
    assert out.lam_finite, "NaN/inf in λ"
    for name in ("u", "lam_n", "lam_t", "un", "ut"):
        assert np.all(np.isfinite(getattr(out, name))), f"NaN/inf in {name}"
    bad = _finite_summary(out.summary)
    assert not bad, f"non-finite summary keys {bad}"
    assert out.summary["converged"] is True


def rel(a: np.ndarray, b: np.ndarray) -> float:
    """‖a - b‖ / ‖b‖ (max-norm)."""
    return float(np.abs(a - b).max() / np.abs(b).max())


def assert_contact_conditions(out: Outcome, f1: float, f2: float, radius: np.ndarray,
                              tol: float) -> None:
    """Signorini and the friction law of the (orthotropic) Tresca problem with nodal radii.

    λ_ν ≥ 0, u_ν ≤ 0, λ_ν u_ν = 0; ‖F⁻¹ λ_t‖ ≤ s; where a pair slips visibly its tangential
    jump is an outward normal of the ellipse at λ_t (maximal dissipation: u_t ∈ N_C(λ_t)).
    """
    ln, lt, un, ut = out.lam_n, out.lam_t, out.un, out.ut
    scale_l = max(np.abs(ln).max(), np.abs(lt).max(), 1e-300)
    scale_u = np.abs(out.u).max()
    assert ln.min() >= -tol * scale_l
    assert un.max() <= tol * scale_u
    assert np.abs(ln * un).max() <= tol * scale_l * scale_u
    g = np.hypot(lt[:, 0] / f1, lt[:, 1] / f2)
    assert np.all(g <= radius + tol * scale_l), (g - radius).max()
    # in the circular variables of Remark 2.1 (μ = F⁻¹λ_t, w = F u_t) the condition reads
    # w ∥ μ; this form stays well conditioned for extreme F1/F2, where the ellipse normal
    # F⁻²λ_t amplifies the round-off of the weak component by (F1/F2)²
    mu = np.stack([lt[:, 0] / f1, lt[:, 1] / f2], axis=1)
    w = np.stack([ut[:, 0] * f1, ut[:, 1] * f2], axis=1)
    slip = np.linalg.norm(w, axis=1)
    big = slip > 0.05 * max(slip.max(), 1e-300)
    big &= radius > 0.05 * radius.max()
    if np.any(big):
        mu, w = mu[big], w[big]
        cos = np.sum(mu * w, axis=1) / (np.linalg.norm(mu, axis=1) * slip[big])
        assert cos.min() >= 1.0 - 1e-2, cos
        assert np.all(np.abs(g[big] - radius[big]) <= 10 * tol * scale_l)


def _counts(out: Outcome) -> tuple[int, int, int]:
    r = out.result
    return r.steps, r.outer_iterations, r.hessian_multiplications


def _report(label: str, out: Outcome) -> None:
    r = out.result
    if COMM.rank == 0:
        print(f"\n[stability] {label}: {r.reason}, steps {r.steps}, outer "
              f"{r.outer_iterations}, KPRGP its {r.iterations}, F-mults "
              f"{r.hessian_multiplications}, ||r_red|| {r.last.norm_reduced_gradient:.2e}, "
              f"||Gλ-e|| {r.last.norm_equality:.2e}, slip change {r.slip_change:.2e}, "
              f"max|u| {out.summary['max_norm_u_mm']:.4e} mm, active bounds "
              f"{out.summary['bound_active']}, cones {out.summary['cone_active']}")


def _rotated(theta: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Axes t1 = (cos θ, sin θ, 0), t2 = (-sin θ, cos θ, 0), per node if θ is an array."""
    th = np.asarray(theta, dtype=float)
    c, s, z = np.cos(th), np.sin(th), np.zeros_like(th)
    return np.stack([c, s, z], axis=-1), np.stack([-s, c, z], axis=-1)


# --------------------------------------------------------------------------- scenarios
@pytest.mark.parametrize("ratio", [1e2, 1e3, 1e4])
def test_extreme_friction_ratio(beams, ratio):
    """F1 = 1, F2 = 1/ratio: exact ellipses and the circular transformation agree."""
    case = FrictionLaw(f"ratio{ratio:g}", 1.0, 1.0 / ratio)
    outs = {}
    for constraints in ("ellipse", "circle"):
        out = outs[constraints] = solve(beams, case, constraints)
        _report(f"F1/F2 = {ratio:g}, {constraints}", out)
        assert_sane(out)
        assert out.summary["constraints"] == constraints
        assert_contact_conditions(out, case.f1, case.f2, out.lam_n, tol=1e-3)
        # the weak direction carries almost no friction
        assert np.abs(out.lam_t[:, 1]).max() <= case.f2 * out.lam_n.max() * (1 + 1e-3)
    e, c = outs["ellipse"], outs["circle"]
    d = rel(c.u, e.u)
    if COMM.rank == 0:
        print(f"[stability] F1/F2 = {ratio:g}: ellipse vs circle max|Δu|/max|u| = {d:.2e}")
    assert d <= 1e-3


def test_zero_slip_bound_is_frictionless(beams):
    """Tresca with s = 0: the friction set is {0}, λ_t = 0 exactly, u = frictionless u."""
    m = beams.decomp.contact.size
    free = solve(beams, get_friction_case("a"), qp_rtol=1e-8)
    _report("frictionless reference", free)
    assert_sane(free)
    zero = solve(beams, get_friction_case("c"), slip=np.zeros(m), qp_rtol=1e-8)
    _report("Tresca s = 0", zero)
    assert_sane(zero)
    assert np.all(zero.lam_t == 0.0)
    assert rel(zero.u, free.u) <= 1e-6
    # λ_ν is unique only off the clamped edge (both nodes clamped: redundant rows)
    unique = _unique_pairs(beams)
    assert rel(zero.lam_n[unique], free.lam_n[unique]) <= 1e-5
    assert zero.summary["cone_active"] == m  # degenerate cones count as active
    # tiny radii: frictionless up to 1e-12 plus the solver tolerance
    tiny_s = 1e-12 * np.abs(free.lam_n).max() * np.ones(m)
    tiny = solve(beams, get_friction_case("d"), slip=tiny_s, qp_rtol=1e-8)
    _report("Tresca s = 1e-12 λ_ν", tiny)
    assert_sane(tiny)
    assert np.all(np.hypot(tiny.lam_t[:, 0] / 0.5, tiny.lam_t[:, 1] / 0.1)
                  <= tiny_s * (1 + 1e-12))
    assert rel(tiny.u, free.u) <= 1e-6


def test_large_slip_bound_is_stick(beams):
    """Tresca with s → ∞ (1e6 λ_ν): no ellipse is active, the tangential jump vanishes."""
    m = beams.decomp.contact.size
    free = solve(beams, get_friction_case("a"))
    big = solve(beams, get_friction_case("c"), slip=1e6 * free.lam_n.max() * np.ones(m),
                qp_rtol=1e-8)
    _report("Tresca s = 1e6 λ_ν (stick)", big)
    assert_sane(big)
    assert big.summary["cone_active"] == 0
    assert np.abs(big.ut).max() <= 1e-6 * np.abs(big.u).max()


def test_mixed_radii_rotated_axes_against_clarabel(beams):
    """Half the radii zero, half positive, a different axis angle at every node: dual solve
    against an independent primal Clarabel solve of the same Tresca problem."""
    from orthofric.fem.elasticity import assemble_primal
    from orthofric.friction.reference import solve_tresca_clarabel

    decomp = beams.decomp
    m = decomp.contact.size
    rng = np.random.default_rng(7)
    theta = rng.uniform(-np.pi, np.pi, m)
    t1, t2 = _rotated(theta)
    case = FrictionLaw("mixed", 0.5, 0.05)
    free = solve(beams, get_friction_case("a"))
    slip = np.where(np.arange(m) % 2 == 0, 0.0, 0.3 * free.lam_n.max())
    out = solve(beams, case, scene=ContactRows(True, t1, t2), slip=slip, qp_rtol=1e-9)
    _report("Tresca mixed radii, per-node axes", out)
    assert_sane(out)
    assert np.all(out.lam_t[slip == 0] == 0.0)
    assert_contact_conditions(out, case.f1, case.f2, slip, tol=1e-5)
    ref = None
    if COMM.rank == 0:
        primal = assemble_primal(decomp, beams.loads, t1, t2)
        fr = primal.free_dofs
        sol = solve_tresca_clarabel(primal.K[fr][:, fr], primal.f[fr], primal.N[:, fr],
                                    primal.T1[:, fr], primal.T2[:, fr], slip=slip,
                                    F1=case.f1, F2=case.f2, tol=1e-11)
        ref = np.zeros(len(primal.f))
        ref[fr] = sol.u
        ref = ref.reshape(-1, 3)
    ref = COMM.bcast(ref, root=0)
    d = rel(out.u, ref)
    if COMM.rank == 0:
        print(f"[stability] mixed radii vs Clarabel: max|Δu|/max|u| = {d:.2e}")
    assert d <= 1e-6


@pytest.mark.parametrize("per_node", [False, True], ids=["uniform", "per_node"])
def test_rotated_axes_and_swap(beams, per_node):
    """Axes rotated by 0.3 rad (or a different angle per node): converges, satisfies the
    friction law; rotating the axes by 90° and swapping F1, F2 gives the same solution."""
    m = beams.decomp.contact.size
    theta = 0.3 + (np.linspace(0.0, 2.5, m) if per_node else 0.0)
    t1, t2 = _rotated(theta)
    f1, f2 = 0.5, 0.1
    base = solve(beams, FrictionLaw("rot", f1, f2),
                 scene=ContactRows(True, t1 if per_node else t1[...], t2))
    _report(f"rotated axes ({'per node' if per_node else '0.3 rad'})", base)
    assert_sane(base)
    assert_contact_conditions(base, f1, f2, base.lam_n, tol=1e-3)
    s1, s2 = _rotated(theta + np.pi / 2)  # s1 = t2, s2 = -t1
    swapped = solve(beams, FrictionLaw("rot90", f2, f1), scene=ContactRows(True, s1, s2))
    _report("rotated by 90° with F1, F2 swapped", swapped)
    assert_sane(swapped)
    d = rel(swapped.u, base.u)
    if COMM.rank == 0:
        print(f"[stability] 90° swap: max|Δu|/max|u| = {d:.2e}, counts {_counts(base)} vs "
              f"{_counts(swapped)}")
    assert d <= 1e-3
    # the same multipliers in the rotated frame: (λ_s1, λ_s2) = (-λ_t2, λ_t1)
    np.testing.assert_allclose(swapped.lam_n, base.lam_n, atol=1e-3 * base.lam_n.max())
    np.testing.assert_allclose(swapped.lam_t[:, 0], base.lam_t[:, 1],
                               atol=1e-3 * base.lam_n.max())
    np.testing.assert_allclose(swapped.lam_t[:, 1], -base.lam_t[:, 0],
                               atol=1e-3 * base.lam_n.max())


@pytest.mark.mpi
@pytest.mark.parametrize("case_name", ["a", "c"])
def test_opening_load(beams, case_name):
    """FaceTraction (0, 0, +p) on the top face pulls Ω² away from Ω¹: the contact opens."""
    cfg = replace(get_configuration("A"),
                  tractions=(FaceTraction(body=2, face="z1", direction=(0.0, 0.0, 1.0), p=1e6),))
    pull = beams.with_config(cfg)
    out = solve(pull, get_friction_case(case_name))
    _report(f"opening load, case {case_name}", out)
    assert_sane(out)
    m = beams.decomp.contact.size
    assert out.result.steps == 1
    assert np.all(out.lam_n == 0.0) and np.all(out.lam_t == 0.0)
    assert out.summary["bound_active"] == m
    # the bodies move apart (u_ν < 0) except where both copies are clamped (x = 0)
    x = beams.decomp.contact.points[:, 0]
    assert np.all(out.un[x > 1e-9] < 0.0)
    # TFETI imposes the Dirichlet and gluing rows through λ, so they hold to the solver
    # tolerance (rtol 1e-4 on the dual gradient), not to round-off
    umax = np.abs(out.u).max()
    assert np.abs(out.un[x <= 1e-9]).max() <= 1e-4 * umax
    # Ω¹ carries no load at all; Ω² goes up
    body1 = beams.decomp.replicate(beams.decomp.node_body) == 0
    assert np.abs(out.u[body1]).max() <= 1e-3 * umax
    assert out.u[~body1, 2].max() > 0.0 and np.isclose(out.u[~body1, 2].max(), umax)


@pytest.mark.mpi
@pytest.mark.parametrize("factor", [1e-8, 1e8])
def test_load_scaling(beams, reference_c, factor):
    """u(σ p) = σ u(p) (positive homogeneity), with about the same iteration counts."""
    cfg = beams.config.with_load(factor * beams.config.tractions[0].p)
    scaled = beams.with_config(cfg)
    out = solve(scaled, get_friction_case("c"))
    _report(f"load x {factor:g}", out)
    assert_sane(out)
    d = rel(out.u / factor, reference_c.u)
    if COMM.rank == 0:
        print(f"[stability] load x {factor:g}: max|u/σ - u|/max|u| = {d:.2e}, counts "
              f"{_counts(out)} vs {_counts(reference_c)}")
    assert d <= 1e-3
    unique = _unique_pairs(beams)
    assert rel(out.lam_n[unique] / factor, reference_c.lam_n[unique]) <= 1e-3
    _assert_counts_close(out, reference_c)


@pytest.mark.parametrize("young", [1e3, 1e15])
def test_young_scaling(beams, reference_c, young):
    """u ∝ 1/E (λ does not depend on E), with about the same iteration counts."""
    cfg = beams.config.with_material(young, beams.config.poisson)
    other = beams.with_config(cfg)
    out = solve(other, get_friction_case("c"))
    _report(f"E = {young:g}", out)
    assert_sane(out)
    factor = beams.config.young / young
    d = rel(out.u / factor, reference_c.u)
    if COMM.rank == 0:
        print(f"[stability] E = {young:g}: max|u E/E0 - u|/max|u| = {d:.2e}, counts "
              f"{_counts(out)} vs {_counts(reference_c)}")
    assert d <= 1e-3
    unique = _unique_pairs(beams)
    assert rel(out.lam_n[unique], reference_c.lam_n[unique]) <= 1e-3
    _assert_counts_close(out, reference_c)


def _unique_pairs(beams: Scene) -> np.ndarray:
    """Contact pairs where λ is unique: not both nodes clamped (see ``clamped_pairs``)."""
    return ~clamped_pairs(beams.decomp, beams.loads)


def _assert_counts_close(out: Outcome, ref: Outcome) -> None:
    """Fixed-point steps within ±1, Hessian multiplications within 25 % (round-off drift)."""
    (s, _, h), (s0, _, h0) = _counts(out), _counts(ref)
    assert abs(s - s0) <= 1
    assert abs(h - h0) <= 0.25 * h0
