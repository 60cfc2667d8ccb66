# %% [markdown]
# # Projection onto ellipses: micro-benchmark (issue 6)
#
# Time per point and worst error of the two projection methods of `orthofric.qp.ellipse`
# (Newton in the multiplier mu, and the paper's Newton + bisection in the angle t) over
# `--points` random points per eccentricity a1/a2 = 1 .. 1e8. Points are spread over six
# decades of distance (inside, near, far), both orientations of the long axis. Errors:
# infeasibility, tangential optimality
# residual (see `projection_residuals`), and the distance between the two methods' results.
# Writes `projection.json` and `projection.png` to `--out`. Not a test.

# %%
import argparse
import json
import time
from pathlib import Path

import numpy as np

from orthofric.qp.ellipse import METHODS, project_ellipse, projection_residuals

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--points", type=int, default=1_000_000, help="points per eccentricity")
parser.add_argument("--out", type=Path, default=Path("output/benchmark_projection"))
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--repeat", type=int, default=3, help="timing repetitions (best is kept)")
args = parser.parse_args()
ECCENTRICITIES = [1.0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8]

# %% points
rng = np.random.default_rng(args.seed)
n = args.points
x1 = rng.normal(size=n) * 10 ** rng.uniform(-3, 3, n)
x2 = rng.normal(size=n) * 10 ** rng.uniform(-3, 3, n)
g = rng.uniform(0.1, 2.0, n)

# %% run
rows = []
for ecc in ECCENTRICITIES:
    a1, a2 = np.ones(n), np.full(n, 1.0 / ecc)
    result = {"eccentricity": ecc}
    projections = {}
    for method in METHODS:
        best = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            p1, p2, info = project_ellipse(x1, x2, a1, a2, g, method=method)
            best = min(best, time.perf_counter() - t0)
        res = projection_residuals(x1, x2, p1, p2, a1, a2, g)
        projections[method] = (p1, p2)
        # the same ellipses with the long axis along x2 (t near pi/2 for the angle method)
        q1, q2, _ = project_ellipse(x1, x2, a2, a1, g, method=method)
        swapped = projection_residuals(x1, x2, q1, q2, a2, a1, g)
        result[method] = {
            "ns_per_point": 1e9 * best / n,
            "projected": info.n_projected,
            "iterations_mean": info.iterations_mean,
            "iterations_max": info.iterations_max,
            "bisections_max": info.bisections_max,
            "not_converged": info.not_converged,
            "max_infeasibility": float(res["infeas"].max()),
            "max_tangential_residual": float(res["tangential"].max()),
            "all_outward": bool(res["outward"].all()),
            "max_tangential_residual_long_x2": float(swapped["tangential"].max()),
            "max_infeasibility_long_x2": float(swapped["infeas"].max()),
        }
    (m1, m2), (t1, t2) = projections["mu"], projections["angle"]
    scale = np.maximum(np.hypot(x1, x2), g)
    result["max_method_difference"] = float(np.max(np.hypot(m1 - t1, m2 - t2) / scale))
    rows.append(result)
    print(
        f"ecc {ecc:8.0e}: mu {result['mu']['ns_per_point']:7.1f} ns "
        f"(its {result['mu']['iterations_mean']:.2f}/{result['mu']['iterations_max']}, "
        f"tang {result['mu']['max_tangential_residual']:.1e})  "
        f"angle {result['angle']['ns_per_point']:7.1f} ns "
        f"(its {result['angle']['iterations_mean']:.2f}/{result['angle']['iterations_max']}, "
        f"bis {result['angle']['bisections_max']}, "
        f"tang {result['angle']['max_tangential_residual']:.1e}, "
        f"long-x2 {result['angle']['max_tangential_residual_long_x2']:.1e})  "
        f"diff {result['max_method_difference']:.1e}"
    )

# %% output
args.out.mkdir(parents=True, exist_ok=True)
(args.out / "projection.json").write_text(json.dumps({"points": n, "rows": rows}, indent=2))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, (ax_t, ax_e) = plt.subplots(1, 2, figsize=(10, 4))
for method in METHODS:
    ax_t.semilogx(ECCENTRICITIES, [r[method]["ns_per_point"] for r in rows], "o-", label=method)
    ax_e.loglog(
        ECCENTRICITIES,
        [
            max(r[method]["max_tangential_residual"], r[method]["max_tangential_residual_long_x2"])
            for r in rows
        ],
        "o-",
        label=method,
    )
ax_t.set(xlabel="eccentricity a1/a2", ylabel="ns per point", title="time")
ax_e.set(xlabel="eccentricity a1/a2", ylabel="worst tangential residual", title="accuracy")
for ax in (ax_t, ax_e):
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
fig.tight_layout()
fig.savefig(args.out / "projection.png", dpi=120)
print(f"wrote {args.out / 'projection.json'} and {args.out / 'projection.png'}")
