"""QP solver object in the style of PETSc's KSP / PermonQP's QPS.

Lifecycle: ``QPSolver(qp, prefix)`` → ``set_from_options()`` → ``set_up()`` → ``solve()`` →
``view()``. Options (all under ``-<prefix>``):

======================  ===========================================================  =======
option                  meaning                                                      default
======================  ===========================================================  =======
qps_type                ``kprgp`` or ``smalsem`` (``auto``: smalsem iff Gt given)      auto
qps_rtol                ||r^red|| <= rtol ||b||, ||A|| ||Gx - e|| <= rtol ||b||        1e-6
qps_atol                absolute floor of both tests                                  0
qps_max_it              total KPRGP iterations                                        10000
qps_max_outer           SMALSE-M outer iterations                                     1000
qps_kprgp_alpha         α ||A|| (α in (0, 2/||A||))                                    1.9
qps_kprgp_gamma         Γ of the proportioning test (2.3)                             1
qps_smalsem_rho         ρ / ||PFP||                                                   1.1
qps_smalsem_M           M₀ / ||PFP||                                                  100
qps_smalsem_eta         η / ||b||                                                     0.1
qps_smalsem_beta        divisor β of M                                                2
qps_smalsem_eta_decay   η_{k+1} = decay ||r^red_k|| (adaptive inner precision; 1 off)  0.1
qps_circular            solve in the circular variables of Remark 2.1                 false
qps_monitor             print one line per iteration on rank 0                        false
qps_norm_its            power iterations for ||A||                                    50
======================  ===========================================================  =======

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
from dataclasses import dataclass

import numpy as np

from orthofric.kprgp import ConvergedReason, Counters, KPRGPState, kprgp
from orthofric.qp import (
    CircularTransform,
    QPProblem,
    _check_finite_vec,
    check_symmetric,
    estimate_norm,
    global_norm,
    vec_norm,
)
from orthofric.smalsem import SMALSEM, SMALSEMParameters

logger = logging.getLogger(__name__)

TYPES = ("auto", "kprgp", "smalsem")

#: qps_circular is refused when the tolerance is below ROUNDOFF_SAFETY ε κ(D) ||b||.
ROUNDOFF_SAFETY = 10.0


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
        self.type = "auto"
        self.rtol, self.atol = 1e-6, 0.0
        self.max_it, self.max_outer = 10000, 1000
        self.alpha_factor, self.gamma = 1.9, 1.0
        self.rho_factor, self.M_factor, self.eta_factor, self.beta = 1.1, 100.0, 0.1, 2.0
        self.eta_decay = 0.1
        self.circular = False
        self.monitor = False
        self.norm_its = 50
        self._ready = False
        self._smalsem: SMALSEM | None = None
        self.norm_A: float | None = None

    # ------------------------------------------------------------------ options
    def set_from_options(self) -> None:
        """Read the options database under the prefix."""
        opts = PETSc.Options(self.prefix)
        self.type = opts.getString("qps_type", self.type)
        self.rtol = opts.getReal("qps_rtol", self.rtol)
        self.atol = opts.getReal("qps_atol", self.atol)
        self.max_it = opts.getInt("qps_max_it", self.max_it)
        self.max_outer = opts.getInt("qps_max_outer", self.max_outer)
        self.alpha_factor = opts.getReal("qps_kprgp_alpha", self.alpha_factor)
        self.gamma = opts.getReal("qps_kprgp_gamma", self.gamma)
        self.rho_factor = opts.getReal("qps_smalsem_rho", self.rho_factor)
        self.M_factor = opts.getReal("qps_smalsem_M", self.M_factor)
        self.eta_factor = opts.getReal("qps_smalsem_eta", self.eta_factor)
        self.beta = opts.getReal("qps_smalsem_beta", self.beta)
        self.eta_decay = opts.getReal("qps_smalsem_eta_decay", self.eta_decay)
        self.circular = opts.getBool("qps_circular", self.circular)
        self.monitor = opts.getBool("qps_monitor", self.monitor)
        self.norm_its = opts.getInt("qps_norm_its", self.norm_its)
        self._ready = False

    def _validate(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f"qps_type: expected one of {TYPES}, got {self.type!r}")
        checks = {
            "qps_rtol": self.rtol >= 0,
            "qps_atol": self.atol >= 0,
            "qps_max_it": self.max_it >= 0,
            "qps_max_outer": self.max_outer >= 1,
            "qps_kprgp_alpha": 0 < self.alpha_factor < 2,
            "qps_kprgp_gamma": self.gamma > 0,
            "qps_smalsem_rho": self.rho_factor > 0,
            "qps_smalsem_M": self.M_factor > 0,
            "qps_smalsem_eta": self.eta_factor > 0,
            "qps_smalsem_beta": self.beta > 1,
            "qps_smalsem_eta_decay": 0 < self.eta_decay <= 1,
            "qps_norm_its": self.norm_its >= 1,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"{name}: value out of range (see orthofric.solver docs)")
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
        self.norm_b = vec_norm(self.qp.b)  # the original b: the scale of every reported test
        if self._transform is not None:
            self._check_circular()
        self.counters = Counters()
        self.counters_setup.hessian += check_symmetric(self.qp.A, self.qp.b)
        if kind == "kprgp":
            self.norm_A = self._norm_estimate(qp)
            self.alpha = self.alpha_factor / self.norm_A
            self._state = KPRGPState(qp.create_vec(), qp.create_vec())
        else:
            norm_pfp = self._norm_estimate(qp)
            rho = self.rho_factor * norm_pfp
            self.norm_A = max(norm_pfp, rho)
            self.alpha = self.alpha_factor / self.norm_A
            params = SMALSEMParameters(
                rho=rho,
                M=self.M_factor * norm_pfp,
                eta=self.eta_factor * (vec_norm(qp.b) if self._transform else self.norm_b),
                beta=self.beta,
                alpha=self.alpha,
                gamma=self.gamma,
                norm_A=norm_pfp,
                eta_decay=self.eta_decay,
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
        if self._transform is not None:
            # the α and ||A|| (||PAP||) of the original problem, for its own KKT test (only
            # their scale matters: 1 % is enough, a few A applications)
            self._norm_original = self._norm_estimate(self.qp, rtol=1e-2)
            self._alpha_original = self.alpha_factor / (
                self._norm_original * (1.0 if kind == "kprgp" else max(1.0, self.rho_factor))
            )
        self._ready = True
        logger.info("set up %s: ||A|| ~ %.4e, alpha = %.4e", kind, self.norm_A, self.alpha)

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
        """||A|| (KPRGP) or ||PAP|| (SMALSE-M, P onto ker G) of ``qp`` by power iteration to
        ``rtol``, counted in the set-up counter. Collective."""
        if self.kind == "kprgp":
            norm, its = estimate_norm(qp.A.mult, qp.b, self.norm_its, rtol)
            self.counters_setup.hessian += its
            return self._hessian_scale(norm, qp, "A")
        eq = qp.eq

        def pfp(x: PETSc.Vec, y: PETSc.Vec) -> None:
            xa = x.getArray(readonly=True)
            w = x.duplicate()
            w.array[:] = xa - eq.Q(xa)
            qp.A.mult(w, y)
            ya = y.getArray(readonly=True)
            y.array[:] = ya - eq.Q(ya)
            w.destroy()

        norm, its = estimate_norm(pfp, qp.b, self.norm_its, rtol)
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
            norm_eq = self._norm_original * global_norm(self.qp.eq.G(x) - self.qp.eq.e)
        return global_norm(red, self.comm), norm_eq

    def _hessian_scale(self, norm: float, qp: QPProblem, what: str) -> float:
        """The scale ||A|| of α, ρ and M from the power-iteration estimate ``norm``.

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
        logger.warning("%s x = 0 for the power iteration's start: A = 0 taken, "
                       "||A|| replaced by %.3e (||b|| / extent of the sets)", what, scale)
        return scale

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
            monitor if self.monitor else None,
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
            norm_eq = global_norm(qp.eq.G(out.getArray(readonly=True)) - qp.eq.e)
            norm_red, mu = sm.norm_red, sm.mu.copy()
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
            f"circular {self.circular}"
            + (f", ||A|| ~ {self.norm_A:.4e}" if self.norm_A is not None else "")
        )
