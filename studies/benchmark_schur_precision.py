"""Work-precision of float32 Schur blocks (issue 11, item 4): S = (K⁺)_ΓΓ stored in float32 and
applied by SGEMM against the float64 default, at the default tolerance, in one run.

For each level and example: a tight float64 reference (rtol 1e-8), then the default solve
(rtol 1e-4, stopping "error") with S in double and in single precision; the error measures of
issue 9 (``study.displacement_errors``: err_u and the worst max|u_i|) against the reference,
the F applications and the time of the dense part of one F application. Writes
``<out>/schur_precision.json`` and a markdown table (``--markdown``). Not a test.

    .venv/bin/python studies/benchmark_schur_precision.py --levels 1 2 4 \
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


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--examples", type=int, nargs="+", default=[1, 2, 3, 4],
                        choices=sorted(EXAMPLES))
    parser.add_argument("--config", default="A", choices=["A", "B"])
    parser.add_argument("--rtol", type=float, default=1e-4, help="the tolerance compared")
    parser.add_argument("--ref-rtol", type=float, default=1e-8, help="the reference's")
    parser.add_argument("--out", default="output/benchmarks/schur")
    return parser.parse_args(argv)


def solve(scene, case: str, rtol: float, precision: str) -> dict:
    """One solve with S in the given precision: u (replicated), counts and F timings."""
    from orthofric.benchmarks.two_beams.cases import get_friction_case
    from orthofric.feti.dual import DualProblem
    from orthofric.friction.solve import solve_dual

    fc = get_friction_case(case)
    dual = DualProblem(scene.solvers, scene.rows_of(fc))
    dual._shell.set_precision(precision)
    t0 = time.perf_counter()
    run = solve_dual(dual, fc, rtol=rtol, monitor=False)
    wall = time.perf_counter() - t0
    u = dual.recover(run.lam)
    shell = dual._shell
    out = dict(u=u, converged=bool(run.result.converged), reason=run.result.reason,
               f_mults=run.result.hessian_multiplications, solve_s=wall,
               dense_ms=1e3 * shell.time["dense"] / max(shell.count, 1),
               f_ms=1e3 * sum(shell.time.values()) / max(shell.count, 1))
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
    for level in args.levels:
        scene = build_scene(level, args.config)
        for ex in args.examples:
            case = EXAMPLES[ex]
            ref = solve(scene, case, args.ref_rtol, "double")
            row = dict(level=level, example=ex, config=args.config, rtol=args.rtol,
                       ref_rtol=args.ref_rtol, ref_converged=ref["converged"])
            for precision in ("double", "single"):
                r = solve(scene, case, args.rtol, precision)
                err_u, err_max = displacement_errors(r["u"], ref["u"])
                row[precision] = dict(err_u=err_u, err_max_ui=err_max, f_mults=r["f_mults"],
                                      converged=r["converged"], solve_s=r["solve_s"],
                                      dense_ms=r["dense_ms"], f_ms=r["f_ms"])
            rows.append(row)
            d, s = row["double"], row["single"]
            print(f"level {level} Ex {ex}: err_u double {d['err_u']:.2e} single "
                  f"{s['err_u']:.2e}; F mults {d['f_mults']} / {s['f_mults']}; dense part "
                  f"{d['dense_ms']:.1f} / {s['dense_ms']:.1f} ms", flush=True)
            (out / "schur_precision.json").write_text(json.dumps(dict(
                machine=os.uname().nodename, load=os.getloadavg(), rows=rows), indent=1))
    print(markdown(rows))
    return 0


def markdown(rows: list[dict]) -> str:
    """The table of BENCHMARKS.md."""
    lines = ["| level | Ex | err_u double | err_u single | worst max\\|u_i\\| double | single | "
             "F mults double | single | dense part of F, ms double | single |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        d, s = r["double"], r["single"]
        lines.append(f"| {r['level']} | {r['example']} | {d['err_u']:.1e} | {s['err_u']:.1e} | "
                     f"{d['err_max_ui']:.1e} | {s['err_max_ui']:.1e} | {d['f_mults']} | "
                     f"{s['f_mults']} | {d['dense_ms']:.1f} | {s['dense_ms']:.1f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
