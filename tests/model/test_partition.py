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


def test_boxes_make_translates_that_share_one_k_plus(tmp_path):
    """``subdomains = [nx, ny, nz]``: the two beams as gmsh volumes cut into the lattice's
    2 x 1 x 1 cubes per body (level 1) by their centroids: the same primal dofs as the lattice,
    groups of identical translates (the floating cubes one group, each clamped end its own),
    and the same displacement as the SCOTCH cut of the same mesh, to the solver's
    tolerance."""
    from orthofric.benchmarks.refined import general_two_beams
    from orthofric.run import solve_model

    problem_file = general_two_beams(tmp_path / "scotch", 1)
    text = problem_file.read_text()
    assert text.count("subdomains = 2\n") == 2
    boxes_file = problem_file.with_name("boxes.toml")
    boxes_file.write_text(text.replace("subdomains = 2\n", "subdomains = [2, 1, 1]\n"))
    u = {}
    for name, path in (("scotch", problem_file), ("boxes", boxes_file)):
        model = discretise(read_problem(path), MPI.COMM_SELF)
        d = model.decomp
        if name == "boxes":
            assert d.n_subdomains == 4 and d.n_primal_dofs == 15_972  # the lattice's level 1
            assert sorted(len(g.members) for g in d.groups) == [1, 1, 2]
            for s in range(4):  # each box is a 1 x 1 x 1 cube
                x = d.points[np.searchsorted(d.nodes, np.unique(d.cells_of(s)))]
                assert np.allclose(np.ptp(x, axis=0), 1.0)
        run, _, _ = solve_model(model, MPI.COMM_SELF, monitor=False)
        assert run.result.converged
        u_all = run.dual.recover(run.lam)
        x, body = d.replicate(d.points), d.replicate(d.node_body)
        u[name] = u_all[np.lexsort((x[:, 0], x[:, 1], x[:, 2], body))]  # by body, position
        run.lam.destroy()
        run.dual.destroy()
    scale = np.abs(u["scotch"]).max()
    assert u["boxes"].shape == u["scotch"].shape and scale > 0
    assert np.abs(u["boxes"] - u["scotch"]).max() <= 1e-3 * scale


def test_refuses_bad_boxes():
    from orthofric.model.problem import Body, ProblemError

    for bad in ([2, 1], [2, 0, 1], [2, 1.5, 1], [True, 1, 1]):
        with pytest.raises(ProblemError, match=r"body 'b': subdomains: expected \[nx, ny, nz\]"):
            Body("b", 2.1e11, 0.3, subdomains=bad)
