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
import time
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
    """Coulomb friction by successive approximations s⁰ = 0, s^{k+1} = λ_ν(s^k), by Clarabel
    (:func:`orthofric.friction.fixed_point.coulomb_fixed_point`).

    Stops when ‖λ_ν^{k+1} - λ_ν^k‖ ≤ rtol ‖λ_ν^{k+1}‖; raises RuntimeError if it does not.
    """
    from orthofric.friction.fixed_point import coulomb_fixed_point

    fp = coulomb_fixed_point(
        lambda slip: solve_tresca_clarabel(K, f, N, T1, T2, slip=slip, F1=F1, F2=F2),
        N.shape[0], rtol, max_steps=max_steps,
        observe=lambda step, sol, change: log.info(
            "reference Coulomb step %d: |Δλ_ν|/|λ_ν| = %.3e", step, change))
    if not fp.converged:
        raise RuntimeError(f"reference Coulomb fixed point did not converge in {max_steps} steps")
    sol = fp.solution
    return ReferenceSolution(sol.u, sol.lam_n, sol.lam_t, fp.steps, sol.status)


# --------------------------------------------------------------------------- condensed dual
@dataclass(frozen=True)
class CondensedSolution:
    """Contact multipliers of a condensed-dual solve (contact-pair order) and its status."""

    lam_n: np.ndarray
    lam_t: np.ndarray
    r: np.ndarray  # FCLIB variables (λ_ν, -λ_t1, -λ_t2) per contact, interleaved
    status: str
    iterations: int
    solve_time: float


def solve_condensed_clarabel(W: np.ndarray, q: np.ndarray, slip: np.ndarray,
                             F1: float | np.ndarray, F2: float | np.ndarray,
                             tol: float = 1e-8, polygon: int | None = None,
                             time_limit: float = np.inf) -> CondensedSolution:
    """Tresca on the dense condensed dual by Clarabel: min ½ rᵀWr + qᵀr over r_ν ≥ 0 and
    ‖F_r⁻¹ r_t‖ ≤ s_r (SOC), or, with ``polygon = p``, the inscribed p-gon with vertices
    s_r F_r (cos θ_j, sin θ_j): cos(θ_j + π/p) x1 + sin(θ_j + π/p) x2 ≤ s_r cos(π/p) in
    x = F_r⁻¹ r_t (linear inequalities). W, q unscaled (fclib.CondensedProblem.W_unscaled,
    q_unscaled); s ≥ 0 the nodal slip bounds. A hit time limit gives status "MaxTime".
    """
    import clarabel

    m = len(slip)
    n = 3 * m
    F1 = np.broadcast_to(np.asarray(F1, dtype=float), (m,))
    F2 = np.broadcast_to(np.asarray(F2, dtype=float), (m,))
    # scale to O(1): r = rs * r̂
    wscale = float(np.abs(np.diag(W)).max())
    rs = max(float(np.abs(q).max()) / wscale, 1e-300)
    P = sp.csc_matrix(np.triu(W / wscale))
    qq = q / (wscale * rs)
    sl = np.asarray(slip, dtype=float) / rs
    idx = np.arange(m)
    rows = [sp.csr_matrix((-np.ones(m), (idx, 3 * idx)), shape=(m, n))]
    rhs = [np.zeros(m)]
    cones = [clarabel.NonnegativeConeT(m)]
    if polygon is None:
        # (s_r, r_t1/F1, r_t2/F2) ∈ SOC: rows -Gx + h
        i3 = 3 * idx
        data = np.concatenate([-1.0 / F1, -1.0 / F2])
        ri = np.concatenate([i3 + 1, i3 + 2])
        ci = np.concatenate([i3 + 1, i3 + 2])
        rows.append(sp.csr_matrix((data, (ri, ci)), shape=(3 * m, n)))
        h = np.zeros(3 * m)
        h[i3] = sl
        rhs.append(h)
        cones += [clarabel.SecondOrderConeT(3)] * m
    else:
        p = int(polygon)
        if p < 3:
            raise ValueError(f"polygon must be >= 3 facets, got {polygon!r}")
        phi = 2.0 * np.pi * np.arange(p) / p + np.pi / p
        rr = np.arange(m * p)
        contact = np.repeat(idx, p)
        # n_j·F⁻¹λ_t ≤ s cos(π/p) with λ_t = -r_t: rows -n_j F⁻¹ on r_t (A r ≤ b)
        c1 = -np.tile(np.cos(phi), m) / F1[contact]
        c2 = -np.tile(np.sin(phi), m) / F2[contact]
        rows.append(sp.csr_matrix((np.concatenate([c1, c2]),
                                   (np.concatenate([rr, rr]),
                                    np.concatenate([3 * contact + 1, 3 * contact + 2]))),
                                  shape=(m * p, n)))
        rhs.append(np.repeat(sl, p) * np.cos(np.pi / p))
        cones.append(clarabel.NonnegativeConeT(m * p))
    A = sp.vstack(rows, format="csc")
    b = np.concatenate(rhs)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = tol
    settings.tol_feas = tol
    settings.max_iter = 400
    if np.isfinite(time_limit):
        settings.time_limit = float(time_limit)
    t0 = time.perf_counter()
    solver = clarabel.DefaultSolver(P, qq, A, b, cones, settings)
    sol = solver.solve()
    wall = time.perf_counter() - t0
    status = str(sol.status)
    r = np.asarray(sol.x) * rs
    rr3 = r.reshape(m, 3)
    return CondensedSolution(lam_n=rr3[:, 0].copy(), lam_t=-rr3[:, 1:].copy(), r=r,
                             status=status, iterations=int(sol.iterations), solve_time=wall)
