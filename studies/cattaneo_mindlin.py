"""Cattaneo–Mindlin on the Hertz slice (Johnson, Contact Mechanics §7.1-7.2): a cylinder
pressed onto a block by P, then its top moved along x (displacement control, Q read from the
top's reaction) through a load history in which friction acts on the slip of each step.

    PYTHONPATH=. .venv/bin/python studies/cattaneo_mindlin.py --out output/cattaneo_mindlin

1. Calibration: press, then the top moved in equal steps to about the shift of gross sliding;
   Q(shift) of that monotonic loading gives the shifts of Q/(μP) = 0.25, 0.5, 0.75.
2. The history: press; load to those three shifts; unload to minus the last one; reload to it.
   At the three loads the stick half-width c is compared with a sqrt(1 - Q/(μP)) (Johnson's a
   for the measured P) and the shear traction with q(x) of ``closed_form.CattaneoMindlin``;
   the loop of Q against the top's shift is drawn with the Masing branches predicted from
   the loading curve (unloading: Q* - 2 Q_load((s* - s)/2); reloading symmetrically).

Plane strain by default (u_y = 0 on every node, eliminated from K: ``[solver] dirichlet``),
``--plane stress`` for the free y faces. The QP solves may take up to 100000 inner iterations
(``SOLVER_OPTIONS``): on the plane-stress slice, with Dirichlet rows in B, the Tresca solves
near Q/(μP) = 0.75 stopped unconverged at the default cap of 10000 (n = 20: single steps took
up to 39000 F). The cost in F applications is not the subject here.
Writes ``cattaneo_mindlin.json``, ``stick_zone.png``, ``shear_profile.png`` and
``hysteresis.png``.
"""

from __future__ import annotations

from mpi4py import MPI

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from orthofric.benchmarks.hertz.cattaneo_mindlin import run_history
from orthofric.benchmarks.hertz.closed_form import CattaneoMindlin
from orthofric.benchmarks.hertz.mesh import HertzMesh
from orthofric.benchmarks.hertz.problem import approach, hertz_problem, johnson

TARGETS = (0.25, 0.5, 0.75)
"""Q/(μP) of the three loads."""

SOLVER_OPTIONS = {"qps_max_it": "100000"}
"""PETSc options of the study's solves (see the module docstring)."""


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=20,
                        help="elements across the design contact width 2a (default 20)")
    parser.add_argument("--mu", type=float, default=0.3, help="friction coefficient (0.3)")
    parser.add_argument("--plane", choices=("strain", "stress"), default="strain",
                        help="u_y = 0 on every node (strain, default) or free y faces (stress)")
    parser.add_argument("--calibration-steps", type=int, default=8,
                        help="steps of the calibration loading (default 8)")
    parser.add_argument("--loop-steps", type=int, default=6,
                        help="steps of the unloading and of the reloading (default 6)")
    parser.add_argument("--rtol", type=float, default=1e-4, help="solver tolerance")
    parser.add_argument("--no-pictures", action="store_true", help="skip the PNG pictures")
    parser.add_argument("--out", default="output/cattaneo_mindlin", help="output folder")
    args = parser.parse_args(argv)
    if args.n < 4 or args.calibration_steps < 2 or args.loop_steps < 2:
        parser.error("--n >= 4, --calibration-steps >= 2, --loop-steps >= 2 expected")
    if not args.mu > 0:
        parser.error(f"--mu: expected a positive coefficient, got {args.mu}")
    return args


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def stick_picture(path: Path, loads: list[dict], h: float, plane: str) -> None:
    """c/a against Q/(μP): the closed form and the measured stick half-widths, ± one element."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    r = np.linspace(0, 1, 201)
    ax.plot(r, np.sqrt(1 - r), "k-", lw=1.5, label="Cattaneo–Mindlin: c/a = √(1 − Q/(μP))")
    ratio = np.array([d["Q_over_muP"] for d in loads])
    c = np.array([d["c_over_a"] for d in loads])
    band = h / loads[0]["a_johnson"]
    ax.errorbar(ratio, c, yerr=band, fmt="o", ms=5, capsize=4,
                label=f"slice: stick nodes (bars: one element h/a = {band:.3f})")
    ax.set_xlabel("Q / (μ P)")
    ax.set_ylabel("c / a (a: Johnson's for the measured P)")
    ax.set_title(f"Stick zone under a tangential load after the normal one (plane {plane})")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def shear_picture(path: Path, loads: list[dict], profiles: list, mu: float, plane: str
                  ) -> None:
    """q/(μ p0) against x/a at each load: the closed form (lines) and the nodal shear
    (markers, the traction pushing the cylinder back, sign along Q)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9.5, 4.5))
    for d, prof, colour in zip(loads, profiles, ("C0", "C1", "C2"), strict=False):
        hertz = d["hertz"]
        cm = CattaneoMindlin(hertz, mu, d["Q"])
        s = np.linspace(-1.3, 1.3, 521)
        ax.plot(s, cm.shear(s * hertz.a) / (mu * hertz.p0), "-", color=colour, lw=1.2,
                label=f"Q/(μP) = {d['Q_over_muP']:.3f}: closed form")
        ax.plot(prof.x / hertz.a, -prof.q / (mu * hertz.p0), "o", color=colour, ms=3.5,
                label="slice (nodal λ_t / ω)")
    s = np.linspace(-1, 1, 201)
    ax.plot(s, np.sqrt(1 - s * s), "k:", lw=1, label="μ p(x) (sliding limit)")
    ax.set_xlim(-1.4, 1.4)
    ax.set_xlabel("x / a")
    ax.set_ylabel("q / (μ p0)")
    ax.set_title(f"Cattaneo–Mindlin shear traction (plane {plane} slice)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def masing(shift_load: np.ndarray, q_load: np.ndarray, s_star: float, q_star: float,
           s: np.ndarray, direction: int) -> np.ndarray:
    """Masing's branch from (s*, Q*) of the monotonic loading curve Q_load(s) (odd):
    Q = Q* - 2 direction Q_load(direction (s* - s)/2)."""
    curve = np.interp(np.abs((s_star - s) / 2), shift_load, q_load)
    return q_star - 2 * direction * curve


def loop(history: list, calibration: list, mu: float) -> dict:
    """The loop of the history (after the press) against Masing's branches from the
    calibration's loading curve: shifts, Q/(μP) measured and predicted on each branch, the
    largest difference (in μP) and k0, the initial tangential stiffness (N/m per m)."""
    cal_s = np.array([0.0] + [s.shift for s in calibration[1:]])
    cal_q = np.array([0.0] + [s.Q for s in calibration[1:]])
    P = history[0].P
    s = np.array([st.shift for st in history[1:]])
    q = np.array([st.Q for st in history[1:]])
    k = int(np.argmax(s))
    bottom = k + int(np.argmin(s[k:]))
    predicted = np.full(len(s), np.nan)
    predicted[:k + 1] = np.interp(s[:k + 1], cal_s, cal_q)
    predicted[k:bottom + 1] = masing(cal_s, cal_q, s[k], q[k], s[k:bottom + 1], 1)
    predicted[bottom:] = masing(cal_s, cal_q, s[bottom], q[bottom], s[bottom:], -1)
    return dict(shift=s, Q=q / (mu * P), masing=predicted / (mu * P), k=k, bottom=bottom,
                cal_shift=cal_s, cal_Q=cal_q / (mu * P), k0=float(cal_q[1] / cal_s[1]),
                masing_max_error=float(np.nanmax(np.abs(q - predicted)) / (mu * P)),
                curve=(cal_s, cal_q), P=P)


def loop_picture(path: Path, lp: dict, mu: float, delta: float, plane: str) -> None:
    """Q/(μP) against the top's shift/δ over the loop (left), and Q - k0 s (right: the loop
    without its elastic slope, k0 the initial stiffness), with the monotonic loading of the
    calibration and Masing's branches predicted from it."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    s, q, k, bottom = lp["shift"], lp["Q"], lp["k"], lp["bottom"]
    elastic = lp["k0"] / (mu * lp["P"])  # Q/(μP) per m of shift
    cal_s, cal_q = lp["curve"]
    for ax, minus in ((axes[0], 0.0), (axes[1], elastic)):
        ax.plot(lp["cal_shift"] / delta, lp["cal_Q"] - minus * lp["cal_shift"], "k--", lw=1,
                label="monotonic loading (calibration)")
        for a, b, direction, label in ((k, bottom, 1, "Masing: unloading"),
                                       (bottom, len(s) - 1, -1, "Masing: reloading")):
            grid = np.linspace(s[a], s[b], 100)
            branch = masing(cal_s, cal_q, s[a], q[a] * mu * lp["P"], grid, direction)
            ax.plot(grid / delta, branch / (mu * lp["P"]) - minus * grid, ":", lw=2,
                    label=label)
        ax.plot(s / delta, q - minus * s, "o-", ms=4, lw=1, label="slice: load history")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.axvline(0, color="0.6", lw=0.6)
        ax.set_xlabel("shift of the cylinder's top / δ")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("Q / (μ P)")
    axes[1].set_ylabel("(Q − k₀ s) / (μ P)")
    axes[0].set_title("Q against the shift")
    axes[1].set_title(f"the same less the initial slope k₀ (Masing within "
                      f"{lp['masing_max_error']:.3f} μP)")
    axes[1].legend(fontsize=8, loc="best")
    fig.suptitle("Unloading and reloading after Q = 0.75 μP: the hysteresis loop "
                 f"(plane {plane} slice)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    from petsc4py import PETSc

    for key, value in SOLVER_OPTIONS.items():
        PETSc.Options().setValue(key, value)
    comm = MPI.COMM_WORLD
    out = Path(args.out)
    mesh = HertzMesh(n=args.n)
    path = out / f"hertz_n{mesh.n}.msh"
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        mesh.write(path)
    comm.barrier()
    delta = approach(mesh, args.plane)
    problem = hertz_problem(path, mesh, args.plane, args.mu, delta, rtol=args.rtol, out=out)

    # 1. calibration: monotonic loading past Q = 0.75 μP (at ~0.34 δ on the default slice;
    # Q(shift) is nearly linear up to 0.5 μP)
    top = 0.4 * delta
    shifts = list(np.linspace(top / args.calibration_steps, top, args.calibration_steps))
    got = run_history(mesh, problem, delta, shifts, comm, monitor=True)
    targets = None
    if comm.rank == 0:
        calibration, _ = got
        ratio = np.array([0.0] + [s.Q / (args.mu * s.P) for s in calibration[1:]])
        s_cal = np.array([0.0] + [s.shift for s in calibration[1:]])
        past = np.flatnonzero(ratio >= TARGETS[-1])
        rising = ratio[:past[0] + 1] if len(past) else ratio
        if not len(past) or np.any(np.diff(rising) <= 0):
            raise RuntimeError(f"calibration: Q/(mu P) {ratio.round(3).tolist()} does not rise "
                               f"past {TARGETS[-1]}")
        targets = [float(np.interp(r, rising, s_cal[:len(rising)])) for r in TARGETS]
    targets = comm.bcast(targets, root=0)

    # 2. the history: load to the three targets, unload to -s3, reload to s3
    s3 = targets[-1]
    down = list(np.linspace(s3, -s3, args.loop_steps + 1)[1:])
    up = list(np.linspace(-s3, s3, args.loop_steps + 1)[1:])
    got = run_history(mesh, problem, delta, targets + down + up, comm, monitor=True)
    if comm.rank != 0:
        return 0
    steps, profiles = got
    loads = []
    for k in range(1, len(TARGETS) + 1):
        st = steps[k]
        hertz = johnson(mesh, st.P, args.plane)
        c_exact = hertz.a * np.sqrt(1 - st.Q / (args.mu * st.P))
        cm = CattaneoMindlin(hertz, args.mu, st.Q)
        prof = profiles[k]
        inside = np.abs(prof.x) <= hertz.a
        error = np.abs(-prof.q - cm.shear(prof.x)) / (args.mu * hertz.p0)
        q_error = float(error[inside].max())
        away = inside & (np.abs(np.abs(prof.x) - c_exact) > mesh.h)  # not at the stick edge
        q_error_away = float(error[away].max())
        loads.append(dict(
            time=st.time, shift=st.shift, P=st.P, Q=st.Q, Q_over_muP=st.Q / (args.mu * st.P),
            a=st.a, a_johnson=hertz.a, c=st.c, c_exact=c_exact, c_over_a=st.c / hertz.a,
            c_error_elements=(st.c - c_exact) / mesh.h, shear_max_error_over_mu_p0=q_error,
            shear_max_error_away_from_c_over_mu_p0=q_error_away, converged=st.converged,
            hessian_multiplications=st.hessian_multiplications, hertz=hertz))
        print(f"Q/(mu P) = {loads[-1]['Q_over_muP']:.3f}: c = {st.c * 1e3:.3f} mm, "
              f"a sqrt(1 - Q/(mu P)) = {c_exact * 1e3:.3f} mm "
              f"({loads[-1]['c_error_elements']:+.2f} elements of h = {mesh.h * 1e3:.3f} mm); "
              f"shear within {q_error:.3f} mu p0 of the closed form ({q_error_away:.3f} more "
              f"than one element from c); {st.hessian_multiplications} F"
              + ("" if st.converged else ", NOT converged"))
    lp = loop(steps, calibration, args.mu)
    print(f"loop: Masing's branches within {lp['masing_max_error']:.4f} mu P of the history")
    record = dict(
        plane=args.plane, n=mesh.n, h=mesh.h, t=mesh.t, R=mesh.R, mu=args.mu, delta=delta,
        rtol=args.rtol, solver_options=SOLVER_OPTIONS, shifts_for_targets=targets,
        loads=[{k: v for k, v in d.items() if k != "hertz"} for d in loads],
        calibration=[s.record() for s in calibration], history=[s.record() for s in steps],
        masing_max_error_over_muP=lp["masing_max_error"], masing=lp["masing"].tolist(),
        converged=all(s.converged for s in steps + calibration),
        hessian_multiplications=sum(s.hessian_multiplications for s in steps + calibration))
    (out / "cattaneo_mindlin.json").write_text(json.dumps(record, indent=1))
    if not args.no_pictures:
        stick_picture(out / "stick_zone.png", loads, mesh.h, args.plane)
        shear_picture(out / "shear_profile.png", loads, profiles[1:len(TARGETS) + 1], args.mu,
                      args.plane)
        loop_picture(out / "hysteresis.png", lp, args.mu, delta, args.plane)
    print(f"wrote {out / 'cattaneo_mindlin.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
