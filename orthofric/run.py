"""Solve a model and write what a run gives (``orthofric run`` and every study).

``solve_model`` factorises, builds the dual and solves; ``run_model`` adds the summary and
writes ``summary.json``, XDMF/VTK field files and PNG pictures (``write_run``). The writer knows
nothing of the problem it writes: a benchmark passes its own picture subtitle and the offset
of a lifted body as arguments.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orthofric.feti.dual import DualProblem, NodalField
from orthofric.feti.kplus import SubdomainSolvers, check_memory
from orthofric.friction.solve import CaseRun, solve_dual
from orthofric.io.display import offscreen_display
from orthofric.io.fields import (
    CONTACT_FIELDS,
    field_files,
    vtk_step_file,
    write_contact_xdmf,
    write_displacement_xdmf,
)
from orthofric.io.pictures import (
    plot_contact_field,
    plot_contact_status,
    plot_friction_ellipses,
    plot_history,
    render,
    warp_factor_of_largest,
)
from orthofric.io.summary import write_summary
from orthofric.model.discretise import Model
from orthofric.post import (
    MM,
    MPA,
    SLIP_RTOL,
    contact_fields,
    displacement_maxima,
    history_summary,
    run_summary,
)

PICTURES = ("deformed.png", "normal_stress.png", "tangential_stress_norm.png",
            "scaled_tangential_stress_norm.png", "relative_tangential_displacement_norm.png",
            "contact_status.png", "contact_zone.png", "reactions.png")
"""The pictures a run writes (removed before a run, so that none is stale)."""


def displacement_function(dual: DualProblem, field: NodalField):
    """u as a dolfinx Function (``displacement_functions`` of one field)."""
    return displacement_functions(dual, [field])[0]


def displacement_functions(dual: DualProblem, fields: Sequence[NodalField]) -> list:
    """Fields u (e.g. the load steps of a history) as dolfinx Functions on one mesh
    distributed as the subdomains (collective): rank r
    holds the cells of its own subdomains and gives the coordinates of the nodes it owns
    (``Decomposition.node_owner``), numbered rank by rank; the numbers of the nodes it shares
    but does not own are asked of their owners (``Exchange``). dolfinx writes one file in
    parallel from the ranks' pieces; the values come from each field (the rank's recovered
    u, on ``decomp.nodes``), nothing is gathered."""
    import dolfinx
    import dolfinx.graph

    from orthofric.fem.elasticity import create_dolfinx_mesh
    from orthofric.feti.decomposition import Exchange

    decomp, comm = dual.solvers.decomp, dual.comm
    owned = decomp.node_owner == comm.rank
    start = comm.exscan(int(owned.sum()))  # None on rank 0
    number = np.full(len(decomp.nodes), -1, dtype=np.int64)  # output node of each local node
    number[owned] = (start or 0) + np.arange(int(owned.sum()))
    ask = Exchange(comm, decomp.node_owner[~owned])
    asked = ask.send(decomp.nodes[~owned])
    number[~owned] = ask.reply(number[decomp.position(asked)])
    cells = np.concatenate([number[decomp.position(decomp.cells_of(s))]
                            for s in decomp.subdomains])

    def keep_on_rank(c, n_parts, cell_types, topology):  # cells stay with their subdomains
        n_cells = len(topology[0]) // cells.shape[1]
        return dolfinx.graph.adjacencylist(np.full(n_cells, c.rank, dtype=np.int32))

    msh = create_dolfinx_mesh(decomp.cell_type, decomp.points[owned], cells, comm,
                              partitioner=keep_on_rank if comm.size > 1 else None)
    V = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (3,)))
    # P1 on a P1 geometry: the i-th dof of a cell sits on its i-th geometry node
    geometry_nodes = msh.geometry.dofmap.ravel()
    by_number = np.argsort(number)
    inputs = np.asarray(msh.geometry.input_global_indices)[geometry_nodes]
    local = by_number[np.searchsorted(number[by_number], inputs)]
    out = []
    for field in fields:
        uh = dolfinx.fem.Function(V, name="displacement")
        uh.x.array.reshape(-1, 3)[V.dofmap.list.ravel()] = field.values[
            np.searchsorted(field.nodes, decomp.nodes[local])]
        out.append(uh)
    return out


def run_subtitle(run: CaseRun) -> str:
    """The second line of a picture's title: the law and the Coulomb variant of the run."""
    if run.case.frictionless:
        return "frictionless"
    return f"{run.variant} Coulomb, {run.constraints}s"


def write_outputs(out: Path, run: CaseRun, u: NodalField, fields: dict | None,
                  pictures: bool = True,
                  zoom: tuple[float, float, float, float] | None = None,
                  subtitle: str | None = None, explode: float = 0.0,
                  history: Sequence[HistoryStep] = ()) -> list[Path]:
    """XDMF and VTK of u and of the contact fields, and PNG pictures (collective).

    With a load ``history`` (its steps; ``run``, ``u``, ``fields`` are the last), the files
    hold one time step per load step and the pictures show the last.

    u.xdmf/u.pvd are written in parallel from each rank's subdomains
    (``displacement_function``), contact.xdmf/contact.pvd from ``fields`` (``contact_fields``:
    rank 0, the contact face is small); the pictures are rendered on rank 0 from the files.
    Pictures (``PICTURES``; each title is the quantity over ``subtitle``, by default the law
    and variant, ``run_subtitle``):
    deformed.png (the bodies, warped by the factor in its title, coloured by ‖u‖, the upper
    body lifted by ``explode`` m so that the contact face shows), on Γc the fields of the
    paper's Figs. 4-7, 9-12, 15-18 (normal_stress.png, tangential_stress_norm.png,
    scaled_tangential_stress_norm.png, relative_tangential_displacement_norm.png),
    contact_status.png, and with friction contact_zone.png (friction ellipses, Figs. 8, 13,
    19; ``zoom`` = (xmin, xmax, ymin, ymax) in m restricts it to a window, Figs. 14, 20).
    Returns the files written (on every rank).
    """

    comm = run.dual.comm
    root = comm.rank == 0
    steps = list(history) or [HistoryStep(0.0, run, u, fields=fields)]
    functions = displacement_functions(run.dual, [step.u for step in steps])
    write_displacement_xdmf(out / "u.xdmf", [(step.time, f)
                                             for step, f in zip(steps, functions, strict=True)])
    written = [out / "u.xdmf", out / "u.pvd"]
    n_pairs = comm.bcast(len(fields["pairs"]) if root else None, root=0)
    last = vtk_step_file(out / "u.xdmf", len(steps) - 1) if history else out / "u.pvd"
    if n_pairs == 0:  # no contact (a problem file without [[contact]]): u only
        return written
    empty = {k: np.zeros(0) for k in CONTACT_FIELDS}
    write_contact_xdmf(out / "contact.xdmf", comm,
                       fields["points"] if root else np.zeros((0, 3)),
                       fields["faces"] if root else np.zeros((0, 0), dtype=np.int64),
                       [(step.time, {k: step.fields[k] for k in CONTACT_FIELDS} if root
                         else empty) for step in steps])
    written += [out / "contact.xdmf", out / "contact.pvd"]
    if not pictures:
        return written
    largest = displacement_maxima(u.values[u.owned], comm)["max_norm_u_mm"] / MM
    corners = run.dual.solvers.decomp.bounding_box()
    if root:
        written += _pictures(out, run, fields, largest, corners, zoom,
                             subtitle or run_subtitle(run), explode, last)
    return comm.bcast(written, root=0)


def _pictures(out: Path, run: CaseRun, fields: dict, largest: float, corners: np.ndarray,
              zoom, subtitle: str, explode: float, u_file: Path) -> list[Path]:
    """The PNG pictures of ``write_outputs`` (rank 0, from the files just written);
    ``largest``: max ‖u‖ (m) over all ranks; ``corners``: the bodies' bounding box;
    ``u_file``: the VTK file of u to draw (the last step of a history)."""

    def title(what: str) -> str:
        return f"{what}\n{subtitle}"

    pts, faces = fields["points"], fields["faces"]
    factor = warp_factor_of_largest(corners, largest)
    lifted = f", upper body lifted {explode:g} m to show $Γ_c$" if explode else ""
    written = []
    with offscreen_display():
        render(u_file, "displacement", out / "deformed.png", warp="displacement",
                    factor=factor, explode=explode, scale=MM, label="‖u‖ (mm)",
                    title=title(f"Deformed bodies: displacement × {factor:g}{lifted}"))
        plot_contact_field(out / "normal_stress.png", pts, faces, fields["normal_stress"],
                                title("Contact pressure $-σ_ν$ on $Γ_c$"), "$-σ_ν$ (MPa)",
                                scale=MPA)
        plot_contact_field(out / "tangential_stress_norm.png", pts, faces,
                                fields["tangential_stress_norm"],
                                title("Tangential contact stress $‖σ_t‖$ on $Γ_c$"),
                                "$‖σ_t‖$ (MPa)", scale=MPA)
        plot_contact_field(out / "scaled_tangential_stress_norm.png", pts, faces,
                                fields["scaled_tangential_stress_norm"],
                                title("Scaled norm of the tangential contact stress "
                                      "$‖F^{-1}σ_t‖$ on $Γ_c$"), "$‖F^{-1}σ_t‖$ (MPa)",
                                scale=MPA)
        plot_contact_field(out / "relative_tangential_displacement_norm.png", pts, faces,
                                fields["relative_tangential_displacement_norm"],
                                title("Relative tangential displacement $‖(u^1 - u^2)_t‖$ on "
                                      "$Γ_c$"), "$‖(u^1 - u^2)_t‖$ (mm)", scale=MM)
        plot_contact_status(out / "contact_status.png", pts, faces,
                                 fields["contact_status"],
                                 title(f"Contact status on $Γ_c$ (slip: $‖F^{{-1}}λ_t‖ ≥ "
                                       f"{1 - SLIP_RTOL:g}\\,λ_ν$)"))
        written += [out / n for n in PICTURES if n not in ("contact_zone.png", "reactions.png")]
        if run.contact.cone is not None:
            plot_friction_ellipses(out / "contact_zone.png", pts, fields["lam_n"],
                                        fields["lam_t"], fields["t1"], fields["t2"],
                                        fields["friction"][:, 0], fields["friction"][:, 1],
                                        zone=zoom,
                                        weights=fields["weights"],
                                        title=title("Friction ellipses and tangential stress"))
            written.append(out / "contact_zone.png")
    return written


def write_run(out: Path, run: CaseRun, u: NodalField, fields: dict | None, summary: dict,
              pictures: bool, t0: float,
              zoom: tuple[float, float, float, float] | None = None,
              subtitle: str | None = None, explode: float = 0.0,
              history: Sequence[HistoryStep] = ()) -> dict:
    """Write ``out/summary.json`` and, if converged, XDMF, VTK and pictures (stale ones from
    an earlier run in ``out`` removed first); print what was written or why it did not
    converge. ``u``: ``run.dual.recover_local(run.lam)``; ``fields``: ``contact_fields``;
    ``t0``: start time of the run (perf_counter); ``subtitle``, ``explode``, ``history``: as
    in ``write_outputs`` (with a history also reactions.png, ``summary["steps"]``' reactions
    against time). Returns the summary (collective)."""

    comm = run.dual.comm
    say = (lambda msg: PETSc.Sys.Print(msg, comm=comm))
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        for stale in [*field_files(out / "u.xdmf"),
                      *field_files(out / "contact.xdmf"),
                      *(out / name for name in PICTURES)]:
            stale.unlink(missing_ok=True)
    comm.barrier()
    written = []
    if summary["converged"]:
        written = write_outputs(out, run, u, fields, pictures, zoom, subtitle, explode,
                                history)
        if history and pictures and comm.rank == 0:
            steps = summary["steps"]
            plot_history(out / "reactions.png", [r["time"] for r in steps],
                         {g: [r["reactions"][g] for r in steps] for g in steps[0]["reactions"]},
                         f"Reactions of the Dirichlet groups over the load history\n"
                         f"{subtitle or run_subtitle(run)}", "reaction (N)")
            written.append(out / "reactions.png")
    summary["wall_time_s"] = time.perf_counter() - t0
    write_summary(out / "summary.json", summary, comm=comm)
    if summary["converged"]:
        say(f"  converged ({summary['reason']}): {summary['fixed_point_steps']} fixed-point "
            f"steps, {summary['outer_iterations']} outer its, "
            f"{summary['hessian_multiplications']} Hessian mults; max|u| "
            f"{summary['max_norm_u_mm']:.5f} mm, max u3 {summary['max_u3_mm']:.5f} mm")
        say(f"  wrote {out / 'summary.json'}" + "".join(f", {p.name}" for p in written))
    else:
        say(f"  NOT CONVERGED: {summary['reason']}; last ||r_red|| "
            f"{summary['norm_reduced_gradient']}, ||Gλ-e|| {summary['norm_equality']}, slip "
            f"change {summary['slip_change']:.3e}. Only {out / 'summary.json'} was written "
            f"(converged: false).")
    return summary


@dataclass
class HistoryStep:
    """One load step of a history (``solve_history``): its time, the solved run (None once
    dropped to free its dual), u, the set-up time (s) and, filled by ``run_model``, the
    contact fields (rank 0) and the summary record."""

    time: float
    run: CaseRun | None
    u: NodalField
    setup_time: float = 0.0
    fields: dict | None = None
    summary: dict | None = None


def solve_history(model: Model, comm: MPI.Comm = MPI.COMM_WORLD, prefix: str = "",
                  monitor: bool = True) -> Iterator[HistoryStep]:
    """The load steps of the problem (collective), one solve each, yielded as solved; a
    problem without [steps] is one step (time 0) of the loads as given, exactly as before.

    Step k solves for the loads at t_k (``ModelLoads.at``) on the factorisations of the first
    step (``SubdomainSolvers(reuse=...)``); friction acts on the slip since step k-1
    (``DualProblem(slip_origin=...)``: the relative tangential displacement of u_{k-1} at
    every pair) and the solve starts from λ_{k-1} (``solve_dual(lam0=...)``). The history
    stops after a step that did not converge."""
    settings = model.problem.solver
    # refuse before the set-up if it cannot fit
    check_memory(model.decomp, settings.kplus, model.loads, settings.precision)
    times = model.problem.steps.times if model.problem.steps is not None else (None,)
    slip = model.slip
    solvers = lam = origin = None
    for t in times:
        t0 = time.perf_counter()
        loads = model.loads if t is None else model.loads.at(t)
        solvers = SubdomainSolvers(model.decomp, loads, comm, reuse=solvers,
                                   kplus=settings.kplus)
        dual = DualProblem(solvers, model.contact_rows, slip_origin=origin)
        setup = time.perf_counter() - t0
        if monitor and t is not None:
            PETSc.Sys.Print(f"load step at time {t:g}", comm=comm)
        run = solve_dual(dual, model.case, settings.constraints, settings.variant,
                         settings.rtol, prefix, monitor,
                         None if slip is None else slip[dual.contact_pairs],
                         stopping=settings.stopping, lam0=lam, precision=settings.precision)
        u = dual.recover_local(run.lam, run.contact.sticking(run.lam))
        yield HistoryStep(0.0 if t is None else t, run, u, setup)
        if not run.result.converged:
            return
        lam = run.lam
        if model.contact_rows.frictional:
            origin = np.stack(dual.contact_jumps(u)[1:], axis=1)


def solve_model(model: Model, comm: MPI.Comm = MPI.COMM_WORLD, prefix: str = "",
                monitor: bool = True) -> tuple[CaseRun, NodalField, float]:
    """Factorise, build the dual and solve (collective). Returns the run, u at the nodes of
    this rank's subdomains (``DualProblem.recover_local``) and the set-up time (s); with
    [steps], those of the last load step solved (``solve_history``) and the set-up time of
    all steps."""
    setup, last = 0.0, None
    for last in solve_history(model, comm, prefix, monitor):
        setup += last.setup_time
    return last.run, last.u, setup


def run_model(model: Model, out: Path | str | None = None, comm: MPI.Comm = MPI.COMM_WORLD,
              pictures: bool | None = None) -> dict:
    """Solve and write summary.json, u.xdmf, contact.xdmf and pictures to ``out`` (default
    the problem's output.dir); with [steps] one time step per load step in the field files,
    a ``steps`` record per step in summary.json (``post.history_summary``) and
    reactions.png. Returns the summary (collective)."""
    t0 = time.perf_counter()
    out = Path(out) if out is not None else model.problem.output.dir
    pictures = model.problem.output.pictures if pictures is None else pictures
    PETSc.Sys.Print(f"orthofric run: {model.problem.name}, {len(model.problem.bodies)} "
                    f"bodies, {model.decomp.n_subdomains} subdomains, "
                    f"{model.decomp.contact.size} contact pairs, law {model.problem.law}, "
                    f"{comm.size} rank(s)", comm=comm)
    if model.problem.steps is None:
        run, u, setup = solve_model(model, comm)
        fields = contact_fields(run, u)
        summary = run_summary(run, u, setup, model=model)
        return write_run(out, run, u, fields, summary, pictures, t0)
    history: list[HistoryStep] = []
    for step in solve_history(model, comm):
        step.fields = contact_fields(step.run, step.u)
        step.summary = run_summary(step.run, step.u, step.setup_time, model=model)
        if history:
            history[-1].run = None  # its dual is no longer needed
        history.append(step)
    last = history[-1]
    summary = history_summary([step.summary for step in history],
                              [step.time for step in history], model.problem.steps.times)
    return write_run(out, last.run, last.u, last.fields, summary, pictures, t0,
                     history=history)
