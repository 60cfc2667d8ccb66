"""Projected conjugate gradients for the equality-constrained dual min ½λᵀFλ - λᵀd, Gλ = e.

All constraints are treated as equalities (no bounds, no cones), so this solves TFETI with the
contact rows acting as bilateral gluing: the check of the tearing, and a baseline. The natural
coarse projector P = I - Gᵀ(GGᵀ)⁻¹G keeps the iterates on λ₀ + Ker G, λ₀ = Gᵀ(GGᵀ)⁻¹e.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
import time
from dataclasses import dataclass

from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

if TYPE_CHECKING:
    from orthofric.dual import DualProblem

log = logging.getLogger(__name__)


class CoarseProjector:
    """P = I - Gᵀ(GGᵀ)⁻¹G with Gᵀ a distributed AIJ matrix and GGᵀ dense replicated.

    Args:
        gt: Gᵀ (n_dual x n_eq, rows distributed as λ).
        ggt: G Gᵀ (n_eq x n_eq), the same on every rank.
        comm: communicator of ``gt``.
    """

    def __init__(self, gt: PETSc.Mat, ggt: np.ndarray, comm: MPI.Comm) -> None:
        self.gt, self.comm = gt, comm
        self._factor = scipy.linalg.cho_factor(ggt)
        self._c = gt.createVecRight()
        self._lo, self._hi = self._c.getOwnershipRange()
        self._tmp = gt.createVecLeft()

    def _coarse_solve(self, rhs: np.ndarray) -> PETSc.Vec:
        self._c.getArray()[:] = scipy.linalg.cho_solve(self._factor, rhs)[self._lo:self._hi]
        return self._c

    def particular(self, e: np.ndarray, out: PETSc.Vec) -> None:
        """out = Gᵀ(GGᵀ)⁻¹ e, the least-norm solution of Gλ = e (collective)."""
        self.gt.mult(self._coarse_solve(e), out)

    def apply(self, x: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = P x (collective; out may be x)."""
        self.gt.multTranspose(x, self._c)
        rhs = np.concatenate(self.comm.allgather(self._c.getArray(readonly=True)))
        self.gt.mult(self._coarse_solve(rhs), self._tmp)
        if out.handle != x.handle:
            x.copy(out)
        out.axpy(-1.0, self._tmp)

    def destroy(self) -> None:
        """Free the work vectors (collective)."""
        self._c.destroy()
        self._tmp.destroy()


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
    projector: CoarseProjector,
    e: np.ndarray,
    lam: PETSc.Vec,
    rtol: float = 1e-10,
    max_it: int = 2000,
) -> PCGResult:
    """Minimise ½λᵀFλ - λᵀd on Gλ = e by CG on P F P (collective), λ overwritten.

    Starts from λ₀ = Gᵀ(GGᵀ)⁻¹e; stops when ‖P(Fλ - d)‖ ≤ rtol ‖P d‖. F may be singular on
    Ker G (redundant rows) as long as the system is consistent.
    """
    if not (np.isfinite(rtol) and rtol > 0.0):
        raise ValueError(f"rtol must be a positive tolerance, got {rtol!r}")
    if max_it < 1:
        raise ValueError(f"max_it must be >= 1, got {max_it!r}")
    start = time.perf_counter()
    g, p, fp = d.duplicate(), d.duplicate(), d.duplicate()
    projector.apply(d, g)
    norm0 = g.norm()
    projector.particular(e, lam)
    F.mult(lam, g)
    g.axpy(-1.0, d)
    projector.apply(g, g)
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
        projector.apply(g, g)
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
    projector = CoarseProjector(dual.Gt, dual.GGt, dual.comm)
    lam = dual.create_vec()
    result = projected_cg(dual.F, dual.d, projector, dual.e, lam, rtol=rtol, max_it=max_it)
    projector.destroy()
    return lam, result
