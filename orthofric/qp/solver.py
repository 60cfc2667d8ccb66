"""QP solver object in the style of PETSc's KSP / PermonQP's QPS.

Lifecycle: ``QPSolver(qp, prefix)`` → ``set_from_options()`` → ``set_up()`` → ``solve()`` →
``view()``. The algorithm is a registered type (:data:`TYPES`, chosen by ``-qps_type``:
kprgp, spg, fista without equality constraints, smalsem with them; auto: smalsem iff Gt is
given), which has its own option table and its own set-up and solve; SMALSE-M owns its inner
solver (``-qps_smalsem_inner_qps_type``). Options (all under ``-<prefix>``) are the common
ones of :data:`OPTIONS` and the chosen types'; any other ``-<prefix>qps_*`` option is
refused by ``set_from_options``. :func:`options_help` prints them all with their defaults.

``solve`` never raises on non-convergence: the reason is in the returned :class:`QPResult`
(positive converged, negative diverged). Non-finite input is refused with ValueError, and so
is an A that the set-up finds non-symmetric or not positive semidefinite.

Under ``qps_circular`` the iterations run in the circular variables y = D⁻¹x, but the
stopping test and the reported residual are those of the original problem (x = D y), with
its own ||b|| and α: converged means the same with and without the transformation.

The set-up and every solve run with one OpenBLAS thread (``BLAS_THREADS.set(1)``; F's dense
kernels take their own count inside), whatever ran before: the thread count changes the
rounding of BLAS products and with it the iteration counts (issue 21's random QP went from 887
to 803 A when it was built with two threads, ``qp.testing.random_spd``).
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
import time
from dataclasses import dataclass

import numpy as np

from orthofric._blas import BLAS_THREADS
from orthofric.qp.firstorder import FISTAType, SPGType
from orthofric.qp.kprgp import ConvergedReason, Counters, KPRGPType
from orthofric.qp.preconditioning import Preconditioner
from orthofric.qp.problem import (
    QPProblem,
    _check_finite_vec,
    check_symmetric,
    estimate_norm,
    global_norm,
    vec_norm,
)
from orthofric.qp.registry import (
    TYPES,
    Option,
    QPType,
    owner_of,
    read_options,
    set_defaults,
    validate_options,
)
from orthofric.qp.smalsem import RTOL_NORMS, SMALSEMType
from orthofric.qp.transforms import CircularTransform

logger = logging.getLogger(__name__)

REGISTERED: tuple[type[QPType], ...] = (KPRGPType, SPGType, FISTAType, SMALSEMType)
"""The types of :data:`TYPES` (registered when their modules are imported, here)."""


#: qps_circular is refused when the tolerance is below ROUNDOFF_SAFETY ε κ(D) ||b||.
ROUNDOFF_SAFETY = 10.0


OPTIONS: tuple[Option, ...] = (
    Option("qps_type", "type", str, "auto",
           f"{', '.join(TYPES)} (auto: smalsem iff Gt given, else kprgp)",
           choices=("auto", *TYPES)),
    Option("qps_rtol", "rtol", float, 1e-6,
           "relative KKT tolerance: ||r^red|| <= rtol s, ||PFP|| ||Gx - e|| <= rtol s",
           ">= 0", lambda v: v >= 0),
    Option("qps_rtol_norm", "rtol_norm", str, "projected",
           "the scale s: projected = ||P b~|| after homogenisation, b = ||b|| (the paper's)",
           choices=RTOL_NORMS),
    Option("qps_atol", "atol", float, 0.0, "absolute floor of both tests", ">= 0",
           lambda v: v >= 0),
    Option("qps_max_it", "max_it", int, 10000, "total iterations (of the inner solver)",
           ">= 0", lambda v: v >= 0),
    Option("qps_circular", "circular", bool, False,
           "solve in the circular variables of Remark 2.1"),
    Option("qps_pc", "pc", str, "auto",
           "preconditioner applied in face (KPRGP's CG steps on the free set, projected onto "
           "ker G): none, one the problem offers (the TFETI dual: lumped, dirichlet), or auto "
           "(the problem's suggestion: the dual's lumped where few subdomains float)"),
    Option("qps_monitor", "monitor", bool, False, "print one line per iteration on rank 0"),
    Option("qps_norm_its", "norm_its", int, 20, "most Lanczos steps for ||A||", ">= 1",
           lambda v: v >= 1),
)
"""The options common to every type, read under the solver's prefix; each type's own are in
its ``OPTIONS`` (:data:`TYPES`)."""


def options_help(prefix: str = "") -> str:
    """The option tables as text, the common one and one per type (for ``--help`` and
    ``-help`` of the studies)."""
    groups = [("common to all types", OPTIONS)] + [
        (f"type {name}" + ("" if cls.equality else " (also SMALSE-M's inner solver)"),
         cls.OPTIONS) for name, cls in TYPES.items()]
    width = max(len(prefix) + len(o.name) for _, table in groups for o in table) + 2
    lines = [f"QP solver options (PETSc options database, prefix '{prefix}'):"]
    for title, table in groups:
        lines.append(f" {title}:")
        lines += [o.help_line(prefix, width) for o in table]
    return "\n".join(lines)


@dataclass(frozen=True)
class QPResult:
    """Result record of one solve.

    Attributes:
        reason: converged reason (positive converged, negative diverged).
        iterations: iterations of the (inner) solver.
        outer_iterations: SMALSE-M outer iterations (0 for plain KPRGP).
        hessian_multiplications: applications of A (F for SMALSE-M) in the solve, incl. the
            final gradient check; ``hessian_multiplications_setup`` counts those of the set-up
            (symmetry check, norm estimate, homogenisation).
        n_cg, n_expansion, n_proportioning, n_newton: steps of each type; n_newton_cg: the
            CG iterations of the Newton steps (one A each); n_expansion_rejected: projected
            expansions not kept (one A each, see ``kprgp._projected_expansion``).
        n_replacements: mixed precision (``QPProblem.A_fast``): gradients recomputed with A
            (one A each, in ``hessian_multiplications``; the other applications are A_fast's).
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
    hessian_multiplications: int
    hessian_multiplications_setup: int
    n_cg: int
    n_expansion: int
    n_proportioning: int
    n_newton: int
    n_newton_cg: int
    n_expansion_rejected: int
    norm_reduced_gradient: float
    norm_equality: float
    norm_b: float
    scale: float
    violation: float
    wall_time: float
    history: tuple
    mu: np.ndarray | None
    n_replacements: int = 0

    @property
    def converged(self) -> bool:
        return self.reason > 0


class QPSolver:
    """The QP solver object: the lifecycle and the common options; the algorithm is the
    chosen type's (:data:`TYPES`: KPRGP, SPG, FISTA without G x = e, SMALSE-M with it).
    Collective.

    Args:
        qp: the problem.
        prefix: options prefix (e.g. ``"dual_"`` reads ``-dual_qps_rtol``).

    Attributes:
        type: the ``qps_type`` option (``auto``: smalsem iff ``qp`` has Gt, else kprgp).
        impl: the chosen type's object, which holds that type's options (e.g.
            ``impl.gamma``, ``impl.beta``, ``impl.inner.split``).
    """

    def __init__(self, qp: QPProblem, prefix: str = "") -> None:
        self.qp = qp
        self.prefix = prefix
        self.comm: MPI.Comm = qp.comm
        set_defaults(self, OPTIONS)
        self._impls: dict[str, QPType] = {}
        self._ready = False
        self.norm_A: float | None = None
        self.norm_pfp: float | None = None
        """||PFP|| under SMALSE-M (the scale of the equality test), else None."""

    # ------------------------------------------------------------------ type
    @property
    def type_name(self) -> str:
        """The chosen type: ``type`` with auto resolved."""
        OPTIONS[0].check(self.type)
        if self.type == "auto":
            return "smalsem" if self.qp.eq is not None else "kprgp"
        return self.type

    @property
    def impl(self) -> QPType:
        """The chosen type's object (made with its defaults the first time it is chosen)."""
        name = self.type_name
        if name not in self._impls:
            self._impls[name] = TYPES[name]()
        return self._impls[name]

    # ------------------------------------------------------------------ options
    def set_from_options(self) -> None:
        """Read the common options and the chosen type's under the prefix; refuse any other
        ``-<prefix>qps_*`` option in the database (ValueError naming it and its type)."""
        opts = PETSc.Options(self.prefix)
        read_options(self, OPTIONS, opts)
        self.impl.set_from_options(opts)
        self._check_foreign_options()
        self._ready = False

    def _check_foreign_options(self) -> None:
        """Refuse an option under ``-<prefix>qps_`` that neither the common table nor the
        chosen type (with its inner solver) reads: it would be silently ignored."""
        known = {o.name for o in OPTIONS} | self.impl.option_names()
        mine = self.prefix + "qps_"
        for key in sorted(PETSc.Options().getAll()):
            name = key[len(self.prefix):]
            if not key.startswith(mine) or name in known:
                continue
            owner = owner_of(name)
            where = f"belongs to type {owner}" if owner else "is an unknown option"
            raise ValueError(f"option -{key} {where}; this solver is {self.impl.describe()}")

    def _validate(self) -> None:
        validate_options(self, OPTIONS)
        if self.rtol == 0 and self.atol == 0:
            raise ValueError("qps_rtol, qps_atol: expected at least one positive tolerance")
        impl = self.impl
        if self.pc not in ("auto", "none") and self.pc not in self.qp.preconditioners:
            offered = ["auto", "none", *self.qp.preconditioners]
            raise ValueError(f"qps_pc: expected one of {offered} (what this problem offers), "
                             f"got {self.pc!r}")
        inner = getattr(impl, "inner_type", impl.name)
        if self.pc not in ("auto", "none") and inner != "kprgp":
            raise ValueError(f"qps_pc: preconditioning in face needs the kprgp solver, got "
                             f"{inner} (qps_pc none for it)")
        if impl.equality and self.qp.eq is None:
            raise ValueError(f"qps_type: {impl.name} needs equality constraints (Gt)")
        if not impl.equality and self.qp.eq is not None:
            raise ValueError(f"qps_type: {impl.name} cannot handle equality constraints, use "
                             f"smalsem")
        impl.validate()

    # ------------------------------------------------------------------ set-up
    def set_up(self) -> None:
        """Check the options, estimate ||A||, let the type choose α (and ρ, M, η). Collective."""
        self._validate()
        BLAS_THREADS.set(1)  # the counts do not depend on the threads anything set before
        self.counters_setup = Counters()
        self.transform = CircularTransform(self.qp) if self.circular else None
        self.work_qp = self.transform.problem if self.transform else self.qp
        """The problem the type iterates on (the circular one under qps_circular)."""
        self.norm_b = vec_norm(self.qp.b)  # the original b: the scale of every reported test
        self.scale = self.norm_b  # SMALSE-M replaces it by ||P b̃|| (qps_rtol_norm projected)
        self.counters = Counters()
        self.counters_setup.hessian_multiplications += check_symmetric(self.qp.A, self.qp.b)
        self.norm_A = self.norm_pfp = None
        self.preconditioner = None
        """The in-face preconditioner's M⁻¹ (a Mat, built from ``qp.preconditioners[pc]``)."""
        if self.pc_kind != "none":
            self.preconditioner = self.qp.preconditioners[self.pc_kind]()
        self.impl.set_up(self)
        if self.transform is not None:
            self._check_circular()
            # the α and ||A|| (||PAP||) of the original problem, for its own KKT test (only
            # their scale matters: 1 % is enough, a few A applications)
            self._norm_original = self.norm_estimate(self.qp, rtol=1e-2)
            self._alpha_original = self.impl.alpha_factor / (
                self._norm_original * self.impl.norm_factor())
        self._ready = True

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
        d = self.transform.D.getArray(readonly=True)
        d_max = self.comm.allreduce(float(np.max(d, initial=1.0)), op=MPI.MAX)
        d_min = self.comm.allreduce(float(np.min(d, initial=1.0)), op=MPI.MIN)
        ecc = self.comm.allreduce(self.transform.eccentricity, op=MPI.MAX)
        stagnation = np.finfo(float).eps * d_max / d_min
        if self.tolerance() < ROUNDOFF_SAFETY * stagnation * self.norm_b:
            raise ValueError(
                f"qps_circular: ellipses of eccentricity up to {ecc:.3g} give the circular "
                f"variables a scaling D with max d / min d = {d_max / d_min:.3g}; the residual "
                f"in the original variables then stagnates near {stagnation:.1e} ||b||, too "
                f"close to the tolerance {self.tolerance() / self.norm_b:.1e} ||b|| (margin "
                f"{ROUNDOFF_SAFETY:g} needed): use exact ellipses (qps_circular false) or a "
                f"looser qps_rtol"
            )

    @property
    def pc_kind(self) -> str:
        """The preconditioner ``qps_pc`` resolves to: "auto" takes the problem's
        ``default_preconditioner`` where the inner solver is KPRGP (the only one that applies
        it), "none" elsewhere."""
        if self.pc != "auto":
            return self.pc
        inner = getattr(self.impl, "inner_type", self.impl.name)
        return self.qp.default_preconditioner if inner == "kprgp" else "none"

    def in_face(self, eq=None, rho: float = 1.0) -> Preconditioner | None:
        """The map KPRGP applies in face (``qp.preconditioning``): M⁻¹ in the iterated
        variables, projected with ``eq`` and ρ (SMALSE-M); None without ``qps_pc``."""
        if self.preconditioner is None:
            return None
        D = self.transform.D if self.transform is not None else None
        return Preconditioner(self.preconditioner, D, eq, rho)

    def norm_estimate(self, qp: QPProblem, rtol: float = 1e-4) -> float:
        """||A|| (KPRGP) or ||PAP|| (SMALSE-M, P onto ker G) of ``qp`` by Lanczos to the
        relative bound ``rtol``, counted in the set-up counter; ||PAP|| by ``A_fast`` where the
        problem has it (mixed precision). Collective."""
        if not self.impl.equality:
            norm, its = estimate_norm(qp.A.mult, qp.b, self.norm_its, rtol)
            self.counters_setup.hessian_multiplications += its
            return self._hessian_scale(norm, qp, "A")
        eq = qp.eq
        # mixed precision: A_fast, whose float32 rounding (~1e-7 relative) is far below rtol
        # and the bound's margin (α = 1.9 / estimate): 20 cheaper applications
        A = qp.A if qp.A_fast is None else qp.A_fast
        w = qp.create_vec()

        def pfp(x: PETSc.Vec, y: PETSc.Vec) -> None:
            eq.project(x, w)
            A.mult(w, y)
            eq.project(y, y)

        norm, its = estimate_norm(pfp, qp.b, self.norm_its, rtol)
        w.destroy()
        self.counters_setup.hessian_multiplications += its
        return self._hessian_scale(norm, qp, "P A P")

    def original_kkt(self, y: np.ndarray, r_y: np.ndarray) -> tuple[float, float]:
        """Under qps_circular: (||r^red||, ||PAP|| ||Gx - e||) in the original variables.

        x = D y and r_x = D⁻¹ r_y (the gradient of q(D y) is D times that of q at x; for
        SMALSE-M r_y is the augmented Lagrangian's, and D⁻¹ r_y = A x - b + Gᵀν up to
        O(||Gx - e||)), reduced with the original sets and the α of the original problem:
        the test a solve without the transformation makes. Collective; no A application.
        """
        d = self.transform.D.getArray(readonly=True)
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
    def print(self, msg: str) -> None:
        PETSc.Sys.Print(msg, comm=self.comm)

    def relative(self, norm_red: float, norm_eq: float) -> str:
        """The two residuals of the stopping test, relative to its scale s."""
        s = self.scale if self.scale > 0 else 1.0
        eq = "" if self.norm_pfp is None else \
            f"  ||PFP|| ||Gx-e||/s {self.norm_pfp * norm_eq / s:.3e}"
        return f"||r_red||/s {norm_red / s:.3e}{eq}"

    def inner_monitor(self, it: int, step: str, norm_red: float, norm_eq: float) -> None:
        """One line per iteration (qps_monitor)."""
        self.print(f"  {it:5d} {step:>13s}  {self.relative(norm_red, norm_eq)}")

    # ------------------------------------------------------------------ solve
    def tolerance(self) -> float:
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
        BLAS_THREADS.set(1)
        t0 = time.perf_counter()
        self.counters = Counters()
        reason, history = self.impl.solve(self, x0, mu0, restart)
        return self._finish(x, reason, history, time.perf_counter() - t0)

    def to_work(self, x0: PETSc.Vec | None) -> PETSc.Vec | None:
        if x0 is None or self.transform is None:
            return x0
        y = x0.duplicate()
        self.transform.to_transformed(x0, y)
        return y

    def step(self, x: PETSc.Vec | None = None) -> QPResult:
        """Exactly one SMALSE-M outer iteration from the current state (one-loop Coulomb).

        Call :meth:`solve` (or :meth:`initialise`) once first, or rely on the state left by
        set_up (x = 0, μ = 0). The returned result has the reason ITERATING (0) unless the
        KKT test passed or the inner solver failed. The iterate (original variables) is
        written into ``x`` when given.
        """
        if not self._ready:
            self.set_up()
        self._require_equality("step()")
        BLAS_THREADS.set(1)
        t0 = time.perf_counter()
        self.counters = Counters()
        reason, history = self.impl.step(self)
        if x is None:
            x = self.qp.create_vec()
        return self._finish(x, reason, history, time.perf_counter() - t0)

    def initialise(self, x0: PETSc.Vec | None = None, mu0: np.ndarray | None = None) -> None:
        """Reset the SMALSE-M state to x0, μ0 (for :meth:`step`)."""
        if not self._ready:
            self.set_up()
        self._require_equality("initialise()")
        if x0 is not None:
            _check_finite_vec(x0, "x0")
        self.impl.initialise(self, x0, mu0)

    def _require_equality(self, what: str) -> None:
        if not self.impl.equality:
            raise ValueError(f"qps_type: {what} is only defined for smalsem, not "
                             f"{self.impl.name}")

    def set_radius_changed(self) -> None:
        """Note that the radii of Λ changed (the kept gradient stays valid; the iterate is
        re-projected at the next solve)."""
        self.impl.set_radius_changed()

    def _finish(
        self, x: PETSc.Vec, reason: ConvergedReason, history: list, wall: float
    ) -> QPResult:
        out, norm_red, norm_eq, mu = self.impl.solution(self)
        if self.transform is not None:
            self.transform.to_original(out, x)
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
            hessian_multiplications=c.hessian_multiplications,
            hessian_multiplications_setup=self.counters_setup.hessian_multiplications,
            n_cg=c.cg,
            n_expansion=c.expansion,
            n_proportioning=c.proportioning,
            n_newton=c.newton,
            n_newton_cg=c.newton_cg,
            n_expansion_rejected=c.expansion_rejected,
            norm_reduced_gradient=float(norm_red),
            norm_equality=norm_eq,
            norm_b=float(self.norm_b),
            scale=float(self.scale),
            violation=float(violation),
            wall_time=wall,
            history=tuple(history),
            mu=mu,
            n_replacements=c.replacements,
        )
        if self.monitor:
            self.print(
                f"QPSolver {self.impl.describe()}: {res.reason.name} after {res.iterations} its "
                f"({res.outer_iterations} outer), {res.hessian_multiplications} Hessian mults, "
                f"{self.relative(norm_red, norm_eq)} (s = {self.rtol_norm} norm "
                f"{self.scale:.3e})"
            )
        return res

    def view(self) -> None:
        """Print the configuration on rank 0."""
        self.print(
            f"QPSolver (prefix '{self.prefix}'): type {self.type} = {self.impl.describe()}, "
            f"rtol {self.rtol:g}, atol {self.atol:g}, max_it {self.max_it}, circular "
            f"{self.circular}, pc {self.pc_kind}{' (auto)' if self.pc == 'auto' else ''}, "
            f"rtol relative to the {self.rtol_norm} norm, "
            f"{self.impl.view()}"
            + (f", ||A|| ~ {self.norm_A:.4e}" if self.norm_A is not None else "")
        )
