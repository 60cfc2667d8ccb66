"""Work-precision of float32 Schur blocks (issue 11 item 4, issue 21 item 3): F with its dense
S = (K⁺)_ΓΓ in float64 (``double``, the default before), in float32 throughout (``single``,
the experiment whose KKT test meets a float32 floor) and in mixed precision (``mixed``: float32
S for SMALSE-M's search directions, the gradient and the KKT test by the float64 F), in one
run on the same machine.

For each level and example: a tight float64 reference (rtol 1e-8), then the solve at
``--rtol`` (stopping "error") in each precision, ``--repeat`` times in turn (double, single,
mixed, double, ...: on a loaded machine each precision meets the same load; the fastest
time is kept); the error measures of issue 9 (``post.displacement_errors``: err_u and the worst
max|u_i|) against the reference, the F applications (with float32 S / float64 S), the gradient
replacements, the time of the dense part of one F application in each precision, the
solve's wall time and the bytes of the float32 copies of S. Writes
``<out>/schur_precision.json`` and prints a markdown table (BENCHMARKS.md). Not a test.

    .venv/bin/python studies/benchmark_schur_precision.py --levels 1 2 4 --examples 4 \
        --out output/benchmarks/schur
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

EXAMPLES = {1: "a", 2: "b", 3: "c", 4: "d"}
PRECISIONS = ("double", "single", "mixed")


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--examples", type=int, nargs="+", default=[1, 2, 3, 4],
                        choices=sorted(EXAMPLES))
    parser.add_argument("--config", default="A", choices=["A", "B"])
    parser.add_argument("--precisions", nargs="+", default=list(PRECISIONS),
                        choices=PRECISIONS,
                        help="single at level 4 runs to the iteration limit (~4,000 F)")
    parser.add_argument("--rtol", type=float, default=1e-4, help="the tolerance compared")
    parser.add_argument("--ref-rtol", type=float, default=1e-8, help="the reference's")
    parser.add_argument("--repeat", type=int, default=1,
                        help="solves per precision, in turn; the fastest is reported")
    parser.add_argument("--out", default="output/benchmarks/schur")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f"argument --repeat: expected at least 1, got {args.repeat}")
    return args


def solve(scene, case: str, rtol: float, precision: str) -> dict:
    """One solve with F in the given precision: u (replicated), counts and F timings."""
    from orthofric.benchmarks.two_beams.cases import get_friction_case
    from orthofric.feti.dual import DualProblem
    from orthofric.friction.solve import solve_dual

    fc = get_friction_case(case)
    dual = DualProblem(scene.solvers, scene.rows_of(fc))
    t0 = time.perf_counter()
    run = solve_dual(dual, fc, rtol=rtol, monitor=False, precision=precision)
    wall = time.perf_counter() - t0
    u = dual.recover(run.lam)
    sh, report = dual._shell, dual.precision_report()
    n_single, n_double = sh.count_single, sh.count - sh.count_single
    out = dict(u=u, converged=bool(run.result.converged), reason=run.result.reason,
               f_mults=run.result.hessian_multiplications, f_single=report["f_single"],
               f_double=report["f_double"], replacements=run.result.replacements,
               solve_s=wall, single_s_mb=report["single_s_bytes"] / 1e6,
               dense_ms_double=1e3 * (sh.time["dense"] - sh.dense_single) / max(n_double, 1),
               dense_ms_single=1e3 * sh.dense_single / max(n_single, 1),
               f_ms=1e3 * sum(sh.time.values()) / max(sh.count, 1))
    run.lam.destroy()
    dual.destroy()
    return out


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    from orthofric.benchmarks.two_beams.study import build_scene
    from orthofric.post import displacement_errors

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    for level in args.levels:
        scene = build_scene(level, args.config)
        for ex in args.examples:
            case = EXAMPLES[ex]
            ref = solve(scene, case, args.ref_rtol, "double")
            row = dict(level=level, example=ex, config=args.config, rtol=args.rtol,
                       ref_rtol=args.ref_rtol, ref_converged=ref["converged"],
                       ref_f_mults=ref["f_mults"], load=[os.getloadavg()[0]])
            for _ in range(args.repeat):
                for precision in args.precisions:
                    r = solve(scene, case, args.rtol, precision)
                    err_u, err_max = displacement_errors(r.pop("u"), ref["u"])
                    r.update(err_u=err_u, err_max_ui=err_max)
                    best = row.get(precision)
                    if best is None or r["solve_s"] < best["solve_s"]:
                        row[precision] = r
                    row["load"].append(os.getloadavg()[0])
            rows.append(row)
            print(" | ".join(f"level {level} Ex {ex} {p}: err_u {row[p]['err_u']:.2e}, F "
                             f"{row[p]['f_mults']}, dense {row[p]['dense_ms_double']:.1f}/"
                             f"{row[p]['dense_ms_single']:.1f} ms, {row[p]['solve_s']:.1f} s"
                             for p in args.precisions), flush=True)
            (out / "schur_precision.json").write_text(json.dumps(dict(
                machine=os.uname().nodename, started=started, repeat=args.repeat,
                rows=rows), indent=1))
    print(markdown(rows, args.precisions))
    return 0


def markdown(rows: list[dict], precisions: tuple[str, ...] = PRECISIONS) -> str:
    """The table of BENCHMARKS.md: one line per level, example and precision."""
    lines = ["| level | Ex | precision | converged | err_u | worst max\\|u_i\\| | F mults "
             "(all F incl. set-up: float32 S / float64 S) | replacements | dense part of F, "
             "ms (float64 / float32 S) | solve s | float32 S MB |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for p in precisions:
            d = r[p]
            dense = " / ".join(f"{d[k]:.1f}" if n else "-" for k, n in (
                ("dense_ms_double", d["f_double"]), ("dense_ms_single", d["f_single"])))
            lines.append(
                f"| {r['level']} | {r['example']} | {p} | {'yes' if d['converged'] else 'no'} "
                f"| {d['err_u']:.1e} | {d['err_max_ui']:.1e} | {d['f_mults']:,} "
                f"({d['f_single']:,} / {d['f_double']:,}) | {d['replacements']} | {dense} | "
                f"{d['solve_s']:.1f} | {d['single_s_mb']:.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
