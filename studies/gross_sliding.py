"""Gross sliding with orthotropic Coulomb friction (issue 19): the punch of examples/punch
pressed on the slab and pushed 1 cm along x, so that every contact pair slips, with the
orthotropy axes rotated by θ in the contact plane; the friction resultant on the punch
against the force of maximum dissipation on the ellipse (``benchmarks.gross_sliding``).

    PYTHONPATH=. .venv/bin/python studies/gross_sliding.py --out output/gross_sliding

Writes ``gross_sliding.json`` (per θ: N, the resultant in (t1, t2), the measured mean slip
and the prescribed push direction, the ellipse norm of the resultant, its angle from the
closed form for the measured slip and for the push direction, the per-pair errors),
``direction.png`` (the angle of the force from -x against θ beside the closed form, and the
errors) and ``ellipse.png`` (T/N on the friction ellipse in the (t1, t2) plane for a few θ).
"""

from __future__ import annotations

from mpi4py import MPI

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from orthofric.benchmarks.gross_sliding import (
    Sliding,
    angle_between_deg,
    max_dissipation_force,
    run_sliding,
)

ROOT = Path(__file__).resolve().parents[1]
ELLIPSE_THETAS = (0.0, 30.0, 60.0, 90.0, 120.0, 150.0)
"""The θ drawn on the ellipse picture (those of the sweep among them)."""


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mesh", default=str(ROOT / "examples/punch/punch.geo"),
                        help="punch mesh with groups slab, punch, slab_bottom, slab_top, "
                             "punch_bottom, punch_top (default examples/punch/punch.geo)")
    parser.add_argument("--friction", type=float, nargs=2, default=[0.3, 0.15],
                        metavar=("F1", "F2"), help="coefficients (default 0.3 0.15)")
    parser.add_argument("--step", type=float, default=15.0, help="θ step in degrees (15)")
    parser.add_argument("--push", type=float, default=1e-2, help="push along x, m (1e-2)")
    parser.add_argument("--press", type=float, default=1.1e-4,
                        help="punch top moved down, m (1.1e-4: the example's gap is 1e-5)")
    parser.add_argument("--rtol", type=float, default=1e-8, help="solver tolerance")
    parser.add_argument("--no-pictures", action="store_true", help="skip the PNG pictures")
    parser.add_argument("--out", default="output/gross_sliding", help="output folder")
    args = parser.parse_args(argv)
    if min(args.friction) <= 0:
        parser.error(f"--friction: expected coefficients > 0, got {args.friction}")
    if not 0 < args.step <= 180:
        parser.error(f"--step: expected degrees in (0, 180], got {args.step}")
    if args.push <= 0 or args.press <= 0:
        parser.error(f"--push, --press: expected displacements > 0, got {args.push}, "
                     f"{args.press}")
    return args


def _global(r: Sliding, v: np.ndarray) -> np.ndarray:
    """(x, y) of a vector given in the run's axes (t1, t2)."""
    return (v[0] * r.t1 + v[1] * r.t2)[:2]


def _direction_picture(path: Path, runs: list[Sliding]) -> None:
    """The angle of the force on the punch from -x (the push is along +x) against θ, measured
    and closed form; below, the resultant's errors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = runs[0].friction
    theta = np.array([r.theta_deg for r in runs])
    fine = np.linspace(0, 180, 721)
    t = np.radians(fine)
    s = np.c_[np.cos(t), -np.sin(t)]  # x in the axes (t1, t2) = (cos θ, sin θ), (-sin θ, cos θ)
    ref = max_dissipation_force(f, s)
    ref_xy = ref[:, :1] * np.c_[np.cos(t), np.sin(t)] + ref[:, 1:] * np.c_[-np.sin(t),
                                                                           np.cos(t)]
    measured = np.array([angle_between_deg(_global(r, r.force), [-1, 0]) for r in runs])
    at_slip = np.array([angle_between_deg(_global(r, max_dissipation_force(f, r.slip)),
                                          [-1, 0]) for r in runs])
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7, 7), sharex=True,
                                  gridspec_kw=dict(height_ratios=(2, 1)))
    ax.plot(fine, angle_between_deg(ref_xy, [-1, 0]), "k-", lw=1.2,
            label="closed form, slip along x (the push)")
    ax.plot(theta, at_slip, "s", mfc="none", ms=8, label="closed form, measured mean slip")
    ax.plot(theta, measured, "o", ms=4, label="orthofric: tangential resultant on the punch")
    ax.plot(fine, np.zeros_like(fine), ":", color="gray", lw=1, label="isotropic (antiparallel)")
    ax.set_ylabel("angle of T from -x (degrees)")
    ax.set_title(f"Gross sliding, orthotropic Coulomb (F1, F2) = ({f[0]:g}, {f[1]:g}), "
                 f"{sum(r.n_slip for r in runs)} of {sum(r.n_pairs for r in runs)} pairs "
                 f"slipping", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax2.semilogy(theta, [max(abs(r.ellipse_norm - 1), 1e-12) for r in runs], "o-", ms=4,
                 label="|ellipse norm of T / N - 1|")
    ax2.semilogy(theta, [max(abs(r.angle_error_deg), 1e-12) for r in runs], "s-", ms=4,
                 label="|angle from closed form (measured slip)|, degrees")
    ax2.semilogy(theta, [max(abs(r.angle_error_prescribed_deg), 1e-12) for r in runs], "^--",
                 ms=4, label="|angle from closed form (push direction)|, degrees")
    ax2.set_xlabel("θ: axis t1 from x (degrees); exact zeros drawn at 1e-12")
    ax2.set_xticks(np.arange(0, 181, 30))
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _ellipse_picture(path: Path, runs: list[Sliding]) -> None:
    """T/N of a few θ on the friction ellipse in the (t1, t2) plane, with the slip and the
    normal of the ellipse there."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.asarray(runs[0].friction)
    phi = np.linspace(0, 2 * np.pi, 361)
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.plot(f[0] * np.cos(phi), f[1] * np.sin(phi), "k-", lw=1, label="friction ellipse")
    chosen = [r for r in runs if r.theta_deg in ELLIPSE_THETAS]
    for r, color in zip(chosen, plt.cm.viridis(np.linspace(0, 0.9, len(chosen))), strict=True):
        t = r.force / r.normal_N
        s = r.slip / np.linalg.norm(r.slip)
        ref = max_dissipation_force(f, s)
        ax.plot(*ref, "s", mfc="none", color=color, ms=9)
        ax.plot(*t, "o", color=color, ms=4, label=f"θ = {r.theta_deg:g}°")
        ax.annotate("", xy=0.1 * s, xytext=(0, 0),
                    arrowprops=dict(arrowstyle="->", color=color, lw=1))
        ax.plot([0, t[0]], [0, t[1]], "-", color=color, lw=0.6)
    ax.plot([], [], "ks", mfc="none", label="closed form (measured slip)")
    ax.plot([], [], color="k", marker=r"$\rightarrow$", ms=10, ls="none",
            label="punch slip direction")
    ax.set_aspect("equal")
    ax.set_xlabel("T1 / N (along t1)")
    ax.set_ylabel("T2 / N (along t2)")
    ax.set_title("Friction force on the punch in the orthotropy axes")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    comm = MPI.COMM_WORLD
    out = Path(args.out)
    thetas = np.arange(0.0, 180.0 + 1e-9, args.step)
    runs = []
    for theta in thetas:
        r = run_sliding(args.mesh, float(theta), tuple(args.friction), (args.push, 0.0),
                        args.press, rtol=args.rtol, comm=comm)
        runs.append(r)
        if comm.rank == 0:
            print(f"θ {theta:5.1f}°: {r.n_slip}/{r.n_pairs} slip, {r.n_stick} stick, "
                  f"N {r.normal_N:.4e}, ellipse norm - 1 {r.ellipse_norm - 1:+.1e}, angle "
                  f"{r.angle_error_deg:+.4f}° (push direction {r.angle_error_prescribed_deg:+.3f}"
                  f"°), {r.hessian_multiplications} F", flush=True)
    if comm.rank != 0:
        return 0
    out.mkdir(parents=True, exist_ok=True)
    (out / "gross_sliding.json").write_text(json.dumps(dict(
        mesh=args.mesh, friction=args.friction, push_m=[args.push, 0.0], press_m=args.press,
        rtol=args.rtol, runs=[r.record() for r in runs]), indent=1))
    if not args.no_pictures:
        _direction_picture(out / "direction.png", runs)
        _ellipse_picture(out / "ellipse.png", runs)
    print(f"wrote {out / 'gross_sliding.json'}")
    return 0 if all(r.n_stick == 0 for r in runs) else 2


if __name__ == "__main__":
    sys.exit(main())
