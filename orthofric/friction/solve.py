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
               stopping: str = "error") -> CaseRun:
    """Solve the contact QP of a dual: Coulomb by the fixed point (frictionless: one solve),
    or, with nodal slip bounds ``slip`` (local pairs), one Tresca problem (collective).
    ``rtol`` and ``stopping`` as in :func:`orthofric.friction.contact_qp.tolerances`."""
    tol = tolerances(rtol, variant, case.frictionless, stopping)
    cqp = ContactQP(dual, case, constraints, prefix, qp_rtol=tol.qp_rtol,
                    rtol_norm=tol.rtol_norm)
    lam = dual.create_vec()
    if slip is not None:
        result = cqp.solve_tresca(lam, slip)
    else:
        result = cqp.solve_coulomb(lam, variant=variant, rtol=tol.fixed_point, monitor=monitor,
                                   adaptive=tol.adaptive)
    return CaseRun(case, cqp.kind, dual, cqp, lam, result, variant)
