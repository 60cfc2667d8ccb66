"""The Clarabel reference solver satisfies the discrete contact KKT conditions."""

import numpy as np
import pytest

from orthofric.friction.reference import solve_coulomb_clarabel, solve_tresca_clarabel
from orthofric.qp.testing import random_contact


@pytest.mark.parametrize("F", [(0.3, 0.3), (0.5, 0.1), (1e-3, 2.0)])
def test_tresca_kkt(F):
    K, f, N, T1, T2 = random_contact()
    m = N.shape[0]
    slip = np.linspace(0.0, 2.0, m)  # includes a zero slip bound
    sol = solve_tresca_clarabel(K, f, N, T1, T2, slip=slip, F1=F[0], F2=F[1])
    u, ln, lt = sol.u, sol.lam_n, sol.lam_t
    scale = np.abs(f).max()
    # Equilibrium K u = f - Bᵀλ.
    res = K @ u - f + N.T @ ln + T1.T @ lt[:, 0] + T2.T @ lt[:, 1]
    assert np.abs(res).max() < 1e-7 * scale
    # Signorini: N u ≤ 0, λ_ν ≥ 0, complementarity.
    un = N @ u
    assert un.max() < 1e-8 and ln.min() > -1e-8 * scale
    assert np.abs(un * ln).max() < 1e-7 * scale
    # Friction: ‖F⁻¹λ_t‖ ≤ s, and λ_t maximises λ_tᵀ u_t: λ_tᵀ u_t = s ‖F u_t‖.
    Finv = np.array([1 / F[0], 1 / F[1]])
    assert np.all(np.linalg.norm(lt * Finv, axis=1) <= slip * (1 + 1e-7) + 1e-9 * scale)
    ut = np.column_stack([T1 @ u, T2 @ u])
    lhs = np.sum(lt * ut, axis=1)
    rhs = slip * np.linalg.norm(ut * np.array(F), axis=1)
    assert np.abs(lhs - rhs).max() < 1e-7 * scale


def test_coulomb_fixed_point():
    K, f, N, T1, T2 = random_contact(seed=1)
    sol = solve_coulomb_clarabel(K, f, N, T1, T2, F1=0.2, F2=0.1)
    again = solve_tresca_clarabel(K, f, N, T1, T2, slip=sol.lam_n, F1=0.2, F2=0.1)
    assert np.allclose(again.lam_n, sol.lam_n, rtol=1e-6, atol=1e-8 * np.abs(f).max())


def test_bad_slip_rejected():
    K, f, N, T1, T2 = random_contact()
    with pytest.raises(ValueError, match="slip"):
        solve_tresca_clarabel(K, f, N, T1, T2, slip=-np.ones(N.shape[0]), F1=0.1, F2=0.1)


def test_polygon_approaches_ellipse():
    """The p-gon approximation converges to the exact cone as O(1/p^2) in the multipliers."""
    K, f, N, T1, T2 = random_contact(seed=2)
    slip = np.full(N.shape[0], 1.5)
    exact = solve_tresca_clarabel(K, f, N, T1, T2, slip=slip, F1=0.5, F2=0.1)
    errs = []
    for p in (8, 16, 32):
        poly = solve_tresca_clarabel(K, f, N, T1, T2, slip=slip, F1=0.5, F2=0.1, polygon=p)
        res = K @ poly.u - f + N.T @ poly.lam_n + T1.T @ poly.lam_t[:, 0] + T2.T @ poly.lam_t[:, 1]
        assert np.abs(res).max() < 1e-7 * np.abs(f).max()
        errs.append(np.linalg.norm(poly.u - exact.u) / np.linalg.norm(exact.u))
    assert errs[2] < errs[1] < errs[0]
    assert errs[2] < 0.02
