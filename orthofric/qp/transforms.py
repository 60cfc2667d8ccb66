"""Transforms of a QP with a post-solve: the circular variables of Remark 2.1 (an ellipse
constraint becomes a circle by scaling its two variables)."""

from __future__ import annotations

from petsc4py import PETSc

import numpy as np

from orthofric.qp.problem import QPProblem
from orthofric.qp.sets import BoundSet, CircleSet, ConvexSet, EllipseSet, ProductSet


class _ScaledOperator:
    """Shell context for D A D with D diagonal (a PETSc Vec)."""

    def __init__(self, A: PETSc.Mat, D: PETSc.Vec) -> None:
        self.A, self.D = A, D
        self.work = D.duplicate()

    def mult(self, mat: PETSc.Mat, x: PETSc.Vec, y: PETSc.Vec) -> None:
        self.work.pointwiseMult(self.D, x)
        self.A.mult(self.work, y)
        y.pointwiseMult(y, self.D)


class CircularTransform:
    """Remark 2.1: y = D⁻¹x with D = diag(1, ..., a) turns ellipses into circles.

    The transformed problem has Hessian D A D (a shell Mat), linear term D b, Gt scaled to
    D Gt, bounds unchanged and circles of radius g (shared with the original ellipses, so
    radius changes propagate) centred at c/a. Collective.

    Args:
        qp: the problem with ellipse blocks.
    """

    def __init__(self, qp: QPProblem) -> None:
        self.original = qp
        D = qp.create_vec()
        D.set(1.0)
        d = D.array
        blocks: list[ConvexSet] = []
        self.eccentricity = 1.0  # largest semi-axis ratio (local)
        for blk in qp.sets.blocks:
            if isinstance(blk, EllipseSet) and not isinstance(blk, CircleSet):
                d[blk.idx1], d[blk.idx2] = blk.a1, blk.a2
                ratio = np.maximum(blk.a1 / blk.a2, blk.a2 / blk.a1)
                self.eccentricity = max(self.eccentricity, float(np.max(ratio, initial=1.0)))
                circ = CircleSet(blk.idx1, blk.idx2, 0.0, blk.c1 / blk.a1, blk.c2 / blk.a2)
                circ.g = blk.g
                blocks.append(circ)
            elif isinstance(blk, (BoundSet, CircleSet)):
                blocks.append(blk)
            else:
                raise ValueError(f"qp: block type {type(blk).__name__} has no circular form")
        self.D = D
        A = PETSc.Mat().createPython(
            (qp.A.getSizes()[0], qp.A.getSizes()[1]), _ScaledOperator(qp.A, D), comm=qp.A.comm
        )
        A.setUp()
        b = qp.b.duplicate()
        b.pointwiseMult(qp.b, D)
        # G x = G D y: the same Gt with row weights D (no copy of Gt)
        coarse = qp.eq.scaled(D.getArray(readonly=True)) if qp.eq is not None else None
        self.problem = QPProblem(A, b, ProductSet(blocks, qp.sets.n_local), coarse=coarse)

    def to_original(self, y: PETSc.Vec, x: PETSc.Vec) -> None:
        """x = D y."""
        x.pointwiseMult(self.D, y)

    def to_transformed(self, x: PETSc.Vec, y: PETSc.Vec) -> None:
        """y = D⁻¹ x."""
        y.pointwiseDivide(x, self.D)
