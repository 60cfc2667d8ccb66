"""Baselines for the work-precision benchmark (studies/benchmark_work_precision.py).

Nothing in the production path uses this module. It provides:

- two first-order inner solvers with the call signature of :func:`orthofric.kprgp.kprgp`, so
  that they run inside the *same* SMALSE-M augmented-Lagrangian loop (same ρ, M, η, same
  stopping tests on the same reduced gradient r^red = (x - P_Λ(x - α r))/α, same projections
  of orthofric.sets / orthofric.ellipse, one A application per iteration):

  * :func:`spg`: spectral projected gradient (Birgin, Martínez, Raydan) with Barzilai-Borwein
    steps; for a quadratic the line search along d = P_Λ(x - α_BB r) - x is exact and
    monotone (x + t d, t ∈ [0, 1], stays in Λ by convexity);
  * :func:`fista`: FISTA with the gradient adaptive restart of O'Donoghue and Candès, fixed
    step α/2 ≤ 1/||A|| (α = 1.9/||A|| is SMALSE-M's KPRGP step).

  :func:`inner_solver` swaps one of them in for KPRGP while a solve runs (a context
  manager), so QPSolver, SMALSE-M and the Coulomb fixed point of orthofric.friction are used
  unchanged. Their steps are counted as "expansion" steps in the Counters.

- :func:`coulomb_fixed_point`: the successive approximations (3.2) s⁰ = 0, s^{k+1} = λ_ν^k
  around any Tresca solver, with the same stopping test as ContactQP.solve_coulomb
  (‖λ_ν - s‖ ≤ rtol ‖λ_ν‖) and a wall-time cap (a capped run is reported as such);
- :func:`solve_condensed_clarabel`: Clarabel on the dense condensed contact dual
  min ½ rᵀ W r + qᵀ r (W = H K⁻¹ Hᵀ, q = H K⁻¹ f of orthofric.fclib.condense_contact;
  r = (λ_ν, -λ_t1, -λ_t2) per contact), with exact ellipses as second-order cones or the
  inscribed polygon (the same polygon as reference.solve_tresca_clarabel(polygon=p)) as
  linear inequalities.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import contextlib
import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from orthofric.kprgp import ConvergedReason, Counters, KPRGPState
from orthofric.sets import ProductSet

log = logging.getLogger(__name__)

INNER_SOLVERS = ("kprgp", "spg", "fista")


def _dot(comm: MPI.Comm, u: np.ndarray, v: np.ndarray) -> float:
    return comm.allreduce(float(np.dot(u, v)), op=MPI.SUM)


def _start(A: PETSc.Mat, b: PETSc.Vec, sets: ProductSet, state: KPRGPState,
           counters: Counters, comm: MPI.Comm) -> None:
    """Project state.x onto Λ and make state.r = A x - b valid (as KPRGP does)."""
    x, r = state.x, state.r
    old = x.array.copy()
    sets.project(x.array)
    if not state.r_valid:
        A.mult(x, r)
        r.axpy(-1.0, b)
        counters.hessian += 1
        state.r_valid = True
    elif comm.allreduce(int(not np.array_equal(old, x.array)), op=MPI.MAX):
        d = x.duplicate()
        Ad = x.duplicate()
        d.array[:] = x.array - old
        A.mult(d, Ad)
        r.axpy(1.0, Ad)
        counters.hessian += 1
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
    norm_red = np.sqrt(_dot(comm, red, red))
    state.norm_red = norm_red
    if monitor is not None:
        monitor(it, name, norm_red)
    reason = stop(norm_red, state.x)
    if reason == ConvergedReason.ITERATING and it == max_it:
        reason = ConvergedReason.DIVERGED_ITS
    return reason


def spg(A: PETSc.Mat, b: PETSc.Vec, sets: ProductSet, state: KPRGPState, alpha: float,
        gamma: float, stop: Callable[[float, PETSc.Vec], ConvergedReason], max_it: int,
        counters: Counters, monitor: Callable | None = None, options=None) -> ConvergedReason:
    """Spectral projected gradient for min ½xᵀAx - bᵀx, x ∈ Λ (signature of kprgp).

    Iteration: d = P_Λ(x - σ r) - x, exact line search t = min(1, -rᵀd / dᵀAd), x ← x + t d,
    BB step σ = dᵀd / dᵀAd (safeguarded to [1e-6 α, 1e6 α]); σ₀ = α. One A per iteration.
    ``gamma`` and ``options`` are unused (the signature is kprgp's). Collective.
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
            counters.hessian += 1
            counters.expansion += 1
            dd = _dot(comm, d.array, d.array)
            dad = _dot(comm, d.array, Ad.array)
            rd = _dot(comm, r.array, d.array)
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
          gamma: float, stop: Callable[[float, PETSc.Vec], ConvergedReason], max_it: int,
          counters: Counters, monitor: Callable | None = None, options=None) -> ConvergedReason:
    """FISTA with gradient adaptive restart for min ½xᵀAx - bᵀx, x ∈ Λ (signature of kprgp).

    y = x + β(x - x_prev), x⁺ = P_Λ(y - h ∇q(y)), h = α/2 ≤ 1/||A||; the momentum is reset
    (t = 1) when ∇q(y)ᵀ(x⁺ - x) > 0. ∇q(y) comes from the kept gradients by linearity, so
    one A per iteration. ``gamma`` and ``options`` are unused. Collective.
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
            counters.hessian += 1
            counters.expansion += 1
            restart = _dot(comm, ry, new - xa) > 0.0
            x_prev[:], r_prev[:] = xa, ra
            xa[:] = new
            r.array[:] = ry + Astep.array
            tk = 1.0 if restart else t_next
            state.history.append(("fista", state.norm_red))
    finally:
        step.destroy()
        Astep.destroy()
    return reason


@contextlib.contextmanager
def inner_solver(name: str) -> Iterator[None]:
    """Use ``name`` ("kprgp", "spg", "fista") as the inner solver of QPSolver / SMALSE-M.

    Replaces the module-level ``kprgp`` that orthofric.smalsem and orthofric.solver call, for
    the duration of the ``with`` block (not thread-safe; the benchmark is single-threaded).
    """
    import orthofric.smalsem as smalsem
    import orthofric.solver as solver

    if name not in INNER_SOLVERS:
        raise ValueError(f"inner solver must be one of {INNER_SOLVERS}, got {name!r}")
    fn = {"spg": spg, "fista": fista}.get(name)
    saved = smalsem.kprgp, solver.kprgp
    try:
        if fn is not None:
            smalsem.kprgp = solver.kprgp = fn
        yield
    finally:
        smalsem.kprgp, solver.kprgp = saved


# --------------------------------------------------------------------------- Coulomb loop
@dataclass(frozen=True)
class FixedPointResult:
    """Outcome of :func:`coulomb_fixed_point`.

    Attributes:
        solution: the last Tresca solution (whatever the Tresca solver returns).
        steps: Tresca solves done.
        converged: the slip test passed.
        capped: stopped by the wall-time cap (then not converged).
        slip_change: last ‖λ_ν - s‖ / ‖λ_ν‖.
        wall_time: seconds.
    """

    solution: object
    steps: int
    converged: bool
    capped: bool
    slip_change: float
    wall_time: float


def coulomb_fixed_point(tresca: Callable[[np.ndarray], object], m: int, rtol: float,
                        lam_n: Callable[[object], np.ndarray] = lambda s: s.lam_n,
                        max_steps: int = 200, time_limit: float = np.inf) -> FixedPointResult:
    """Successive approximations s⁰ = 0, s^{k+1} = max(λ_ν(s^k), 0) around ``tresca(slip)``.

    Stops when ‖λ_ν^k - s^k‖ ≤ rtol ‖λ_ν^k‖ (ContactQP.solve_coulomb's test), after
    ``max_steps`` solves, or when the elapsed time exceeds ``time_limit`` (capped).
    """
    t0 = time.perf_counter()
    s = np.zeros(m)
    sol, change = None, np.inf
    for step in range(1, max_steps + 1):
        sol = tresca(s)
        ln = np.asarray(lam_n(sol))
        change = float(np.linalg.norm(ln - s) / max(np.linalg.norm(ln), 1e-300))
        if change <= rtol:
            return FixedPointResult(sol, step, True, False, change, time.perf_counter() - t0)
        if time.perf_counter() - t0 > time_limit:
            return FixedPointResult(sol, step, False, True, change, time.perf_counter() - t0)
        s = np.maximum(ln, 0.0)
    return FixedPointResult(sol, max_steps, False, False, change, time.perf_counter() - t0)


# --------------------------------------------------------------------------- condensed dual
@dataclass(frozen=True)
class CondensedSolution:
    """Contact multipliers of a condensed-dual solve (contact-pair order) and its status."""

    lam_n: np.ndarray
    lam_t: np.ndarray
    r: np.ndarray  # FCLIB variables (λ_ν, -λ_t1, -λ_t2) per contact, interleaved
    status: str
    iterations: int
    solve_time: float


def solve_condensed_clarabel(W: np.ndarray, q: np.ndarray, slip: np.ndarray,
                             F1: float | np.ndarray, F2: float | np.ndarray,
                             tol: float = 1e-8, polygon: int | None = None,
                             time_limit: float = np.inf) -> CondensedSolution:
    """Tresca on the dense condensed dual by Clarabel: min ½ rᵀWr + qᵀr over r_ν ≥ 0 and
    ‖F_r⁻¹ r_t‖ ≤ s_r (SOC), or, with ``polygon = p``, the inscribed p-gon with vertices
    s_r F_r (cos θ_j, sin θ_j): cos(θ_j + π/p) x1 + sin(θ_j + π/p) x2 ≤ s_r cos(π/p) in
    x = F_r⁻¹ r_t (linear inequalities). W, q unscaled (fclib.CondensedProblem.W_unscaled,
    q_unscaled); s ≥ 0 the nodal slip bounds. A hit time limit gives status "MaxTime".
    """
    import clarabel

    m = len(slip)
    n = 3 * m
    F1 = np.broadcast_to(np.asarray(F1, dtype=float), (m,))
    F2 = np.broadcast_to(np.asarray(F2, dtype=float), (m,))
    # scale to O(1): r = rs * r̂
    wscale = float(np.abs(np.diag(W)).max())
    rs = max(float(np.abs(q).max()) / wscale, 1e-300)
    P = sp.csc_matrix(np.triu(W / wscale))
    qq = q / (wscale * rs)
    sl = np.asarray(slip, dtype=float) / rs
    idx = np.arange(m)
    rows = [sp.csr_matrix((-np.ones(m), (idx, 3 * idx)), shape=(m, n))]
    rhs = [np.zeros(m)]
    cones = [clarabel.NonnegativeConeT(m)]
    if polygon is None:
        # (s_r, r_t1/F1, r_t2/F2) ∈ SOC: rows -Gx + h
        i3 = 3 * idx
        data = np.concatenate([-1.0 / F1, -1.0 / F2])
        ri = np.concatenate([i3 + 1, i3 + 2])
        ci = np.concatenate([i3 + 1, i3 + 2])
        rows.append(sp.csr_matrix((data, (ri, ci)), shape=(3 * m, n)))
        h = np.zeros(3 * m)
        h[i3] = sl
        rhs.append(h)
        cones += [clarabel.SecondOrderConeT(3)] * m
    else:
        p = int(polygon)
        if p < 3:
            raise ValueError(f"polygon must be >= 3 facets, got {polygon!r}")
        phi = 2.0 * np.pi * np.arange(p) / p + np.pi / p
        rr = np.arange(m * p)
        contact = np.repeat(idx, p)
        # n_j·F⁻¹λ_t ≤ s cos(π/p) with λ_t = -r_t: rows -n_j F⁻¹ on r_t (A r ≤ b)
        c1 = -np.tile(np.cos(phi), m) / F1[contact]
        c2 = -np.tile(np.sin(phi), m) / F2[contact]
        rows.append(sp.csr_matrix((np.concatenate([c1, c2]),
                                   (np.concatenate([rr, rr]),
                                    np.concatenate([3 * contact + 1, 3 * contact + 2]))),
                                  shape=(m * p, n)))
        rhs.append(np.repeat(sl, p) * np.cos(np.pi / p))
        cones.append(clarabel.NonnegativeConeT(m * p))
    A = sp.vstack(rows, format="csc")
    b = np.concatenate(rhs)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = tol
    settings.tol_feas = tol
    settings.max_iter = 400
    if np.isfinite(time_limit):
        settings.time_limit = float(time_limit)
    t0 = time.perf_counter()
    solver = clarabel.DefaultSolver(P, qq, A, b, cones, settings)
    sol = solver.solve()
    wall = time.perf_counter() - t0
    status = str(sol.status)
    r = np.asarray(sol.x) * rs
    rr3 = r.reshape(m, 3)
    return CondensedSolution(lam_n=rr3[:, 0].copy(), lam_t=-rr3[:, 1:].copy(), r=r,
                             status=status, iterations=int(sol.iterations), solve_time=wall)
