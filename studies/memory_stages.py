"""Resident and peak memory per rank after each stage of one two-beam run (issue 11).

Stages: imports, discretise (the general path, each rank making its own subdomains of the
structured lattice), solvers (K⁺ and S of the rank's groups), solve (dual and SMALSE-M,
Example 4 on configuration A), recover (u per rank), outputs (u.xdmf and contact.xdmf, no
pictures). Shows which stage holds what is still built on every rank. Writes
``<out>/memory_stages_k<level>_np<ranks>.json`` (GB, one entry per rank) and prints a table on
rank 0::

    .venv/bin/python studies/memory_stages.py --level 6 --out output/benchmarks/memory
    mpirun -n 2 .venv/bin/python studies/memory_stages.py --level 6 --out output/benchmarks/memory
"""

from __future__ import annotations

from mpi4py import MPI

import argparse
import json
import resource
from pathlib import Path

COMM = MPI.COMM_WORLD


def _rss_gb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1e6
    return float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--level", type=int, default=4, help="two-beam level k (1-8)")
    parser.add_argument("--out", type=Path, default=Path("output/benchmarks/memory"))
    args = parser.parse_args()
    stages: list[dict] = []

    def stage(name: str) -> None:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
        per_rank = COMM.gather((_rss_gb(), peak), root=0)
        if COMM.rank == 0:
            stages.append(dict(stage=name, rss_gb=[r for r, _ in per_rank],
                               peak_gb=[p for _, p in per_rank]))
            print(f"{name:12s} " + "  ".join(f"rss {r:.2f} peak {p:.2f}" for r, p in per_rank),
                  flush=True)

    stage("start")
    from orthofric.benchmarks.two_beams.cases import get_configuration
    from orthofric.benchmarks.two_beams.problem import discretise_lattice
    from orthofric.benchmarks.two_beams.study import Scene, run_case
    from orthofric.feti.kplus import SubdomainSolvers
    from orthofric.post import contact_fields
    from orthofric.run import write_outputs

    stage("imports")
    config = get_configuration("A")
    model = discretise_lattice(args.level, config, COMM)  # each rank its own subdomains
    stage("discretise")
    solvers = SubdomainSolvers(model.decomp, model.loads)
    scene = Scene(args.level, config, model, solvers, 0.0)
    stage("solvers")
    run = run_case(scene, "d", monitor=False)
    stage("solve")
    u = run.dual.recover_local(run.lam, run.contact.sticking(run.lam))
    stage("recover")
    out = args.out / f"memory_stages_k{args.level}_np{COMM.size}"
    write_outputs(out, run, u, contact_fields(run, u), pictures=False)
    stage("outputs")
    if COMM.rank == 0:
        path = args.out / f"memory_stages_k{args.level}_np{COMM.size}.json"
        path.write_text(json.dumps(dict(level=args.level, ranks=COMM.size,
                                        converged=bool(run.result.converged),
                                        stages=stages), indent=1))
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
