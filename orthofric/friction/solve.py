"""Solve the contact QP of a dual (``solve_dual``): Coulomb by the fixed point (frictionless:
one solve), or one Tresca problem with given slip bounds; the result is a ``CaseRun``."""

from __future__ import annotations

from petsc4py import PETSc

from dataclasses import dataclass

import numpy as np

from orthofric.feti.dual import DualProblem
from orthofric.friction.contact_qp import (
    ContactQP,
    FrictionResult,
    tolerances,
)
from orthofric.friction.law import FrictionLaw


@dataclass
class CaseRun:
    """A solved friction case: the dual, its QP, λ and the solver's result."""

    case: FrictionLaw
    constraints: str
    dual: DualProblem
    contact: ContactQP
    lam: PETSc.Vec
    result: FrictionResult
    variant: str = "exact"


def solve_dual(dual: DualProblem, case: FrictionLaw, constraints: str = "ellipse",
               variant: str = "exact", rtol: float = 1e-4, prefix: str = "",
               monitor: bool = True, slip: np.ndarray | None = None,
               stopping: str = "error", lam0: PETSc.Vec | None = None,
               carry: bool = True, precision: str | None = None) -> CaseRun:
    """Solve the contact QP of a dual: Coulomb by the fixed point (frictionless: one solve),
    or, with nodal slip bounds ``slip`` (local pairs), one Tresca problem (collective).
    ``rtol`` and ``stopping`` as in :func:`orthofric.friction.contact_qp.tolerances`;
    ``lam0``: a start (λ of the previous load step, on a dual of the same rows): the first
    QP solve starts from it and Coulomb's first slip bound is its λ_ν; ``carry``: Coulomb's
    sliding pairs carried onto the new ellipses between steps (``ContactQP.solve_coulomb``);
    ``precision``: how F applies its dense S (``DualProblem.set_precision``; None: as the
    dual has it)."""
    tol = tolerances(rtol, variant, case.frictionless, stopping)
    if precision is not None:
        dual.set_precision(precision)
    cqp = ContactQP(dual, case, constraints, prefix, qp_rtol=tol.qp_rtol,
                    rtol_norm=tol.rtol_norm)
    lam = dual.create_vec()
    if lam0 is not None:
        if lam0.getSizes() != lam.getSizes():
            raise ValueError(f"lam0: expected the layout of the dual's λ {lam.getSizes()}, "
                             f"got {lam0.getSizes()}")
        lam.getArray()[:] = lam0.getArray(readonly=True)
    if slip is not None:
        result = cqp.solve_tresca(lam, slip, x0=lam if lam0 is not None else None)
    elif cqp.cone is None:
        result = cqp.solve_tresca(lam, x0=lam if lam0 is not None else None)
    else:
        result = cqp.solve_coulomb(lam, variant=variant, rtol=tol.fixed_point, monitor=monitor,
                                   adaptive=tol.adaptive, warm=lam0 is not None, carry=carry)
    return CaseRun(case, cqp.kind, dual, cqp, lam, result, variant)
