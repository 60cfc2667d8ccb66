"""Shared helpers of friction/test_contact_qp.py and the integration tests (issue 5): solve a
friction case on a two-beam scene and collect everything the checks need, replicated on every
rank, and an independent primal Clarabel reference of the same discrete Coulomb problem.

All arrays returned here are replicated on every rank (contact-pair numbering of
``decomp.contact``), so assertions on them agree across ranks under MPI.
"""

from __future__ import annotations

from mpi4py import MPI

from dataclasses import dataclass

import numpy as np

from orthofric.benchmarks.two_beams.study import Scene
from orthofric.feti.dual import DualProblem
from orthofric.friction.contact_qp import ContactQP, FrictionResult, tolerances
from orthofric.friction.law import FrictionLaw
from orthofric.friction.solve import CaseRun
from orthofric.post import run_summary

COMM = MPI.COMM_WORLD


@dataclass
class Solved:
    """A solved case, every array replicated on all ranks (contact-pair numbering)."""

    case: FrictionLaw
    result: FrictionResult
    summary: dict
    u: np.ndarray  # (n_primal_nodes, 3), two-body numbering
    lam_n: np.ndarray  # (m,)
    lam_t: np.ndarray  # (m, 2) in (t1, t2)
    un: np.ndarray  # (m,) (u¹ - u²)·ν
    ut: np.ndarray  # (m, 2) (u¹ - u²)·t1, ·t2
    weights: np.ndarray  # (m,) cubature weights ω_r
    points: np.ndarray  # (m, 3)


def allgather_pairs(comm: MPI.Comm, pairs: np.ndarray, values: np.ndarray, m: int) -> np.ndarray:
    """Scatter the rank-local per-pair values into a replicated (m, ...) array."""
    parts = comm.allgather((np.asarray(pairs), np.asarray(values)))
    out = np.zeros((m,) + np.asarray(values).shape[1:])
    for p, v in parts:
        out[p] = v
    return out


def collect(scene: Scene, run: CaseRun) -> Solved:
    """Recover u and gather the contact data of a solved run (collective)."""
    dual, cqp, comm = run.dual, run.contact, run.dual.comm
    u = dual.recover(run.lam)
    summary = comm.bcast(run_summary(run, u, scene.setup_time, 0.0, **scene.summary_entries),
                         root=0)
    interface = scene.decomp.contact
    m = interface.size
    un, ut1, ut2 = dual.contact_jumps(u)
    return Solved(run.case, run.result, summary, u,
                  allgather_pairs(comm, dual.contact_pairs, cqp.normal(run.lam), m),
                  allgather_pairs(comm, dual.contact_pairs, cqp.tangential(run.lam), m),
                  np.asarray(un), np.stack([ut1, ut2], axis=1), interface.weights,
                  interface.points)


def solve_case(scene: Scene, case: FrictionLaw, constraints: str = "ellipse",
               variant: str = "exact", rtol: float = 1e-4, qp_rtol: float | None = None,
               monitor: bool = False, adaptive: bool = True, carry: bool = True) -> Solved:
    """Coulomb friction (or frictionless) on a scene with explicit tolerances (collective).

    ``rtol`` is the fixed-point tolerance, ``qp_rtol`` SMALSE-M's KKT tolerance relative to
    ||P b̃|| (default as in ``study.run_case``: ``friction.tolerances(rtol)``); ``adaptive``
    False solves every Tresca problem of the exact variant to ``qp_rtol`` (the plain
    successive approximations, for tests of the fixed point itself); ``carry`` as in
    ``ContactQP.solve_coulomb``.
    """
    dual = DualProblem(scene.solvers, scene.rows_of(case))
    if qp_rtol is None:
        qp_rtol = tolerances(rtol, variant, case.frictionless).qp_rtol
    cqp = ContactQP(dual, case, constraints, qp_rtol=qp_rtol)
    lam = dual.create_vec()
    result = cqp.solve_coulomb(lam, variant=variant, rtol=rtol, monitor=monitor,
                               adaptive=adaptive, carry=carry)
    out = collect(scene, CaseRun(case, cqp.kind, dual, cqp, lam, result, variant))
    lam.destroy()
    dual.destroy()
    return out


@dataclass
class Reference:
    """Primal Clarabel solution, replicated on every rank."""

    u: np.ndarray  # (n_primal_nodes, 3)
    lam_n: np.ndarray
    lam_t: np.ndarray
    steps: int


def clarabel_coulomb(scene: Scene, case: FrictionLaw, rtol: float = 1e-8,
                     comm: MPI.Comm = COMM) -> Reference:
    """Coulomb by successive approximations, every Tresca step by Clarabel on the untorn
    dolfinx-assembled K (rank 0, then broadcast). Shares no code with TFETI/KPRGP/SMALSE-M."""
    from orthofric.fem.elasticity import assemble_primal
    from orthofric.friction.reference import solve_coulomb_clarabel, solve_tresca_clarabel

    ref = None
    if comm.rank == 0:
        whole = scene.serial()  # every subdomain on this rank
        primal = assemble_primal(whole.decomp, whole.loads, np.array(case.t1),
                                 np.array(case.t2))
        fr = primal.free_dofs
        K, f = primal.K[fr][:, fr], primal.f[fr]
        N, T1, T2 = primal.N[:, fr], primal.T1[:, fr], primal.T2[:, fr]
        if case.frictionless:
            sol = solve_tresca_clarabel(K, f, N, tol=1e-11)
        else:
            sol = solve_coulomb_clarabel(K, f, N, T1, T2, case.f1, case.f2, rtol=rtol)
        u = np.zeros(len(primal.f))
        u[fr] = sol.u
        ref = Reference(u.reshape(-1, 3), sol.lam_n, sol.lam_t, sol.steps)
    return comm.bcast(ref, root=0)


def rel_max(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / max |b| over all entries."""
    return float(np.abs(a - b).max() / np.abs(b).max())


def assert_coulomb_conditions(out: Solved, u_tol: float, slip_tol: float, label: str,
                              law_tol: float = 1e-2) -> dict:
    """Signorini and the Coulomb friction law with slip bound g = λ_ν at every contact node.

    λ_ν ≥ 0 holds by construction (projection) and is checked to round-off. The other
    conditions hold to the accuracy of the solution: u_tol is that accuracy relative to
    max|u| and max λ_ν (penetration, complementarity, ‖F⁻¹λ_t‖ - λ_ν, distance of a slipping
    node to its ellipse); slip_tol the relative size
    (of max ‖F u_t‖) below which a node sticks; law_tol bounds ‖μ/λ_ν - w/‖w‖‖ at the
    slipping nodes. Returns the measured worst values.
    """
    f = np.array([out.case.f1, out.case.f2])
    ln, lt, un, ut = out.lam_n, out.lam_t, out.un, out.ut
    scale_l = np.abs(ln).max()
    scale_u = np.abs(out.u).max()
    mu = lt / f  # circular variables of Remark 2.1
    w = ut * f
    g = np.linalg.norm(mu, axis=1)
    slip = np.linalg.norm(w, axis=1)
    slip_max = slip.max()
    # Signorini: λ_ν ≥ 0, u_ν ≤ 0, λ_ν u_ν = 0
    assert ln.min() >= -1e-9 * scale_l, f"{label}: λ_ν < 0: {ln.min():.3e}"
    pen = un.max() / scale_u
    assert pen <= u_tol, f"{label}: penetration u_ν = {pen:.3e} max|u|"
    compl = np.abs(ln * un).max() / (scale_l * scale_u)
    assert compl <= u_tol, f"{label}: λ_ν u_ν = {compl:.3e}"
    # friction set ‖F⁻¹λ_t‖ ≤ λ_ν (separated nodes: λ_t = 0); the radius of the last solve
    # is the previous λ_ν, which the fixed-point test makes equal to λ_ν within its tolerance
    excess = (g - ln).max() / scale_l
    assert excess <= u_tol, f"{label}: outside the ellipse by {excess:.3e} max λ_ν"
    # stick: strictly inside the ellipse ⇒ no relative tangential displacement
    contact = ln > 1e-3 * scale_l
    inside = contact & (g < (1.0 - 1e-3) * ln)
    stick_slip = slip[inside].max(initial=0.0) / slip_max
    assert stick_slip <= slip_tol, f"{label}: a node inside its ellipse slips ({stick_slip:.2e})"
    # slip: on the ellipse, and μ = λ_ν w / ‖w‖ (Remark 3.2; the stress -λ_t/ω on Ω¹
    # opposes F u_t)
    slipping = contact & (slip > 10 * slip_tol * slip_max)
    assert np.any(slipping), f"{label}: no slipping node: nothing tested"
    on = np.abs(g[slipping] - ln[slipping]).max() / scale_l
    assert on <= u_tol, f"{label}: slipping node off its ellipse by {on:.3e}"
    what = mu[slipping] / ln[slipping, None] - w[slipping] / slip[slipping, None]
    law = np.linalg.norm(what, axis=1).max()
    # (the direction of w is known to ~ (error of u) / ‖w‖)
    assert law <= law_tol, f"{label}: ‖μ/λ_ν - w/‖w‖‖ = {law:.3e}"
    separated = ln <= 1e-3 * scale_l
    assert np.all(g[separated] <= 1e-3 * scale_l)
    stats = dict(contact=int(contact.sum()), inside=int(inside.sum()),
                 slipping=int(slipping.sum()), separated=int(separated.sum()),
                 penetration=f"{pen:.1e}", complementarity=f"{compl:.1e}",
                 outside=f"{excess:.1e}", off_ellipse=f"{on:.1e}", law=f"{law:.1e}",
                 stick_slip=f"{stick_slip:.1e}")
    if COMM.rank == 0:
        print(f"\n[friction] {label}: friction law {stats}")
    return stats


def serial_and_parallel(scene: Scene, case: str, **kwargs) -> tuple[Solved, Solved]:
    """``study.run_case`` of one case on one rank (``Scene.serial`` on rank 0; broadcast)
    and on all ranks: (serial, parallel). Serially both are the same run. Collective."""
    import gc

    from orthofric.benchmarks.two_beams.study import run_case

    comm = scene.solvers.comm
    ref = None
    if comm.rank == 0 and comm.size > 1:
        serial = scene.serial()
        run = run_case(serial, case, monitor=False, **kwargs)
        ref = collect(serial, run)
        run.lam.destroy()
        run.dual.destroy()
        del run, serial
        gc.collect()
    ref = comm.bcast(ref, root=0)
    run = run_case(scene, case, monitor=False, **kwargs)
    out = collect(scene, run)
    run.lam.destroy()
    run.dual.destroy()
    return (out if ref is None else ref), out
