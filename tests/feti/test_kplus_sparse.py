"""K⁺ applied by sparse solves (orthofric.feti.kplus, issue 20 item 1): on a decomposition of
non-identical subdomains (examples/punch, cut by SCOTCH) F and d by sparse solves on Γ equal
those by the dense S to rounding, the sparse K⁺ is a generalised inverse, the cost model keeps
S for the two beams' identical cubes and drops it for lone subdomains, and a bad ``kplus`` is
refused by name."""

from mpi4py import MPI

import numpy as np
import pytest

from orthofric.feti.kplus import (
    GeneralisedInverse,
    SubdomainSolvers,
    global_members,
    group_stiffness,
    kplus_cost,
    kplus_plan,
)
from tests.feti_helpers import assert_same_dual, punch_duals

COMM = MPI.COMM_WORLD


@pytest.mark.mpi
def test_sparse_apply_equals_dense(punch):
    """F λ, d and the recovered u by sparse solves equal those by the dense S (rounding)."""
    duals = punch_duals(punch, ("dense", "sparse"), COMM)
    assert all(op.method == "dense" for op in duals["dense"].solvers.groups.values())
    assert all(op.method == "sparse" and op.schur is None
               for op in duals["sparse"].solvers.groups.values())
    n_local = duals["dense"].create_vec().getLocalSize()
    x = np.random.default_rng(COMM.rank).standard_normal((3, n_local))
    assert_same_dual(duals["dense"], duals["sparse"], x, 1e-10, 1e-9, COMM)
    report = duals["sparse"].solvers.kplus_report()
    assert report["option"] == "sparse" and report["dense"]["subdomains"] == 0
    assert report["sparse"]["subdomains"] == punch.decomp.n_subdomains
    assert report["sparse"]["memory_gb"] > 0
    for dual in duals.values():
        dual.destroy()


def test_sparse_generalised_inverse(punch):
    """K K⁺ K = K and K⁺ symmetric on random vectors, for the sparse factor of each group;
    its solve_surface is the block of its solve, and surface_block its S. K is the group's
    (``group_stiffness``: with the Dirichlet dofs eliminated, of a smaller kernel, where the
    subdomain touches a support)."""
    decomp = punch.decomp
    rng = np.random.default_rng(2)
    assert any(grp.n_kernel < 6 for grp in decomp.groups)
    for grp in decomp.groups:
        k, _ = group_stiffness(decomp, grp, punch.loads)
        kplus = GeneralisedInverse(k, grp.kernel, grp.surface_dofs, method="sparse")
        kx = k @ rng.standard_normal((k.shape[0], 5))
        y = kplus.solve(kx)
        assert np.abs(k @ y - kx).max() <= 1e-10 * np.abs(kx).max()
        assert np.allclose(kx.T @ y, y.T @ kx, rtol=1e-10, atol=0)
        w = rng.standard_normal((3, len(grp.surface_dofs)))
        rhs = np.zeros((k.shape[0], 3))
        rhs[grp.surface_dofs] = w.T
        ref = kplus.solve(rhs)[grp.surface_dofs].T
        assert np.abs(kplus.solve_surface(w) - ref).max() <= 1e-12 * np.abs(ref).max()
        dense = GeneralisedInverse(k, grp.kernel, grp.surface_dofs, method="dense")
        s = dense.surface_block()
        assert np.abs(kplus.surface_block() - s).max() <= 1e-10 * np.abs(s).max()
        assert np.abs(kplus.solve_surface(w) - w @ s).max() <= 1e-10 * np.abs(w @ s).max()


def test_cost_model_choices(scene1, punch):
    """Dense S for the two beams' identical cubes (level 1, 4 of them; level 2, 32), sparse
    solves for the punch's lone subdomains; the same choice on any number of ranks (members
    counted over all ranks)."""
    assert all(op.method == "dense" for op in scene1.solvers.groups.values())
    assert global_members(scene1.solvers.decomp) == [4]
    assert scene1.solvers.kplus_report()["dense"]["subdomains"] == 4
    cube = scene1.solvers.decomp.groups[0]
    plan = kplus_plan(scene1.solvers.decomp, scene1.model.loads)
    assert [c.method for c in plan] == ["dense"]
    assert plan[0].bytes_dense > plan[0].bytes_sparse  # S pays in time, not in memory
    assert kplus_cost(cube.n_dofs, len(cube.surface_dofs), 32, plan[0].factor_entries
                      ).method == "dense"
    solvers = SubdomainSolvers(punch.decomp, punch.loads, COMM)
    # lone subdomains never keep the S of their whole Γ: sparse solves, or since "schur"
    # (test_kplus_schur.py) S on the Γ dofs B touches where that pays
    assert all(op.method in ("sparse", "schur") for op in solvers.groups.values())
    # a single large subdomain: S of 8 n_Γ² bytes is never worth its GEMV
    assert kplus_cost(40000, 12000, 1, 4 * 10**7).method == "sparse"
    assert kplus_cost(40000, 12000, 1, 4 * 10**7, "dense").method == "dense"


def test_bad_kplus_refused(scene1):
    """kplus other than auto, dense, sparse: refused by name, in the problem file too."""
    from orthofric.model.problem import ProblemError, SolverSettings

    with pytest.raises(ValueError, match="kplus: expected one of"):
        SubdomainSolvers(scene1.solvers.decomp, scene1.model.loads, kplus="cholmod")
    with pytest.raises(ValueError, match="kplus: expected one of"):
        kplus_cost(10, 5, 1, 100, method="lapack")
    with pytest.raises(ProblemError, match="solver: kplus: expected one of"):
        SolverSettings(kplus="Dense")
    with pytest.raises(ValueError, match="kplus: the reused solvers"):
        SubdomainSolvers(scene1.solvers.decomp, scene1.model.loads, reuse=scene1.solvers,
                         kplus="sparse")


@pytest.mark.mpi
def test_memory_estimate_and_refusal(punch, monkeypatch):
    """The estimate covers what the factors take (FILL n^(4/3) entries against the real
    factors) plus the base, and a run that will not fit is refused before the set-up, saying
    what to change."""
    from orthofric.feti import kplus as kp

    solvers = SubdomainSolvers(punch.decomp, punch.loads, COMM)
    report = solvers.kplus_report()
    kept = COMM.allreduce(sum(op.nbytes for op in solvers.groups.values()), op=MPI.MAX)
    need = kp.memory_estimate(punch.decomp)
    assert kp.BASE_BYTES + 0.5 * kept < need < kp.BASE_BYTES + 4 * kept + 2**28, report
    monkeypatch.setattr(kp, "available_memory", lambda comm: need / 2)
    with pytest.raises(MemoryError, match="more subdomains"):
        kp.check_memory(punch.decomp)
