"""First-order solvers of the bound-constrained QP, registered as the solver types ``spg`` and
``fista`` (:class:`SPGType`, :class:`FISTAType`): alone (``-qps_type spg``) or as SMALSE-M's
inner solver (``-qps_smalsem_inner_qps_type spg``), inside the *same* SMALSE-M
augmented-Lagrangian loop (same ρ, M, η, same stopping tests on the same reduced gradient
r^red = (x - P_Λ(x - α r))/α, same projections, one A application per iteration); baselines
of the work-precision benchmark:

* :func:`spg`: spectral projected gradient (Birgin, Martínez, Raydan) with Barzilai-Borwein
  steps; for a quadratic the line search along d = P_Λ(x - α_BB r) - x is exact and
  monotone (x + t d, t ∈ [0, 1], stays in Λ by convexity);
* :func:`fista`: FISTA with the gradient adaptive restart of O'Donoghue and Candès, fixed
  step α/2 ≤ 1/||A|| (α = 1.9/||A|| is SMALSE-M's KPRGP step).

Their steps are counted as "expansion" steps in the Counters.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

from collections.abc import Callable

import numpy as np

from orthofric._mpi import global_dot
from orthofric.qp.kprgp import BoundConstrained, ConvergedReason, Counters, KPRGPState
from orthofric.qp.registry import register
from orthofric.qp.sets import ProductSet


def _start(A: PETSc.Mat, b: PETSc.Vec, sets: ProductSet, state: KPRGPState,
           counters: Counters, comm: MPI.Comm) -> None:
    """Project state.x onto Λ and make state.r = A x - b valid (as KPRGP does)."""
    x, r = state.x, state.r
    old = x.array.copy()
    sets.project(x.array)
    if not state.r_valid:
        A.mult(x, r)
        r.axpy(-1.0, b)
        counters.hessian_multiplications += 1
        state.r_valid = True
    elif comm.allreduce(int(not np.array_equal(old, x.array)), op=MPI.MAX):
        d = x.duplicate()
        Ad = x.duplicate()
        d.array[:] = x.array - old
        A.mult(d, Ad)
        r.axpy(1.0, Ad)
        counters.hessian_multiplications += 1
        d.destroy()
        Ad.destroy()


def _test(sets: ProductSet, state: KPRGPState, alpha: float, stop: Callable, it: int,
          max_it: int, monitor: Callable | None, comm: MPI.Comm, name: str
          ) -> ConvergedReason:
    """KPRGP's stopping test at the current iterate: finite, r^red, stop(), iteration cap."""
    xa, ra = state.x.array, state.r.array
    bad = int(not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ra))))
    if comm.allreduce(bad, op=MPI.MAX):
        return ConvergedReason.DIVERGED_NANORINF
    red = sets.reduced_gradient(xa, ra, alpha)
    norm_red = np.sqrt(global_dot(comm, red, red))
    state.norm_red = norm_red
    if monitor is not None:
        monitor(it, name, norm_red)
    reason = stop(norm_red, state.x)
    if reason == ConvergedReason.ITERATING and it == max_it:
        reason = ConvergedReason.DIVERGED_ITS
    return reason


def spg(A: PETSc.Mat, b: PETSc.Vec, sets: ProductSet, state: KPRGPState, alpha: float,
        stop: Callable[[float, PETSc.Vec], ConvergedReason], max_it: int,
        counters: Counters, monitor: Callable | None = None) -> ConvergedReason:
    """Spectral projected gradient for min ½xᵀAx - bᵀx, x ∈ Λ (a
    :data:`orthofric.qp.kprgp.Minimiser`).

    Iteration: d = P_Λ(x - σ r) - x, exact line search t = min(1, -rᵀd / dᵀAd), x ← x + t d,
    BB step σ = dᵀd / dᵀAd (safeguarded to [1e-6 α, 1e6 α]); σ₀ = α. One A per iteration.
    Collective.
    """
    comm = b.getComm().tompi4py()
    _start(A, b, sets, state, counters, comm)
    x, r = state.x, state.r
    d, Ad = x.duplicate(), x.duplicate()
    sigma = alpha
    reason = ConvergedReason.DIVERGED_ITS
    try:
        for it in range(max_it + 1):
            reason = _test(sets, state, alpha, stop, it, max_it, monitor, comm, "spg")
            if reason != ConvergedReason.ITERATING:
                break
            xa, ra = x.array, r.array
            d.array[:] = sets.projected_step(xa, ra, sigma) - xa
            A.mult(d, Ad)
            counters.hessian_multiplications += 1
            counters.expansion += 1
            dd = global_dot(comm, d.array, d.array)
            dad = global_dot(comm, d.array, Ad.array)
            rd = global_dot(comm, r.array, d.array)
            if dd == 0.0:  # a fixed point of the projected step: r^red = 0 next test
                sigma = alpha
                continue
            if dad <= 0.0 or rd >= 0.0:
                # zero curvature, or no descent by round-off of the projection of an active
                # eccentric ellipse (rᵀd ≤ -dᵀd/σ < 0 in exact arithmetic): take the full step
                t = 1.0
            else:
                t = min(1.0, -rd / dad)
            x.axpy(t, d)
            r.axpy(t, Ad)
            state.history.append(("spg", state.norm_red))
            sigma = dd / dad if dad > 0 else 1e6 * alpha
            sigma = min(max(sigma, 1e-6 * alpha), 1e6 * alpha)
    finally:
        d.destroy()
        Ad.destroy()
    return reason


def fista(A: PETSc.Mat, b: PETSc.Vec, sets: ProductSet, state: KPRGPState, alpha: float,
          stop: Callable[[float, PETSc.Vec], ConvergedReason], max_it: int,
          counters: Counters, monitor: Callable | None = None) -> ConvergedReason:
    """FISTA with gradient adaptive restart for min ½xᵀAx - bᵀx, x ∈ Λ (a
    :data:`orthofric.qp.kprgp.Minimiser`).

    y = x + β(x - x_prev), x⁺ = P_Λ(y - h ∇q(y)), h = α/2 ≤ 1/||A||; the momentum is reset
    (t = 1) when ∇q(y)ᵀ(x⁺ - x) > 0. ∇q(y) comes from the kept gradients by linearity, so
    one A per iteration. Collective.
    """
    comm = b.getComm().tompi4py()
    _start(A, b, sets, state, counters, comm)
    x, r = state.x, state.r
    h = 0.5 * alpha
    x_prev, r_prev = x.array.copy(), r.array.copy()
    step, Astep = x.duplicate(), x.duplicate()
    tk = 1.0
    reason = ConvergedReason.DIVERGED_ITS
    try:
        for it in range(max_it + 1):
            reason = _test(sets, state, alpha, stop, it, max_it, monitor, comm, "fista")
            if reason != ConvergedReason.ITERATING:
                break
            xa, ra = x.array, r.array
            t_next = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * tk * tk))
            beta = (tk - 1.0) / t_next
            y = xa + beta * (xa - x_prev)
            ry = ra + beta * (ra - r_prev)
            new = y - h * ry
            sets.project(new)
            step.array[:] = new - y
            A.mult(step, Astep)
            counters.hessian_multiplications += 1
            counters.expansion += 1
            restart = global_dot(comm, ry, new - xa) > 0.0
            x_prev[:], r_prev[:] = xa, ra
            xa[:] = new
            r.array[:] = ry + Astep.array
            tk = 1.0 if restart else t_next
            state.history.append(("fista", state.norm_red))
    finally:
        step.destroy()
        Astep.destroy()
    return reason


@register
class SPGType(BoundConstrained):
    """``-qps_type spg``: :func:`spg` (option: the first step α, ``qps_kprgp_alpha``)."""

    name = "spg"

    def minimise(self, A: PETSc.Mat, b: PETSc.Vec, sets: ProductSet, state: KPRGPState,
                 alpha: float, stop: Callable[[float, PETSc.Vec], ConvergedReason],
                 max_it: int, counters: Counters,
                 monitor: Callable[[int, str, float], None] | None) -> ConvergedReason:
        return spg(A, b, sets, state, alpha, stop, max_it, counters, monitor)

    def view(self) -> str:
        return f"SPG, sigma_0*||A|| {self.alpha_factor:g}"


@register
class FISTAType(BoundConstrained):
    """``-qps_type fista``: :func:`fista` (option: twice its step, ``qps_kprgp_alpha``)."""

    name = "fista"

    def minimise(self, A: PETSc.Mat, b: PETSc.Vec, sets: ProductSet, state: KPRGPState,
                 alpha: float, stop: Callable[[float, PETSc.Vec], ConvergedReason],
                 max_it: int, counters: Counters,
                 monitor: Callable[[int, str, float], None] | None) -> ConvergedReason:
        return fista(A, b, sets, state, alpha, stop, max_it, counters, monitor)

    def view(self) -> str:
        return f"FISTA, 2h*||A|| {self.alpha_factor:g}"
