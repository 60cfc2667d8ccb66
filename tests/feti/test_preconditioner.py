"""The TFETI dual's preconditioners (feti.preconditioner) applied in face (``-qps_pc``): the
Dirichlet operator's closed form, M⁻¹ symmetric and positive on ker G, the same solution as
without it, fewer F applications where F is ill-conditioned."""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import numpy as np
import pytest
import scipy.sparse as sp

from orthofric.benchmarks.two_beams.cases import get_friction_case
from orthofric.benchmarks.two_beams.study import run_case
from orthofric.feti.dual import DualProblem
from orthofric.feti.preconditioner import DualPreconditioner, _SchurOperator
from orthofric.qp.testing import gather

COMM = MPI.COMM_WORLD
PREFIX = "pc_"


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "solves"])
def test_schur_is_inverse_of_the_kplus_block(dense):
    """S = K_tt - K_tI K_II⁻¹ K_It is the inverse of (K⁻¹)_tt (K SPD): what makes the
    Dirichlet M⁻¹ exact for one subdomain per body with matching contact."""
    rng = np.random.default_rng(0)
    n = 40
    lap = sp.diags([-np.ones(n - 1), 2.5 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    k = sp.csr_matrix(lap @ lap.T + sp.eye(n))  # SPD, pentadiagonal
    t = np.sort(rng.choice(n, 9, replace=False))
    op = _SchurOperator(k, t, dense)
    inv_tt = np.linalg.inv(k.toarray())[np.ix_(t, t)]
    assert np.allclose(op.apply(inv_tt), np.eye(len(t)), atol=1e-10)


def _dense(dual: DualProblem, mat: PETSc.Mat, cols: np.ndarray) -> np.ndarray:
    """mat times the unit vectors of the given global columns, gathered (collective)."""
    x, y = dual.create_vec(), dual.create_vec()
    lo, hi = x.getOwnershipRange()
    out = []
    for j in cols:
        x.set(0.0)
        if lo <= j < hi:
            x.getArray()[j - lo] = 1.0
        mat.mult(x, y)
        out.append(gather(y))
    return np.array(out).T


@pytest.mark.mpi
@pytest.mark.parametrize("kind", ["lumped", "dirichlet"])
def test_symmetric_and_positive_on_ker_g(scene1, kind):
    """M⁻¹ = B_D S B_Dᵀ is symmetric and, on ker G (where Bᵀλ ⊥ ker K), positive: the
    conditions of preconditioned CG in face (level 1, case a's dual, on any number of ranks)."""
    dual = DualProblem(scene1.solvers, scene1.rows_of(get_friction_case("a")))
    pc = DualPreconditioner(dual, kind)
    n = dual.counts["dual"]
    rng = np.random.default_rng(2)
    cols = np.sort(rng.choice(n, 12, replace=False))
    block = _dense(dual, pc.mat, cols)[cols]
    assert np.allclose(block, block.T, rtol=1e-8, atol=1e-8 * np.abs(block).max())
    x, y = dual.create_vec(), dual.create_vec()
    for _ in range(3):
        x.getArray()[:] = rng.normal(size=x.getLocalSize())
        dual.coarse.project(x, x)
        pc.mat.mult(x, y)
        assert x.dot(y) > 1e-6 * x.norm() * y.norm()
    pc.free()
    dual.destroy()


def _with_pc(pc: str):
    opts = PETSc.Options(PREFIX)
    opts["qps_pc"] = pc
    return opts


@pytest.mark.mpi
def test_two_beams_same_solution(scene1):
    """Level 1 case a: with the lumped and Dirichlet M⁻¹ the solve reaches the same u as a
    tight unpreconditioned one (the error test, rtol 1e-4, within 3 rtol), and Dirichlet in
    fewer F applications (measured 49 → 34); the run reports the M⁻¹ it applied."""
    runs = {}
    for pc, rtol in (("none", 1e-8), ("none", 1e-4), ("lumped", 1e-4), ("dirichlet", 1e-4)):
        opts = _with_pc(pc)
        try:
            run = run_case(scene1, "a", rtol=rtol, prefix=PREFIX, monitor=False)
        finally:
            opts.delValue("qps_pc")
        runs[pc, rtol] = (run.result, run.dual.recover(run.lam))
        report = run.contact.preconditioner_report()  # summary.json's "preconditioner"
        assert report["kind"] == pc and (pc == "none" or report["applications"] > 0)
    ref = runs["none", 1e-8][1]
    scale = np.linalg.norm(ref, axis=1).max()
    for (pc, _rtol), (res, u) in runs.items():
        assert res.converged, pc
        assert np.linalg.norm(u - ref, axis=1).max() <= 3e-4 * scale, pc
    f = {pc: res.hessian_multiplications for (pc, rtol), (res, _) in runs.items()
         if rtol == 1e-4}
    assert f["dirichlet"] < f["none"], f


def test_hertz_plane_stress_fewer_f(tmp_path):
    """The plane-stress Hertz slice cut into 3 + 3 subdomains (n = 4, graded mesh): F follows
    the mesh (308 F without M⁻¹, measured); with the Dirichlet preconditioner in face under a
    third of that (52 measured), at the same error against a tight run."""
    from orthofric.benchmarks.hertz.mesh import HertzMesh
    from orthofric.benchmarks.hertz.problem import hertz_problem_data
    from orthofric.model.discretise import discretise
    from orthofric.model.problem import problem_from_dict
    from orthofric.run import solve_model

    mesh = HertzMesh(n=4)
    path = mesh.write(tmp_path / "hertz.msh")
    results = {}
    for pc, rtol in (("none", 1e-8), ("none", 1e-4), ("dirichlet", 1e-4)):
        data = hertz_problem_data(path, mesh, "stress", 0.0, subdomains=(3, 3), rtol=rtol,
                                  out=tmp_path)
        model = discretise(problem_from_dict(data, tmp_path, "hertz"))
        opts = PETSc.Options()
        opts["qps_pc"] = pc
        try:
            run, u, _ = solve_model(model, monitor=False)
        finally:
            opts.delValue("qps_pc")
        results[pc, rtol] = (run.result, np.asarray(u.values[u.owned]))
    ref = results["none", 1e-8][1]
    scale = np.linalg.norm(ref, axis=1).max()
    for key, (res, u) in results.items():
        assert res.converged, key
        assert np.linalg.norm(u - ref, axis=1).max() <= 1e-3 * scale, key
    f0 = results["none", 1e-4][0].hessian_multiplications
    f1 = results["dirichlet", 1e-4][0].hessian_multiplications
    assert f1 < f0 / 3, (f1, f0)


@pytest.mark.mpi
def test_auto_takes_lumped_where_few_subdomains_float(scene1, punch):
    """``-qps_pc auto``'s rule (``DualProblem.suggested_preconditioner``): the lattice's
    subdomains all float (TFETI, 6 modes each): none; examples/punch's touch the eliminated
    Dirichlet faces (no mode left in G): lumped, which the QP solver then builds."""
    from orthofric.feti.kplus import SubdomainSolvers
    from orthofric.friction.contact_qp import ContactQP

    lattice = DualProblem(scene1.solvers, scene1.rows_of(get_friction_case("a")))
    assert lattice.counts["equality"] == 6 * lattice.counts["subdomains"]
    assert lattice.suggested_preconditioner == "none"
    dual = DualProblem(SubdomainSolvers(punch.decomp, punch.loads, COMM), punch.contact_rows)
    assert dual.counts["equality"] == 0 and dual.suggested_preconditioner == "lumped"
    qp = ContactQP(dual, punch.case, prefix="pcauto_")
    assert qp.solver.pc == "auto" and qp.solver.pc_kind == "lumped"
    for d in (lattice, dual):
        d.destroy()
