"""Tests of the TFETI dual (orthofric.dual) with projected CG (orthofric.pcg).

The check of the tearing: with the contact rows acting as bilateral gluing of the two bodies,
the equality-constrained dual solved by projected CG must give the displacement of one untorn
dolfinx solve of the glued bodies (orthofric.elasticity.solve_glued), on 1 and on 2 ranks.
"""

from mpi4py import MPI

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.cases import get_configuration
from orthofric.benchmarks.two_beams.study import build_scene
from orthofric.fem.elasticity import solve_glued
from orthofric.feti.dual import DualProblem
from orthofric.feti.pcg import solve_equality_dual
from orthofric.feti.tearing import ContactRows
from tests.marks import parallel_only

COMM = MPI.COMM_WORLD


@pytest.fixture(scope="module")
def solvers_a1(scene1):
    return scene1.solvers


def bilateral_error(scene, contact_rows):
    """Relative error of u and largest jump at Γc, bilateral gluing vs the untorn solve (of
    the scene on rank 0 alone)."""
    dual = DualProblem(scene.solvers, contact_rows)
    lam, result = solve_equality_dual(dual, rtol=1e-11)
    assert result.reason > 0, result
    u = dual.recover(lam)
    reference = None
    if COMM.rank == 0:
        whole = scene.serial()
        reference = solve_glued(whole.decomp, whole.loads)
    reference = COMM.bcast(reference, root=0)
    error = np.linalg.norm(u - reference) / np.linalg.norm(reference)
    jumps = max(np.abs(j).max() for j in dual.contact_jumps(u))
    lam.destroy()
    dual.destroy()
    return error, jumps / np.abs(reference).max()


@pytest.mark.mpi
def test_bilateral_gluing_level1(scene1):
    error, jumps = bilateral_error(scene1, ContactRows())
    assert error < 1e-8 and jumps < 1e-8


@pytest.mark.mpi
def test_bilateral_gluing_level1_b_dropped_pairs(scene1, solvers_a1):
    scene_b = scene1.with_config(get_configuration("B", p=5e5))
    assert scene_b.solvers.groups[0].kplus is solvers_a1.groups[0].kplus
    error, jumps = bilateral_error(scene_b, ContactRows(drop_clamped_pairs=True))
    assert error < 1e-8 and jumps < 1e-8


@pytest.mark.mpi
def test_bilateral_gluing_tetrahedra():
    error, jumps = bilateral_error(build_scene(1, "A", comm=COMM, h=0.34), ContactRows())
    assert error < 1e-8 and jumps < 1e-8


def _probe(dual):
    """A deterministic λ (same on any number of ranks) and F λ, gathered."""
    x = dual.create_vec()
    lo, hi = x.getOwnershipRange()
    x.getArray()[:] = np.sin(np.arange(lo, hi) + 0.5)
    y = dual.create_vec()
    dual.F.mult(x, y)
    return x, y


@pytest.mark.mpi
def test_dual_layout_and_symmetry(solvers_a1):
    dual = DualProblem(solvers_a1, ContactRows(t1=(0.0, 1.0, 0.0), t2=(-1.0, 0.0, 0.0)))
    assert dual.counts["dual"] == 2145 and dual.counts["equality"] == len(dual.e) == 24
    m = COMM.allreduce(len(dual.normal_idx))
    assert m == 231
    assert np.array_equal(dual.tangent_idx, dual.normal_idx[:, None] + [1, 2])
    assert np.array_equal(np.sort(np.concatenate(COMM.allgather(dual.contact_pairs))),
                          np.arange(231))
    assert np.allclose(dual.contact_t1, [0.0, 1.0, 0.0]) and np.allclose(dual.contact_normal,
                                                                          [0, 0, 1])
    assert COMM.allreduce(dual.contact_weights.sum()) == pytest.approx(2.0, rel=1e-12)
    x, fx = _probe(dual)
    y = dual.create_vec()
    y.getArray()[:] = np.cos(np.arange(*y.getOwnershipRange()))
    fy = dual.create_vec()
    dual.F.mult(y, fy)
    assert x.dot(fy) == pytest.approx(y.dot(fx), rel=1e-12)
    assert x.dot(fx) > 0.0
    frictionless = DualProblem(solvers_a1, ContactRows(frictional=False))
    assert frictionless.tangent_idx is None and frictionless.counts["dual"] == 2145 - 462
    for v in (x, y, fx, fy):
        v.destroy()
    dual.destroy()
    frictionless.destroy()


@pytest.mark.mpi
@parallel_only
def test_same_numbers_on_any_number_of_ranks(scene1):
    """The projected gradient P(Fλ - d) at a λ with Gλ = e, G x and e of the distributed
    dual equal those of a serial dual (the scene built on COMM_SELF), row by row: λ is
    ordered rank by rank, so rows are matched by what they are (``Tearing.row_keys``).
    Projected, because a rank factorises its own representative of a group, possibly with
    other fixing dofs: another generalised inverse, which changes F and d (K⁺ is unique only
    up to the kernel R) but not the dual problem on {Gλ = e}, nor u."""
    scene = ContactRows()
    dual = DualProblem(scene1.solvers, scene)
    serial = DualProblem(scene1.serial().solvers, scene)
    values = []
    for d in (dual, serial):
        keys = np.concatenate(d.comm.allgather(d.tearing.row_keys()))
        order = np.lexsort(keys.T[::-1])
        x, lam, g, pg = (d.create_vec() for _ in range(4))
        lo, hi = x.getOwnershipRange()
        at = np.empty(len(keys), dtype=np.int64)  # a λ that depends on the row's key only
        at[order] = np.arange(len(keys))
        x.getArray()[:] = np.sin(0.37 * at[lo:hi])
        d.coarse.least_norm(lam)  # λ = Gᵀ(GGᵀ)⁻¹e + P x: G λ = e
        d.coarse.project(x, g)
        lam.axpy(1.0, g)
        d.F.mult(lam, g)
        g.axpy(-1.0, d.d)
        d.coarse.project(g, pg)
        gx = d.Gt.createVecRight()
        d.Gt.multTranspose(x, gx)
        gather = (lambda v, d=d: np.concatenate(d.comm.allgather(v.getArray())))
        values.append((gather(pg)[order], gather(gx), d.e))
        for v in (x, lam, g, pg, gx):
            v.destroy()
    for name, parallel, ref in zip(("P(Fλ - d)", "G x", "e"), *values, strict=True):
        err = np.abs(parallel - ref).max() / np.abs(ref).max()
        if COMM.rank == 0:
            print(f"\n[dual] {COMM.size} ranks vs one: {name} differs by {err:.1e}")
        assert err <= 1e-10, name
    dual.destroy()
    serial.destroy()


@pytest.mark.mpi
def test_f_single_is_f_to_float32_rounding(solvers_a1):
    """set_precision("mixed"): F stays float64 and F_single applies float32 S, within a few
    float32 roundings of F (and not equal to it); "single" makes F itself the float32 one;
    the counts split by precision; a bad precision is refused."""
    dual = DualProblem(solvers_a1, ContactRows())
    x, fx = _probe(dual)
    with pytest.raises(ValueError, match="precision: expected one of"):
        dual.set_precision("half")
    assert dual.F_single is None and dual.precision_report()["single_s_bytes"] == 0
    dual.set_precision("mixed")
    y, z = dual.create_vec(), dual.create_vec()
    dual.F.mult(x, y)
    assert np.array_equal(y.getArray(), fx.getArray())  # F itself is unchanged
    dual.F_single.mult(x, z)
    z.axpy(-1.0, fx)
    rel = z.norm() / fx.norm()
    assert 1e-9 < rel < 1e-5  # float32 rounding: ε32 = 6e-8 times a modest growth
    report = dual.precision_report()
    s_bytes = sum(op.schur.nbytes for op in solvers_a1.groups.values() if op.schur is not None)
    assert report["single_s_bytes"] == COMM.allreduce(s_bytes) // 2
    assert report["f_single"] == 1 and report["f_double"] == dual.hessian_multiplications - 1
    dual.set_precision("single")
    assert dual.F_single is None
    dual.F.mult(x, y)
    y.axpy(-1.0, fx)
    assert y.norm() / fx.norm() == pytest.approx(rel, rel=1e-6)
    for v in (x, fx, y, z):
        v.destroy()
    dual.destroy()
