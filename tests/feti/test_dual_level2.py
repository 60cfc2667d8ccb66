"""The tearing check of tests/feti/test_dual.py at level 2 (32 subdomains, 24,519 dual dofs)."""

from mpi4py import MPI

import gc

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.study import build_scene
from orthofric.fem.elasticity import solve_glued
from orthofric.feti.dual import DualProblem
from orthofric.feti.pcg import solve_equality_dual
from orthofric.feti.tearing import ContactRows

COMM = MPI.COMM_WORLD


@pytest.mark.mpi
def test_bilateral_gluing_level2():
    """Contact rows as gluing: TFETI + projected CG equals one untorn solve to 1e-8."""
    scene = build_scene(2, "A", comm=COMM)
    dual = DualProblem(scene.solvers, ContactRows())
    lam, result = solve_equality_dual(dual, rtol=1e-11)
    assert result.reason > 0, result
    u = dual.recover(lam)
    whole = scene.serial() if COMM.rank == 0 else None
    reference = solve_glued(whole.decomp, whole.loads) if COMM.rank == 0 else None
    reference = COMM.bcast(reference, root=0)
    assert np.linalg.norm(u - reference) / np.linalg.norm(reference) < 1e-8
    assert max(np.abs(j).max() for j in dual.contact_jumps(u)) < 1e-8 * np.abs(reference).max()
    lam.destroy()
    dual.destroy()
    gc.collect()
    COMM.Barrier()
