"""Projected conjugate gradients for the equality-constrained dual min ½λᵀFλ - λᵀd, Gλ = e.

All constraints are treated as equalities (no bounds, no cones), so this solves TFETI with the
contact rows acting as bilateral gluing: the check of the tearing, and a baseline. The natural
coarse projector P = I - Gᵀ(GGᵀ)⁻¹G keeps the iterates on λ₀ + Ker G, λ₀ = Gᵀ(GGᵀ)⁻¹e.
"""

from __future__ import annotations

from petsc4py import PETSc

import logging
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from orthofric.feti.dual import DualProblem
    from orthofric.qp.coarse import CoarseSpace


log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PCGResult:
    """Outcome of ``projected_cg``: reason > 0 converged, < 0 not converged."""

    reason: int
    iterations: int
    hessian_multiplications: int
    residual: float
    history: tuple[float, ...]
    wall_time: float


def projected_cg(
    F: PETSc.Mat,
    d: PETSc.Vec,
    coarse: CoarseSpace,
    lam: PETSc.Vec,
    rtol: float = 1e-10,
    max_it: int = 2000,
) -> PCGResult:
    """Minimise ½λᵀFλ - λᵀd on Gλ = e by CG on P F P (collective), λ overwritten; G, e and
    P from ``coarse``.

    Starts from λ₀ = Gᵀ(GGᵀ)⁻¹e; stops when ‖P(Fλ - d)‖ ≤ rtol ‖P d‖. F may be singular on
    Ker G (redundant rows) as long as the system is consistent.
    """
    if not (np.isfinite(rtol) and rtol > 0.0):
        raise ValueError(f"rtol must be a positive tolerance, got {rtol!r}")
    if max_it < 1:
        raise ValueError(f"max_it must be >= 1, got {max_it!r}")
    start = time.perf_counter()
    g, p, fp = d.duplicate(), d.duplicate(), d.duplicate()
    coarse.project(d, g)
    norm0 = g.norm()
    coarse.least_norm(lam)
    F.mult(lam, g)
    g.axpy(-1.0, d)
    coarse.project(g, g)
    g.copy(p)
    gg = g.dot(g)
    history = [np.sqrt(gg)]
    n_mult, it, reason = 1, 0, -1
    while True:
        if np.sqrt(gg) <= rtol * norm0:
            reason = 1
            break
        if it >= max_it:
            break
        F.mult(p, fp)
        n_mult += 1
        alpha = gg / p.dot(fp)
        lam.axpy(-alpha, p)
        g.axpy(-alpha, fp)
        coarse.project(g, g)
        gg_new = g.dot(g)
        p.aypx(gg_new / gg, g)
        gg = gg_new
        it += 1
        history.append(np.sqrt(gg))
    for v in (g, p, fp):
        v.destroy()
    result = PCGResult(reason, it, n_mult, float(np.sqrt(gg) / norm0), tuple(history),
                       time.perf_counter() - start)
    log.info("projected_cg: reason %d, %d iterations, relative residual %.2e", reason, it,
             result.residual)
    return result


def solve_equality_dual(dual: DualProblem, rtol: float = 1e-10, max_it: int = 2000
                        ) -> tuple[PETSc.Vec, PCGResult]:
    """Solve a ``dual.DualProblem`` with every row as an equality (contact rows = gluing).

    Collective. Returns λ and the CG record; u follows from ``dual.recover(λ)``.
    """
    lam = dual.create_vec()
    result = projected_cg(dual.F, dual.d, dual.coarse, lam, rtol=rtol, max_it=max_it)
    return lam, result
