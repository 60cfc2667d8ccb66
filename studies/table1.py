"""Table 1 of the paper: every example at the levels asked, ours beside the paper's.

    .venv/bin/python studies/table1.py --levels 1 2 --out output/table1

Rows: Example 1 (frictionless), Example 2 (isotropic, circles), Examples 3 and 4 (orthotropic)
with circular (Remark 2.1) and with ellipsoidal constraints. For each: bound constraints
(active), cone constraints (active), outer iterations, Hessian multiplications. Writes
``table1.txt``, ``table1.json`` and ``table1.csv``; a run that did not converge is marked
``NOT CONVERGED`` in every file and makes the exit code 2.

Our "outer iterations" are SMALSE-M outer iterations summed over the fixed-point steps (the
paper's one-loop variant, ``--variant inexact``, counts them as the paper does); Hessian
multiplications are applications of F in the solve (the norm estimate of the set-up is reported
separately in the JSON).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from orthofric.cli import add_solver_help, print_solver_help

EXAMPLES = (
    # (label, example number in table1.csv, case, constraints)
    ("Example 1 (frictionless)", "1", "a", "ellipse"),
    ("Example 2 (isotropic)", "2", "b", "circle"),
    ("Example 3, circular", "3", "c", "circle"),
    ("Example 3, ellipsoidal", "3", "c", "ellipse"),
    ("Example 4, circular", "4", "d", "circle"),
    ("Example 4, ellipsoidal", "4", "d", "ellipse"),
)


def main(argv: list[str] | None = None) -> int:
    parser = add_solver_help(argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], add_help=False))
    parser.add_argument("--levels", type=int, nargs="+", default=[1, 2], choices=(1, 2, 3, 4))
    parser.add_argument("--config", default="A")
    parser.add_argument("--variant", default="inexact", choices=("exact", "inexact"),
                        help="Coulomb variant (default inexact, the paper's one loop)")
    parser.add_argument("--rtol", type=float, default=1e-4)
    parser.add_argument("--stopping", default="paper", choices=("error", "paper"),
                        help="what --rtol means: the target error in u (error) or the paper's "
                             "KKT test relative to ||d|| (paper) (default paper)")
    parser.add_argument("--out", default="output/table1")
    args, petsc_args = parser.parse_known_args(sys.argv[1:] if argv is None else argv)
    import petsc4py

    # like for like with the paper: with its stopping test also its KPRGP iteration, the flat
    # face and the std expansion (the curved face, the default elsewhere, raises the one-loop
    # counts: level 1 Example 4 79 -> 90); options given on the command line come later and win
    pinned = (["-qps_kprgp_face", "flat", "-qps_kprgp_expansion", "std"]
              if args.stopping == "paper" else [])
    petsc4py.init([sys.argv[0], *pinned, *petsc_args])
    print_solver_help(petsc_args)
    from mpi4py import MPI

    from orthofric.benchmarks.two_beams.study import build_scene, run_case
    from orthofric.io.summary import write_summary
    from orthofric.io.tables import format_comparison, paper_table1
    from orthofric.post import run_summary

    comm = MPI.COMM_WORLD
    paper = paper_table1()
    out = Path(args.out)
    records, rows, ok = [], [], True
    for level in args.levels:
        scene = build_scene(level, args.config, comm=comm)
        col = level - 1
        size_at = len(rows)
        for label, ex, case, constraints in EXAMPLES:
            run = run_case(scene, case, constraints, args.variant, args.rtol, monitor=False,
                           stopping=args.stopping)
            s = run_summary(run, run.dual.recover(run.lam), scene.setup_time,
                            run.result.wall_time, **scene.summary_entries)
            run.dual.destroy()
            records.append(dict(example=label, **s))
            ok &= s["converged"]
            if label.startswith("Example 2"):  # a frictional scene: the sizes of Table 1
                for q, key in (("subdomains", "subdomains"), ("primal_variables", "primal_dofs"),
                               ("dual_variables", "dual_dofs"),
                               ("equality_constraints", "equality_constraints")):
                    rows.insert(size_at, (f"k={level}", "all", q, s[key],
                                          paper[("all", "", q)][col]))
                    size_at += 1
            elif case == "a":
                rows.append((f"k={level}", label, "dual variables (no tangential rows)",
                             s["dual_dofs"], ""))
            ctag = "none" if case == "a" else ("circle" if constraints == "circle" else
                                               "ellipse")

            def ref(q, ex=ex, ctag=ctag, col=col):
                # sizes are listed once per table block (Examples 1 and 2) in table1.csv
                for key in ((ex, ctag, q), ("1", "none", q), ("2", "circle", q)):
                    if key in paper:
                        return paper[key][col]
                return ""

            tag = "" if s["converged"] else "  NOT CONVERGED: " + s["reason"]
            rows.append((f"k={level}", label, "bound constraints (active)",
                         f"{s['bound_constraints']} ({s['bound_active']})",
                         f"{ref('bound_constraints')} ({ref('bound_active')})"))
            if case != "a":
                rows.append((f"k={level}", label, "cone constraints (active)",
                             f"{s['cone_constraints']} ({s['cone_active']})",
                             f"{ref('cone_constraints')} ({ref('cone_active')})"))
                rows.append((f"k={level}", label, "  cones on the ellipse within 1e-4",
                             s["cone_near_active"], ""))
            rows.append((f"k={level}", label, "outer iterations", s["outer_iterations"],
                         ref("outer_iterations")))
            rows.append((f"k={level}", label, "Hessian multiplications" + tag,
                         s["hessian_multiplications"], ref("hessian_multiplications")))
            rows.append((f"k={level}", label, "  + ||F|| estimate in set-up",
                         s["hessian_multiplications_setup"], ""))
            if comm.rank == 0:
                print(f"[table1] k={level} {label}: {s['outer_iterations']} outer, "
                      f"{s['hessian_multiplications']} F-mults, {s['fixed_point_steps']} steps,"
                      f" {s['solve_time_s']:.1f} s, {s['reason']}", flush=True)
    headers = ("level", "example", "quantity", "orthofric", "paper")
    text = format_comparison(rows, headers)
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        print(text)
        (out / "table1.txt").write_text(text + "\n" + ("" if ok else "NOT CONVERGED rows above "
                                                       "are not valid results\n"))
        with open(out / "table1.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(headers)
            w.writerows(rows)
        print(f"[table1] wrote {out}/table1.txt, table1.csv, table1.json")
    write_summary(out / "table1.json", dict(variant=args.variant, config=args.config,
                                            stopping=args.stopping, rtol=args.rtol,
                                            converged=ok, runs=records), comm=comm)
    return 0 if ok else 2


if __name__ == "__main__":
    sys.exit(main())
