"""QP solver object in the style of PETSc's KSP / PermonQP's QPS.

Lifecycle: ``QPSolver(qp, prefix)`` → ``set_from_options()`` → ``set_up()`` → ``solve()`` →
``view()``. Options (all under ``-<prefix>``) are the entries of :data:`OPTIONS`;
:func:`options_help` prints them with their defaults.

``solve`` never raises on non-convergence: the reason is in the returned :class:`QPResult`
(positive converged, negative diverged). Non-finite input is refused with ValueError, and so
is an A that the set-up finds non-symmetric or not positive semidefinite.

Under ``qps_circular`` the iterations run in the circular variables y = D⁻¹x, but the
stopping test and the reported residual are those of the original problem (x = D y), with
its own ||b|| and α: converged means the same with and without the transformation.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from orthofric.qp.kprgp import (
    EXPANSION_LENGTHS,
    EXPANSIONS,
    PAPER,
    PROPORTIONING_LENGTHS,
    SPLITS,
    ConvergedReason,
    Counters,
    KPRGPOptions,
    KPRGPState,
    kprgp,
)
from orthofric.qp.problem import (
    QPProblem,
    _check_finite_vec,
    check_symmetric,
    estimate_norm,
    global_norm,
    vec_norm,
)
from orthofric.qp.smalsem import RTOL_NORMS, SMALSEM, SMALSEMParameters, projected_load
from orthofric.qp.transforms import CircularTransform

logger = logging.getLogger(__name__)


TYPES = ("auto", "kprgp", "smalsem")


KPRGP_VARIANTS = ("paper", "tuned")


#: qps_circular is refused when the tolerance is below ROUNDOFF_SAFETY ε κ(D) ||b||.
ROUNDOFF_SAFETY = 10.0


@dataclass(frozen=True)
class Option:
    """One solver option: ``-<prefix><name>``, stored as attribute ``attr`` of the solver.

    Attributes:
        name: option name without the prefix (``qps_rtol``).
        attr: attribute of :class:`QPSolver` that holds the value.
        kind: str, float, int or bool.
        default: default value.
        help: one line: what it means.
        expected: what a valid value is (for the error message); None if any value is.
        valid: predicate on the value, or None.
        choices: the allowed values of a string option, or None.
    """

    name: str
    attr: str
    kind: type
    default: object
    help: str
    expected: str | None = None
    valid: Callable[[object], bool] | None = None
    choices: tuple[str, ...] | None = None


OPTIONS: tuple[Option, ...] = (
    Option("qps_type", "type", str, "auto", "kprgp or smalsem (auto: smalsem iff Gt given)",
           choices=TYPES),
    Option("qps_rtol", "rtol", float, 1e-6,
           "relative KKT tolerance: ||r^red|| <= rtol s, ||PFP|| ||Gx - e|| <= rtol s",
           ">= 0", lambda v: v >= 0),
    Option("qps_rtol_norm", "rtol_norm", str, "projected",
           "the scale s: projected = ||P b~|| after homogenisation, b = ||b|| (the paper's)",
           choices=RTOL_NORMS),
    Option("qps_atol", "atol", float, 0.0, "absolute floor of both tests", ">= 0",
           lambda v: v >= 0),
    Option("qps_max_it", "max_it", int, 10000, "total KPRGP iterations", ">= 0",
           lambda v: v >= 0),
    Option("qps_max_outer", "max_outer", int, 1000, "SMALSE-M outer iterations", ">= 1",
           lambda v: v >= 1),
    Option("qps_kprgp_alpha", "alpha_factor", float, 1.9, "alpha ||A|| (alpha in (0, 2/||A||))",
           "a value in (0, 2)", lambda v: 0 < v < 2),
    Option("qps_kprgp_gamma", "gamma", float, 1.0, "Gamma of the proportioning test (2.3)",
           "> 0", lambda v: v > 0),
    Option("qps_kprgp_variant", "kprgp_variant", str, "tuned",
           "paper: the paper's KPRGP (fixed alpha steps, ignores the four options below); "
           "tuned: the levers below", choices=KPRGP_VARIANTS),
    Option("qps_kprgp_split", "kprgp_split", str, "kprgp",
           "gradient splitting: kprgp (active blocks chopped) or mpgp (sliding ellipses free)",
           choices=SPLITS),
    Option("qps_kprgp_expansion", "kprgp_expansion", str, "std",
           "expansion: std (half step + free gradient step) or projcg (projected CG step)",
           choices=EXPANSIONS),
    Option("qps_kprgp_expansion_length", "kprgp_expansion_length", str, "fixed",
           "expansion step length: fixed alpha, opt (exact on the projected segment), "
           "optapprox (CG length), bb (Barzilai-Borwein)", choices=EXPANSION_LENGTHS),
    Option("qps_kprgp_proportioning_length", "kprgp_proportioning_length", str, "fixed",
           "proportioning step length: fixed, opt or bb", choices=PROPORTIONING_LENGTHS),
    Option("qps_smalsem_rho", "rho_factor", float, 1.1, "penalty rho / ||PFP||", "> 0",
           lambda v: v > 0),
    Option("qps_smalsem_M", "M_factor", float, 100.0, "initial M / ||PFP||", "> 0",
           lambda v: v > 0),
    Option("qps_smalsem_eta", "eta_factor", float, 0.1, "eta / s of the inner stopping test",
           "> 0", lambda v: v > 0),
    Option("qps_smalsem_beta", "beta", float, 2.0, "divisor beta of M", "> 1",
           lambda v: v > 1),
    Option("qps_smalsem_eta_decay", "eta_decay", float, 1.0,
           "eta_{k+1} = decay ||r^red_k|| (adaptive inner precision; 1 off: Dostál's plain "
           "SMALSE-M, measured 2.5-4x fewer F applications on the contact dual)",
           "a value in (0, 1]", lambda v: 0 < v <= 1),
    Option("qps_circular", "circular", bool, False,
           "solve in the circular variables of Remark 2.1"),
    Option("qps_monitor", "monitor", bool, False, "print one line per iteration on rank 0"),
    Option("qps_norm_its", "norm_its", int, 20, "most Lanczos steps for ||A||", ">= 1",
           lambda v: v >= 1),
)
"""The options of :class:`QPSolver`, read under its prefix; the one table behind
``set_from_options``, the validation and :func:`options_help`."""


def options_help(prefix: str = "") -> str:
    """The option table as text (for ``--help`` and ``-help`` of the studies)."""
    width = max(len(prefix) + len(o.name) for o in OPTIONS) + 2
    lines = [f"QP solver options (PETSc options database, prefix '{prefix}'):"]
    for o in OPTIONS:
        default = str(o.default).lower() if o.kind is bool else f"{o.default:g}" if o.kind in (
            float, int) else o.default
        lines.append(f"  -{prefix + o.name:<{width}} {o.help} (default {default})")
    return "\n".join(lines)


@dataclass(frozen=True)
class QPResult:
    """Result record of one solve.

    Attributes:
        reason: converged reason (positive converged, negative diverged).
        iterations: KPRGP iterations.
        outer_iterations: SMALSE-M outer iterations (0 for plain KPRGP).
        hessian_mults: applications of A (F for SMALSE-M) in the solve, incl. the final
            gradient check; ``hessian_mults_setup`` counts those of the norm estimate.
        n_cg, n_expansion, n_proportioning: steps of each type.
        norm_reduced_gradient: final ||r^red(x)|| (of the augmented Lagrangian for SMALSE-M),
            in the original variables also under ``qps_circular`` (the history is in the
            circular ones).
        norm_equality: final ||G x - e|| (0 without equality constraints).
        norm_b: ||b||.
        scale: s, the norm the relative tests are relative to (||P b̃|| or ||b||).
        violation: largest violation of Λ by x (round-off).
        wall_time: seconds spent in solve.
        history: tuple of (step type, ||r^red||) per KPRGP iteration.
        mu: final SMALSE-M multipliers ν of G x = e (replicated; ν = L⁻ᵀμ for the μ of the
            orthonormalised Ĝ = L⁻¹G), the warm start ``mu0``; or None.
    """

    reason: ConvergedReason
    iterations: int
    outer_iterations: int
    hessian_mults: int
    hessian_mults_setup: int
    n_cg: int
    n_expansion: int
    n_proportioning: int
    norm_reduced_gradient: float
    norm_equality: float
    norm_b: float
    scale: float
    violation: float
    wall_time: float
    history: tuple
    mu: np.ndarray | None

    @property
    def converged(self) -> bool:
        return self.reason > 0


class QPSolver:
    """KPRGP / SMALSE-M solver for a :class:`QPProblem`. Collective.

    Args:
        qp: the problem.
        prefix: options prefix (e.g. ``"dual_"`` reads ``-dual_qps_rtol``).
    """

    def __init__(self, qp: QPProblem, prefix: str = "") -> None:
        self.qp = qp
        self.prefix = prefix
        self.comm: MPI.Comm = qp.comm
        for opt in OPTIONS:
            setattr(self, opt.attr, opt.default)
        self._ready = False
        self._smalsem: SMALSEM | None = None
        self.norm_A: float | None = None

    # ------------------------------------------------------------------ options
    def set_from_options(self) -> None:
        """Read the options database under the prefix (every entry of :data:`OPTIONS`)."""
        opts = PETSc.Options(self.prefix)
        getters = {str: opts.getString, float: opts.getReal, int: opts.getInt,
                   bool: opts.getBool}
        for opt in OPTIONS:
            setattr(self, opt.attr, getters[opt.kind](opt.name, getattr(self, opt.attr)))
        self._ready = False

    def _validate(self) -> None:
        for opt in OPTIONS:
            value = getattr(self, opt.attr)
            if opt.choices is not None and value not in opt.choices:
                raise ValueError(f"{opt.name}: expected one of {opt.choices}, got {value!r}")
            if opt.valid is not None and not opt.valid(value):
                raise ValueError(f"{opt.name}: expected {opt.expected}, got {value!r}")
        if self.rtol == 0 and self.atol == 0:
            raise ValueError("qps_rtol, qps_atol: expected at least one positive tolerance")

    # ------------------------------------------------------------------ set-up
    def set_up(self) -> None:
        """Estimate ||A||, choose α (and ρ, M, η), build SMALSE-M if needed. Collective."""
        self._validate()
        self.counters_setup = Counters()
        self._transform = CircularTransform(self.qp) if self.circular else None
        qp = self._transform.problem if self._transform else self.qp
        self._work_qp = qp
        kind = self.type
        if kind == "auto":
            kind = "smalsem" if qp.eq is not None else "kprgp"
        if kind == "kprgp" and qp.eq is not None:
            raise ValueError("qps_type: kprgp cannot handle equality constraints, use smalsem")
        if kind == "smalsem" and qp.eq is None:
            raise ValueError("qps_type: smalsem needs equality constraints (Gt)")
        self.kind = kind
        self.kprgp_options = PAPER if self.kprgp_variant == "paper" else KPRGPOptions(
            self.kprgp_split, self.kprgp_expansion, self.kprgp_expansion_length,
            self.kprgp_proportioning_length)
        self.norm_b = vec_norm(self.qp.b)  # the original b: the scale of every reported test
        self.scale = self.norm_b  # SMALSE-M replaces it by ||P b̃|| (qps_rtol_norm projected)
        self.counters = Counters()
        self.counters_setup.hessian += check_symmetric(self.qp.A, self.qp.b)
        if kind == "kprgp":
            self.norm_A = self._norm_estimate(qp)
            self.alpha = self.alpha_factor / self.norm_A
            self._state = KPRGPState(qp.create_vec(), qp.create_vec())
        else:
            norm_pfp = self._norm_estimate(qp)
            self._norm_pfp = norm_pfp
            rho = self.rho_factor * norm_pfp
            self.norm_A = max(norm_pfp, rho)
            self.alpha = self.alpha_factor / self.norm_A
            params = SMALSEMParameters(
                rho=rho,
                M=self.M_factor * norm_pfp,
                eta=self.eta_factor,
                beta=self.beta,
                alpha=self.alpha,
                gamma=self.gamma,
                norm_A=norm_pfp,
                eta_decay=self.eta_decay,
                kprgp=self.kprgp_options,
            )
            self._smalsem = SMALSEM(
                qp,
                params,
                self.rtol,
                self.counters_setup,
                inner_monitor=self._inner_monitor if self.monitor else None,
                outer_monitor=self._outer_monitor if self.monitor else None,
                rtol_norm=self.rtol_norm,
            )
            self.scale = self._smalsem.scale
            if self._transform is not None and self.rtol_norm == "projected":
                self.scale = self._original_projected_scale()
            self._smalsem.initialise()
        if self._transform is not None:
            self._check_circular()
            # the α and ||A|| (||PAP||) of the original problem, for its own KKT test (only
            # their scale matters: 1 % is enough, a few A applications)
            self._norm_original = self._norm_estimate(self.qp, rtol=1e-2)
            self._alpha_original = self.alpha_factor / (
                self._norm_original * (1.0 if kind == "kprgp" else max(1.0, self.rho_factor))
            )
        self._ready = True
        logger.info("set up %s: ||A|| ~ %.4e, alpha = %.4e", kind, self.norm_A, self.alpha)

    def _original_projected_scale(self) -> float:
        """Under qps_circular: ||P b̃|| of the original problem (x_im = D y_im, b̃ = b - A x_im,
        P onto ker G), so that the tests in the original variables have the scale they would
        have without the transformation. One A application. Collective."""
        x_im = self.qp.create_vec()
        self._transform.to_original(self._smalsem.x_im, x_im)
        b_tilde, pb = projected_load(self.qp, x_im, self.counters_setup)
        scale = vec_norm(pb)
        for v in (x_im, b_tilde, pb):
            v.destroy()
        return scale if scale > 0 else self.norm_b

    def _check_circular(self) -> None:
        """Refuse qps_circular where its residual cannot reach the tolerance.

        D A D has up to κ(D)² times the condition number of A (κ(D) = max d / min d, at
        least the largest semi-axis ratio), and the residual in the original variables
        (r_x = D⁻¹ r_y) stagnates: measured on random QPs (cond 1e2, 360 variables, 2e4-6e4
        iterations) at 1.3e-11 ||b|| for κ(D) = 3.4e6 and 1.0e-7 ||b|| for κ(D) = 3.4e8, at
        most about ε κ(D) ||b||. Refused when the tolerance is below ROUNDOFF_SAFETY times
        that. Where it is not refused the transformation converges on those QPs, but with
        4-10x the Hessian multiplications of exact ellipses from eccentricity 10 on.
        Collective.
        """
        d = self._transform.D.getArray(readonly=True)
        d_max = self.comm.allreduce(float(np.max(d, initial=1.0)), op=MPI.MAX)
        d_min = self.comm.allreduce(float(np.min(d, initial=1.0)), op=MPI.MIN)
        ecc = self.comm.allreduce(self._transform.eccentricity, op=MPI.MAX)
        stagnation = np.finfo(float).eps * d_max / d_min
        if self._tolerance() < ROUNDOFF_SAFETY * stagnation * self.norm_b:
            raise ValueError(
                f"qps_circular: ellipses of eccentricity up to {ecc:.3g} give the circular "
                f"variables a scaling D with max d / min d = {d_max / d_min:.3g}; the residual "
                f"in the original variables then stagnates near {stagnation:.1e} ||b||, too "
                f"close to the tolerance {self._tolerance() / self.norm_b:.1e} ||b|| (margin "
                f"{ROUNDOFF_SAFETY:g} needed): use exact ellipses (qps_circular false) or a "
                f"looser qps_rtol"
            )

    def _norm_estimate(self, qp: QPProblem, rtol: float = 1e-4) -> float:
        """||A|| (KPRGP) or ||PAP|| (SMALSE-M, P onto ker G) of ``qp`` by Lanczos to the
        relative bound ``rtol``, counted in the set-up counter. Collective."""
        if self.kind == "kprgp":
            norm, its = estimate_norm(qp.A.mult, qp.b, self.norm_its, rtol)
            self.counters_setup.hessian += its
            return self._hessian_scale(norm, qp, "A")
        eq = qp.eq

        w = qp.create_vec()

        def pfp(x: PETSc.Vec, y: PETSc.Vec) -> None:
            eq.project(x, w)
            qp.A.mult(w, y)
            eq.project(y, y)

        norm, its = estimate_norm(pfp, qp.b, self.norm_its, rtol)
        w.destroy()
        self.counters_setup.hessian += its
        return self._hessian_scale(norm, qp, "P A P")

    def _original_kkt(self, y: np.ndarray, r_y: np.ndarray) -> tuple[float, float]:
        """Under qps_circular: (||r^red||, ||PAP|| ||Gx - e||) in the original variables.

        x = D y and r_x = D⁻¹ r_y (the gradient of q(D y) is D times that of q at x; for
        SMALSE-M r_y is the augmented Lagrangian's, and D⁻¹ r_y = A x - b + Gᵀν up to
        O(||Gx - e||)), reduced with the original sets and the α of the original problem:
        the test a solve without the transformation makes. Collective; no A application.
        """
        d = self._transform.D.getArray(readonly=True)
        x = d * y
        red = self.qp.sets.reduced_gradient(x, r_y / d, self._alpha_original)
        norm_eq = 0.0
        if self.qp.eq is not None:
            xv = self.qp.create_vec()
            xv.getArray()[:] = x
            norm_eq = self._norm_original * self.qp.eq.residual_norm(xv)
            xv.destroy()
        return global_norm(red, self.comm), norm_eq

    def _hessian_scale(self, norm: float, qp: QPProblem, what: str) -> float:
        """The scale ||A|| of α, ρ and M from the Lanczos estimate ``norm``.

        A negative estimate proves A is not PSD: refused. A zero one means A = 0 (PSD, q
        linear, any α > 0 admissible): ||b|| / extent(Λ) stands in, so that α ||b|| is the
        size of Λ and ||r^red|| <= rtol ||b|| means steps below about rtol times that size
        (1 if b or Λ has no scale).
        """
        if norm < 0:
            raise ValueError(
                f"A: expected a positive semidefinite operator, but the norm estimate met the "
                f"negative Rayleigh quotient xᵀ({what})x = {norm:.3e} (for ||x|| = 1)"
            )
        if norm > 0:
            return norm
        extent = self.comm.allreduce(qp.sets.extent(), op=MPI.MAX)
        scale = self.norm_b / extent if self.norm_b > 0 and extent > 0 else 1.0
        logger.warning("%s x = 0 for the Lanczos start vector: A = 0 taken, "
                       "||A|| replaced by %.3e (||b|| / extent of the sets)", what, scale)
        return scale

    # ------------------------------------------------------------------ monitors
    def _print(self, msg: str) -> None:
        PETSc.Sys.Print(msg, comm=self.comm)

    def _relative(self, norm_red: float, norm_eq: float) -> str:
        """The two residuals of the stopping test, relative to its scale s."""
        s = self.scale if self.scale > 0 else 1.0
        eq = f"  ||PFP|| ||Gx-e||/s {self._norm_pfp * norm_eq / s:.3e}" if self.kind == "smalsem" \
            else ""
        return f"||r_red||/s {norm_red / s:.3e}{eq}"

    def _inner_monitor(self, it: int, step: str, norm_red: float, norm_eq: float) -> None:
        self._print(f"  {it:5d} {step:>13s}  {self._relative(norm_red, norm_eq)}")

    def _outer_monitor(self, k: int, norm_red: float, norm_eq: float, M: float, its: int) -> None:
        self._print(f"SMALSE-M outer {k:4d}: {self._relative(norm_red, norm_eq)}  "
                    f"M/||PFP|| {M / self._norm_pfp:.3e}  inner its {its}")

    # ------------------------------------------------------------------ solve
    def _tolerance(self) -> float:
        return max(self.rtol * self.scale, self.atol)

    def solve(
        self,
        x: PETSc.Vec,
        x0: PETSc.Vec | None = None,
        mu0: np.ndarray | None = None,
        restart: bool = True,
    ) -> QPResult:
        """Solve, writing the solution into x. Collective; never raises on non-convergence.

        Args:
            x: output vector (layout of b).
            x0: starting point (warm start); projected onto Λ. Zero if None.
            mu0: SMALSE-M starting multipliers (warm start), replicated.
            restart: if False (SMALSE-M), continue from the solver's current state
                (iterate, multipliers, M) instead of x0/mu0.
        """
        if not self._ready:
            self.set_up()
        if x0 is not None:
            _check_finite_vec(x0, "x0")
        t0 = time.perf_counter()
        self.counters = Counters()
        if self.kind == "kprgp":
            reason, history = self._solve_kprgp(x0)
        else:
            reason, history = self._solve_smalsem(x0, mu0, restart)
        return self._finish(x, reason, history, time.perf_counter() - t0)

    def _to_work(self, x0: PETSc.Vec | None) -> PETSc.Vec | None:
        if x0 is None or self._transform is None:
            return x0
        y = x0.duplicate()
        self._transform.to_transformed(x0, y)
        return y

    def _solve_kprgp(self, x0: PETSc.Vec | None) -> tuple[ConvergedReason, list]:
        qp, st = self._work_qp, self._state
        x0 = self._to_work(x0)
        if x0 is None:
            st.x.set(0.0)
        else:
            x0.copy(st.x)
        st.r_valid = False
        st.history = []
        tol = self._tolerance()
        rel = self.rtol * self.scale >= self.atol

        def stop(norm_red: float, x: PETSc.Vec) -> ConvergedReason:
            if self._transform is not None:
                norm_red = self._original_kkt(
                    x.getArray(readonly=True), st.r.getArray(readonly=True)
                )[0]
            if norm_red <= tol:
                return ConvergedReason.CONVERGED_RTOL if rel else ConvergedReason.CONVERGED_ATOL
            return ConvergedReason.ITERATING

        def monitor(it: int, step: str, norm_red: float) -> None:
            self._inner_monitor(it, step, norm_red, 0.0)

        reason = kprgp(
            qp.A, qp.b, qp.sets, st, self.alpha, self.gamma, stop, self.max_it, self.counters,
            monitor if self.monitor else None, options=self.kprgp_options,
        )  # fmt: skip
        return reason, st.history

    def _solve_smalsem(
        self, x0: PETSc.Vec | None, mu0: np.ndarray | None, restart: bool
    ) -> tuple[ConvergedReason, list]:
        sm = self._smalsem
        self._bind_counters()
        if restart:
            sm.initialise(self._to_work(x0), mu0)
        sm.rtol = self._tolerance() / self.scale if self.scale > 0 else self.rtol
        sm.state.history = []
        reason = ConvergedReason.DIVERGED_ITS
        for _ in range(self.max_outer):
            left = self.max_it - self.counters.iterations
            if left <= 0:
                reason = ConvergedReason.DIVERGED_ITS
                break
            reason = self._original_reason(sm.step(left))
            if reason != ConvergedReason.ITERATING:
                break
        else:
            reason = ConvergedReason.DIVERGED_ITS
        return reason, sm.state.history

    def _original_reason(self, reason: ConvergedReason) -> ConvergedReason:
        """Under qps_circular, a SMALSE-M KKT test passed in the circular variables only
        becomes ITERATING, with the inner tolerance halved for the next outer steps."""
        if (reason == ConvergedReason.CONVERGED_RTOL and self._transform is not None
                and max(self._smalsem_original_kkt()) > self._tolerance()):
            self._smalsem.rtol *= 0.5
            return ConvergedReason.ITERATING
        return reason

    def _smalsem_original_kkt(self) -> tuple[float, float]:
        sm = self._smalsem
        y = sm.state.x.getArray(readonly=True) + sm.x_im.getArray(readonly=True)
        return self._original_kkt(y, sm.state.r.getArray(readonly=True))

    def _bind_counters(self) -> None:
        self._smalsem.counters = self.counters

    def step(self, x: PETSc.Vec | None = None) -> QPResult:
        """Exactly one SMALSE-M outer iteration from the current state (one-loop Coulomb).

        Call :meth:`solve` (or :meth:`initialise`) once first, or rely on the state left by
        set_up (x = 0, μ = 0). The returned result has the reason ITERATING (0) unless the
        KKT test passed or the inner solver failed. The iterate (original variables) is
        written into ``x`` when given.
        """
        if not self._ready:
            self.set_up()
        if self.kind != "smalsem":
            raise ValueError("qps_type: step() is only defined for smalsem")
        t0 = time.perf_counter()
        self.counters = Counters()
        self._bind_counters()
        self._smalsem.state.history = []
        reason = self._original_reason(self._smalsem.step(self.max_it))
        if x is None:
            x = self.qp.create_vec()
        return self._finish(x, reason, self._smalsem.state.history, time.perf_counter() - t0)

    def initialise(self, x0: PETSc.Vec | None = None, mu0: np.ndarray | None = None) -> None:
        """Reset the SMALSE-M state to x0, μ0 (for :meth:`step`)."""
        if not self._ready:
            self.set_up()
        if x0 is not None:
            _check_finite_vec(x0, "x0")
        self._smalsem.initialise(self._to_work(x0), mu0)

    def _finish(
        self, x: PETSc.Vec, reason: ConvergedReason, history: list, wall: float
    ) -> QPResult:
        qp = self._work_qp
        if self.kind == "kprgp":
            st = self._state
            out = st.x
            norm_eq, mu = 0.0, None
            norm_red = st.norm_red
            if self._transform is not None:
                norm_red = self._original_kkt(out.getArray(readonly=True),
                                              st.r.getArray(readonly=True))[0]
        else:
            sm = self._smalsem
            out = qp.create_vec()
            sm.solution(out)
            norm_eq = qp.eq.residual_norm(out)
            norm_red, mu = sm.norm_red, sm.multipliers()
            if self._transform is not None:
                norm_red = self._smalsem_original_kkt()[0]
            st = sm.state
        if self._transform is not None:
            self._transform.to_original(out, x)
        else:
            out.copy(x)
        violation = self.comm.allreduce(
            self.qp.sets.violation(x.getArray(readonly=True)), op=MPI.MAX
        )
        c = self.counters
        res = QPResult(
            reason=ConvergedReason(reason),
            iterations=c.iterations,
            outer_iterations=c.outer,
            hessian_mults=c.hessian,
            hessian_mults_setup=self.counters_setup.hessian,
            n_cg=c.cg,
            n_expansion=c.expansion,
            n_proportioning=c.proportioning,
            norm_reduced_gradient=float(norm_red),
            norm_equality=norm_eq,
            norm_b=float(self.norm_b),
            scale=float(self.scale),
            violation=float(violation),
            wall_time=wall,
            history=tuple(history),
            mu=mu,
        )
        if self.monitor:
            self._print(
                f"QPSolver {self.kind}: {res.reason.name} after {res.iterations} its "
                f"({res.outer_iterations} outer), {res.hessian_mults} Hessian mults, "
                f"{self._relative(norm_red, norm_eq)} (s = {self.rtol_norm} norm "
                f"{self.scale:.3e})"
            )
        del st
        return res

    def view(self) -> None:
        """Print the configuration on rank 0."""
        self._print(
            f"QPSolver (prefix '{self.prefix}'): type {self.type}, rtol {self.rtol:g}, "
            f"atol {self.atol:g}, max_it {self.max_it}, alpha*||A|| {self.alpha_factor:g}, "
            f"Gamma {self.gamma:g}, rho/||PFP|| {self.rho_factor:g}, M0/||PFP|| "
            f"{self.M_factor:g}, eta/s {self.eta_factor:g}, beta {self.beta:g}, "
            f"circular {self.circular}, rtol relative to the {self.rtol_norm} norm, "
            f"KPRGP {self.kprgp_variant}"
            + ("" if self.kprgp_variant == "paper" else
               f" (split {self.kprgp_split}, expansion {self.kprgp_expansion}, lengths "
               f"{self.kprgp_expansion_length}/{self.kprgp_proportioning_length})")
            + (f", ||A|| ~ {self.norm_A:.4e}" if self.norm_A is not None else "")
        )
