"""The ``orthofric`` command: check or solve a problem file.

    orthofric check PROBLEM.toml
    orthofric run PROBLEM.toml [--out DIR] [--no-pictures] [-qps_... PETSc options]
    mpirun -n 2 orthofric run PROBLEM.toml

``check`` prints what it read (bodies, groups with node and facet counts, subdomains, contact
pairs, loads) and solves nothing. ``run`` writes summary.json, u.xdmf, contact.xdmf and the
pictures. Exit code 0 on success, 1 on refused input (one line on stderr, no traceback;
``--debug`` shows it), 2 when the solve did not converge (the summary says why).

Also the command-line helpers the studies share: ``split_petsc``, the exit codes, and the QP
solver's ``-qps_*`` options in ``--help`` and ``-help`` (``add_solver_help``,
``print_solver_help``). The options are read by orthofric's own solver object
(``orthofric.qp.solver.OPTIONS`` and the solver types' tables), not by a PETSc object, so
PETSc's ``-help`` does not list them.
This module does not import PETSc at import time: the studies hand their PETSc options to
``petsc4py.init`` after parsing their own, and PETSc reads the command line only once.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

import numpy as np

EXIT_NOT_CONVERGED = 2
"""Exit code of a run that did not converge (its summary says why)."""
EXIT_BAD_INPUT = 1
"""Exit code of a refused input (one line on stderr naming it, no traceback)."""


class Parser(argparse.ArgumentParser):
    """Refuses bad input with one line naming the parameter and exit code 1 (2 is reserved
    for a run that did not converge)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see --help)\n")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _petsc_option(text: str) -> bool:
    """A single-dash option that is not a (negative) number: a PETSc option name."""
    return text.startswith("-") and not text.startswith("--") and not _is_number(text)


def split_petsc(argv: list[str]) -> tuple[list[str], list[str]]:
    """Split argv into our options and the PETSc ones (``-name [value]``).

    A token that parses as a number is a value, never an option name, so ``--load -1`` and
    ``-qps_atol -1`` keep their values.
    """
    petsc: list[str] = []
    rest: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if _petsc_option(a):
            petsc.append(a)
            if i + 1 < len(argv) and not argv[i + 1].startswith("--") and not _petsc_option(
                    argv[i + 1]):
                petsc.append(argv[i + 1])
                i += 1
        else:
            rest.append(a)
        i += 1
    return rest, petsc


USAGE = ("Give them after the study's own options, e.g. -qps_rtol 1e-6 -qps_monitor; "
         "-help prints this table too (beside PETSc's own options).")


def solver_options_text() -> str:
    """The solver's option tables with defaults (``orthofric.qp.solver.options_help``)."""
    from orthofric.qp.solver import options_help

    return options_help() + "\n" + USAGE


class _HelpWithSolverOptions(argparse.Action):
    """``-h/--help``: the study's help, then the solver's options, and exit."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 default: object = argparse.SUPPRESS,
                 help: str = "show this help message (with the -qps_* solver options) and "
                             "exit") -> None:
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        parser.print_help()
        print("\n" + solver_options_text())
        parser.exit()


def add_solver_help(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Give a parser made with ``add_help=False`` a ``-h/--help`` that lists the solver's
    options after the study's own. Returns the parser."""
    parser.add_argument("-h", "--help", action=_HelpWithSolverOptions)
    return parser


def print_solver_help(petsc_args: Sequence[str]) -> None:
    """With ``-help`` among the PETSc options, print the solver's option table (rank 0) and
    go on, as PETSc does with its own options."""
    if "-help" not in petsc_args:
        return
    from mpi4py import MPI

    if MPI.COMM_WORLD.rank == 0:
        print(solver_options_text(), file=sys.stdout, flush=True)


def describe(model) -> str:
    """What ``check`` prints: bodies, groups, subdomains, contact pairs, loads."""
    from mpi4py import MPI

    p, summary, decomp = model.problem, model.mesh_summary, model.decomp
    comm = decomp.comm  # collective: the subdomains are spread over the ranks
    lines = None
    if comm.rank == 0:  # the counts of the whole mesh are on rank 0
        lines = [f"problem {p.name}: mesh {p.mesh} ({summary['cell_type']}, "
                 f"{summary['nodes']} nodes, {summary['cells']} cells), law {p.law}"]
        lines.append("bodies:")
        for b, body in enumerate(p.bodies):
            lines.append(f"  {model.body_names[b]}: E {body.E:g} Pa, nu {body.nu:g}, "
                         f"{summary['body_cells'][b]} cells, {summary['body_nodes'][b]} nodes, "
                         f"{summary['body_subdomains'][b]} subdomain(s) ({body.subdomains})")
        lines.append("surface groups:")
        for label, g in model.surfaces.items():
            lines.append(f"  {label}: {len(g.facets)} facets, {len(g.nodes)} nodes, area "
                         f"{g.area:.6g} m^2, body {model.body_names[int(g.body[0])]}")
    lines = comm.bcast(lines, root=0)
    sizes = [len(n) for n in decomp.local_nodes]
    smallest = comm.allreduce(min(sizes, default=10**18), op=MPI.MIN)
    largest = comm.allreduce(max(sizes, default=0), op=MPI.MAX)
    n_groups = comm.allreduce(len(decomp.groups))
    lines.append(f"subdomains: {decomp.n_subdomains} in {n_groups} group(s) of "
                 f"identical stiffness{' (summed over ranks)' if comm.size > 1 else ''}, "
                 f"{3 * smallest}..{3 * largest} dofs each, "
                 f"{decomp.n_primal_dofs} primal dofs")
    floating = int(np.sum(decomp.kernel_sizes == 6))
    n_fixed = 0 if decomp.fixed is None else len(decomp.fixed)
    lines.append(f"Dirichlet conditions (solver.dirichlet {p.solver.dirichlet!r}): {n_fixed} "
                 f"of {len(model.loads.dofs)} fixed dofs eliminated from K, the others rows "
                 f"of B; {floating} of {decomp.n_subdomains} subdomain(s) float (6 rigid "
                 f"modes), {decomp.n_kernel} rigid modes in the coarse space")
    lines.append(kplus_line(model))
    start = 0
    for c, n in zip(p.contacts, model.contact_sizes, strict=True):
        gap = decomp.contact.gap[start:start + n]
        name = c.group if c.group is not None else f"slave {c.slave}, master {c.master}"
        lo, hi = (gap.min(), gap.max()) if n else (0.0, 0.0)
        lines.append(f"contact {name}: {n} pairs, gap {lo:.3g}..{hi:.3g} m, law {c.law}, "
                     f"friction {list(c.friction)}, axis {list(c.axis)}")
        lines.append("  " + _overlap_text(model, c, slice(start, start + n)))
        start += n
    def curve(entry) -> str:
        return "" if entry.curve is None else f", curve {[list(c) for c in entry.curve]}"

    for i, d in enumerate(p.dirichlet):
        n = int(np.sum(model.loads.dof_group == i))
        lines.append(f"dirichlet {d.group}: value {list(d.value)} m on {list(d.components)}, "
                     f"{n} dofs{curve(d)}")
    for t in p.tractions:
        what = f"traction {list(t.value)} Pa" if t.value is not None else \
            f"pressure {t.pressure:g} Pa"
        lines.append(f"load {t.group}: {what}{curve(t)}")
    if p.steps is not None:
        lines.append(f"steps: {len(p.steps.times)} load step(s) at times "
                     f"{list(p.steps.times)}")
    lines += [f"warning: {w}" for w in model.warnings]
    return "\n".join(lines)


def _overlap_text(model, contact, pairs: slice) -> str:
    """How a contact's pairs were made and the area they carry (Σ of the part of each ω_r
    facing the other side) against each surface's area."""
    interface = model.decomp.contact
    overlap = float(interface.overlap_weights()[pairs].sum())
    area = (lambda ref: model.surfaces[model.gmsh.group(ref, 2, "contact").label].area)
    if contact.group is not None:
        return (f"node to node (shared surface), overlap {overlap:.6g} m^2 of "
                f"{area(contact.group):.6g} m^2")
    kind = ("mortar (non-matching meshes)" if np.any(interface.mortar_pairs()[pairs])
            else "node to node")
    return (f"{kind}, overlap {overlap:.6g} m^2: slave {contact.slave} {area(contact.slave):.6g} "
            f"m^2, master {contact.master} {area(contact.master):.6g} m^2")


def kplus_line(model) -> str:
    """The ``check`` line of how F will apply K⁺ (``feti.kplus.kplus_plan``: each group
    factorised sparse for the cost model, no S formed; collective)."""
    from mpi4py import MPI

    from orthofric.feti.kplus import (
        available_memory,
        kplus_plan,
        kplus_totals,
        memory_estimate,
    )
    from orthofric.feti.precision import resolve, s_seconds, single_bytes

    decomp, option = model.decomp, model.problem.solver.kplus
    costs = kplus_plan(decomp, model.loads, option)
    groups = [(c, len(g.members)) for c, g in zip(costs, decomp.groups, strict=True)]
    s_time, solve_time = s_seconds(groups, decomp.comm)
    asked = model.problem.solver.precision
    used = resolve(asked, s_time, solve_time)
    single = decomp.comm.allreduce(single_bytes(groups, used))
    items = [(c.method, len(g.members), c.nbytes)
             for c, g in zip(costs, decomp.groups, strict=True)]
    tot = kplus_totals(items, decomp.comm)
    per_f = decomp.comm.allreduce(sum(c.time for c in costs), op=MPI.MAX)
    schur_setup = decomp.comm.allreduce(sum(c.setup_schur for c in costs
                                            if c.method == "schur"), op=MPI.MAX)
    dense, sparse, schur = tot["dense"], tot["sparse"], tot["schur"]
    need = memory_estimate(decomp, option, model.loads, asked)
    have = available_memory(decomp.comm)
    fits = ("" if have is None else f" of {have / 2**30:.3g} GB available"
            + ("" if need <= have else ": it will NOT fit, see orthofric run's refusal"))
    return (f"K+ (kplus {option}): dense S for {dense['subdomains']} subdomain(s) in "
            f"{dense['groups']} group(s), {dense['memory_gb']:.3g} GB; sparse solves for "
            f"{sparse['subdomains']} subdomain(s), {sparse['memory_gb']:.3g} GB; S on the "
            f"coupled dofs (schur) for {schur['subdomains']} subdomain(s), "
            f"{schur['memory_gb']:.3g} GB (~{schur_setup:.3g} s to form); "
            f"~{1e3 * per_f:.3g} ms per F application per rank (cost model); precision "
            f"{asked}: {used} (S products ~{1e3 * s_time:.3g} ms, sparse solves "
            f"~{1e3 * solve_time:.3g} ms per F over all ranks; float32 copies of S "
            f"{single / 2**30:.3g} GB); peak memory ~{need / 2**30:.3g} GB per rank "
            f"(estimate){fits}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    argv = sys.argv[1:] if argv is None else argv
    parser = Parser(prog="orthofric", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    check = sub.add_parser("check", help="print what the problem file describes; no solve")
    run = sub.add_parser("run", help="solve the problem and write the results", add_help=False)
    add_solver_help(run)
    for p in (check, run):
        p.add_argument("problem", help="problem file (TOML)")
        p.add_argument("--debug", action="store_true",
                       help="show the Python traceback of a refused input")
    run.add_argument("--out", default=None, help="output folder (default: output.dir)")
    run.add_argument("--no-pictures", action="store_true", help="skip the PNG pictures")
    rest, petsc = split_petsc(argv)
    args = parser.parse_args(rest)
    print_solver_help(petsc)

    from orthofric.model.problem import ProblemError, read_problem

    def refuse(exc: Exception) -> int:
        if args.debug:
            raise exc
        from mpi4py import MPI

        if MPI.COMM_WORLD.rank == 0:
            print(f"orthofric: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT

    try:
        problem = read_problem(args.problem)
    except ProblemError as exc:
        return refuse(exc)
    import petsc4py

    petsc4py.init([sys.argv[0], *problem.solver.petsc, *petsc])
    from petsc4py import PETSc

    from orthofric.model.discretise import discretise

    try:
        model = discretise(problem)
    except ValueError as exc:
        return refuse(exc)
    if args.command == "check":
        PETSc.Sys.Print(describe(model))
        return 0
    from orthofric.run import run_model

    try:
        summary = run_model(model, args.out, pictures=False if args.no_pictures else None)
    except (ValueError, MemoryError) as exc:  # e.g. a -qps_* option out of range, too big
        return refuse(exc)
    return 0 if summary["converged"] else EXIT_NOT_CONVERGED


if __name__ == "__main__":
    sys.exit(main())
