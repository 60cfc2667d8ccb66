"""Inner-solver levers of issue 9 (point 3), side by side: F applications to a given error in u.

    .venv/bin/python studies/benchmark_inner.py --configs A B --cases a b c d \
        --levers paper tuned --out output/benchmarks/inner

For each configuration, friction case, Coulomb variant and lever (a set of QP-solver options,
see LEVERS), a sweep of ``--rtol`` is run on one scene; every run records its F applications
(without the set-up's norm estimate), wall time and the error in u against a tight reference
of the same scene, err_u = max over nodes ‖u - u*‖ / max ‖u*‖. The reference is the exact
variant at rtol 1e-11 with the paper's KPRGP, cached to ``<out>/ref_<level><config><case>.npy``.
The summary gives, per lever and case, the F applications of the first sweep point whose error
is at most 1e-3 and 1e-6 (an upper bound of the work needed) and the log-log interpolation
between the sweep points around the crossing (the table shows the latter).

With ``--random``, instead: Hessian multiplications of KPRGP (no equality constraints) to rtol
1e-8 on random QPs of orthofric.qp.testing (dense A of condition 1e3 / 1e4, 60 free variables
and 2 x 40 contact triples, eccentricities 1 (circles) to 1e6), per lever (options of the KPRGP
iteration only), written to ``<out>/inner_random.json``.

Outputs: ``<out>/inner_<tag>.json`` (all runs and the summary), ``.csv`` (all runs) and ``.md``
(the table). Serial. Not a test: the numbers depend on the machine only through the wall times.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

OLD_DEFAULT = {"qps_kprgp_split": "kprgp", "qps_kprgp_expansion": "std",
               "qps_kprgp_expansion_length": "fixed", "qps_kprgp_proportioning_length": "fixed",
               "qps_kprgp_face": "flat",
               "qps_smalsem_eta_decay": "0.1", "qps_smalsem_rho": "1.1"}
"""The solver settings of main before issue 9, as values of the tuned variant's options (the same
iteration as the paper's KPRGP); every lever below is these plus its own changes. The levers
that never paid (expansion lengths optapprox and bb, the expansion projcg) were removed in
issue 21; docs/history has their measurements."""
_LEVER_CHANGES: dict[str, dict[str, str]] = {
    "old-default": {},
    "prop-opt": {"qps_kprgp_proportioning_length": "opt"},
    "prop-bb": {"qps_kprgp_proportioning_length": "bb"},
    "exp-opt": {"qps_kprgp_expansion_length": "opt"},
    "exp-projected": {"qps_kprgp_expansion": "projected"},
    "curved": {"qps_kprgp_face": "curved"},
    "mpgp": {"qps_kprgp_split": "mpgp"},
    "mpgp-prop-bb": {"qps_kprgp_split": "mpgp", "qps_kprgp_proportioning_length": "bb"},
    "rho5": {"qps_smalsem_rho": "5"},
    "rho20": {"qps_smalsem_rho": "20"},
    "M1": {"qps_smalsem_M": "1"},
    "gamma3-rho5": {"qps_kprgp_gamma": "3", "qps_smalsem_rho": "5"},
    "eta1": {"qps_smalsem_eta_decay": "1"},
    "eta1-rho5": {"qps_smalsem_eta_decay": "1", "qps_smalsem_rho": "5"},
    "eta1-prop-bb": {"qps_smalsem_eta_decay": "1", "qps_kprgp_proportioning_length": "bb"},
    "eta1-opt-both": {"qps_smalsem_eta_decay": "1", "qps_kprgp_expansion_length": "opt",
                      "qps_kprgp_proportioning_length": "opt"},
}
LEVERS: dict[str, dict[str, str]] = {
    # the paper's KPRGP (-qps_kprgp_variant paper) with main's old SMALSE-M settings
    "paper": {"qps_kprgp_variant": "paper", "qps_smalsem_eta_decay": "0.1",
              "qps_smalsem_rho": "1.1"},
    **{name: {**OLD_DEFAULT, **change} for name, change in _LEVER_CHANGES.items()},
    "tuned": {},  # the defaults of solver.OPTIONS
}
"""Lever name -> QP-solver options (without the leading dash; empty: the defaults)."""
TARGETS = (1e-3, 1e-6)
RTOLS = tuple(10.0 ** (-k / 2) for k in range(4, 21))  # 1e-2 ... 1e-10


def _say(msg: str) -> None:
    print(f"[inner] {msg}", flush=True)


@contextlib.contextmanager
def petsc_options(values: dict[str, str]):
    """Set global PETSc options for the duration of the block (removed afterwards)."""
    from petsc4py import PETSc

    opts = PETSc.Options()
    for k, v in values.items():
        opts[k] = v
    try:
        yield
    finally:
        for k in values:
            opts.delValue(k)


def error_u(u: np.ndarray, uref: np.ndarray) -> float:
    """max over nodes ‖u - u*‖ / max ‖u*‖."""
    return float(np.linalg.norm(u - uref, axis=1).max() / np.linalg.norm(uref, axis=1).max())


def reference(scene, case: str, out: Path) -> np.ndarray:
    """The tight reference u* of a case (cached)."""
    from orthofric.benchmarks.two_beams.study import run_case

    fn = out / f"ref_{scene.level}{scene.config.name}{case}.npy"
    if fn.exists():
        return np.load(fn)
    t0 = time.perf_counter()
    with petsc_options({"qps_kprgp_variant": "paper", "qps_max_it": "1000000"}):
        run = run_case(scene, case, rtol=1e-11, variant="exact", monitor=False,
                       precision="double")
    if not run.result.converged:
        raise SystemExit(f"reference {case}: not converged ({run.result.reason})")
    u = run.dual.recover(run.lam)
    np.save(fn, u)
    _say(f"reference {scene.level}{scene.config.name}{case}: "
         f"{run.result.hessian_multiplications} F mults, {time.perf_counter() - t0:.1f} s")
    return u


def sweep(scene, case: str, variant: str, lever: str, uref: np.ndarray, rtols,
          constraints: str = "ellipse") -> list[dict]:
    """One lever's rtol sweep on one case; stops after the first point below 1e-7 error.
    With ``constraints="circle"`` the orthotropic cases use Remark 2.1 (lever name + -circle)."""
    from orthofric.benchmarks.two_beams.study import run_case

    rows = []
    for rtol in rtols:
        with petsc_options(LEVERS[lever]):
            t0 = time.perf_counter()
            run = run_case(scene, case, constraints, rtol=rtol, variant=variant,
                           monitor=False)
            wall = time.perf_counter() - t0
        res = run.result
        err = error_u(run.dual.recover(run.lam), uref) if res.converged else None
        name = lever + ("-circle" if constraints == "circle" else "")
        row = dict(level=scene.level, config=scene.config.name, case=case, variant=variant,
                   lever=name, rtol=rtol, converged=bool(res.converged), reason=res.reason,
                   f_mults=res.hessian_multiplications, outer=res.outer_iterations,
                   steps=res.steps, wall_s=wall, err_u=err, **res.step_types)
        rows.append(row)
        _say(f"{scene.level}{scene.config.name}{case} {variant:7s} {name:14s} rtol {rtol:.1e}: "
             f"{res.hessian_multiplications:6d} F, outer {res.outer_iterations:4d}, "
             f"err_u {err if err is None else f'{err:.2e}'}, {wall:.1f} s "
             f"(cg {res.step_types.get('cg')}, exp {res.step_types.get('expansion')}, "
             f"prop {res.step_types.get('proportioning')})")
        if not res.converged or (err is not None and err <= 0.1 * min(TARGETS)):
            break
    return rows


def interpolate(runs: list[dict], target: float) -> int | None:
    """F mults at err_u = target, log-log interpolated between the two sweep points around
    the first crossing (None if the sweep never reached the target)."""
    pts = [(r["err_u"], r["f_mults"]) for r in runs if r["err_u"] is not None]
    for (e0, f0), (e1, f1) in zip(pts, pts[1:], strict=False):
        if e0 <= target:
            return f0
        if e1 <= target:
            w = np.log(e0 / target) / np.log(e0 / e1)
            return int(round(np.exp((1 - w) * np.log(f0) + w * np.log(f1))))
    return pts[0][1] if pts and pts[0][0] <= target else None


def summary(rows: list[dict]) -> list[dict]:
    """Per (config, case, variant, lever): F mults and wall time of the first sweep point with
    err_u <= each target (None if none reached it)."""
    out = []
    keys = sorted({(r["config"], r["case"], r["variant"], r["lever"]) for r in rows})
    for key in keys:
        runs = [r for r in rows if (r["config"], r["case"], r["variant"], r["lever"]) == key]
        rec = dict(zip(("config", "case", "variant", "lever"), key, strict=True))
        for tgt in TARGETS:
            hit = next((r for r in runs if r["err_u"] is not None and r["err_u"] <= tgt), None)
            rec[f"f_mults_{tgt:.0e}"] = hit["f_mults"] if hit else None
            rec[f"wall_s_{tgt:.0e}"] = round(hit["wall_s"], 2) if hit else None
            rec[f"f_mults_interp_{tgt:.0e}"] = interpolate(runs, tgt)
        out.append(rec)
    return out


def table(summ: list[dict]) -> str:
    """Markdown: lever rows, (config case variant) columns, 'F@1e-3 / F@1e-6' (interpolated)."""
    cols = sorted({(s["config"], s["case"], s["variant"]) for s in summ})
    levers = list(dict.fromkeys(s["lever"] for s in summ))
    head = "| lever | " + " | ".join(f"{c}{k} {v}" for c, k, v in cols) + " |"
    lines = [head, "|" + "---|" * (len(cols) + 1)]
    for lv in levers:
        cells = []
        for c in cols:
            s = next((s for s in summ if (s["config"], s["case"], s["variant"]) == c
                      and s["lever"] == lv), None)
            cells.append("" if s is None else " / ".join(
                "-" if s[f"f_mults_interp_{t:.0e}"] is None else str(s[f"f_mults_interp_{t:.0e}"])
                for t in TARGETS))
        lines.append(f"| {lv} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


RANDOM_QPS = [dict(n_free=60, m=40, cond=1e3, ecc=e, circle=(e == 1)) for e in (1, 1e2, 1e4, 1e6)]
RANDOM_QPS += [dict(n_free=60, m=40, cond=1e4, ecc=1e3)]
_ATTRS = {"qps_kprgp_variant": "variant", "qps_kprgp_face": "face", "qps_kprgp_split": "split",
          "qps_kprgp_expansion": "expansion",
          "qps_kprgp_expansion_length": "expansion_length",
          "qps_kprgp_proportioning_length": "proportioning_length"}
"""The KPRGP type's attributes of the lever options."""


def random_study(levers: list[str], out: Path) -> None:
    """Hessian multiplications to rtol 1e-8 on the random QPs, per lever (KPRGP options only)."""
    from orthofric.qp.solver import QPSolver
    from orthofric.qp.testing import random_qp, to_petsc

    rows = []
    for lever in levers:
        for spec in RANDOM_QPS:
            qp = to_petsc(random_qp(seed=1, **spec))
            solver = QPSolver(qp)
            solver.rtol, solver.max_it = 1e-8, 100000
            for k, v in LEVERS[lever].items():
                if k in _ATTRS:
                    setattr(solver.impl, _ATTRS[k], v)
            res = solver.solve(qp.create_vec())
            rows.append(dict(lever=lever, **spec, converged=bool(res.converged),
                             hessian_mults=res.hessian_multiplications, cg=res.n_cg,
                             expansion=res.n_expansion, proportioning=res.n_proportioning))
            _say(f"random {lever:14s} cond {spec['cond']:.0e} ecc {spec['ecc']:.0e}: "
                 f"{res.hessian_multiplications} A mults, {res.reason.name}")
    (out / "inner_random.json").write_text(json.dumps(rows, indent=1))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=1)
    ap.add_argument("--configs", nargs="+", default=["A", "B"])
    ap.add_argument("--cases", nargs="+", default=["a", "b", "c", "d"])
    ap.add_argument("--variants", nargs="+", default=["exact", "inexact"],
                    choices=["exact", "inexact"])
    ap.add_argument("--levers", nargs="+", default=["paper", "tuned"], choices=list(LEVERS))
    ap.add_argument("--rtols", type=float, nargs="+", default=list(RTOLS),
                    help="the rtol sweep, loose to tight (default: half decades 1e-2..1e-10)")
    ap.add_argument("--out", type=Path, default=Path("output/benchmarks/inner"))
    ap.add_argument("--constraints", default="ellipse", choices=["ellipse", "circle"],
                    help="exact ellipses or the circular transformation (Remark 2.1)")
    ap.add_argument("--random", action="store_true", help="the random-QP study instead")
    args = ap.parse_args(argv)
    import petsc4py

    petsc4py.init([sys.argv[0]])
    from mpi4py import MPI

    from orthofric.benchmarks.two_beams.study import build_scene

    if MPI.COMM_WORLD.size != 1:
        raise SystemExit("benchmark_inner: run on one rank")
    args.out.mkdir(parents=True, exist_ok=True)
    if args.random:
        random_study(args.levers, args.out)
        return 0
    rtols = sorted(args.rtols, reverse=True)
    rows: list[dict] = []
    for cfg in args.configs:
        scene = build_scene(args.level, cfg)
        for case in args.cases:
            uref = reference(scene, case, args.out)
            for variant in args.variants if case != "a" else ["exact"]:
                for lever in args.levers:
                    rows += sweep(scene, case, variant, lever, uref, rtols, args.constraints)
    summ = summary(rows)
    tag = "_".join(["L" + str(args.level), "".join(args.configs), "".join(args.cases),
                    "-".join(args.levers)])[:120]
    (args.out / f"inner_{tag}.json").write_text(json.dumps(dict(runs=rows, summary=summ),
                                                           indent=1))
    with open(args.out / f"inner_{tag}.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    md = table(summ)
    (args.out / f"inner_{tag}.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
