"""Table 2 of the paper: maxima of the displacements for the four friction models.

    .venv/bin/python studies/table2.py --level 2 --out output/table2

The paper's load and units are lost (docs/DESIGN.md §1). Zero-gap contact with Coulomb friction
is positively homogeneous in the load, so we calibrate the traction p so that case (a) gives
max(u3) = 3.64374 mm, as in Table 2, then run cases (b), (c), (d) at that p. The table prints
max(u1), max(u2), max(u3), max|u| (mm) beside the paper's, and the load-independent ratios
(case / case (a), and max(u1)/max(u3), max(u2)/max(u3)) beside the paper's ratios.

Writes ``table2.txt``, ``table2.json``, ``table2.csv``; exit code 2 if a run did not converge
(its rows are then marked NOT CONVERGED).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from orthofric.cli import add_solver_help, print_solver_help

QUANTITIES = ("max_u1", "max_u2", "max_u3", "max_norm_u")
"""Table 2's columns (the paper's names); our summaries hold them in mm as ``<name>_mm``."""
TARGET_U3 = 3.64374  # mm, Table 2 case (a)


def main(argv: list[str] | None = None) -> int:
    parser = add_solver_help(argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], add_help=False))
    parser.add_argument("--level", type=int, default=2, choices=(1, 2, 3, 4))
    parser.add_argument("--config", default="A")
    parser.add_argument("--constraints", default="ellipse", choices=("ellipse", "circle"))
    parser.add_argument("--variant", default="exact", choices=("exact", "inexact"))
    parser.add_argument("--rtol", type=float, default=1e-4)
    parser.add_argument("--stopping", default="error", choices=("error", "paper"),
                        help="what --rtol means: the target error in u (error) or the paper's "
                             "KKT test relative to ||d|| (paper) (default error)")
    parser.add_argument("--out", default="output/table2")
    args, petsc_args = parser.parse_known_args(sys.argv[1:] if argv is None else argv)
    import petsc4py

    petsc4py.init([sys.argv[0], *petsc_args])
    print_solver_help(petsc_args)
    from mpi4py import MPI

    from orthofric.benchmarks.two_beams.cases import DEFAULT_P
    from orthofric.benchmarks.two_beams.study import build_scene, run_case
    from orthofric.io.summary import write_summary
    from orthofric.io.tables import format_comparison, paper_table2
    from orthofric.post import run_summary

    comm = MPI.COMM_WORLD
    say = print if comm.rank == 0 else (lambda *a, **k: None)
    paper = paper_table2()
    out = Path(args.out)

    # 1. calibrate p on case (a) (linear in p: frictionless, zero gap)
    probe = build_scene(args.level, args.config, DEFAULT_P, comm=comm)
    run = run_case(probe, "a", args.constraints, args.variant, args.rtol, monitor=False,
                           stopping=args.stopping)
    s = run_summary(run, run.dual.recover(run.lam), probe.setup_time, run.result.wall_time,
                    **probe.summary_entries)
    if not s["converged"]:
        say(f"[table2] calibration run (case a) did NOT converge: {s['reason']}")
        return 2
    p_cal = DEFAULT_P * TARGET_U3 / s["max_u3_mm"]
    say(f"[table2] level {args.level}, config {args.config}: calibrated p = {p_cal:.6e} Pa "
        f"(case a at p = {DEFAULT_P:g} Pa gave max u3 = {s['max_u3_mm']:.6e} mm)")

    # 2. all four cases at the calibrated load (factorisations shared with the probe)
    scene = build_scene(args.level, args.config, p_cal, comm=comm)
    results, ok = {}, True
    for case in "abcd":
        run = run_case(scene, case, args.constraints, args.variant, args.rtol, monitor=False,
                           stopping=args.stopping)
        results[case] = run_summary(run, run.dual.recover(run.lam), scene.setup_time,
                                    run.result.wall_time, **scene.summary_entries)
        run.dual.destroy()
        ok &= results[case]["converged"]
        say(f"[table2] case {case}: {results[case]['reason']}, "
            f"{results[case]['fixed_point_steps']} steps, "
            f"{results[case]['hessian_multiplications']} F-mults")

    rows = []
    for case in "abcd":
        r = results[case]
        tag = "" if r["converged"] else "  NOT CONVERGED"
        for q in QUANTITIES:
            rows.append((f"case ({case}){tag}", q + " [mm]", f"{r[q + '_mm']:.5f}",
                         f"{paper[case][q]:.5f}"))
    for case in "bcd":
        for q in QUANTITIES:
            ours = results[case][q + "_mm"] / results["a"][q + "_mm"]
            theirs = paper[case][q] / paper["a"][q]
            rows.append((f"case ({case})/(a)", q, f"{ours:.4f}", f"{theirs:.4f}"))
    for case in "abcd":
        for q in ("max_u1", "max_u2"):
            ours = results[case][q + "_mm"] / results[case]["max_u3_mm"]
            theirs = paper[case][q] / paper[case]["max_u3"]
            rows.append((f"case ({case})", f"{q}/max_u3", f"{ours:.4f}", f"{theirs:.4f}"))
    headers = ("case", "quantity", "orthofric", "paper")
    text = format_comparison(rows, headers)
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        print(text)
        note = (f"level {args.level}, config {args.config}, constraints {args.constraints}, "
                f"variant {args.variant}, calibrated p = {p_cal:.6e} Pa\n")
        (out / "table2.txt").write_text(note + text + "\n")
        with open(out / "table2.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(headers)
            w.writerows(rows)
        print(f"[table2] wrote {out}/table2.txt, table2.csv, table2.json")
    write_summary(out / "table2.json", dict(level=args.level, config=args.config,
                                            calibrated_p=p_cal, converged=ok, runs=results),
                  comm=comm)
    return 0 if ok else 2


if __name__ == "__main__":
    sys.exit(main())
