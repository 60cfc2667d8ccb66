"""Where the Dirichlet conditions go: rows of B (TFETI, the paper) against eliminated from the
subdomains' K (``[solver] dirichlet``), on the same problems in one run.

For each problem and each choice: dual dofs, F applications, set-up and solve time at the
default tolerance, and the error reached, ‖u − u_ref‖/‖u_ref‖ at the nodes against a tight
run (rtol 1e-9, Dirichlet "K"; the tight "B" run, where it converges, is compared too, so
that both choices are seen to solve the same discrete problem). Problems: examples/punch,
examples/two_beams, examples/half_cylinder, and the Hertz slice (plane strain: u_y = 0 on
every node; plane stress) at several contact resolutions.

    .venv/bin/python studies/benchmark_dirichlet.py --out output/benchmark_dirichlet

writes ``dirichlet.json`` and ``dirichlet.md`` (the table) there. A run that reaches
``--max-it`` iterations is reported as not converged (the plane-strain slice with "B").
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import argparse
import dataclasses
import json
import platform
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from orthofric.benchmarks.hertz.mesh import HertzMesh
from orthofric.benchmarks.hertz.problem import hertz_problem
from orthofric.model.discretise import discretise
from orthofric.model.problem import Problem, problem_from_dict
from orthofric.run import solve_model

ROOT = Path(__file__).resolve().parents[1]
COMM = MPI.COMM_WORLD


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="output/benchmark_dirichlet", help="output folder")
    parser.add_argument("--hertz-n", type=int, nargs="*", default=[20, 40, 80],
                        help="elements across 2a of the Hertz slices (default 20 40 80)")
    parser.add_argument("--max-it", type=int, default=3000,
                        help="iteration limit of each run (default 3000)")
    parser.add_argument("--quick", action="store_true", help="the examples only")
    return parser.parse_args(argv)


def _example(name: str) -> Problem:
    path = ROOT / "examples" / name / "problem.toml"
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    return problem_from_dict(data, path.parent, name)


def _hertz(n: int, plane: str, out: Path) -> Problem:
    mesh = HertzMesh(n=n)
    path = out / f"hertz_n{n}.msh"
    if COMM.rank == 0:
        mesh.write(path)
    COMM.barrier()
    return dataclasses.replace(hertz_problem(path, mesh, plane, subdomains=(2, 4)),
                               name=f"hertz_plane_{plane}_n{n}")


def _solve(problem: Problem, dirichlet: str, rtol: float) -> dict:
    """One run: its figures and u at the nodes (sorted by node, on rank 0)."""
    problem = dataclasses.replace(problem, solver=dataclasses.replace(
        problem.solver, dirichlet=dirichlet, rtol=rtol))
    t0 = time.perf_counter()
    model = discretise(problem, COMM)
    t1 = time.perf_counter()
    run, u, setup = solve_model(model, COMM, monitor=False)
    wall = time.perf_counter() - t0
    nodes = np.concatenate(COMM.allgather(u.nodes[u.owned]))
    values = np.concatenate(COMM.allgather(u.values[u.owned]))
    counts = run.dual.counts
    return dict(dirichlet=dirichlet, rtol=rtol, converged=bool(run.result.converged),
                reason=str(run.result.reason), primal_dofs=counts["primal"],
                dual_dofs=counts["dual"], dirichlet_rows=counts["dirichlet"],
                coarse=counts["equality"],
                hessian_multiplications=int(run.result.hessian_multiplications),
                discretise_s=round(t1 - t0, 2), setup_s=round(setup, 2),
                solve_s=round(wall - (t1 - t0) - setup, 2), wall_s=round(wall, 2),
                u=values[np.argsort(nodes)])


def _error(u: np.ndarray, ref: np.ndarray) -> float:
    return float(np.linalg.norm(u - ref) / np.linalg.norm(ref))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    PETSc.Options()["qps_max_it"] = args.max_it
    problems = [_example(n) for n in ("punch", "two_beams", "half_cylinder")]
    if not args.quick:
        problems += [_hertz(n, plane, out) for plane in ("strain", "stress")
                     for n in args.hertz_n]
    rows = []
    for problem in problems:
        tight = {mode: _solve(problem, mode, 1e-9) for mode in ("K", "B")}
        ref = tight["K"]["u"]
        for mode in ("K", "B"):
            r = _solve(problem, mode, problem.solver.rtol)
            r.update(problem=problem.name, error=_error(r.pop("u"), ref),
                     tight_converged=tight[mode]["converged"],
                     tight_hessian_multiplications=tight[mode]["hessian_multiplications"],
                     tight_difference=_error(tight[mode]["u"], ref))
            rows.append(r)
            PETSc.Sys.Print(f"{problem.name:24s} {mode}: {r['dual_dofs']:6d} dual, "
                            f"{r['hessian_multiplications']:5d} F "
                            f"({'converged' if r['converged'] else 'NOT converged'}), set-up "
                            f"{r['setup_s']:6.2f} s, solve {r['solve_s']:7.2f} s, error "
                            f"{r['error']:.1e}; tight run {r['tight_hessian_multiplications']} "
                            f"F, {r['tight_difference']:.1e} from tight K", comm=COMM)
    if COMM.rank == 0:
        meta = dict(date=time.strftime("%Y-%m-%d %H:%M"), machine=platform.processor()
                    or platform.machine(), ranks=COMM.size, max_it=args.max_it,
                    command=" ".join(["studies/benchmark_dirichlet.py", *(argv or sys.argv[1:])]))
        (out / "dirichlet.json").write_text(json.dumps(dict(meta=meta, runs=rows), indent=1))
        lines = ["| problem | dirichlet | primal dofs | dual dofs | coarse | F mults | set-up s "
                 "| solve s | error vs tight | tight F | tight B-K |",
                 "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            f = str(r["hessian_multiplications"]) + ("" if r["converged"] else " (not conv.)")
            tf = str(r["tight_hessian_multiplications"]) + (
                "" if r["tight_converged"] else " (not conv.)")
            lines.append(f"| {r['problem']} | {r['dirichlet']} | {r['primal_dofs']:,} | "
                         f"{r['dual_dofs']:,} | {r['coarse']} | {f} | {r['setup_s']} | "
                         f"{r['solve_s']} | {r['error']:.1e} | {tf} | "
                         f"{r['tight_difference']:.1e} |")
        (out / "dirichlet.md").write_text("\n".join(lines) + "\n")
        print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
