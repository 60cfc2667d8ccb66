"""PETSc log events of orthofric's parts (issue 11, item 5) and the peak memory per rank in
the summary: the F event counts exactly the F applications that the solver's own counters
report (solve and set-up), the coarse and projection events run during a solve."""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import pytest

from orthofric.benchmarks.two_beams.study import run_case
from orthofric.post import run_summary
from orthofric.profiling import EVENTS, event

COMM = MPI.COMM_WORLD


def _counts() -> dict[str, int]:
    return {k: event(k).getPerfInfo()["count"] for k in EVENTS}


@pytest.mark.mpi
def test_events_count_the_work(scene1):
    PETSc.Log.begin()
    before = _counts()
    run = run_case(scene1, "d", monitor=False)
    res = run.result
    after = _counts()
    delta = {k: after[k] - before[k] for k in EVENTS}
    assert res.converged
    # every F application of the solve and of its set-up (norm estimate, symmetry probe)
    assert delta["F"] == res.hessian_multiplications + res.hessian_multiplications_setup
    assert delta["setup_dual"] == 1
    assert delta["coarse"] > 0 and delta["projection"] >= res.iterations
    assert all(event(k).getName() == EVENTS[k] for k in EVENTS)
    u = run.dual.recover(run.lam)
    summary = run_summary(run, u, scene1.setup_time, 0.0, **scene1.summary_entries)
    peak = summary["peak_memory_per_rank_gb"]
    assert len(peak) == COMM.size and all(0.05 < p < 24.0 for p in peak)
    assert "peak_memory_per_rank_gb" in summary["units"]
    run.lam.destroy()
    run.dual.destroy()
