"""K⁺ by "schur" (orthofric.feti.kplus, issue 20 item 1): S on the Γ dofs B touches, formed by
MUMPS's Schur complement. On examples/punch (SCOTCH subdomains, Dirichlet dofs eliminated
from K): the coupled columns hold every column of B and leave out part of Γ; F, d and the
recovered u equal those of the sparse solves to rounding; S equals the block of a dense
LAPACK inverse of K + ρEEᵀ; the same solve; the cost model's choice, reported."""

from mpi4py import MPI

import numpy as np
import pytest

from orthofric.feti.kplus import (
    SCHUR_MIN_ENTRIES,
    GeneralisedInverse,
    SubdomainSolvers,
    coupled_positions,
    group_stiffness,
    kplus_cost,
    kplus_plan,
)
from orthofric.feti.tearing import ContactRows, coupled_columns, tear
from tests.feti_helpers import assert_same_dual, punch_duals

COMM = MPI.COMM_WORLD


@pytest.fixture(scope="module")
def duals(punch):
    out = punch_duals(punch, ("sparse", "schur"), COMM)
    yield out
    for dual in out.values():
        dual.destroy()


@pytest.mark.mpi
def test_coupled_columns_hold_b(punch):
    """Every column of B (frictional and frictionless rows, other ranks' rows too) is
    coupled; part of Γ (free surface, eliminated dofs) is not."""
    decomp = punch.decomp
    mask = coupled_columns(decomp, punch.loads)
    lo, hi = decomp.column_range
    assert mask.shape == (hi - lo,)
    for rows in (punch.contact_rows, ContactRows(False)):
        cols = tear(decomp, punch.loads, rows).cols
        seen = np.zeros(decomp.n_columns)
        seen[cols] = 1.0
        COMM.Allreduce(MPI.IN_PLACE, seen)
        assert np.all(mask[seen[lo:hi] > 0]) and np.any(seen[lo:hi] > 0)
    assert COMM.allreduce(int((~mask).sum())) > 0.2 * decomp.n_columns


@pytest.mark.mpi
def test_schur_apply_equals_sparse(duals):
    """F x (three random x), d and the recovered u by S on the coupled dofs equal those by
    the sparse solves to 1e-12 relative; the report counts every subdomain as "schur"."""
    n_local = duals["sparse"].create_vec().getLocalSize()
    x = np.random.default_rng(COMM.rank + 7).standard_normal((3, n_local))
    assert_same_dual(duals["sparse"], duals["schur"], x, 1e-12, 1e-11, COMM)
    report = duals["schur"].solvers.kplus_report()
    assert report["schur"]["subdomains"] == duals["schur"].counts["subdomains"]
    assert report["sparse"]["subdomains"] == report["dense"]["subdomains"] == 0


def test_schur_block_is_dense_inverse(punch):
    """S of "schur" (MUMPS's inverted Schur complement) is the block of (K + ρEEᵀ)⁻¹ on the
    coupled dofs by a dense LAPACK factorisation; K K⁺ K = K for the MUMPS solves."""
    decomp = punch.decomp
    coupled = coupled_positions(decomp, punch.loads)
    rng = np.random.default_rng(3)
    for grp, pos in zip(decomp.groups, coupled, strict=True):
        dofs = grp.surface_dofs if pos is None else grp.surface_dofs[pos]
        k, _ = group_stiffness(decomp, grp, punch.loads)
        partial = GeneralisedInverse(k, grp.kernel, dofs, method="partial")
        dense = GeneralisedInverse(k, grp.kernel, dofs, method="dense").surface_block()
        s = partial.surface_block()
        assert s.shape == (len(dofs), len(dofs))
        assert np.abs(s - dense).max() <= 1e-10 * np.abs(dense).max()
        w = rng.standard_normal((1, len(dofs)))
        assert np.abs(partial.solve_surface(w) - w @ dense).max() <= 1e-10 * np.abs(w @ dense).max()
        kx = k @ rng.standard_normal((k.shape[0], 3))
        assert np.abs(k @ partial.solve(kx) - kx).max() <= 1e-10 * np.abs(kx).max()


def test_same_solution(punch, duals):
    """The contact problem solved with either K⁺: the same u to 1e-8 (the iterations take
    the same path to rounding)."""
    from orthofric.friction.solve import solve_dual

    settings = punch.problem.solver
    before = {h: d.hessian_multiplications for h, d in duals.items()}
    runs = {h: solve_dual(d, punch.case, settings.constraints, settings.variant,
                          settings.rtol, monitor=False, stopping=settings.stopping)
            for h, d in duals.items()}
    used = {h: d.hessian_multiplications - before[h] for h, d in duals.items()}
    assert all(r.result.converged for r in runs.values())
    u = {h: duals[h].recover(r.lam) for h, r in runs.items()}
    assert np.abs(u["sparse"] - u["schur"]).max() <= 1e-8 * np.abs(u["sparse"]).max()
    assert used["sparse"] == used["schur"], used


def test_cost_model_choice(punch):
    """"auto" gives a lone subdomain S on its coupled dofs where the GEMV is faster and S
    not much larger than the factor, sparse solves where S would be as large as Γ or the
    factor is cache-sized; "schur" overrides; check (kplus_plan) reports the same choice as
    the solvers make."""
    entries = 1_300_000  # a 5.5k-dof punch subdomain (n = 8)
    assert kplus_cost(5500, 2400, 1, entries, n_coupled=1000).method == "schur"
    assert kplus_cost(5500, 2400, 1, entries, n_coupled=2400).method == "sparse"
    assert kplus_cost(5500, 2400, 1, entries, "schur", 2400).method == "schur"
    assert kplus_cost(600, 300, 1, SCHUR_MIN_ENTRIES - 1, n_coupled=100).method == "sparse"
    cost = kplus_cost(5500, 2400, 1, entries, n_coupled=1000)
    assert cost.time_schur < cost.time_sparse and cost.setup_schur > 0
    assert cost.nbytes == 8 * (1000**2 + entries)
    solvers = SubdomainSolvers(punch.decomp, punch.loads, COMM)
    plan = kplus_plan(punch.decomp, punch.loads)
    assert [c.method for c in plan] == [op.cost.method for op in solvers.groups.values()]
    assert [op.method for op in solvers.groups.values()] == [c.method for c in plan]
    assert "schur" in [c.method for c in plan]
