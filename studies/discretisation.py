"""The two-beam discretisation beside the paper's Table 1: sizes, dual split, set-up cost.

    .venv/bin/python studies/discretisation.py                    # level 1
    .venv/bin/python studies/discretisation.py --levels 1 2 3 4   # all of Table 1
    mpirun -n 2 .venv/bin/python studies/discretisation.py --levels 2 --setup

Reads top to bottom: parameters, for each level the gmsh mesh (2k x k x k cubes per body,
10^3 hexahedra each), its TFETI tearing (gluing, Dirichlet, contact rows), optionally the
set-up of the dual (factorisation, S blocks, F) with timings, then a table of our counts beside
Table 1, ``summary.json`` and the mesh with subdomain and face tags as XDMF (rank 0).
"""

from __future__ import annotations

from mpi4py import MPI

import argparse
import logging
import sys
import time
from pathlib import Path

import dolfinx.io

from orthofric.benchmarks.two_beams.cases import (
    CONFIGURATIONS,
    DEFAULT_CONFIGURATION,
    STRUCTURED_LEVELS,
    get_configuration,
)
from orthofric.benchmarks.two_beams.mesh import build_mesh, tagged_dolfinx_mesh
from orthofric.benchmarks.two_beams.problem import discretise_two_beams
from orthofric.feti.dual import DualProblem
from orthofric.feti.kplus import SubdomainSolvers
from orthofric.feti.tearing import ContactRows, tear
from orthofric.io.summary import write_summary
from orthofric.io.tables import format_comparison, paper_table1

COMM = MPI.COMM_WORLD
log = logging.getLogger("discretisation")


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[1], choices=STRUCTURED_LEVELS,
                        help="decomposition levels k (default 1)")
    parser.add_argument("--config", default=DEFAULT_CONFIGURATION, choices=sorted(CONFIGURATIONS),
                        help="clamping and load configuration (default %(default)s)")
    parser.add_argument("--setup", action="store_true",
                        help="also build the dual (K⁺, S blocks, F) and time F applications")
    parser.add_argument("--repeat", type=int, default=10,
                        help="F applications to time with --setup (default %(default)s)")
    parser.add_argument("--no-xdmf", action="store_true", help="skip the mesh XDMF files")
    parser.add_argument("--msh", action="store_true",
                        help="also write gmsh's own mesh to <out>/two_beams_k<K>.msh")
    parser.add_argument("--out", default="output/discretisation", help="output folder")
    return parser.parse_args(argv)


def time_f(dual: DualProblem, repeat: int) -> float:
    """Mean wall time (s) of one F application on a random λ (collective)."""
    x, y = dual.create_vec(), dual.create_vec()
    x.setRandom()
    dual.F.mult(x, y)  # warm-up
    COMM.Barrier()
    start = time.perf_counter()
    for _ in range(repeat):
        dual.F.mult(x, y)
    COMM.Barrier()
    elapsed = (time.perf_counter() - start) / repeat
    x.destroy()
    y.destroy()
    return elapsed


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO if COMM.rank == 0 else logging.WARNING,
                        format="%(name)s: %(message)s")
    out = Path(args.out)
    config = get_configuration(args.config)
    try:
        paper = paper_table1()
    except FileNotFoundError as err:  # ORTHOFRIC_PAPER_DIR names a missing folder: ours only
        log.warning("%s", err)
        paper = {}
    quantities = [("subdomains", "subdomains"), ("primal dofs", "primal_variables"),
                  ("dual dofs", "dual_variables"), ("  gluing", None), ("  Dirichlet", None),
                  ("  contact", None), ("equality constraints", "equality_constraints"),
                  ("contact pairs", "bound_constraints")]
    levels: dict[int, dict[str, object]] = {}

    for k in args.levels:
        # ---- mesh and tearing ----------------------------------------------------------------
        start = time.perf_counter()
        msh_path = out / f"two_beams_k{k}.msh" if args.msh else None
        mesh = build_mesh(k, comm=COMM, msh_path=msh_path)
        model = discretise_two_beams(mesh, config, COMM)
        decomp = model.decomp
        tearing = tear(decomp, model.loads, ContactRows())
        counts = {
            "subdomains": decomp.n_subdomains, "primal dofs": decomp.n_primal_dofs,
            "dual dofs": tearing.n_rows, "  gluing": tearing.counts["gluing"],
            "  Dirichlet": tearing.counts["dirichlet"], "  contact": tearing.counts["contact"],
            "equality constraints": 6 * decomp.n_subdomains,
            "contact pairs": tearing.counts["pairs"],
        }
        info: dict[str, object] = dict(counts=counts, groups=len(decomp.groups),
                                       mesh_seconds=time.perf_counter() - start)
        # ---- optional: the dual's set-up and the cost of one F application -----------------
        if args.setup:
            start = time.perf_counter()
            solvers = SubdomainSolvers(decomp, model.loads, COMM)
            info["factorisation_seconds"] = time.perf_counter() - start
            start = time.perf_counter()
            dual = DualProblem(solvers, ContactRows())
            info["dual_seconds"] = time.perf_counter() - start
            info["F_seconds"] = time_f(dual, args.repeat)
            dual.destroy()
        # ---- mesh with subdomain and face tags (rank 0) -------------------------------------
        if not args.no_xdmf and COMM.rank == 0:
            msh, cell_tags, facet_tags, legend = tagged_dolfinx_mesh(mesh)
            out.mkdir(parents=True, exist_ok=True)
            path = out / f"mesh_level{k}.xdmf"
            with dolfinx.io.XDMFFile(MPI.COMM_SELF, str(path), "w") as xdmf:
                xdmf.write_mesh(msh)
                msh.topology.create_connectivity(msh.topology.dim - 1, msh.topology.dim)
                xdmf.write_meshtags(cell_tags, msh.geometry)
                xdmf.write_meshtags(facet_tags, msh.geometry)
            info["xdmf"], info["face_tags"] = path, legend
        levels[k] = info

    # ---- table beside the paper ------------------------------------------------------------
    if COMM.rank == 0:
        headers = ["quantity"] + [h for k in args.levels for h in (f"k={k}", "paper")]
        rows = []
        for label, key in quantities:
            row: list[object] = [label]
            for k in args.levels:
                example = ("1", "none") if key == "bound_constraints" else ("all", "")
                ref = paper[(*example, key)][k - 1] if (*example, key) in paper else None
                row += [levels[k]["counts"][label], ref]
            rows.append(row)
        print(f"Two beams, configuration {config.name}, ranks {COMM.size}")
        print(format_comparison(rows, headers))
        if args.setup:
            for k in args.levels:
                info = levels[k]
                print(f"k={k}: {info['groups']} stiffness group(s); factorisation + S blocks "
                      f"{info['factorisation_seconds']:.2f} s, dual {info['dual_seconds']:.2f} s,"
                      f" one F application {1e3 * info['F_seconds']:.1f} ms")
        match = all(row[1 + 2 * i] == row[2 + 2 * i] for row in rows
                    for i in range(len(args.levels)) if row[2 + 2 * i] is not None)
        if paper:
            print("all counts equal Table 1" if match else "COUNTS DIFFER FROM TABLE 1")
    write_summary(out / "summary.json",
                         dict(config=config.name, ranks=COMM.size,
                              levels={str(k): v for k, v in levels.items()}), COMM)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
