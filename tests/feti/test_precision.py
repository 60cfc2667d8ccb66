"""Precision "auto" and the float32 S of "schur" (orthofric.feti.precision, issue 21 item 3).

The rule: mixed exactly where the cost model's S products take at least
``MIXED_MIN_S_SECONDS`` and half of F; a group's modelled time weighted by its members on the
rank. On examples/punch with ``kplus`` "schur": F_single applies float32 copies of the lone
subdomains' S (SSYMV) within float32 rounding of F, their bytes counted by the report and the
memory estimate; "auto" keeps this small problem, and the two beams' level 1, in double."""

from mpi4py import MPI

import numpy as np
import pytest

from orthofric.feti.dual import DualProblem
from orthofric.feti.kplus import kplus_cost, memory_estimate
from orthofric.feti.precision import (
    MIXED_MIN_S_SECONDS,
    auto_precision,
    resolve,
    s_seconds,
    single_bytes,
)
from orthofric.feti.tearing import ContactRows
from tests.feti_helpers import apply_f, punch_duals

COMM = MPI.COMM_WORLD


@pytest.fixture(scope="module")
def schur_dual(punch):
    dual = punch_duals(punch, ("schur",), COMM)["schur"]
    yield dual
    dual.destroy()


def test_auto_rule():
    """Mixed where the S products take ≥ MIXED_MIN_S_SECONDS and half of F's time; the
    modelled times summed with each group's share of members on the rank."""
    t = MIXED_MIN_S_SECONDS
    assert auto_precision(t, t) == "mixed" and auto_precision(t, 1.01 * t) == "double"
    assert auto_precision(0.99 * t, 0.0) == "double" and auto_precision(10 * t, 0) == "mixed"
    assert resolve("double", 10 * t, 0.0) == "double" and resolve("auto", 10 * t, 0) == "mixed"
    with pytest.raises(ValueError, match="precision: expected one of"):
        resolve("half", 0.0, 0.0)
    dense = kplus_cost(3993, 1000, 8, 10**6, "dense")
    sparse = kplus_cost(3993, 1000, 8, 10**6, "sparse")
    schur = kplus_cost(5000, 2000, 1, 2 * 10**6, "schur", n_coupled=900)
    self_comm = MPI.COMM_SELF
    s, solves = s_seconds([(dense, 4), (sparse, 8), (schur, 1)], self_comm)
    assert s == pytest.approx(0.5 * dense.time_dense + schur.time_schur, rel=1e-14)
    assert solves == pytest.approx(sparse.time_sparse, rel=1e-14)
    groups = [(dense, 4), (sparse, 8), (schur, 1)]
    assert single_bytes(groups, "double") == 0
    assert single_bytes(groups, "mixed") == 4 * 1000**2 + 4 * 900**2


@pytest.mark.mpi
def test_schur_single_is_f_to_float32_rounding(schur_dual, punch):
    """Under mixed, F_single applies float32 copies of the S of "schur" (4 n² bytes each),
    within float32 rounding of F and not equal to it; F itself unchanged; "auto" is double
    here (S products well under MIXED_MIN_S_SECONDS)."""
    dual = schur_dual
    ops = [op for op in dual.solvers.groups.values() if op.method == "schur"]
    assert COMM.allreduce(len(ops)) > 0
    rng = np.random.default_rng(3 + COMM.rank)
    x = rng.standard_normal(dual.create_vec().getLocalSize())
    fx = apply_f(dual, x)
    dual.set_precision("auto")
    assert dual.precision == "double" and dual.F_single is None
    assert dual.s_time < MIXED_MIN_S_SECONDS
    dual.set_precision("mixed")
    report = dual.precision_report()
    assert report["option"] == "mixed" and report["asked"] == "mixed"
    assert report["single_s_bytes"] == COMM.allreduce(sum(4 * len(op.coupled) ** 2
                                                          for op in ops))
    assert np.array_equal(apply_f(dual, x), fx)
    xv, zv = dual.create_vec(), dual.create_vec()
    xv.getArray()[:] = x
    dual.F_single.mult(xv, zv)
    diff = COMM.allreduce(float(np.sum((zv.getArray() - fx) ** 2)))
    rel = np.sqrt(diff / COMM.allreduce(float(np.sum(fx**2))))
    assert 1e-9 < rel < 1e-5
    xv.destroy()
    zv.destroy()
    dual.set_precision("double")
    if COMM.size == 1:  # the estimate is the busiest rank's: exact difference serially
        extra = (memory_estimate(punch.decomp, "schur", punch.loads, "mixed")
                 - memory_estimate(punch.decomp, "schur", punch.loads, "double"))
        n_b = [c.n_coupled for c in (op.cost for op in ops)]
        assert extra == 4 * sum(n * n for n in n_b)
        assert memory_estimate(punch.decomp, "schur", punch.loads, "auto") == \
            memory_estimate(punch.decomp, "schur", punch.loads, "double")


@pytest.mark.mpi
def test_auto_is_double_at_level_1(scene1):
    """Table 1's level 1 keeps float64 S under "auto" (its counts are those of double)."""
    dual = DualProblem(scene1.solvers, ContactRows())
    dual.set_precision("auto")
    report = dual.precision_report()
    assert report["option"] == "double" and report["asked"] == "auto"
    assert 0 < dual.s_time < MIXED_MIN_S_SECONDS and dual.F_single is None
    dual.destroy()
