"""The Hertz line contact (Johnson, Contact Mechanics §4.2) on the one-element-thick slice of
a half-cylinder on a block: the pressure profile p(x) against Johnson's, frictionless and
with Coulomb friction, on meshes with n elements across the design contact width 2a.

    PYTHONPATH=. .venv/bin/python studies/hertz.py --out output/hertz
    PYTHONPATH=. .venv/bin/python studies/hertz.py --plane stress --n 10 --friction 0 \
        --out output/hertz_stress

Writes ``hertz.json`` (per run: dofs, F applications, P, a and p0 measured and Johnson's,
their relative errors), ``pressure_<plane>.png`` (p/p0 against x/a, Johnson's curve and each
n), ``friction_<plane>.png`` (frictionless and Coulomb pressures and the Coulomb shear on the
finest mesh where all converged) and the meshes (.msh). Plane strain (u_y = 0 on every
node) is Johnson's case and the default; it converges in a few dozen F applications because
those dofs are eliminated from K (``[solver] dirichlet = "K"``; as rows of B, the TFETI
choice, it needed 9,467 F at n = 10 and did not converge at n = 20). ``--plane stress``
frees the y faces.
"""

from __future__ import annotations

from mpi4py import MPI

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from orthofric.benchmarks.hertz.mesh import HertzMesh
from orthofric.benchmarks.hertz.study import run_hertz


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, nargs="+", default=[10, 20, 40],
                        help="elements across the design contact width 2a (default 10 20 40)")
    parser.add_argument("--plane", default="strain", choices=("stress", "strain"),
                        help="free y faces (stress) or u_y = 0 on them (strain, default)")
    parser.add_argument("--friction", type=float, nargs="+", default=[0.0, 0.3],
                        help="Coulomb coefficients, 0 frictionless (default 0 0.3)")
    parser.add_argument("--a-over-R", type=float, default=None,
                        help="design half-width over the radius R = 0.05 m (default 0.05, "
                             "the HertzMesh default)")
    parser.add_argument("--rtol", type=float, default=1e-4, help="solver tolerance")
    parser.add_argument("--no-pictures", action="store_true", help="skip the PNG pictures")
    parser.add_argument("--out", default="output/hertz", help="output folder")
    args = parser.parse_args(argv)
    if any(n < 2 for n in args.n):
        parser.error(f"--n: expected integers >= 2, got {args.n}")
    if any(f < 0 for f in args.friction):
        parser.error(f"--friction: expected coefficients >= 0, got {args.friction}")
    if args.a_over_R is not None and not 0 < args.a_over_R < 0.3:
        parser.error(f"--a-over-R: expected a ratio in (0, 0.3), got {args.a_over_R}")
    return args


def _pressure_picture(path: Path, runs: list, plane: str) -> None:
    """p/p0 against x/a (Johnson's a and p0 for each run's P), every n, frictionless."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    s = np.linspace(-1, 1, 401)
    ax.plot(s, np.sqrt(1 - s * s), "k-", lw=1.5, label="Johnson: p0 sqrt(1 - x²/a²)")
    for r, prof, hertz in runs:
        ax.plot(prof.x / hertz.a, prof.p / hertz.p0, "o-", ms=3, lw=0.8,
                label=f"n = {r.n}: p0 {100 * r.p0_error:+.2f} %, a {100 * r.a_error:+.2f} %, "
                      f"{r.hessian_multiplications} F" + ("" if r.converged else ", NOT converged"))
    ax.set_xlim(-1.6, 1.6)
    ax.set_ylim(-0.05, 1.15)
    ax.set_xlabel("x / a (Johnson's a for the measured P)")
    ax.set_ylabel("p / p0")
    ax.set_title(f"Hertz line contact, plane {plane}, frictionless: nodal λ_ν / ω")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower center")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _friction_picture(path: Path, runs: list, plane: str) -> None:
    """Pressure of every friction coefficient on one mesh, and its shear traction."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    s = np.linspace(-1, 1, 401)
    ax.plot(s, np.sqrt(1 - s * s), "k-", lw=1.5, label="Johnson p / p0")
    for (r, prof, hertz), mark in zip(runs, ("o", "x", "s", "^"), strict=False):
        label = "frictionless" if r.friction == 0 else f"μ = {r.friction:g}"
        label += "" if r.converged else f" (NOT converged, {r.hessian_multiplications} F)"
        ax.plot(prof.x / hertz.a, prof.p / hertz.p0, mark + "-", ms=4, lw=0.8,
                label=f"{label}: p / p0")
        if r.friction > 0:
            ax.plot(prof.x / hertz.a, prof.q / hertz.p0, mark + "--", ms=4, lw=0.8,
                    label=f"{label}: q_x / p0 (Hertz: 0)")
    ax.set_xlim(-1.6, 1.6)
    ax.set_xlabel("x / a")
    ax.set_ylabel("traction / p0")
    ax.set_title(f"Hertz line contact, plane {plane}, n = {runs[0][0].n}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="center")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    comm = MPI.COMM_WORLD
    out = Path(args.out)
    R = HertzMesh().R
    results = {}
    for mu in args.friction:
        for n in args.n:
            mesh = (HertzMesh(n=n) if args.a_over_R is None
                    else HertzMesh(R=R, a=args.a_over_R * R, n=n))
            got = run_hertz(mesh, out, args.plane, mu, rtol=args.rtol, comm=comm)
            if got is not None:
                r = got[0]
                results[mu, n] = got
                print(f"plane {args.plane}, mu {mu:g}, n {n}: {r.primal_dofs} primal dofs, "
                      f"{r.dual_dofs} dual ({r.dirichlet_rows} Dirichlet rows), converged "
                      f"{r.converged}, {r.hessian_multiplications} F applications; P "
                      f"{r.P:.4e} N/m, p0 {r.p0:.4e} Pa ({100 * r.p0_error:+.2f} %), a "
                      f"{r.a:.4e} m ({100 * r.a_error:+.2f} %)", flush=True)
    if comm.rank != 0:
        return 0
    records = [r.record() for r, _, _ in results.values()]
    (out / "hertz.json").write_text(json.dumps(dict(
        plane=args.plane, R=R, a_johnson_over_R=records[0]["a_johnson"] / R if records else None,
        runs=records), indent=1))
    if not args.no_pictures:
        first = args.friction[0]
        _pressure_picture(out / f"pressure_{args.plane}.png",
                          [results[first, n] for n in args.n], args.plane)
        if len(args.friction) > 1:  # on the finest mesh where every case converged
            done = [n for n in args.n if all(results[mu, n][0].converged
                                              for mu in args.friction)]
            finest = max(done or args.n)
            _friction_picture(out / f"friction_{args.plane}.png",
                              [results[mu, finest] for mu in args.friction], args.plane)
    print(f"wrote {out / 'hertz.json'}")
    return 0 if all(r["converged"] for r in records) else 2


if __name__ == "__main__":
    sys.exit(main())
