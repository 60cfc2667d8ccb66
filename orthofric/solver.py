"""QP solver object in the style of PETSc's KSP / PermonQP's QPS.

Lifecycle: ``QPSolver(qp, prefix)`` → ``set_from_options()`` → ``set_up()`` → ``solve()`` →
``view()``. Options (all under ``-<prefix>``) are the entries of :data:`OPTIONS`;
:func:`options_help` prints them with their defaults.

``solve`` never raises on non-convergence: the reason is in the returned :class:`QPResult`
(positive converged, negative diverged). Non-finite input is refused with ValueError.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from orthofric.kprgp import (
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
from orthofric.qp import CircularTransform, QPProblem, _check_finite_vec, estimate_norm
from orthofric.smalsem import SMALSEM, SMALSEMParameters

logger = logging.getLogger(__name__)

TYPES = ("auto", "kprgp", "smalsem")
KPRGP_VARIANTS = ("paper", "tuned")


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
           "relative KKT tolerance: ||r^red|| <= rtol ||b||, ||A|| ||Gx - e|| <= rtol ||b||",
           ">= 0", lambda v: v >= 0),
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
    Option("qps_smalsem_eta", "eta_factor", float, 0.1, "eta / ||b|| of the inner stopping test",
           "> 0", lambda v: v > 0),
    Option("qps_smalsem_beta", "beta", float, 2.0, "divisor beta of M", "> 1",
           lambda v: v > 1),
    Option("qps_smalsem_eta_decay", "eta_decay", float, 0.1,
           "eta_{k+1} = decay ||r^red_k|| (adaptive inner precision; 1 off)",
           "a value in (0, 1]", lambda v: 0 < v <= 1),
    Option("qps_circular", "circular", bool, False,
           "solve in the circular variables of Remark 2.1"),
    Option("qps_monitor", "monitor", bool, False, "print one line per iteration on rank 0"),
    Option("qps_norm_its", "norm_its", int, 50, "power iterations for ||A||", ">= 1",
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
        norm_reduced_gradient: final ||r^red(x)|| (of the augmented Lagrangian for SMALSE-M).
        norm_equality: final ||G x - e|| (0 without equality constraints).
        norm_b: ||b||, the scale of the relative tests.
        violation: largest violation of Λ by x (round-off).
        wall_time: seconds spent in solve.
        history: tuple of (step type, ||r^red||) per KPRGP iteration.
        mu: final SMALSE-M multipliers (orthonormalised Ĝ), or None.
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
        self.norm_b = qp.b.norm()
        self.counters = Counters()
        if kind == "kprgp":
            self.norm_A, its = estimate_norm(qp.A.mult, qp.b, self.norm_its)
            self.alpha = self.alpha_factor / self.norm_A
            self.counters_setup.hessian += its
            self._state = KPRGPState(qp.create_vec(), qp.create_vec())
        else:
            eq = qp.eq

            def pfp(x: PETSc.Vec, y: PETSc.Vec) -> None:
                xa = x.getArray(readonly=True)
                w = x.duplicate()
                w.array[:] = xa - eq.Q(xa)
                qp.A.mult(w, y)
                ya = y.getArray(readonly=True)
                y.array[:] = ya - eq.Q(ya)
                w.destroy()

            norm_pfp, its = estimate_norm(pfp, qp.b, self.norm_its)
            self.counters_setup.hessian += its
            rho = self.rho_factor * norm_pfp
            self.norm_A = max(norm_pfp, rho)
            self.alpha = self.alpha_factor / self.norm_A
            params = SMALSEMParameters(
                rho=rho,
                M=self.M_factor * norm_pfp,
                eta=self.eta_factor * self.norm_b,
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
            )
            self._smalsem.initialise()
        self._ready = True
        logger.info("set up %s: ||A|| ~ %.4e, alpha = %.4e", kind, self.norm_A, self.alpha)

    # ------------------------------------------------------------------ monitors
    def _print(self, msg: str) -> None:
        PETSc.Sys.Print(msg, comm=self.comm)

    def _inner_monitor(self, it: int, step: str, norm_red: float, norm_eq: float) -> None:
        self._print(f"  {it:5d} {step:>13s}  ||r_red|| {norm_red:.6e}  ||Gx-e|| {norm_eq:.6e}")

    def _outer_monitor(self, k: int, norm_red: float, norm_eq: float, M: float, its: int) -> None:
        self._print(
            f"SMALSE-M outer {k:4d}: ||r_red|| {norm_red:.6e}  ||Gx-e|| {norm_eq:.6e}  "
            f"M {M:.3e}  inner its {its}"
        )

    # ------------------------------------------------------------------ solve
    def _tolerance(self) -> float:
        return max(self.rtol * self.norm_b, self.atol)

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
        rel = self.rtol * self.norm_b >= self.atol

        def stop(norm_red: float, x: PETSc.Vec) -> ConvergedReason:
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
        sm.rtol = self._tolerance() / self.norm_b if self.norm_b > 0 else self.rtol
        sm.state.history = []
        reason = ConvergedReason.DIVERGED_ITS
        for _ in range(self.max_outer):
            left = self.max_it - self.counters.iterations
            if left <= 0:
                reason = ConvergedReason.DIVERGED_ITS
                break
            reason = sm.step(left)
            if reason != ConvergedReason.ITERATING:
                break
        else:
            reason = ConvergedReason.DIVERGED_ITS
        return reason, sm.state.history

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
        reason = self._smalsem.step(self.max_it)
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
        else:
            sm = self._smalsem
            out = qp.create_vec()
            sm.solution(out)
            norm_eq = float(np.linalg.norm(qp.eq.G(out.getArray(readonly=True)) - qp.eq.e))
            norm_red, mu = sm.norm_red, sm.mu.copy()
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
            violation=float(violation),
            wall_time=wall,
            history=tuple(history),
            mu=mu,
        )
        if self.monitor:
            self._print(
                f"QPSolver {self.kind}: {res.reason.name} after {res.iterations} its "
                f"({res.outer_iterations} outer), {res.hessian_mults} Hessian mults, "
                f"||r_red|| {norm_red:.3e}, ||Gx-e|| {norm_eq:.3e}"
            )
        del st
        return res

    def view(self) -> None:
        """Print the configuration on rank 0."""
        self._print(
            f"QPSolver (prefix '{self.prefix}'): type {self.type}, rtol {self.rtol:g}, "
            f"atol {self.atol:g}, max_it {self.max_it}, alpha*||A|| {self.alpha_factor:g}, "
            f"Gamma {self.gamma:g}, rho/||PFP|| {self.rho_factor:g}, M0/||PFP|| "
            f"{self.M_factor:g}, eta/||b|| {self.eta_factor:g}, beta {self.beta:g}, "
            f"circular {self.circular}, KPRGP {self.kprgp_variant}"
            + ("" if self.kprgp_variant == "paper" else
               f" (split {self.kprgp_split}, expansion {self.kprgp_expansion}, lengths "
               f"{self.kprgp_expansion_length}/{self.kprgp_proportioning_length})")
            + (f", ||A|| ~ {self.norm_A:.4e}" if self.norm_A is not None else "")
        )
