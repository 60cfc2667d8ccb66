"""Scaling benchmark: Example 4 (and other rows) at levels k = 1..8 beside the paper's Table 1.

    .venv/bin/python studies/benchmark_scaling.py --levels 1 2 3 4 --ranks 1 2
    .venv/bin/python studies/benchmark_scaling.py --levels 6 8 --ranks 1 --max-memory-gb 18
    .venv/bin/python studies/benchmark_scaling.py --markdown output/benchmarks/scaling/scaling.json

For every level, case and rank count, one run of the two-beam study (the steps of
``run_two_beams``, no pictures) in a fresh process (``mpirun -n R`` for R > 1, so every
run starts with clean memory), killed when its processes hold more than ``--max-memory-gb``.
The profile comes from the PETSc log events of ``orthofric.profiling`` (time and count per
event; the run's ``-log_view`` is written to ``runs/<tag>/log_view.txt``) and from wall clocks
around the steps the worker itself calls; no library method is wrapped:

- set-up: mesh, decomposition, assembly + factorisation + S blocks (event setup_kplus), loads
  + K⁺f, the dual (event setup_dual: B, F, d, G, GGᵀ), the QP set-up (the norm estimate's F
  applications, its share of event F at the mean time per application);
- solve: F applications (event F), coarse solves (event coarse), projections onto Λ (event
  projection), and the rest of the solve (vector operations, recurrences, reductions, the
  projector's set-up). Event times are inclusive;
- output: primal recovery, contact fields, summary, XDMF.

``events`` of a record are those up to the end of the solve, ``events_run`` those of the whole
run (the recovery applies F once more).

Beside every run: the dense-BLAS bound of one F application, a numpy GEMM of the same shapes
(n_local_members x n_Γ by n_Γ x n_Γ per group) timed in the same process, with the same thread
setting; the machine load (``os.getloadavg``) before and after; the peak memory per rank of
the summary. Writes ``runs/<tag>/`` (record.json, log_view.txt, stdout.txt, summary.json),
``scaling.json``, ``scaling.csv``, ``profile.csv`` and ``scaling.png`` to ``--out`` (default
output/benchmarks/scaling), after every run. Exit code 2 when a run failed or did not converge.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from orthofric.benchmarks.two_beams.cases import STRUCTURED_LEVELS

EXAMPLE_OF_CASE = {"a": ("1", "none"), "b": ("2", "circle"), "c": ("3", None), "d": ("4", None)}
PROFILE_KEYS = (
    ("setup_mesh", "set-up: mesh"),
    ("setup_decompose", "set-up: discretisation (groups, contact pairs, loads, decomposition)"),
    ("setup_factorise", "set-up: assembly, factorisation, S (event setup_kplus)"),
    ("setup_load", "set-up: loads, K⁺f"),
    ("setup_dual", "set-up: dual (B, F, d, G, GGᵀ) (event setup_dual)"),
    ("setup_qp", "set-up: QP (norm estimate: its share of event F)"),
    ("solve_F", "solve: F applications (event F)"),
    ("solve_coarse", "solve: coarse solves (GGᵀ)⁻¹ (event coarse)"),
    ("solve_sets", "solve: projections onto Λ (event projection)"),
    ("solve_projector", "solve: coarse projector's G x, Gᵀ y (event coarse_projector - coarse)"),
    ("solve_other", "solve: vector operations, projector set-up, rest"),
    ("output", "output: recovery, fields, summary, XDMF"),
)
MAX_MEMORY_GB = 18.0
"""Default limit on the resident memory of a run (all its processes); the run is killed above."""


def _repo_python() -> str:
    return sys.executable


# ---- worker: one run, in its own process ---------------------------------------------------

def _gemm_bound(solvers, repeats: int = 7) -> dict:
    """Time numpy GEMMs of the shapes of one F application (this rank's groups that keep S)."""
    import numpy as np

    from orthofric._blas import BLAS_THREADS

    dense = [op for op in solvers.groups.values() if op.schur is not None]
    shapes = [(len(op.local_members), op.schur.shape[0]) for op in dense]
    rng = np.random.default_rng(0)
    mats = [(rng.standard_normal((m, n)), np.ascontiguousarray(op.schur), np.empty((m, n)))
            for (m, n), op in zip(shapes, dense, strict=True)]
    from mpi4py import MPI

    ranks_here = MPI.COMM_WORLD.Split_type(MPI.COMM_TYPE_SHARED).size
    per_rank = max(1, (os.cpu_count() or 1) // ranks_here)
    counts = sorted({1, per_rank, BLAS_THREADS.dense})
    times: dict[int, list[float]] = {n: [] for n in counts}
    try:
        for _ in range(repeats):
            for n in counts:
                BLAS_THREADS.set(n)
                t0 = time.perf_counter()
                for w, s, z in mats:
                    np.matmul(w, s, out=z)
                times[n].append(time.perf_counter() - t0)
    finally:
        BLAS_THREADS.set(1)
    flops = sum(2.0 * m * n * n for m, n in shapes)
    used = BLAS_THREADS.dense  # the bound at the thread count F uses
    return dict(shapes=shapes, flops=flops, min_s=min(times[used]),
                median_s=float(np.median(times[used])), threads=used,
                by_threads={n: min(ts) for n, ts in times.items()})


def _events() -> dict[str, dict]:
    """Time (s) and count of every orthofric PETSc log event so far, this rank."""
    from orthofric.profiling import EVENTS, event

    info = {k: event(k).getPerfInfo() for k in EVENTS}
    return {k: dict(time=float(v["time"]), count=int(v["count"])) for k, v in info.items()}


def worker(args: argparse.Namespace) -> int:
    """One run of the two-beam study, profiled by the PETSc log events of
    ``orthofric.profiling`` (``-log_view`` of the run written to ``log_view.txt``) and by
    wall clocks around the steps this function calls; no library method is wrapped."""
    import petsc4py

    petsc4py.init([sys.argv[0]])
    from mpi4py import MPI
    from petsc4py import PETSc

    PETSc.Log.begin()
    from orthofric.benchmarks.two_beams.cases import get_configuration
    from orthofric.benchmarks.two_beams.problem import discretise_lattice
    from orthofric.benchmarks.two_beams.study import Scene, run_case
    from orthofric.feti.kplus import SubdomainSolvers
    from orthofric.post import contact_fields, run_summary
    from orthofric.run import write_run

    comm = MPI.COMM_WORLD
    load_before = os.getloadavg()
    t_start = time.perf_counter()
    cfg = get_configuration(args.config)
    clock: dict[str, float] = {}

    def timed(key, fn, *a, **k):
        t0 = time.perf_counter()
        out = fn(*a, **k)
        clock[key] = time.perf_counter() - t0
        return out

    # each rank makes its own subdomains of the lattice (as build_scene): the mesh is
    # part of "decompose", no separate stage
    clock["mesh"] = 0.0
    model = timed("decompose", discretise_lattice, args.level, cfg, comm)
    solvers = timed("solvers", SubdomainSolvers, model.decomp, model.loads, comm)
    after_solvers = _events()
    scene = Scene(args.level, cfg, model, solvers, time.perf_counter() - t_start)
    out_dir = Path(args.out) / "runs" / f"{args.tag}"
    # the steps of run_two_beams, clocked one by one
    t_run = time.perf_counter()
    run = timed("case", run_case, scene, args.case, args.constraints, args.variant,
                args.rtol, precision=args.precision)
    ev = _events()  # the case's: the output's F applications (recovery) come after
    t0 = time.perf_counter()
    u = run.dual.recover_local(run.lam)
    fields = contact_fields(run, u)
    summary = run_summary(run, u, scene.setup_time, time.perf_counter() - t_run,
                          **scene.summary_entries, rtol=args.rtol, stopping="error",
                          variant=args.variant)
    summary = write_run(out_dir, run, u, fields, summary, False, t_run)
    clock["output"] = time.perf_counter() - t0
    t_total = time.perf_counter() - t_start
    ev_run = _events()
    shell = run.dual._shell
    bound = _gemm_bound(solvers)
    load_after = os.getloadavg()

    res = run.result
    n_f = ev["F"]["count"]
    n_f_setup = res.hessian_multiplications_setup
    f_each = ev["F"]["time"] / max(n_f, 1)
    solve_time = summary["solve_time_s"]  # solve_coulomb: QP set-up and the fixed point
    kplus = after_solvers["setup_kplus"]["time"]
    prof = dict(setup_mesh=clock["mesh"], setup_decompose=clock["decompose"],
                setup_factorise=kplus, setup_load=clock["solvers"] - kplus,
                setup_dual=ev["setup_dual"]["time"],
                # norm estimate, and run_case's work outside the dual and the solve
                setup_qp=n_f_setup * f_each + clock["case"] - ev["setup_dual"]["time"] - solve_time,
                solve_F=(n_f - n_f_setup) * f_each,
                solve_coarse=ev["coarse"]["time"], solve_sets=ev["projection"]["time"],
                # the projector's event includes its coarse solves (nearly all of them)
                solve_projector=max(ev["coarse_projector"]["time"] - ev["coarse"]["time"], 0.0))
    prof["solve_other"] = solve_time - n_f_setup * f_each - sum(
        prof[k] for k in ("solve_F", "solve_coarse", "solve_sets", "solve_projector"))
    prof["output"] = clock["output"]
    prof["unaccounted"] = t_total - sum(prof.values())
    # rank maxima (the slowest rank sets the pace)
    prof = {k: comm.allreduce(v, op=MPI.MAX) for k, v in prof.items()}
    f_parts = {k: comm.allreduce(v, op=MPI.MAX) / max(shell.count, 1)
               for k, v in shell.time.items()}
    events = {k: dict(time=comm.allreduce(v["time"], op=MPI.MAX), count=v["count"])
              for k, v in ev.items()}
    events_run = {k: dict(time=comm.allreduce(v["time"], op=MPI.MAX), count=v["count"])
                  for k, v in ev_run.items()}
    bound_min = comm.allreduce(bound["min_s"], op=MPI.MAX)
    bound_med = comm.allreduce(bound["median_s"], op=MPI.MAX)
    f_apply = comm.allreduce(f_each, op=MPI.MAX)
    viewer = PETSc.Viewer().createASCII(str(out_dir / "log_view.txt"), comm=comm)
    PETSc.Log.view(viewer)
    viewer.destroy()
    record = dict(
        level=args.level, case=args.case, constraints=args.constraints, variant=args.variant,
        config=args.config, rtol=args.rtol, ranks=comm.size, precision=args.precision,
        precision_used=run.dual.precision_report()["option"],
        converged=summary["converged"], reason=summary["reason"],
        primal_dofs=summary["primal_dofs"], dual_dofs=summary["dual_dofs"],
        subdomains=summary["subdomains"], groups=len(model.decomp.groups),
        equality_constraints=summary["equality_constraints"],
        hessian_multiplications=summary["hessian_multiplications"],
        hessian_multiplications_setup=n_f_setup,
        outer_iterations=summary["outer_iterations"],
        fixed_point_steps=summary["fixed_point_steps"],
        max_u3_mm=summary["max_u3_mm"], max_norm_u_mm=summary["max_norm_u_mm"],
        wall_total_s=t_total,
        wall_setup_s=sum(v for k, v in prof.items() if k.startswith("setup")),
        wall_solve_s=sum(v for k, v in prof.items() if k.startswith("solve")),
        wall_output_s=prof["output"],
        profile_s=prof, events=events, events_run=events_run,
        f_applications_total=n_f,
        f_apply_s=f_apply, f_apply_parts_s=f_parts,
        gemm_bound_min_s=bound_min, gemm_bound_median_s=bound_med,
        gemm_shapes_rank0=bound["shapes"], gemm_flops_rank0=bound["flops"],
        blas_threads_bound=bound["threads"], gemm_bound_by_threads=bound["by_threads"],
        blas_threads_f=shell._threads,
        f_over_bound=f_apply / bound_min if bound_min > 0 else None,
        dense_over_bound=f_parts["dense"] / bound_min if bound_min > 0 else None,
        peak_memory_per_rank_gb=summary["peak_memory_per_rank_gb"],
        loadavg_before=load_before, loadavg_after=load_after,
    )
    if comm.rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "record.json").write_text(json.dumps(record, indent=1))
        print(json.dumps({k: record[k] for k in ("level", "ranks", "case", "wall_total_s",
                                                "wall_setup_s", "wall_solve_s",
                                                "hessian_multiplications", "f_apply_s",
                                                "gemm_bound_min_s")}), flush=True)
    return 0 if summary["converged"] else 2


# ---- driver ------------------------------------------------------------------------------

def _machine() -> dict:
    def run(cmd: str) -> str:
        try:
            return subprocess.run(cmd, shell=True, capture_output=True, text=True,
                                  timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    return dict(date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                debian=run("cat /etc/debian_version"),
                cpu=run("lscpu | grep 'Model name'").split(":", 1)[-1].strip(),
                cores=os.cpu_count(), mem=run("free -g | awk '/Mem:/ {print $2\" GiB\"}'"))


def _paper_counts(case: str, constraints: str, level: int) -> tuple[int | None, int | None]:
    try:
        from orthofric.io.tables import paper_table1

        table = paper_table1()
    except (ImportError, FileNotFoundError, OSError):
        return None, None
    ex, cons = EXAMPLE_OF_CASE[case]
    cons = cons or constraints
    h = table.get((ex, cons, "hessian_multiplications"))
    o = table.get((ex, cons, "outer_iterations"))
    def at(row):
        return row[level - 1] if row and level <= len(row) else None

    return at(h), at(o)


def _plot(records: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    keys = sorted({(r["case"], r["constraints"], r["variant"]) for r in records})
    ranks = sorted({r["ranks"] for r in records})

    def runs(key: tuple, n: int) -> list[dict]:
        """The runs of one (case, constraints, variant) on n ranks, by level."""
        return sorted((r for r in records if (r["case"], r["constraints"], r["variant"]) == key
                       and r["ranks"] == n), key=lambda r: r["level"])

    for ax, count, ylabel, title in (
            (axes[0, 0], "hessian_multiplications", "Hessian multiplications",
             "F applications (solve)"),
            (axes[0, 1], "outer_iterations", "outer iterations", "SMALSE-M outer iterations")):
        for key in keys:
            rs = runs(key, ranks[0])
            lv = [r["level"] for r in rs]
            ax.plot(lv, [r[count] for r in rs], "o-", label="ours " + "/".join(key))
            paper = [r["paper_" + count] for r in rs]
            if any(p is not None for p in paper):
                ax.plot(lv, paper, "s--", label=f"paper {key[0]}/{key[1]}")
        ax.set(xlabel="level k", ylabel=ylabel, title=title)
        ax.legend(fontsize=7)
    ax = axes[1, 0]
    for n in ranks:
        for key in keys:
            rs = runs(key, n)
            if not rs:
                continue
            dofs = [r["primal_dofs"] for r in rs]
            ax.loglog(dofs, [r["wall_total_s"] for r in rs], "o-", label=f"total, {n} rank(s)")
            ax.loglog(dofs, [r["wall_setup_s"] for r in rs], "^:", label=f"set-up, {n} rank(s)")
            ax.loglog(dofs, [r["wall_solve_s"] for r in rs], "v--", label=f"solve, {n} rank(s)")
    ax.axhline(600.0, color="k", lw=0.8, ls="--", label="10 min goal (level 8)")
    ax.axhline(30.0, color="k", lw=0.8, ls=":", label="30 s goal (level 4)")
    ax.set(xlabel="primal dofs", ylabel="wall time (s)", title="Wall time")
    ax.legend(fontsize=7)
    ax = axes[1, 1]
    for n in ranks:
        rs = sorted((r for r in records if r["ranks"] == n), key=lambda r: r["level"])
        if not rs:
            continue
        lv = [r["level"] for r in rs]
        ax.semilogy(lv, [1e3 * r["f_apply_s"] for r in rs], "o-", label=f"F apply, {n} rank(s)")
        ax.semilogy(lv, [1e3 * r["gemm_bound_min_s"] for r in rs], "s--",
                    label=f"GEMM bound, {n} rank(s)")
    ax.set(xlabel="level k", ylabel="ms", title="One F application vs dense-BLAS bound")
    ax.legend(fontsize=7)
    levels = sorted({r["level"] for r in records})
    for ax in (axes[0, 0], axes[0, 1], axes[1, 1]):
        ax.set_xticks(levels)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _tree_rss_gb(pid: int) -> float:
    """Resident memory (GB) of a process and all its descendants, from /proc."""
    children: dict[int, list[int]] = {}
    rss: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            children.setdefault(int(fields[1]), []).append(int(entry.name))
            rss[int(entry.name)] = int(fields[21]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, IndexError, ValueError):
            continue
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        total += rss.get(p, 0)
        todo += children.get(p, [])
    return total / 1e9


def _run_watched(cmd: list[str], env: dict, log_path: Path, timeout: float,
                 max_memory_gb: float) -> tuple[int | None, float, float, str]:
    """Run ``cmd`` (its own process group) with output to ``log_path``; kill it when it runs
    past ``timeout`` s or its processes hold more than ``max_memory_gb``. Returns (exit code or
    None if killed, wall s, largest resident memory seen in GB, why it was killed or "")."""
    import signal

    log_path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    peak, why = 0.0, ""
    with open(log_path, "w") as log:
        proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
        while proc.poll() is None:
            peak = max(peak, _tree_rss_gb(proc.pid))
            if peak > max_memory_gb:
                why = f"memory {peak:.1f} GB > --max-memory-gb {max_memory_gb:g}"
            elif time.perf_counter() - t0 > timeout:
                why = f"timeout {timeout:g} s"
            if why:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                break
            time.sleep(1.0)
    return (None if why else proc.returncode), time.perf_counter() - t0, peak, why


def _git_commit(where: Path | None = None) -> str:
    """The short commit of the checkout at ``where`` (default: this script's)."""
    where = Path(__file__).resolve().parent if where is None else where
    try:
        return subprocess.run(["git", "-C", str(where), "rev-parse",
                               "--short", "HEAD"], capture_output=True, text=True,
                              timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def driver(args: argparse.Namespace) -> int:
    """Run every (level, case, ranks) in its own process; after each run rewrite the tables
    of ``--out`` from this invocation's records and those of earlier invocations in the same
    ``--out`` (``scaling.json``; a rerun replaces the record of the same level, case and
    ranks)."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    script = str(Path(__file__).resolve())
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    env.setdefault("OMPI_MCA_btl", "self,sm")
    # waiting ranks yield the core instead of busy-polling: on cores shared with other jobs
    # busy-polling ranks starve their partner (level 2, 2 ranks: 46 s busy-polling, 31 s yielding)
    env.setdefault("OMPI_MCA_mpi_yield_when_idle", "1")
    old = out / "scaling.json"
    records = {r["tag"]: r for r in json.loads(old.read_text())["records"]} \
        if old.exists() else {}
    ok, commit = True, _git_commit()
    for level in args.levels:
        for case in args.cases:
            constraints = "circle" if case == "b" else args.constraints
            for n in args.ranks:
                tag = f"k{level}_{case}_{constraints}_{args.variant}_np{n}" + (
                    "" if args.precision == "double" else f"_{args.precision}")
                cmd = [_repo_python(), script, "--worker", "--level", str(level), "--case", case,
                       "--constraints", constraints, "--variant", args.variant, "--rtol",
                       str(args.rtol), "--config", args.config, "--out", str(out), "--tag", tag,
                       "--precision", args.precision]
                if n > 1:
                    cmd = ["mpirun", "-n", str(n), *cmd]
                print(f"[{time.strftime('%H:%M:%S')}] {' '.join(cmd[-16:])}  "
                      f"(load {os.getloadavg()[0]:.2f})", flush=True)
                rec_path = out / "runs" / tag / "record.json"
                rec_path.unlink(missing_ok=True)
                code, wall, peak, why = _run_watched(
                    cmd, env, out / "runs" / tag / "stdout.txt", args.timeout,
                    args.max_memory_gb)
                if code not in (0, 2) or not rec_path.exists():
                    print(f"    FAILED ({why or f'exit code {code}'}); see "
                          f"{out / 'runs' / tag / 'stdout.txt'}", file=sys.stderr, flush=True)
                    ok = False
                    records.pop(tag, None)
                    continue
                rec = json.loads(rec_path.read_text())
                rec.update(tag=tag, process_wall_s=wall, max_rss_gb_all_ranks_sampled=peak,
                           command=" ".join(cmd), commit=commit,
                           date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))
                rec["paper_hessian_multiplications"], rec["paper_outer_iterations"] = \
                    _paper_counts(case, constraints, level)
                ok &= bool(rec["converged"])
                records[tag] = rec
                print(f"    total {rec['wall_total_s']:.1f} s (set-up {rec['wall_setup_s']:.1f}, "
                      f"solve {rec['wall_solve_s']:.1f}, output {rec['wall_output_s']:.1f}); "
                      f"{rec['hessian_multiplications']} F (paper "
                      f"{rec['paper_hessian_multiplications']}), {rec['outer_iterations']} outer "
                      f"(paper {rec['paper_outer_iterations']}); F {1e3 * rec['f_apply_s']:.1f} "
                      f"ms vs GEMM {1e3 * rec['gemm_bound_min_s']:.1f} ms; peak memory per rank "
                      f"{rec['peak_memory_per_rank_gb']} GB", flush=True)
                _write_tables(out, list(records.values()))
    if records:
        print(f"wrote {out / 'scaling.json'}, scaling.csv, profile.csv, scaling.png")
    return 0 if ok else 2


def _write_tables(out: Path, records: list[dict]) -> None:
    """scaling.json, scaling.csv, profile.csv and scaling.png of the records."""
    records = sorted(records, key=lambda r: (r["case"], r["level"], r["ranks"]))
    for rec in records:  # speed-up of n ranks over one
        base = next((r for r in records if r["ranks"] == 1 and
                     (r["level"], r["case"], r["constraints"], r.get("precision")) ==
                     (rec["level"], rec["case"], rec["constraints"], rec.get("precision"))),
                    None)
        for key in ("wall_total_s", "wall_setup_s", "wall_solve_s"):
            rec[f"speedup_{key[5:-2]}"] = (base[key] / rec[key]) if base and rec[key] else None
    result = dict(machine=_machine(), argv=sys.argv, records=records)
    (out / "scaling.json").write_text(json.dumps(result, indent=1))
    cols = ["level", "case", "constraints", "variant", "ranks", "subdomains", "primal_dofs",
            "dual_dofs", "hessian_multiplications", "paper_hessian_multiplications",
            "outer_iterations", "paper_outer_iterations", "wall_total_s", "wall_setup_s",
            "wall_solve_s", "wall_output_s", "f_apply_s", "gemm_bound_min_s", "f_over_bound",
            "dense_over_bound", "speedup_total", "speedup_solve", "speedup_setup",
            "peak_memory_per_rank_gb", "max_rss_gb_all_ranks_sampled", "converged", "commit"]
    with open(out / "scaling.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in records:
            w.writerow([r.get(c) for c in cols])
    with open(out / "profile.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["level", "case", "ranks", "part", "seconds", "share"])
        for r in records:
            total = r["wall_total_s"]
            for key, label in (*PROFILE_KEYS, ("unaccounted", "imports, other")):
                v = r["profile_s"].get(key, 0.0)
                w.writerow([r["level"], r["case"], r["ranks"], label, f"{v:.3f}",
                            f"{v / total:.3f}"])
    if records:
        _plot(records, out / "scaling.png")


def markdown(path: Path) -> str:
    """Markdown tables of a ``scaling.json`` (for BENCHMARKS.md)."""
    data = json.loads(Path(path).read_text())
    recs = sorted(data["records"], key=lambda r: (r["case"], r["level"], r["ranks"]))
    m = data["machine"]
    lines = [f"Machine: Debian {m['debian']}, {m['cpu']}, {m['cores']} cores, {m['mem']}; "
             f"written {m['date']}.", "",
             "| k | case | ranks | subdomains | primal dofs | dual dofs | F mults (paper) | "
             "outer (paper) | set-up s | solve s | output s | total s | speed-up total/solve | "
             "F ms | GEMM bound ms | F/bound | peak memory per rank GB | load before/after |",
             "|" + "---|" * 18]
    for r in recs:
        sp_t = r.get("speedup_total")
        sp_s = r.get("speedup_solve")
        speed = "" if r["ranks"] == 1 or sp_t is None else f"{sp_t:.2f} / {sp_s:.2f}"
        peak = ", ".join(f"{g:.2f}" for g in r["peak_memory_per_rank_gb"])
        paper_f = r["paper_hessian_multiplications"]
        paper_o = r["paper_outer_iterations"]
        lines.append(
            f"| {r['level']} | {r['case']} {r['constraints']} {r['variant']} | {r['ranks']} | "
            f"{r['subdomains']:,} | {r['primal_dofs']:,} | {r['dual_dofs']:,} | "
            f"{r['hessian_multiplications']} ({'-' if paper_f is None else paper_f}) | "
            f"{r['outer_iterations']} ({'-' if paper_o is None else paper_o}) | "
            f"{r['wall_setup_s']:.1f} | {r['wall_solve_s']:.1f} | {r['wall_output_s']:.1f} | "
            f"{r['wall_total_s']:.1f} | {speed} | {1e3 * r['f_apply_s']:.1f} | "
            f"{1e3 * r['gemm_bound_min_s']:.1f} | {r['f_over_bound']:.2f} | {peak} | "
            f"{r['loadavg_before'][0]:.1f} / {r['loadavg_after'][0]:.1f} |")
    lines += ["", "Profile (seconds, slowest rank; share of the run's wall time):", "",
              "| part | " + " | ".join(f"k={r['level']} np{r['ranks']}" for r in recs) + " |",
              "|---|" + "---|" * len(recs)]
    for key, label in (*PROFILE_KEYS, ("unaccounted", "imports, other")):
        secs = [r["profile_s"].get(key, 0.0) for r in recs]
        cells = [f"{v:.1f} ({100 * v / r['wall_total_s']:.0f}%)"
                 for v, r in zip(secs, recs, strict=True)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "F application parts (ms per application, slowest rank):", "",
              "| k | ranks | Bᵀλ | dense S product | B z | dense threads | "
              "GEMM bound by threads (ms) |",
              "|---|---|---|---|---|---|---|"]
    for r in recs:
        p = r["f_apply_parts_s"]
        by = ", ".join(f"{n}: {1e3 * t:.1f}" for n, t in r.get("gemm_bound_by_threads", {}).items())
        lines.append(f"| {r['level']} | {r['ranks']} | {1e3 * p['Bt']:.2f} | "
                     f"{1e3 * p['dense']:.1f} | {1e3 * p['B']:.2f} | {r.get('blas_threads_f')} | "
                     f"{by} |")
    return "\n".join(lines)


def kplus_before_after(commit: str = "4602655") -> int:
    """Set-up of K⁺ and S of the level-1 cube: ``GeneralisedInverse`` of ``commit`` (SuperLU
    of K + ρEEᵀ, S by 1806 right-hand sides; read with ``git show``) against the current one
    (dense Cholesky, S from the trailing block), same process, one BLAS thread."""
    import importlib.util
    import tempfile

    import numpy as np

    from orthofric._blas import BLAS_THREADS
    from orthofric.benchmarks.two_beams.cases import get_configuration
    from orthofric.benchmarks.two_beams.mesh import build_mesh
    from orthofric.benchmarks.two_beams.problem import discretise_two_beams
    from orthofric.fem.elasticity import assemble_stiffness
    from orthofric.feti.kplus import GeneralisedInverse

    root = Path(__file__).resolve().parents[1]
    src = subprocess.run(["git", "-C", str(root), "show", f"{commit}:orthofric/tearing.py"],
                         capture_output=True, text=True, check=True).stdout
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as fh:
        fh.write(src)
    spec = importlib.util.spec_from_file_location("old_tearing", fh.name)
    old = importlib.util.module_from_spec(spec)
    sys.modules["old_tearing"] = old
    spec.loader.exec_module(old)
    decomp = discretise_two_beams(build_mesh(1), get_configuration("A")).decomp
    grp = decomp.groups[0]
    k = assemble_stiffness("hexahedron", grp.points, grp.cells, get_configuration("A"))
    BLAS_THREADS.set(1)
    print(f"load {os.getloadavg()[0]:.2f}, {k.shape[0]} dofs, {len(grp.surface_dofs)} surface")
    t0 = time.perf_counter()
    s_new = GeneralisedInverse(k, grp.kernel, grp.surface_dofs).surface_block()
    t_new = time.perf_counter() - t0
    t0 = time.perf_counter()
    s_old = old.GeneralisedInverse(k, grp.kernel).surface_block(grp.surface_dofs)
    t_old = time.perf_counter() - t0
    print(f"before ({commit}, SuperLU + {len(grp.surface_dofs)} solves): {t_old:.2f} s")
    print(f"after  (dense Cholesky, S from the trailing block): {t_new:.2f} s")
    print(f"|S_before - S_after| / |S| = {np.abs(s_old - s_new).max() / np.abs(s_new).max():.1e}")
    os.unlink(fh.name)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3, 4],
                   choices=STRUCTURED_LEVELS)
    p.add_argument("--cases", nargs="+", default=["d"], choices=("a", "b", "c", "d"),
                   help="friction cases (default d, Example 4); case b uses circles")
    p.add_argument("--constraints", default="ellipse", choices=("ellipse", "circle"))
    p.add_argument("--variant", default="exact", choices=("exact", "inexact"))
    p.add_argument("--rtol", type=float, default=1e-4)
    p.add_argument("--config", default="A")
    p.add_argument("--precision", default="auto",
                   choices=("auto", "double", "mixed", "single"),
                   help="how F applies its dense S (DualProblem.set_precision)")
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--timeout", type=float, default=3600.0, help="per run, seconds")
    p.add_argument("--max-memory-gb", type=float, default=MAX_MEMORY_GB,
                   help="kill a run whose processes together hold more resident memory "
                   "(GB, default %(default)s)")
    p.add_argument("--out", default="output/benchmarks/scaling")
    p.add_argument("--markdown", metavar="JSON", help="print Markdown tables of a scaling.json "
                   "and exit")
    p.add_argument("--kplus-before-after", action="store_true",
                   help="time the K⁺/S set-up of the level-1 cube before (commit 4602655) and "
                   "after the dense Cholesky, and exit")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--level", type=int, help=argparse.SUPPRESS)
    p.add_argument("--case", help=argparse.SUPPRESS)
    p.add_argument("--tag", help=argparse.SUPPRESS)
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    if args.kplus_before_after:
        return kplus_before_after()
    if args.markdown:
        print(markdown(Path(args.markdown)))
        return 0
    return worker(args) if args.worker else driver(args)


if __name__ == "__main__":
    sys.exit(main())
