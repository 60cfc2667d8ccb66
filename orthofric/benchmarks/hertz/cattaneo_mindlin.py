"""Cattaneo–Mindlin on the Hertz slice (Johnson §7.1-7.2): the cylinder pressed down by δ,
then its top moved along x (displacement control), so that the tangential force Q is read from
the top's reaction; a load history (``[steps]``, ``run.solve_history``) in which friction acts
on the slip of each step.

At every step the contact face's nodal status (``post.contact_status``: stick strictly inside
the friction circle, slip on it) gives the stick zone, whose half-width is compared with
c = a sqrt(1 - Q/(μP)) under monotonic loading; the shear traction with
``closed_form.CattaneoMindlin``.
"""

from __future__ import annotations

from mpi4py import MPI

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np

from orthofric.benchmarks.hertz.mesh import HertzMesh
from orthofric.benchmarks.hertz.profile import ContactProfile
from orthofric.model.discretise import discretise
from orthofric.model.problem import Dirichlet, Problem, Steps
from orthofric.post import STATUS_SLIP, STATUS_STICK, contact_fields, reactions
from orthofric.run import solve_history


def tangential_history(problem: Problem, delta: float, shifts: Sequence[float]) -> Problem:
    """The Hertz problem (``problem.hertz_problem``, its ``cylinder_top`` moved down by δ)
    as a history: step 1 (t = 1) presses by δ with the top held in x, step k + 1 (t = k + 1)
    moves the top to ``shifts[k - 1]`` along x (m), δ held: two entries on ``cylinder_top``,
    z and x, y, each with its curve."""
    if not shifts:
        raise ValueError("shifts: expected at least one tangential displacement")
    scale = float(np.max(np.abs(shifts))) or 1.0
    times = tuple(float(k) for k in range(1, len(shifts) + 2))
    rest = tuple(d for d in problem.dirichlet if d.group != "cylinder_top")
    if len(rest) == len(problem.dirichlet):
        raise ValueError("problem: expected a dirichlet entry on 'cylinder_top'")
    top = (Dirichlet("cylinder_top", (0.0, 0.0, -delta), ("z",), curve=((0.0, 0.0), (1.0, 1.0))),
           Dirichlet("cylinder_top", (scale, 0.0, 0.0), ("x", "y"),
                     curve=((0.0, 0.0), (1.0, 0.0),
                            *((t, s / scale) for t, s in zip(times[1:], shifts, strict=True)))))
    return replace(problem, dirichlet=rest + top, steps=Steps(times))


def stick_half_width(x: np.ndarray, status: np.ndarray) -> float:
    """The half-width (m) of the stick zone from the nodal status along x (sorted): on each
    side, midway between the outermost stick node of the central stick run and the slip node
    next to it; 0 without stick nodes."""
    stick = np.flatnonzero(status == STATUS_STICK)
    if len(stick) == 0:
        return 0.0
    centre = stick[np.argmin(np.abs(x[stick]))]
    lo = hi = centre
    while lo > 0 and status[lo - 1] == STATUS_STICK:
        lo -= 1
    while hi < len(x) - 1 and status[hi + 1] == STATUS_STICK:
        hi += 1
    left = 0.5 * (x[lo] + x[lo - 1]) if lo > 0 and status[lo - 1] == STATUS_SLIP else x[lo]
    right = 0.5 * (x[hi] + x[hi + 1]) if hi < len(x) - 1 and status[hi + 1] == STATUS_SLIP \
        else x[hi]
    return 0.5 * (right - left)


@dataclass(frozen=True)
class TangentialStep:
    """One step of the history, measured (rank 0).

    Attributes:
        time, shift: the step's pseudo-time and the top's x displacement (m).
        P, Q: normal and tangential force per unit length (N/m): Σ λ_ν / t and the x
            reaction of the cylinder's top over t (the force pushing the cylinder along x).
        a: measured contact half-width (m, ``ContactProfile.half_width``).
        c: stick half-width (m, ``stick_half_width``).
        n_stick, n_slip: nodes of the face y = 0 sticking and slipping.
        converged, hessian_multiplications: the step's solve.
    """

    time: float
    shift: float
    P: float
    Q: float
    a: float
    c: float
    n_stick: int
    n_slip: int
    converged: bool
    hessian_multiplications: int

    def record(self) -> dict:
        """The fields, for JSON."""
        return asdict(self)


def run_history(mesh: HertzMesh, problem: Problem, delta: float, shifts: Sequence[float],
                comm: MPI.Comm = MPI.COMM_WORLD, monitor: bool = False
                ) -> tuple[list[TangentialStep], list[ContactProfile]] | None:
    """Solve the tangential history of ``problem`` (``tangential_history``) and measure each
    step (collective). Returns, on rank 0, the steps and their contact profiles (the face
    y = 0, ``ContactProfile``); None elsewhere. Stops after a step that did not converge."""
    history = tangential_history(problem, delta, shifts)
    model = discretise(history, comm)
    steps, profiles = [], []
    t0 = time.perf_counter()
    for k, step in enumerate(solve_history(model, comm, monitor=monitor)):
        fields = contact_fields(step.run, step.u)
        top = reactions(model, step.run)["cylinder_top"]
        res = step.run.result
        if comm.rank == 0:
            profile = ContactProfile.from_fields(fields, mesh.t)
            pts = fields["points"]
            face = np.abs(pts[:, 1] - pts[:, 1].min()) <= 1e-6 * mesh.t
            order = np.argsort(pts[face, 0])
            status = fields["contact_status"][face][order]
            steps.append(TangentialStep(
                time=step.time, shift=0.0 if k == 0 else float(shifts[k - 1]), P=profile.P,
                Q=top[0] / mesh.t, a=profile.half_width(),
                c=stick_half_width(pts[face, 0][order], status),
                n_stick=int(np.sum(status == STATUS_STICK)),
                n_slip=int(np.sum(status == STATUS_SLIP)), converged=bool(res.converged),
                hessian_multiplications=int(res.hessian_multiplications)))
            profiles.append(profile)
            if monitor:
                s = steps[-1]
                print(f"step t={s.time:g}: shift {s.shift:.3e} m, Q {s.Q:.4e} N/m, "
                      f"P {s.P:.4e} N/m, c {s.c:.3e} m, "
                      f"{s.hessian_multiplications} F, {time.perf_counter() - t0:.1f} s",
                      flush=True)
    return (steps, profiles) if comm.rank == 0 else None
