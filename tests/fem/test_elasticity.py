"""Subdomain stiffness and the untorn primal problem (orthofric.fem.elasticity) on the level-1
two beams: the members of a group share K_s, the assembled K is the sum of the K_s."""

import numpy as np
import pytest
import scipy.sparse as sp

from orthofric.benchmarks.two_beams.cases import get_configuration
from orthofric.benchmarks.two_beams.problem import two_beam_loads
from orthofric.fem.elasticity import assemble_primal, assemble_stiffness


def test_groups_have_identical_stiffness(model1):
    """Two members of a group, each assembled from its own coordinates, give the same K."""
    decomp1 = model1.decomp
    config = get_configuration("A")
    grp = decomp1.groups[0]
    ks = []
    for s in (0, 3):
        points = decomp1.points_of(decomp1.nodes_of(s))
        ks.append(assemble_stiffness(decomp1.cell_type, points, grp.cells, config))
    assert abs(ks[0] - ks[1]).max() <= 1e-12 * abs(ks[0]).max()


def test_assemble_primal_matches_tearing(model1):
    """The untorn primal K is the sum of the subdomain K_s; loads sum to the total traction."""
    decomp1 = model1.decomp
    config = get_configuration("B", p=3.0)
    primal = assemble_primal(decomp1, two_beam_loads(model1, config))
    grp = decomp1.groups[0]
    k_s = assemble_stiffness(decomp1.cell_type, grp.points, grp.cells, config)
    n = len(primal.f)
    total = sp.csr_matrix((n, n))
    for nodes in decomp1.local_nodes:
        dofs = (3 * nodes[:, None] + np.arange(3)).ravel()
        p = sp.csr_matrix((np.ones(len(dofs)), (dofs, np.arange(len(dofs)))),
                          shape=(n, len(dofs)))
        total = total + p @ k_s @ p.T
    assert abs(total - primal.K).max() <= 1e-12 * abs(primal.K).max()
    assert primal.f.reshape(-1, 3).sum(axis=0) == pytest.approx([0.0, 0.0, -6.0], abs=1e-12)
    assert len(primal.dirichlet_dofs) == 726
    assert primal.N.shape == (231, n) and primal.T1.nnz == 231 * 2  # t1 = e1: one entry per body
