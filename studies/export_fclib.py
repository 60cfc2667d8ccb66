"""Export the condensed two-beam contact problem in the FCLIB HDF5 format (issue 6).

For each level asked: the untorn problem assembled by dolfinx is condensed onto the contact
unknowns (Delassus matrix W = H K⁻¹ Hᵀ, free velocity q = H K⁻¹ f; orthotropic cones mapped to
unit isotropic ones by S_r = diag(1, F1, F2), see ``orthofric.io.fclib``), written as an FCLIB
*local* problem together with orthofric's own solution (TFETI + SMALSE-M/KPRGP, exact
Coulomb fixed point), read back, and checked: the file's data equal what was written, and our
solution satisfies the FCLIB problem (natural-map residual of De Saxcé's complementarity form).
Any FCLIB-reading solver (Siconos fc3d, ...) can then be run on exactly our problem.

    .venv/bin/python studies/export_fclib.py --levels 1 2 --case d --out output/fclib

Writes ``two_beams_k<K>_<config>_<case>.hdf5`` (the load, configuration, case, friction
axes and the coordinates of every contact pair recorded under ``/orthofric/metadata``; the
stored reaction is zero at the contacts the problem leaves free, the zero rows of W and q) and
``export.json`` (sizes, times, residuals). Serial.
"""

from __future__ import annotations

from mpi4py import MPI

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from orthofric.benchmarks.two_beams.cases import CONFIGURATIONS, FRICTION_CASES, get_friction_case
from orthofric.benchmarks.two_beams.study import build_scene, run_case
from orthofric.fem.elasticity import assemble_primal
from orthofric.io.fclib import (
    FclibInfo,
    condense_contact,
    fclib_residual,
    read_fclib_local,
    read_fclib_metadata,
    read_fclib_solution,
    write_fclib_local,
)
from orthofric.post import contact_fields


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--levels", type=int, nargs="+", default=[1], choices=(1, 2, 3, 4))
    p.add_argument("--case", default="d", choices=sorted(FRICTION_CASES))
    p.add_argument("--config", default="A", choices=sorted(CONFIGURATIONS))
    p.add_argument("--rtol", type=float, default=1e-8,
                   help="tolerance of our solution stored in the file (default %(default)g)")
    p.add_argument("--out", type=Path, default=Path("output/fclib"))
    return p.parse_args(argv)


def export_level(level: int, case_name: str, config: str, rtol: float, out: Path) -> dict:
    """Condense, solve, write, read back and check one level; returns the record."""
    case = get_friction_case(case_name)
    rec: dict[str, object] = dict(level=level, case=case_name, config=config)
    # ---- our solution on the TFETI dual ----------------------------------------------------
    t0 = time.perf_counter()
    scene = build_scene(level, config, comm=MPI.COMM_SELF)
    run = run_case(scene, case, "ellipse", "exact", rtol, monitor=False)
    if not run.result.converged:
        raise RuntimeError(f"level {level}: our solve did not converge ({run.result.reason})")
    fields = contact_fields(run, run.dual.recover(run.lam))
    rec["solve_s"] = time.perf_counter() - t0
    # ---- the condensed problem ---------------------------------------------------------------
    t0 = time.perf_counter()
    primal = assemble_primal(scene.decomp, scene.loads, np.array(case.t1),
                             np.array(case.t2))
    fr = primal.free_dofs
    problem = condense_contact(primal.K[fr][:, fr], primal.f[fr], primal.N[:, fr],
                               primal.T1[:, fr], primal.T2[:, fr], case.f1, case.f2)
    rec["condense_s"] = time.perf_counter() - t0
    rec["contacts"] = problem.n_contacts
    lam_n = np.zeros(problem.n_contacts)
    lam_t = np.zeros((problem.n_contacts, 2))
    lam_n[fields["pairs"]] = fields["lam_n"]
    lam_t[fields["pairs"]] = fields["lam_t"]
    r_hat = problem.from_multipliers(lam_n, lam_t)
    # ---- write, read back --------------------------------------------------------------------
    path = out / f"two_beams_k{level}_{config}_{case_name}.hdf5"
    load_p = scene.config.tractions[0].p if scene.config.tractions else 0.0
    metadata = dict(level=float(level), configuration=config,
                    configuration_description=scene.config.description, case=case_name,
                    case_description=case.description, load_p_Pa=load_p, F1=case.f1,
                    F2=case.f2, t1=np.array(case.t1), t2=np.array(case.t2),
                    contact_points_m=scene.decomp.contact.points,
                    rtol_of_solution=rtol)
    t0 = time.perf_counter()
    write_fclib_local(path, problem, solution=r_hat, metadata=metadata, info=FclibInfo(
        title=f"orthofric two beams, level {level}, case ({case_name}), configuration {config}, "
              f"p = {load_p:g} Pa"))
    rec["write_s"] = time.perf_counter() - t0
    back = read_fclib_local(path)
    r_back, _ = read_fclib_solution(path)
    meta = read_fclib_metadata(path)
    rec["read_back_equal"] = bool(np.array_equal(back.W, problem.W)
                                  and np.array_equal(back.q, problem.q)
                                  and np.array_equal(back.mu, problem.mu)
                                  and np.array_equal(r_back, r_hat)
                                  and np.array_equal(meta["contact_points_m"],
                                                     scene.decomp.contact.points)
                                  and meta["configuration"] == config)
    rec["free_contacts"] = int(back.free_contacts().sum())
    # ---- our solution in FCLIB's terms -------------------------------------------------------
    # ρ = 1/‖Ŵ‖ makes the natural map dimensionally consistent (r in N, u in m)
    rho = 1.0 / np.linalg.norm(back.W, 2)
    res = fclib_residual(back, r_back, rho=rho)
    rec.update(file=str(path), file_mb=path.stat().st_size / 2**20, rho=rho,
               natural_map_residual=res, relative_residual=res / np.linalg.norm(r_back),
               zero_reaction_residual=fclib_residual(back, np.zeros_like(r_back), rho=rho)
               / np.linalg.norm(r_back))
    return rec


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    if MPI.COMM_WORLD.size > 1:
        print("export_fclib.py is serial (the condensation factorises the untorn K)",
              file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    records = []
    for level in args.levels:
        rec = export_level(level, args.case, args.config, args.rtol, args.out)
        records.append(rec)
        print(f"[fclib] level {level}: {rec['contacts']} contacts -> {rec['file']} "
              f"({rec['file_mb']:.1f} MiB); read back equal: {rec['read_back_equal']}; our "
              f"solution's natural-map residual ‖φ‖/‖r̂‖ = {rec['relative_residual']:.2e} "
              f"(r̂ = 0 gives {rec['zero_reaction_residual']:.2e}); solve {rec['solve_s']:.1f} s,"
              f" condense {rec['condense_s']:.1f} s", flush=True)
    (args.out / "export.json").write_text(json.dumps(records, indent=2) + "\n")
    print(f"[fclib] wrote {args.out / 'export.json'}")
    return 0 if all(r["read_back_equal"] for r in records) else 3


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
