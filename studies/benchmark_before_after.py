"""Before and after in one run: the two-beam scaling benchmark of an older commit beside this
checkout's, on the same machine, interleaved (issue 21: "the serial solve at levels 4 and 8 at
most half today's time at the same accuracy; 2 ranks ≥ 1.8x faster than 1").

    .venv/bin/python studies/benchmark_before_after.py --before f510faf --levels 4 8 \
        --ranks 1 2 --out output/benchmarks/before_after

The older commit is checked out into a detached git worktree (``--out``/src-<rev>, removed at
the end unless ``--keep``); each run is that checkout's own ``studies/benchmark_scaling.py``
in a fresh process with its own ``PYTHONPATH``, so each side runs its own code with its own
defaults. Runs alternate (before, after) per level and rank count, so a drift of the
machine's load hits both; ``--repeat N`` makes N such passes and adds the medians.
Accuracy: a tight run (``--tight-rtol``, after's code, 1 rank) at the ``--tight-levels``;
against it the relative error of max‖u‖ and of max u₃ of every run (the nodal maxima the
scaling records keep; err_u of the whole field is in the calibration study), and between
before and after at every level. Writes ``before_after.json`` and ``before_after.md`` (the
table for BENCHMARKS.md) to ``--out``, after every run. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from benchmark_scaling import _git_commit, _machine

ROOT = Path(__file__).resolve().parent.parent


def _checkout(rev: str, where: Path) -> Path:
    """A detached worktree of ``rev`` at ``where`` (reused if it is already that commit)."""
    full = subprocess.run(["git", "-C", str(ROOT), "rev-parse", rev], capture_output=True,
                          text=True, check=True).stdout.strip()
    if where.exists():
        head = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"],
                              capture_output=True, text=True).stdout.strip()
        if head == full:
            return where
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(where)],
                       check=False)
        shutil.rmtree(where, ignore_errors=True)
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(where),
                    full], check=True)
    return where


def _run(src: Path, level: int, ranks: int, rtol: float, out: Path, timeout: float,
         max_memory_gb: float, precision: str | None = None) -> dict | None:
    """One run of ``src``'s scaling benchmark (``precision``: this checkout's option, None
    for a checkout that has none); its record, or None if it failed."""
    env = dict(os.environ, PYTHONPATH=str(src))
    cmd = [sys.executable, str(src / "studies" / "benchmark_scaling.py"), "--levels",
           str(level), "--ranks", str(ranks), "--rtol", str(rtol), "--out", str(out),
           "--timeout", str(timeout), "--max-memory-gb", str(max_memory_gb)]
    if precision is not None:
        cmd += ["--precision", precision]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    tail = [ln for ln in proc.stdout.splitlines() if ln.strip().startswith("total")]
    print("    " + (tail[-1].strip() if tail else f"FAILED: {proc.stderr[-400:]}"), flush=True)
    path = out / "scaling.json"
    if not path.exists():
        return None
    recs = [r for r in json.loads(path.read_text())["records"]
            if r["level"] == level and r["ranks"] == ranks and abs(r["rtol"] - rtol) < 1e-15
            and r.get("precision", "double") == (precision or "double")]
    return recs[-1] if recs else None  # the run just made (the file keeps earlier ones)


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b) if b else float("nan")


def _table(rows: list[dict], tight: dict[int, dict], meta: dict) -> str:
    lines = [f"Machine: {meta['machine']}; before {meta['before']}, after {meta['after']}; "
             f"written {meta['date']}; rtol {meta['rtol']:g}, Example 4 (case d, config A).", "",
             "| k | ranks | side | F mults | set-up s | solve s | output s | total s | "
             "solve after/before | speed-up total / solve (2 ranks over 1) | err max‖u‖ | "
             "err max u3 | peak GB per rank | load before/after |", "|" + "---|" * 14]
    for r in rows:
        rec, ref = r["record"], tight.get(r["level"])
        err_u = _rel(rec["max_norm_u_mm"], ref["max_norm_u_mm"]) if ref else None
        err_3 = _rel(rec["max_u3_mm"], ref["max_u3_mm"]) if ref else None
        one = next((q["record"] for q in rows if (q["level"], q["side"], q["ranks"],
                    q["repeat"]) == (r["level"], r["side"], 1, r["repeat"])), None)
        before = next((q["record"] for q in rows if (q["level"], q["side"], q["ranks"],
                       q["repeat"]) == (r["level"], "before", r["ranks"], r["repeat"])), None)
        speed = (f"{one['wall_total_s'] / rec['wall_total_s']:.2f} / "
                 f"{one['wall_solve_s'] / rec['wall_solve_s']:.2f}"
                 if one and r["ranks"] > 1 else "")
        ratio = (f"{rec['wall_solve_s'] / before['wall_solve_s']:.2f}"
                 if before and r["side"] != "before" else "")
        peak = ", ".join(f"{g:.2f}" for g in rec["peak_memory_per_rank_gb"])
        lines.append(
            f"| {r['level']} | {r['ranks']} | {r['side']} ({rec.get('commit', '')})"
            f"{'' if meta.get('repeat', 1) == 1 else ', pass ' + str(r['repeat'] + 1)} | "
            f"{rec['hessian_multiplications']} | {rec['wall_setup_s']:.1f} | "
            f"{rec['wall_solve_s']:.1f} | {rec['wall_output_s']:.1f} | "
            f"{rec['wall_total_s']:.1f} | {ratio} | {speed} | "
            f"{'-' if err_u is None else f'{err_u:.1e}'} | "
            f"{'-' if err_3 is None else f'{err_3:.1e}'} | {peak} | "
            f"{rec['loadavg_before'][0]:.1f} / {rec['loadavg_after'][0]:.1f} |")
    if meta.get("repeat", 1) > 1:
        lines += ["", _medians(rows)]
    return "\n".join(lines) + "\n"


def _medians(rows: list[dict]) -> str:
    """Per level, rank count and side, the median over the passes of the solve and total
    times, and the ratios of the medians (the VM's speed drifts between passes)."""
    def median(level, ranks, side, key):
        vals = [q["record"][key] for q in rows
                if (q["level"], q["ranks"], q["side"]) == (level, ranks, side)]
        return float(np.median(vals)) if vals else None

    lines = ["| k | ranks | side | passes | median solve s | median total s | solve after/before "
             "| speed-up total / solve (2 ranks over 1) |", "|" + "---|" * 8]
    for level, ranks, side in dict.fromkeys((q["level"], q["ranks"], q["side"]) for q in rows):
        n = sum((q["level"], q["ranks"], q["side"]) == (level, ranks, side) for q in rows)
        solve, total = (median(level, ranks, side, k) for k in ("wall_solve_s", "wall_total_s"))
        base = median(level, ranks, "before", "wall_solve_s")
        ratio = f"{solve / base:.2f}" if side != "before" and base else ""
        one_s, one_t = (median(level, 1, side, k) for k in ("wall_solve_s", "wall_total_s"))
        speed = f"{one_t / total:.2f} / {one_s / solve:.2f}" if ranks > 1 and one_s else ""
        lines.append(f"| {level} | {ranks} | {side} | {n} | {solve:.1f} | {total:.1f} | "
                     f"{ratio} | {speed} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--before", default="f510faf", help="the older commit (default: the commit "
                   "issue 21 measured)")
    p.add_argument("--levels", type=int, nargs="+", default=[4, 8])
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--rtol", type=float, default=1e-4)
    p.add_argument("--precisions", nargs="+", default=["auto"],
                   choices=("auto", "double", "mixed"), help="this checkout's runs: one per "
                   "precision of F (the older commit runs its own default)")
    p.add_argument("--tight-levels", type=int, nargs="*", default=[4])
    p.add_argument("--tight-rtol", type=float, default=1e-8)
    p.add_argument("--timeout", type=float, default=1500.0, help="per run, seconds")
    p.add_argument("--max-memory-gb", type=float, default=16.0)
    p.add_argument("--out", default="output/benchmarks/before_after")
    p.add_argument("--keep", action="store_true", help="keep the older commit's worktree")
    p.add_argument("--repeat", type=int, default=1,
                   help="passes of every (level, ranks) pair, before and after alternating; "
                   "more than 1 adds the medians (the VM's speed drifts by up to 30 %% within "
                   "minutes)")
    args = p.parse_args(argv)
    if args.repeat < 1:
        p.error(f"--repeat: expected at least 1, got {args.repeat}")
    if args.rtol <= 0 or args.tight_rtol <= 0 or args.tight_rtol >= args.rtol:
        p.error("--rtol and --tight-rtol: expected 0 < tight-rtol < rtol")
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    before = _checkout(args.before, out / f"src-{args.before}")
    after = ROOT
    m = _machine()
    meta = dict(before=args.before, after=_git_commit(), rtol=args.rtol, repeat=args.repeat,
                date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                machine=f"Debian {m['debian']}, {m['cpu']}, {m['cores']} cores, {m['mem']}")
    rows, tight, ok = [], {}, True
    for level in args.levels:
        if level in args.tight_levels:
            print(f"[{time.strftime('%H:%M:%S')}] level {level}: tight run "
                  f"(rtol {args.tight_rtol:g})", flush=True)
            rec = _run(after, level, 1, args.tight_rtol, out / "tight", args.timeout,
                       args.max_memory_gb, "double")
            if rec is not None and rec["converged"]:
                tight[level] = rec
        for ranks in args.ranks:
            sides = [("before", before, None)] + [
                ("after" if prec == "double" else f"after {prec}", after, prec)
                for prec in args.precisions]
            for repeat, (side, src, prec) in ((i, sd) for i in range(args.repeat)
                                              for sd in sides):
                print(f"[{time.strftime('%H:%M:%S')}] level {level}, {ranks} rank(s), {side} "
                      f"pass {repeat + 1} (load {os.getloadavg()[0]:.2f})", flush=True)
                rec = _run(src, level, ranks, args.rtol, out / side.replace(" ", "_"),
                           args.timeout, args.max_memory_gb, prec)
                if rec is None or not rec["converged"]:
                    ok = False
                    continue
                rows.append(dict(level=level, ranks=ranks, side=side, repeat=repeat,
                                 record=rec))
                (out / "before_after.json").write_text(json.dumps(
                    dict(meta=meta, rows=rows, tight=tight), indent=1))
                (out / "before_after.md").write_text(_table(rows, tight, meta))
    if not args.keep:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(before)],
                       check=False)
    print(f"wrote {out / 'before_after.md'}")
    return 0 if ok else 2


if __name__ == "__main__":
    sys.exit(main())
