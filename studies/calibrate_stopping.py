"""Calibration of the stopping tests: what error in u does ``--rtol`` give? (issue 9)

    .venv/bin/python studies/calibrate_stopping.py --levels 1 --out output/benchmarks/calibration
    .venv/bin/python studies/calibrate_stopping.py --levels 2 --rtols 1e-3 1e-4 1e-6

For each level, configuration (A, B), friction case (a-d), Coulomb variant (exact, inexact)
and stopping rule (``error``: the default, rtol is the target relative error in u; ``paper``:
the KKT test relative to ||d||), a sweep of rtol; each run is compared with a tight run of the
same discrete problem (the exact variant at ``--ref-rtol``, error stopping), cached as .npy in
``--out``. Errors, as the issue defines them:

- ``err_u`` = max over nodes ||u - u*|| / max ||u*||,
- ``err_max_ui`` = max over i of |max|u_i| - max|u*_i|| / max|u*_i| (each component's own
  scale, so the small u2 is the hardest),

beside the F applications (Table 1's unit) and the wall time of the solve. The claim to check:
with ``error`` stopping, err_u <= 10 rtol everywhere. ``--precisions double mixed`` runs each
solve also with F in mixed precision (``DualProblem.set_precision``; the reference stays
float64), the accuracy contract a default precision must keep. Serial (one rank).

Outputs in ``--out``: calibration.json, calibration.csv, calibration.png (err_u / rtol against
rtol, and err_u against F applications, one line per configuration/case/variant/stopping),
time_to_accuracy.md (F applications and wall time to reach err_u 1e-3, 1e-6, 1e-9).
``--markdown DIR/calibration.json ...`` prints that table for runs done before.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

from orthofric.cli import add_solver_help, print_solver_help

CASES = ("a", "b", "c", "d")


def reference(scene, case: str, rtol: float, out: Path) -> np.ndarray:
    """u of the tight run, float64 (cached in ``out``)."""
    from orthofric.benchmarks.two_beams.study import run_case

    path = out / f"ref_k{scene.level}_{scene.config.name}_{case}_{rtol:.0e}.npy"
    if path.exists():
        return np.load(path)
    t0 = time.perf_counter()
    run = run_case(scene, case, rtol=rtol, variant="exact", monitor=False,
                   precision="double")  # float64 F throughout, whatever "auto" would pick
    if not run.result.converged:
        raise RuntimeError(f"reference k{scene.level} {scene.config.name} {case}: "
                           f"{run.result.reason}")
    u = run.dual.recover(run.lam)
    np.save(path, u)
    print(f"  reference {scene.config.name}{case}: {run.result.hessian_multiplications} F mults,"
          f" {time.perf_counter() - t0:.1f} s", flush=True)
    return u


def series(r: dict) -> tuple:
    """The run series of a row: level, configuration, case, variant, stopping, precision
    used (rows written before the precision option are double; "auto" is what it chose)."""
    return (r["level"], r["config"], r["case"], r["variant"], r["stopping"],
            r.get("precision_used") or r.get("precision", "double"))


def plot(rows: list[dict], path: Path) -> None:
    """err_u / rtol against rtol, and err_u against F applications."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 7.5))
    keys = sorted({series(r) for r in rows})
    colours = plt.get_cmap("tab20").colors
    for n, key in enumerate(keys):
        sel = [r for r in rows if series(r) == key and r["converged"]]
        if not sel:
            continue
        label = "k{} {}{} {} {}{}".format(*key[:5], "" if key[5] == "double" else " mixed")
        style = {("error", "double"): "-", ("paper", "double"): ":", ("error", "mixed"): "--",
                 ("paper", "mixed"): "-."}[key[4], key[5]]
        rt = np.array([r["rtol"] for r in sel])
        eu = np.array([max(r["err_u"], 1e-16) for r in sel])
        marker = "o" if key[3] == "exact" else "s"
        colour = colours[(n // 2) % len(colours)]
        ax1.loglog(rt, eu / rt, style, marker=marker, ms=3, color=colour, label=label)
        ax2.loglog([r["hessian_multiplications"] for r in sel], eu, style, marker=marker, ms=3,
                   color=colour, label=label)
    ax1.axhline(10.0, color="k", lw=1.5, label="10 (the promise)")
    ax1.set(xlabel="rtol", ylabel="err_u / rtol",
            title="max‖u − u*‖ / max‖u*‖ per unit of rtol")
    ax2.set(xlabel="F applications", ylabel="err_u", title="error against work")
    for ax in (ax1, ax2):
        ax.grid(True, which="major", alpha=0.3)
    handles, labels = ax1.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=6, fontsize=7,
               title="level, configuration + case, variant, stopping (solid: error, dotted: "
                     "paper; dashed, dash-dotted: the same in mixed precision)",
               title_fontsize=8)
    fig.tight_layout(rect=(0, 0.22, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


TARGETS = (1e-3, 1e-6, 1e-9)


def time_to_accuracy(rows: list[dict]) -> str:
    """Markdown table: per run series, the F applications and wall time of the cheapest
    converged run whose err_u reached each of TARGETS ("-" where none did), and its rtol."""
    keys = sorted({series(r) for r in rows})
    head = "| level | config | case | variant | stopping | precision | " + " | ".join(
        f"err_u ≤ {t:.0e}: F mults / s (rtol)" for t in TARGETS) + " |"
    lines = [head, "|" + "---|" * (6 + len(TARGETS))]
    for key in keys:
        sel = [r for r in rows if series(r) == key and r["converged"]]
        cells = []
        for t in TARGETS:
            ok = [r for r in sel if r["err_u"] <= t]
            best = min(ok, key=lambda r: r["hessian_multiplications"], default=None)
            cells.append("-" if best is None else f"{best['hessian_multiplications']} / "
                         f"{best['wall_time_s']:.1f} ({best['rtol']:.0e})")
        lines.append("| " + " | ".join(str(k) for k in key) + " | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = add_solver_help(argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], add_help=False))
    parser.add_argument("--levels", type=int, nargs="+", default=[1])
    parser.add_argument("--configs", nargs="+", default=["A", "B"])
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    parser.add_argument("--variants", nargs="+", default=["exact", "inexact"],
                        choices=("exact", "inexact"))
    parser.add_argument("--stopping", nargs="+", default=["error", "paper"],
                        choices=("error", "paper"))
    parser.add_argument("--rtols", type=float, nargs="+",
                        default=[1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7])
    parser.add_argument("--precisions", nargs="+", default=["double"],
                        choices=("auto", "double", "mixed"),
                        help="how F applies its dense S (auto: the default's rule)")
    parser.add_argument("--ref-rtol", type=float, default=1e-10)
    parser.add_argument("--out", default="output/benchmarks/calibration")
    parser.add_argument("--markdown", nargs="+", metavar="JSON", default=None,
                        help="only print the time-to-accuracy table of calibration.json files")
    args, petsc = parser.parse_known_args(sys.argv[1:] if argv is None else argv)
    if args.markdown:
        rows = [r for path in args.markdown for r in json.loads(Path(path).read_text())]
        print(time_to_accuracy(rows))
        return 0
    import petsc4py

    petsc4py.init([sys.argv[0], *petsc])
    print_solver_help(petsc)
    from orthofric.benchmarks.two_beams.study import build_scene, run_case
    from orthofric.post import displacement_errors

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    for level in args.levels:
        for config in args.configs:
            scene = build_scene(level, config)
            for case in args.cases:
                ref = reference(scene, case, args.ref_rtol, out)
                for variant in args.variants:
                    if case == "a" and variant == "inexact":
                        continue  # frictionless: one QP, no fixed point
                    for stopping, rtol, precision in itertools.product(
                            args.stopping, args.rtols, args.precisions):
                        t0 = time.perf_counter()
                        run = run_case(scene, case, rtol=rtol, variant=variant,
                                       monitor=False, stopping=stopping,
                                       precision=precision)
                        wall = time.perf_counter() - t0
                        res = run.result
                        err_u, err_ui = displacement_errors(run.dual.recover(run.lam),
                                                            ref)
                        row = dict(level=level, config=config, case=case, variant=variant,
                                   stopping=stopping, rtol=rtol, precision=precision,
                                   precision_used=run.dual.precision,
                                   converged=res.converged,
                                   reason=res.reason,
                                   hessian_multiplications=res.hessian_multiplications,
                                   fixed_point_steps=res.steps,
                                   outer_iterations=res.outer_iterations, wall_time_s=wall,
                                   err_u=err_u, err_max_ui=err_ui)
                        rows.append(row)
                        print(f"k{level} {config}{case} {variant:7s} {stopping:5s} "
                              f"{precision:6s} rtol "
                              f"{rtol:.0e}: {res.hessian_multiplications:5d} F mults "
                              f"{wall:6.1f} s  err_u {err_u:.2e} ({err_u / rtol:7.1f} rtol)"
                              f"  err_max_ui {err_ui:.2e}  {res.reason}", flush=True)
                        run.dual.destroy()
                (out / "calibration.json").write_text(json.dumps(rows, indent=1))
    with open(out / "calibration.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plot(rows, out / "calibration.png")
    (out / "time_to_accuracy.md").write_text(time_to_accuracy(rows) + "\n")
    error_runs = [r for r in rows if r["stopping"] == "error"]
    bad = [r for r in error_runs if r["converged"] and r["err_u"] > 10 * r["rtol"]]
    failed = [r for r in error_runs if not r["converged"]]
    print(f"error stopping: {len(bad)} of {len(error_runs) - len(failed)} converged runs above "
          f"10 rtol; {len(failed)} not converged"
          + "".join(f"\n  k{r['level']} {r['config']}{r['case']} {r['variant']} rtol "
                    f"{r['rtol']:.0e}: {r['err_u']:.2e} ({r['reason']})" for r in bad + failed))
    print(f"wrote {out / 'calibration.json'}, calibration.csv, calibration.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
