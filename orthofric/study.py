"""One two-beam scene from parameters to summary, XDMF and pictures (used by the studies).

``build_scene`` makes the expensive, case-independent part once (gmsh mesh, decomposition,
factorisations); ``run_case`` builds the dual of one friction case on it and solves it;
``postprocess`` turns λ into the quantities of the paper's Table 2 and Figs. 4-20 and writes
them. ``run_two_beams`` chains the three for ``studies/two_beams.py``.

Units: SI inside (m, Pa, N); the summary reports displacements in mm, as Table 2 does.
Contact stresses are nodal multipliers divided by the cubature weights, σ ≈ λ_r / ω_r (Pa),
both with the sign of the multipliers (B's contact rows are (u¹ - u²)·(ν, t1, t2), so the
traction on Ω¹ is -(λ_ν ν + λ_t1 t1 + λ_t2 t2)/ω): ``normal_stress`` is the contact pressure
-σ_ν ≥ 0, ``tangential_stress`` the vector (λ_t1 t1 + λ_t2 t2)/ω = -σ_t(Ω¹), i.e. the
tangential traction acting on Ω². At a slipping node F⁻¹λ_t = λ_ν F u_t / ‖F u_t‖ (Remark
3.2), so the friction on Ω¹ opposes F u_t.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orthofric.dual import DualProblem, SubdomainSolvers
from orthofric.friction import CONSTRAINTS, VARIANTS, ContactQP, FrictionResult
from orthofric.geometry import STRUCTURED_LEVELS, build_mesh
from orthofric.problem import Configuration, FrictionCase, get_configuration, get_friction_case
from orthofric.tearing import ContactScene, Decomposition, decompose

log = logging.getLogger(__name__)

MM = 1.0e3
"""Metres to millimetres."""
NEAR_ACTIVE_RTOL = 1e-4
"""Relative distance to the ellipse within which ``cone_near_active`` counts a pair as on it
(the paper's tolerance; ``cone_active`` counts pairs on it to round-off)."""


@dataclass
class Scene:
    """The case-independent part of a two-beam run (replicated mesh, local factorisations)."""

    level: int
    config: Configuration
    decomp: Decomposition
    solvers: SubdomainSolvers
    setup_time: float


def build_scene(level: int, config: str | Configuration = "A", load_p: float | None = None,
                comm: MPI.Comm = MPI.COMM_WORLD) -> Scene:
    """Mesh, decompose and factorise the two-beam problem at level k (collective)."""
    if level not in STRUCTURED_LEVELS:
        raise ValueError(f"level must be one of {STRUCTURED_LEVELS}, got {level!r}")
    if load_p is not None and not math.isfinite(load_p):
        raise ValueError(f"load_p must be a finite traction in Pa, got {load_p!r}")
    t0 = time.perf_counter()
    cfg = config if isinstance(config, Configuration) else get_configuration(config, load_p)
    if isinstance(config, Configuration) and load_p is not None:
        cfg = cfg.with_load(load_p)
    mesh = build_mesh(level, comm=comm)
    decomp = decompose(mesh)
    solvers = SubdomainSolvers(decomp, cfg, comm)
    return Scene(level, cfg, decomp, solvers, time.perf_counter() - t0)


@dataclass
class CaseRun:
    """A solved friction case: the dual, its QP, λ and the solver's result."""

    case: FrictionCase
    constraints: str
    dual: DualProblem
    contact: ContactQP
    lam: PETSc.Vec
    result: FrictionResult


def run_case(scene: Scene, case: str | FrictionCase, constraints: str = "ellipse",
             variant: str = "exact", rtol: float = 1e-4, drop_clamped_pairs: bool = False,
             prefix: str = "", monitor: bool = True) -> CaseRun:
    """Build the dual of one friction case on a scene and solve it (collective)."""
    fc = case if isinstance(case, FrictionCase) else get_friction_case(case)
    if constraints not in CONSTRAINTS:
        raise ValueError(f"constraints must be one of {CONSTRAINTS}, got {constraints!r}")
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    dual = DualProblem(scene.solvers, ContactScene.from_friction_case(fc, drop_clamped_pairs))
    return solve_dual(dual, fc, constraints, variant, rtol, prefix, monitor)


def solve_dual(dual: DualProblem, case: FrictionCase, constraints: str = "ellipse",
               variant: str = "exact", rtol: float = 1e-4, prefix: str = "",
               monitor: bool = True, slip: np.ndarray | None = None) -> CaseRun:
    """Solve the contact QP of a dual: Coulomb by the fixed point (frictionless: one solve),
    or, with nodal slip bounds ``slip`` (local pairs), one Tresca problem (collective)."""
    # The exact variant needs Tresca solves tighter than its fixed-point test; the one-loop
    # variant and frictionless scenes stop on the final tolerance itself, as in the paper.
    qp_rtol = 0.1 * rtol if (variant == "exact" and not case.frictionless
                             and slip is None) else rtol
    cqp = ContactQP(dual, case, constraints, prefix, qp_rtol=qp_rtol)
    lam = dual.create_vec()
    if slip is not None:
        result = cqp.solve_tresca(lam, slip)
    else:
        result = cqp.solve_coulomb(lam, variant=variant, rtol=rtol, monitor=monitor)
    return CaseRun(case, cqp.kind, dual, cqp, lam, result)


def _gather(comm: MPI.Comm, a: np.ndarray) -> np.ndarray | None:
    parts = comm.gather(np.asarray(a), root=0)
    return np.concatenate(parts) if comm.rank == 0 else None


def contact_fields(run: CaseRun, u: np.ndarray) -> dict[str, np.ndarray] | None:
    """Contact quantities at all pairs in contact-pair numbering (rank 0; None elsewhere).

    Keys: pairs, points, weights, t1, t2, lam_n, lam_t (in t1, t2 components), and the
    fields of the XDMF file (normal_stress, tangential_stress (xyz),
    tangential_stress_norm, scaled_tangential_stress_norm, relative_tangential_displacement_norm)
    plus relative_normal_displacement. ``u`` is ``run.dual.recover(run.lam)``. Collective.
    """
    dual, cqp, comm = run.dual, run.contact, run.dual.comm
    un, ut1, ut2 = dual.contact_jumps(u)
    local = dict(pairs=dual.contact_pairs, lam_n=cqp.normal(run.lam),
                 lam_t=cqp.tangential(run.lam), t1=dual.contact_t1, t2=dual.contact_t2)
    g = {k: _gather(comm, v) for k, v in local.items()}
    if comm.rank != 0:
        return None
    interface = dual.solvers.decomp.contact
    order = np.argsort(g["pairs"])
    g = {k: v[order] for k, v in g.items()}
    pairs = g["pairs"]
    w = interface.weights[pairs]
    f = np.array([run.case.f1, run.case.f2])
    lam_t = g["lam_t"]
    tvec = (lam_t[:, :1] * g["t1"] + lam_t[:, 1:] * g["t2"]) / w[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = np.where(f > 0, lam_t / np.where(f > 0, f, 1.0), 0.0)
    return dict(
        pairs=pairs, points=interface.points[pairs], weights=w, t1=g["t1"], t2=g["t2"],
        lam_n=g["lam_n"], lam_t=lam_t, u=u,
        normal_stress=g["lam_n"] / w,
        tangential_stress=tvec,
        tangential_stress_norm=np.linalg.norm(tvec, axis=1),
        scaled_tangential_stress_norm=np.linalg.norm(scaled, axis=1) / w,
        relative_tangential_displacement_norm=np.hypot(ut1[pairs], ut2[pairs]),
        relative_normal_displacement=un[pairs],
    )


def displacement_maxima(u: np.ndarray) -> dict[str, float]:
    """max |u1|, |u2|, |u3| and max ‖u‖ over the nodes of u (n, 3) in m, reported in mm."""
    u = np.asarray(u).reshape(-1, 3)
    if len(u) == 0:
        return dict(max_u1=0.0, max_u2=0.0, max_u3=0.0, max_norm_u=0.0)
    return dict(max_u1=float(np.abs(u[:, 0]).max() * MM),
                max_u2=float(np.abs(u[:, 1]).max() * MM),
                max_u3=float(np.abs(u[:, 2]).max() * MM),
                max_norm_u=float(np.linalg.norm(u, axis=1).max() * MM))


def solve_summary(run: CaseRun, u: np.ndarray) -> dict:
    """The keys of a summary that every run has (sizes, solver counts, residuals, maxima),
    from ``u = run.dual.recover(run.lam)`` (replicated). Collective (active counts)."""
    dual, res, comm = run.dual, run.result, run.dual.comm
    nb, nc = run.contact.active_counts(run.lam)
    nc_near = run.contact.active_counts(run.lam, cone_rtol=NEAR_ACTIVE_RTOL)[1]
    m = len(dual.tearing.pairs)
    counts = dual.counts
    last = res.last
    return dict(
        subdomains=counts["subdomains"], case=run.case.name, constraints=run.constraints,
        ranks=comm.size, primal_dofs=counts["primal"], dual_dofs=counts["dual"],
        dual_gluing=counts.get("gluing"), dual_dirichlet=counts.get("dirichlet"),
        dual_contact=counts.get("contact"),
        equality_constraints=counts["equality"], contact_pairs=m,
        bound_constraints=m, bound_active=nb,
        cone_constraints=0 if run.contact.cone is None else m,
        cone_active=nc if run.contact.cone is not None else 0,
        cone_near_active=nc_near if run.contact.cone is not None else 0,
        fixed_point_steps=res.steps, outer_iterations=res.outer_iterations,
        kprgp_iterations=res.iterations, hessian_multiplications=res.hessian_multiplications,
        hessian_multiplications_setup=res.hessian_multiplications_setup,
        cg_steps=res.step_types.get("cg", 0),
        expansion_steps=res.step_types.get("expansion", 0),
        proportioning_steps=res.step_types.get("proportioning", 0),
        norm_reduced_gradient=last.norm_reduced_gradient if last else None,
        norm_equality=last.norm_equality if last else None,
        norm_d=last.norm_b if last else None, slip_change=res.slip_change,
        **displacement_maxima(u),
        converged=bool(res.converged), reason=res.reason, solve_time_s=res.wall_time,
    )


def summarise(scene: Scene, run: CaseRun, u: np.ndarray, wall_time: float) -> dict:
    """The summary record of one two-beam run (the keys of issue 5), from
    ``u = run.dual.recover(run.lam)`` (replicated). Collective: the active counts reduce over
    the ranks."""
    summary = dict(level=scene.level, config=scene.config.name,
                   load_p=scene.config.tractions[0].p if scene.config.tractions else 0.0)
    summary.update(solve_summary(run, u))
    summary.update(setup_time_s=scene.setup_time, wall_time_s=wall_time)
    return summary


def write_outputs(out: Path, run: CaseRun, fields: dict, pictures: bool = True) -> list[Path]:
    """XDMF of u and of the contact fields, and PNG pictures (call on rank 0 only)."""
    from orthofric import output, pictures as pics
    from orthofric.elasticity import create_dolfinx_mesh, node_dofs

    import dolfinx

    written = []
    decomp = run.dual.solvers.decomp
    numbering = decomp.numbering
    msh = create_dolfinx_mesh(decomp.mesh.cell_type, run.dual.primal_points, numbering.cells,
                              comm=MPI.COMM_SELF)
    V = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (3,)))
    uh = dolfinx.fem.Function(V, name="displacement")
    dofs = node_dofs(msh, V, len(fields["u"]))
    uh.x.array.reshape(-1, 3)[dofs] = fields["u"]
    output.write_displacement_xdmf(out / "u.xdmf", uh)
    written.append(out / "u.xdmf")
    faces = decomp.contact.faces
    if len(faces) == 0:  # no contact (a problem file without [[contact]]): u only
        return written
    if faces.shape[1] == 4:  # dolfinx tensor-product order -> round the cell (VTK/gmsh)
        faces = faces[:, [0, 1, 3, 2]]
    xdmf_fields = {k: fields[k] for k in output.CONTACT_FIELDS}
    output.write_contact_xdmf(out / "contact.xdmf", MPI.COMM_SELF, fields["points"], faces,
                              xdmf_fields)
    written.append(out / "contact.xdmf")
    if pictures:
        pts = fields["points"]
        with pics.offscreen_display():
            pics.plot_contact_field(out / "normal_stress.png", pts, faces,
                                    fields["normal_stress"], "Normal contact stress",
                                    "contact pressure (Pa)")
            pics.plot_contact_field(out / "tangential_stress_norm.png", pts, faces,
                                    fields["tangential_stress_norm"],
                                    "Norm of the tangential contact stress", "|σ_t| (Pa)")
            written += [out / "normal_stress.png", out / "tangential_stress_norm.png"]
            if run.contact.cone is not None:
                pics.plot_friction_ellipses(out / "contact_zone.png", pts, fields["lam_n"],
                                            fields["lam_t"], fields["t1"], fields["t2"],
                                            run.case.f1, run.case.f2)
                written.append(out / "contact_zone.png")
    return written


def run_two_beams(level: int = 1, case: str = "d", constraints: str = "ellipse",
                  config: str = "A", load_p: float | None = None, variant: str = "exact",
                  rtol: float = 1e-4, drop_clamped_pairs: bool = False, pictures: bool = True,
                  out: str | Path = "output/two_beams", comm: MPI.Comm = MPI.COMM_WORLD,
                  scene: Scene | None = None) -> dict:
    """One run of the two-beam study; writes ``out/summary.json`` and, if converged, XDMF and
    pictures (stale ones from an earlier run in ``out`` are removed first). Returns the
    summary (collective).

    ``scene``: a scene built before (``build_scene``) to run on instead of building one; its
    level, configuration, load and communicator are used and ``level``, ``config``, ``load_p``
    and ``comm`` must then be left at their defaults or agree with it.
    """
    t0 = time.perf_counter()
    out = Path(out)
    if scene is not None:
        comm = scene.solvers.comm
        name = config if isinstance(config, str) else config.name
        if (scene.level, scene.config.name) != (level, name) or load_p is not None:
            raise ValueError(f"scene: built for level {scene.level}, config "
                             f"{scene.config.name!r}; got level {level}, config {name!r}, "
                             f"load_p {load_p!r} (leave them at the scene's values)")
    say = (lambda msg: PETSc.Sys.Print(msg, comm=comm))
    say(f"two_beams: level {level}, case {case}, constraints {constraints}, config {config}, "
        f"variant {variant}, {comm.size} rank(s)")
    if scene is None:
        scene = build_scene(level, config, load_p, comm)
    say(f"  scene built in {scene.setup_time:.2f} s "
        f"({scene.decomp.n_subdomains} subdomains, {scene.decomp.n_primal_dofs} primal dofs)")
    run = run_case(scene, case, constraints, variant, rtol, drop_clamped_pairs)
    u = run.dual.recover(run.lam)
    fields = contact_fields(run, u)
    summary = summarise(scene, run, u, time.perf_counter() - t0)
    return write_run(out, run, fields, summary, pictures, t0)


_OUTPUT_FILES = ("u.xdmf", "u.h5", "contact.xdmf", "contact.h5", "normal_stress.png",
                 "tangential_stress_norm.png", "contact_zone.png")


def write_run(out: Path, run: CaseRun, fields: dict | None, summary: dict, pictures: bool,
              t0: float) -> dict:
    """Write ``out/summary.json`` and, if converged, XDMF and pictures (stale ones from an
    earlier run in ``out`` removed first); print what was written or why it did not converge.
    ``t0``: start time of the run (perf_counter). Returns the summary (collective)."""
    from orthofric.output import write_summary

    comm = run.dual.comm
    say = (lambda msg: PETSc.Sys.Print(msg, comm=comm))
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        for stale in _OUTPUT_FILES:
            (out / stale).unlink(missing_ok=True)
    comm.barrier()
    written = []
    if summary["converged"] and comm.rank == 0:
        written = write_outputs(out, run, fields, pictures)
    summary["wall_time_s"] = time.perf_counter() - t0
    write_summary(out / "summary.json", summary, comm=comm)
    if summary["converged"]:
        say(f"  converged ({summary['reason']}): {summary['fixed_point_steps']} fixed-point "
            f"steps, {summary['outer_iterations']} outer its, "
            f"{summary['hessian_multiplications']} Hessian mults; max|u| "
            f"{summary['max_norm_u']:.5f} mm, max u3 {summary['max_u3']:.5f} mm")
        say(f"  wrote {out / 'summary.json'}" + "".join(f", {p.name}" for p in written))
    else:
        say(f"  NOT CONVERGED: {summary['reason']}; last ||r_red|| "
            f"{summary['norm_reduced_gradient']}, ||Gλ-e|| {summary['norm_equality']}, slip "
            f"change {summary['slip_change']:.3e}. Only {out / 'summary.json'} was written "
            f"(converged: false).")
    return summary
