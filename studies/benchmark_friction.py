"""Friction's inner solver before and after, in one run: F applications and the error reached
with main's settings of da42ca0 (before: the projected expansion and the carried sliding pairs
of issue 21's first pass) and with those of now (after: also the slip test on the fixed
point's error bound with a predicted last step solved to the final tolerance at once,
``contact_qp.CONTRACTION_TEST``; each step's tolerance at most 10x tighter than the step
before's, ``contact_qp.ADAPTIVE_MAX_TIGHTEN``; a Newton step where CG on the flat face
stagnates, ``kprgp.STAGNATION_STEPS``), with the frictionless solve friction is compared
with, and issue 21's targets (``TARGETS``) checked against the after column. "Before" is
this code with the three levers off (module constants, ``_with``): main da42ca0's counts on
the FE problems; the random QP is built with one OpenBLAS thread now (``random_spd``), on
which da42ca0 needs 887 A (803 when it was built with two).

    PYTHONPATH=. .venv/bin/python studies/benchmark_friction.py --out output/benchmarks/friction
    PYTHONPATH=. .venv/bin/python studies/benchmark_friction.py --only punch random150

Problems (serial): the plane-stress Hertz slice (``benchmarks.hertz``, n = 20 and 40, Coulomb
μ = 0.3), examples/punch, examples/half_cylinder and the punch refined to n = 8
(``benchmarks.refined.refined_punch``, 5,000 dofs per subdomain), each also frictionless;
the two beams at level 1, configurations A and B, cases a-d (Table 1); issue 21's random QP
with eccentric ellipses (``qp.testing.random_qp``: cond 1e4, eccentricity 1e3, 60 and 150 free
variables, 2 x 40 contact triples; KPRGP alone to rtol 1e-8).

Each FE problem is solved at the default rtol 1e-4 with each setting, and once at rtol 1e-9
with the settings after as the reference: err_u = max over nodes ‖u - u*‖ / max ‖u*‖. The
random QPs' reference is Clarabel's (relative 2-norm error of x). References are cached in
``<out>/ref_<name>.npy``. The dual of each problem is built once for all its solves.

Writes ``<out>/friction.json`` (every run: F applications, step types, converged, error, wall
time) and ``<out>/friction.md`` (the table). Wall times depend on the load of the machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = {"before": dict(contraction=False, tighten=0.0, stagnation=2**62), "after": None}
"""The compared settings: ``contact_qp.CONTRACTION_TEST``, ``contact_qp.ADAPTIVE_MAX_TIGHTEN``
(0: no bound) and ``kprgp.STAGNATION_STEPS`` (2**62: never); after (None) = the package's
defaults. Both with the default ``-qps_kprgp_expansion projected`` and carried sliding
pairs."""
TARGETS = {("punch", "coulomb"): "2x frictionless", ("random150", "qp"): 800,
           ("two_beams_A", "a"): 49, ("two_beams_A", "b"): 99, ("two_beams_A", "c"): 100,
           ("two_beams_A", "d"): 134, ("two_beams_B", "a"): 102, ("two_beams_B", "b"): 150,
           ("two_beams_B", "c"): 158, ("two_beams_B", "d"): 132}
"""Issue 21's F-count targets: the punch within 2x its frictionless count, the random QP
(n 150) at most 800 A, the two beams' Table 1 (level 1) no higher than at f510faf."""
RTOL, RTOL_REF = 1e-4, 1e-9
RANDOM = {"random60": dict(n_free=60, m=40, cond=1e4, ecc=1e3),
          "random150": dict(n_free=150, m=40, cond=1e4, ecc=1e3)}
"""Issue 21's eccentric random QPs (seed 1)."""


def _say(msg: str) -> None:
    print(msg, flush=True)


_DEFAULTS: dict = {}


def _with(setting: str) -> bool:
    """Set the levers of ``setting`` (module constants; the defaults are read at the first
    call); returns the carry (always on)."""
    from orthofric.friction import contact_qp
    from orthofric.qp import kprgp

    if not _DEFAULTS:
        _DEFAULTS.update(contraction=contact_qp.CONTRACTION_TEST,
                         tighten=contact_qp.ADAPTIVE_MAX_TIGHTEN,
                         stagnation=kprgp.STAGNATION_STEPS)
    lev = SETTINGS[setting] or _DEFAULTS
    contact_qp.CONTRACTION_TEST = lev["contraction"]
    contact_qp.ADAPTIVE_MAX_TIGHTEN = lev["tighten"]
    kprgp.STAGNATION_STEPS = lev["stagnation"]
    return True


def _punch_data(folder: Path, n: int | None, example: str = "punch") -> tuple[dict, Path]:
    """The TOML data of an example (examples/<example>), or the punch refined to n by
    benchmarks.refined, and its folder."""
    if n is None:
        folder = ROOT / "examples" / example
        path = folder / "problem.toml"
    else:
        from orthofric.benchmarks.refined import refined_punch

        path, _ = refined_punch(folder / f"punch_n{n}", n, 5000)
        folder = path.parent
    return tomllib.loads(path.read_text()), folder


def _frictionless(data: dict) -> dict:
    """The same data with frictionless contacts."""
    data = json.loads(json.dumps(data))
    for c in data["contact"]:
        c["law"] = "frictionless"
        for key in ("friction", "axis"):
            c.pop(key, None)
    return data


def fe_problems(out: Path, only: set[str] | None) -> dict:
    """name -> {"coulomb": Problem, "frictionless": Problem}."""
    from orthofric.benchmarks.hertz.mesh import HertzMesh
    from orthofric.benchmarks.hertz.problem import hertz_problem_data
    from orthofric.model.problem import problem_from_dict

    def problem(data: dict, base: Path, name: str):
        d = json.loads(json.dumps(data))
        d.setdefault("output", {})["dir"] = str(out / name)
        return problem_from_dict(d, base, name)

    problems = {}
    for n in (20, 40):
        name = f"hertz{n}"
        if only and name not in only:
            continue
        mesh = HertzMesh(n=n)
        path = out / f"hertz_n{n}.msh"
        if not path.exists():
            mesh.write(path)
        data = {mu: hertz_problem_data(path, mesh, "stress", mu, out=out / name)
                for mu in (0.3, 0.0)}
        problems[name] = {"coulomb": problem(data[0.3], out, name),
                          "frictionless": problem(data[0.0], out, name + "_frictionless")}
    for name, n, example in (("punch", None, "punch"), ("half_cylinder", None, "half_cylinder"),
                             ("punch8", 8, "punch")):
        if only and name not in only:
            continue
        data, base = _punch_data(out, n, example)
        problems[name] = {"coulomb": problem(data, base, name),
                          "frictionless": problem(_frictionless(data), base,
                                                  name + "_frictionless")}
    return problems


class _FESolver:
    """One problem discretised and its dual built once, solved with any setting and rtol."""

    def __init__(self, problem) -> None:
        from orthofric.feti.dual import DualProblem
        from orthofric.feti.kplus import SubdomainSolvers
        from orthofric.model.discretise import discretise

        self.model = discretise(problem)
        self.settings = problem.solver
        solvers = SubdomainSolvers(self.model.decomp, self.model.loads,
                                   kplus=self.settings.kplus)
        self.dual = DualProblem(solvers, self.model.contact_rows)

    def solve(self, setting: str, rtol: float) -> tuple[dict, np.ndarray]:
        from orthofric.friction.solve import solve_dual

        carry = _with(setting)
        t0 = time.perf_counter()
        run = solve_dual(self.dual, self.model.case, self.settings.constraints,
                         self.settings.variant, rtol, monitor=False,
                         stopping=self.settings.stopping, carry=carry)
        wall = time.perf_counter() - t0
        u = self.dual.recover_local(run.lam, run.contact.sticking(run.lam))
        res = run.result
        row = dict(setting=setting, converged=bool(res.converged),
                   f_mults=int(res.hessian_multiplications), steps=int(res.steps),
                   outer=int(res.outer_iterations), step_types=dict(res.step_types),
                   wall_s=round(wall, 2), dofs=self.dual.counts["primal"],
                   dual_dofs=self.dual.counts["dual"])
        return row, np.asarray(u.values[u.owned])


def _err_u(u: np.ndarray, ref: np.ndarray) -> float:
    return float(np.linalg.norm(u - ref, axis=1).max() / np.linalg.norm(ref, axis=1).max())


def fe_study(out: Path, only: set[str] | None) -> list[dict]:
    rows = []
    for name, laws in fe_problems(out, only).items():
        for law, problem in laws.items():
            solver = _FESolver(problem)
            ref = None
            if law == "coulomb":
                ref_path = out / f"ref_{name}.npy"
                if ref_path.exists():
                    ref = np.load(ref_path)
                else:
                    row, ref = solver.solve("after", RTOL_REF)
                    _say(f"{name}: reference (after, rtol {RTOL_REF:g}): {row['f_mults']} F, "
                         f"converged {row['converged']}")
                    np.save(ref_path, ref)
            for setting in SETTINGS:
                row, u = solver.solve(setting, RTOL)
                row.update(problem=name, law=law, rtol=RTOL,
                           err_u=_err_u(u, ref) if ref is not None else None)
                rows.append(row)
                _say(f"{name:13s} {law:12s} {setting:6s}: {row['f_mults']:6d} F, converged "
                     f"{row['converged']}, err_u {row['err_u']}, {row['wall_s']} s, "
                     f"{row['step_types']}")
    return rows


def two_beam_study(out: Path) -> list[dict]:
    """Level 1, configurations A and B, cases a-d, each setting; error against rtol 1e-9."""
    from orthofric.benchmarks.two_beams.cases import get_friction_case
    from orthofric.benchmarks.two_beams.study import build_scene
    from orthofric.feti.dual import DualProblem
    from orthofric.friction.solve import solve_dual

    rows = []
    for config in ("A", "B"):
        scene = build_scene(1, config)
        for case in "abcd":
            law = get_friction_case(case)
            dual = DualProblem(scene.solvers, scene.rows_of(law))
            ref_path = out / f"ref_two_beams_{config}{case}.npy"
            runs = {}
            for setting, rtol in (("after", RTOL_REF), *((s, RTOL) for s in SETTINGS)):
                if rtol == RTOL_REF and ref_path.exists():
                    continue
                carry = _with(setting)
                t0 = time.perf_counter()
                run = solve_dual(dual, law, "ellipse", "exact", rtol, monitor=False,
                                 carry=carry)
                wall = time.perf_counter() - t0
                u = dual.recover_local(run.lam, run.contact.sticking(run.lam))
                runs[setting, rtol] = (run, wall, np.asarray(u.values[u.owned]))
                if rtol == RTOL_REF:
                    np.save(ref_path, runs[setting, rtol][2])
            ref = np.load(ref_path)
            for setting in SETTINGS:
                run, wall, u = runs[setting, RTOL]
                res = run.result
                rows.append(dict(problem=f"two_beams_{config}", law=case, setting=setting,
                                 rtol=RTOL, converged=bool(res.converged),
                                 f_mults=int(res.hessian_multiplications),
                                 steps=int(res.steps), outer=int(res.outer_iterations),
                                 step_types=dict(res.step_types), wall_s=round(wall, 2),
                                 err_u=_err_u(u, ref)))
                _say(f"two beams {config}{case} {setting:6s}: "
                     f"{res.hessian_multiplications:5d} F, err_u {rows[-1]['err_u']:.2e}")
            dual.destroy()
    return rows


def random_study() -> list[dict]:
    """KPRGP alone to rtol 1e-8 on issue 21's eccentric random QPs, each setting."""
    from orthofric.qp.testing import clarabel_solve, random_qp
    from orthofric.qp.testing import solve as qp_solve

    rows = []
    for name, spec in RANDOM.items():
        gq = random_qp(seed=1, **spec)
        ref = clarabel_solve(gq)
        for setting in SETTINGS:
            _with(setting)
            t0 = time.perf_counter()
            x, res, _ = qp_solve(gq, rtol=1e-8, max_it=100000)
            rows.append(dict(problem=name, law="qp", setting=setting, rtol=1e-8,
                             converged=bool(res.converged),
                             f_mults=int(res.hessian_multiplications),
                             step_types=dict(cg=res.n_cg, expansion=res.n_expansion,
                                             proportioning=res.n_proportioning,
                                             newton=res.n_newton, newton_cg=res.n_newton_cg,
                                             expansion_rejected=res.n_expansion_rejected),
                             wall_s=round(time.perf_counter() - t0, 2),
                             err_x=float(np.linalg.norm(x - ref) / np.linalg.norm(ref)), **spec))
            _say(f"{name} {setting:6s}: {res.hessian_multiplications} A, err_x "
                 f"{rows[-1]['err_x']:.1e}")
    return rows


def _target(prob: str, law: str, after: dict | None, free: list[dict]) -> str:
    """Issue 21's target of a row (``TARGETS``) and whether the after column meets it."""
    goal = TARGETS.get((prob, law))
    if goal is None or after is None:
        return ""
    if goal == "2x frictionless":
        ref = [r for r in free if r["setting"] == "after"]
        if not ref:
            return ""
        goal = 2 * ref[0]["f_mults"]
    met = after["converged"] and after["f_mults"] <= goal
    return f"<= {goal}: {'met' if met else 'missed'}"


def table(rows: list[dict]) -> str:
    """Markdown: per problem and law, F applications before -> after, the errors and the
    frictionless F applications (before / after)."""
    lines = ["| problem | law | F before | F after | err before | err after | "
             "frictionless F (before / after) | target (after) |",
             "|---|---|---|---|---|---|---|---|"]
    keys = []
    for r in rows:
        if (r["problem"], r["law"]) not in keys and r["law"] != "frictionless":
            keys.append((r["problem"], r["law"]))

    def cell(r: dict | None, key: str) -> str:
        if r is None:
            return ""
        if key == "f_mults":
            return f"{r['f_mults']}" + ("" if r["converged"] else " (not converged)")
        err = r.get("err_u", r.get("err_x"))
        return "" if err is None else f"{err:.1e}"

    for prob, law in keys:
        by = {r["setting"]: r for r in rows if (r["problem"], r["law"]) == (prob, law)}
        free = [r for r in rows if (r["problem"], r["law"]) == (prob, "frictionless")]
        lines.append(f"| {prob} | {law} | {cell(by.get('before'), 'f_mults')} | "
                     f"{cell(by.get('after'), 'f_mults')} | {cell(by.get('before'), 'err')} | "
                     f"{cell(by.get('after'), 'err')} | "
                     + " / ".join(f"{r['f_mults']}" for r in free) + " | "
                     + _target(prob, law, by.get("after"), free) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("output/benchmarks/friction"))
    fe = ("hertz20", "hertz40", "punch", "half_cylinder", "punch8")
    names = (*fe, "two_beams", *RANDOM)
    ap.add_argument("--only", nargs="+", choices=names, help="a subset of the problems")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    only = set(args.only) if args.only else None
    rows = []
    if only is None or only & set(RANDOM):
        rows += [r for r in random_study() if only is None or r["problem"] in only]
    if only is None or only & set(fe):
        rows += fe_study(args.out, only)
    if only is None or "two_beams" in only:
        rows += two_beam_study(args.out)
    meta = dict(date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                note="serial; wall times on a shared (loaded) machine", rtol=RTOL,
                reference_rtol=RTOL_REF,
                settings={k: v or dict(_DEFAULTS) for k, v in SETTINGS.items()})
    (args.out / "friction.json").write_text(json.dumps(dict(meta=meta, runs=rows), indent=1))
    md = table(rows)
    (args.out / "friction.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
