"""SMALSE-M: semimonotonic augmented Lagrangians for the equality constraints G x = e.

The problem min ½xᵀF x - dᵀx, x ∈ Λ, G x = e is first homogenised, x = x̃ + x_im with
x_im the least-norm solution of G x = e supported on the unconstrained entries where possible
(then no bound or centre moves and x̃ = 0 is feasible; otherwise x_im = Gᵀ(GGᵀ)⁻¹e shifts the
bound limits and ellipse centres), b̃ = d - F x_im, then
solved by augmented Lagrangians in the orthonormalised Ĝ = L⁻¹G (GGᵀ = LLᵀ):

    L(x̃, μ, ρ) = ½x̃ᵀ(PFP + ρQ)x̃ - x̃ᵀ(P b̃ - Ĝᵀμ),   P = I - Q,  Q = Gᵀ(GGᵀ)⁻¹G,

with the inner minimisation over Λ by KPRGP (or SPG, FISTA) to ||r^red|| <= min(M ||Ĝx̃||, η),
the update μ ← μ + ρ Ĝx̃, and M ← M/β when L did not increase by at least ρ/2 ||Ĝx̃||² (Dostál).
L itself is never formed: with ν = L⁻ᵀμ (the multiplier of G x = e), Ĝᵀμ = Gᵀν,
||Ĝx̃||² = (Gx̃)ᵀ(GGᵀ)⁻¹Gx̃ and the update is ν ← ν + ρ(GGᵀ)⁻¹Gx̃: every operation is a
solve with the one factor of ``coarse.CoarseSpace``.
Stopping: ||r^red|| <= rtol s and ||PFP|| ||G x - e|| <= rtol s (unit-consistent: F maps
forces to displacements), with the scale s = ||P b̃|| (``rtol_norm="projected"``, the default:
the part of the load that determines x in ker G, invariant to the arbitrary rigid-body part of
d = B K⁺ f) or s = ||d|| (``rtol_norm="b"``, the paper's test, for Table 1 like for like).

Collective. The change of μ only shifts the gradient by ρ Q x̃, so no extra F application.

Mixed precision (``QPProblem.A_fast``, e.g. F with float32 S): the inner solver's search
directions use A_fast, so the gradient it keeps by recurrence drifts from the true one by
the accumulated float32 errors; SMALSE-M replaces it by the gradient computed with A at the
iterate (residual replacement, one A application) at the start of an inner solve, whenever
||r^red|| fell by the factor ``refresh`` since the last replacement, and whenever the KKT test
would pass, which is then decided on the replaced gradient: converged means what it means
in double precision. The errors of the directions are relative to the step (a difference of
iterates), not to x, so there is no float32 floor under the residual.

:class:`SMALSEMType` is the solver type ``smalsem``: its options (ρ, M, η, β scaled by ||PFP||)
and its inner solver, chosen by ``-qps_smalsem_inner_qps_type`` (default kprgp) and configured
by that type's own options under the same prefix (``-qps_kprgp_gamma``, ...).
"""

from __future__ import annotations

from petsc4py import PETSc

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from orthofric.qp.coarse import CoarseSpace
from orthofric.qp.kprgp import ConvergedReason, Counters, KPRGPState, Minimiser
from orthofric.qp.problem import QPProblem, global_norm, vec_norm
from orthofric.qp.registry import TYPES, Option, QPType, register

logger = logging.getLogger(__name__)


class _AugmentedHessian:
    """Shell context for PFP + ρQ (one application of F each; KPRGP counts them)."""

    def __init__(self, F: PETSc.Mat, eq: CoarseSpace, rho: float) -> None:
        self.F, self.eq, self.rho = F, eq, rho
        self.work, self.out = F.createVecRight(), F.createVecLeft()
        self.qx = F.createVecRight()

    def mult(self, mat: PETSc.Mat, x: PETSc.Vec, y: PETSc.Vec) -> None:
        self.eq.range_part(x, self.qx)
        self.work.waxpy(-1.0, self.qx, x)
        self.F.mult(self.work, self.out)
        self.eq.range_part(self.out, y)
        y.aypx(-1.0, self.out)
        y.axpy(self.rho, self.qx)


@dataclass
class SMALSEMParameters:
    """Parameters of SMALSE-M (absolute values, see solver.py for the scaled defaults).

    Attributes:
        rho: penalty ρ > 0.
        M: initial M > 0 of the inner stopping test.
        eta: η / s > 0 of the inner stopping test (relative to the scale s of the tests).
        beta: divisor β > 1 of M.
        alpha: step α in (0, 2/||PFP + ρQ||) of the inner solver.
        eta_decay: adaptive inner precision (the paper's "adaptive values of ε depend on the
            precision achieved in the outer loop"): outer iteration k+1 stops its inner solve
            at ||r^red|| <= min(M ||Ĝx||, η_k) with η_{k+1} = eta_decay * ||r^red_k||, η_0 = η.
            1 (the default) gives Dostál's plain SMALSE-M with η_{k+1} = min(η_k, ||r^red_k||);
            < 1 makes the inner solves of later outer iterations tighter than M ||Ĝx|| asks.
            With the KKT test relative to ||P b̃|| and the adaptive Coulomb tolerances, 1
            measured 2.5-4x fewer F applications in the frictionless configuration B and the
            same or fewer elsewhere, at the same error in u (BENCHMARKS.md).
        norm_A: ||PFP||, the scale that makes the equality test unit-consistent: F maps
            forces to displacements, so ||Gx - e|| (a force) is compared with rtol s / ||F||
            (equivalently, ||F|| ||Gx - e|| with rtol s), as if F were scaled to norm 1.
        refresh: mixed precision (``QPProblem.A_fast``): the recurrence's gradient is
            replaced by A's at the iterate when ||r^red|| fell below refresh times its value
            at the last replacement (and before every passed KKT test), a value in (0, 1).
    """

    rho: float
    M: float
    eta: float
    beta: float
    alpha: float
    norm_A: float = 1.0
    eta_decay: float = 1.0
    refresh: float = 0.01


def projected_load(qp: QPProblem, x_im: PETSc.Vec, counters: Counters) -> tuple[PETSc.Vec,
                                                                                PETSc.Vec]:
    """The homogenised linear term b̃ = b - A x_im and its projection P b̃ onto ker G, the
    scale of the "projected" tests. One A application unless x_im = 0, counted in
    ``counters``. Collective."""
    b_tilde = qp.b.copy()
    if x_im.norm() > 0:
        tmp = qp.create_vec()
        qp.A.mult(x_im, tmp)
        counters.hessian_multiplications += 1
        b_tilde.axpy(-1.0, tmp)
        tmp.destroy()
    pb = qp.create_vec()
    qp.eq.project(b_tilde, pb)
    return b_tilde, pb


RTOL_NORMS = ("projected", "b")
"""What the relative tests are relative to: ||P b̃|| after homogenisation, or ||b|| (paper)."""


class SMALSEM:
    """SMALSE-M with a bound-constrained solver inside (KPRGP, SPG or FISTA) on a
    :class:`QPProblem` with equality constraints.

    Collective. Keeps its state (x̃, gradient, μ, M) between calls so that a solve can be
    warm-started, continued, or advanced by exactly one outer iteration (:meth:`step`).

    Args:
        qp: the problem (must have Gt).
        params: SMALSE-M parameters.
        rtol: relative KKT tolerance (on the scale s, see ``rtol_norm``).
        counters: work counters, updated in place.
        inner_monitor: per-KPRGP-iteration monitor(it, step, norm_red, norm_eq).
        outer_monitor: per-outer-iteration monitor(k, norm_red, norm_eq, M, inner_its).
        rtol_norm: ``"projected"`` (s = ||P b̃||) or ``"b"`` (s = ||b||, the paper's).

    Attributes:
        scale: s, the norm the tests are relative to (||b|| if ||P b̃|| = 0).
    """

    def __init__(
        self,
        qp: QPProblem,
        params: SMALSEMParameters,
        inner: Minimiser,
        rtol: float,
        counters: Counters,
        inner_monitor: Callable | None = None,
        outer_monitor: Callable | None = None,
        rtol_norm: str = "projected",
    ) -> None:
        if rtol_norm not in RTOL_NORMS:
            raise ValueError(f"rtol_norm: expected one of {RTOL_NORMS}, got {rtol_norm!r}")
        if qp.eq is None:
            raise ValueError("qp: SMALSE-M needs equality constraints (Gt)")
        self.qp, self.params, self.rtol, self.counters = qp, params, rtol, counters
        self.inner = inner
        self.inner_monitor, self.outer_monitor = inner_monitor, outer_monitor
        eq = qp.eq
        self.eq = eq
        self.norm_b = vec_norm(qp.b)
        # homogenisation x = x̃ + x_im
        self.x_im = qp.create_vec()
        free = np.ones(qp.b.getLocalSize(), dtype=bool)
        for blk in qp.sets.blocks:
            free[blk.indices] = False
        eq.least_norm(self.x_im, free)
        self.sets = qp.sets.shifted(-self.x_im.getArray(readonly=True))
        self.b_tilde, self.Pb = projected_load(qp, self.x_im, counters)
        norm_pb = vec_norm(self.Pb)
        self.scale = norm_pb if rtol_norm == "projected" and norm_pb > 0 else self.norm_b
        self.H = self._augmented(qp.A if qp.A_fast is None else qp.A_fast)
        self.H_exact = None if qp.A_fast is None else self._augmented(qp.A)
        """Mixed precision: PFP + ρQ with A, for the gradient replacements (else None)."""
        self._refresh_at = -np.inf
        self.drift = np.nan  # ||r_recurrence - r|| at the last replacement
        self.b_mu = qp.create_vec()
        self.mu = eq.create_vec()  # ν = L⁻ᵀμ, see the module docstring
        self._gx, self._y = eq.create_vec(), eq.create_vec()
        self._shift = qp.create_vec()
        # mixed precision: the last replacement's x̃, b_μ and gradient (``_restore_gradient``)
        self._exact = None if qp.A_fast is None else tuple(qp.create_vec() for _ in range(3))
        self._exact_valid = False
        self.M = params.M
        self.eta_k = params.eta * self.scale
        self.state = KPRGPState(qp.create_vec(), qp.create_vec())
        self.L_prev: float | None = None
        self.norm_red = np.inf
        self.norm_eq = np.inf
        self._set_b_mu()

    def _augmented(self, A: PETSc.Mat) -> PETSc.Mat:
        """The shell PFP + ρQ on the operator A (A or A_fast)."""
        H = PETSc.Mat().createPython(A.getSizes(), _AugmentedHessian(A, self.eq, self.params.rho),
                                     comm=A.comm)
        H.setUp()
        return H

    def _replace_gradient(self) -> float:
        """Mixed precision: r = (PFP + ρQ) x̃ - b_μ with A at the iterate, written over the
        recurrence's r in place (the inner solver reads it from there), one A application.
        Returns the new ||r^red||; the next replacement is due below ``refresh`` times it."""
        st = self.state
        x, b_mu, r = self._exact
        self.H_exact.mult(st.x, r)
        r.axpy(-1.0, self.b_mu)
        self.counters.hessian_multiplications += 1
        self.counters.replacements += 1
        self.drift = np.nan
        if st.r_valid:  # how far the recurrence had drifted (for the log and the studies)
            self._shift.waxpy(-1.0, st.r, r)
            self.drift = vec_norm(self._shift)
        r.copy(st.r)
        st.x.copy(x)
        self.b_mu.copy(b_mu)
        self._exact_valid = True
        st.r_valid = True
        red = self.sets.reduced_gradient(st.x.getArray(readonly=True),
                                         st.r.getArray(readonly=True), self.params.alpha)
        st.norm_red = global_norm(red, self.qp.comm)
        self._refresh_at = self.params.refresh * st.norm_red
        logger.debug("gradient replaced: ||r^red|| %.3e, drift ||r_rec - r|| %.3e",
                     st.norm_red, self.drift)
        return st.norm_red

    def _restore_gradient(self) -> bool:
        """Mixed precision, at the start of a solve: if x̃ and b_μ are those of the last
        replacement (a warm start from the last solution, as the exact Coulomb steps make,
        to round-off), its gradient instead of a new A application. Collective."""
        if not self._exact_valid:
            return False
        x, b_mu, r = self._exact
        eps = 10 * np.finfo(float).eps
        self._shift.waxpy(-1.0, x, self.state.x)
        same = vec_norm(self._shift) <= eps * (vec_norm(x) + vec_norm(self.x_im))
        self._shift.waxpy(-1.0, b_mu, self.b_mu)
        if not (same and vec_norm(self._shift) <= eps * vec_norm(b_mu)):
            return False
        r.copy(self.state.r)
        self.state.r_valid = True
        return True

    def _set_b_mu(self) -> None:
        """b_μ = P b̃ - Gᵀν."""
        self.eq.Gt_mult(self.mu, self.b_mu)
        self.b_mu.aypx(-1.0, self.Pb)

    def multipliers(self) -> np.ndarray:
        """ν, the multipliers of G x = e (replicated, collective): the warm start ``mu0``."""
        return self.eq.gather(self.mu)

    def set_radius_changed(self) -> None:
        """Note that the radii of Λ changed (the gradient stays valid; x is re-projected)."""
        self.L_prev = None

    def initialise(self, x0: PETSc.Vec | None = None, mu0: np.ndarray | None = None) -> None:
        """Set the starting point x0 (original variables) and multipliers ν0 (replicated,
        from :meth:`multipliers`) (warm start)."""
        x = self.state.x
        if x0 is None:
            x.set(0.0)
        else:
            x0.copy(x)
            x.axpy(-1.0, self.x_im)
        if mu0 is not None:
            mu0 = np.asarray(mu0, dtype=float)
            if mu0.shape != (self.eq.n_eq,) or not np.all(np.isfinite(mu0)):
                raise ValueError(f"mu0: expected finite array of shape ({self.eq.n_eq},)")
            self.mu.getArray()[:] = self.eq.local_part(mu0)
        else:
            self.mu.set(0.0)
        self._set_b_mu()
        self.M = self.params.M
        self.eta_k = self.params.eta * self.scale
        self.state.r_valid = False
        self.L_prev = None

    def solution(self, x: PETSc.Vec) -> None:
        """Write the current iterate in the original variables, x = x̃ + x_im."""
        self.state.x.copy(x)
        x.axpy(1.0, self.x_im)

    def step(self, max_inner: int) -> ConvergedReason:
        """One outer SMALSE-M iteration: inner solve, convergence test, μ and M updates.

        Returns CONVERGED_RTOL when the KKT test passed (μ is then left unchanged),
        ITERATING otherwise, or the inner failure reason (non-finite, unbounded).
        """
        p, eq, st = self.params, self.eq, self.state
        tol = self.rtol * self.scale
        it0 = self.counters.iterations

        def stop(norm_red: float, x: PETSc.Vec) -> ConvergedReason:
            reason = test(norm_red, x)
            # mixed precision: at the iterate (not a Newton step's model point), the KKT test
            # is decided on the gradient by A, which is also renewed as ||r^red|| falls
            if self.H_exact is not None and x is st.x and (
                    reason == ConvergedReason.CONVERGED_RTOL or norm_red <= self._refresh_at):
                reason = test(self._replace_gradient(), x)
            return reason

        def test(norm_red: float, x: PETSc.Vec) -> ConvergedReason:
            # neither test can pass above both tolerances (min(M ||Ĝx||, η_k) <= η_k): no
            # G x, no coarse solve (most inner iterations of the first outer iterations)
            if norm_red > tol and norm_red > self.eta_k:
                self.norm_eq = None  # not computed at this point
                return ConvergedReason.ITERATING
            eq.G(x, self._gx)
            self.norm_eq = vec_norm(self._gx)
            ghat = np.sqrt(eq.energy(self._gx, self._y))
            eq_ok = self.norm_eq * p.norm_A <= tol
            if norm_red <= tol and eq_ok:
                return ConvergedReason.CONVERGED_RTOL
            # Once G x = e holds to the final tolerance a μ update has nothing left to fix:
            # finish the inner solve instead of stopping it on M ||Ĝx|| (with M large that
            # would give many outer iterations of zero inner iterations, each moving μ by a
            # negligible ρ Ĝx).
            if not eq_ok and norm_red <= min(self.M * ghat, self.eta_k):
                return ConvergedReason.CONVERGED_INNER
            return ConvergedReason.ITERATING

        def monitor(it: int, step: str, norm_red: float) -> None:
            if self.inner_monitor is not None:
                eq.G(st.x, self._gx)
                self.inner_monitor(it, step, norm_red, vec_norm(self._gx))

        if self.H_exact is not None and not st.r_valid and not self._restore_gradient():
            self.sets.project(st.x.getArray())  # as the inner solver would first
            self._replace_gradient()  # the start's gradient by A, not A_fast
        reason = self.inner(self.H, self.b_mu, self.sets, st, p.alpha, stop, max_inner,
                            self.counters, monitor)
        self.norm_red = st.norm_red
        if self.norm_eq is None:  # stopped by the iteration limit after a test without G x
            eq.G(st.x, self._gx)
            self.norm_eq = vec_norm(self._gx)
        self.eta_k = min(self.eta_k, max(p.eta_decay * self.norm_red, tol))
        self.counters.outer += 1
        if self.outer_monitor is not None:
            self.outer_monitor(
                self.counters.outer, self.norm_red, self.norm_eq, self.M,
                self.counters.iterations - it0,
            )  # fmt: skip
        if reason == ConvergedReason.CONVERGED_RTOL or reason < 0:
            return reason
        # augmented Lagrangian value L(x̃, μ, ρ) = ½ x̃ᵀ(r - b_μ)
        xa, ra = st.x.getArray(readonly=True), st.r.getArray(readonly=True)
        comm = self.qp.comm
        L = 0.5 * comm.allreduce(float(np.dot(xa, ra - self.b_mu.getArray(readonly=True))))
        eq.G(st.x, self._gx)
        ghat2 = eq.energy(self._gx, self._y)  # ||Ĝx̃||², self._y = (GGᵀ)⁻¹Gx̃
        if self.L_prev is not None and L < self.L_prev + 0.5 * p.rho * ghat2:
            self.M /= p.beta
        # ν ← ν + ρ(GGᵀ)⁻¹Gx̃ ; b_μ and the gradient shift by ρ Q x̃ (no F application)
        self.mu.axpy(p.rho, self._y)
        eq.Gt_mult(self._y, self._shift)
        self.b_mu.axpy(-p.rho, self._shift)
        st.r.axpy(p.rho, self._shift)
        self.L_prev = L
        return ConvergedReason.ITERATING if reason != ConvergedReason.DIVERGED_ITS else reason


INNER_TYPES = ("kprgp", "spg", "fista")
"""The registered bound-constrained types SMALSE-M can run inside."""


@register
class SMALSEMType(QPType):
    """``-qps_type smalsem``: :class:`SMALSEM` with its parameters relative to ||PFP|| and its
    inner solver (a bound-constrained type object, :attr:`inner`).

    The ``qps`` of the lifecycle methods is the owning :class:`orthofric.qp.solver.QPSolver`.
    """

    name = "smalsem"
    equality = True
    OPTIONS = (
        Option("qps_max_outer", "max_outer", int, 1000, "SMALSE-M outer iterations", ">= 1",
               lambda v: v >= 1),
        Option("qps_smalsem_rho", "rho_factor", float, 1.1, "penalty rho / ||PFP||", "> 0",
               lambda v: v > 0),
        Option("qps_smalsem_M", "M_factor", float, 100.0, "initial M / ||PFP||", "> 0",
               lambda v: v > 0),
        Option("qps_smalsem_eta", "eta_factor", float, 0.1,
               "eta / s of the inner stopping test", "> 0", lambda v: v > 0),
        Option("qps_smalsem_beta", "beta", float, 2.0, "divisor beta of M", "> 1",
               lambda v: v > 1),
        Option("qps_smalsem_eta_decay", "eta_decay", float, 1.0,
               "eta_{k+1} = decay ||r^red_k|| (adaptive inner precision; 1 off: Dostál's plain "
               "SMALSE-M, measured 2.5-4x fewer F applications on the contact dual)",
               "a value in (0, 1]", lambda v: 0 < v <= 1),
        Option("qps_smalsem_refresh", "refresh", float, 0.01,
               "mixed precision (a problem with A_fast): the gradient is recomputed with A "
               "when ||r^red|| fell by this factor, and before a KKT test passes",
               "a value in (0, 1)", lambda v: 0 < v < 1),
        Option("qps_smalsem_inner_qps_type", "inner_type", str, "kprgp",
               "the inner solver over Lambda (its options keep their names, -qps_kprgp_...)",
               choices=INNER_TYPES),
    )

    def __init__(self) -> None:
        super().__init__()
        self._inner: QPType | None = None
        self.smalsem: SMALSEM | None = None
        """The algorithm's state after set_up."""

    @property
    def inner(self) -> Any:
        """The inner solver's type object (a ``BoundConstrained`` of ``inner_type``)."""
        if self._inner is None or self._inner.name != self.inner_type:
            self.OPTIONS[-1].check(self.inner_type)
            self._inner = TYPES[self.inner_type]()
        return self._inner

    def set_from_options(self, opts: PETSc.Options) -> None:
        super().set_from_options(opts)
        self.inner.set_from_options(opts)

    def option_names(self) -> set[str]:
        return super().option_names() | self.inner.option_names()

    def validate(self) -> None:
        super().validate()
        self.inner.validate()

    def describe(self) -> str:
        return f"{self.name} (inner {self.inner_type})"

    @property
    def alpha_factor(self) -> float:
        """α ||PFP + ρQ||: the inner solver's ``qps_kprgp_alpha``."""
        return self.inner.alpha_factor

    def norm_factor(self) -> float:
        """||PFP + ρQ|| / ||PFP|| as α assumes it: max(1, ρ / ||PFP||)."""
        return max(1.0, self.rho_factor)

    def view(self) -> str:
        return (f"rho/||PFP|| {self.rho_factor:g}, M0/||PFP|| {self.M_factor:g}, eta/s "
                f"{self.eta_factor:g}, beta {self.beta:g}, eta decay {self.eta_decay:g}, "
                f"max_outer {self.max_outer}, inner {self.inner_type}: {self.inner.view()}")

    # ------------------------------------------------------------------ set-up
    def set_up(self, qps: Any) -> None:
        """||PFP||, ρ, M, α; the homogenisation and the state (x̃ = 0, μ = 0). Collective."""
        qp = qps.work_qp
        norm_pfp = qps.norm_estimate(qp)
        qps.norm_pfp = norm_pfp
        rho = self.rho_factor * norm_pfp
        qps.norm_A = max(norm_pfp, rho)
        qps.alpha = self.alpha_factor / qps.norm_A
        params = SMALSEMParameters(
            rho=rho,
            M=self.M_factor * norm_pfp,
            eta=self.eta_factor,
            beta=self.beta,
            alpha=qps.alpha,
            norm_A=norm_pfp,
            eta_decay=self.eta_decay,
            refresh=self.refresh,
        )
        self.smalsem = SMALSEM(
            qp,
            params,
            self.inner.minimise,
            qps.rtol,
            qps.counters_setup,
            inner_monitor=qps.inner_monitor if qps.monitor else None,
            outer_monitor=self._outer_monitor(qps) if qps.monitor else None,
            rtol_norm=qps.rtol_norm,
        )
        # in face: P M⁻¹ P + Q/ρ for the inner Hessian PFP + ρQ (qp.preconditioning)
        self.inner.precondition = qps.in_face(qp.eq, rho)
        qps.scale = self.smalsem.scale
        if qps.transform is not None and qps.rtol_norm == "projected":
            qps.scale = self._original_projected_scale(qps)
        self.smalsem.initialise()

    def _original_projected_scale(self, qps: Any) -> float:
        """Under qps_circular: ||P b̃|| of the original problem (x_im = D y_im, b̃ = b - A x_im,
        P onto ker G), so that the tests in the original variables have the scale they would
        have without the transformation. One A application. Collective."""
        x_im = qps.qp.create_vec()
        qps.transform.to_original(self.smalsem.x_im, x_im)
        b_tilde, pb = projected_load(qps.qp, x_im, qps.counters_setup)
        scale = vec_norm(pb)
        for v in (x_im, b_tilde, pb):
            v.destroy()
        return scale if scale > 0 else qps.norm_b

    def _outer_monitor(self, qps: Any) -> Callable:
        def monitor(k: int, norm_red: float, norm_eq: float, M: float, its: int) -> None:
            qps.print(f"SMALSE-M outer {k:4d}: {qps.relative(norm_red, norm_eq)}  "
                      f"M/||PFP|| {M / qps.norm_pfp:.3e}  inner its {its}")
        return monitor

    def set_radius_changed(self) -> None:
        if self.smalsem is not None:
            self.smalsem.set_radius_changed()

    # ------------------------------------------------------------------ solve
    def solve(self, qps: Any, x0: PETSc.Vec | None, mu0: np.ndarray | None,
              restart: bool) -> tuple[ConvergedReason, list]:
        """Outer iterations to the solver's tolerance from x0, μ0 (or the current state if
        not ``restart``), within qps_max_it inner iterations in all."""
        sm = self.smalsem
        sm.counters = qps.counters
        if restart:
            sm.initialise(qps.to_work(x0), mu0)
        sm.rtol = qps.tolerance() / qps.scale if qps.scale > 0 else qps.rtol
        sm.state.history = []
        reason = ConvergedReason.DIVERGED_ITS
        for _ in range(self.max_outer):
            left = qps.max_it - qps.counters.iterations
            if left <= 0:
                reason = ConvergedReason.DIVERGED_ITS
                break
            reason = self._original_reason(qps, sm.step(left))
            if reason != ConvergedReason.ITERATING:
                break
        else:
            reason = ConvergedReason.DIVERGED_ITS
        return reason, sm.state.history

    def step(self, qps: Any) -> tuple[ConvergedReason, list]:
        """Exactly one outer iteration from the current state."""
        sm = self.smalsem
        sm.counters = qps.counters
        sm.state.history = []
        reason = self._original_reason(qps, sm.step(qps.max_it))
        return reason, sm.state.history

    def initialise(self, qps: Any, x0: PETSc.Vec | None, mu0: np.ndarray | None) -> None:
        """Reset the state to x0 (original variables), μ0."""
        self.smalsem.initialise(qps.to_work(x0), mu0)

    def _original_reason(self, qps: Any, reason: ConvergedReason) -> ConvergedReason:
        """Under qps_circular, a KKT test passed in the circular variables only becomes
        ITERATING, with the inner tolerance halved for the next outer steps."""
        if (reason == ConvergedReason.CONVERGED_RTOL and qps.transform is not None
                and max(self._original_kkt(qps)) > qps.tolerance()):
            self.smalsem.rtol *= 0.5
            return ConvergedReason.ITERATING
        return reason

    def _original_kkt(self, qps: Any) -> tuple[float, float]:
        sm = self.smalsem
        y = sm.state.x.getArray(readonly=True) + sm.x_im.getArray(readonly=True)
        return qps.original_kkt(y, sm.state.r.getArray(readonly=True))

    def solution(self, qps: Any) -> tuple[PETSc.Vec, float, float, np.ndarray]:
        """(x in the working variables, ||r^red|| in the original ones, ||Gx - e||, ν)."""
        sm = self.smalsem
        out = qps.work_qp.create_vec()
        sm.solution(out)
        norm_eq = qps.work_qp.eq.residual_norm(out)
        norm_red, mu = sm.norm_red, sm.multipliers()
        if qps.transform is not None:
            norm_red = self._original_kkt(qps)[0]
        return out, norm_red, norm_eq, mu
