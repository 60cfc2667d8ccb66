"""Friction's inner solver before and after (issue 21 item 1): KPRGP's flat face against the
curved one (``-qps_kprgp_face flat|curved``), F applications and the error reached, in one run.

    PYTHONPATH=. .venv/bin/python studies/benchmark_friction.py --out output/benchmarks/friction
    PYTHONPATH=. .venv/bin/python studies/benchmark_friction.py --only hertz20 random60

Problems (serial): the plane-stress Hertz slice (``benchmarks.hertz``, n = 20 and 40, Coulomb
μ = 0.3), examples/punch and its refinement n = 8 (``benchmarks.refined.refined_punch``, 5,000
dofs per subdomain), each also frictionless (the cost friction is compared with); the two
beams at level 1, configurations A and B, cases a-d (Table 1); issue 21's random QP with
eccentric ellipses (``qp.testing.random_qp``: cond 1e4, eccentricity 1e3, 60 and 150 free
variables, 2 x 40 contact triples; KPRGP alone to rtol 1e-8).

Each FE problem is solved at the default rtol 1e-4 with each face, and once at rtol 1e-9 with
the curved face (the flat one does not converge on the Hertz slice at n = 40) as the
reference: err_u = max over nodes ‖u - u*‖ / max ‖u*‖. The random QPs' reference is
Clarabel's (relative 2-norm error of x). References are cached in ``<out>/ref_<name>.npy``.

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
FACES = ("flat", "curved")
RTOL, RTOL_REF = 1e-4, 1e-9
RANDOM = {"random60": dict(n_free=60, m=40, cond=1e4, ecc=1e3),
          "random150": dict(n_free=150, m=40, cond=1e4, ecc=1e3)}
"""Issue 21's eccentric random QPs (seed 1)."""


def _say(msg: str) -> None:
    print(msg, flush=True)


def _with_face(face: str) -> None:
    from petsc4py import PETSc

    PETSc.Options()["qps_kprgp_face"] = face


def _punch_data(folder: Path, n: int | None) -> tuple[dict, Path]:
    """The punch's TOML data (examples/punch, or refined to n by benchmarks.refined) and its
    folder."""
    if n is None:
        folder = ROOT / "examples" / "punch"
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
    """name -> (Problem builder for a given rtol, frictionless Problem builder)."""
    from orthofric.benchmarks.hertz.mesh import HertzMesh
    from orthofric.benchmarks.hertz.problem import hertz_problem_data
    from orthofric.model.problem import problem_from_dict

    def dict_problem(data: dict, base: Path, name: str):
        def make(rtol: float):
            d = json.loads(json.dumps(data))
            d.setdefault("solver", {})["rtol"] = rtol
            d.setdefault("output", {})["dir"] = str(out / name)
            return problem_from_dict(d, base, name)
        return make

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
        problems[name] = (dict_problem(data[0.3], out, name),
                          dict_problem(data[0.0], out, name + "_frictionless"))
    for name, n in (("punch", None), ("punch8", 8)):
        if only and name not in only:
            continue
        data, base = _punch_data(out, n)
        problems[name] = (dict_problem(data, base, name),
                          dict_problem(_frictionless(data), base, name + "_frictionless"))
    return problems


def _solve_fe(problem, face: str) -> tuple[dict, np.ndarray]:
    from orthofric.model.discretise import discretise
    from orthofric.run import solve_model

    _with_face(face)
    model = discretise(problem)
    t0 = time.perf_counter()
    run, u, setup = solve_model(model, monitor=False)
    res = run.result
    row = dict(face=face, converged=bool(res.converged),
               f_mults=int(res.hessian_multiplications), steps=int(res.steps),
               outer=int(res.outer_iterations), step_types=dict(res.step_types),
               wall_s=round(time.perf_counter() - t0 - setup, 2), dofs=run.dual.counts["primal"],
               dual_dofs=run.dual.counts["dual"])
    return row, np.asarray(u.values[u.owned])


def _err_u(u: np.ndarray, ref: np.ndarray) -> float:
    return float(np.linalg.norm(u - ref, axis=1).max() / np.linalg.norm(ref, axis=1).max())


def fe_study(out: Path, only: set[str] | None) -> list[dict]:
    rows = []
    for name, (coulomb, frictionless) in fe_problems(out, only).items():
        ref_path = out / f"ref_{name}.npy"
        if ref_path.exists():
            ref = np.load(ref_path)
        else:
            row, ref = _solve_fe(coulomb(RTOL_REF), "curved")
            _say(f"{name}: reference (curved, rtol {RTOL_REF:g}): {row['f_mults']} F, "
                 f"converged {row['converged']}")
            np.save(ref_path, ref)
        for law, make in (("frictionless", frictionless), ("coulomb", coulomb)):
            for face in FACES:
                row, u = _solve_fe(make(RTOL), face)
                row.update(problem=name, law=law, rtol=RTOL,
                           err_u=_err_u(u, ref) if law == "coulomb" else None)
                rows.append(row)
                _say(f"{name:8s} {law:12s} {face:6s}: {row['f_mults']:6d} F, converged "
                     f"{row['converged']}, err_u {row['err_u']}, {row['wall_s']} s, "
                     f"{row['step_types']}")
    return rows


def two_beam_study(out: Path) -> list[dict]:
    """Level 1, configurations A and B, cases a-d, each face; error against rtol 1e-9."""
    from orthofric.benchmarks.two_beams.study import build_scene, run_case

    rows = []
    for config in ("A", "B"):
        scene = build_scene(1, config)
        for case in "abcd":
            ref_path = out / f"ref_two_beams_{config}{case}.npy"
            runs = {}
            for face, rtol in (("curved", RTOL_REF), *((f, RTOL) for f in FACES)):
                if face == "curved" and rtol == RTOL_REF and ref_path.exists():
                    continue
                _with_face(face)
                t0 = time.perf_counter()
                run = run_case(scene, case, "ellipse", "exact", rtol)
                wall = time.perf_counter() - t0
                u = run.dual.recover_local(run.lam, run.contact.sticking(run.lam))
                runs[face, rtol] = (run, wall, np.asarray(u.values[u.owned]))
                if rtol == RTOL_REF:
                    np.save(ref_path, runs[face, rtol][2])
            ref = np.load(ref_path)
            for face in FACES:
                run, wall, u = runs[face, RTOL]
                res = run.result
                rows.append(dict(problem=f"two_beams_{config}", law=case, face=face, rtol=RTOL,
                                 converged=bool(res.converged),
                                 f_mults=int(res.hessian_multiplications),
                                 steps=int(res.steps), outer=int(res.outer_iterations),
                                 step_types=dict(res.step_types), wall_s=round(wall, 2),
                                 err_u=_err_u(u, ref)))
                _say(f"two beams {config}{case} {face:6s}: {res.hessian_multiplications:5d} F, "
                     f"err_u {rows[-1]['err_u']:.2e}")
    return rows


def random_study() -> list[dict]:
    """KPRGP alone to rtol 1e-8 on issue 21's eccentric random QPs, each face."""
    from orthofric.qp.testing import clarabel_solve, random_qp
    from orthofric.qp.testing import solve as qp_solve

    rows = []
    for name, spec in RANDOM.items():
        gq = random_qp(seed=1, **spec)
        ref = clarabel_solve(gq)
        for face in FACES:
            t0 = time.perf_counter()
            x, res, _ = qp_solve(gq, rtol=1e-8, kprgp_face=face, max_it=100000)
            rows.append(dict(problem=name, law="qp", face=face, rtol=1e-8,
                             converged=bool(res.converged),
                             f_mults=int(res.hessian_multiplications),
                             step_types=dict(cg=res.n_cg, expansion=res.n_expansion,
                                             proportioning=res.n_proportioning,
                                             newton=res.n_newton, newton_cg=res.n_newton_cg),
                             wall_s=round(time.perf_counter() - t0, 2),
                             err_x=float(np.linalg.norm(x - ref) / np.linalg.norm(ref)), **spec))
            _say(f"{name} {face:6s}: {res.hessian_multiplications} A, err_x "
                 f"{rows[-1]['err_x']:.1e}")
    return rows


def table(rows: list[dict]) -> str:
    """Markdown: per problem and law, F applications flat -> curved and the errors."""
    lines = ["| problem | law | F flat | F curved | err flat | err curved | frictionless F |",
             "|---|---|---|---|---|---|---|"]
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
        by = {r["face"]: r for r in rows if (r["problem"], r["law"]) == (prob, law)}
        free = [r for r in rows if (r["problem"], r["law"]) == (prob, "frictionless")]
        lines.append(f"| {prob} | {law} | {cell(by.get('flat'), 'f_mults')} | "
                     f"{cell(by.get('curved'), 'f_mults')} | {cell(by.get('flat'), 'err')} | "
                     f"{cell(by.get('curved'), 'err')} | "
                     + " / ".join(f"{r['f_mults']}" for r in free) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("output/benchmarks/friction"))
    names = ("hertz20", "hertz40", "punch", "punch8", "two_beams", *RANDOM)
    ap.add_argument("--only", nargs="+", choices=names, help="a subset of the problems")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    only = set(args.only) if args.only else None
    rows = []
    if only is None or only & set(RANDOM):
        rows += [r for r in random_study() if only is None or r["problem"] in only]
    if only is None or only & {"hertz20", "hertz40", "punch", "punch8"}:
        rows += fe_study(args.out, only)
    if only is None or "two_beams" in only:
        rows += two_beam_study(args.out)
    meta = dict(date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                note="serial; wall times on a shared (loaded) machine", rtol=RTOL,
                reference_rtol=RTOL_REF)
    (args.out / "friction.json").write_text(json.dumps(dict(meta=meta, runs=rows), indent=1))
    md = table(rows)
    (args.out / "friction.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
