"""K⁺ by dense S against the cost model's choice (issue 20 item 1) on refinements of
examples/punch, and the rates behind the cost model. Not a test.

Default: problem files made in a temporary folder from examples/punch/punch.geo with the mesh
size h = 0.2 / n (``--n``; n = 6, 10, 12 give ~25k, ~100k, ~200k primal dofs) and subdomains
raised with size (about ``--dofs-per-subdomain`` each, split between slab and punch by their
dofs), each run by ``orthofric run`` in its own process (so that the peak memory is the run's)
with ``solver.kplus = "dense"`` (the path before the cost model) and ``"auto"``, one after the
other. Writes ``<out>/benchmark_kplus.json`` and prints a table: dofs, subdomains, method,
set-up and solve time, F applications, peak memory per rank, max|u| and the difference of
max|u| between the two paths.

``--rates``: the GEMM and sparse-solve rates of ``orthofric.feti.kplus`` (``GEMM_RATE``,
``SOLVE_TIME``): the two beams' level-1 cube (S of n_Γ = 1806 against its CHOLMOD and MUMPS
factors) for m = 1..256 right-hand sides, best of 7; written to ``<out>/kplus_rates.json``.

    .venv/bin/python studies/benchmark_kplus.py --out output/benchmarks/kplus
    .venv/bin/python studies/benchmark_kplus.py --rates --out output/benchmarks/kplus
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from orthofric.benchmarks.refined import refined_punch, run_problem, with_solver


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, nargs="+", default=[6, 10, 12],
                        help="refinements: mesh size h = 0.2 / n")
    parser.add_argument("--methods", nargs="+", default=["dense", "auto"],
                        choices=["auto", "dense", "sparse", "schur"])
    parser.add_argument("--dofs-per-subdomain", type=int, default=5000)
    parser.add_argument("--rates", action="store_true", help="measure the cost model's rates")
    parser.add_argument("--out", default="output/benchmarks/kplus")
    return parser.parse_args(argv)


def load_average() -> float:
    """The 1-minute load average (the machine is shared)."""
    return os.getloadavg()[0]


def benchmark(args: argparse.Namespace) -> dict:
    out = Path(args.out)
    records = []
    with tempfile.TemporaryDirectory(prefix="benchmark_kplus_") as tmp:
        for n in args.n:
            problem, parts = refined_punch(Path(tmp) / f"n{n}", n, args.dofs_per_subdomain)
            for method in args.methods:
                load = load_average()
                rec = run_problem(with_solver(problem, f"problem_{method}", kplus=method),
                                  out / f"n{n}_{method}")
                rec.update(n=n, h=0.2 / n, method=method, parts=parts, load_before=load,
                           load_after=load_average())
                records.append(rec)
                print(f"n {n} {method}: {rec['primal_dofs']} dofs, set-up {rec['setup_s']:.1f} s, "
                      f"solve {rec['solve_s']:.1f} s, {rec['f_applications']} F, "
                      f"{rec['peak_gb']:.2f} GB", flush=True)
    return dict(date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), machine=os.uname()[1],
                cores=os.cpu_count(), note="2-core machine shared with other engineers; "
                "load_before/after: 1-minute load average", runs=records)


def table(result: dict) -> str:
    """The markdown table of ``benchmark``'s runs, with max|u|'s difference to the first
    method of the same n."""
    lines = ["| n | primal dofs | subdomains | kplus | dense/sparse/schur subdomains | set-up s | "
             "solve s | F mults | peak GB | max\\|u\\| mm | rel. diff | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    first: dict[int, float] = {}
    for r in result["runs"]:
        ref = first.setdefault(r["n"], r["max_u_mm"])
        k = r["kplus"]
        lines.append(
            f"| {r['n']} | {r['primal_dofs']:,} | {r['subdomains']} | {r['method']} | "
            f"{k['dense']['subdomains']}/{k['sparse']['subdomains']}/"
            f"{k.get('schur', {}).get('subdomains', 0)} | {r['setup_s']:.1f} | "
            f"{r['solve_s']:.1f} | {r['f_applications']} | {r['peak_gb']:.2f} | "
            f"{r['max_u_mm']:.6f} | {abs(r['max_u_mm'] - ref) / ref:.1e} | "
            f"{r['load_before']:.1f}-{r['load_after']:.1f} |")
    return "\n".join(lines)


def _best(f, repeat: int = 7) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


def rates() -> dict:
    """The GEMM rate and the sparse solve time per factor entry of the cost model, on the
    two beams' level-1 cube."""
    import numpy as np
    import scipy.linalg.blas

    from orthofric._blas import BLAS_THREADS
    from orthofric.benchmarks.two_beams.study import build_scene
    from orthofric.fem.elasticity import assemble_stiffness
    from orthofric.feti.kplus import _SparseCholesky, regularised

    scene = build_scene(1, "A")
    decomp = scene.solvers.decomp
    grp = decomp.groups[0]
    k = assemble_stiffness(decomp.cell_type, grp.points, grp.cells,
                           scene.model.loads.material(grp.body))
    a, _ = regularised(k, grp.kernel)
    n, dofs = a.shape[0], grp.surface_dofs
    rng = np.random.default_rng(0)
    out = dict(n_dofs=n, n_gamma=len(dofs), load_before=load_average(), solve={}, gemm={})
    for solver in ("cholmod", "mumps"):
        t0 = time.perf_counter()
        factor = _SparseCholesky(a, solver)
        rec = dict(factorise_s=time.perf_counter() - t0, entries=factor.entries, per_entry={})
        for m in (1, 2, 4, 8, 16, 32):
            b = np.zeros((n, m))
            b[dofs] = rng.standard_normal((len(dofs), m))
            rhs = b[:, 0] if m == 1 else b
            rec["per_entry"][m] = _best(lambda: factor.solve(rhs)) / m / factor.entries  # noqa: B023
        out["solve"][solver] = rec
    s = rng.standard_normal((len(dofs), len(dofs)))
    with BLAS_THREADS():
        for m in (1, 2, 4, 8, 16, 32, 64, 256):
            w, z = rng.standard_normal((m, len(dofs))), np.empty((m, len(dofs)))
            t = _best(lambda: np.matmul(w, s, out=z))  # noqa: B023
            out["gemm"][m] = 2.0 * m * len(dofs) ** 2 / t
        # "schur": the DSYMV of S (one row), and forming S on half of Γ by MUMPS's Schur
        # complement (partial factorisation, then the dense inverse)
        sym = np.asfortranarray(s + s.T)
        x = rng.standard_normal(len(dofs))
        out["symv"] = 2.0 * len(dofs) ** 2 / _best(
            lambda: scipy.linalg.blas.dsymv(1.0, sym, x, lower=1))
        half = np.sort(rng.choice(dofs, len(dofs) // 2, replace=False))
        t0 = time.perf_counter()
        schur = _SparseCholesky(a, "mumps", schur=half)
        out["schur_setup"] = dict(n_coupled=len(half), seconds=time.perf_counter() - t0,
                                  mumps_entries=schur.entries)
    out["load_after"] = load_average()
    return out


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.rates:
        result = rates()
        (out / "kplus_rates.json").write_text(json.dumps(result, indent=2))
        print("GEMM flop/s by m: " + ", ".join(f"{m}: {r:.3g}" for m, r in result["gemm"].items()))
        print(f"DSYMV flop/s: {result['symv']:.3g}; S on {result['schur_setup']['n_coupled']} "
              f"dofs formed in {result['schur_setup']['seconds']:.3f} s")
        for solver, rec in result["solve"].items():
            print(f"{solver}: factorised in {rec['factorise_s']:.3f} s, {rec['entries']} entries; "
                  "s per entry and column by m: "
                  + ", ".join(f"{m}: {t:.3g}" for m, t in rec["per_entry"].items()))
        return 0
    result = benchmark(args)
    (out / "benchmark_kplus.json").write_text(json.dumps(result, indent=2))
    print(table(result))
    print(f"wrote {out / 'benchmark_kplus.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
