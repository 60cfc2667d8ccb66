"""Solve a discretised problem and write what the two-beam study writes, plus per-body maxima,
the total normal contact force and the Dirichlet reactions (``orthofric run``)."""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import time
from pathlib import Path

import numpy as np

from orthofric.dual import DualProblem, NodalField, SubdomainSolvers
from orthofric.model.discretise import Model
from orthofric.study import (
    CaseRun,
    contact_fields,
    displacement_maxima,
    solve_dual,
    solve_summary,
    write_run,
)


def solve_model(model: Model, comm: MPI.Comm = MPI.COMM_WORLD, prefix: str = "",
                monitor: bool = True) -> tuple[CaseRun, np.ndarray, float]:
    """Factorise, build the dual and solve (collective). Returns the run, u at the nodes of
    this rank's subdomains (``DualProblem.recover_local``) and the set-up time (s)."""
    t0 = time.perf_counter()
    solvers = SubdomainSolvers(model.decomp, model.loads, comm)
    dual = DualProblem(solvers, model.scene)
    setup = time.perf_counter() - t0
    settings = model.problem.solver
    slip = model.slip
    run = solve_dual(dual, model.case, settings.constraints, settings.variant, settings.rtol,
                     prefix, monitor, None if slip is None else slip[dual.contact_pairs],
                     stopping=settings.stopping)
    return run, dual.recover_local(run.lam, run.contact.sticking(run.lam)), setup


def reactions(model: Model, run: CaseRun) -> dict[str, list[float]]:
    """Force vector (N) each Dirichlet group exerts on its body: -Σ λ over its rows (K u =
    f - Bᵀλ, the Dirichlet rows are +1 on their dof). Collective."""
    dual = run.dual
    t = dual.tearing  # this rank's Dirichlet rows, and which fixed dofs they are
    lam = run.lam.getArray(readonly=True)[t.n_gluing:t.contact_start]
    force = np.zeros((len(model.problem.dirichlet), 3))
    i = t.dirichlet_index
    np.add.at(force, (model.loads.dof_group[i], model.loads.dofs[i] % 3), -lam)
    force = comm_sum(dual.comm, force)
    labels = [model.gmsh.group(d.group, 2, "dirichlet").label for d in model.problem.dirichlet]
    return {label: force[k].tolist() for k, label in enumerate(labels)}


def comm_sum(comm: MPI.Comm, a: np.ndarray) -> np.ndarray:
    """Sum of an array over the ranks."""
    out = np.array(a, dtype=float)
    comm.Allreduce(MPI.IN_PLACE, out)
    return out


def model_summary(model: Model, run: CaseRun, u: NodalField, setup: float) -> dict:
    """summary.json of a problem run: the two-beam keys that apply, ``bodies.<group>``
    maxima, ``contact_force_n`` (N) and ``reactions.<group>`` (N). Collective."""
    summary = dict(problem=model.problem.name, config=model.problem.name,
                   mesh=str(model.problem.mesh), cell_type=model.decomp.cell_type,
                   law=model.problem.law)
    summary.update(solve_summary(run, u))
    body = model.decomp.node_body  # aligned with u.nodes
    summary["bodies"] = {name: displacement_maxima(u.values[u.owned & (body == b)], run.dual.comm)
                         for b, name in enumerate(model.body_names)}
    local_n = run.contact.normal(run.lam)
    summary["contact_force_n"] = float(comm_sum(run.dual.comm, np.array([local_n.sum()]))[0])
    summary["reactions"] = reactions(model, run)
    summary["setup_time_s"] = setup
    return summary


def run_model(model: Model, out: Path | str | None = None, comm: MPI.Comm = MPI.COMM_WORLD,
              pictures: bool | None = None) -> dict:
    """Solve and write summary.json, u.xdmf, contact.xdmf and pictures to ``out`` (default
    the problem's output.dir). Returns the summary (collective)."""
    t0 = time.perf_counter()
    out = Path(out) if out is not None else model.problem.output.dir
    pictures = model.problem.output.pictures if pictures is None else pictures
    PETSc.Sys.Print(f"orthofric run: {model.problem.name}, {len(model.problem.bodies)} "
                    f"bodies, {model.decomp.n_subdomains} subdomains, "
                    f"{model.decomp.contact.size} contact pairs, law {model.problem.law}, "
                    f"{comm.size} rank(s)", comm=comm)
    run, u, setup = solve_model(model, comm)
    fields = contact_fields(run, u)
    summary = model_summary(model, run, u, setup)
    return write_run(out, run, u, fields, summary, pictures, t0)
