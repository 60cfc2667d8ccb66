"""The dual's preconditioner in face (issue 20 item 2): F applications and the error reached
without it and with the lumped and the Dirichlet M⁻¹ (``-qps_pc none|lumped|dirichlet``), in
one run.

    PYTHONPATH=. .venv/bin/python studies/benchmark_preconditioner.py \
        --out output/benchmarks/preconditioner
    PYTHONPATH=. .venv/bin/python studies/benchmark_preconditioner.py --only hertz_strain punch

Problems (serial): the Hertz slice (``benchmarks.hertz``) in plane strain (1 + 1 subdomains,
n = 10, 20, 40, 80) and in plane stress cut into 2 + 4 subdomains (n = 10, 20, 40), each
frictionless and with Coulomb μ = 0.3; examples/punch (Coulomb and frictionless) and its
refinement n = 8 (``benchmarks.refined.refined_punch``, Coulomb); the two beams at levels 1
(cases a-d) and 2 (cases a, d), configuration A.

Each is solved at the default rtol 1e-4 with each preconditioner and once at rtol 1e-8 with
the Dirichlet one, the reference (the plane-stress slices take thousands of F without; the
stopping test is the same unpreconditioned KKT test): err_u = max over nodes ‖u - u*‖ /
max ‖u*‖. Writes
``<out>/preconditioner.json`` (every run: F applications, step types, M⁻¹ applications and
set-up time, converged, err_u, wall time), ``<out>/preconditioner.md`` (the table) and
``<out>/hertz_f.png`` (F against primal dofs on the Hertz refinements). Wall times depend on
the load of the machine (shared).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from benchmark_friction import _err_u, _frictionless, _punch_data

PCS = ("none", "lumped", "dirichlet")
RTOL, RTOL_REF = 1e-4, 1e-8
REF_PC = "dirichlet"
HERTZ = {"hertz_strain": ("strain", (1, 1), (10, 20, 40, 80)),
         "hertz_stress": ("stress", (2, 4), (10, 20, 40))}
"""name -> (plane, subdomains of cylinder and block, n)."""
GROUPS = (*HERTZ, "punch", "punch8", "two_beams1", "two_beams2")


def _say(msg: str) -> None:
    print(msg, flush=True)


def _set_pc(pc: str) -> None:
    from petsc4py import PETSc

    PETSc.Options()["qps_pc"] = pc


def _row(run, wall: float, pc: str, rtol: float) -> dict:
    res = run.result
    return dict(pc=pc, rtol=rtol, converged=bool(res.converged),
                f_mults=int(res.hessian_multiplications), outer=int(res.outer_iterations),
                steps=int(res.steps), step_types=dict(res.step_types),
                preconditioner=run.contact.preconditioner_report(), wall_s=round(wall, 2),
                dofs=run.dual.counts["primal"], dual_dofs=run.dual.counts["dual"])


def fe_problems(out: Path, only: set[str] | None) -> list[tuple[str, str, dict, Path]]:
    """(group, name, TOML data, base folder) of every problem file run."""
    from orthofric.benchmarks.hertz.mesh import HertzMesh
    from orthofric.benchmarks.hertz.problem import hertz_problem_data

    problems = []
    for group, (plane, subdomains, ns) in HERTZ.items():
        if only and group not in only:
            continue
        for n in ns:
            mesh = HertzMesh(n=n)
            path = out / f"hertz_n{n}.msh"
            if not path.exists():
                mesh.write(path)
            for mu in (0.0, 0.3):
                data = hertz_problem_data(path, mesh, plane, mu, subdomains=subdomains,
                                          out=out / "runs")
                problems.append((group, f"{group}_n{n}_mu{mu:g}", data, out))
    for group, n in (("punch", None), ("punch8", 8)):
        if only and group not in only:
            continue
        data, base = _punch_data(out, n)
        problems.append((group, f"{group}_coulomb", data, base))
        if n is None:
            problems.append((group, f"{group}_frictionless", _frictionless(data), base))
    return problems


def _solve_file(data: dict, base: Path, name: str, out: Path, pc: str, rtol: float
                ) -> tuple[dict, np.ndarray]:
    from orthofric.model.discretise import discretise
    from orthofric.model.problem import problem_from_dict
    from orthofric.run import solve_model

    d = json.loads(json.dumps(data))
    d.setdefault("solver", {})["rtol"] = rtol
    d.setdefault("output", {})["dir"] = str(out / "runs" / name)
    _set_pc(pc)
    model = discretise(problem_from_dict(d, base, name))
    t0 = time.perf_counter()
    run, u, setup = solve_model(model, monitor=False)
    return _row(run, time.perf_counter() - t0 - setup, pc, rtol), np.asarray(u.values[u.owned])


def _compare(name: str, group: str, solve) -> list[dict]:
    """The reference and each preconditioner's run of one problem: ``solve(pc, rtol)``."""
    ref_row, ref = solve(REF_PC, RTOL_REF)
    _say(f"{name}: reference {ref_row['f_mults']} F, converged {ref_row['converged']}")
    rows = []
    for pc in PCS:
        row, u = solve(pc, RTOL)
        row.update(problem=name, group=group, err_u=_err_u(u, ref),
                   reference_converged=ref_row["converged"])
        rows.append(row)
        _say(f"{name:28s} {pc:9s}: {row['f_mults']:6d} F, converged {row['converged']}, "
             f"err_u {row['err_u']:.1e}, {row['wall_s']} s, M⁻¹ {row['preconditioner']}")
    return rows


def fe_study(out: Path, only: set[str] | None) -> list[dict]:
    rows = []
    for group, name, data, base in fe_problems(out, only):
        rows += _compare(name, group, lambda pc, rtol, data=data, base=base, name=name:
                         _solve_file(data, base, name, out, pc, rtol))
    return rows


def two_beam_study(level: int) -> list[dict]:
    """Configuration A at ``level``: cases a-d (level 1) or a, d (level 2)."""
    from orthofric.benchmarks.two_beams.study import build_scene, run_case

    scene = build_scene(level, "A")
    rows = []
    for case in ("abcd" if level == 1 else "ad"):
        def solve(pc: str, rtol: float, case: str = case) -> tuple[dict, np.ndarray]:
            _set_pc(pc)
            t0 = time.perf_counter()
            run = run_case(scene, case, "ellipse", "exact", rtol, monitor=False)
            wall = time.perf_counter() - t0
            u = run.dual.recover_local(run.lam, run.contact.sticking(run.lam))
            row = _row(run, wall, pc, rtol)
            run.dual.destroy()
            return row, np.asarray(u.values[u.owned])

        rows += _compare(f"two_beams{level}_A{case}", f"two_beams{level}", solve)
    return rows


def table(rows: list[dict]) -> str:
    """Markdown: per problem, F applications and err_u for each preconditioner."""
    head = " | ".join(f"F {pc}" for pc in PCS) + " | " + " | ".join(f"err {pc}" for pc in PCS)
    lines = [f"| problem | dofs | dual | {head} |", "|---" * (3 + 2 * len(PCS)) + "|"]
    names = list(dict.fromkeys(r["problem"] for r in rows))
    for name in names:
        by = {r["pc"]: r for r in rows if r["problem"] == name}
        first = next(iter(by.values()))
        f = " | ".join(f"{by[pc]['f_mults']}" + ("" if by[pc]["converged"] else " (nc)")
                       if pc in by else "" for pc in PCS)
        e = " | ".join(f"{by[pc]['err_u']:.1e}" if pc in by else "" for pc in PCS)
        lines.append(f"| {name} | {first['dofs']:,} | {first['dual_dofs']:,} | {f} | {e} |")
    return "\n".join(lines) + "\n"


def picture(path: Path, rows: list[dict]) -> None:
    """F against primal dofs on the Hertz refinements, one line per plane, law and M⁻¹."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    styles = {"none": ("k", "o"), "lumped": ("tab:blue", "s"), "dirichlet": ("tab:red", "^")}
    for ax, group in zip(axes, HERTZ, strict=True):
        for mu, dash in (("0", "-"), ("0.3", "--")):
            for pc in PCS:
                sel = sorted((r for r in rows if r["group"] == group and r["pc"] == pc
                              and r["problem"].endswith(f"_mu{mu}")), key=lambda r: r["dofs"])
                if not sel:
                    continue
                colour, marker = styles[pc]
                ax.loglog([r["dofs"] for r in sel], [r["f_mults"] for r in sel], dash,
                          color=colour, marker=marker,
                          label=f"{pc}, " + ("frictionless" if mu == "0" else f"μ = {mu}"))
        plane, sub, _ = HERTZ[group]
        ax.set_title(f"Hertz slice, plane {plane}, {sub[0]} + {sub[1]} subdomains")
        ax.set_xlabel("primal dofs")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("F applications (rtol 1e-4)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("output/benchmarks/preconditioner"))
    ap.add_argument("--only", nargs="+", choices=GROUPS, help="a subset of the problems")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    only = set(args.only) if args.only else None
    rows = fe_study(args.out, only)
    for level in (1, 2):
        if only is None or f"two_beams{level}" in only:
            rows += two_beam_study(level)
    _set_pc("none")
    meta = dict(date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                note="serial; wall times (solve, incl. the M⁻¹ set-up) on a shared, loaded "
                     "machine", rtol=RTOL, reference_rtol=RTOL_REF)
    (args.out / "preconditioner.json").write_text(json.dumps(dict(meta=meta, runs=rows),
                                                             indent=1))
    md = table(rows)
    (args.out / "preconditioner.md").write_text(md)
    if any(r["group"] in HERTZ for r in rows):
        picture(args.out / "hertz_f.png", rows)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
