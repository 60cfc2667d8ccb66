"""One two-beam scene from parameters to summary, XDMF and pictures (used by the studies).

``build_scene`` makes the expensive, case-independent part once (gmsh mesh, decomposition,
factorisations); ``run_case`` builds the dual of one friction case on it and solves it;
``postprocess`` turns λ into the quantities of the paper's Table 2 and Figs. 4-20 and writes
them. ``run_two_beams`` chains the three for ``studies/two_beams.py``.

Units: SI inside and in every field file (m, Pa, N); the summary reports the displacement
maxima in mm, as Table 2 does, under keys ending in ``_mm`` (its ``units`` entry lists the
unit of every dimensional key: ``SUMMARY_UNITS``).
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

from orthofric.dual import DualProblem, NodalField, SubdomainSolvers
from orthofric.friction import CONSTRAINTS, VARIANTS, ContactQP, FrictionResult, tolerances
from orthofric.geometry import STRUCTURED_LEVELS, build_mesh
from orthofric.problem import Configuration, FrictionCase, get_configuration, get_friction_case
from orthofric.model.discretise import Model, ModelLoads
from orthofric.model.two_beams import discretise_lattice, discretise_two_beams, two_beam_loads
from orthofric.tearing import ContactScene, Decomposition

log = logging.getLogger(__name__)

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
    "solve_time_s": "s", "setup_time_s": "s", "wall_time_s": "s",
    "peak_memory_per_rank_gb": "GB (1e9 bytes), one entry per rank",
    "fields": "u.* and contact.* files: SI (m, Pa); contact_status 0 open, 1 stick, 2 slip",
}
"""The ``units`` entry of the summary: the unit of each dimensional key, and of the field
files. max_*_mm are maxima over the nodes of both bodies (Table 2), max_normal_stress_Pa the
largest λ_ν/ω, normal_contact_force_N the total normal contact force Σ λ_ν."""
PICTURES = ("deformed.png", "normal_stress.png", "tangential_stress_norm.png",
            "scaled_tangential_stress_norm.png", "relative_tangential_displacement_norm.png",
            "contact_status.png", "contact_zone.png")
"""The pictures a run writes (removed before a run, so that none is stale)."""
EXPLODE = 1.2
"""Metres the upper body is lifted in deformed.png, so that the contact face shows."""
NEAR_ACTIVE_RTOL = 1e-4
"""Relative distance to the ellipse within which ``cone_near_active`` counts a pair as on it
(the paper's tolerance; ``cone_active`` counts pairs on it to round-off)."""


@dataclass
class Scene:
    """The case-independent part of a two-beam run: the problem discretised by the general
    path (``model``, replicated mesh) and the local factorisations."""

    level: int
    config: Configuration
    model: Model
    solvers: SubdomainSolvers
    setup_time: float
    h: float | None = None

    def serial(self) -> Scene:
        """This scene built again on this rank alone (MPI.COMM_SELF), every subdomain here:
        for serial references (the untorn problem, a one-rank run beside a parallel one).
        Itself on one rank. Not collective."""
        if self.solvers.comm.size == 1:
            return self
        return build_scene(self.level, self.config, comm=MPI.COMM_SELF, h=self.h)

    @property
    def decomp(self) -> Decomposition:
        """The decomposition (``model.decomp``)."""
        return self.model.decomp

    @property
    def loads(self) -> ModelLoads:
        """The load case of ``config`` (``solvers.loads``)."""
        return self.solvers.loads

    def with_config(self, config: Configuration) -> Scene:
        """The scene of another configuration on this mesh (another load, other supports or
        material), sharing the factorisations when the material is the same. Collective."""
        loads = two_beam_loads(self.model, config)
        same = loads.material_key() == self.loads.material_key()
        solvers = SubdomainSolvers(self.decomp, loads, self.solvers.comm,
                                   reuse=self.solvers if same else None)
        return Scene(self.level, config, self.model, solvers, 0.0, self.h)

    def contact_scene(self, case: FrictionCase, drop_clamped_pairs: bool = False
                      ) -> ContactScene:
        """The contact rows of a friction case (``Model.contact_scene``)."""
        return self.model.contact_scene(case, drop_clamped_pairs)


def build_scene(level: int, config: str | Configuration = "A", load_p: float | None = None,
                comm: MPI.Comm = MPI.COMM_WORLD, h: float | None = None) -> Scene:
    """Mesh, decompose and factorise the two-beam problem at level k (collective): the
    configuration as problem data (``model.two_beams``) through the general ``discretise``,
    on the structured hexahedra, of which each rank makes only its own subdomains
    (``LatticeSource``). ``h``: P1 tetrahedra of about that size instead, meshed by gmsh on
    rank 0 (``geometry.build_mesh``)."""
    if h is None and level not in STRUCTURED_LEVELS:
        raise ValueError(f"level must be one of {STRUCTURED_LEVELS}, got {level!r}")
    if load_p is not None and not math.isfinite(load_p):
        raise ValueError(f"load_p must be a finite traction in Pa, got {load_p!r}")
    t0 = time.perf_counter()
    cfg = config if isinstance(config, Configuration) else get_configuration(config, load_p)
    if isinstance(config, Configuration) and load_p is not None:
        cfg = cfg.with_load(load_p)
    if h is None:  # each rank makes its own subdomains of the structured lattice
        model = discretise_lattice(level, cfg, comm)
    else:  # the gmsh tetrahedra, read on rank 0, which sends each rank its piece
        mesh = build_mesh(level, h=h, comm=MPI.COMM_SELF) if comm.rank == 0 else None
        model = discretise_two_beams(mesh, cfg, comm)
        del mesh
    solvers = SubdomainSolvers(model.decomp, model.loads, comm)
    return Scene(level, cfg, model, solvers, time.perf_counter() - t0, h)


@dataclass
class CaseRun:
    """A solved friction case: the dual, its QP, λ and the solver's result."""

    case: FrictionCase
    constraints: str
    dual: DualProblem
    contact: ContactQP
    lam: PETSc.Vec
    result: FrictionResult
    variant: str = "exact"


def run_case(scene: Scene, case: str | FrictionCase, constraints: str = "ellipse",
             variant: str = "exact", rtol: float = 1e-4, drop_clamped_pairs: bool = False,
             prefix: str = "", monitor: bool = True, stopping: str = "error") -> CaseRun:
    """Build the dual of one friction case on a scene and solve it (collective).

    ``rtol`` and ``stopping`` as in :func:`orthofric.friction.tolerances`: by default rtol is
    the target relative error in u."""
    fc = case if isinstance(case, FrictionCase) else get_friction_case(case)
    if constraints not in CONSTRAINTS:
        raise ValueError(f"constraints must be one of {CONSTRAINTS}, got {constraints!r}")
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    dual = DualProblem(scene.solvers, scene.contact_scene(fc, drop_clamped_pairs))
    return solve_dual(dual, fc, constraints, variant, rtol, prefix, monitor, stopping=stopping)


def solve_dual(dual: DualProblem, case: FrictionCase, constraints: str = "ellipse",
               variant: str = "exact", rtol: float = 1e-4, prefix: str = "",
               monitor: bool = True, slip: np.ndarray | None = None,
               stopping: str = "error") -> CaseRun:
    """Solve the contact QP of a dual: Coulomb by the fixed point (frictionless: one solve),
    or, with nodal slip bounds ``slip`` (local pairs), one Tresca problem (collective).
    ``rtol`` and ``stopping`` as in :func:`orthofric.friction.tolerances`."""
    tol = tolerances(rtol, variant, case.frictionless, stopping)
    cqp = ContactQP(dual, case, constraints, prefix, qp_rtol=tol.qp_rtol,
                    rtol_norm=tol.rtol_norm)
    lam = dual.create_vec()
    if slip is not None:
        result = cqp.solve_tresca(lam, slip)
    else:
        result = cqp.solve_coulomb(lam, variant=variant, rtol=tol.fixed_point, monitor=monitor,
                                   adaptive=tol.adaptive)
    return CaseRun(case, cqp.kind, dual, cqp, lam, result, variant)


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


def _gather(comm: MPI.Comm, a: np.ndarray) -> np.ndarray | None:
    parts = comm.gather(np.asarray(a), root=0)
    return np.concatenate(parts) if comm.rank == 0 else None


def contact_fields(run: CaseRun, u: np.ndarray | NodalField) -> dict[str, np.ndarray] | None:
    """Contact quantities at the pairs of the problem, sorted by pair (rank 0; None elsewhere).

    Keys: pairs (their contact-pair numbers; all m unless clamped pairs were dropped),
    points, faces (``face_cells``), weights, t1, t2, lam_n, lam_t (in t1, t2 components),
    friction ((F1, F2) per pair), and the fields of the contact files
    (``output.CONTACT_FIELDS``: normal_stress, tangential_stress (xyz), tangential_stress_norm,
    scaled_tangential_stress_norm, relative_tangential_displacement_norm, contact_status) plus
    relative_normal_displacement.
    ``u``: ``run.dual.recover_local(run.lam)`` (or the replicated ``recover``). Collective.
    """
    dual, cqp, comm = run.dual, run.contact, run.dual.comm
    un, ut1, ut2 = dual.contact_jumps(u)
    local = dict(pairs=dual.contact_pairs, lam_n=cqp.normal(run.lam),
                 lam_t=cqp.tangential(run.lam), t1=dual.contact_t1, t2=dual.contact_t2,
                 friction=cqp.friction)
    g = {k: _gather(comm, v) for k, v in local.items()}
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


def solve_summary(run: CaseRun, u: np.ndarray | NodalField) -> dict:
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
        norm_reduced_gradient=last.norm_reduced_gradient if last else None,
        norm_equality=last.norm_equality if last else None,
        norm_d=last.norm_b if last else None, slip_change=res.slip_change,
        stopping_scale=last.scale if last else None,
        stopping_scale_norm=run.contact.solver.rtol_norm,
        **displacement_maxima(field.values[field.owned], comm),
        normal_contact_force_N=comm.allreduce(float(np.sum(ln)), op=MPI.SUM),
        max_normal_stress_Pa=comm.allreduce(
            float(np.max(ln / dual.contact_weights, initial=0.0)), op=MPI.MAX),
        converged=bool(res.converged), reason=res.reason, solve_time_s=res.wall_time,
        peak_memory_per_rank_gb=peak_memory_per_rank_gb(comm),
        units=SUMMARY_UNITS,
    )


def summarise(scene: Scene, run: CaseRun, u: np.ndarray | NodalField,
              wall_time: float) -> dict:
    """The summary record of one two-beam run (the keys of issue 5), from
    ``u = run.dual.recover_local(run.lam)`` (or ``recover``). Collective: the active counts
    and maxima reduce over the ranks."""
    summary = dict(level=scene.level, config=scene.config.name,
                   load_p=scene.config.tractions[0].p if scene.config.tractions else 0.0)
    summary.update(solve_summary(run, u))
    summary.update(setup_time_s=scene.setup_time, wall_time_s=wall_time)
    return summary


EXAMPLE = {"a": 1, "b": 2, "c": 3, "d": 4}
"""The paper's example of each friction case."""
MPA = 1.0e-6
"""Pascals to megapascals (pictures only; the field files stay in Pa)."""


def picture_title(run: CaseRun, what: str, scene: Scene | None = None) -> str:
    """Two-line title: the quantity, then case, variant and, for the two beams (``scene``),
    the example, level, configuration and load."""
    fc = run.case
    variant = "frictionless" if fc.frictionless else (
        f"{run.variant} Coulomb, {run.constraints}s")
    if scene is None:  # a problem file: its law and variant
        return f"{what}\n{variant}"
    config = scene.config
    p = config.tractions[0].p if config.tractions else 0.0
    return (f"{what}\nExample {EXAMPLE.get(fc.name, '?')} (case {fc.name}), level "
            f"{scene.level}, configuration {config.name}, p = {p * MPA:.4g} MPa, {variant}")


def displacement_function(dual: DualProblem, field: NodalField):
    """u as a dolfinx Function on a mesh distributed as the subdomains (collective): rank r
    holds the cells of its own subdomains and gives the coordinates of the nodes it owns
    (``Decomposition.node_owner``), numbered rank by rank; the numbers of the nodes it shares
    but does not own are asked of their owners (``Exchange``). dolfinx writes one file in
    parallel from the ranks' pieces; the values come from ``field`` (the rank's recovered
    u, on ``decomp.nodes``), nothing is gathered."""
    import dolfinx
    import dolfinx.graph

    from orthofric.decomposition import Exchange
    from orthofric.elasticity import create_dolfinx_mesh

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
    uh = dolfinx.fem.Function(V, name="displacement")
    # P1 on a P1 geometry: the i-th dof of a cell sits on its i-th geometry node
    geometry_nodes = msh.geometry.dofmap.ravel()
    by_number = np.argsort(number)
    inputs = np.asarray(msh.geometry.input_global_indices)[geometry_nodes]
    local = by_number[np.searchsorted(number[by_number], inputs)]
    uh.x.array.reshape(-1, 3)[V.dofmap.list.ravel()] = field.values[
        np.searchsorted(field.nodes, decomp.nodes[local])]
    return uh


def write_outputs(out: Path, run: CaseRun, u: NodalField, fields: dict | None,
                  pictures: bool = True,
                  zoom: tuple[float, float, float, float] | None = None,
                  scene: Scene | None = None) -> list[Path]:
    """XDMF and VTK of u and of the contact fields, and PNG pictures (collective).

    u.xdmf/u.pvd are written in parallel from each rank's subdomains
    (``displacement_function``), contact.xdmf/contact.pvd from ``fields`` (``contact_fields``:
    rank 0, the contact face is small); the pictures are rendered on rank 0 from the files.
    Pictures (``PICTURES``; titles by ``picture_title``):
    deformed.png (both bodies, warped by the factor in its title, coloured by ‖u‖, the upper
    body lifted by ``EXPLODE`` m so that the contact face shows), on Γc the fields of the
    paper's Figs. 4-7, 9-12, 15-18 (normal_stress.png, tangential_stress_norm.png,
    scaled_tangential_stress_norm.png, relative_tangential_displacement_norm.png),
    contact_status.png, and with friction contact_zone.png (friction ellipses, Figs. 8, 13,
    19; ``zoom`` = (xmin, xmax, ymin, ymax) in m restricts it to a window, Figs. 14, 20).
    Returns the files written (on every rank).
    """
    from orthofric import output

    comm = run.dual.comm
    root = comm.rank == 0
    output.write_displacement_xdmf(out / "u.xdmf", displacement_function(run.dual, u))
    written = [out / "u.xdmf", out / "u.pvd"]
    n_pairs = comm.bcast(len(fields["pairs"]) if root else None, root=0)
    if n_pairs == 0:  # no contact (a problem file without [[contact]]): u only
        return written
    empty = {k: np.zeros(0) for k in output.CONTACT_FIELDS}
    output.write_contact_xdmf(out / "contact.xdmf", comm,
                              fields["points"] if root else np.zeros((0, 3)),
                              fields["faces"] if root else np.zeros((0, 0), dtype=np.int64),
                              {k: fields[k] for k in output.CONTACT_FIELDS} if root else empty)
    written += [out / "contact.xdmf", out / "contact.pvd"]
    if not pictures:
        return written
    largest = displacement_maxima(u.values[u.owned], comm)["max_norm_u_mm"] / MM
    corners = run.dual.solvers.decomp.bounding_box()
    if root:
        written += _pictures(out, run, fields, largest, corners, zoom, scene)
    return comm.bcast(written, root=0)


def _pictures(out: Path, run: CaseRun, fields: dict, largest: float, corners: np.ndarray,
              zoom, scene) -> list[Path]:
    """The PNG pictures of ``write_outputs`` (rank 0, from the files just written);
    ``largest``: max ‖u‖ (m) over all ranks; ``corners``: the bodies' bounding box."""
    from orthofric import pictures as pics

    def title(what: str) -> str:
        return picture_title(run, what, scene)

    pts, faces = fields["points"], fields["faces"]
    factor = pics.warp_factor_of_largest(corners, largest)
    explode = EXPLODE if scene is not None else 0.0  # the two beams' upper body
    lifted = f", upper body lifted {explode:g} m to show $Γ_c$" if explode else ""
    written = []
    with pics.offscreen_display():
        pics.render(out / "u.pvd", "displacement", out / "deformed.png", warp="displacement",
                    factor=factor, explode=explode, scale=MM, label="‖u‖ (mm)",
                    title=title(f"Deformed bodies: displacement × {factor:g}{lifted}"))
        pics.plot_contact_field(out / "normal_stress.png", pts, faces, fields["normal_stress"],
                                title("Contact pressure $-σ_ν$ on $Γ_c$"), "$-σ_ν$ (MPa)",
                                scale=MPA)
        pics.plot_contact_field(out / "tangential_stress_norm.png", pts, faces,
                                fields["tangential_stress_norm"],
                                title("Tangential contact stress $‖σ_t‖$ on $Γ_c$"),
                                "$‖σ_t‖$ (MPa)", scale=MPA)
        pics.plot_contact_field(out / "scaled_tangential_stress_norm.png", pts, faces,
                                fields["scaled_tangential_stress_norm"],
                                title("Scaled norm of the tangential contact stress "
                                      "$‖F^{-1}σ_t‖$ on $Γ_c$"), "$‖F^{-1}σ_t‖$ (MPa)",
                                scale=MPA)
        pics.plot_contact_field(out / "relative_tangential_displacement_norm.png", pts, faces,
                                fields["relative_tangential_displacement_norm"],
                                title("Relative tangential displacement $‖(u^1 - u^2)_t‖$ on "
                                      "$Γ_c$"), "$‖(u^1 - u^2)_t‖$ (mm)", scale=MM)
        pics.plot_contact_status(out / "contact_status.png", pts, faces,
                                 fields["contact_status"],
                                 title(f"Contact status on $Γ_c$ (slip: $‖F^{{-1}}λ_t‖ ≥ "
                                       f"{1 - SLIP_RTOL:g}\\,λ_ν$)"))
        written += [out / n for n in PICTURES if n != "contact_zone.png"]
        if run.contact.cone is not None:
            pics.plot_friction_ellipses(out / "contact_zone.png", pts, fields["lam_n"],
                                        fields["lam_t"], fields["t1"], fields["t2"],
                                        fields["friction"][:, 0], fields["friction"][:, 1],
                                        zone=zoom,
                                        weights=fields["weights"],
                                        title=title("Friction ellipses and tangential stress"))
            written.append(out / "contact_zone.png")
    return written


def run_two_beams(level: int = 1, case: str = "d", constraints: str = "ellipse",
                  config: str = "A", load_p: float | None = None, variant: str = "exact",
                  rtol: float = 1e-4, drop_clamped_pairs: bool = False, pictures: bool = True,
                  out: str | Path = "output/two_beams", comm: MPI.Comm = MPI.COMM_WORLD,
                  scene: Scene | None = None, stopping: str = "error",
                  zoom: tuple[float, float, float, float] | None = None) -> dict:
    """One run of the two-beam study; writes ``out/summary.json`` and, if converged, XDMF and
    pictures (stale ones from an earlier run in ``out`` are removed first). Returns the
    summary (collective).

    ``zoom``: window (xmin, xmax, ymin, ymax) in m of the friction-ellipse picture.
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
    run = run_case(scene, case, constraints, variant, rtol, drop_clamped_pairs,
                   stopping=stopping)
    u = run.dual.recover_local(run.lam, run.contact.sticking(run.lam))
    fields = contact_fields(run, u)
    summary = summarise(scene, run, u, time.perf_counter() - t0)
    summary.update(rtol=rtol, stopping=stopping, variant=variant)
    return write_run(out, run, u, fields, summary, pictures, t0, scene=scene, zoom=zoom)


def write_run(out: Path, run: CaseRun, u: NodalField, fields: dict | None, summary: dict,
              pictures: bool, t0: float, scene: Scene | None = None,
              zoom: tuple[float, float, float, float] | None = None) -> dict:
    """Write ``out/summary.json`` and, if converged, XDMF, VTK and pictures (stale ones from
    an earlier run in ``out`` removed first); print what was written or why it did not
    converge. ``u``: ``run.dual.recover_local(run.lam)``; ``fields``: ``contact_fields``;
    ``t0``: start time of the run (perf_counter); ``scene``: the two-beam scene (picture
    titles), None for a problem file. Returns the summary (collective)."""
    from orthofric import output

    comm = run.dual.comm
    say = (lambda msg: PETSc.Sys.Print(msg, comm=comm))
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        for stale in [*output.field_files(out / "u.xdmf"),
                      *output.field_files(out / "contact.xdmf"),
                      *(out / name for name in PICTURES)]:
            stale.unlink(missing_ok=True)
    comm.barrier()
    written = []
    if summary["converged"]:
        written = write_outputs(out, run, u, fields, pictures, zoom, scene)
    summary["wall_time_s"] = time.perf_counter() - t0
    output.write_summary(out / "summary.json", summary, comm=comm)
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
