"""Command-line helpers of the studies: the QP solver's ``-qps_*`` options in ``--help`` and
``-help``.

The options are read by orthofric's own solver object (``orthofric.solver.OPTIONS``), not by
a PETSc object, so PETSc's ``-help`` does not list them; these helpers print that table. This
module does not import PETSc: the studies hand their PETSc options to ``petsc4py.init`` after
parsing their own, and PETSc reads the command line only once, when it is first imported.
The solver (and with it PETSc) is imported only when a help text is printed.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

__all__ = ["add_solver_help", "print_solver_help", "solver_options_text"]

USAGE = ("Give them after the study's own options, e.g. -qps_rtol 1e-6 -qps_monitor; "
         "-help prints this table too (beside PETSc's own options).")


def solver_options_text() -> str:
    """The solver's option table with defaults (``orthofric.solver.options_help``)."""
    from orthofric.solver import options_help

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
