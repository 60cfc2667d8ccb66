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
step); the gradient r = A x - b is kept by recurrence. A may be only positive semidefinite: a
CG direction of zero curvature is followed to the boundary of Λ (and the problem is reported
unbounded if there is none); one of negative curvature stops the run with
DIVERGED_INDEFINITE_MAT.

:class:`KPRGPOptions` selects the levers of issue 9 (all off: the paper's algorithm):

- step lengths of the expansion and proportioning steps: ``fixed`` α (the paper), ``opt``
  (the projected step of length α followed by the exact minimiser of q on the segment from x to
  it, t = min(1, dᵀr / dᵀAd): free, because A d is needed for the gradient update anyway),
  ``bb`` (trial length Barzilai-Borwein σ = sᵀs / sᵀAs of the last step, then the same exact
  minimiser on the segment, which makes it monotone), ``optapprox`` (expansion only: trial
  length the exact CG step along the direction that hit the boundary);
- the expansion ``projcg`` (Kružík et al. 2020): project the full CG step, x ← P_Λ(x - α_cg p),
  then the minimiser on the segment, instead of the half step and the gradient step;
- MPGP's splitting (Dostál and Kozubek 2012): the reduced gradient of an active ellipse that
  -r pushes outward counts as free (it can only slide along the boundary), only blocks that
  can leave the boundary are chopped; a "sliding" step P_Λ(x - σ r) on the free variables and
  those blocks replaces CG when they carry most of φᵀr (counted as a proportioning step: one
  A on the active blocks).
- the curved face (``face="curved"``, issue 21; the tuned variant's default): with the flat
  face a sliding ellipse (active, -r pushing outward: the slip zone of friction) is chopped and
  moves only by proportioning steps of length α, which on eccentric ellipses and soft
  tangential directions took thousands of A applications. The curved face counts the sliding
  blocks as free (MPGP's splitting) and, when the flat test (2.3) with them chopped fails,
  takes a Newton step on the free variables and the sliding ellipses' tangent lines with the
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
from orthofric.qp.sets import Face, ProductSet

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
    outer: int = 0
    replacements: int = 0

    @property
    def iterations(self) -> int:
        return self.cg + self.expansion + self.proportioning + self.newton


SPLITS = ("kprgp", "mpgp")


EXPANSIONS = ("std", "projcg")


FACES = ("flat", "curved")


#: Curved face: the Newton step's CG stops at ||Π(r - H v)|| <= NEWTON_RTOL ||Π r||.
NEWTON_RTOL = 0.1



#: Curved face: |rᵀd| <= ROUNDOFF ||r|| ||x|| is round-off in the Newton step's line search.
ROUNDOFF = 100 * float(np.finfo(float).eps)


#: Curved face: CG iterations of one Newton step at most.
NEWTON_MAX_CG = 200


EXPANSION_LENGTHS = ("fixed", "opt", "optapprox", "bb")


PROPORTIONING_LENGTHS = ("fixed", "opt", "bb")


@dataclass(frozen=True)
class KPRGPOptions:
    """Levers of the KPRGP iteration (the defaults are the paper's algorithm).

    Attributes:
        split: ``kprgp`` (active blocks chopped) or ``mpgp`` (sliding blocks free).
        expansion: ``std`` (half step, then a step along the free gradient) or ``projcg``.
        expansion_length: step length of the expansion: fixed, opt, optapprox or bb.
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


def _length(kind: str, alpha: float, state: KPRGPState, a_cg: float = np.nan) -> float:
    """Trial length σ of a gradient step: α (fixed, opt), the last BB length, or the CG step
    (optapprox); never below α (the fixed step already decreases q)."""
    if kind == "bb":
        sigma = state.sigma_bb
    elif kind == "optapprox":
        sigma = a_cg
    else:
        return alpha
    return max(alpha, sigma) if np.isfinite(sigma) else alpha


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

    Returns:
        The reason the run stopped.
    """
    opt = PAPER if options is None else options
    mpgp = opt.split == "mpgp"
    curved = opt.face == "curved"
    need_bb = "bb" in (opt.expansion_length, opt.proportioning_length)
    comm = b.getComm().tompi4py()
    x, r = state.x, state.r
    p, Ap, d = x.duplicate(), x.duplicate(), x.duplicate()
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
    # curved: after a failed Newton step (near round-off, a projected Newton step need not
    # descend), the flat face until the active set changes (an expansion or proportioning)
    blocked = False
    reason = ConvergedReason.DIVERGED_ITS

    def chopped(xa: np.ndarray, ra: np.ndarray, active: np.ndarray) -> np.ndarray:
        # the blocks whose reduced gradient is chopped: all active ones (KPRGP), or those
        # that may leave the boundary (MPGP; the sliding ones count as free)
        sliding = mpgp or (curved and not blocked)  # noqa: B023 (read at the call)
        return active & ~sets.sliding_mask(xa, ra, active) if sliding else active

    try:
        for it in range(max_it + 1):
            xa, ra = x.array, r.array
            if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ra))):
                bad = 1
            else:
                bad = 0
            if comm.allreduce(bad, op=MPI.MAX):
                reason = ConvergedReason.DIVERGED_NANORINF
                break
            active = sets.active_mask(xa)
            chop = chopped(xa, ra, active)
            y = sets.projected_step(xa, ra, alpha)
            red = sets.reduced_gradient(xa, ra, alpha, y)
            phi, psi = ProductSet.split(red, chop)
            norm_red = global_norm(red, comm)
            state.norm_red = norm_red
            if monitor is not None:
                monitor(it, state.history[-1][0] if state.history else "start", norm_red)
            reason = stop(norm_red, x)
            if reason != ConvergedReason.ITERATING:
                break
            if it == max_it:
                reason = ConvergedReason.DIVERGED_ITS
                break
            r_free = np.where(active, 0.0, ra)
            # (2.3) with ψᵀr, φᵀr floored by their theoretical lower bounds α||ψ||², α||φ||²
            # (projection property); without the floor, round-off on very eccentric active
            # ellipses can make ψᵀr slightly negative and stall KPRGP in empty CG steps.
            psi_r = max(global_dot(comm, psi, ra), alpha * global_dot(comm, psi, psi))
            phi_r = max(global_dot(comm, phi, ra), alpha * global_dot(comm, phi, phi))
            rf_r = global_dot(comm, r_free, r_free)
            slide = newton = False

            def floored(v: np.ndarray) -> float:
                return max(global_dot(comm, v, ra),  # noqa: B023 (called at once)
                           alpha * global_dot(comm, v, v))

            if mpgp or curved:
                phi_s = np.where(active & ~chop, red, 0.0)
                phi_f = phi - phi_s
            if curved and not blocked:
                # Newton on the curved face when the sliding blocks must move: the flat test
                # (2.3), with them chopped, fails; otherwise KPRGP's CG step on the free ones
                face = sets.face(xa, ra, active)
                flat_ok = floored(psi + phi_s) <= gamma * floored(phi_f) and rf_r > 0.0
                newton = (comm.allreduce(face.n_sliding, op=MPI.SUM) > 0
                          and psi_r <= gamma * phi_r and not flat_ok)
            elif mpgp:
                # slide when the sliding blocks carry more of φᵀr than the free variables
                # (both measured with the same floor as φᵀr above)
                slide = floored(phi_s) > floored(phi_f)
            if newton:
                psi2 = global_dot(comm, psi, psi)
                # ---- Newton step on the curved face, or a gradient step on it if that fails
                cg_on = False
                counters.newton += 1  # also a failed one: its A applications are spent
                state.history.append(("newton", norm_red))
                if _newton_step(comm, A, sets, face, x, r, p, Ap, d, alpha, counters, stop,
                                psi2):
                    continue
                blocked = True
                new = np.where(chop, xa, y)
                _segment_step(comm, A, x, r, new, d, Ap, False, state)
                counters.hessian_multiplications += 1
                counters.proportioning += 1
                state.history.append(("proportioning", norm_red))
                continue
            if psi_r <= gamma * phi_r and rf_r > 0.0 and not slide:
                # ---- conjugate gradient step on the face
                pa = p.array
                if cg_on:
                    pAp_old = p.dot(Ap)
                    beta = global_dot(comm, r_free, Ap.array) / pAp_old
                    pa[:] = r_free - beta * pa
                else:
                    pa[:] = r_free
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
                    state.history.append(("cg", norm_red))
                    if need_bb and pAp > 0:
                        state.sigma_bb = p.dot(p) / pAp
                    cg_on = True
                    continue
                if not np.isfinite(a_f):
                    reason = ConvergedReason.DIVERGED_INDEFINITE_MAT
                    break
                if opt.expansion == "projcg":
                    # ---- expansion by the projected full CG step
                    new = xa - a_cg * pa
                    sets.project(new)
                else:
                    # half step to the boundary, then expansion
                    x.axpy(-a_f, p)
                    r.axpy(-a_f, Ap)
                    xa, ra = x.array, r.array
                    sets.project(xa)
                    active = sets.active_mask(xa)
                    chop = chopped(xa, ra, active)
                    if need_bb and pAp > 0:
                        state.sigma_bb = p.dot(p) / pAp
                    sigma = _length(opt.expansion_length, alpha, state, a_cg)
                    new = np.where(chop, xa, sets.projected_step(xa, ra, sigma))
                step = "expansion"
                search = opt.expansion == "projcg" or opt.expansion_length != "fixed"
                counters.expansion += 1
            else:
                # ---- proportioning step: release/move the chopped blocks (or, MPGP, slide
                # the free variables and the sliding blocks)
                sigma = _length(opt.proportioning_length, alpha, state)
                ys = y if sigma == alpha else sets.projected_step(xa, ra, sigma)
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
    finally:
        for v in (p, Ap, d):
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
        Option("qps_kprgp_expansion", "expansion", str, "std",
               "expansion: std (half step + free gradient step) or projcg (projected CG step)",
               choices=EXPANSIONS),
        Option("qps_kprgp_expansion_length", "expansion_length", str, "fixed",
               "expansion step length: fixed alpha, opt (exact on the projected segment), "
               "optapprox (CG length), bb (Barzilai-Borwein)", choices=EXPANSION_LENGTHS),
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
                     options=self.options)

    def view(self) -> str:
        levers = "" if self.variant == "paper" else (
            f" (split {self.split}, expansion {self.expansion}, lengths "
            f"{self.expansion_length}/{self.proportioning_length}, face {self.face})")
        return f"alpha*||A|| {self.alpha_factor:g}, Gamma {self.gamma:g}, KPRGP {self.variant}" \
            + levers
