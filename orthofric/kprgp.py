"""Algorithm KPRGP (Section 2): KKT proportioning with reduced gradient projections.

min ½xᵀA x - bᵀx over x ∈ Λ (separable bounds, circles, ellipses). Each iteration is one of

- a CG step on the face W(x^(s)) of the last expansion/proportioning iterate x^(s)
  (directions conjugate on the free variables),
- an expansion step x - α φ (φ the free part of the reduced gradient), taken when the CG step
  would leave the face; we first move to the boundary along the CG direction by the largest
  feasible step (this costs no A application and only decreases q, as in MPGP),
- a proportioning step x - α ψ (ψ the chopped part), when the proportioning test (2.3)
  ψᵀr <= Γ φᵀr fails.

Every step costs exactly one application of A; the gradient r = A x - b is kept by
recurrence. A may be only positive semidefinite: a CG direction of zero curvature is
followed to the boundary of Λ (and the problem is reported unbounded if there is none); one
of negative curvature stops the run with DIVERGED_INDEFINITE_MAT.

Collective: x, b are distributed PETSc Vecs, the constraint blocks are rank-local.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from orthofric.qp import global_norm
from orthofric.sets import ProductSet

logger = logging.getLogger(__name__)

#: A CG direction with pᵀAp < -CURVATURE_RTOL ||p||² ||A|| proves A indefinite (beyond
#: round-off); pᵀAp = 0 (A only PSD) is followed to the boundary of Λ.
CURVATURE_RTOL = float(np.sqrt(np.finfo(float).eps))


class ConvergedReason(IntEnum):
    """Why a solve stopped; positive converged, negative diverged (named like KSP's)."""

    CONVERGED_RTOL = 2
    CONVERGED_ATOL = 3
    CONVERGED_INNER = 10  # inner KPRGP run met its (SMALSE-M) tolerance
    ITERATING = 0
    DIVERGED_ITS = -3
    DIVERGED_BREAKDOWN = -5
    DIVERGED_INDEFINITE_MAT = -8
    DIVERGED_NANORINF = -9


@dataclass
class Counters:
    """Mutable work counters shared by KPRGP and SMALSE-M.

    Attributes:
        hessian: applications of A (the "Hessian multiplications" of Table 1).
        cg, expansion, proportioning: steps of each type.
        iterations: KPRGP iterations (sum of the three step counts).
        outer: SMALSE-M outer iterations.
    """

    hessian: int = 0
    cg: int = 0
    expansion: int = 0
    proportioning: int = 0
    outer: int = 0

    @property
    def iterations(self) -> int:
        return self.cg + self.expansion + self.proportioning


@dataclass
class KPRGPState:
    """Vectors and scalars of a KPRGP run (kept so that runs can be continued).

    Attributes:
        x: current iterate (feasible).
        r: gradient A x - b at x (valid when ``r_valid``).
        r_valid: whether r corresponds to x.
        norm_red: ||r^red(x)|| at exit.
        history: per-iteration (step type, ||r^red||) records.
    """

    x: PETSc.Vec
    r: PETSc.Vec
    r_valid: bool = False
    norm_red: float = np.inf
    history: list = field(default_factory=list)


def _global_min(comm: MPI.Comm, value: float) -> float:
    return comm.allreduce(value, op=MPI.MIN)


def _global_dot(comm: MPI.Comm, u: np.ndarray, v: np.ndarray) -> float:
    return comm.allreduce(float(np.dot(u, v)), op=MPI.SUM)


def kprgp(
    A: PETSc.Mat,
    b: PETSc.Vec,
    sets: ProductSet,
    state: KPRGPState,
    alpha: float,
    gamma: float,
    stop: Callable[[float, PETSc.Vec], ConvergedReason],
    max_it: int,
    counters: Counters,
    monitor: Callable[[int, str, float], None] | None = None,
) -> ConvergedReason:
    """Run KPRGP from state.x until ``stop`` says so or max_it iterations are done.

    Collective. state.x is first projected onto Λ (needed when Λ changed between calls, e.g.
    new radii); state.r is updated by recurrence (one A application if x moved).

    Args:
        A: Hessian (PSD), applied with ``A.mult``.
        b: linear term.
        sets: the constraint set Λ (process-local blocks).
        state: iterate and gradient, updated in place.
        alpha: fixed step α in (0, 2/||A||).
        gamma: proportioning constant Γ > 0.
        stop: stop(norm_red, x) -> reason (ITERATING to continue).
        max_it: iteration limit of this call.
        counters: work counters, updated in place.
        monitor: called as monitor(it, step, norm_red) after each test of the residual.

    Returns:
        The reason the run stopped.
    """
    comm = b.getComm().tompi4py()
    x, r = state.x, state.r
    p, Ap, d = x.duplicate(), x.duplicate(), x.duplicate()
    xa = x.array
    old = xa.copy()
    sets.project(xa)
    if not state.r_valid:
        A.mult(x, r)
        r.axpy(-1.0, b)
        counters.hessian += 1
        state.r_valid = True
    elif comm.allreduce(int(not np.array_equal(old, xa)), op=MPI.MAX):
        d.array[:] = xa - old
        A.mult(d, Ap)
        r.axpy(1.0, Ap)
        counters.hessian += 1
    cg_on = False
    reason = ConvergedReason.DIVERGED_ITS
    try:
        for it in range(max_it + 1):
            xa, ra = x.array, r.array
            if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ra))):
                bad = 1
            else:
                bad = 0
            if comm.allreduce(bad, op=MPI.MAX):
                reason = ConvergedReason.DIVERGED_NANORINF
                break
            active = sets.active_mask(xa)
            y = sets.projected_step(xa, ra, alpha)
            red = sets.reduced_gradient(xa, ra, alpha, y)
            phi, psi = ProductSet.split(red, active)
            norm_red = global_norm(red, comm)
            state.norm_red = norm_red
            if monitor is not None:
                monitor(it, state.history[-1][0] if state.history else "start", norm_red)
            reason = stop(norm_red, x)
            if reason != ConvergedReason.ITERATING:
                break
            if it == max_it:
                reason = ConvergedReason.DIVERGED_ITS
                break
            r_free = np.where(active, 0.0, ra)
            # (2.3) with ψᵀr, φᵀr floored by their theoretical lower bounds α||ψ||², α||φ||²
            # (projection property); without the floor, round-off on very eccentric active
            # ellipses can make ψᵀr slightly negative and stall KPRGP in empty CG steps.
            psi_r = max(_global_dot(comm, psi, ra), alpha * _global_dot(comm, psi, psi))
            phi_r = max(_global_dot(comm, phi, ra), alpha * _global_dot(comm, phi, phi))
            if psi_r <= gamma * phi_r and _global_dot(comm, r_free, r_free) > 0.0:
                # ---- conjugate gradient step on the face
                pa = p.array
                if cg_on:
                    pAp_old = p.dot(Ap)
                    beta = _global_dot(comm, r_free, Ap.array) / pAp_old
                    pa[:] = r_free - beta * pa
                else:
                    pa[:] = r_free
                A.mult(p, Ap)
                counters.hessian += 1
                pAp = p.dot(Ap)
                if not np.isfinite(pAp):  # overflow (huge b): no step length is meaningful
                    reason = ConvergedReason.DIVERGED_NANORINF
                    break
                if pAp < 0 and pAp < -CURVATURE_RTOL * p.dot(p) / alpha:  # 1/α ~ ||A||
                    reason = ConvergedReason.DIVERGED_INDEFINITE_MAT
                    break
                a_cg = _global_dot(comm, r_free, pa) / pAp if pAp > 0 else np.inf
                a_f = _global_min(comm, sets.feasible_step(xa, pa))
                if a_cg <= a_f and np.isfinite(a_cg):
                    x.axpy(-a_cg, p)
                    r.axpy(-a_cg, Ap)
                    counters.cg += 1
                    state.history.append(("cg", norm_red))
                    cg_on = True
                    continue
                if not np.isfinite(a_f):
                    reason = ConvergedReason.DIVERGED_INDEFINITE_MAT
                    break
                # half step to the boundary, then expansion
                x.axpy(-a_f, p)
                r.axpy(-a_f, Ap)
                xa, ra = x.array, r.array
                sets.project(xa)
                active = sets.active_mask(xa)
                y = sets.projected_step(xa, ra, alpha)
                new = np.where(active, xa, y)
                step = "expansion"
                counters.expansion += 1
            else:
                # ---- proportioning step: release/move the active blocks
                new = np.where(active, y, xa)
                step = "proportioning"
                counters.proportioning += 1
            d.array[:] = xa - new
            xa[:] = new
            A.mult(d, Ap)
            counters.hessian += 1
            r.axpy(-1.0, Ap)
            state.history.append((step, norm_red))
            cg_on = False
    finally:
        for v in (p, Ap, d):
            v.destroy()
    return reason
