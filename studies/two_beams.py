"""One run of the two-beam benchmark (the paper's Examples 1-4) with orthotropic Coulomb friction.

    .venv/bin/python studies/two_beams.py --level 1 --case d --out output/example4
    mpirun -n 2 .venv/bin/python studies/two_beams.py --level 2 --case b --out output/b2

Reads top to bottom: parameters, discretisation (gmsh + dolfinx + TFETI), the dual, the
friction solve (successive approximations of the slip bound, KPRGP inside SMALSE-M), then
output: ``summary.json``, u and the contact fields as XDMF (ParaView) and VTK .pvd (pyvista),
and PNG pictures. Options that start with ``-qps_`` (or any other single-dash PETSc option) go
to the PETSc options database, e.g. ``-qps_monitor`` or ``-qps_rtol 1e-6`` (listed below).

Exit code 0 when the run converged, 2 when it did not (its summary then says why, with
``converged: false``, and no pictures or XDMF are written, stale ones are removed), 1 when an
input is refused (one line on stderr naming the parameter; ``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import math
import sys

from orthofric.benchmarks.two_beams.cases import (
    CONFIGURATIONS,
    DEFAULT_CONFIGURATION,
    DEFAULT_P,
    FRICTION_CASES,
    STRUCTURED_LEVELS,
)
from orthofric.cli import (
    EXIT_BAD_INPUT,
    EXIT_NOT_CONVERGED,
    add_solver_help,
    print_solver_help,
    split_petsc,
)
from orthofric.cli import Parser as _Parser


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    """Split our options from the PETSc ones (single dash), parse and check ours."""
    parser = add_solver_help(_Parser(prog="two_beams.py", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     add_help=False))
    parser.add_argument("--level", type=int, default=1, choices=STRUCTURED_LEVELS,
                        help="decomposition level k: 2k x k x k cubes per body (default 1)")
    parser.add_argument("--case", default="d", choices=sorted(FRICTION_CASES),
                        help="friction case: a frictionless, b isotropic, c/d orthotropic "
                             "(default d, Example 4)")
    parser.add_argument("--constraints", default="ellipse", choices=("ellipse", "circle"),
                        help="orthotropic cases: exact ellipses, or circles after the "
                             "transformation of Remark 2.1 (default ellipse)")
    parser.add_argument("--config", default=DEFAULT_CONFIGURATION, choices=sorted(CONFIGURATIONS),
                        help=f"clamping and load configuration (default {DEFAULT_CONFIGURATION})")
    parser.add_argument("--load", type=float, default=DEFAULT_P, metavar="P",
                        help="traction magnitude p > 0 in Pa on the loaded face "
                             f"(default {DEFAULT_P:g})")
    parser.add_argument("--variant", default="exact", choices=("exact", "inexact"),
                        help="Coulomb fixed point: each Tresca problem solved to tolerance "
                             "(exact) or one SMALSE-M outer iteration per step (inexact, the "
                             "paper's one loop) (default exact)")
    parser.add_argument("--rtol", type=float, default=1e-4,
                        help="tolerance in (0, 1) (default 1e-4). With --stopping error: the "
                             "target relative error in u, max over nodes of |u - u*| / max|u*| "
                             "(calibrated: measured errors are at most 10 rtol); with "
                             "--stopping paper: the paper's KKT test relative to ||d||")
    parser.add_argument("--stopping", default="error", choices=("error", "paper"),
                        help="what --rtol means: error (default; KKT tests relative to "
                             "||P b~||, the load that determines u) or paper (relative to "
                             "||d||, as in Table 1; up to 3%% error at 1e-4)")
    parser.add_argument("--precision", default="auto", choices=("auto", "double", "mixed"),
                        help="how F applies its dense blocks S: auto (mixed where the cost "
                             "model says S dominates F: level 3 on), double (float64) or mixed "
                             "(float32 S for the search directions, the gradient and the "
                             "stopping test by the float64 F; -qps_smalsem_refresh)")
    parser.add_argument("--drop-clamped-pairs", action="store_true",
                        help="drop contact pairs whose two nodes are both clamped (Table 1 "
                             "keeps them)")
    parser.add_argument("--no-pictures", action="store_true", help="skip the PNG pictures")
    parser.add_argument("--zoom", type=float, nargs=4, metavar=("XMIN", "XMAX", "YMIN", "YMAX"),
                        help="window of the friction-ellipse picture contact_zone.png, in m "
                             "(default: the whole contact face)")
    parser.add_argument("--out", default="output/two_beams", help="output folder")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of a refused input")
    rest, petsc = split_petsc(argv)
    args = parser.parse_args(rest)
    if not (math.isfinite(args.load) and args.load > 0):
        parser.error(f"argument --load: expected a positive finite traction in Pa, "
                     f"got {args.load!r}")
    if args.zoom is not None and not (all(map(math.isfinite, args.zoom))
                                      and args.zoom[0] < args.zoom[1]
                                      and args.zoom[2] < args.zoom[3]):
        parser.error(f"argument --zoom: expected XMIN < XMAX and YMIN < YMAX in m, "
                     f"got {args.zoom}")
    if not (math.isfinite(args.rtol) and 0 < args.rtol < 1):
        parser.error(f"argument --rtol: expected a tolerance in (0, 1), got {args.rtol!r}")
    return args, petsc


def main(argv: list[str] | None = None) -> int:
    args, petsc_args = parse_args(sys.argv[1:] if argv is None else argv)
    import petsc4py

    petsc4py.init([sys.argv[0], *petsc_args])
    print_solver_help(petsc_args)
    from orthofric.benchmarks.two_beams.study import run_two_beams

    try:
        summary = run_two_beams(
            level=args.level,
            case=args.case,
            constraints=args.constraints,
            config=args.config,
            load_p=args.load,
            variant=args.variant,
            rtol=args.rtol,
            stopping=args.stopping,
            drop_clamped_pairs=args.drop_clamped_pairs,
            pictures=not args.no_pictures,
            out=args.out,
            zoom=None if args.zoom is None else tuple(args.zoom),
            precision=args.precision,
        )
    except ValueError as exc:  # refused input found later, e.g. a -qps_* option out of range
        if args.debug:
            raise
        from mpi4py import MPI

        if MPI.COMM_WORLD.rank == 0:
            print(f"two_beams.py: error: {exc} (--debug shows the traceback)", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0 if summary["converged"] else EXIT_NOT_CONVERGED


if __name__ == "__main__":
    sys.exit(main())
