"""How far the F counts of Table 1 move by rounding alone, for this checkout and an older one
in one run: every row of Table 1 solved with the load p (1 + k 1e-12), k = 0 .. K-1. The
problem is linear and Coulomb's law homogeneous, so each k solves the same problem scaled;
only the rounding differs, and with it the iteration path (issue 21's "Table 1 counts no
higher than today" compares counts that move by 5-15 % with any change of rounding: a CPU
with other BLAS kernels, a quadrature exact either way). Not a test.

    .venv/bin/python studies/count_spread.py --before f510faf --levels 1 2
    .venv/bin/python studies/count_spread.py --levels 1 --rows 2 4e --scalings 4

Each run is ``studies/two_beams.py`` of its checkout in a process of its own (``PYTHONPATH``
that checkout: each side runs its own code and defaults), configuration A, the default
tolerance and stopping. The older commit is checked out as ``benchmark_before_after`` does.
Writes ``count_spread.json`` and ``count_spread.md`` (min / median / max and the k = 0 count
per row and side) to ``--out``, after every row.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from benchmark_before_after import _checkout
from benchmark_scaling import _git_commit, _machine

ROOT = Path(__file__).resolve().parent.parent
ROWS = {  # Table 1's rows: (label, case, constraints)
    "1": ("Example 1 (frictionless)", "a", "ellipse"),
    "2": ("Example 2 (isotropic)", "b", "circle"),
    "3c": ("Example 3, circular", "c", "circle"),
    "3e": ("Example 3, ellipsoidal", "c", "ellipse"),
    "4c": ("Example 4, circular", "d", "circle"),
    "4e": ("Example 4, ellipsoidal", "d", "ellipse"),
}
LOAD = 1e6  # Pa, two_beams.py's default traction


def count(src: Path, level: int, row: str, scale: float, config: str,
          timeout: float) -> int | None:
    """F applications of one two-beam run of ``src`` with the load LOAD * scale; None if it
    failed or did not converge."""
    _, case, constraints = ROWS[row]
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, str(src / "studies" / "two_beams.py"), "--level", str(level),
               "--case", case, "--constraints", constraints, "--config", config,
               "--load", repr(LOAD * scale), "--no-pictures", "--out", out]
        proc = subprocess.run(cmd, env=dict(os.environ, PYTHONPATH=str(src)),
                              capture_output=True, text=True, timeout=timeout)
        path = Path(out) / "summary.json"
        if proc.returncode != 0 or not path.exists():
            print(f"    FAILED: {proc.stderr[-300:]}", flush=True)
            return None
        summary = json.loads(path.read_text())
    return int(summary["hessian_multiplications"]) if summary.get("converged") else None


def _stats(counts: list[int | None]) -> dict:
    ok = [c for c in counts if c is not None]
    return dict(counts=counts, first=counts[0], min=min(ok, default=None),
                median=float(np.median(ok)) if ok else None, max=max(ok, default=None),
                failed=len(counts) - len(ok))


def _table(records: list[dict], meta: dict) -> str:
    m = meta["machine"]
    machine = f"{m.get('cpu', '?')}, {m.get('cores', '?')} cores, {m.get('mem', '?')}, " \
        f"Debian {m.get('debian', '?')}"
    lines = [f"Machine: {machine}; sides {', '.join(meta['sides'])}; written "
             f"{meta['date']}; configuration {meta['config']}, load p (1 + k 1e-12), "
             f"k = 0..{meta['scalings'] - 1}.", "",
             "| k | row | side | F at p | min | median | max | all |", "|" + "---|" * 8]
    for r in records:
        s = r["stats"]
        median = "-" if s["median"] is None else f"{s['median']:g}"  # None: none converged
        lines.append(f"| {r['level']} | {ROWS[r['row']][0]} | {r['side']} | {s['first']} | "
                     f"{s['min']} | {median} | {s['max']} | "
                     f"{' '.join(str(c) for c in s['counts'])} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--before", default=None,
                   help="an older commit to run beside this checkout (e.g. f510faf)")
    p.add_argument("--levels", type=int, nargs="+", default=[1])
    p.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS),
                   help="Table 1 rows (default all: 1 2 3c 3e 4c 4e)")
    p.add_argument("--scalings", type=int, default=8, help="K: loads p (1 + k 1e-12)")
    p.add_argument("--config", choices=("A", "B"), default="A")
    p.add_argument("--timeout", type=float, default=600.0, help="per run, seconds")
    p.add_argument("--keep", action="store_true", help="keep the older commit's worktree")
    p.add_argument("--out", default="output/benchmarks/count_spread")
    args = p.parse_args(argv)
    if args.scalings < 1:
        p.error(f"--scalings: expected at least 1, got {args.scalings}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sides = [("after", ROOT)]
    if args.before:
        sides.insert(0, ("before", _checkout(args.before, out / f"src-{args.before}")))
    meta = dict(machine=_machine(), config=args.config, scalings=args.scalings,
                sides=[f"{name} {_git_commit(src)}" for name, src in sides])
    records = []
    try:
        for level in args.levels:
            for row in args.rows:
                for name, src in sides:
                    t0 = time.perf_counter()
                    counts = [count(src, level, row, 1 + k * 1e-12, args.config, args.timeout)
                              for k in range(args.scalings)]
                    records.append(dict(level=level, row=row, side=name, stats=_stats(counts)))
                    print(f"[{time.strftime('%H:%M:%S')}] level {level} {ROWS[row][0]}, {name}: "
                          f"{counts} ({time.perf_counter() - t0:.0f} s)", flush=True)
                    meta["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
                    (out / "count_spread.json").write_text(
                        json.dumps(dict(meta=meta, records=records), indent=1))
                    (out / "count_spread.md").write_text(_table(records, meta))
    finally:
        if args.before and not args.keep:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(out / f"src-{args.before}")], check=False)
    print(f"wrote {out / 'count_spread.md'}")
    return 0 if all(r["stats"]["failed"] == 0 for r in records) else 2


if __name__ == "__main__":
    sys.exit(main())
