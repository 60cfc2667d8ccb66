"""Helpers of the tests of orthofric.feti."""

import numpy as np


def apply_f(dual, x: np.ndarray) -> np.ndarray:
    """F x on this rank's rows (x: this rank's block of λ), as a numpy array."""
    xv, yv = dual.create_vec(), dual.create_vec()
    xv.getArray()[:] = x
    dual.F.mult(xv, yv)
    out = yv.getArray(readonly=True).copy()
    xv.destroy()
    yv.destroy()
    return out


def punch_duals(punch, methods, comm) -> dict:
    """The dual of examples/punch (the ``punch`` fixture) with K⁺ applied each way of
    ``methods`` (``kplus``), by method."""
    from orthofric.feti.dual import DualProblem
    from orthofric.feti.kplus import SubdomainSolvers

    return {how: DualProblem(SubdomainSolvers(punch.decomp, punch.loads, comm, kplus=how),
                             punch.contact_rows) for how in methods}


def assert_same_dual(a, b, x: np.ndarray, rtol_f: float, rtol_u: float, comm) -> None:
    """F x (each row of x), d (both to ``rtol_f`` of their largest entry over the ranks) and
    the u recovered from λ = x[0] (to ``rtol_u``, on this rank) agree between duals a and b
    of the same problem."""
    from mpi4py import MPI

    def largest(v: np.ndarray) -> float:
        return comm.allreduce(float(np.abs(v).max(initial=0.0)), op=MPI.MAX)

    for xi in x:
        fa, fb = apply_f(a, xi), apply_f(b, xi)
        assert largest(fa - fb) <= rtol_f * largest(fa)
    da, db = (dual.d.getArray(readonly=True) for dual in (a, b))
    assert largest(da - db) <= rtol_f * largest(da)
    lam = a.create_vec()
    lam.getArray()[:] = x[0]
    ua, ub = (dual.recover(lam) for dual in (a, b))
    assert np.abs(ua - ub).max() <= rtol_u * np.abs(ua).max()
    lam.destroy()
