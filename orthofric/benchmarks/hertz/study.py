"""One run of the Hertz slice and its comparison with Johnson's closed forms.

``run_hertz`` writes the mesh, discretises the problem, solves it and measures the contact
profile (``profile.ContactProfile``): P per unit length from the contact force (and from the
block bottom's reaction, for the balance), the peak pressure p0 and the half-width a, against
Johnson's a and p0 for that P (``problem.johnson``).
"""

from __future__ import annotations

from mpi4py import MPI

import time
from dataclasses import asdict, dataclass
from pathlib import Path

from orthofric.benchmarks.hertz.closed_form import HertzLine
from orthofric.benchmarks.hertz.mesh import HertzMesh
from orthofric.benchmarks.hertz.problem import hertz_problem, johnson
from orthofric.benchmarks.hertz.profile import ContactProfile
from orthofric.model.discretise import discretise
from orthofric.post import contact_fields, reactions
from orthofric.run import solve_model


@dataclass(frozen=True)
class HertzRun:
    """What a run of the slice gives, with Johnson's values for its load (rank 0).

    Attributes:
        plane, friction: the case.
        n, h, t: elements across the design 2a, element size and thickness (m).
        primal_dofs, dual_dofs, dirichlet_rows: sizes of the problem and of its dual.
        converged, reason, hessian_multiplications, setup_time_s, solve_time_s: the solve
            (its stopping reason, F applications; times on a loaded machine).
        P, P_reaction: force per unit length (N/m) from Σ λ_ν / t and from the reaction of
            the block's bottom over t.
        a, a_johnson, p0, p0_johnson: measured and closed-form half-width (m), peak (Pa).
        Q: tangential force per unit length (N/m) on the contact (0 in Hertz's case).
    """

    plane: str
    friction: float
    n: int
    h: float
    t: float
    primal_dofs: int
    dual_dofs: int
    dirichlet_rows: int
    converged: bool
    reason: str
    hessian_multiplications: int
    setup_time_s: float
    solve_time_s: float
    P: float
    P_reaction: float
    Q: float
    a: float
    a_johnson: float
    p0: float
    p0_johnson: float

    @property
    def a_error(self) -> float:
        """a / a_johnson - 1."""
        return self.a / self.a_johnson - 1.0

    @property
    def p0_error(self) -> float:
        """p0 / p0_johnson - 1."""
        return self.p0 / self.p0_johnson - 1.0

    def record(self) -> dict:
        """The fields and the relative errors, for JSON."""
        return {**asdict(self), "a_error": self.a_error, "p0_error": self.p0_error}


def run_hertz(mesh: HertzMesh, out: Path | str, plane: str = "stress", friction: float = 0.0,
              delta: float | None = None, shift: float = 0.0, rtol: float = 1e-4,
              comm: MPI.Comm = MPI.COMM_WORLD
              ) -> tuple[HertzRun, ContactProfile, HertzLine] | None:
    """Write the slice's mesh to ``out``/hertz_n<n>.msh, solve the case and measure it
    (collective); ``delta``, ``shift``: the cylinder top's displacement down and along x
    (``problem.hertz_problem``). Returns (run, profile, Johnson's contact for its P) on rank 0, None
    elsewhere; an unconverged run is returned too (``converged`` False)."""
    out = Path(out)
    path = out / f"hertz_n{mesh.n}{'' if mesh.matching else '_nonmatching'}.msh"
    if comm.rank == 0:
        mesh.write(path)
    comm.barrier()
    problem = hertz_problem(path, mesh, plane, friction, delta, shift, rtol=rtol, out=out)
    model = discretise(problem, comm)
    t0 = time.perf_counter()
    run, u, setup = solve_model(model, comm, monitor=False)
    solve = time.perf_counter() - t0 - setup
    fields = contact_fields(run, u)
    reaction = reactions(model, run)["block_bottom"][2]
    if comm.rank != 0:
        return None
    profile = ContactProfile.from_fields(fields, mesh.t)
    hertz = johnson(mesh, profile.P, plane)
    counts = run.dual.counts
    result = HertzRun(
        plane=plane, friction=friction, n=mesh.n, h=mesh.h, t=mesh.t,
        primal_dofs=counts["primal"], dual_dofs=counts["dual"],
        dirichlet_rows=counts["dirichlet"], converged=bool(run.result.converged),
        reason=str(run.result.reason),
        hessian_multiplications=int(run.result.hessian_multiplications),
        setup_time_s=setup, solve_time_s=solve, P=profile.P, P_reaction=reaction / mesh.t,
        Q=profile.Q, a=profile.half_width(), a_johnson=hertz.a, p0=profile.p0,
        p0_johnson=hertz.p0)
    return result, profile, hertz
