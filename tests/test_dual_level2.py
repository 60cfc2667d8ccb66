"""The tearing check of tests/test_dual.py at level 2 (32 subdomains, 24,519 dual dofs)."""

from mpi4py import MPI

import gc

import numpy as np
import pytest

from orthofric.dual import DualProblem, SubdomainSolvers
from orthofric.elasticity import solve_glued
from orthofric.geometry import build_mesh
from orthofric.pcg import solve_equality_dual
from orthofric.problem import get_configuration
from orthofric.tearing import ContactScene, decompose

COMM = MPI.COMM_WORLD


@pytest.mark.mpi
def test_bilateral_gluing_level2():
    """Contact rows as gluing: TFETI + projected CG equals one untorn solve to 1e-8."""
    mesh = build_mesh(2)
    config = get_configuration("A")
    dual = DualProblem(SubdomainSolvers(decompose(mesh), config, COMM), ContactScene())
    lam, result = solve_equality_dual(dual, rtol=1e-11)
    assert result.reason > 0, result
    u = dual.recover(lam)
    reference = solve_glued(mesh, config) if COMM.rank == 0 else None
    reference = COMM.bcast(reference, root=0)[dual.solvers.decomp.numbering.mesh_node]
    assert np.linalg.norm(u - reference) / np.linalg.norm(reference) < 1e-8
    assert max(np.abs(j).max() for j in dual.contact_jumps(u)) < 1e-8 * np.abs(reference).max()
    lam.destroy()
    dual.destroy()
    gc.collect()
    COMM.Barrier()
