"""A user's own mesh at scale (issue 20 item 4): examples/punch refined to 0.2M-1M primal
dofs and the two beams as two gmsh volumes cut by SCOTCH (the general path), on 1 and 2
ranks, beside the lattice path of the two beams at the same levels, in one run. Not a test.

Each run is ``orthofric run`` in a process of its own (``orthofric.benchmarks.refined``), so
its peak memory per rank is its own. The accuracy: on one rank, the relative error
‖u − u*‖/‖u*‖ of the nodal displacements (u.pvd) against a tight run (``--tight-rtol``) of
the same problem file, where the problem has at most ``--tight-max-dofs`` primal dofs; every
other run gives the relative difference of its max|u| to the one-rank run.

    .venv/bin/python studies/benchmark_general.py --out output/benchmarks/general
    .venv/bin/python studies/benchmark_general.py --punch-n 12 --levels 2 --ranks 1
    .venv/bin/python studies/benchmark_general.py --kplus sparse auto --ranks 1
    .venv/bin/python studies/benchmark_general.py --punch-n --levels 2 4 --partitions scotch boxes

``--kplus``: each general run once per solver.kplus, one after the other in the same run
(the machine's load then weighs on both alike).

writes ``general.json`` and ``general.md`` (the table) in the output folder.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from orthofric.benchmarks.refined import (
    ROOT,
    general_two_beams,
    refined_punch,
    run_problem,
    run_process,
    with_solver,
)
from orthofric.io.fields import read_grid


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--punch-n", type=int, nargs="*", default=[12, 18, 22],
                        help="punch refinements h = 0.2/n (default 12 18 22: ~0.2M, 0.55M, 1M)")
    parser.add_argument("--levels", type=int, nargs="*", default=[2, 4],
                        help="two-beam levels through the general path (default 2 4)")
    parser.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--law", choices=("problem", "frictionless"), default="problem",
                        help="the problem files' law (Coulomb) or frictionless")
    parser.add_argument("--tight-rtol", type=float, default=1e-8)
    parser.add_argument("--tight-max-dofs", type=int, default=250_000)
    parser.add_argument("--kplus", nargs="+", default=["auto"],
                        choices=["auto", "dense", "sparse", "schur"],
                        help="solver.kplus of each general run, one after the other in the "
                        "same run (e.g. sparse auto: before and after the S of \"schur\")")
    parser.add_argument("--partitions", nargs="+", default=["scotch"],
                        choices=["scotch", "boxes"],
                        help="how the gmsh two beams are cut: SCOTCH, and/or boxes of the "
                        "lattice's cubes (subdomains = [2k, k, k]; translates share one K⁺)")
    parser.add_argument("--no-lattice", action="store_true",
                        help="leave out the lattice rows of the two beams")
    parser.add_argument("--timeout", type=float, default=3600.0, help="per run, s")
    parser.add_argument("--out", default="output/benchmarks/general")
    return parser.parse_args(argv)


def _displacement(summary: str) -> np.ndarray:
    return np.asarray(read_grid(Path(summary).parent / "u.pvd").point_data["displacement"])


def _lattice(level: int, ranks: int, out: Path, law: str) -> dict:
    """The lattice path of the same problem: studies/two_beams.py, configuration B
    (examples/two_beams/problem.toml's), Example 4 (case d) or, frictionless, Example 1
    (case a), TFETI's Dirichlet rows."""
    proc, wall = run_process([str(ROOT / "studies" / "two_beams.py"), "--level", str(level),
                              "--case", "a" if law == "frictionless" else "d", "--config", "B",
                              "--no-pictures", "--out", str(out)], ranks)
    if proc.returncode != 0:
        raise RuntimeError(f"two_beams.py level {level}: {proc.stderr[-2000:]}")
    s = json.loads((out / "summary.json").read_text())
    return dict(primal_dofs=s["primal_dofs"], dual_dofs=s["dual_dofs"],
                subdomains=s["subdomains"], ranks=ranks, setup_s=s.get("setup_time_s"),
                solve_s=s["solve_time_s"], wall_s=wall,
                f_applications=s["hessian_multiplications"],
                peak_gb=max(s["peak_memory_per_rank_gb"]), max_u_mm=s["max_norm_u_mm"],
                converged=s["converged"], reason=s["reason"])


def _ms_per_f(rec: dict) -> float:
    """Solve time per F application (ms): F and the iteration's own work together."""
    return 1e3 * rec["solve_s"] / max(rec["f_applications"], 1)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # (name, problem file, the level whose lattice runs after it, or None)
    problems = [(f"punch n={n}", refined_punch(out / f"punch_n{n}", n)[0], None)
                for n in args.punch_n]
    label = {"scotch": "SCOTCH", "boxes": "boxes"}
    problems += [(f"two beams L{k} (gmsh, {label[part]})",
                  general_two_beams(out / (f"beams_L{k}" + ("" if part == "scotch"
                                                            else "_boxes")), k, part),
                  k if part == args.partitions[-1] else None)
                 for k in args.levels for part in args.partitions]
    rows = []
    for name, problem, level in problems:
        first = None
        tight = None
        for kplus in args.kplus:
            default = with_solver(problem, f"default_{kplus}", args.law, kplus=kplus)
            for ranks in args.ranks:
                tag = f"{problem.parent.name}_{kplus}_{ranks}r"
                rec = run_problem(default, out / tag, ranks, args.timeout)
                rec.update(problem=name, path=f"general, kplus {kplus}",
                           load=os.getloadavg()[0])
                if first is None:
                    first = rec
                if ranks == 1 and rec["primal_dofs"] <= args.tight_max_dofs:
                    if tight is None:
                        tight = run_problem(with_solver(problem, "tight", args.law,
                                                        args.tight_rtol),
                                            out / f"{problem.parent.name}_tight", 1,
                                            args.timeout)
                    u, ref = _displacement(rec["summary"]), _displacement(tight["summary"])
                    rec["error_vs_tight"] = float(np.linalg.norm(u - ref)
                                                  / np.linalg.norm(ref))
                    rec["tight_f_applications"] = tight["f_applications"]
                rec["max_u_vs_1rank"] = (abs(rec["max_u_mm"] - first["max_u_mm"])
                                         / first["max_u_mm"])
                rows.append(rec)
                print(f"{name}, kplus {kplus}, {ranks} rank(s): {rec['primal_dofs']:,} dofs, "
                      f"{rec['subdomains']} subdomains, set-up {rec['setup_s']:.1f} s, solve "
                      f"{rec['solve_s']:.1f} s, {rec['f_applications']} F, "
                      f"{_ms_per_f(rec):.1f} ms per F, peak {rec['peak_gb']:.2f} GB/rank, "
                      f"error {rec.get('error_vs_tight', '-')}", flush=True)
        if level is not None and not args.no_lattice:
            for ranks in args.ranks:
                rec = _lattice(level, ranks, out / f"lattice_L{level}_{ranks}r", args.law)
                rec.update(problem=f"two beams L{level} (lattice)", path="lattice",
                           load=os.getloadavg()[0],
                           max_u_vs_1rank=abs(rec["max_u_mm"] - first["max_u_mm"])
                           / first["max_u_mm"])
                rows.append(rec)
                print(f"  lattice, {ranks} rank(s): solve {rec['solve_s']:.1f} s, "
                      f"{rec['f_applications']} F, {_ms_per_f(rec):.1f} ms per F, peak "
                      f"{rec['peak_gb']:.2f} GB/rank", flush=True)
    meta = dict(date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), machine=os.uname()[1],
                cores=os.cpu_count(), law=args.law, tight_rtol=args.tight_rtol,
                command=" ".join(["studies/benchmark_general.py"]
                                 + (sys.argv[1:] if argv is None else argv)))
    (out / "general.json").write_text(json.dumps(dict(meta=meta, runs=rows), indent=1))
    lines = ["| problem | path | ranks | primal dofs | subdomains | dual dofs | set-up s | "
             "solve s | wall s | F mults | ms per F | peak GB/rank | error vs tight | "
             "max\\|u\\| vs first | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        err = f"{r['error_vs_tight']:.1e}" if "error_vs_tight" in r else "-"
        setup = f"{r['setup_s']:.1f}" if r.get("setup_s") is not None else "-"
        f = str(r["f_applications"]) + ("" if r["converged"] else " (not conv.)")
        lines.append(f"| {r['problem']} | {r['path']} | {r['ranks']} | {r['primal_dofs']:,} | "
                     f"{r['subdomains']} | {r['dual_dofs']:,} | {setup} | {r['solve_s']:.1f} | "
                     f"{r['wall_s']:.1f} | {f} | {_ms_per_f(r):.1f} | {r['peak_gb']:.2f} | "
                     f"{err} | {r['max_u_vs_1rank']:.1e} | {r['load']:.1f} |")
    (out / "general.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
