"""Preconditioning in face (Dostál, *Optimal Quadratic Programming Algorithms*, §5.10): an
approximate inverse M⁻¹ of the Hessian applied only in KPRGP's CG steps on the free
variables, z = R_F M⁻¹ R_F r (R_F zero on the active blocks). The gradient-projection,
expansion and proportioning steps, the curved face's Newton steps (their own diagonal
preconditioner) and the stopping test stay unpreconditioned, so the bounds and ellipses stay
separable and a converged solve means the same with and without.

:class:`Preconditioner` turns the problem's M⁻¹ (a Mat, ``QPProblem.preconditioners``) into
the array map KPRGP calls: as given, under the circular variables y = D⁻¹x (D⁻¹ M⁻¹ D⁻¹),
and for SMALSE-M's inner Hessian PFP + ρQ the projected P M⁻¹ P + Q/ρ (symmetric positive
definite when M⁻¹ is on ker G, so its restriction to any face is).
"""

from __future__ import annotations

from petsc4py import PETSc

import numpy as np

from orthofric.qp.coarse import CoarseSpace


class Preconditioner:
    """z = M⁻¹ r on local arrays (collective: one application of M per call).

    Args:
        M: the approximate inverse (``mult``), in the original variables.
        D: the diagonal of the circular variables x = D y (a Vec), or None.
        eq: the coarse space of the iterated problem (SMALSE-M: P M⁻¹ P + Q/ρ, with P and Q
            of the circular variables' G D under D), or None.
        rho: SMALSE-M's penalty ρ (with ``eq``).

    Attributes:
        count: applications of M so far.
    """

    def __init__(self, M: PETSc.Mat, D: PETSc.Vec | None = None,
                 eq: CoarseSpace | None = None, rho: float = 1.0) -> None:
        if eq is not None and not rho > 0:
            raise ValueError(f"rho: expected a penalty > 0, got {rho!r}")
        self.M, self.D, self.eq, self.rho = M, D, eq, rho
        self.x, self.y = M.createVecRight(), M.createVecLeft()
        self.q = M.createVecRight() if eq is not None else None
        self.count = 0

    def __call__(self, r: np.ndarray) -> np.ndarray:
        x, y = self.x, self.y
        x.getArray()[:] = r
        if self.eq is not None:
            self.eq.range_part(x, self.q)  # Q r
            x.axpy(-1.0, self.q)  # P r
        if self.D is not None:
            x.pointwiseDivide(x, self.D)
        self.M.mult(x, y)
        self.count += 1
        if self.D is not None:
            y.pointwiseDivide(y, self.D)
        if self.eq is not None:
            self.eq.project(y, y)
            y.axpy(1.0 / self.rho, self.q)
        return y.getArray(readonly=True).copy()

    def destroy(self) -> None:
        for v in (self.x, self.y, self.q):
            if v is not None:
                v.destroy()
