"""The Coulomb fixed point around any Tresca solver: the successive approximations (3.2)
s⁰ = 0, s^{k+1} = λ_ν^k, stopped when ‖λ_ν - s‖ ≤ rtol ‖λ_ν‖ (or at a wall-time cap, reported
as such)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)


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
