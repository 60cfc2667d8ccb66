"""Work-precision benchmark (issue 6): error in λ and u against wall time, all methods.

    .venv/bin/python studies/benchmark_work_precision.py --levels 1 2 \
        --out output/benchmarks/work_precision
    .venv/bin/python studies/benchmark_work_precision.py --quick  # level 1, Example 3, few points

For Examples 2, 3, 4 (friction cases b, c, d of Table 1) and each level, the reference is our
solver (exact ellipses, Coulomb exact variant) at rtol 1e-9 (SMALSE-M at 1e-10); at level 1 it
is cross-checked against Clarabel (primal SOCP with sparse K on the Tresca problem with the
reference slip bound, and the Coulomb fixed point on the dense condensed dual). Two problems:

- ``tresca``: the Tresca problem with the slip bound s = λ_ν of the reference (its solution is
  the reference, up to the fixed-point tolerance): one QP per method, the fair first comparison;
- ``coulomb``: each method runs its own fixed point s^{k+1} = λ_ν^k from s⁰ = 0.

Methods:
- ``kprgp-ellipse`` (our default, rtol sweep 1e-2..1e-8), ``kprgp-circle`` (Remark 2.1;
  Examples 3, 4 only, Example 2 is isotropic and uses discs anyway), ``kprgp-inexact``
  (Coulomb only: the paper's one loop);
- ``spg``, ``fista``: the first-order baselines of orthofric.qp.firstorder as the inner solver of
  the same SMALSE-M loop (same tests, same projections);
- ``clarabel-primal``: Clarabel on the primal SOCP with sparse K (orthofric.friction.reference), a
  sweep
  of its tolerance; ``clarabel-primal-polygon``: inscribed p-gon, p = 8, 16, 32, linear cones;
- ``clarabel-dense-dual`` and ``clarabel-dense-dual-polygon``: Clarabel on the dense condensed
  contact dual W = H K⁻¹ Hᵀ (orthofric.io.fclib.condense_contact; level 1 only: W needs one
  sparse factorisation of K and 3m solves; its set-up time is reported separately).

Errors: err_lambda = ‖λ_c - λ_c^ref‖ / ‖λ_c^ref‖ over the contact multipliers (λ_ν, λ_t1,
λ_t2 of all pairs off the clamped edge x = 0, where λ is not unique; the gluing
multipliers have no primal counterpart), err_u = ‖u - u^ref‖ /
‖u^ref‖ over all nodes of the two bodies. For the polygons this includes their approximation
error against the exact ellipse. Wall time is the solve (our solves include the SMALSE-M set-up
of the QP: norm estimate and projector); the scene set-up (mesh, factorisations, F) and the
primal assembly are common and reported separately. Every Clarabel solve has a time limit
(``--time-limit``); a capped run is marked ``capped`` and has no error. Serial (one rank).

Outputs in ``--out``: work_precision.json, work_precision.csv and, per example and problem,
work_precision_ex<N>_<problem>.png (error vs wall time, log-log).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

from orthofric.cli import add_solver_help, print_solver_help

EXAMPLES = {2: "b", 3: "c", 4: "d"}
FULL = dict(
    ellipse=[1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8],
    circle=[1e-2, 1e-4, 1e-6, 1e-8],
    inexact=[1e-2, 1e-4, 1e-6, 1e-8],
    first_order=[1e-2, 1e-3, 1e-4, 1e-6],
    clarabel=[1e-3, 1e-6, 1e-9],
    polygons=[8, 16, 32],
    dense_polygons=[8, 16, 32, 64, 128],
)
LEVEL2 = dict(FULL, circle=[1e-2, 1e-4, 1e-6], inexact=[1e-2, 1e-4, 1e-6],
              first_order=[1e-2, 1e-4])
QUICK = dict(ellipse=[1e-2, 1e-4, 1e-6], circle=[1e-4], inexact=[1e-4], first_order=[1e-4],
             clarabel=[1e-6], polygons=[8, 32], dense_polygons=[8, 32])


def _say(msg: str) -> None:
    print(f"[work_precision] {msg}", flush=True)


@contextlib.contextmanager
def clarabel_time_limit(seconds: float):
    """Give every clarabel.DefaultSettings() created inside the block a time limit.

    orthofric.friction.reference builds its own settings and exposes no time limit; a capped solve
    there raises RuntimeError (status MaxTime), which the caller reports as capped.
    """
    import clarabel

    original = clarabel.DefaultSettings

    def limited():
        s = original()
        s.time_limit = float(seconds)
        return s

    clarabel.DefaultSettings = limited
    try:
        yield
    finally:
        clarabel.DefaultSettings = original


class Example:
    """One example at one level: the dual, the primal, the reference and the error measures."""

    def __init__(self, scene, number: int, args) -> None:
        from orthofric.benchmarks.two_beams.cases import get_friction_case
        from orthofric.fem.elasticity import assemble_primal
        from orthofric.feti.dual import DualProblem
        from orthofric.feti.tearing import clamped_pairs

        self.scene, self.number, self.args = scene, number, args
        self.case = get_friction_case(EXAMPLES[number])
        self.dual = DualProblem(scene.solvers, scene.rows_of(self.case))
        self.pairs = self.dual.contact_pairs
        self.m = scene.decomp.contact.size
        # where both nodes of a pair are clamped its contact row is redundant with the
        # Dirichlet rows and λ is not unique (u is); λ errors skip those pairs
        self.unique = ~clamped_pairs(scene.decomp, scene.loads)
        t0 = time.perf_counter()
        fc = self.case
        primal = assemble_primal(scene.decomp, scene.loads, np.array(fc.t1),
                                 np.array(fc.t2))
        fr = primal.free_dofs
        self.free = fr
        self.n_dofs = len(primal.f)
        self.K = primal.K[fr][:, fr].tocsc()
        self.f = primal.f[fr]
        self.N, self.T1, self.T2 = (op[:, fr].tocsr() for op in (primal.N, primal.T1,
                                                                 primal.T2))
        self.primal_assembly_time = time.perf_counter() - t0
        self.condensed = None
        self.lam_ref = self.u_ref = None

    # ---------------------------------------------------------------- conversions
    def ours(self, cqp, lam) -> tuple[np.ndarray, np.ndarray]:
        """(contact multipliers (m, 3) in pair order, u (n_nodes, 3)) of our λ (serial)."""
        out = np.zeros((self.m, 3))
        out[self.pairs, 0] = cqp.normal(lam)
        out[self.pairs, 1:] = cqp.tangential(lam)
        return out, self.dual.recover(lam)

    def primal_u(self, u_free: np.ndarray) -> np.ndarray:
        u = np.zeros(self.n_dofs)
        u[self.free] = u_free
        return u.reshape(-1, 3)

    def errors(self, lam_c: np.ndarray, u: np.ndarray) -> tuple[float, float]:
        k = self.unique
        el = np.linalg.norm(lam_c[k] - self.lam_ref[k]) / np.linalg.norm(self.lam_ref[k])
        eu = np.linalg.norm(u - self.u_ref) / np.linalg.norm(self.u_ref)
        return float(el), float(eu)

    # ---------------------------------------------------------------- our solver
    def run_ours(self, problem: str, constraints: str, tol: float, variant: str = "exact",
                 inner: str = "kprgp", max_it: int | None = None):
        from petsc4py import PETSc

        from orthofric.friction.contact_qp import ContactQP, tolerances

        stop = tolerances(tol, variant)
        qp_rtol = tol if problem == "tresca" else stop.qp_rtol
        # SMALSE-M's inner solver by its option, read when ContactQP sets up its solver
        opts = PETSc.Options()
        opts["qps_smalsem_inner_qps_type"] = inner
        try:
            cqp = ContactQP(self.dual, self.case, constraints, qp_rtol=qp_rtol,
                            rtol_norm=stop.rtol_norm)
        finally:
            opts.delValue("qps_smalsem_inner_qps_type")
        if max_it is not None:
            cqp.solver.max_it = max_it
        lam = self.dual.create_vec()
        if problem == "tresca":
            res = cqp.solve_tresca(lam, self.slip_ref[self.pairs])
        else:
            res = cqp.solve_coulomb(lam, variant=variant, rtol=stop.fixed_point, monitor=False,
                                    adaptive=stop.adaptive)
        lam_c, u = self.ours(cqp, lam)
        lam.destroy()
        return res, lam_c, u

    def reference(self) -> dict:
        res, lam_c, u = self.run_ours("coulomb", "ellipse", self.args.ref_rtol)
        if not res.converged:
            _say(f"WARNING: reference did not converge: {res.reason}")
        self.lam_ref, self.u_ref = lam_c, u
        self.slip_ref = lam_c[:, 0].copy()
        return dict(converged=bool(res.converged), reason=res.reason, wall_time=res.wall_time,
                    hessian_mults=res.hessian_multiplications, steps=res.steps,
                    rtol=self.args.ref_rtol)

    # ---------------------------------------------------------------- Clarabel
    def clarabel_primal_tresca(self, tol: float, polygon: int | None, slip: np.ndarray):
        from orthofric.friction.reference import solve_tresca_clarabel

        return solve_tresca_clarabel(self.K, self.f, self.N, self.T1, self.T2, slip=slip,
                                     F1=self.case.f1, F2=self.case.f2, tol=tol, polygon=polygon)

    def condense(self) -> float:
        """W, q of the condensed contact dual and a factorisation of K for u (level 1)."""
        import scipy.sparse.linalg as spla

        from orthofric.io.fclib import condense_contact, contact_operator

        t0 = time.perf_counter()
        cp = condense_contact(self.K, self.f, self.N, self.T1, self.T2, self.case.f1,
                              self.case.f2)
        setup = time.perf_counter() - t0
        self.condensed = cp
        self.H = contact_operator(self.N, self.T1, self.T2)
        self.lu = spla.splu(self.K.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                            options={"SymmetricMode": True})
        return setup

    def condensed_u(self, r: np.ndarray) -> np.ndarray:
        """u = K⁻¹(f + Hᵀ r) (not timed: the counterpart of our recover)."""
        return self.primal_u(self.lu.solve(self.f + self.H.T @ r))

    def condensed_tresca(self, tol: float, polygon: int | None, slip: np.ndarray):
        from orthofric.friction.reference import solve_condensed_clarabel

        cp = self.condensed
        return solve_condensed_clarabel(cp.W_unscaled, cp.q_unscaled, slip, self.case.f1,
                                        self.case.f2, tol=tol, polygon=polygon,
                                        time_limit=self.args.time_limit)


def _record(rows: list, ex: Example, problem: str, method: str, param, wall: float,
            mults, lam_c, u, converged: bool, capped: bool = False, steps=None, note: str = ""):
    el = eu = None
    if lam_c is not None:
        el, eu = ex.errors(lam_c, u)
    row = dict(method=method, example=ex.number, level=ex.scene.level, problem=problem,
               param=param, wall_time=wall, hessian_mults=mults, err_lambda=el, err_u=eu,
               converged=bool(converged), capped=bool(capped), steps=steps, note=note,
               load=os.getloadavg()[0])
    rows.append(row)
    err = "capped" if capped else (f"err_λ {el:.2e} err_u {eu:.2e}" if el is not None else "-")
    _say(f"  k={ex.scene.level} Ex{ex.number} {problem:7s} {method:28s} {param!s:>8s} "
         f"{wall:8.2f} s  mults {mults!s:>6s}  {err}  {'' if converged else 'NOT CONVERGED'}"
         f" {note}")


def run_example(ex: Example, args, sweeps: dict, rows: list, meta: dict) -> None:
    from orthofric.friction.fixed_point import coulomb_fixed_point

    level, num = ex.scene.level, ex.number
    info = meta.setdefault(f"k{level}_ex{num}", {})
    info["reference"] = ex.reference()
    info["primal_assembly_time"] = ex.primal_assembly_time
    info["contact_pairs"] = ex.m
    info["dual_dofs"] = ex.dual.counts["dual"]
    _say(f"k={level} Ex{num}: reference {info['reference']}")
    dense = level == 1 and not args.no_dense
    if dense:
        info["condensation_time"] = ex.condense()
    tl = args.time_limit
    primal_ok = level == 1 or num in args.clarabel_level2
    for problem in args.problems:
        # ----- ours
        for tol in sweeps["ellipse"]:
            res, lc, u = ex.run_ours(problem, "ellipse", tol)
            _record(rows, ex, problem, "kprgp-ellipse", tol, res.wall_time,
                    res.hessian_multiplications + res.hessian_multiplications_setup, lc, u,
                    res.converged, steps=res.steps)
        if not ex.case.isotropic:
            for tol in sweeps["circle"]:
                res, lc, u = ex.run_ours(problem, "circle", tol)
                _record(rows, ex, problem, "kprgp-circle", tol, res.wall_time,
                        res.hessian_multiplications + res.hessian_multiplications_setup, lc, u,
                        res.converged, steps=res.steps)
        if problem == "coulomb":
            for tol in sweeps["inexact"]:
                res, lc, u = ex.run_ours(problem, "ellipse", tol, variant="inexact")
                _record(rows, ex, problem, "kprgp-inexact", tol, res.wall_time,
                        res.hessian_multiplications + res.hessian_multiplications_setup, lc, u,
                        res.converged, steps=res.steps)
        for inner in ("spg", "fista"):
            for tol in sweeps["first_order"]:
                res, lc, u = ex.run_ours(problem, "ellipse", tol, inner=inner,
                                         max_it=args.first_order_max_it)
                _record(rows, ex, problem, inner, tol, res.wall_time,
                        res.hessian_multiplications + res.hessian_multiplications_setup, lc, u,
                        res.converged, steps=res.steps)
        # ----- Clarabel, primal SOCP with sparse K
        if primal_ok and (problem == "tresca" or args.clarabel_coulomb_primal):
            variants = [("clarabel-primal", t, None) for t in sweeps["clarabel"]]
            variants += [("clarabel-primal-polygon", 1e-8, p) for p in sweeps["polygons"]]
            if level > 1 or args.quick:  # one tolerance, exact cone only: minutes per solve
                variants = [("clarabel-primal", sweeps["clarabel"][-1], None)]
            for method, tol, poly in variants:
                param = poly if poly is not None else tol
                t0 = time.perf_counter()
                try:
                    with clarabel_time_limit(tl):
                        if problem == "tresca":
                            sol = ex.clarabel_primal_tresca(tol, poly, ex.slip_ref)
                            steps, conv, capped = 1, True, False
                        else:
                            fp = coulomb_fixed_point(
                                lambda s, tol=tol, poly=poly: ex.clarabel_primal_tresca(
                                    tol, poly, s), ex.m, args.coulomb_rtol, time_limit=tl)
                            sol, steps, conv, capped = fp.solution, fp.steps, fp.converged, \
                                fp.capped
                    wall = time.perf_counter() - t0
                    lc = np.column_stack([sol.lam_n, sol.lam_t])
                    _record(rows, ex, problem, method, param, wall, None,
                            None if capped else lc, None if capped else ex.primal_u(sol.u),
                            conv, capped=capped, steps=steps)
                except RuntimeError as err:
                    _record(rows, ex, problem, method, param, time.perf_counter() - t0, None,
                            None, None, False, capped="MaxTime" in str(err), note=str(err))
        # ----- Clarabel, dense condensed dual
        if dense:
            variants = [("clarabel-dense-dual", t, None) for t in sweeps["clarabel"]]
            variants += [("clarabel-dense-dual-polygon", 1e-8, p)
                         for p in sweeps["dense_polygons"]]
            for method, tol, poly in variants:
                param = poly if poly is not None else tol
                t0 = time.perf_counter()
                if problem == "tresca":
                    sol = ex.condensed_tresca(tol, poly, ex.slip_ref)
                    steps, conv, capped = 1, "Solved" in sol.status, "MaxTime" in sol.status
                else:
                    fp = coulomb_fixed_point(
                        lambda s, tol=tol, poly=poly: ex.condensed_tresca(tol, poly, s), ex.m,
                        args.coulomb_rtol, time_limit=tl)
                    sol, steps, capped = fp.solution, fp.steps, fp.capped
                    conv = fp.converged and "Solved" in sol.status
                wall = time.perf_counter() - t0
                lc = np.column_stack([sol.lam_n, sol.lam_t])
                _record(rows, ex, problem, method, param, wall, None,
                        None if capped else lc, None if capped else ex.condensed_u(sol.r),
                        conv, capped=capped, steps=steps, note=sol.status)
    # ----- cross-check of the reference (level 1): Clarabel at tight tolerances
    if level == 1 and not args.no_crosscheck:
        check = {}
        with clarabel_time_limit(tl):
            try:
                sol = ex.clarabel_primal_tresca(1e-10, None, ex.slip_ref)
                el, eu = ex.errors(np.column_stack([sol.lam_n, sol.lam_t]), ex.primal_u(sol.u))
                check["primal_tresca_at_ref_slip"] = dict(err_lambda=el, err_u=eu)
            except RuntimeError as err:
                check["primal_tresca_at_ref_slip"] = str(err)
        if dense:
            fp = coulomb_fixed_point(lambda s: ex.condensed_tresca(1e-10, None, s), ex.m, 1e-9,
                                     time_limit=tl)
            el, eu = ex.errors(np.column_stack([fp.solution.lam_n, fp.solution.lam_t]),
                               ex.condensed_u(fp.solution.r))
            check["dense_dual_coulomb"] = dict(err_lambda=el, err_u=eu, steps=fp.steps,
                                               converged=fp.converged)
        info["crosscheck"] = check
        _say(f"k={level} Ex{num}: cross-check {check}")


def plot(rows: list, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    styles = {1: "-", 2: "--", 3: ":"}
    keys = sorted({(r["example"], r["problem"]) for r in rows})
    for ex, problem in keys:
        sel = [r for r in rows if r["example"] == ex and r["problem"] == problem
               and r["err_lambda"] is not None]
        if not sel:
            continue
        fig, axes = plt.subplots(1, 2, figsize=(13, 5.2))
        methods = sorted({r["method"] for r in sel})
        colours = {m: plt.cm.tab10(i % 10) for i, m in enumerate(methods)}
        for ax, key, label in ((axes[0], "err_lambda", "relative error in λ (contact)"),
                               (axes[1], "err_u", "relative error in u")):
            for m in methods:
                for level in sorted({r["level"] for r in sel}):
                    pts = sorted([r for r in sel if r["method"] == m and r["level"] == level],
                                 key=lambda r: r["wall_time"])
                    if not pts:
                        continue
                    t = [r["wall_time"] for r in pts]
                    e = [max(r[key], 1e-16) for r in pts]
                    ax.plot(t, e, styles.get(level, "-"), marker="o", ms=4, color=colours[m],
                            label=f"{m} k={level}")
                    for r, ti, ei in zip(pts, t, e, strict=False):
                        if not r["converged"]:
                            ax.plot(ti, ei, "x", color="k", ms=8)
                        ax.annotate(f"{r['param']:g}", (ti, ei), fontsize=5, alpha=0.7,
                                    xytext=(2, 2), textcoords="offset points")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("wall time (s)")
            ax.set_ylabel(label)
            ax.grid(True, which="both", alpha=0.3)
        axes[1].legend(fontsize=7, ncol=1, loc="center left", bbox_to_anchor=(1.0, 0.5))
        fig.suptitle(f"Example {ex} ({problem}): work-precision; labels: rtol / tol / facets; "
                     "x: not converged")
        fig.tight_layout()
        path = out / f"work_precision_ex{ex}_{problem}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


THRESHOLDS = (1e-3, 1e-5, 1e-7)
_LINE = re.compile(r"k=(\d+) Ex(\d+) (\w+)\s+(\S+)\s+(\S+)\s+([\d.]+) s  mults\s+(\S+)\s+(.*)$")


def rows_from_log(path: Path) -> list:
    """The records of a run's progress lines (for a run stopped before writing its JSON)."""
    rows = []
    for line in path.read_text().splitlines():
        mt = _LINE.search(line)
        if not mt:
            continue
        level, ex, problem, method, param, wall, mults, rest = mt.groups()
        errs = re.findall(r"err_\S+ (\S+)", rest)
        p = float(param)
        rows.append(dict(method=method, example=int(ex), level=int(level), problem=problem,
                         param=int(p) if "polygon" in method else p, wall_time=float(wall),
                         hessian_mults=None if mults == "None" else int(mults),
                         err_lambda=float(errs[0]) if errs else None,
                         err_u=float(errs[1]) if errs else None,
                         converged="NOT CONVERGED" not in rest and not rest.startswith("cap"),
                         capped=rest.startswith("capped"), steps=None, note="from log",
                         load=None))
    return rows


def time_to_accuracy(rows: list) -> str:
    """Markdown table: per example, level, problem and method the least wall time of a
    converged point with max(err_lambda, err_u) <= each threshold (- if none), and the best
    error reached; capped runs are listed as such."""
    lines = ["| Ex | k | problem | method | " + " | ".join(f"t(err ≤ {t:g}) s"
                                                      for t in THRESHOLDS)
             + " | best max(err_λ, err_u) (at s) |",
             "|---|---|---|---|" + "---|" * (len(THRESHOLDS) + 1)]
    keys = sorted({(r["example"], r["level"], r["problem"]) for r in rows})
    for ex, level, problem in keys:
        sel = [r for r in rows if (r["example"], r["level"], r["problem"]) == (ex, level,
                                                                               problem)]
        for m in sorted({r["method"] for r in sel}):
            pts = [r for r in sel if r["method"] == m]
            ok = [r for r in pts if r["err_lambda"] is not None and r["converged"]]
            cells = []
            for t in THRESHOLDS:
                hit = [r["wall_time"] for r in ok if max(r["err_lambda"], r["err_u"]) <= t]
                cells.append(f"{min(hit):.1f}" if hit else "-")
            if ok:
                b = min(ok, key=lambda r: max(r["err_lambda"], r["err_u"]))
                best = f"{max(b['err_lambda'], b['err_u']):.1e} ({b['wall_time']:.1f})"
            else:
                best = "-"
            capped = [r for r in pts if r["capped"]]
            if capped:
                best += f"; capped at {capped[0]['wall_time']:.0f} s"
            lines.append(f"| {ex} | {level} | {problem} | {m} | " + " | ".join(cells)
                         + f" | {best} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = add_solver_help(argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], add_help=False))
    parser.add_argument("--levels", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--examples", type=int, nargs="+", default=None,
                        choices=sorted(EXAMPLES), help="default 2 3 4 (--quick: 3)")
    parser.add_argument("--problems", nargs="+", default=["tresca", "coulomb"],
                        choices=("tresca", "coulomb"))
    parser.add_argument("--quick", action="store_true", help="level 1, few points (< 2 min)")
    parser.add_argument("--out", default="output/benchmarks/work_precision")
    parser.add_argument("--ref-rtol", type=float, default=1e-9)
    parser.add_argument("--coulomb-rtol", type=float, default=1e-6,
                        help="fixed-point tolerance of the Clarabel Coulomb runs")
    parser.add_argument("--time-limit", type=float, default=600.0,
                        help="seconds per Clarabel solve (and per Clarabel fixed point)")
    parser.add_argument("--clarabel-level2", type=int, nargs="*", default=[3],
                        help="examples that get the primal Clarabel solve at level >= 2")
    parser.add_argument("--clarabel-coulomb-primal", action="store_true",
                        help="also the Coulomb fixed point by primal Clarabel (slow)")
    parser.add_argument("--first-order-max-it", type=int, default=20000)
    parser.add_argument("--no-dense", action="store_true")
    parser.add_argument("--no-crosscheck", action="store_true")
    parser.add_argument("--merge", nargs="+", default=None, metavar="DIR",
                        help="only merge the work_precision.json of these runs into --out "
                             "(JSON, CSV, plots), e.g. levels run as separate processes")
    args, petsc_args = parser.parse_known_args(sys.argv[1:] if argv is None else argv)
    if args.merge:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        rows, metas, seen = [], {}, set()
        for d in args.merge:
            if str(d).endswith(".log"):  # a run stopped before its JSON: its progress lines
                data = dict(meta=dict(log=str(d)), rows=rows_from_log(Path(d)))
            else:
                data = json.loads((Path(d) / "work_precision.json").read_text())
            for r in data["rows"]:
                key = (r["method"], r["example"], r["level"], r["problem"], r["param"])
                if key not in seen:
                    seen.add(key)
                    rows.append(r)
            metas[str(d)] = data["meta"]
        (out / "work_precision.json").write_text(json.dumps(dict(meta=metas, rows=rows),
                                                            indent=1))
        with open(out / "work_precision.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        written = plot(rows, out)
        (out / "time_to_accuracy.md").write_text(time_to_accuracy(rows))
        _say(f"merged {len(rows)} rows into {out}, {len(written)} PNG, time_to_accuracy.md")
        return 0
    import petsc4py

    petsc4py.init([sys.argv[0], *petsc_args])
    print_solver_help(petsc_args)
    from mpi4py import MPI

    from orthofric.benchmarks.two_beams.study import build_scene
    from orthofric.io.summary import write_summary

    if MPI.COMM_WORLD.size != 1:
        raise SystemExit("benchmark_work_precision: run on one rank (Clarabel is serial)")
    sweeps = QUICK if args.quick else FULL
    if args.examples is None:
        args.examples = [3] if args.quick else [2, 3, 4]
    if args.quick:
        args.levels = [1]
        args.no_crosscheck = True
        args.time_limit = min(args.time_limit, 30.0)
        args.ref_rtol = max(args.ref_rtol, 1e-8)
        args.first_order_max_it = min(args.first_order_max_it, 2000)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list = []
    meta: dict = dict(command=" ".join([sys.executable, *sys.argv]), quick=args.quick,
                      started=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                      load_start=os.getloadavg(), sweeps=sweeps)
    t_all = time.perf_counter()

    def flush() -> None:
        meta["load_end"] = os.getloadavg()
        meta["total_time"] = time.perf_counter() - t_all
        write_summary(out / "work_precision.json", dict(meta=meta, rows=rows))
        with open(out / "work_precision.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else ["method"])
            w.writeheader()
            w.writerows(rows)

    for level in args.levels:
        scene = build_scene(level, "A")
        meta[f"k{level}_scene_setup_time"] = scene.setup_time
        _say(f"level {level}: scene set up in {scene.setup_time:.1f} s, "
             f"{scene.decomp.n_primal_dofs} primal dofs")
        for num in args.examples:
            ex = Example(scene, num, args)
            run_example(ex, args, LEVEL2 if level > 1 and not args.quick else sweeps, rows,
                        meta)
            ex.dual.destroy()
            flush()
            plot(rows, out)
    flush()
    written = plot(rows, out)
    (out / "time_to_accuracy.md").write_text(time_to_accuracy(rows))
    _say(f"wrote {out}/work_precision.json, .csv and {len(written)} PNG in "
         f"{time.perf_counter() - t_all:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
