"""The two-beam study of issue 5 end to end: ``run_two_beams`` and the ``studies/two_beams.py``
CLI at level 1 (summary keys and Table 1 sizes, XDMF contents, pictures, which constraint sets
each scene carries, non-convergence, refused input, the same results under MPI).
"""

from __future__ import annotations

from mpi4py import MPI

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.cases import get_friction_case
from orthofric.benchmarks.two_beams.study import Scene, run_case, run_two_beams
from orthofric.feti.dual import DualProblem
from orthofric.friction.contact_qp import ContactQP
from orthofric.post import (
    OPEN_RTOL,
    SLIP_RTOL,
    STATUS_OPEN,
    STATUS_SLIP,
    STATUS_STICK,
    contact_fields,
)
from tests.friction_helpers import assert_coulomb_conditions, collect, rel_max, serial_and_parallel
from tests.marks import parallel_only

COMM = MPI.COMM_WORLD
ROOT = Path(__file__).resolve().parents[2]
CLI = ROOT / "studies" / "two_beams.py"
M = 231
"""Contact pairs at level 1 (21 x 11)."""
TABLE1_LEVEL1 = dict(primal_dofs=15972, dual_dofs=2145, equality_constraints=24,
                     bound_constraints=M)
SUMMARY_KEYS = ("level", "subdomains", "case", "constraints", "config", "load_p", "ranks",
                "primal_dofs", "dual_dofs", "equality_constraints", "bound_constraints",
                "bound_active", "cone_constraints", "cone_active", "outer_iterations",
                "hessian_multiplications", "max_u1_mm", "max_u2_mm", "max_u3_mm", "max_norm_u_mm",
                "n_open", "n_stick", "n_slip", "normal_contact_force_N", "units",
                "converged", "reason", "wall_time_s")
OUTPUTS = ("u.xdmf", "u.h5", "u.pvd", "u000000.pvtu", "u_p0_000000.vtu", "contact.xdmf",
           "contact.h5", "contact.pvd", "contact000000.pvtu", "contact_p0_000000.vtu",
           "deformed.png", "normal_stress.png", "tangential_stress_norm.png",
           "scaled_tangential_stress_norm.png", "relative_tangential_displacement_norm.png",
           "contact_status.png", "contact_zone.png")
N_NODES = 2 * 21 * 11 * 11
"""Nodes of the two bodies at level 1 (the contact nodes twice)."""
MPI_RTOL = 1e-6
"""Fixed-point tolerance of the serial/parallel comparison (SMALSE-M: 0.1 of it)."""


def _say(msg: str) -> None:
    if COMM.rank == 0:
        print(f"\n[study] {msg}")


@pytest.fixture(scope="module")
def scene_b(scene1_b) -> Scene:
    return scene1_b


@pytest.fixture
def out_dir(tmp_path_factory) -> Path:
    """One folder, the same on every rank."""
    path = tmp_path_factory.mktemp("study") if COMM.rank == 0 else None
    return Path(COMM.bcast(str(path) if path else None, root=0))


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    for k in [k for k in env if k.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_ess"))]:
        env.pop(k)  # a serial child of an mpirun rank must not join the parent's job
    return env


def _cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(CLI), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, env=_env())


def _read_summary(path: Path) -> dict:
    return json.loads((path / "summary.json").read_text())


# --------------------------------------------------------------------------- in process
@pytest.mark.mpi
def test_summary_xdmf_isotropic(scene_b, out_dir):
    """Case (b) on B: every summary key, Table 1 sizes, discs, XDMF fields on Γc."""
    import h5py

    s = run_two_beams(level=1, case="b", config="B", pictures=False, out=out_dir,
                      scene=scene_b)
    on_disk = COMM.bcast(_read_summary(out_dir) if COMM.rank == 0 else None, root=0)
    for summary in (s, on_disk):
        missing = [k for k in SUMMARY_KEYS if k not in summary]
        assert not missing, f"summary lacks {missing}"
    assert on_disk["converged"] is True and on_disk["reason"] == "CONVERGED_FIXED_POINT"
    for k, v in TABLE1_LEVEL1.items():
        assert on_disk[k] == v, (k, on_disk[k], v)
    assert on_disk["level"] == 1 and on_disk["subdomains"] == 4 and on_disk["case"] == "b"
    assert on_disk["config"] == "B" and on_disk["load_p"] == 1e6
    assert on_disk["ranks"] == COMM.size
    assert on_disk["constraints"] == "circle"  # isotropic: discs, closed-form projection
    assert on_disk["cone_constraints"] == M and on_disk["dual_contact"] == 3 * M
    assert 0 < on_disk["bound_active"] < M and 0 < on_disk["cone_active"] <= M
    assert on_disk["outer_iterations"] > 0 and on_disk["hessian_multiplications"] > 0
    assert on_disk["fixed_point_steps"] > 2 and on_disk["wall_time_s"] > 0
    assert on_disk["max_norm_u_mm"] >= max(on_disk[f"max_u{i}_mm"] for i in (1, 2, 3)) > 0
    if COMM.rank == 0:
        for name in ("u.xdmf", "u.h5", "contact.xdmf", "contact.h5"):
            assert (out_dir / name).is_file(), name
        assert not any((out_dir / p).exists() for p in OUTPUTS if p.endswith(".png"))
        with h5py.File(out_dir / "contact.h5", "r") as h5:
            x = h5["Mesh/contact_face/geometry"][:]
            assert x.shape == (M, 3) and np.allclose(x[:, 2], 1.0)
            assert h5["Mesh/contact_face/topology"][:].shape == (200, 4)
            fields = {}
            for name in ("normal_stress", "tangential_stress", "tangential_stress_norm",
                         "scaled_tangential_stress_norm",
                         "relative_tangential_displacement_norm"):
                v = fields[name] = h5[f"Function/{name}/0"][:]
                assert v.shape == ((M, 3) if name == "tangential_stress" else (M, 1)), name
                assert np.all(np.isfinite(v)), name
        sn, tv = fields["normal_stress"].ravel(), fields["tangential_stress"]
        tn = fields["tangential_stress_norm"].ravel()
        assert sn.min() >= -1e-6 * sn.max() and sn.max() > 0
        np.testing.assert_allclose(tn, np.linalg.norm(tv, axis=1), atol=1e-9 * tn.max())
        assert np.abs(tv[:, 2]).max() <= 1e-12 * tn.max()  # in the contact plane (ν = e3)
        # isotropic: ‖F⁻¹σ_t‖ = ‖σ_t‖ / F ≤ σ_ν, up to the fixed-point tolerance (1e-4 by
        # default): the last Tresca solve bounds σ_t by F times the slip bound it was given,
        # the σ_ν of the step before
        np.testing.assert_allclose(fields["scaled_tangential_stress_norm"].ravel(), tn / 0.3,
                                   atol=1e-9 * tn.max())
        assert np.all(tn <= 0.3 * (sn + 1e-4 * sn.max()))
        assert fields["relative_tangential_displacement_norm"].max() > 0
        with h5py.File(out_dir / "u.h5", "r") as h5:
            u = h5["Function/displacement/0"][:]
        assert u.shape == (2 * 21 * 11 * 11, 3) and np.all(np.isfinite(u))  # two-body nodes
        # the summary's maxima are those of the written displacement (mm)
        for i in range(3):
            assert np.isclose(np.abs(u[:, i]).max() * 1e3, on_disk[f"max_u{i + 1}_mm"],
                              rtol=1e-12)
        assert np.isclose(np.linalg.norm(u, axis=1).max() * 1e3, on_disk["max_norm_u_mm"],
                          rtol=1e-12)


@pytest.mark.mpi
def test_u_is_recovered_and_written_per_rank(scene_b, out_dir):
    """recover_local holds only the nodes of the rank's subdomains; the u file is written in
    parallel from the ranks' pieces (each rank's dolfinx mesh is its subdomains' cells) and
    reads back with every node and the values of the replicated recover."""
    import h5py

    from orthofric.io.fields import write_displacement_xdmf
    from orthofric.run import displacement_function

    run = run_case(scene_b, "c", monitor=False)
    dual = run.dual
    field = dual.recover_local(run.lam)
    decomp = scene_b.decomp
    mine = np.unique(np.concatenate([decomp.nodes_of(s) for s in scene_b.solvers.local]))
    assert np.array_equal(field.nodes, mine)
    assert COMM.allreduce(int(field.owned.sum())) == decomp.n_primal_nodes
    u = dual.recover(run.lam)
    assert np.abs(field.values - u[field.nodes]).max() <= 1e-6 * np.abs(u).max()
    uh = displacement_function(dual, field)
    local_cells = sum(len(decomp.group(s).cells) for s in scene_b.solvers.local)
    assert uh.function_space.mesh.topology.index_map(3).size_local == local_cells
    write_displacement_xdmf(out_dir / "u.xdmf", uh)
    pts = dual.primal_points  # collective
    COMM.barrier()
    if COMM.rank == 0:
        with h5py.File(out_dir / "u.h5", "r") as h5:
            x = h5["Mesh/mesh/geometry"][:]
            written = h5["Function/displacement/0"][:]
        assert x.shape == (N_NODES, 3)
        # by position: a Γc point has two nodes (one per body); match either copy
        groups, inverse = np.unique(np.round(np.r_[pts, x], 9), axis=0, return_inverse=True)
        ref_group, file_group = inverse.ravel()[:len(pts)], inverse.ravel()[len(pts):]
        first = np.full(len(groups), -1)
        second = np.full(len(groups), -1)
        for node, g in enumerate(ref_group):
            (first if first[g] < 0 else second)[g] = node
        second = np.where(second < 0, first, second)
        err = np.minimum(np.abs(written - u[first[file_group]]).max(axis=1),
                         np.abs(written - u[second[file_group]]).max(axis=1))
        assert err.max() <= 1e-6 * np.abs(u).max()
    run.lam.destroy()
    dual.destroy()


@pytest.mark.mpi
def test_frictionless_scene_has_no_tangential_rows(scene_b, out_dir):
    """Case (a): 231 contact rows (not 693), no cones, no contact-zone picture."""
    s = run_two_beams(level=1, case="a", config="B", pictures=False, out=out_dir,
                      scene=scene_b)
    assert s["converged"] is True
    assert s["cone_constraints"] == 0 and s["cone_active"] == 0
    assert s["dual_contact"] == M and s["dual_dofs"] == 2145 - 2 * M
    assert s["constraints"] == "none" and s["fixed_point_steps"] == 1
    assert s["primal_dofs"] == 15972 and s["equality_constraints"] == 24
    assert s["bound_constraints"] == M


@pytest.mark.parametrize("case_name,constraints,kind", [
    ("a", "ellipse", "none"), ("b", "ellipse", "circle"), ("b", "circle", "circle"),
    ("c", "ellipse", "ellipse"), ("d", "ellipse", "ellipse"), ("d", "circle", "circle")])
def test_constraint_sets_per_scene(scene_b, case_name, constraints, kind):
    """Each scene carries only what it needs: frictionless no cone, isotropic discs,
    orthotropic ellipses or (option) the circular transformation of Remark 2.1."""
    from orthofric.qp.sets import CircleSet, EllipseSet

    case = get_friction_case(case_name)
    dual = DualProblem(scene_b.solvers, scene_b.rows_of(case))
    cqp = ContactQP(dual, case, constraints)
    assert cqp.kind == kind
    assert (dual.tangent_idx is None) == case.frictionless
    assert dual.counts["contact"] == (M if case.frictionless else 3 * M)
    if kind == "none":
        assert cqp.cone is None
    elif case.isotropic:
        assert type(cqp.cone) is CircleSet and not cqp.solver.circular
    else:
        assert type(cqp.cone) is EllipseSet
        assert cqp.solver.circular == (constraints == "circle")
    dual.destroy()


@pytest.mark.mpi
@parallel_only
def test_parallel_equals_serial(scene_b):
    """Case (b) on B solved on all ranks = solved on one rank (COMM_SELF on rank 0, sharing
    the factorisations), to the solver tolerance: maxima of u, active counts, iteration
    counts; the summary records the number of ranks, and the distributed solution satisfies
    the friction law at every node. (Skipped on one rank, where both runs are the same run.)"""
    ref, out = serial_and_parallel(scene_b, "b", rtol=MPI_RTOL)
    s = out.summary
    r = ref.summary
    assert r["ranks"] == 1 and s["ranks"] == COMM.size
    assert r["converged"] and s["converged"]
    d = {k: abs(s[k] - r[k]) / r["max_norm_u_mm"]
         for k in ("max_u1_mm", "max_u2_mm", "max_u3_mm", "max_norm_u_mm")}
    du = rel_max(out.u, ref.u)
    _say(f"{COMM.size} ranks vs serial: max|Δu|/max|u| {du:.2e}, maxima {d}; active bounds "
         f"{s['bound_active']} / {r['bound_active']}, cones within 1e-4 "
         f"{s['cone_near_active']} / {r['cone_near_active']} (to round-off "
         f"{s['cone_active']} / {r['cone_active']}); steps {s['fixed_point_steps']} / "
         f"{r['fixed_point_steps']}, F-mults {s['hessian_multiplications']} / "
         f"{r['hessian_multiplications']}")
    # fixed point to 1e-6, KKT to 1e-7 of ‖d‖: each run has u to ~2e-4 (test_friction:
    # ellipse vs circle, inexact vs Clarabel); measured 2 ranks vs 1: 7e-5, maxima 1e-5
    assert du <= 5e-4 and max(d.values()) <= 2e-4
    assert s["bound_active"] == r["bound_active"]
    assert s["cone_near_active"] == r["cone_near_active"]
    # pairs on the ellipse to round-off: a few stick/slip-boundary pairs may differ
    assert abs(s["cone_active"] - r["cone_active"]) <= 0.1 * M
    assert abs(s["fixed_point_steps"] - r["fixed_point_steps"]) <= 1
    assert abs(s["hessian_multiplications"] - r["hessian_multiplications"]) <= (
        0.25 * r["hessian_multiplications"])
    for k in ("primal_dofs", "dual_dofs", "equality_constraints", "bound_constraints",
              "cone_constraints"):
        assert s[k] == r[k]
    assert_coulomb_conditions(out, u_tol=1e-3, slip_tol=1e-2,
                              label=f"case b, B, {COMM.size} rank(s)")


@pytest.mark.mpi
def test_contact_status_follows_the_friction_law(scene_b):
    """contact_status and n_open/n_stick/n_slip against the friction law at each node (case
    c on B at rtol 1e-6, where open, sticking and slipping nodes all occur): open nodes carry
    no stress, sticking ones are strictly inside their ellipse and do not slip, slipping ones
    are on it and move against the friction (Remark 3.2)."""
    run = run_case(scene_b, "c", rtol=1e-6, monitor=False)
    out = collect(scene_b, run)
    fields = contact_fields(run, out.u)
    run.lam.destroy()
    run.dual.destroy()
    del run
    s = out.summary
    f = np.array([out.case.f1, out.case.f2])
    ln, lt = out.lam_n, out.lam_t
    g = np.linalg.norm(lt / f, axis=1)
    w = out.ut * f
    slip = np.linalg.norm(w, axis=1)
    is_open = ln <= OPEN_RTOL * ln.max()
    on_ellipse = ~is_open & (g >= (1 - SLIP_RTOL) * ln)
    sticks = ~is_open & ~on_ellipse
    counts = dict(n_open=int(is_open.sum()), n_stick=int(sticks.sum()),
                  n_slip=int(on_ellipse.sum()))
    _say(f"case c on B: {counts}, summary {[s[k] for k in counts]}")
    assert {k: s[k] for k in counts} == counts
    assert min(counts.values()) > 0, "a status that never occurs is not tested"
    assert s["n_open"] == s["bound_active"]
    assert np.isclose(s["normal_contact_force_N"], ln.sum(), rtol=1e-12)
    assert np.isclose(s["max_normal_stress_Pa"], (ln / out.weights).max(), rtol=1e-12)
    if COMM.rank == 0:
        status = fields["contact_status"]
        assert fields["pairs"].tolist() == list(range(M))
        assert np.array_equal(status == STATUS_OPEN, is_open)
        assert np.array_equal(status == STATUS_STICK, sticks)
        assert np.array_equal(status == STATUS_SLIP, on_ellipse)
    # the law at each node, to the accuracy of the solve at 1e-6
    assert np.all(g[is_open] <= 1e-6 * ln.max())  # no friction without pressure
    assert out.un[is_open].max() <= 1e-6 * np.abs(out.u).max()  # no penetration
    assert slip[sticks].max() <= 1e-3 * slip.max(), "a sticking node slips"
    moving = on_ellipse & (slip > 1e-2 * slip.max())
    assert moving.sum() >= 0.5 * on_ellipse.sum()
    law = np.linalg.norm(lt[moving] / f / ln[moving, None] - w[moving] / slip[moving, None],
                         axis=1)
    assert law.max() <= 1e-2, f"slipping nodes off the friction law by {law.max():.2e}"


# --------------------------------------------------------------------------- the CLI
def _plant_stale(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name in OUTPUTS:
        (out / name).write_text("stale output of an earlier run\n")


def test_cli_not_converged(tmp_path):
    """A run stopped by the iteration limit: exit code 2, converged false with a reason in
    the summary, and no XDMF or picture (stale ones of an earlier run removed)."""
    if COMM.rank != 0:
        pytest.skip("serial CLI run (rank 0 only)")
    out = tmp_path / "fail"
    _plant_stale(out)
    proc = _cli("--level", "1", "--case", "b", "--config", "B", "--out", str(out),
                "-qps_max_it", "5")
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert "NOT CONVERGED" in proc.stdout
    summary = _read_summary(out)
    assert summary["converged"] is False
    assert summary["reason"] and "DIVERGED" in summary["reason"]
    for k in SUMMARY_KEYS:
        assert k in summary, k
    left = [name for name in OUTPUTS if (out / name).exists()]
    assert not left, f"outputs of a failed run (or stale ones) left: {left}"


@pytest.fixture(scope="module")
def example4(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    """One CLI run of Example 4 (case d, configuration A) at level 1 with pictures."""
    if COMM.rank != 0:
        pytest.skip("serial CLI run (rank 0 only)")
    out = tmp_path_factory.mktemp("example4") / "d"
    return _cli("--level", "1", "--case", "d", "--out", str(out), "--load", "2e6"), out


def test_cli_converged_with_pictures(example4):
    """The CLI on case (d), configuration A: exit code 0, ellipses, XDMF, VTK and all
    pictures; each field file reads back through pictures.read_grid with every field at
    every node."""
    from orthofric.io.fields import CONTACT_FIELDS, read_grid

    proc, out = example4
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    summary = _read_summary(out)
    assert summary["converged"] is True and summary["constraints"] == "ellipse"
    assert summary["case"] == "d" and summary["config"] == "A" and summary["load_p"] == 2e6
    assert summary["cone_constraints"] == M and summary["dual_dofs"] == 2145
    assert summary["ranks"] == 1
    for name in OUTPUTS:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for name in (n for n in OUTPUTS if n.endswith(".png")):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    # progress on rank 0: one line per fixed-point step
    assert "Coulomb exact step   1" in proc.stdout
    face, bodies = read_grid(out / "contact.pvd"), read_grid(out / "u.pvd")
    assert face.n_points == M and face.n_cells == 200
    assert set(CONTACT_FIELDS) <= set(face.point_data.keys())
    assert bodies.n_points == N_NODES and bodies.n_cells == 2 * 20 * 10 * 10
    assert "displacement" in bodies.point_data.keys()
    norm = np.linalg.norm(bodies.point_data["displacement"], axis=1)
    assert np.isclose(norm.max() * 1e3, summary["max_norm_u_mm"], rtol=1e-12)
    status = face.point_data["contact_status"]
    assert [int(np.sum(status == k)) for k in (0, 1, 2)] == [
        summary["n_open"], summary["n_stick"], summary["n_slip"]]


def _readme_block(heading: str) -> str:
    """The first python code block of a README section."""
    text = (ROOT / "README.md").read_text()
    section = text.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_readme_viewing_recipe(example4, tmp_path):
    """The README's viewing recipe runs as written, off-screen, without a display, on the
    files of an Example 4 run (placed where the README expects them)."""
    proc, out = example4
    assert proc.returncode == 0
    (tmp_path / "output").mkdir()
    (tmp_path / "output" / "example4").symlink_to(out)
    env = _env()
    env.pop("DISPLAY", None)
    run = subprocess.run([sys.executable, "-c", _readme_block("Viewing the output")],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert run.stdout.split()[0] == str(M) and "contact_status" in run.stdout
    for name in ("normal_stress_3d.png", "deformed_view.png", "contact_status_pyvista.png"):
        png = tmp_path / name
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name


def test_cli_drop_clamped_pairs(tmp_path):
    """--drop-clamped-pairs end to end (configuration A, case d): exit code 0, 220 pairs, and
    the contact files hold the face of those pairs (the strip along the clamped edge left
    out) with every field on each of its nodes."""
    import h5py

    if COMM.rank != 0:
        pytest.skip("serial CLI run (rank 0 only)")
    out = tmp_path / "drop"
    proc = _cli("--level", "1", "--case", "d", "--drop-clamped-pairs", "--out", str(out))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    summary = _read_summary(out)
    kept = M - 11  # the 11 pairs on the clamped edge x = 0
    assert summary["converged"] is True and summary["contact_pairs"] == kept
    assert summary["bound_constraints"] == kept and summary["dual_contact"] == 3 * kept
    assert summary["n_open"] + summary["n_stick"] + summary["n_slip"] == kept
    for name in OUTPUTS:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    with h5py.File(out / "contact.h5", "r") as h5:
        x = h5["Mesh/contact_face/geometry"][:]
        assert x.shape == (kept, 3) and x[:, 0].min() > 0.05  # no node on x = 0
        assert h5["Mesh/contact_face/topology"][:].shape == (200 - 10, 4)
        for name in ("normal_stress", "contact_status"):
            assert h5[f"Function/{name}/0"].shape == (kept, 1), name


STUDIES_WITH_SOLVER = ("two_beams", "table1", "table2", "calibrate_stopping",
                       "benchmark_work_precision")
"""The studies that take -qps_* options."""


@pytest.mark.parametrize("study", STUDIES_WITH_SOLVER)
def test_help_lists_solver_options(study):
    """--help of every study that solves lists each -qps_* option with its default, from
    the solver's own table."""
    from orthofric.qp.solver import OPTIONS, TYPES, options_help

    if COMM.rank != 0:
        pytest.skip("serial CLI run (rank 0 only)")
    proc = subprocess.run([sys.executable, str(ROOT / "studies" / f"{study}.py"), "--help"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT, env=_env())
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = options_help().splitlines()
    # a title, then a heading and the options of the common table and of each type
    assert len(table) == 1 + 1 + len(OPTIONS) + sum(1 + len(t.OPTIONS) for t in TYPES.values())
    for line in table:
        assert line in proc.stdout, (study, line)


def test_cli_dash_help_prints_solver_options_and_runs(tmp_path):
    """-help (PETSc's option) prints the solver's table as well, and the run goes on."""
    from orthofric.qp.solver import options_help

    if COMM.rank != 0:
        pytest.skip("serial CLI run (rank 0 only)")
    proc = _cli("--level", "1", "--case", "a", "--config", "B", "--no-pictures", "--out",
                str(tmp_path / "a"), "-help")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert options_help().splitlines()[2] in proc.stdout
    assert _read_summary(tmp_path / "a")["converged"] is True


@pytest.mark.parametrize("args,name", [
    (("--level", "9"), "--level"), (("--case", "z"), "--case"),
    (("--constraints", "foo"), "--constraints"), (("--config", "NOPE"), "--config"),
    (("--load", "nan"), "--load"), (("--load", "-1"), "--load"), (("--load", "0"), "--load"),
    (("--rtol", "0"), "--rtol"), (("--rtol", "inf"), "--rtol"), (("--level", "x"), "--level"),
])
def test_cli_refuses_bad_input(tmp_path, args, name):
    """Exit code 1 (not 2: that means 'not converged'), one line naming the parameter, no
    traceback, nothing written."""
    if COMM.rank != 0:
        pytest.skip("serial CLI run (rank 0 only)")
    proc = _cli(*args, "--out", str(tmp_path / "bad"), timeout=120)
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and "Traceback" not in proc.stderr, lines
    assert not (tmp_path / "bad").exists()
