"""The generalised inverse K⁺ of a floating subdomain (orthofric.feti.kplus): K K⁺ K = K, K⁺
symmetric positive definite, and the dense, Schur (MUMPS interior + Schur) and sparse (a sparse
factor, no S) methods agree, on the level-1 two-beam blocks (structured hexahedra and
tetrahedra)."""

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.cases import get_configuration
from orthofric.fem.elasticity import assemble_stiffness, rigid_body_modes
from orthofric.feti.kplus import GeneralisedInverse


@pytest.mark.parametrize("tet", [False, True])
def test_generalised_inverse(tet, request):
    """K R = 0 to round-off and K K⁺ K = K on each distinct block (structured and tet)."""
    config = get_configuration("A")
    decomp = request.getfixturevalue("model1_tet" if tet else "model1").decomp
    assert len(decomp.groups) == 1 or tet
    for grp in decomp.groups:
        k = assemble_stiffness(decomp.cell_type, grp.points, grp.cells, config)
        r = rigid_body_modes(grp.points)
        assert np.allclose(r.T @ r, np.eye(6), atol=1e-12)
        scale = abs(k).max()
        assert abs(k @ r).max() <= 1e-12 * scale
        kplus = GeneralisedInverse(k, r)
        # K K⁺ K = K, probed on random vectors (an identity of linear maps)
        kx = k @ np.random.default_rng(0).standard_normal((k.shape[0], 12))
        assert np.abs(k @ kplus.solve(kx) - kx).max() <= 1e-10 * np.abs(kx).max()
        # K⁺ is symmetric positive definite
        y = kplus.solve(kx)
        assert np.allclose(kx.T @ y, y.T @ kx, rtol=1e-10, atol=0)
        assert np.linalg.eigvalsh(kx.T @ y).min() > 0.0


def test_generalised_inverse_methods_agree(model1_tet):
    """Dense Cholesky, MUMPS's Schur complement and a sparse factor give the same K⁺ and
    S = (K⁺)_ΓΓ; S is the block of the solve (one consistent K⁺)."""
    config = get_configuration("A")
    decomp = model1_tet.decomp
    grp = decomp.groups[0]
    k = assemble_stiffness(decomp.cell_type, grp.points, grp.cells, config)
    dofs = grp.surface_dofs
    dense = GeneralisedInverse(k, grp.kernel, dofs, method="dense")
    sparse = GeneralisedInverse(k, grp.kernel, dofs, method="partial")
    solves = GeneralisedInverse(k, grp.kernel, dofs, method="sparse")
    s_dense, s_sparse = dense.surface_block(), sparse.surface_block()
    assert np.abs(s_dense - solves.surface_block()).max() <= 1e-10 * np.abs(s_dense).max()
    assert np.array_equal(s_dense, s_dense.T)
    assert np.abs(s_dense - s_sparse).max() <= 1e-10 * np.abs(s_dense).max()
    kx = k @ np.random.default_rng(1).standard_normal((k.shape[0], 3))
    for kplus in (dense, sparse, solves):
        assert np.abs(k @ kplus.solve(kx) - kx).max() <= 1e-10 * np.abs(kx).max()
        assert np.abs(k @ kplus.solve(kx[:, 0]) - kx[:, 0]).max() <= 1e-10 * np.abs(kx).max()
        cols = kplus.solve(np.eye(k.shape[0])[:, dofs[:5]])[dofs]
        assert np.abs(cols - kplus.surface_block()[:, :5]).max() <= 1e-10 * np.abs(s_dense).max()
    # another set of dofs: by solves with unit columns
    other = dofs[::7]
    scale = np.abs(s_dense).max()
    assert np.abs(dense.surface_block(other) - s_dense[::7, ::7]).max() <= 1e-10 * scale
