"""Coarse space (issue 11, item 2): set-up and per-solve cost of G Gᵀ, dense against sparse.

    PYTHONPATH=$PWD .venv/bin/python studies/benchmark_coarse.py --levels 1 2 3 4 --synthetic 4 8
    mpirun -n 2 .venv/bin/python studies/benchmark_coarse.py --levels 2 3 4 --synthetic 8
    .venv/bin/python studies/benchmark_coarse.py --levels 6 8 --synthetic \
        --solvers mumps cholmod --no-former

For the Example 4 dual of each level (the real Gᵀ = B R; levels 1-8 with the structured
mesh) and for synthetic Gᵀ with the block pattern of a level (two beams of 2k³ cubic
subdomains each, rows coupling each subdomain with its 26 neighbours and the Dirichlet end,
random values: level 8 has 12,288 coarse unknowns and needs no mesh or factorisation of K),
one line per factorisation: set-up (Gtᵀ Gt and the factor), one solve
(GGᵀ)⁻¹y, one projection P x (real Gᵀ only), factor entries, and, for comparison, the
former path (dense GGᵀ replicated, numpy Cholesky, triangular solves). Prints a table.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

SOLVES = 200


def synthetic_gt(level: int, comm, rows_face: int = 12, rows_edge: int = 6,
                 rows_corner: int = 3, seed: int = 0):
    """Gᵀ with the coarse block pattern of ``level`` (random values), rows split over ranks."""
    from petsc4py import PETSc

    from orthofric.feti.dual import _aij

    k = level
    shape = (2 * k, k, k)  # one beam; the second is on top (z + k)
    nx, ny, nz = shape[0], shape[1], 2 * shape[2]
    index = np.arange(nx * ny * nz).reshape(nx, ny, nz)
    rng = np.random.default_rng(seed)
    rows, cols, vals = [], [], []
    r = 0
    for i, j, m in np.ndindex(nx, ny, nz):
        s = index[i, j, m]
        for di, dj, dm in np.ndindex(3, 3, 3):
            d = (di - 1, dj - 1, dm - 1)
            if d <= (0, 0, 0):
                continue  # each pair once
            a, b, c = i + d[0], j + d[1], m + d[2]
            if not (0 <= a < nx and 0 <= b < ny and 0 <= c < nz):
                continue
            t = index[a, b, c]
            n_rows = {1: rows_face, 2: rows_edge, 3: rows_corner}[int(np.abs(d).sum())]
            for _ in range(n_rows):
                rows += [r] * 12
                cols += list(6 * s + np.arange(6)) + list(6 * t + np.arange(6))
                v = rng.normal(size=6)
                vals += list(v) + list(-v + 0.1 * rng.normal(size=6))
                r += 1
        if i == 0:  # Dirichlet end of both beams
            for _ in range(rows_face):
                rows += [r] * 6
                cols += list(6 * s + np.arange(6))
                vals += list(rng.normal(size=6))
                r += 1
    lo, hi = (r * comm.rank) // comm.size, (r * (comm.rank + 1)) // comm.size
    return _aij(np.array(rows), np.array(cols), np.array(vals, dtype=float), (lo, hi),
                (r, 6 * nx * ny * nz), PETSc.DECIDE, comm)


def former_dense(gt, comm) -> tuple[float, float]:
    """Set-up and one solve of the former path: scipy Gᵀ, dense G Gᵀ replicated, Cholesky,
    two triangular solves."""
    from mpi4py import MPI

    import scipy.linalg
    import scipy.sparse as sp

    t0 = time.perf_counter()
    ai, aj, av = gt.getValuesCSR()
    n_eq = gt.getSize()[1]
    g_loc = sp.csr_matrix((av, aj, ai), shape=(gt.getLocalSize()[0], n_eq))
    ggt = comm.allreduce(np.asarray((g_loc.T @ g_loc).todense()), op=MPI.SUM)
    chol = np.linalg.cholesky(ggt)
    setup = time.perf_counter() - t0
    y = np.random.default_rng(1).normal(size=n_eq)

    def solve():  # as EqualityConstraints.solve_GGt did: L⁻ᵀ(L⁻¹y)
        z = scipy.linalg.solve_triangular(chol, y, lower=True, check_finite=False)
        scipy.linalg.solve_triangular(chol, z, lower=True, trans="T", check_finite=False)

    return setup, per_call(solve, comm, SOLVES if n_eq <= 6000 else 10)


def factor_entries(space) -> str:
    """Entries of the factor: MUMPS's INFOG(29), n² for dense, '-' otherwise."""
    if space.solver == "dense":
        return f"{space.n_eq ** 2:.3g}"
    if space.solver == "mumps":
        f = space._ksp.getPC().getFactorMatrix()
        n = f.getMumpsInfog(29)
        return f"{n if n >= 0 else -n * 1e6:.3g}"
    return "-"


def per_call(fn, comm, calls: int = SOLVES) -> float:
    """Mean wall time of ``calls`` calls of fn() (s), between barriers."""
    comm.Barrier()
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    comm.Barrier()
    return (time.perf_counter() - t0) / calls


def measure(label: str, gt, comm, lam_like: bool, configs, out: list,
            former: bool = True) -> None:
    from petsc4py import PETSc

    from orthofric.qp.coarse import DENSE_MAX, CoarseSpace

    n_eq = gt.getSize()[1]
    for solver, layout in configs:
        if solver == "dense" and n_eq > DENSE_MAX:
            continue
        comm.Barrier()
        t0 = time.perf_counter()
        space = CoarseSpace(gt, solver=solver, layout=layout)
        comm.Barrier()
        setup = time.perf_counter() - t0
        y, z, x = space.create_vec(), space.create_vec(), gt.createVecLeft()
        y.setRandom()
        x.setRandom()
        solve = per_call(lambda: space.solve(y, z), comm)  # noqa: B023 (called at once)
        proj = (per_call(lambda: space.project(x, x), comm)  # noqa: B023
                if lam_like else float("nan"))
        x.destroy()
        nnz = space.matrix.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_used"]
        out.append((label, n_eq, int(nnz), f"{solver}/{layout}", setup, solve, proj,
                    factor_entries(space), f"{space.condition:.2g}"))
        y.destroy()
        z.destroy()
        space.destroy()
    if not former or (comm.size > 1 and n_eq > 6000):
        return  # the replicated dense G Gᵀ (1.2 GB at level 8) pickled through allreduce
    setup, solve = former_dense(gt, comm)
    out.append((label, n_eq, n_eq * n_eq, "former dense numpy", setup, solve, float("nan"),
                f"{n_eq ** 2:.3g}", "-"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--levels", type=int, nargs="*", default=[1, 2, 3, 4])
    parser.add_argument("--synthetic", type=int, nargs="*", default=[4, 8])
    parser.add_argument("--solvers", nargs="*", default=["dense", "mumps", "cholmod", "petsc"],
                        help="factorisations to time (orthofric.qp.coarse.SOLVERS)")
    parser.add_argument("--no-former", action="store_true",
                        help="skip the former dense path (1.2 GB and 46 s at level 8)")
    args, petsc_args = parser.parse_known_args(sys.argv[1:] if argv is None else argv)
    import petsc4py

    petsc4py.init([sys.argv[0], *petsc_args])
    from mpi4py import MPI

    from orthofric.benchmarks.two_beams.cases import get_friction_case
    from orthofric.benchmarks.two_beams.study import build_scene
    from orthofric.feti.dual import DualProblem

    comm = MPI.COMM_WORLD
    configs = [(s, "redundant") for s in args.solvers]
    if comm.size > 1 and "mumps" in args.solvers:
        configs.append(("mumps", "distributed"))
    rows: list = []
    for level in args.levels:
        scene = build_scene(level, "A", comm=comm)
        dual = DualProblem(scene.solvers, scene.rows_of(get_friction_case("d")))
        measure(f"level {level}", dual.Gt, comm, True, configs, rows, not args.no_former)
        dual.destroy()
    for level in args.synthetic:
        gt = synthetic_gt(level, comm)
        measure(f"synthetic {level}", gt, comm, False, configs, rows, not args.no_former)
        gt.destroy()
    if comm.rank == 0:
        print(f"{comm.size} rank(s), {SOLVES} solves each; times in ms")
        print("| G | n_eq | nnz(GG^T) | factor | set-up ms | solve ms | P x ms | factor "
              "entries | cond est |")
        print("|---|---:|---:|---|---:|---:|---:|---:|---:|")
        for label, n_eq, nnz, how, setup, solve, proj, fe, cond in rows:
            p = "-" if np.isnan(proj) else f"{1e3 * proj:.3f}"
            print(f"| {label} | {n_eq} | {nnz} | {how} | {1e3 * setup:.1f} | "
                  f"{1e3 * solve:.3f} | {p} | {fe} | {cond} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
