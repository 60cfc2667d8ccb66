"""Independent reference solutions of the discrete contact problem by a conic solver.

These solve the *primal* problem on the untorn mesh with Clarabel (an interior-point conic
solver), so they share no code with TFETI, the dual, KPRGP or SMALSE-M. Tests and benchmarks
use them to check the solver chain; nothing in the production path calls them.

Tresca problem with a given slip bound (nodal form, s_r = ω_r g_r):

    min ½ uᵀKu - fᵀu + Σ_r s_r ‖F_r (T1_r u, T2_r u)‖   subject to  N u ≤ 0,

written for Clarabel with epigraph variables τ_r:  (τ_r, F1_r T1_r u, F2_r T2_r u) ∈ SOC₃.
The dual variables of the cones are the contact multipliers: λ_ν for N u ≤ 0, and the tangential
multipliers λ_t = s_r F_r w_r (w_r the unit dual of the cone), as in the paper's (M(g)).

The Coulomb problem is solved by the same successive approximations (3.2) as the main solver,
s^{k+1} = λ_ν^k, each Tresca step solved to interior-point accuracy.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReferenceSolution:
    """Primal displacement and contact multipliers of a reference solve.

    Attributes:
        u: displacement on the dofs of K (m).
        lam_n: normal multipliers λ_ν ≥ 0 (N), one per contact pair.
        lam_t: tangential multipliers (λ_t1, λ_t2) (N), shape (m, 2); zeros if frictionless.
        steps: number of Tresca problems solved (1 unless Coulomb).
        status: Clarabel's status of the last solve.
    """

    u: np.ndarray
    lam_n: np.ndarray
    lam_t: np.ndarray
    steps: int
    status: str


def solve_tresca_clarabel(
    K: sp.spmatrix,
    f: np.ndarray,
    N: sp.spmatrix,
    T1: sp.spmatrix | None = None,
    T2: sp.spmatrix | None = None,
    slip: np.ndarray | None = None,
    F1: float | np.ndarray = 0.0,
    F2: float | np.ndarray = 0.0,
    tol: float = 1e-10,
    polygon: int | None = None,
) -> ReferenceSolution:
    """Solve the Tresca (or, with slip None, frictionless) contact problem by Clarabel.

    With ``polygon = p`` the friction ellipse is replaced by the inscribed p-gon with vertices
    s_r F_r (cos θ_j, sin θ_j), θ_j = 2πj/p: the polygonal approximation of the friction cone
    that the paper replaces (linear constraints τ_r ≥ (cos θ_j, sin θ_j)·F_r u_t instead of a
    second-order cone).

    Args:
        K: symmetric positive definite stiffness (Dirichlet dofs eliminated), n x n.
        f: load vector, (n,).
        N, T1, T2: contact operators, m x n (relative normal / tangential displacement).
        slip: nodal slip bounds s_r = ω_r g_r ≥ 0, (m,); None for the frictionless problem.
        F1, F2: friction coefficients along t1, t2 (scalars or (m,)).
        tol: Clarabel's feasibility and gap tolerances.
        polygon: number of facets of the polygonal approximation (≥ 3), or None (exact).
    """
    import clarabel

    n = K.shape[0]
    m = N.shape[0]
    f = np.asarray(f, dtype=float)
    if K.shape != (n, n) or f.shape != (n,) or N.shape[1] != n:
        raise ValueError(f"K, f, N have inconsistent shapes {K.shape}, {f.shape}, {N.shape}")
    frictional = slip is not None
    if frictional:
        slip = np.asarray(slip, dtype=float)
        if slip.shape != (m,) or np.any(slip < 0) or not np.all(np.isfinite(slip)):
            raise ValueError(f"slip must be a finite non-negative array of shape ({m},)")
        if T1 is None or T2 is None:
            raise ValueError("T1 and T2 are required for a frictional problem")
    if polygon is not None and (int(polygon) != polygon or polygon < 3):
        raise ValueError(f"polygon must be an integer number of facets >= 3, got {polygon!r}")
    F1 = np.broadcast_to(np.asarray(F1, dtype=float), (m,))
    F2 = np.broadcast_to(np.asarray(F2, dtype=float), (m,))

    # Scale to O(1) so that the interior-point tolerances are meaningful.
    kscale = float(abs(K.diagonal()).max())
    u_scale = max(float(np.abs(f).max()), 1e-300) / kscale
    nt = m if frictional else 0
    P = sp.block_diag([K / kscale, sp.csc_matrix((nt, nt))], format="csc")
    q = np.concatenate([-f / (kscale * u_scale), slip / (kscale * u_scale) if frictional else []])
    rows = [sp.hstack([N, sp.csc_matrix((m, nt))])]
    cones = [clarabel.NonnegativeConeT(m)]
    if frictional and polygon is not None:
        # Facet j of contact r: τ_r - c_j·(F1 T1_r u, F2 T2_r u) ≥ 0, rows r*p + j.
        theta = 2.0 * np.pi * np.arange(polygon) / polygon
        cos, sin = np.cos(theta), np.sin(theta)
        rep = sp.kron(sp.eye(m), np.ones((polygon, 1)), format="csr")  # (m p) x m
        c1 = sp.diags(np.tile(cos, m)) @ rep @ sp.diags(F1) @ T1
        c2 = sp.diags(np.tile(sin, m)) @ rep @ sp.diags(F2) @ T2
        rows.append(sp.hstack([c1 + c2, -rep]))
        cones.append(clarabel.NonnegativeConeT(m * polygon))
    elif frictional:
        # Each cone r: (τ_r, F1 T1_r u, F2 T2_r u) with rows interleaved per contact pair.
        tau = sp.csc_matrix((-np.ones(m), (3 * np.arange(m), np.arange(m))), shape=(3 * m, m))
        perm1 = sp.csc_matrix((np.ones(m), (3 * np.arange(m) + 1, np.arange(m))), shape=(3 * m, m))
        perm2 = sp.csc_matrix((np.ones(m), (3 * np.arange(m) + 2, np.arange(m))), shape=(3 * m, m))
        tang = -(perm1 @ sp.diags(F1) @ T1 + perm2 @ sp.diags(F2) @ T2)
        rows.append(sp.hstack([tang, tau]))
        cones += [clarabel.SecondOrderConeT(3)] * m
    A = sp.vstack(rows, format="csc")
    b = np.zeros(A.shape[0])

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = tol
    settings.tol_feas = tol
    settings.max_iter = 400
    solver = clarabel.DefaultSolver(sp.triu(P, format="csc"), q, A, b, cones, settings)
    sol = solver.solve()
    status = str(sol.status)
    if "Solved" not in status:
        raise RuntimeError(f"Clarabel did not solve the reference problem: {status}")
    x = np.asarray(sol.x)
    z = np.asarray(sol.z) * kscale * u_scale  # back to forces (N)
    u = x[:n] * u_scale
    lam_n = z[:m].copy()
    lam_t = np.zeros((m, 2))
    if frictional and polygon is not None:
        # λ_t,r = Σ_j z_rj F_r c_j (stationarity in u).
        zj = z[m:].reshape(m, polygon)
        lam_t[:, 0] = F1 * (zj @ cos)
        lam_t[:, 1] = F2 * (zj @ sin)
    elif frictional:
        w = z[m:].reshape(m, 3)
        # Stationarity in u: K u - f + Nᵀλ_ν - Σ (T1ᵀ F1 w1 + T2ᵀ F2 w2) = 0 (the cone rows
        # carry a minus sign), so the tangential multipliers of (M(g)) are λ_t = -F_r (w1, w2).
        lam_t[:, 0] = -F1 * w[:, 1]
        lam_t[:, 1] = -F2 * w[:, 2]
    return ReferenceSolution(u=u, lam_n=lam_n, lam_t=lam_t, steps=1, status=status)


def solve_coulomb_clarabel(
    K: sp.spmatrix,
    f: np.ndarray,
    N: sp.spmatrix,
    T1: sp.spmatrix,
    T2: sp.spmatrix,
    F1: float | np.ndarray,
    F2: float | np.ndarray,
    rtol: float = 1e-9,
    max_steps: int = 200,
) -> ReferenceSolution:
    """Coulomb friction by successive approximations s⁰ = 0, s^{k+1} = λ_ν(s^k), by Clarabel.

    Stops when ‖λ_ν^{k+1} - λ_ν^k‖ ≤ rtol ‖λ_ν^{k+1}‖; raises RuntimeError if it does not.
    """
    slip = np.zeros(N.shape[0])
    for step in range(1, max_steps + 1):
        sol = solve_tresca_clarabel(K, f, N, T1, T2, slip=slip, F1=F1, F2=F2)
        change = np.linalg.norm(sol.lam_n - slip)
        log.info("reference Coulomb step %d: |Δλ_ν|/|λ_ν| = %.3e", step,
                 change / max(np.linalg.norm(sol.lam_n), 1e-300))
        if change <= rtol * np.linalg.norm(sol.lam_n):
            return ReferenceSolution(sol.u, sol.lam_n, sol.lam_t, step, sol.status)
        slip = sol.lam_n
    raise RuntimeError(f"reference Coulomb fixed point did not converge in {max_steps} steps")
