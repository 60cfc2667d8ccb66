"""One run of the two-beam benchmark (the paper's Examples 1-4) with orthotropic Coulomb friction.

    .venv/bin/python studies/two_beams.py --level 1 --case d --out output/example4
    mpirun -n 2 .venv/bin/python studies/two_beams.py --level 2 --case b --out output/b2

Reads top to bottom: parameters, discretisation (gmsh + dolfinx + TFETI), the dual, the
friction solve (successive approximations of the slip bound, KPRGP inside SMALSE-M), then
output: ``summary.json``, XDMF of u and of the contact stresses, and PNG pictures. Options that
start with ``-qps_`` (or any other single-dash PETSc option) go to the PETSc options database,
e.g. ``-qps_monitor`` or ``-qps_rtol 1e-6``.

Exit code 0 when the run converged, 2 when it did not (its summary then says why, with
``converged: false``, and no pictures or XDMF are written).
"""

from __future__ import annotations

import argparse
import sys

from orthofric.problem import CONFIGURATIONS, DEFAULT_CONFIGURATION, DEFAULT_P, FRICTION_CASES


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    """Split our options from the PETSc ones (single dash) and parse ours."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--level", type=int, default=1, choices=(1, 2, 3, 4),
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
                        help=f"traction magnitude p in Pa on the loaded face (default {DEFAULT_P:g})")
    parser.add_argument("--variant", default="exact", choices=("exact", "inexact"),
                        help="Coulomb fixed point: each Tresca problem solved to tolerance "
                             "(exact) or one SMALSE-M outer iteration per step (inexact, the "
                             "paper's one loop) (default exact)")
    parser.add_argument("--rtol", type=float, default=1e-4,
                        help="final relative stopping tolerance (default 1e-4, as in the paper)")
    parser.add_argument("--drop-clamped-pairs", action="store_true",
                        help="drop contact pairs whose two nodes are both clamped (Table 1 "
                             "keeps them)")
    parser.add_argument("--no-pictures", action="store_true", help="skip the PNG pictures")
    parser.add_argument("--out", default="output/two_beams", help="output folder")
    ours = [a for a in argv if not (a.startswith("-") and not a.startswith("--"))]
    # PETSc options and their values: everything from the first single-dash option on that is
    # not one of ours.
    petsc: list[str] = []
    rest: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a.startswith("-") and not a.startswith("--"):
            petsc.append(a)
            if i + 1 < len(argv) and not argv[i + 1].startswith("-"):
                petsc.append(argv[i + 1])
                i += 1
        else:
            rest.append(a)
        i += 1
    del ours
    return parser.parse_args(rest), petsc


def main(argv: list[str] | None = None) -> int:
    args, petsc_args = parse_args(sys.argv[1:] if argv is None else argv)
    import petsc4py

    petsc4py.init([sys.argv[0], *petsc_args])
    from orthofric.study import run_two_beams

    summary = run_two_beams(
        level=args.level,
        case=args.case,
        constraints=args.constraints,
        config=args.config,
        load_p=args.load,
        variant=args.variant,
        rtol=args.rtol,
        drop_clamped_pairs=args.drop_clamped_pairs,
        pictures=not args.no_pictures,
        out=args.out,
    )
    return 0 if summary["converged"] else 2


if __name__ == "__main__":
    sys.exit(main())
