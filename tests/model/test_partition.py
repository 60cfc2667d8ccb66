"""The partition of a user's mesh is the same in every run (SCOTCH with one thread)."""

from __future__ import annotations

from mpi4py import MPI

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orthofric.model.discretise import discretise
from orthofric.model.problem import read_problem

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import hashlib
import numpy as np
from mpi4py import MPI
from orthofric.model.discretise import discretise
from orthofric.model.problem import read_problem
d = discretise(read_problem("examples/punch/problem.toml"), MPI.COMM_SELF).decomp
h = hashlib.sha1(np.ascontiguousarray(d.nodes).tobytes())
for s in d.subdomains:
    h.update(np.ascontiguousarray(d.cells_of(s)).tobytes())
print(d.n_subdomains, d.n_primal_dofs, h.hexdigest())
"""


def test_same_partition_in_every_run():
    env = {k: v for k, v in os.environ.items() if k != "SCOTCH_PTHREAD_NUMBER"}
    env["PYTHONPATH"] = str(ROOT)
    runs = [subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, timeout=300,
                           capture_output=True, text=True, check=True).stdout.split()[-3:]
            for _ in range(3)]
    assert runs[0] == runs[1] == runs[2], runs


def test_balanced_ranges_split_the_cost_evenly():
    """Contiguous blocks whose summed costs are nearly equal, at least one subdomain each;
    equal costs give the blocks of equal counts."""
    from orthofric.feti.decomposition import balanced_ranges, block_ranges

    assert np.array_equal(balanced_ranges(np.ones(34), 2), block_ranges(34, 2))
    costs = np.r_[np.full(10, 3.0), np.ones(30)]  # 30 + 30: the first 10 weigh as the rest
    assert np.array_equal(balanced_ranges(costs, 2), [0, 10, 40])
    skew = np.r_[100.0, np.ones(5)]  # one heavy subdomain: alone, the others share the rest
    assert np.array_equal(balanced_ranges(skew, 3), [0, 1, 2, 6])
    r = balanced_ranges(np.random.default_rng(0).uniform(0.1, 2.0, 50), 4)
    assert r[0] == 0 and r[-1] == 50 and np.all(np.diff(r) >= 1)


@pytest.mark.mpi
def test_ranks_hold_blocks_of_equal_estimated_cost():
    """On P ranks, examples/punch's subdomains (SCOTCH cut, some with S on their coupled
    dofs, some by solves) go to the ranks in blocks of near-equal estimated cost
    (``discretise.subdomain_costs``), whose estimate of the coupled dofs is the count B
    touches (``kplus.coupled_positions``) for each lone subdomain."""
    from orthofric.feti.decomposition import balanced_ranges
    from orthofric.feti.kplus import coupled_positions, global_members, subdomain_cost
    from orthofric.model import discretise as dm

    comm = MPI.COMM_WORLD
    problem = read_problem(ROOT / "examples/punch/problem.toml")
    costs = None
    if comm.rank == 0:
        src = dm.MeshSource()
        costs = src.costs(dm._check(problem, *src.checked(problem)), problem.solver.dirichlet)
    costs = comm.bcast(costs)
    model = discretise(problem, comm)
    decomp = model.decomp
    if comm.size > 1:
        assert np.array_equal(decomp.ranges, balanced_ranges(costs, comm.size))
    members = global_members(decomp)
    for grp, pos in zip(decomp.groups, coupled_positions(decomp, model.loads, members),
                        strict=True):
        if pos is not None:  # a lone subdomain: the estimate's cost is the exact one's
            assert costs[grp.members[0]] == pytest.approx(subdomain_cost(grp.n_dofs, len(pos)))
