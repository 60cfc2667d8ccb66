"""From λ to what people read: contact fields and status, displacement maxima, reactions,
errors against a reference, and the summary record of a run.

Units: SI inside and in every field file (m, Pa, N); the summary reports the displacement
maxima in mm, as the paper's Table 2 does, under keys ending in ``_mm`` (its ``units`` entry
lists the unit of every dimensional key: ``SUMMARY_UNITS``).
Contact stresses are nodal multipliers divided by the cubature weights, σ ≈ λ_r / ω_r (Pa),
both with the sign of the multipliers (B's contact rows are (u¹ - u²)·(ν, t1, t2), so the
traction on Ω¹ is -(λ_ν ν + λ_t1 t1 + λ_t2 t2)/ω): ``normal_stress`` is the contact pressure
-σ_ν ≥ 0, ``tangential_stress`` the vector (λ_t1 t1 + λ_t2 t2)/ω = -σ_t(Ω¹), i.e. the
tangential traction acting on Ω². At a slipping node F⁻¹λ_t = λ_ν F u_t / ‖F u_t‖ (Remark
3.2), so the friction on Ω¹ opposes F u_t.
"""

from __future__ import annotations

from mpi4py import MPI

import numpy as np

from orthofric._mpi import comm_sum, gather_rows
from orthofric.fem.mesh import sorted_lookup
from orthofric.feti.dual import NodalField
from orthofric.friction.solve import CaseRun
from orthofric.model.discretise import Model

MM = 1.0e3
"""Metres to millimetres."""


STATUS_OPEN, STATUS_STICK, STATUS_SLIP = 0, 1, 2
"""Values of the ``contact_status`` field."""


OPEN_RTOL = 1e-8
"""A node is open where λ_ν ≤ OPEN_RTOL · max λ_ν (the bound count of Table 1)."""


SLIP_RTOL = 1e-2
"""A contact node slips where ‖F⁻¹λ_t‖ ≥ (1 - SLIP_RTOL) λ_ν, i.e. it lies on its ellipse to
within 1 %, the node-wise accuracy of a solve at the default tolerance 1e-4 (nodes
well inside their ellipse slip by about 1e-2 of the largest slip there); otherwise it sticks."""


SUMMARY_UNITS = {
    **{f"max_{q}_mm": "mm" for q in ("u1", "u2", "u3", "norm_u")},
    "load_p": "Pa", "max_normal_stress_Pa": "Pa", "normal_contact_force_N": "N",
    "contact_forces": "N: per contact, the force on its second body (the slave, or the second "
                      "body of a shared surface): normal_N = Σ λ_ν, normal_force_N = Σ λ_ν ν, "
                      "tangential_force_N = Σ (λ_t1 t1 + λ_t2 t2) (xyz), tangential_norm_N",
    "solve_time_s": "s", "setup_time_s": "s", "wall_time_s": "s",
    "steps": "a load history: per step its time, reactions (N) and contact forces (N) as "
             "above, counts and F applications of that step; the top-level counts and times "
             "are summed over the steps, the rest is the last step's",
    "peak_memory_per_rank_gb": "GB (1e9 bytes), one entry per rank",
    "preconditioner": "-qps_pc (option: auto, none, lumped, dirichlet; kind: what it "
                      "resolved to), the applications of its M⁻¹ and its set-up time setup_s "
                      "in s",
    "precision": "how F applied its S (option: double or mixed, the one used; asked: the "
                 "problem file's, auto resolved by the cost model's s_ms_per_f and "
                 "solves_ms_per_f, ms per F application over all ranks), its applications "
                 "with float32 S and with float64 S (set-up included), single_s_bytes: bytes "
                 "of the float32 copies of S over all ranks (the float64 S is kept too)",
    "fields": "u.* and contact.* files: SI (m, Pa); contact_status 0 open, 1 stick, 2 slip",
}
"""The ``units`` entry of the summary: the unit of each dimensional key, and of the field
files. max_*_mm are maxima over the nodes of both bodies (Table 2), max_normal_stress_Pa the
largest λ_ν/ω, normal_contact_force_N the total normal contact force Σ λ_ν."""


NEAR_ACTIVE_RTOL = 1e-4
"""Relative distance to the ellipse within which ``cone_near_active`` counts a pair as on it
(the paper's tolerance; ``cone_active`` counts pairs on it to round-off)."""


def face_cells(faces: np.ndarray, pairs: np.ndarray, m: int) -> np.ndarray:
    """The contact-face cells spanned by the kept ``pairs`` (sorted), numbered by position in
    ``pairs`` and listed counter-clockwise (VTK/gmsh order).

    ``faces`` are the interface's cells in pair numbering (dolfinx order) over all ``m``
    pairs. With ``drop_clamped_pairs`` a cell touching a dropped pair is left out: the face
    written is that of the pairs in the problem (the strip along the clamped edge is missing).

    Raises:
        RuntimeError: if a kept pair lies in no kept cell (it would vanish from the files).
    """
    position = np.full(m, -1, dtype=np.int64)
    position[pairs] = np.arange(len(pairs))
    cells = position[faces]
    cells = cells[(cells >= 0).all(axis=1)]
    if cells.shape[1] == 4:  # dolfinx tensor-product order -> round the cell (VTK/gmsh)
        cells = cells[:, [0, 1, 3, 2]]
    lonely = np.setdiff1d(np.arange(len(pairs)), cells)
    if lonely.size:
        raise RuntimeError(f"contact pairs {pairs[lonely][:5].tolist()} lie in no contact-face "
                           "cell of the kept pairs; cannot write the contact face")
    return cells


def contact_status(lam_n: np.ndarray, lam_t: np.ndarray, f: np.ndarray,
                   scale: float | None = None) -> np.ndarray:
    """Per-node contact status from the multipliers: 0 open, 1 stick, 2 slip (int8).

    open: λ_ν ≤ OPEN_RTOL · max λ_ν (no contact pressure; the bounds Table 1 counts as
    active); slip: in contact and ‖F⁻¹λ_t‖ ≥ (1 - SLIP_RTOL) λ_ν (on the friction ellipse;
    every contact node of a frictionless case); stick: in contact, strictly inside the
    ellipse. ``f`` = (F1, F2), or (m, 2) per node; ``lam_t`` in (t1, t2) components;
    ``scale``: max λ_ν over all pairs when ``lam_n`` holds only some of them (default: max of
    ``lam_n``).
    """
    if scale is None:
        scale = float(np.max(lam_n, initial=0.0))
    in_contact = lam_n > OPEN_RTOL * scale
    f = np.broadcast_to(np.asarray(f, dtype=float), (len(lam_n), 2))
    frictional = np.all(f > 0, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = np.hypot(lam_t[:, 0] / f[:, 0], lam_t[:, 1] / f[:, 1])
    on_ellipse = ~frictional | (scaled >= (1 - SLIP_RTOL) * lam_n)
    status = np.where(in_contact, np.where(on_ellipse, STATUS_SLIP, STATUS_STICK), STATUS_OPEN)
    return status.astype(np.int8)



def contact_fields(run: CaseRun, u: np.ndarray | NodalField) -> dict[str, np.ndarray] | None:
    """Contact quantities at the pairs of the problem, sorted by pair (rank 0; None elsewhere).

    Keys: pairs (their contact-pair numbers; all m unless clamped pairs were dropped),
    points, faces (``face_cells``), weights, t1, t2, lam_n, lam_t (in t1, t2 components),
    friction ((F1, F2) per pair), and the fields of the contact files
    (``io.fields.CONTACT_FIELDS``: normal_stress, tangential_stress (xyz), tangential_stress_norm,
    scaled_tangential_stress_norm, relative_tangential_displacement_norm, contact_status) plus
    relative_normal_displacement.
    ``u``: ``run.dual.recover_local(run.lam)`` (or the replicated ``recover``). Collective.
    """
    dual, cqp, comm = run.dual, run.contact, run.dual.comm
    un, ut1, ut2 = dual.contact_jumps(u)
    local = dict(pairs=dual.contact_pairs, lam_n=cqp.normal(run.lam),
                 lam_t=cqp.tangential(run.lam), t1=dual.contact_t1, t2=dual.contact_t2,
                 friction=cqp.friction)
    g = {k: gather_rows(comm, v, root=0) for k, v in local.items()}
    if comm.rank != 0:
        return None
    interface = dual.solvers.decomp.contact
    order = np.argsort(g["pairs"])
    g = {k: v[order] for k, v in g.items()}
    pairs = g["pairs"]
    faces = face_cells(interface.faces, pairs, interface.size)
    w = interface.weights[pairs]
    f = g["friction"]
    lam_t = g["lam_t"]
    tvec = (lam_t[:, :1] * g["t1"] + lam_t[:, 1:] * g["t2"]) / w[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = np.where(f > 0, lam_t / np.where(f > 0, f, 1.0), 0.0)
    return dict(
        pairs=pairs, points=interface.points[pairs], faces=faces, weights=w, t1=g["t1"],
        t2=g["t2"], lam_n=g["lam_n"], lam_t=lam_t, friction=f,
        contact_status=contact_status(g["lam_n"], lam_t, f),
        normal_stress=g["lam_n"] / w,
        tangential_stress=tvec,
        tangential_stress_norm=np.linalg.norm(tvec, axis=1),
        scaled_tangential_stress_norm=np.linalg.norm(scaled, axis=1) / w,
        relative_tangential_displacement_norm=np.hypot(ut1[pairs], ut2[pairs]),
        relative_normal_displacement=un[pairs],
    )


def displacement_maxima(u: np.ndarray, comm: MPI.Comm | None = None) -> dict[str, float]:
    """max |u1|, |u2|, |u3| and max ‖u‖ over the nodes of u (n, 3) in m, reported in mm;
    with ``comm``, over the rows of every rank (collective)."""
    u = np.asarray(u).reshape(-1, 3)
    top = np.zeros(4)
    if len(u):
        top = np.r_[np.abs(u).max(axis=0), np.linalg.norm(u, axis=1).max()]
    if comm is not None:
        comm.Allreduce(MPI.IN_PLACE, top, op=MPI.MAX)
    keys = ("max_u1_mm", "max_u2_mm", "max_u3_mm", "max_norm_u_mm")
    return {k: float(v * MM) for k, v in zip(keys, top, strict=True)}


def as_field(u: np.ndarray | NodalField, comm: MPI.Comm) -> NodalField:
    """A recovered displacement as a NodalField (a replicated array is owned by rank 0)."""
    return u if isinstance(u, NodalField) else NodalField.replicated(u, comm)


def displacement_errors(u: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """The error measures of issue 9 (what ``--rtol`` bounds) of u against a reference u*,
    both (n, 3): err_u = max over nodes ‖u - u*‖ / max ‖u*‖, and err_max_ui, the worst
    relative error of a max|u_i| (each component on its own scale)."""
    scale = np.linalg.norm(ref, axis=1).max()
    err_u = float(np.linalg.norm(u - ref, axis=1).max() / scale)
    top, top_ref = np.abs(u).max(axis=0), np.abs(ref).max(axis=0)
    return err_u, float(np.max(np.abs(top - top_ref) / top_ref))


def peak_memory_per_rank_gb(comm: MPI.Comm) -> list[float]:
    """Peak resident memory of each rank so far (GB, 1e9 bytes), on every rank. Collective."""
    import resource

    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return [round(v, 4) for v in comm.allgather(kib * 1024 / 1e9)]


def _solve_entries(run: CaseRun, u: np.ndarray | NodalField) -> dict:
    """The keys of a summary that every run has (sizes, solver counts, residuals, maxima),
    from ``u = run.dual.recover_local(run.lam)`` (or the replicated ``recover``). Collective
    (active counts, maxima)."""
    dual, res, comm = run.dual, run.result, run.dual.comm
    field = as_field(u, comm)
    nb, nc = run.contact.active_counts(run.lam)
    nc_near = run.contact.active_counts(run.lam, cone_rtol=NEAR_ACTIVE_RTOL)[1]
    m = dual.counts["pairs"]  # kept pairs, all ranks
    ln, lt = run.contact.normal(run.lam), run.contact.tangential(run.lam)
    scale = comm.allreduce(float(np.max(ln, initial=0.0)), op=MPI.MAX)
    status = contact_status(ln, lt, run.contact.friction, scale)
    n_status = comm.allreduce(np.bincount(status, minlength=3), op=MPI.SUM)
    counts = dual.counts
    last = res.last
    return dict(
        subdomains=counts["subdomains"], case=run.case.name, constraints=run.constraints,
        ranks=comm.size, primal_dofs=counts["primal"], dual_dofs=counts["dual"],
        dual_gluing=counts.get("gluing"), dual_dirichlet=counts.get("dirichlet"),
        dual_contact=counts.get("contact"),
        dirichlet_eliminated=0 if dual.solvers.decomp.fixed is None
        else len(dual.solvers.decomp.fixed),
        equality_constraints=counts["equality"], contact_pairs=m,
        bound_constraints=m, bound_active=nb,
        cone_constraints=0 if run.contact.cone is None else m,
        cone_active=nc if run.contact.cone is not None else 0,
        cone_near_active=nc_near if run.contact.cone is not None else 0,
        n_open=int(n_status[STATUS_OPEN]), n_stick=int(n_status[STATUS_STICK]),
        n_slip=int(n_status[STATUS_SLIP]),
        fixed_point_steps=res.steps, outer_iterations=res.outer_iterations,
        kprgp_iterations=res.iterations, hessian_multiplications=res.hessian_multiplications,
        hessian_multiplications_setup=res.hessian_multiplications_setup,
        cg_steps=res.step_types.get("cg", 0),
        expansion_steps=res.step_types.get("expansion", 0),
        proportioning_steps=res.step_types.get("proportioning", 0),
        newton_steps=res.step_types.get("newton", 0),
        newton_cg_iterations=res.step_types.get("newton_cg", 0),
        norm_reduced_gradient=last.norm_reduced_gradient if last else None,
        norm_equality=last.norm_equality if last else None,
        norm_d=last.norm_b if last else None, slip_change=res.slip_change,
        stopping_scale=last.scale if last else None,
        stopping_scale_norm=run.contact.solver.rtol_norm,
        kplus=dual.solvers.kplus_report(), precision=dual.precision_report(),
        gradient_replacements=res.replacements,
        preconditioner=run.contact.preconditioner_report(),
        **displacement_maxima(field.values[field.owned], comm),
        normal_contact_force_N=comm.allreduce(float(np.sum(ln)), op=MPI.SUM),
        max_normal_stress_Pa=comm.allreduce(
            float(np.max(ln / dual.contact_weights, initial=0.0)), op=MPI.MAX),
        converged=bool(res.converged), reason=res.reason, solve_time_s=res.wall_time,
        peak_memory_per_rank_gb=peak_memory_per_rank_gb(comm),
        units=SUMMARY_UNITS,
    )


MPA = 1.0e-6
"""Pascals to megapascals (pictures only; the field files stay in Pa)."""


def reactions(model: Model, run: CaseRun) -> dict[str, list[float]]:
    """Force vector (N) each Dirichlet group exerts on its body: the sum over its fixed dofs
    of ``DualProblem.reactions``. Collective."""
    dual = run.dual
    dofs, forces = dual.reactions(run.lam, run.contact.sticking(run.lam))
    force = np.zeros((len(model.problem.dirichlet), 3))
    pos, _ = sorted_lookup(model.loads.dofs, dofs)
    np.add.at(force, (model.loads.dof_group[pos], dofs % 3), forces)
    force = comm_sum(dual.comm, force)
    labels = [model.gmsh.group(d.group, 2, "dirichlet").label for d in model.problem.dirichlet]
    out: dict[str, np.ndarray] = {}  # entries on one group (disjoint components) summed
    for k, label in enumerate(labels):
        out[label] = out.get(label, 0.0) + force[k]
    return {label: f.tolist() for label, f in out.items()}



def contact_name(model: Model, k: int) -> str:
    """The name of contact entry k in the summary: its group, or "slave/master" (labels)."""
    c = model.problem.contacts[k]
    refs = c.groups
    return "/".join(model.gmsh.group(r, 2, f"contact {r!r}").label for r in refs)


def contact_forces(model: Model, run: CaseRun) -> dict[str, dict]:
    """Per contact entry, the contact force on its second body (Ω²: the slave, or the second
    body of a shared surface; B's rows are (u¹ - u²)·(ν, t1, t2), so it is Σ λ_ν ν + λ_t1 t1
    + λ_t2 t2): ``normal_N`` (Σ λ_ν), ``normal_force_N`` and ``tangential_force_N`` (xyz
    vectors) and ``tangential_norm_N``. Collective."""
    dual, cqp = run.dual, run.contact
    entry = np.searchsorted(np.cumsum(model.contact_sizes), dual.contact_pairs, side="right")
    ln, lt = cqp.normal(run.lam), cqp.tangential(run.lam)
    n = len(model.contact_sizes)
    sums = np.zeros((n, 7))  # Σ λ_ν, Σ λ_ν ν, Σ λ_t (xyz)
    tangential = lt[:, :1] * dual.contact_t1 + lt[:, 1:] * dual.contact_t2
    np.add.at(sums, entry, np.c_[ln, ln[:, None] * dual.contact_normal, tangential])
    sums = comm_sum(dual.comm, sums)
    return {contact_name(model, k): dict(
        normal_N=float(sums[k, 0]), normal_force_N=sums[k, 1:4].tolist(),
        tangential_force_N=sums[k, 4:].tolist(),
        tangential_norm_N=float(np.linalg.norm(sums[k, 4:]))) for k in range(n)}


STEP_KEYS = ("converged", "reason", "fixed_point_steps", "hessian_multiplications",
             "reactions", "normal_contact_force_N", "contact_forces", "n_open", "n_stick",
             "n_slip", "max_norm_u_mm", "solve_time_s", "setup_time_s")
"""What summary.json records of each load step of a history (``steps``), beside its time."""

TOTAL_KEYS = ("fixed_point_steps", "outer_iterations", "kprgp_iterations",
              "hessian_multiplications", "hessian_multiplications_setup", "cg_steps",
              "expansion_steps", "proportioning_steps", "solve_time_s", "setup_time_s",
              "gradient_replacements")
"""Counts and times that the summary of a history sums over its steps."""


def history_summary(summaries: list[dict], times: list[float],
                    requested: tuple[float, ...]) -> dict:
    """The summary of a load history from the ``run_summary`` of each step solved: that of
    the last step (its u, contact and reactions), with the counts and times of
    ``TOTAL_KEYS`` summed over the steps, ``converged`` only if every requested step was
    solved and converged (``reason`` then says at which time it stopped), ``times`` (the
    requested ones) and ``steps``: one record per step solved (``STEP_KEYS`` and time)."""
    summary = dict(summaries[-1])
    for key in TOTAL_KEYS:
        summary[key] = sum(s[key] for s in summaries)
    done = len(summaries) == len(requested) and summaries[-1]["converged"]
    summary["converged"] = bool(done)
    if not done:
        summary["reason"] = f"{summaries[-1]['reason']} at the load step at time {times[-1]:g}"
    summary["times"] = list(requested)
    summary["steps"] = [dict(time=t, **{k: s[k] for k in STEP_KEYS})
                        for t, s in zip(times, summaries, strict=True)]
    return summary


def run_summary(run: CaseRun, u: np.ndarray | NodalField, setup_time: float | None = None,
                wall_time: float | None = None, model: Model | None = None,
                **entries) -> dict:
    """The summary record of a run (``summary.json``), built here only: the caller's own
    ``entries`` first (the two-beam benchmark's level, config, load_p, rtol, ...), then, for a
    problem run (``model``), problem, mesh and cell_type, the keys every run has (sizes,
    solver counts, residuals, maxima, ``normal_contact_force_N``), for a problem run
    ``bodies.<group>`` maxima, ``reactions.<group>`` (N), ``contact_forces.<contact>``
    (``contact_forces``) and ``warnings`` (the checks' doubts, ``Model.warnings``), and the
    times ``setup_time_s``,
    ``wall_time_s`` when given (``write_run`` sets the final wall time). ``u`` as in
    ``contact_fields``. Collective."""
    summary = dict(entries)
    if model is not None:
        summary.update(problem=model.problem.name, mesh=str(model.problem.mesh),
                       cell_type=model.decomp.cell_type)
    summary.update(_solve_entries(run, u))
    if model is not None:
        field = as_field(u, run.dual.comm)
        body = model.decomp.node_body  # aligned with u.nodes
        summary["bodies"] = {
            name: displacement_maxima(field.values[field.owned & (body == b)], run.dual.comm)
            for b, name in enumerate(model.body_names)}
        summary["reactions"] = reactions(model, run)
        summary["contact_forces"] = contact_forces(model, run)
        summary["warnings"] = list(model.warnings)
    if setup_time is not None:
        summary["setup_time_s"] = setup_time
    if wall_time is not None:
        summary["wall_time_s"] = wall_time
    return summary
