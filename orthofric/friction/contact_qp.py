"""Tresca and orthotropic Coulomb friction on the TFETI dual.

The contact dual of :class:`orthofric.feti.dual.DualProblem` is a QP with λ_ν ≥ 0 and, at every
contact pair r, the friction set ‖F_r⁻¹ λ_t^r‖ ≤ s_r of radius s_r = ω_r g_r (Tresca with slip
bound g). Each problem gets only the sets it needs:

- frictionless: bounds only (the dual has no tangential multipliers at all);
- isotropic (F1 = F2): discs ‖λ_t‖ ≤ F s, closed-form projection (2.4);
- orthotropic: exact ellipses with semi-axis factors (F1, F2) and radius s, or, with
  ``constraints="circle"``, the circular transformation of Remark 2.1 (solver option).

Coulomb friction is the fixed point of the successive approximations (3.2), g⁰ = 0,
g^{k+1} = λ_ν(g^k). With nodal multipliers ω_r g_r^{k+1} = λ_ν,r^k, so the radii are simply the
current normal multipliers and the cubature weights cancel. Two variants:

- ``exact``: each Tresca problem is solved by SMALSE-M to its tolerance, warm started from the
  previous λ and μ; stops when ‖λ_ν^{k} - s^{k}‖ ≤ rtol ‖λ_ν^{k}‖ (s^k the radii used).
- ``inexact`` (the paper's Remark 3.4): one SMALSE-M outer iteration per update of the radii,
  so both loops are one loop; stops when SMALSE-M's KKT test and the slip test both pass.

The SMALSE-M set-up (norm estimate, projector, factorisations of the dual) is done once per
problem, not per fixed-point step.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import functools
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from orthofric.feti.preconditioner import PRECONDITIONERS, DualPreconditioner
from orthofric.friction.fixed_point import bound_factor, contraction_factor, coulomb_fixed_point
from orthofric.friction.law import FrictionLaw
from orthofric.qp.kprgp import ConvergedReason
from orthofric.qp.problem import QPProblem
from orthofric.qp.sets import ACTIVE_RTOL, BoundSet, CircleSet, EllipseSet
from orthofric.qp.solver import QPResult, QPSolver

log = logging.getLogger(__name__)


CONSTRAINTS = ("ellipse", "circle")


VARIANTS = ("exact", "inexact")


STEP_TYPES = ("cg", "expansion", "proportioning", "newton", "newton_cg", "expansion_rejected")
"""KPRGP step types counted in :attr:`FrictionResult.step_types`."""


ADAPTIVE_FACTOR = 0.03
"""Exact variant: step k is solved to max(qps_rtol, ADAPTIVE_FACTOR · slip change of step k-1)."""


ADAPTIVE_MAX_RTOL = 1e-2
"""...and never looser than this (the first step, whose slip change is 1 by definition)."""


CONTRACTION_TEST = True
"""Exact variant, adaptive: the slip test on the fixed point's error bound, and a step
predicted to pass it solved to the final tolerance at once (``solve_coulomb``; False: the
plain test on the change). Punch 109 -> 98 F, punch n = 8 180 -> 174; Table 1 level 1
Example 4 circular 113 -> 124 (BENCHMARKS.md)."""


ADAPTIVE_MAX_TIGHTEN = 0.1
"""...and never tighter than this times the tolerance of step k-1: the slip change of a loose
solve is only known to about its tolerance, and a change that fell by more than the
contraction (the two beams' case c at step 4: 4e-4 after 1e-2, then 1e-3) asked for a final
tolerance at a slip bound still far from the fixed point. Level 1 config A b/c/d
102/111/134 -> 99/101/122 F, config B c 144 -> 139; level 2 Example 2 145 -> 166
(BENCHMARKS.md)."""


@dataclass(frozen=True)
class FrictionResult:
    """Outcome of a Tresca or Coulomb solve on the dual.

    Attributes:
        converged: True when the last QP solve and the fixed-point test both passed.
        reason: a short text: the converged reason, or why it stopped.
        steps: updates of the slip bound (1 for Tresca and frictionless problems).
        outer_iterations: SMALSE-M outer iterations over all steps.
        iterations: KPRGP iterations over all steps.
        hessian_multiplications: applications of F over all steps (Table 1's unit), without
            the set-up's norm estimate.
        hessian_multiplications_setup: applications of F in the set-up (norm estimate).
        slip_change: last relative change ‖λ_ν - s‖ / ‖λ_ν‖ of the fixed point.
        last: the last QP result (KKT residuals).
        step_types: KPRGP steps of each type over all steps (STEP_TYPES: ``"cg"``,
            ``"expansion"``, ``"proportioning"``, ``"newton"``, the Newton steps' CG
            iterations ``"newton_cg"`` and the projected expansions not kept
            ``"expansion_rejected"``, one F each) -> count.
        history: per QP solve (step, outer its, Hessian mults, ‖r_red‖, ‖Gλ-e‖, slip change);
            a step has two entries where its loose solve was continued to the final tolerance.
        wall_time: seconds.
        replacements: mixed precision: gradients recomputed with the float64 F over all
            steps (``QPResult.n_replacements``; 0 in double precision).
    """

    converged: bool
    reason: str
    steps: int
    outer_iterations: int
    iterations: int
    hessian_multiplications: int
    hessian_multiplications_setup: int
    slip_change: float
    last: QPResult
    history: tuple = field(default=())
    wall_time: float = 0.0
    step_types: dict = field(default_factory=dict)
    replacements: int = 0



class _Counts:
    """The work of the QP solves of one friction solve: sums and per-solve history
    (:attr:`FrictionResult.history`)."""

    def __init__(self) -> None:
        self.outer = self.iterations = self.hessian = self.replacements = 0
        self.types = dict.fromkeys(STEP_TYPES, 0)
        self.history: list[tuple] = []

    def add(self, step: int, res: QPResult, change: float) -> None:
        """Count one QP solve of fixed-point step ``step`` with slip change ``change``."""
        self.outer += res.outer_iterations
        self.iterations += res.iterations
        self.hessian += res.hessian_multiplications
        self.replacements += res.n_replacements
        for k in STEP_TYPES:
            self.types[k] += getattr(res, f"n_{k}")
        self.history.append((step, res.outer_iterations, res.hessian_multiplications,
                             res.norm_reduced_gradient, res.norm_equality, change))


STOPPING = ("error", "paper")


QP_RTOL_PER_ERROR = 0.1
"""KKT tolerance per unit of target error (stopping "error"), calibrated with
studies/calibrate_stopping.py: a KKT residual ||r^red|| <= τ ||P b̃|| alone gave errors in u of
up to 30 τ (level 1, configuration B, frictionless); with 0.1 the 113 runs of BENCHMARKS.md
(levels 1, 2, 4; A and B; cases a-d; both variants) stayed at err_u <= 6.5 rtol."""


@dataclass(frozen=True)
class Tolerances:
    """The stopping tests of one contact solve, derived from one user tolerance.

    Attributes:
        qp_rtol: SMALSE-M's relative KKT tolerance (``qps_rtol``).
        rtol_norm: what it is relative to (``qps_rtol_norm``: ``projected`` or ``b``).
        fixed_point: tolerance of the slip test ||λ_ν - s|| <= fixed_point ||λ_ν||.
        adaptive: exact variant: early Tresca solves to a tolerance tied to the slip change,
            and the slip test on the fixed point's error bound (``solve_coulomb``).
    """

    qp_rtol: float
    rtol_norm: str
    fixed_point: float
    adaptive: bool


def tolerances(rtol: float, variant: str = "exact", frictionless: bool = False,
               stopping: str = "error") -> Tolerances:
    """The stopping tests that make ``rtol`` mean what ``stopping`` says.

    - ``"error"`` (default): rtol is the target relative error in u (max over nodes of
      ||u - u*|| / max ||u*||); KKT tests relative to ||P b̃|| at QP_RTOL_PER_ERROR · rtol, the
      slip test at rtol, adaptive inner tolerances.
    - ``"paper"``: the paper's test, KKT relative to ||d|| at rtol (exact variant: 0.1 rtol,
      tighter than its slip test), no adaptive tolerances; for Table 1 like for like. Its
      error in u can be 10-3000 rtol (BENCHMARKS.md).
    """
    if stopping not in STOPPING:
        raise ValueError(f"stopping: expected one of {STOPPING}, got {stopping!r}")
    if not (np.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"rtol: expected a tolerance in (0, 1), got {rtol!r}")
    if stopping == "error":
        return Tolerances(QP_RTOL_PER_ERROR * rtol, "projected", rtol, True)
    qp = 0.1 * rtol if (variant == "exact" and not frictionless) else rtol
    return Tolerances(qp, "b", rtol, False)


STICK_MARGIN = 1e-3
"""Relative distance inside the friction ellipse below which a pair counts as sticking for the
recovery (pairs on the ellipse to the solver tolerance slip)."""


def _predicted_final(changes: list[float], rtol: float) -> bool:
    """Whether the next fixed-point step is expected to pass the slip test on the error bound
    (``coulomb_fixed_point``'s ``contraction``): its change ρ · the last, times ρ/(1 - ρ)."""
    rho = contraction_factor(changes)
    return rho is not None and rho < 0.5 and rho * changes[-1] * bound_factor(rho) <= rtol


class ContactQP:
    """The dual contact QP of one set of contact rows and one friction case, with settable radii.

    Collective.

    Args:
        dual: the TFETI dual (its tangential rows must match the case).
        case: friction coefficients and axes.
        constraints: ``"ellipse"`` (exact) or ``"circle"`` (Remark 2.1) for orthotropic cases;
            isotropic cases always use discs, frictionless cases no cone at all.
        prefix: PETSc options prefix of the QP solver.
        qp_rtol: relative KKT tolerance of SMALSE-M unless ``-<prefix>qps_rtol`` is given.
        rtol_norm: what it is relative to unless ``-<prefix>qps_rtol_norm`` is given.
    """

    def __init__(self, dual, case: FrictionLaw, constraints: str = "ellipse",
                 prefix: str = "", qp_rtol: float | None = None,
                 rtol_norm: str | None = None) -> None:
        if constraints not in CONSTRAINTS:
            raise ValueError(f"constraints must be one of {CONSTRAINTS}, got {constraints!r}")
        if case.frictionless != (dual.tangent_idx is None):
            raise ValueError("case: the dual's tangential rows do not match the friction case "
                             f"{case.name!r} (build the dual with its ContactRows)")
        self.dual, self.case = dual, case
        self.comm: MPI.Comm = dual.comm
        m = len(dual.normal_idx)
        self.friction = (np.tile([case.f1, case.f2], (m, 1)) if dual.contact_friction is None
                         else dual.contact_friction)
        """(m_local, 2) (F1, F2) of the local pairs (the case's, or the contact rows' per pair)."""
        if not case.frictionless and np.any(self.friction <= 0):
            raise ValueError("friction: expected positive coefficients at every contact pair")
        isotropic = self.comm.allreduce(bool(np.all(self.friction[:, 0] == self.friction[:, 1])),
                                        op=MPI.LAND)
        blocks: list = [BoundSet(dual.normal_idx, 0.0)]
        self.cone: EllipseSet | None = None
        if case.frictionless:
            self.kind = "none"
        elif isotropic:
            self.kind = "circle"
            self.cone = CircleSet(dual.tangent_idx[:, 0], dual.tangent_idx[:, 1], 0.0)
        else:
            self.kind = constraints
            self.cone = EllipseSet(dual.tangent_idx[:, 0], dual.tangent_idx[:, 1],
                                   self.friction[:, 0], self.friction[:, 1], 0.0)
        self._isotropic = isotropic
        blocks += [self.cone] if self.cone is not None else []
        self.qp = QPProblem(dual.F, dual.d, blocks, coarse=dual.coarse,
                            preconditioners={k: functools.partial(self._preconditioner, k)
                                             for k in PRECONDITIONERS},
                            A_fast=getattr(dual, "F_single", None),  # precision "mixed"
                            default_preconditioner=dual.suggested_preconditioner)
        self.preconditioner: DualPreconditioner | None = None
        """The dual's M⁻¹ the solver asked for (``-qps_pc``), built at its set-up."""
        self.solver = QPSolver(self.qp, prefix)
        self.solver.set_from_options()
        if qp_rtol is not None and not PETSc.Options(prefix).hasName("qps_rtol"):
            self.solver.rtol = qp_rtol
        if rtol_norm is not None and not PETSc.Options(prefix).hasName("qps_rtol_norm"):
            self.solver.rtol_norm = rtol_norm
        if self.kind == "circle" and not isotropic:
            self.solver.circular = True
        self._set_up = False

    def _preconditioner(self, kind: str) -> PETSc.Mat:
        """The dual's M⁻¹ of ``kind`` (built once; the solver applies it in face)."""
        if self.preconditioner is None or self.preconditioner.kind != kind:
            self.preconditioner = DualPreconditioner(self.dual, kind)
        return self.preconditioner.mat

    def preconditioner_report(self) -> dict:
        """``-qps_pc`` and, if any, the applications of its M⁻¹ and its set-up time (for
        summary.json)."""
        pc, option = self.preconditioner, self.solver.pc
        if self.solver.pc_kind == "none" or pc is None:
            return dict(kind="none", option=option)
        return dict(kind=pc.kind, option=option, applications=pc.count,
                    setup_s=round(pc.setup_time, 3))

    @property
    def m_local(self) -> int:
        """Contact pairs owned by this rank."""
        return len(self.dual.normal_idx)

    def set_slip(self, s: np.ndarray) -> None:
        """Set the nodal slip bounds s_r = ω_r g_r ≥ 0 of the local pairs (radius of the sets)."""
        if self.cone is None:
            return
        s = np.asarray(s, dtype=float)
        if s.shape != (self.m_local,) or not np.all(np.isfinite(s)) or np.any(s < 0):
            raise ValueError(f"slip bounds: expected {self.m_local} finite values >= 0")
        self.cone.set_radius(self.friction[:, 0] * s if self.kind == "circle" and self._isotropic
                             else s)
        self.solver.set_radius_changed()

    def carry_sliding(self, lam: PETSc.Vec, s_old: np.ndarray, s_new: np.ndarray) -> None:
        """Warm start for new slip bounds: the pairs that slide on the old friction ellipse
        (‖F⁻¹λ_t‖ ≥ (1 - STICK_MARGIN) s_old, s_old > 0) are scaled onto the new one,
        λ_t ← λ_t s_new / s_old; pairs inside keep their λ_t. Without it the projection onto
        the new sets leaves every sliding pair whose bound grew strictly inside, and KPRGP puts
        them back on the boundary one expansion (two F applications) each. Rank-local."""
        if self.cone is None:
            return
        for name, v in (("s_old", s_old), ("s_new", s_new)):
            if np.shape(v) != (self.m_local,):
                raise ValueError(f"{name}: expected {self.m_local} slip bounds, got shape "
                                 f"{np.shape(v)}")
        lt, f = self.tangential(lam), self.friction
        on = (s_old > 0) & (np.hypot(lt[:, 0] / f[:, 0], lt[:, 1] / f[:, 1])
                            >= (1 - STICK_MARGIN) * s_old)
        scale = np.where(on, s_new / np.where(on, s_old, 1.0), 1.0)
        arr = lam.getArray()
        arr[self.dual.tangent_idx[:, 0]] *= scale
        arr[self.dual.tangent_idx[:, 1]] *= scale

    def normal(self, lam: PETSc.Vec) -> np.ndarray:
        """λ_ν of the local pairs."""
        return lam.getArray(readonly=True)[self.dual.normal_idx].copy()

    def tangential(self, lam: PETSc.Vec) -> np.ndarray:
        """(λ_t1, λ_t2) of the local pairs, (m_local, 2); zeros if frictionless."""
        if self.dual.tangent_idx is None:
            return np.zeros((self.m_local, 2))
        return lam.getArray(readonly=True)[self.dual.tangent_idx].copy()

    def sticking(self, lam: PETSc.Vec) -> np.ndarray:
        """(m_local,) pairs in contact and strictly inside their friction ellipse,
        ‖F⁻¹λ_t‖ < (1 - STICK_MARGIN) λ_ν: no relative tangential displacement there, which
        fixes the rigid motion of a body held by friction (``DualProblem.rigid_coefficients``).
        Collective (the scale of λ_ν)."""
        ln = self.normal(lam)
        if self.cone is None:
            return np.zeros(len(ln), dtype=bool)
        scale = self.comm.allreduce(float(np.max(ln, initial=0.0)), op=MPI.MAX)
        lt, f = self.tangential(lam), self.friction
        inside = np.hypot(lt[:, 0] / f[:, 0], lt[:, 1] / f[:, 1]) < (1 - STICK_MARGIN) * ln
        return (ln > 1e-10 * scale) & inside

    def _first_step_hint(self, step: int) -> str:
        """Why the first fixed-point step may fail: its slip bound is 0 (frictionless), which
        cannot balance a tangential load on a body held by contact only. Collective."""
        if step != 1 or not self.dual.coarse.restricted(self.dual.equality_rows()).singular:
            return ""
        return (" at the first fixed-point step, whose slip bound is 0: a body held by contact "
                "only cannot carry a tangential load without friction there (a start from a "
                "non-zero slip bound is not implemented)")

    def set_up(self) -> None:
        """Norm estimate, projector, SMALSE-M state: once per dual. Collective."""
        if not self._set_up:
            self.solver.set_up()
            self._set_up = True

    def _norm(self, a: np.ndarray) -> float:
        return float(np.sqrt(self.comm.allreduce(float(a @ a), op=MPI.SUM)))

    def active_counts(self, lam: PETSc.Vec, rtol: float = 1e-8,
                      cone_rtol: float = ACTIVE_RTOL) -> tuple[int, int]:
        """(active bounds, active cones) over all ranks, as in Table 1.

        A bound is active where λ_ν ≤ rtol max λ_ν; a cone where the pair lies on its
        boundary within the relative distance ``cone_rtol`` (default: to round-off, as the
        algorithm's active set), including degenerate cones (s = 0). The count is sensitive
        to ``cone_rtol``: many pairs sit just inside their ellipse, at the solver tolerance.
        """
        ln = self.normal(lam)
        scale = self.comm.allreduce(float(np.max(np.abs(ln), initial=0.0)), op=MPI.MAX)
        nb = int(np.count_nonzero(ln <= rtol * scale))
        nc = 0
        if self.cone is not None:
            mask = np.zeros(lam.getLocalSize(), dtype=bool)
            self.cone.active(lam.getArray(readonly=True), mask, cone_rtol)
            nc = int(np.count_nonzero(mask[self.cone.idx1]))
        return self.comm.allreduce(nb, op=MPI.SUM), self.comm.allreduce(nc, op=MPI.SUM)

    # ------------------------------------------------------------------ solves
    def solve_tresca(self, lam: PETSc.Vec, slip: np.ndarray | None = None,
                     x0: PETSc.Vec | None = None) -> FrictionResult:
        """One Tresca (or frictionless) problem with nodal slip bounds s = ω g. Collective."""
        t0 = time.perf_counter()
        self.set_up()
        if slip is not None:
            self.set_slip(slip)
        elif self.cone is not None:
            raise ValueError("slip: required for a frictional problem")
        res = self.solver.solve(lam, x0=x0)
        counts = _Counts()
        counts.add(1, res, 0.0)
        return FrictionResult(
            converged=res.converged, reason=res.reason.name, steps=1,
            outer_iterations=res.outer_iterations, iterations=res.iterations,
            hessian_multiplications=counts.hessian,
            hessian_multiplications_setup=res.hessian_multiplications_setup, slip_change=0.0,
            last=res,
            history=tuple(counts.history), wall_time=time.perf_counter() - t0,
            step_types=counts.types, replacements=counts.replacements,
        )

    def solve_coulomb(self, lam: PETSc.Vec, variant: str = "exact", rtol: float = 1e-4,
                      max_steps: int | None = None, monitor: bool = True,
                      adaptive: bool = True, warm: bool = False,
                      carry: bool = True) -> FrictionResult:
        """Coulomb friction by successive approximations (3.2) from g⁰ = 0. Collective.

        Args:
            lam: output; with ``warm`` also the start (e.g. the previous load step's λ): the
                first solve starts from it and g⁰ = its λ_ν; else from λ = 0, g = 0.
            variant: ``"exact"`` or ``"inexact"`` (one SMALSE-M outer iteration per step).
            rtol: relative tolerance of the slip test (the SMALSE-M KKT tolerance is the
                solver's own ``-qps_rtol``).
            max_steps: most QP solves (exact; default 200) or outer iterations (inexact, one per
                update of the slip bound; default 1000).
            monitor: print one line per fixed-point step on rank 0.
            adaptive: (exact variant) solve step k only to the KKT tolerance
                max(qps_rtol, ADAPTIVE_FACTOR · slip change of step k-1), never looser than
                step k-1 nor tighter than ADAPTIVE_MAX_TIGHTEN times its tolerance: early
                Tresca problems, whose slip bounds are still far from the fixed point, are not
                solved to the final tolerance. The slip test is on the fixed point's error
                bound (``coulomb_fixed_point``'s ``contraction``: the change times ρ/(1 - ρ),
                ρ the measured contraction factor, where ρ < ½), and a step predicted to pass
                it is solved to qps_rtol at once. When the slip test passes on a loose solve,
                that solve is continued to qps_rtol with the same slip bound (the same step)
                unless its own residuals already meet qps_rtol, so the final KKT test is the
                same as without it.
            carry: (exact variant) start each step from the previous λ with its sliding pairs
                moved onto the new friction ellipses (:meth:`carry_sliding`).
        """
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        if not (np.isfinite(rtol) and rtol > 0):
            raise ValueError(f"rtol must be a positive tolerance, got {rtol!r}")
        if self.cone is None:
            return self.solve_tresca(lam)
        t0 = time.perf_counter()
        self.set_up()
        if max_steps is None:
            max_steps = 200 if variant == "exact" else 1000
        exact = variant == "exact"
        counts = _Counts()
        final_rtol = self.solver.rtol
        state = {"rtol": max(final_rtol, ADAPTIVE_MAX_RTOL), "change": np.inf, "res": None,
                 "s": None, "changes": []}

        def solve(step_rtol: float) -> QPResult:
            # exact: SMALSE-M to step_rtol, warm started from the previous λ and μ
            last = state["res"]  # None: the first solve, from lam only if warm
            state["rtol"] = self.solver.rtol = step_rtol
            try:
                res = self.solver.solve(lam, x0=lam if last is not None or warm else None,
                                        mu0=last.mu if last is not None else None)
            finally:
                self.solver.rtol = final_rtol
            return res

        def tresca(s: np.ndarray) -> QPResult:
            if carry and exact and state["s"] is not None:
                self.carry_sliding(lam, state["s"], s)
            state["s"] = s.copy()
            self.set_slip(s)
            if not exact:
                return self.solver.step(lam)
            # never looser than the step before (a loose solve's slip change is noisy)
            step_rtol = (min(state["rtol"], max(final_rtol, ADAPTIVE_FACTOR * state["change"]))
                         if adaptive else final_rtol)
            if adaptive and state["res"] is not None:  # a loose solve's change is noisy
                step_rtol = max(step_rtol, ADAPTIVE_MAX_TIGHTEN * state["rtol"])
            if adaptive and CONTRACTION_TEST and _predicted_final(state["changes"], rtol):
                step_rtol = final_rtol  # no loose solve to continue: one solve, no restart
            return solve(step_rtol)

        def observe(step: int, res: QPResult, change: float) -> None:
            if len(state["changes"]) == step:  # a refined solve: the same step
                state["changes"].pop()
            state["changes"].append(change)
            state["res"], state["change"] = res, change
            counts.add(step, res, change)
            if monitor:
                kkt = "" if not exact else f" (to {state['rtol']:.1e})"
                PETSc.Sys.Print(
                    f"Coulomb {variant} step {step:3d}: outer {res.outer_iterations:3d}  "
                    f"F-mults {res.hessian_multiplications:5d}  ||r_red||/s "
                    f"{res.norm_reduced_gradient / res.scale:.3e}{kkt}  "
                    f"|Δλ_ν|/|λ_ν| {change:.3e}  (s = {self.solver.rtol_norm} norm)",
                    comm=self.comm)

        def failure(step: int, res: QPResult) -> str | None:
            if res.reason < 0:
                return f"QP solver failed: {res.reason.name}" + (
                    "" if warm else self._first_step_hint(step))
            if exact and not res.converged:
                return f"QP solver failed: {res.reason.name}"
            return None

        def met(res: QPResult) -> bool:
            # the final KKT test (SMALSE-M's, at qps_rtol) on a loose solve's own residuals
            tol = max(final_rtol * res.scale, self.solver.atol)
            return (res.norm_reduced_gradient <= tol
                    and (self.solver.norm_pfp or 0.0) * res.norm_equality <= tol)

        def final(res: QPResult) -> bool:
            # exact: solved to the final tolerance (asked for, or met by a loose solve);
            # inexact: SMALSE-M's KKT test passed
            return (state["rtol"] <= final_rtol or met(res)) if exact else (
                res.reason == ConvergedReason.CONVERGED_RTOL)

        s0 = self.normal(lam) if warm else None
        if not exact:
            if not warm:
                lam.set(0.0)
            self.set_slip(np.zeros(self.m_local) if s0 is None else np.maximum(s0, 0.0))
            self.solver.initialise(lam if warm else None, None)
        # exact: the slip test passed on a loose solve: finish that solve (same slip bound)
        fp = coulomb_fixed_point(tresca, self.m_local, rtol, lambda res: self.normal(lam),
                                 max_steps, norm=self._norm, final=final, failure=failure,
                                 observe=observe,
                                 refine=(lambda res: solve(final_rtol)) if exact else None,
                                 s0=s0, contraction=exact and adaptive and CONTRACTION_TEST)
        res = fp.solution
        return FrictionResult(
            converged=fp.converged, reason=fp.reason, steps=fp.steps,
            outer_iterations=counts.outer, iterations=counts.iterations,
            hessian_multiplications=counts.hessian,
            hessian_multiplications_setup=res.hessian_multiplications_setup if res else 0,
            slip_change=fp.slip_change, last=res, history=tuple(counts.history),
            wall_time=time.perf_counter() - t0, step_types=counts.types,
            replacements=counts.replacements,
        )
