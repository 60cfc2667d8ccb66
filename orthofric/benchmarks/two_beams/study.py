"""One two-beam run from parameters to summary, XDMF and pictures (used by the studies).

``build_scene`` makes the expensive, case-independent part once (mesh, decomposition,
factorisations: a ``Scene``); ``run_case`` builds the dual of one friction case on it and
solves it; ``run_two_beams`` chains them with the general post-processing and writer
(``orthofric.post``, ``orthofric.run``) for ``studies/two_beams.py``, passing the benchmark's
own picture subtitle and the lift of the upper body.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

from orthofric.benchmarks.two_beams.cases import (
    STRUCTURED_LEVELS,
    Configuration,
    get_configuration,
    get_friction_case,
)
from orthofric.benchmarks.two_beams.mesh import build_mesh
from orthofric.benchmarks.two_beams.problem import (
    discretise_lattice,
    discretise_two_beams,
    two_beam_loads,
)
from orthofric.feti.decomposition import Decomposition
from orthofric.feti.dual import DualProblem
from orthofric.feti.kplus import SubdomainSolvers
from orthofric.feti.tearing import ContactRows
from orthofric.friction.contact_qp import (
    CONSTRAINTS,
    VARIANTS,
)
from orthofric.friction.law import FrictionLaw
from orthofric.friction.solve import CaseRun, solve_dual
from orthofric.model.discretise import Model, ModelLoads
from orthofric.post import MPA, contact_fields, run_summary
from orthofric.run import run_subtitle, write_run

log = logging.getLogger(__name__)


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

    def rows_of(self, case: FrictionLaw, drop_clamped_pairs: bool = False
                      ) -> ContactRows:
        """The contact rows of a friction case (``Model.contact_rows``)."""
        return self.model.rows_of(case, drop_clamped_pairs)

    @property
    def summary_entries(self) -> dict:
        """The benchmark's own summary entries (level, config, load_p in Pa), passed to
        ``orthofric.post.run_summary`` with the scene's ``setup_time``."""
        return dict(level=self.level, config=self.config.name,
                    load_p=self.config.tractions[0].p if self.config.tractions else 0.0)


def build_scene(level: int, config: str | Configuration = "A", load_p: float | None = None,
                comm: MPI.Comm = MPI.COMM_WORLD, h: float | None = None) -> Scene:
    """Mesh, decompose and factorise the two-beam problem at level k (collective): the
    configuration as problem data (``benchmarks.two_beams.problem``) through the general
    ``discretise``,
    on the structured hexahedra, of which each rank makes only its own subdomains
    (``LatticeSource``). ``h``: P1 tetrahedra of about that size instead, meshed by gmsh on
    rank 0 (``benchmarks.two_beams.mesh.build_mesh``)."""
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


def run_case(scene: Scene, case: str | FrictionLaw, constraints: str = "ellipse",
             variant: str = "exact", rtol: float = 1e-4, drop_clamped_pairs: bool = False,
             prefix: str = "", monitor: bool = True, stopping: str = "error",
             precision: str = "auto") -> CaseRun:
    """Build the dual of one friction case on a scene and solve it (collective).

    ``rtol`` and ``stopping`` as in :func:`orthofric.friction.contact_qp.tolerances`: by default
    rtol is the target relative error in u; ``precision`` of F as in
    ``DualProblem.set_precision``."""
    fc = case if isinstance(case, FrictionLaw) else get_friction_case(case)
    if constraints not in CONSTRAINTS:
        raise ValueError(f"constraints must be one of {CONSTRAINTS}, got {constraints!r}")
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    dual = DualProblem(scene.solvers, scene.rows_of(fc, drop_clamped_pairs))
    return solve_dual(dual, fc, constraints, variant, rtol, prefix, monitor, stopping=stopping,
                      precision=precision)


EXAMPLE = {"a": 1, "b": 2, "c": 3, "d": 4}
"""The paper's example of each friction case."""


EXPLODE = 1.2
"""Metres the upper body is lifted in deformed.png, so that the contact face shows."""


def picture_subtitle(run: CaseRun, scene: Scene) -> str:
    """The second line of every picture's title: example, level, configuration, load and
    the variant."""
    config = scene.config
    p = config.tractions[0].p if config.tractions else 0.0
    return (f"Example {EXAMPLE.get(run.case.name, '?')} (case {run.case.name}), level "
            f"{scene.level}, configuration {config.name}, p = {p * MPA:.4g} MPa, "
            f"{run_subtitle(run)}")


def run_two_beams(level: int = 1, case: str = "d", constraints: str = "ellipse",
                  config: str = "A", load_p: float | None = None, variant: str = "exact",
                  rtol: float = 1e-4, drop_clamped_pairs: bool = False, pictures: bool = True,
                  out: str | Path = "output/two_beams", comm: MPI.Comm = MPI.COMM_WORLD,
                  scene: Scene | None = None, stopping: str = "error",
                  zoom: tuple[float, float, float, float] | None = None,
                  precision: str = "auto") -> dict:
    """One run of the two-beam study; writes ``out/summary.json`` and, if converged, XDMF and
    pictures (stale ones from an earlier run in ``out`` are removed first). Returns the
    summary (collective).

    ``zoom``: window (xmin, xmax, ymin, ymax) in m of the friction-ellipse picture.
    ``precision``: how F applies its dense S (``DualProblem.set_precision``).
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
                   stopping=stopping, precision=precision)
    u = run.dual.recover_local(run.lam, run.contact.sticking(run.lam))
    fields = contact_fields(run, u)
    summary = run_summary(run, u, scene.setup_time, **scene.summary_entries, rtol=rtol,
                          stopping=stopping, variant=variant)
    return write_run(out, run, u, fields, summary, pictures, t0, zoom=zoom,
                     subtitle=picture_subtitle(run, scene), explode=EXPLODE)
