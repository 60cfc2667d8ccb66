"""Algorithm KPRGP (Section 2): KKT proportioning with reduced gradient projections.

min ½xᵀA x - bᵀx over x ∈ Λ (separable bounds, circles, ellipses). Each iteration is one of

- a CG step on the face W(x^(s)) of the last expansion/proportioning iterate x^(s)
  (directions conjugate on the free variables),
- an expansion step x - α φ (φ the free part of the reduced gradient), taken when the CG step
  would leave the face; we first move to the boundary along the CG direction by the largest
  feasible step (this costs no A application and only decreases q, as in MPGP),
- a proportioning step x - α ψ (ψ the chopped part), when the proportioning test (2.3)
  ψᵀr <= Γ φᵀr fails.

Every step costs exactly one application of A (an expansion two: the failed CG trial and the
step; three when a projected expansion is tried and not kept); the gradient r = A x - b is
kept by recurrence. A may be only positive semidefinite: a
CG direction of zero curvature is followed to the boundary of Λ (and the problem is reported
unbounded if there is none); one of negative curvature stops the run with
DIVERGED_INDEFINITE_MAT.

:class:`KPRGPOptions` selects the levers of issue 9 (all off: the paper's algorithm):

- step lengths of the expansion and proportioning steps: ``fixed`` α (the paper), ``opt``
  (the projected step of length α followed by the exact minimiser of q on the segment from x to
  it, t = min(1, dᵀr / dᵀAd): free, because A d is needed for the gradient update anyway),
  and for proportioning also ``bb`` (trial length Barzilai-Borwein σ = sᵀs / sᵀAs of the last
  step, then the same exact minimiser on the segment, which makes it monotone);
- the expansion ``projected`` (issue 21; the tuned variant's default): when the CG step is
  blocked, follow the CG direction past the first ellipse it hits, up to the CG length or the
  first bound, and project back onto the crossed ellipses (:func:`_projected_expansion`),
  kept when it decreases q at least as much as the half step; else the half step and the
  gradient step (``std``). With friction many pairs reach their ellipse along one CG
  direction (the slip zone growing), and ``std`` adds them one expansion (two A) each;
- MPGP's splitting (Dostál and Kozubek 2012): the reduced gradient of an active ellipse that
  -r pushes outward counts as free (it can only slide along the boundary), only blocks that
  can leave the boundary are chopped; a "sliding" step P_Λ(x - σ r) on the free variables and
  those blocks replaces CG when they carry most of φᵀr (counted as a proportioning step: one
  A on the active blocks).
- the curved face (``face="curved"``, issue 21; the tuned variant's default): with the flat
  face a sliding ellipse (active, -r pushing outward: the slip zone of friction) is chopped and
  moves only by proportioning steps of length α, which on eccentric ellipses and soft
  tangential directions took thousands of A applications. The curved face counts the sliding
  blocks as free (MPGP's splitting) and, when the flat test (2.3) with them chopped fails (or
  CG on the flat face stagnates, ``STAGNATION_STEPS``), takes a Newton step on the free
  variables and the sliding ellipses' tangent lines with the
  Lagrangian's curvature μ∇²c (sets.Face; :func:`_newton_step`: preconditioned CG, then
  the projection back onto the ellipses and the minimiser on the segment). It costs its CG
  iterations plus one A (``Counters.newton``, ``newton_cg``). Elsewhere it is KPRGP; without
  sliding blocks (frictionless) the same iteration.

Collective: x, b are distributed PETSc Vecs, the constraint blocks are rank-local.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from orthofric._mpi import global_dot, global_min
from orthofric.qp.problem import global_norm
from orthofric.qp.registry import Option, QPType, register
from orthofric.qp.sets import EllipseSet, Face, ProductSet

logger = logging.getLogger(__name__)


#: A CG direction with pᵀAp < -CURVATURE_RTOL ||p||² ||A|| proves A indefinite (beyond
#: round-off); pᵀAp = 0 (A only PSD) is followed to the boundary of Λ.
CURVATURE_RTOL = float(np.sqrt(np.finfo(float).eps))


class ConvergedReason(IntEnum):
    """Why a solve stopped; positive converged, negative diverged (named like KSP's)."""

    CONVERGED_RTOL = 2
    CONVERGED_ATOL = 3
    CONVERGED_INNER = 10  # inner KPRGP run met its (SMALSE-M) tolerance
    ITERATING = 0
    DIVERGED_ITS = -3
    DIVERGED_BREAKDOWN = -5
    DIVERGED_INDEFINITE_MAT = -8
    DIVERGED_NANORINF = -9


@dataclass
class Counters:
    """Mutable work counters shared by KPRGP and SMALSE-M.

    Attributes:
        hessian_multiplications: applications of A (the "Hessian multiplications" of
            Table 1).
        cg, expansion, proportioning: steps of each type.
        newton: Newton steps on the curved face (``face="curved"``), each of ``newton_cg``
            CG iterations (one A each) and one A for the projected step.
        expansion_rejected: expansions ``projected`` whose projected CG step was not kept
            (one A each, spent before the ``std`` expansion that follows).
        iterations: KPRGP iterations (sum of the four step counts).
        outer: SMALSE-M outer iterations.
        replacements: mixed precision (``QPProblem.A_fast``): gradients recomputed with A at
            the iterate (one A application each, in ``hessian_multiplications``).
    """

    hessian_multiplications: int = 0
    cg: int = 0
    expansion: int = 0
    proportioning: int = 0
    newton: int = 0
    newton_cg: int = 0
    expansion_rejected: int = 0
    outer: int = 0
    replacements: int = 0

    @property
    def iterations(self) -> int:
        return self.cg + self.expansion + self.proportioning + self.newton


SPLITS = ("kprgp", "mpgp")


EXPANSIONS = ("std", "projected")


FACES = ("flat", "curved")


#: Curved face: the Newton step's CG stops at ||Π(r - H v)|| <= NEWTON_RTOL ||Π r||.
NEWTON_RTOL = 0.1



#: Curved face: |rᵀd| <= ROUNDOFF ||r|| ||x|| is round-off in the Newton step's line search.
ROUNDOFF = 100 * float(np.finfo(float).eps)


#: Curved face: CG iterations of one Newton step at most.
NEWTON_MAX_CG = 200


#: Curved face: a Newton step also where the flat test passes but the last STAGNATION_STEPS
#: CG steps on the flat face have not reduced ||r^red|| below STAGNATION_FACTOR times its
#: value at the first of them (the error is in the sliding tangents the flat face holds).
#: Issue 21's random QP (n 150): 887 -> 783 A; seeds 1-6, n 150 and 60: 9,805 -> 9,284. The
#: FE problems of benchmark_friction never reach it (their counts unchanged); 8 steps took the
#: Hertz slice from 59 to 113 F, 15 gave the random QP 841.
STAGNATION_STEPS = 10
STAGNATION_FACTOR = 0.5


EXPANSION_LENGTHS = ("fixed", "opt")


PROPORTIONING_LENGTHS = ("fixed", "opt", "bb")


@dataclass(frozen=True)
class KPRGPOptions:
    """Levers of the KPRGP iteration (the defaults are the paper's algorithm).

    Attributes:
        split: ``kprgp`` (active blocks chopped) or ``mpgp`` (sliding blocks free).
        expansion: ``std`` (half step, then a step along the free gradient) or ``projected``
            (the projected CG step when it beats the half step, see
            :func:`_projected_expansion`).
        expansion_length: step length of the expansion's gradient step: fixed or opt.
        proportioning_length: step length of proportioning (and sliding) steps: fixed, opt, bb.
        face: ``flat`` (active blocks fixed on the face) or ``curved`` (sliding ellipses move
            along their tangents: Newton steps on the face, see :func:`_newton_step`).
    """

    split: str = "kprgp"
    expansion: str = "std"
    expansion_length: str = "fixed"
    proportioning_length: str = "fixed"
    face: str = "flat"

    def __post_init__(self) -> None:
        for name, value, allowed in (
            ("split", self.split, SPLITS), ("expansion", self.expansion, EXPANSIONS),
            ("expansion_length", self.expansion_length, EXPANSION_LENGTHS),
            ("proportioning_length", self.proportioning_length, PROPORTIONING_LENGTHS),
            ("face", self.face, FACES),
        ):  # fmt: skip
            if value not in allowed:
                raise ValueError(f"{name}: expected one of {allowed}, got {value!r}")


PAPER = KPRGPOptions()
"""The paper's KPRGP (fixed α in every gradient step, active blocks chopped)."""


@dataclass
class KPRGPState:
    """Vectors and scalars of a KPRGP run (kept so that runs can be continued).

    Attributes:
        x: current iterate (feasible).
        r: gradient A x - b at x (valid when ``r_valid``).
        r_valid: whether r corresponds to x.
        norm_red: ||r^red(x)|| at exit.
        history: per-iteration (step type, ||r^red||) records.
        sigma_bb: Barzilai-Borwein length sᵀs / sᵀAs of the last step (nan before one).
    """

    x: PETSc.Vec
    r: PETSc.Vec
    r_valid: bool = False
    norm_red: float = np.inf
    history: list = field(default_factory=list)
    sigma_bb: float = np.nan




def _segment_step(
    comm: MPI.Comm, A: PETSc.Mat, x: PETSc.Vec, r: PETSc.Vec, new: np.ndarray, d: PETSc.Vec,
    Ad: PETSc.Vec, search: bool, state: KPRGPState,
) -> None:
    """Move x towards the feasible point ``new`` (one A application): the full step, or with
    ``search`` the minimiser of q on the segment [x, new] (t = min(1, dᵀr / dᵀAd), d = x - new),
    which stays in Λ by convexity. Updates r and the Barzilai-Borwein length."""
    xa = x.array
    d.array[:] = xa - new
    A.mult(d, Ad)
    da, ada = d.array, Ad.array
    dd, dad = global_dot(comm, da, da), global_dot(comm, da, ada)
    t = 1.0
    if search and dad > 0.0:
        rd = global_dot(comm, r.array, da)
        if rd > 0.0:  # rd <= 0 only by round-off of a projection: keep the full step
            t = min(1.0, rd / dad)
    if t == 1.0:
        xa[:] = new
    else:
        xa -= t * da
    r.axpy(-t, Ad)
    if dad > 0.0:
        state.sigma_bb = dd / dad


def _newton_step(
    comm: MPI.Comm, A: PETSc.Mat, sets: ProductSet, face: Face, x: PETSc.Vec, r: PETSc.Vec,
    p: PETSc.Vec, Ap: PETSc.Vec, d: PETSc.Vec, alpha: float, counters: Counters,
    stop: Callable[[float, PETSc.Vec], ConvergedReason], psi2: float,
) -> bool:
    """One Newton step on the curved face (``face="curved"``): preconditioned CG on
    Πᵀ(A + D)Π v = Π r (one A application per iteration; preconditioner 1/(1 + α κ) on the
    tangent coordinates, which takes out the curvature of very eccentric ellipses), stopped at
    the relative residual NEWTON_RTOL, or as soon as ``stop`` accepts the model's point x - v
    with the estimate (||Π(r - H v)||² + ψ2)^½ of its ||r^red|| (ψ2 = ||ψ||² at x; the caller
    tests the true one after the step; inside SMALSE-M the inner tolerance is often met after
    a few iterations), or where a free variable would leave Λ (the full CG step is kept: its
    projection ends on that boundary, and the block becomes active). Then the projected step
    P_Λ(x - v), back onto the sliding ellipses, and the minimiser of q on the segment to it
    (one more A; the full step where rᵀd is round-off). Returns False, with x and r
    unchanged, if that segment is not a descent direction (the caller then takes a gradient
    step). Collective."""
    xa, ra = x.array, r.array
    prec = np.ones_like(xa)
    prec[face.i1] = prec[face.i2] = 1.0 / (1.0 + alpha * face.kappa)
    res = face.project(ra)
    z = face.project(prec * res)
    v = np.zeros_like(xa)
    pa = p.array
    pa[:] = z
    rz = global_dot(comm, res, z)
    goal = NEWTON_RTOL**2 * global_dot(comm, res, res)
    for _ in range(NEWTON_MAX_CG):
        A.mult(p, Ap)
        counters.hessian_multiplications += 1
        counters.newton_cg += 1
        hp = face.project(Ap.array) + face.curvature(pa)
        php = global_dot(comm, pa, hp)
        if not php > 0.0:
            break
        a = rz / php
        a_f = global_min(comm, sets.feasible_step(xa - v, np.where(face.free, pa, 0.0)))
        if a >= a_f:
            v += a * pa
            break
        v += a * pa
        res -= a * hp
        rr = global_dot(comm, res, res)
        if rr <= goal:
            break
        da = d.array
        da[:] = xa - v
        if stop(float(np.sqrt(rr + psi2)), d) != ConvergedReason.ITERATING:
            break
        z = face.project(prec * res)
        rz_new = global_dot(comm, res, z)
        pa[:] = z + (rz_new / rz) * pa
        rz = rz_new
    new = xa - v
    sets.project(new)
    da = d.array
    da[:] = xa - new
    A.mult(d, Ap)
    counters.hessian_multiplications += 1
    rd, dad = global_dot(comm, ra, da), global_dot(comm, da, Ap.array)
    # near the solution rᵀd is round-off: the normal part of r on the active blocks (large)
    # times the projection's error in x (ε ||x||); there the full step is kept
    floor = ROUNDOFF * global_norm(ra, comm) * global_norm(xa, comm)
    if abs(rd) <= floor:
        t = 1.0
    elif rd > 0.0 and dad > 0.0:
        t = min(1.0, rd / dad)
    else:
        return False
    if t == 1.0:
        xa[:] = new
    else:
        xa -= t * da
    r.axpy(-t, Ap)
    return True


@dataclass(frozen=True)
class _Measures:
    """The reductions of one KPRGP iteration at x (each floored as in (2.3)): ||r^red||,
    ψᵀr, φᵀr, ||r_free||², ||ψ||², and for the split of the sliding blocks (curved face,
    MPGP) (ψ + φ_s)ᵀr, φ_fᵀr and φ_sᵀr (φ_s the reduced gradient of the sliding blocks,
    φ_f = φ - φ_s)."""

    norm_red: float
    psi_r: float
    phi_r: float
    rf_r: float
    psi2: float
    chopped_and_sliding_r: float = np.nan
    flat_free_r: float = np.nan
    sliding_r: float = np.nan


def _measures(comm: MPI.Comm, sets: ProductSet, xa: np.ndarray, ra: np.ndarray, alpha: float,
              active: np.ndarray, chop: np.ndarray, split: bool) -> _Measures:
    """All the iteration's tests in one reduction. On the unconstrained entries (the gluing
    and Dirichlet multipliers: all but a few per cent of the TFETI dual) r^red = φ = r_free =
    r and ψ = 0, so one pass over them gives their part of every sum (``free_dot``); the rest
    is computed on the constrained entries only, not on full-length arrays. Collective."""
    c = sets.constrained
    rc = ra[c]
    red = (xa[c] - sets.projected_step_constrained(xa, ra, alpha)) / alpha
    chop_c = chop[c]
    psi = np.where(chop_c, red, 0.0)
    phi = red - psi
    rf = np.where(active[c], 0.0, rc)
    terms = [sets.free_dot(ra, ra), red @ red, psi @ rc, psi @ psi, phi @ rc, phi @ phi,
             rf @ rf]
    if split:
        phi_s = np.where(active[c] & ~chop_c, red, 0.0)
        q, f = psi + phi_s, phi - phi_s
        terms += [q @ rc, q @ q, f @ rc, f @ f, phi_s @ rc, phi_s @ phi_s]
    t = np.array(terms, dtype=float)
    comm.Allreduce(MPI.IN_PLACE, t, op=MPI.SUM)
    free = t[0]
    ss = free + t[1]
    if np.isfinite(ss) and ss > 1e-250:
        norm_red = float(np.sqrt(ss))
    else:  # over- or underflow of the squares: the safe norm of the whole r^red
        norm_red = global_norm(sets.reduced_gradient(xa, ra, alpha), comm)
    out = dict(norm_red=norm_red, psi_r=max(t[2], alpha * t[3]),
               phi_r=max(free + t[4], alpha * (free + t[5])), rf_r=free + t[6], psi2=t[3])
    if split:
        out.update(chopped_and_sliding_r=max(t[7], alpha * t[8]),
                   flat_free_r=max(free + t[9], alpha * (free + t[10])),
                   sliding_r=max(t[11], alpha * t[12]))
    return _Measures(**out)


def _length(kind: str, alpha: float, state: KPRGPState) -> float:
    """Trial length σ of a gradient step: α (fixed, opt) or the last BB length (bb); never
    below α (the fixed step already decreases q)."""
    if kind != "bb":
        return alpha
    sigma = state.sigma_bb
    return max(alpha, sigma) if np.isfinite(sigma) else alpha


def _projected_expansion(
    comm: MPI.Comm, A: PETSc.Mat, sets: ProductSet, x: PETSc.Vec, r: PETSc.Vec, p: PETSc.Vec,
    Ap: PETSc.Vec, d: PETSc.Vec, w: PETSc.Vec, a_cg: float, a_f: float, counters: Counters,
) -> bool:
    """The expansion ``projected``: from x, where the CG step x - a_cg p is blocked at a_f,
    the point P_Λ(x - τ p) with τ = min(a_cg, the first bound's step along p): the ellipses
    crossed on the way are projected back (the pairs that reach their friction ellipse along
    this direction become active together), no bound is crossed. Kept, with r updated (one A
    application, into ``w``, counted), when q decreases at least as much as at the half step
    x - a_f p (q along p is known: no A); else x, r are unchanged and False is returned (the A
    application is spent, or none if τ <= a_f). Collective."""
    xa, pa = x.array, p.array
    a_b = global_min(comm, min((b.feasible_step(xa, pa) for b in sets.blocks
                                if not isinstance(b, EllipseSet)), default=np.inf))
    tau = min(a_cg, a_b)
    if not tau > a_f:
        return False
    ra = r.array
    dq_half = a_f * (0.5 * a_f * global_dot(comm, pa, Ap.array) - global_dot(comm, ra, pa))
    new = xa - tau * pa
    sets.project(new)
    da = d.array
    da[:] = xa - new
    A.mult(d, w)
    counters.hessian_multiplications += 1
    dq = 0.5 * global_dot(comm, da, w.array) - global_dot(comm, ra, da)
    if not dq <= dq_half:
        counters.expansion_rejected += 1
        return False
    xa[:] = new
    r.axpy(-1.0, w)
    return True


def kprgp(
    A: PETSc.Mat,
    b: PETSc.Vec,
    sets: ProductSet,
    state: KPRGPState,
    alpha: float,
    gamma: float,
    stop: Callable[[float, PETSc.Vec], ConvergedReason],
    max_it: int,
    counters: Counters,
    monitor: Callable[[int, str, float], None] | None = None,
    options: KPRGPOptions | None = None,
    precondition: Callable[[np.ndarray], np.ndarray] | None = None,
) -> ConvergedReason:
    """Run KPRGP from state.x until ``stop`` says so or max_it iterations are done.

    Collective. state.x is first projected onto Λ (needed when Λ changed between calls, e.g.
    new radii); state.r is updated by recurrence (one A application if x moved).

    Args:
        A: Hessian (PSD), applied with ``A.mult``.
        b: linear term.
        sets: the constraint set Λ (process-local blocks).
        state: iterate and gradient, updated in place.
        alpha: fixed step α in (0, 2/||A||); also the α of r^red, the stopping measure.
        gamma: proportioning constant Γ > 0.
        stop: stop(norm_red, x) -> reason (ITERATING to continue).
        max_it: iteration limit of this call.
        counters: work counters, updated in place.
        monitor: called as monitor(it, step, norm_red) after each test of the residual.
        options: the levers (None: the paper's algorithm).
        precondition: z = M⁻¹ r on local arrays, applied in face: the CG steps take their
            directions from z = R_F M⁻¹ R_F r (qp.preconditioning); None: z = R_F r. The
            Newton steps of the curved face keep their own diagonal d = 1/(1 + α κ): with M⁻¹
            there as Π d^½ M⁻¹ d^½ Π the two beams' case d took 214 F against 135 (the punch
            50 against 68), as R_F M⁻¹ R_F + α d on the sliding tangents 138 and 77.

    Returns:
        The reason the run stopped.
    """
    opt = PAPER if options is None else options
    mpgp = opt.split == "mpgp"
    curved = opt.face == "curved"
    need_bb = opt.proportioning_length == "bb"
    comm = b.getComm().tompi4py()
    x, r = state.x, state.r
    p, Ap, d, w = x.duplicate(), x.duplicate(), x.duplicate(), x.duplicate()
    xa = x.array
    old = xa.copy()
    sets.project(xa)
    if not state.r_valid:
        A.mult(x, r)
        r.axpy(-1.0, b)
        counters.hessian_multiplications += 1
        state.r_valid = True
    elif comm.allreduce(int(not np.array_equal(old, xa)), op=MPI.MAX):
        d.array[:] = xa - old
        A.mult(d, Ap)
        r.axpy(1.0, Ap)
        counters.hessian_multiplications += 1
    cg_on = False
    pAp = np.nan  # pᵀAp of the last CG step (its p, Ap are kept while cg_on)
    # curved: after a failed Newton step (near round-off, a projected Newton step need not
    # descend), the flat face until the active set changes (an expansion or proportioning)
    blocked = False
    run, run_start = 0, np.inf  # CG steps on the flat face since another step, ||r^red|| then
    reason = ConvergedReason.DIVERGED_ITS

    def chopped(xa: np.ndarray, ra: np.ndarray, active: np.ndarray) -> np.ndarray:
        # the blocks whose reduced gradient is chopped: all active ones (KPRGP), or those
        # that may leave the boundary (MPGP; the sliding ones count as free)
        sliding = mpgp or (curved and not blocked)  # noqa: B023 (read at the call)
        return active & ~sets.sliding_mask(xa, ra, active) if sliding else active

    try:
        for it in range(max_it + 1):
            xa, ra = x.array, r.array
            # NaN or inf anywhere makes a sum non-finite: one pass each, no mask
            bad = int(not (np.isfinite(np.add.reduce(xa)) and np.isfinite(np.add.reduce(ra))))
            if comm.allreduce(bad, op=MPI.MAX):
                reason = ConvergedReason.DIVERGED_NANORINF
                break
            active = sets.active_mask(xa)
            chop = chopped(xa, ra, active)
            m = _measures(comm, sets, xa, ra, alpha, active, chop, mpgp or curved)
            norm_red = m.norm_red
            state.norm_red = norm_red
            if monitor is not None:
                monitor(it, state.history[-1][0] if state.history else "start", norm_red)
            reason = stop(norm_red, x)
            if reason != ConvergedReason.ITERATING:
                break
            if it == max_it:
                reason = ConvergedReason.DIVERGED_ITS
                break
            # (2.3) with ψᵀr, φᵀr floored by their theoretical lower bounds α||ψ||², α||φ||²
            # (projection property); without the floor, round-off on very eccentric active
            # ellipses can make ψᵀr slightly negative and stall KPRGP in empty CG steps.
            psi_r, phi_r, rf_r = m.psi_r, m.phi_r, m.rf_r
            slide = newton = False
            if curved and not blocked:
                # Newton on the curved face when the sliding blocks must move: the flat test
                # (2.3), with them chopped, fails; otherwise KPRGP's CG step on the free ones
                face = sets.face(xa, ra, active)
                flat_ok = m.chopped_and_sliding_r <= gamma * m.flat_free_r and rf_r > 0.0
                stagnated = run >= STAGNATION_STEPS and norm_red > STAGNATION_FACTOR * run_start
                newton = (comm.allreduce(face.n_sliding, op=MPI.SUM) > 0
                          and psi_r <= gamma * phi_r and not (flat_ok and not stagnated))
            elif mpgp:
                # slide when the sliding blocks carry more of φᵀr than the free variables
                # (both measured with the same floor as φᵀr above)
                slide = m.sliding_r > m.flat_free_r
            if newton:
                psi2 = m.psi2
                # ---- Newton step on the curved face, or a gradient step on it if that fails
                cg_on = False
                counters.newton += 1  # also a failed one: its A applications are spent
                run = 0
                state.history.append(("newton", norm_red))
                if _newton_step(comm, A, sets, face, x, r, p, Ap, d, alpha, counters, stop,
                                psi2):
                    continue
                blocked = True
                new = np.where(chop, xa, sets.projected_step(xa, ra, alpha))
                _segment_step(comm, A, x, r, new, d, Ap, False, state)
                counters.hessian_multiplications += 1
                counters.proportioning += 1
                state.history.append(("proportioning", norm_red))
                continue
            if psi_r <= gamma * phi_r and rf_r > 0.0 and not slide:
                # ---- conjugate gradient step on the face
                r_free = ra.copy()
                r_free[sets.constrained[active[sets.constrained]]] = 0.0
                pa = p.array
                z = r_free if precondition is None else np.where(
                    active, 0.0, precondition(r_free))
                if cg_on:  # pAp of the last CG step: p and Ap are unchanged since
                    beta = global_dot(comm, z, Ap.array) / pAp
                    pa[:] = z - beta * pa
                else:
                    pa[:] = z
                A.mult(p, Ap)
                counters.hessian_multiplications += 1
                pAp = p.dot(Ap)
                if not np.isfinite(pAp):  # overflow (huge b): no step length is meaningful
                    reason = ConvergedReason.DIVERGED_NANORINF
                    break
                if pAp < 0 and pAp < -CURVATURE_RTOL * p.dot(p) / alpha:  # 1/α ~ ||A||
                    reason = ConvergedReason.DIVERGED_INDEFINITE_MAT
                    break
                a_cg = global_dot(comm, r_free, pa) / pAp if pAp > 0 else np.inf
                a_f = global_min(comm, sets.feasible_step(xa, pa))
                if a_cg <= a_f and np.isfinite(a_cg):
                    x.axpy(-a_cg, p)
                    r.axpy(-a_cg, Ap)
                    counters.cg += 1
                    run_start = norm_red if run == 0 else run_start
                    run += 1
                    state.history.append(("cg", norm_red))
                    if need_bb and pAp > 0:
                        state.sigma_bb = p.dot(p) / pAp
                    cg_on = True
                    continue
                if not np.isfinite(a_f):
                    reason = ConvergedReason.DIVERGED_INDEFINITE_MAT
                    break
                counters.expansion += 1
                if opt.expansion == "projected" and _projected_expansion(
                        comm, A, sets, x, r, p, Ap, d, w, a_cg, a_f, counters):
                    state.history.append(("expansion", norm_red))
                    cg_on = blocked = False
                    run = 0
                    continue
                # half step to the boundary, then expansion
                x.axpy(-a_f, p)
                r.axpy(-a_f, Ap)
                xa, ra = x.array, r.array
                sets.project(xa)
                active = sets.active_mask(xa)
                chop = chopped(xa, ra, active)
                if need_bb and pAp > 0:
                    state.sigma_bb = p.dot(p) / pAp
                new = np.where(chop, xa, sets.projected_step(xa, ra, alpha))
                step = "expansion"
                search = opt.expansion_length != "fixed"
            else:
                # ---- proportioning step: release/move the chopped blocks (or, MPGP, slide
                # the free variables and the sliding blocks)
                sigma = _length(opt.proportioning_length, alpha, state)
                ys = sets.projected_step(xa, ra, sigma)
                if slide and psi_r <= gamma * phi_r:
                    new, step = np.where(chop, xa, ys), "proportioning"
                else:
                    new, step = np.where(chop, ys, xa), "proportioning"
                search = opt.proportioning_length != "fixed"
                counters.proportioning += 1
            _segment_step(comm, A, x, r, new, d, Ap, search, state)
            counters.hessian_multiplications += 1
            state.history.append((step, norm_red))
            cg_on = blocked = False
            run = 0
    finally:
        for v in (p, Ap, d, w):
            v.destroy()
    return reason


Minimiser = Callable[..., ConvergedReason]
"""minimise(A, b, sets, state, alpha, stop, max_it, counters, monitor) -> reason: a run of a
bound-constrained solver from state.x (the inner solve of SMALSE-M, or the whole solve)."""


ALPHA = Option("qps_kprgp_alpha", "alpha_factor", float, 1.9,
               "alpha ||A|| (alpha in (0, 2/||A||)): the gradient step (all inner types)",
               "a value in (0, 2)", lambda v: 0 < v < 2)
"""The step α ||A|| of KPRGP, also the first step of SPG and twice FISTA's: one option of
every bound-constrained type (its name kept from when KPRGP was the only one)."""


class BoundConstrained(QPType):
    """A solver of min ½xᵀAx - bᵀx, x ∈ Λ without G x = e: the set-up (||A||, α) and the
    solve shared by KPRGP, SPG and FISTA, each of which supplies :meth:`minimise`. The same
    object is SMALSE-M's inner solver (then only ``minimise`` is called).

    The ``qps`` of the lifecycle methods is the owning :class:`orthofric.qp.solver.QPSolver`.
    """

    OPTIONS: tuple[Option, ...] = (ALPHA,)

    precondition: Callable[[np.ndarray], np.ndarray] | None = None
    """M⁻¹ applied in face (``qp.preconditioning``; KPRGP only), set by the owner's set-up."""

    def minimise(self, A: PETSc.Mat, b: PETSc.Vec, sets: ProductSet, state: KPRGPState,
                 alpha: float, stop: Callable[[float, PETSc.Vec], ConvergedReason],
                 max_it: int, counters: Counters,
                 monitor: Callable[[int, str, float], None] | None) -> ConvergedReason:
        """Run from state.x until ``stop`` says so or max_it iterations are done."""
        raise NotImplementedError

    def set_up(self, qps: Any) -> None:
        """||A|| by Lanczos, α = alpha ||A|| / ||A||, the state vectors. Collective."""
        qp = qps.work_qp
        qps.norm_A = qps.norm_estimate(qp)
        qps.alpha = self.alpha_factor / qps.norm_A
        self.state = KPRGPState(qp.create_vec(), qp.create_vec())
        self.precondition = qps.in_face()

    def solve(self, qps: Any, x0: PETSc.Vec | None, mu0: np.ndarray | None,
              restart: bool) -> tuple[ConvergedReason, list]:
        """One run of :meth:`minimise` from x0 (zero if None) to the solver's tolerance, in
        the original variables under qps_circular. ``mu0``, ``restart`` are unused."""
        qp, st = qps.work_qp, self.state
        x0 = qps.to_work(x0)
        if x0 is None:
            st.x.set(0.0)
        else:
            x0.copy(st.x)
        st.r_valid = False
        st.history = []
        tol = qps.tolerance()
        rel = qps.rtol * qps.scale >= qps.atol

        def stop(norm_red: float, x: PETSc.Vec) -> ConvergedReason:
            if qps.transform is not None:
                norm_red = qps.original_kkt(
                    x.getArray(readonly=True), st.r.getArray(readonly=True)
                )[0]
            if norm_red <= tol:
                return ConvergedReason.CONVERGED_RTOL if rel else ConvergedReason.CONVERGED_ATOL
            return ConvergedReason.ITERATING

        def monitor(it: int, step: str, norm_red: float) -> None:
            qps.inner_monitor(it, step, norm_red, 0.0)

        reason = self.minimise(qp.A, qp.b, qp.sets, st, qps.alpha, stop, qps.max_it,
                               qps.counters, monitor if qps.monitor else None)
        return reason, st.history

    def solution(self, qps: Any) -> tuple[PETSc.Vec, float, float, np.ndarray | None]:
        """(x in the working variables, ||r^red|| in the original ones, ||Gx - e|| = 0, no
        multipliers) after :meth:`solve`."""
        st = self.state
        norm_red = st.norm_red
        if qps.transform is not None:
            norm_red = qps.original_kkt(st.x.getArray(readonly=True),
                                        st.r.getArray(readonly=True))[0]
        return st.x, norm_red, 0.0, None


KPRGP_VARIANTS = ("paper", "tuned")


@register
class KPRGPType(BoundConstrained):
    """``-qps_type kprgp``: :func:`kprgp` with its levers (:class:`KPRGPOptions`)."""

    name = "kprgp"
    OPTIONS = (
        ALPHA,
        Option("qps_kprgp_gamma", "gamma", float, 1.0, "Gamma of the proportioning test (2.3)",
               "> 0", lambda v: v > 0),
        Option("qps_kprgp_variant", "variant", str, "tuned",
               "paper: the paper's KPRGP (fixed alpha steps, ignores the four options below); "
               "tuned: the levers below", choices=KPRGP_VARIANTS),
        Option("qps_kprgp_split", "split", str, "kprgp",
               "gradient splitting: kprgp (active blocks chopped) or mpgp (sliding ellipses "
               "free)", choices=SPLITS),
        Option("qps_kprgp_expansion", "expansion", str, "projected",
               "expansion: std (half step + free gradient step) or projected (the CG step "
               "projected onto the ellipses it crosses, when it beats the half step)",
               choices=EXPANSIONS),
        Option("qps_kprgp_expansion_length", "expansion_length", str, "fixed",
               "length of the expansion's gradient step: fixed alpha or opt (exact on the "
               "projected segment)", choices=EXPANSION_LENGTHS),
        Option("qps_kprgp_proportioning_length", "proportioning_length", str, "fixed",
               "proportioning step length: fixed, opt or bb", choices=PROPORTIONING_LENGTHS),
        Option("qps_kprgp_face", "face", str, "curved",
               "flat (active blocks fixed) or curved (Newton steps on the free variables and "
               "the sliding ellipses' tangents)", choices=FACES),
    )

    @property
    def options(self) -> KPRGPOptions:
        """The levers of the chosen variant."""
        if self.variant == "paper":
            return PAPER
        return KPRGPOptions(self.split, self.expansion, self.expansion_length,
                            self.proportioning_length, self.face)

    def minimise(self, A: PETSc.Mat, b: PETSc.Vec, sets: ProductSet, state: KPRGPState,
                 alpha: float, stop: Callable[[float, PETSc.Vec], ConvergedReason],
                 max_it: int, counters: Counters,
                 monitor: Callable[[int, str, float], None] | None) -> ConvergedReason:
        return kprgp(A, b, sets, state, alpha, self.gamma, stop, max_it, counters, monitor,
                     options=self.options, precondition=self.precondition)

    def view(self) -> str:
        levers = "" if self.variant == "paper" else (
            f" (split {self.split}, expansion {self.expansion}, lengths "
            f"{self.expansion_length}/{self.proportioning_length}, face {self.face})")
        return f"alpha*||A|| {self.alpha_factor:g}, Gamma {self.gamma:g}, KPRGP {self.variant}" \
            + levers
