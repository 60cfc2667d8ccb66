"""The Coulomb fixed point around any Tresca solver: the successive approximations (3.2)
s⁰ = 0, s^{k+1} = max(λ_ν^k, 0), stopped when ‖λ_ν^k - s^k‖ ≤ rtol ‖λ_ν^k‖, or with
``contraction`` when the a-posteriori bound of a contraction, ρ/(1 - ρ) times that change,
is (or at a wall-time cap, reported as such). One driver for ContactQP.solve_coulomb (both
variants), the Clarabel reference and the baselines."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")

CONTRACTION_FROM = 3
"""``contraction``: the bound is used from this step on (two measured ratios of changes)."""

CONVERGED = "CONVERGED_FIXED_POINT"
MAX_STEPS = "DIVERGED_MAX_STEPS"
CAPPED = "CAPPED_TIME_LIMIT"


@dataclass(frozen=True)
class FixedPointResult(Generic[T]):
    """Outcome of :func:`coulomb_fixed_point`.

    Attributes:
        solution: the last Tresca solution (whatever the Tresca solver returns).
        steps: slip bounds tried (Tresca problems; a refined solve is the same step).
        converged: the slip test passed on a final solve.
        reason: ``CONVERGED``, ``MAX_STEPS``, ``CAPPED`` or the caller's failure reason.
        slip_change: last ‖λ_ν - s‖ / ‖λ_ν‖.
        wall_time: seconds.
    """

    solution: T
    steps: int
    converged: bool
    reason: str
    slip_change: float
    wall_time: float

    @property
    def capped(self) -> bool:
        """Stopped by the wall-time cap (then not converged)."""
        return self.reason == CAPPED


def coulomb_fixed_point(tresca: Callable[[np.ndarray], T], m: int, rtol: float,
                        lam_n: Callable[[T], np.ndarray] = lambda sol: sol.lam_n,
                        max_steps: int = 200, time_limit: float = np.inf, *,
                        norm: Callable[[np.ndarray], float] = np.linalg.norm,
                        final: Callable[[T], bool] | None = None,
                        refine: Callable[[T], T] | None = None,
                        failure: Callable[[int, T], str | None] | None = None,
                        observe: Callable[[int, T, float], None] | None = None,
                        s0: np.ndarray | None = None,
                        contraction: bool = False,
                        ) -> FixedPointResult[T]:
    """Successive approximations s⁰ = 0 (or ``s0``, e.g. λ_ν of the previous load step),
    s^{k+1} = max(λ_ν(s^k), 0) around ``tresca(slip)`` (``m`` local slip bounds).

    Stops, converged, when ‖λ_ν^k - s^k‖ ≤ rtol ‖λ_ν^k‖ on a solve that ``final`` accepts
    (default: every solve); else after ``max_steps`` solves, when ``failure(step, sol)`` names
    a reason, or when the elapsed time exceeds ``time_limit`` (capped).

    Hooks (all optional):
        norm: the norm of the test (collective for distributed slip bounds).
        final: whether a solve may conclude the iteration (e.g. solved to the final tolerance).
        refine: when the slip test passes on a solve ``final`` refuses, continue that solve
            with the same slip bound (same step; it counts as a solve); without it the
            iteration goes on with the next slip bound.
        failure: a reason to stop, not converged (e.g. the Tresca solver failed).
        observe: called after every solve with (step, solution, slip change): monitors,
            counts and histories.
        contraction: test the error bound of a contraction instead of the change: with the
            contraction factor ρ estimated by the larger of the last two ratios of changes
            (from step CONTRACTION_FROM on), ‖λ_ν^* - λ_ν^k‖ ≤ ρ/(1 - ρ) ‖λ_ν^k - s^k‖, so the
            test is change · min(1, ρ/(1 - ρ)) ≤ rtol ‖λ_ν^k‖ (never looser than the change
            alone where ρ ≥ ½). It ends a step early where the iteration contracts fast (the
            punch: ρ ≈ 0.1, one Tresca problem fewer).
    """
    t0 = time.perf_counter()
    s = np.zeros(m) if s0 is None else np.maximum(np.asarray(s0, dtype=float), 0.0)
    if s.shape != (m,):
        raise ValueError(f"s0: expected {m} slip bounds, got shape {s.shape}")
    sol, change, step, again = None, np.inf, 0, False
    reason, converged = MAX_STEPS, False
    changes: list[float] = []  # of the steps before this one (a refined solve is the same step)
    for _ in range(max_steps):
        if again:
            sol = refine(sol)
        else:
            step += 1
            sol = tresca(s)
        ln = np.asarray(lam_n(sol))
        change = float(norm(ln - s) / max(norm(ln), np.finfo(float).tiny))
        test = (change * bound_factor(contraction_factor(changes + [change])) if contraction
                else change)
        if observe is not None:
            observe(step, sol, change)
        why = failure(step, sol) if failure is not None else None
        if why:
            reason = why
            break
        ok = final is None or final(sol)
        if ok and test <= rtol:
            converged, reason = True, CONVERGED
            break
        if time.perf_counter() - t0 > time_limit:
            reason = CAPPED
            break
        again = refine is not None and test <= rtol
        if not again:
            s = np.maximum(ln, 0.0)
            changes.append(change)
    return FixedPointResult(sol, step, converged, reason, change, time.perf_counter() - t0)


def contraction_factor(changes: list[float]) -> float | None:
    """The contraction factor ρ of the successive approximations as measured by the slip
    changes of successive steps: the larger of the last two ratios (None before step
    CONTRACTION_FROM)."""
    if len(changes) < CONTRACTION_FROM:
        return None
    c = changes[-CONTRACTION_FROM:]
    tiny = np.finfo(float).tiny
    return max(c[1] / max(c[0], tiny), c[2] / max(c[1], tiny))


def bound_factor(rho: float | None) -> float:
    """min(1, ρ/(1 - ρ)): the error bound of a contraction per unit change (1 where ρ is
    unknown or ≥ ½)."""
    return 1.0 if rho is None or rho >= 0.5 else rho / (1.0 - rho)
