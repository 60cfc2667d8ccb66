"""KPRGP against Clarabel on random strictly convex QPs with bounds and ellipses/circles."""

from mpi4py import MPI
from petsc4py import PETSc

import numpy as np
import pytest

from orthofric.qp.kprgp import ConvergedReason
from orthofric.qp.solver import QPSolver
from orthofric.qp.testing import clarabel_solve, objective, random_qp, to_petsc
from orthofric.qp.testing import solve as _solve
from tests.marks import parallel_only

CASES = {
    "mild-circle": dict(n_free=60, m=40, cond=10.0, circle=True),
    "mild-ecc1e6": dict(n_free=60, m=40, cond=10.0, ecc=1e6),
    "harsh-ecc1e3": dict(n_free=60, m=40, cond=1e3, ecc=1e3),
    "harsh-ecc1e6": dict(n_free=40, m=30, cond=1e3, ecc=1e6),
    "sparse-2000": dict(n_free=400, m=200, cond=1e3, ecc=1e4, sparse=True),
}


@pytest.mark.parametrize("name", list(CASES))
def test_against_clarabel(name):
    gq = random_qp(seed=11, **CASES[name])
    ref = clarabel_solve(gq)
    x, res, _ = _solve(gq)
    assert res.reason == ConvergedReason.CONVERGED_RTOL
    assert res.norm_reduced_gradient <= 1e-8 * res.norm_b
    assert res.violation <= 1e-12 * np.abs(x).max()
    assert np.linalg.norm(x - ref) <= 1e-6 * np.linalg.norm(ref)
    assert objective(gq, x) <= objective(gq, ref) + 1e-9 * abs(objective(gq, ref))
    # one A per CG and proportioning step, two per expansion (the failed CG trial's A p is
    # used for the half step to the boundary), one for the initial gradient
    assert res.hessian_multiplications == 1 + res.n_cg + res.n_proportioning + 2 * res.n_expansion \
        + res.n_newton + res.n_newton_cg \
        + res.n_expansion_rejected  # a Newton step: its CG iterations and the step; a
    # projected expansion not kept: its A, then the std expansion
    assert res.iterations == res.n_cg + res.n_expansion + res.n_proportioning + res.n_newton


@pytest.mark.parametrize("method", ["mu", "angle"])
def test_circular_transform_and_angle_method(method):
    gq = random_qp(seed=12, n_free=40, m=30, cond=10.0, ecc=1e2)
    ref = clarabel_solve(gq)
    x, res, _ = _solve(gq, method=method)
    xc, resc, _ = _solve(gq, method=method, circular=True)
    for sol, r in ((x, res), (xc, resc)):
        assert r.converged
        assert np.linalg.norm(sol - ref) <= 1e-6 * np.linalg.norm(ref)


def test_semidefinite():
    """A with a 20-dimensional kernel: x is not unique, but A x and the KKT residual are."""
    gq = random_qp(seed=13, n_free=40, m=30, cond=10.0, ecc=10.0, rank_def=20)
    ref = clarabel_solve(gq)
    x, res, _ = _solve(gq)
    assert res.converged
    assert res.norm_reduced_gradient <= 1e-8 * res.norm_b
    Ax, Aref = gq.A @ x, gq.A @ ref
    assert np.linalg.norm(Ax - Aref) <= 1e-6 * np.linalg.norm(Aref)
    assert abs(objective(gq, x) - objective(gq, ref)) <= 1e-8 * abs(objective(gq, ref))


def test_warm_start_and_iteration_limit():
    gq = random_qp(seed=14, n_free=40, m=30, cond=100.0, ecc=1e3)
    x, res, solver = _solve(gq)
    assert res.converged
    x0 = solver.qp.create_vec()
    lo, hi = x0.getOwnershipRange()
    x0.array[:] = x[lo:hi]
    out = solver.qp.create_vec()
    warm = solver.solve(out, x0=x0)
    assert warm.converged and warm.iterations <= 2
    solver.max_it = 3
    short = solver.solve(out)
    assert short.reason == ConvergedReason.DIVERGED_ITS and short.iterations == 3


def test_options_database_and_monitor(capsys):
    gq = random_qp(seed=15, n_free=10, m=5, cond=10.0, ecc=10.0)
    qp = to_petsc(gq)
    opts = PETSc.Options()
    opts["t1_qps_rtol"] = 1e-9
    opts["t1_qps_kprgp_gamma"] = 2.0
    opts["t1_qps_monitor"] = True
    try:
        solver = QPSolver(qp, prefix="t1_")
        solver.set_from_options()
    finally:
        for k in ("t1_qps_rtol", "t1_qps_kprgp_gamma", "t1_qps_monitor"):
            opts.delValue(k)
    assert solver.rtol == 1e-9 and solver.impl.gamma == 2.0 and solver.monitor
    res = solver.solve(qp.create_vec())
    solver.view()
    out = capsys.readouterr().out
    if MPI.COMM_WORLD.rank == 0:
        assert "||r_red||" in out and "CONVERGED_RTOL" in out and "QPSolver" in out
    assert res.converged and res.norm_reduced_gradient <= 1e-9 * res.norm_b


def test_bad_input():
    gq = random_qp(seed=16, n_free=5, m=3)
    qp = to_petsc(gq)
    solver = QPSolver(qp)
    solver.impl.alpha_factor = 2.5
    with pytest.raises(ValueError, match="qps_kprgp_alpha"):
        solver.set_up()
    solver.impl.alpha_factor = 1.9
    x0 = qp.create_vec()
    x0.set(np.nan)
    with pytest.raises(ValueError, match="x0"):
        solver.solve(qp.create_vec(), x0=x0)
    qp.b.array[0] = np.inf
    with pytest.raises(ValueError, match="b:"):
        to_petsc_b = type(qp)(qp.A, qp.b, qp.sets)  # noqa: F841


@pytest.mark.mpi
@parallel_only
def test_distributed_equals_serial():
    """Under mpirun -n 2 the distributed solve reproduces the serial one."""
    gq = random_qp(seed=17, n_free=30, m=20, cond=100.0, ecc=1e4)
    x, res, _ = _solve(gq, rtol=1e-10)
    comm = MPI.COMM_SELF
    qp = to_petsc(gq, comm=comm)
    serial = QPSolver(qp)
    serial.rtol = 1e-10
    xs = qp.create_vec()
    rs = serial.solve(xs)
    assert res.converged and rs.converged
    np.testing.assert_allclose(x, xs.getArray(), rtol=0, atol=1e-9 * np.abs(x).max())
    # round-off differs in the global reductions; the iteration paths may drift slightly
    assert abs(res.iterations - rs.iterations) <= max(3, 0.2 * rs.iterations)


LEVERS = {
    "paper": dict(kprgp_variant="paper"),
    "prop-opt": dict(kprgp_proportioning_length="opt"),
    "prop-bb": dict(kprgp_proportioning_length="bb"),
    "exp-opt": dict(kprgp_expansion_length="opt"),
    "exp-std": dict(kprgp_expansion="std"),
    "exp-projected-flat": dict(kprgp_expansion="projected", kprgp_face="flat"),
    "mpgp-bb": dict(kprgp_split="mpgp", kprgp_proportioning_length="bb"),
    "flat": dict(kprgp_face="flat"),
    "curved": dict(kprgp_face="curved"),
}


_REFS: dict = {}


def _reference(case):
    """The random QP of a case (seed 21) and its Clarabel solution, computed once per session."""
    if case not in _REFS:
        gq = random_qp(seed=21, **CASES[case])
        _REFS[case] = gq, clarabel_solve(gq)
    return _REFS[case]


@pytest.mark.parametrize("case", ["harsh-ecc1e3", "harsh-ecc1e6"])
@pytest.mark.parametrize("lever", list(LEVERS))
def test_levers_against_clarabel(lever, case):
    """Every KPRGP lever converges to Clarabel's solution on QPs with active eccentric ellipses,
    stays feasible, and keeps the cost of one A per step (two per expansion)."""
    gq, ref = _reference(case)
    i1, i2, a1, a2, g, c1, c2 = gq.ellipses
    on = np.hypot((ref[i1] - c1) / a1, (ref[i2] - c2) / a2) >= g * (1 - 1e-6)
    ecc = np.maximum(a1, a2) / np.minimum(a1, a2)
    assert np.count_nonzero(on & (g > 0) & (ecc > 10)) >= 5  # the test exercises them
    x, res, _ = _solve(gq, **LEVERS[lever])
    assert res.reason == ConvergedReason.CONVERGED_RTOL
    assert res.violation <= 1e-12 * np.abs(x).max()
    assert np.linalg.norm(x - ref) <= 1e-6 * np.linalg.norm(ref)
    assert objective(gq, x) <= objective(gq, ref) + 1e-9 * abs(objective(gq, ref))
    assert res.hessian_multiplications == 1 + res.n_cg + res.n_proportioning + 2 * res.n_expansion \
        + res.n_newton + res.n_newton_cg + res.n_expansion_rejected


def test_lever_options_validated():
    gq = random_qp(seed=16, n_free=5, m=3)
    solver = QPSolver(to_petsc(gq))
    solver.impl.expansion_length = "steepest"
    with pytest.raises(ValueError, match="qps_kprgp_expansion_length"):
        solver.set_up()


def test_paper_variant_ignores_levers():
    """-qps_kprgp_variant paper is the paper's iteration whatever the lever options say, and the
    tuned variant with the paper's lever values is the same iteration."""
    gq, _ = _reference("harsh-ecc1e3")
    _, paper, _ = _solve(gq, kprgp_variant="paper")
    _, masked, _ = _solve(gq, kprgp_variant="paper", kprgp_split="mpgp",
                          kprgp_proportioning_length="bb", kprgp_expansion="projected")
    _, same, _ = _solve(gq, kprgp_variant="tuned", kprgp_proportioning_length="fixed",
                        kprgp_face="flat", kprgp_expansion="std")
    _, bb, _ = _solve(gq, kprgp_variant="tuned", kprgp_proportioning_length="bb")
    assert paper.history == masked.history == same.history
    assert bb.history != paper.history


def test_curved_face_fewer_A_on_eccentric_ellipses():
    """The curved face (Newton steps along the sliding ellipses' tangents) needs far fewer A
    applications than the flat one where eccentric ellipses slide (issue 21's random QP,
    cond 1e4, eccentricity 1e3; measured 644 against 8,806 with the projected expansion, 640
    against 9,028 with the std one), to the same solution."""
    gq = random_qp(seed=1, n_free=60, m=40, cond=1e4, ecc=1e3)
    ref = clarabel_solve(gq)
    runs = {face: _solve(gq, kprgp_face=face) for face in ("flat", "curved")}
    for x, res, _ in runs.values():
        assert res.reason == ConvergedReason.CONVERGED_RTOL
        assert np.linalg.norm(x - ref) <= 1e-6 * np.linalg.norm(ref)
    flat, curved = runs["flat"][1], runs["curved"][1]
    assert curved.n_newton > 0 and flat.n_newton == 0
    assert curved.hessian_multiplications <= 800 < flat.hessian_multiplications


def test_projected_expansion_fewer_A_where_many_ellipses_activate():
    """The projected expansion (the tuned default) activates the ellipses crossed along the
    blocked CG direction together: on issue 21's random QP with 150 free variables (cond 1e4,
    eccentricity 1e3) it needs fewer expansions and A applications than the std expansion,
    mostly kept, to the same solution. The problem is built and solved with one OpenBLAS
    thread whatever was set before (``random_spd``, ``QPSolver``; the margin was rounding's
    when the problem was built with the library's default: 887 against 901 with one thread,
    803 against 917 with two)."""
    gq = random_qp(seed=1, n_free=150, m=40, cond=1e4, ecc=1e3)
    ref = clarabel_solve(gq)
    runs = {e: _solve(gq, kprgp_expansion=e, max_it=100000) for e in ("std", "projected")}
    for x, res, _ in runs.values():
        assert res.reason == ConvergedReason.CONVERGED_RTOL
        assert np.linalg.norm(x - ref) <= 1e-6 * np.linalg.norm(ref)
    std, proj = runs["std"][1], runs["projected"][1]
    assert std.n_expansion_rejected == 0 < proj.n_expansion - proj.n_expansion_rejected
    assert proj.n_expansion < std.n_expansion
    assert proj.hessian_multiplications < std.hessian_multiplications


def test_counts_do_not_depend_on_the_blas_threads_set_before():
    """The random QP is built and solved with one OpenBLAS thread (``random_spd``,
    ``QPSolver``) whatever the caller set: the same A applications after two threads were
    set as after one (issue 21's random QP: 803 against 887 when it was built with the
    threads set before)."""
    from orthofric._blas import BLAS_THREADS

    counts = []
    try:
        for n in (2, 1):
            BLAS_THREADS.set(n)
            gq = random_qp(seed=1, n_free=150, m=40, cond=1e4, ecc=1e3)
            counts.append(_solve(gq, max_it=100000)[1].hessian_multiplications)
    finally:
        BLAS_THREADS.set(1)
    assert counts[0] == counts[1]


def test_newton_where_flat_cg_stagnates(monkeypatch):
    """Issue 21's random QP (n 150, cond 1e4, eccentricity 1e3) to rtol 1e-8 within 800 A
    applications: the curved face takes a Newton step where CG on the flat face has not
    halved ||r^red|| in STAGNATION_STEPS steps (measured 783); without that switch it
    crawls on the flat face for tens of CG steps between Newton steps (887). Same solution."""
    from orthofric.qp import kprgp

    gq = random_qp(seed=1, n_free=150, m=40, cond=1e4, ecc=1e3)
    ref = clarabel_solve(gq)
    x, res, _ = _solve(gq, max_it=100000)
    monkeypatch.setattr(kprgp, "STAGNATION_STEPS", 2**62)
    x_off, off, _ = _solve(gq, max_it=100000)
    for y, r in ((x, res), (x_off, off)):
        assert r.reason == ConvergedReason.CONVERGED_RTOL
        assert np.linalg.norm(y - ref) <= 1e-6 * np.linalg.norm(ref)
    assert res.hessian_multiplications <= 800 < off.hessian_multiplications
