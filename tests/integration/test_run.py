"""Contact solves through the general path (orthofric.model.run) and the ``orthofric`` command.

- The two beams through a problem file equal the built-in study (configurations A and B,
  cases a-d, level 1) to solver tolerance.
- The punch with 1, 2 and 8 subdomains per body gives the same u to solver tolerance.
- The punch (slave/master, prescribed displacement, orthotropic Coulomb) against the primal
  Clarabel reference.
- ``orthofric check`` / ``run``: output files and summary keys; bad input: exit 1, one line.
"""

from mpi4py import MPI

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.cases import FRICTION_CASES
from orthofric.benchmarks.two_beams.study import run_case
from orthofric.cli import main
from orthofric.fem.contact import tangent_frames
from orthofric.fem.elasticity import assemble_primal
from orthofric.feti.dual import DualProblem
from orthofric.feti.kplus import SubdomainSolvers
from orthofric.feti.tearing import ContactRows
from orthofric.friction.solve import solve_dual
from orthofric.model.discretise import discretise
from orthofric.model.mesh import read_gmsh
from orthofric.model.problem import Body, Contact, Dirichlet, Problem, SolverSettings, Traction
from orthofric.run import solve_model
from tests.model_helpers import punch_geo, two_punches_geo, two_punches_problem

COMM = MPI.COMM_WORLD
ROOT = Path(__file__).resolve().parents[2]
RTOL = 1e-6
BEAM_RTOL = 1e-5


@pytest.fixture(scope="module")
def geo_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("geo") if COMM.rank == 0 else None
    return Path(COMM.bcast(str(path) if path else None, root=0))


def by_position(points: np.ndarray, body: np.ndarray) -> np.ndarray:
    """Order of nodes by (body, rounded coordinates): compares two numberings of one mesh."""
    q = np.round(points, 9)
    return np.lexsort((q[:, 2], q[:, 1], q[:, 0], body))


@pytest.mark.parametrize("config", ["A", "B"])
def test_two_beams_through_a_problem_file_equal_the_study(config, request):
    """(serial only: 16 level-1 solves; the parallel path is covered by the punch tests)"""
    gmsh_model = read_gmsh(ROOT / "examples/two_beams/two_beams.geo", COMM)
    clamp = {"A": "upper_x0", "B": "upper_x1"}[config]
    problem = Problem(ROOT / "examples/two_beams/two_beams.geo",
                      (Body("lower", 2.1e11, 0.3, "mesh"), Body("upper", 2.1e11, 0.3, "mesh")),
                      dirichlet=(Dirichlet("lower_x0"), Dirichlet(clamp)),
                      tractions=(Traction("upper_top", (0.0, 0.0, -1e6)),),
                      contacts=(Contact(group="contact", friction=0.3),),
                      solver=SolverSettings(dirichlet="B"))  # the study's TFETI rows
    model = discretise(problem, COMM, gmsh_model)
    solvers = SubdomainSolvers(model.decomp, model.loads, COMM)
    scene = request.getfixturevalue({"A": "scene1", "B": "scene1_b"}[config])
    assert model.decomp.n_primal_dofs == scene.decomp.n_primal_dofs == 15972  # Table 1
    mine = by_position(solvers.decomp.replicate(solvers.decomp.points),
                       solvers.decomp.replicate(solvers.decomp.node_body))
    theirs = by_position(scene.decomp.replicate(scene.decomp.points),
                         scene.decomp.replicate(scene.decomp.node_body))
    normal = model.decomp.contact.normal
    for name, case in FRICTION_CASES.items():
        t1, t2 = tangent_frames(normal, np.asarray(case.t1))
        dual = DualProblem(solvers, ContactRows(not case.frictionless, t1, t2))
        run = solve_dual(dual, case, rtol=BEAM_RTOL, monitor=False)
        reference = run_case(scene, name, rtol=BEAM_RTOL, monitor=False)
        assert run.result.converged and reference.result.converged
        assert dual.counts == reference.dual.counts
        u, u_ref = dual.recover(run.lam), reference.dual.recover(reference.lam)
        error = np.linalg.norm(u[mine] - u_ref[theirs]) / np.linalg.norm(u_ref)
        assert error < 10 * BEAM_RTOL, (config, name, error)
        for r in (run, reference):
            r.lam.destroy()
            r.dual.destroy()


def punch(geo: Path, subdomains: int = 1, law: str = "coulomb") -> Problem:
    return Problem(geo, (Body("slab", 7e10, 0.33, subdomains), Body("punch", 2.1e11, 0.3,
                                                                     subdomains)),
                   dirichlet=(Dirichlet("slab_bottom"),
                              Dirichlet("punch_top", (2e-5, 0.0, -1e-4))),
                   contacts=(Contact(slave="punch_bottom", master="slab_top", law=law,
                                     friction=(0.4, 0.2), axis=(1.0, 1.0, 0.0)),),
                   solver=SolverSettings(rtol=RTOL))


@pytest.fixture(scope="module")
def punch_geo_file(geo_dir):
    geo = geo_dir / "punch4.geo"
    if COMM.rank == 0:
        punch_geo(geo, 4)
    COMM.barrier()
    return geo


@pytest.mark.mpi
def test_subdomains_do_not_change_the_solution(geo_dir):
    geo = geo_dir / "punch2.geo"
    if COMM.rank == 0:
        punch_geo(geo, 2)
    COMM.barrier()
    u = {}
    for n in (1, 2, 8):
        model = discretise(punch(geo, n), COMM)
        assert model.decomp.n_subdomains >= 2 * n
        run, _, _ = solve_model(model, COMM, monitor=False)
        assert run.result.converged
        u_n = run.dual.recover(run.lam)
        d = model.decomp
        u[n] = u_n[by_position(d.replicate(d.points), d.replicate(d.node_body))]
        run.lam.destroy()
        run.dual.destroy()
    scale = np.linalg.norm(u[1])
    assert np.linalg.norm(u[2] - u[1]) < 10 * RTOL * scale
    assert np.linalg.norm(u[8] - u[1]) < 10 * RTOL * scale


def clarabel_reference(model):
    """u (n, 3) and λ_ν of the model's Coulomb problem by the primal Clarabel fixed point on
    the untorn K (prescribed values eliminated; independent of TFETI)."""
    from orthofric.friction.reference import solve_coulomb_clarabel

    rows = model.contact_rows
    primal = assemble_primal(model.decomp, model.loads, rows.t1, rows.t2)
    k, f = primal.K, primal.f
    dofs, values, free = primal.dirichlet_dofs, primal.dirichlet_values, primal.free_dofs
    assert np.all(abs(primal.N[:, dofs]).sum(axis=1) == 0)  # no contact node is prescribed
    f1, f2 = model.case.f1, model.case.f2
    if model.contact_rows.friction is not None:  # coefficients per contact
        f1, f2 = model.contact_rows.friction[:, 0], model.contact_rows.friction[:, 1]
    ref = solve_coulomb_clarabel(k[free][:, free], f[free] - k[free][:, dofs] @ values,
                                 primal.N[:, free], primal.T1[:, free], primal.T2[:, free],
                                 f1, f2)
    u = np.zeros(len(f))
    u[dofs], u[free] = values, ref.u
    return u.reshape(-1, 3), ref.lam_n


def test_punch_against_the_primal_clarabel_reference(punch_geo_file):
    model = discretise(punch(punch_geo_file, 2), MPI.COMM_SELF)
    run, field, _ = solve_model(model, MPI.COMM_SELF, monitor=False)
    assert run.result.converged
    u = run.dual.recover(run.lam)
    assert np.array_equal(field.values, u) and field.owned.all()  # serial: the same field
    u_ref, lam_ref = clarabel_reference(model)
    error = np.linalg.norm(u - u_ref) / np.linalg.norm(u_ref)
    assert error < 1e-4, error
    lam_n = np.zeros(model.decomp.contact.size)
    lam_n[run.dual.contact_pairs] = run.contact.normal(run.lam)
    assert np.linalg.norm(lam_n - lam_ref) < 1e-3 * np.linalg.norm(lam_ref)


def test_contacts_with_their_own_friction_against_clarabel(geo_dir):
    """Two punches on one slab, one contact each: orthotropic (0.5, 0.1) under one, isotropic
    0.3 under the other, both pushed sideways: per-pair coefficients in the sets, against the
    primal Clarabel reference with the same per-pair coefficients."""
    geo = two_punches_geo(geo_dir / "two_punches.geo") if COMM.rank == 0 else None
    geo = Path(COMM.bcast(str(geo) if geo else None, root=0))
    problem = two_punches_problem(geo, RTOL)
    model = discretise(problem, MPI.COMM_SELF)
    sizes = model.contact_sizes
    assert sizes == (20, 20)
    expected = np.repeat([[0.5, 0.1], [0.3, 0.3]], sizes, 0)
    assert np.array_equal(model.contact_rows.friction, expected)
    run, _, _ = solve_model(model, MPI.COMM_SELF, monitor=False)
    assert run.result.converged and run.contact.kind == "ellipse"
    u = run.dual.recover(run.lam)
    u_ref, lam_ref = clarabel_reference(model)
    error = np.abs(u - u_ref).max() / np.abs(u_ref).max()
    assert error < 1e-4, error
    # each punch slips on its own ellipse: ‖F⁻¹λ_t‖ = λ_ν at the slipping pairs
    ln, lt, f = run.contact.normal(run.lam), run.contact.tangential(run.lam), run.contact.friction
    slip = np.hypot(lt[:, 0] / f[:, 0], lt[:, 1] / f[:, 1])
    assert np.all(slip <= ln * (1 + 1e-4) + 1e-8 * ln.max())
    assert np.sum(slip > (1 - 1e-3) * ln) > 0


def test_a_body_held_by_contact_only(punch_geo_file):
    """The punch has no Dirichlet group: pressed down by a traction on its top, it is held by
    the normal contact and by friction (a floating body: its rigid motion comes from the
    contact rows, the tangential part from the sticking pairs). Against the primal Clarabel
    reference, and the contact force balances the load."""
    base = punch(punch_geo_file, 2)
    load = (0.0, 0.0, -1e7)  # Pa on the 0.5 x 0.5 top
    problem = replace(base, dirichlet=base.dirichlet[:1],
                      tractions=(Traction("punch_top", load),))
    model = discretise(problem, MPI.COMM_SELF)
    run, field, _ = solve_model(model, MPI.COMM_SELF, monitor=False)
    assert run.result.converged
    u = field.values
    with pytest.raises(ValueError, match="rigid motions"):  # normal rows alone do not fix it
        run.dual.recover(run.lam)
    u_ref, _ = clarabel_reference(model)
    error = np.abs(u - u_ref).max() / np.abs(u_ref).max()
    assert error < 1e-4, error
    # the contact carries the whole load: the force on the punch (Ω², slave side),
    # Σ λ_ν ν + λ_t1 t1 + λ_t2 t2, balances the traction times the top's area 0.25
    dual, ln, lt = run.dual, run.contact.normal(run.lam), run.contact.tangential(run.lam)
    force = (ln[:, None] * dual.contact_normal + lt[:, :1] * dual.contact_t1
             + lt[:, 1:] * dual.contact_t2).sum(axis=0)
    assert np.allclose(force, -0.25 * np.array(load), rtol=0, atol=1e-5 * 2.5e6), force


def test_a_floating_body_pushed_sideways_says_why_it_does_not_converge(punch_geo_file):
    """The same punch also pushed sideways: the first fixed-point step (slip bound 0) cannot
    balance that load, and the run says so instead of returning a result."""
    base = punch(punch_geo_file, 2)
    problem = replace(base, dirichlet=base.dirichlet[:1],
                      tractions=(Traction("punch_top", (1e6, 0.0, -1e7)),))
    model = discretise(problem, MPI.COMM_SELF)
    run = solve_dual(DualProblem(SubdomainSolvers(model.decomp, model.loads, MPI.COMM_SELF),
                                 model.contact_rows), model.case, rtol=RTOL, monitor=False)
    assert not run.result.converged
    assert "first fixed-point step, whose slip bound is 0" in run.result.reason


def test_check_and_run_write_what_the_study_writes(tmp_path, capsys):
    problem = ROOT / "examples/punch/problem.toml"
    small = tmp_path / "problem.toml"
    punch_geo(tmp_path / "punch.geo", 2, gap=1e-5)
    small.write_text(problem.read_text())  # the example's problem on a coarser punch.geo
    assert main(["check", str(small)]) == 0
    out = capsys.readouterr().out
    assert "slab: E 7e+10 Pa, nu 0.33, 32 cells" in out and "9 pairs, gap 1e-05..1e-05" in out
    assert "K+ (kplus auto): dense S for " in out and "ms per F application per rank" in out
    assert main(["run", str(small), "--out", str(tmp_path / "out"), "--no-pictures"]) == 0
    summary = json.loads((tmp_path / "out/summary.json").read_text())
    assert summary["converged"] and (tmp_path / "out/u.xdmf").exists()
    assert (tmp_path / "out/contact.xdmf").exists()
    for key in ("max_u1_mm", "max_u2_mm", "max_u3_mm", "max_norm_u_mm", "hessian_multiplications",
                "primal_dofs", "dual_dofs", "contact_pairs"):
        assert key in summary
    assert set(summary["bodies"]) == {"slab", "punch"}
    kplus = summary["kplus"]  # how F applied K⁺: subdomains and memory per method
    assert kplus["option"] == "auto"
    assert summary["precision"]["option"] == "double" and summary["precision"]["f_single"] == 0
    assert summary["gradient_replacements"] == 0
    assert (kplus["dense"]["subdomains"] + kplus["sparse"]["subdomains"]
            + kplus["schur"]["subdomains"]) == summary["subdomains"]
    assert summary["bodies"]["punch"]["max_u3_mm"] == pytest.approx(0.11, rel=1e-3)
    # the two supports hold the punch and the slab against each other; the slab's bottom
    # carries the normal contact force
    react = summary["reactions"]
    assert np.allclose(np.add(react["slab_bottom"], react["punch_top"]), 0.0,
                       atol=1e-6 * summary["normal_contact_force_N"])
    assert react["slab_bottom"][2] == pytest.approx(summary["normal_contact_force_N"], rel=1e-6)


@pytest.mark.parametrize(("change", "message"), [
    (('nu = 0.33\n', ''), "orthofric: error: body[0] (group 'slab'): nu: missing (required)"),
    (('master = "slab_top"', 'master = "slab_topp"'), "unknown group 'slab_topp'"),
])
def test_command_refuses_bad_input_with_one_line(tmp_path, change, message):
    text = (ROOT / "examples/punch/problem.toml").read_text()
    text = text.replace(*change)
    (tmp_path / "problem.toml").write_text(text)
    punch_geo(tmp_path / "punch.geo", 2, gap=1e-5)
    proc = subprocess.run([sys.executable, "-m", "orthofric.cli", "check",
                           str(tmp_path / "problem.toml")], capture_output=True, text=True,
                          cwd=ROOT, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr


def test_tresca_and_pure_elasticity_balance_the_forces(tmp_path):
    """The reactions balance the loads: punch and slab against each other under Tresca
    friction; one slab with a pressure and no contact (u.xdmf only, no contact output)."""
    from orthofric.run import run_model

    geo = punch_geo(tmp_path / "punch.geo", 2)
    tresca = Problem(geo, (Body("slab", 2e11, 0.3, 2), Body("punch", 2e11, 0.3)),
                     dirichlet=(Dirichlet("slab_bottom"),
                                Dirichlet("punch_top", (1e-5, 0.0, -1e-4))),
                     contacts=(Contact(slave="punch_bottom", master="slab_top", law="tresca",
                                       friction=(0.4, 0.2), slip_bound=1e7),),
                     solver=SolverSettings(rtol=RTOL))
    s = run_model(discretise(tresca, MPI.COMM_SELF), tmp_path / "tresca", MPI.COMM_SELF,
                  pictures=False)
    assert s["converged"] and s["cone_active"] > 0
    react = s["reactions"]
    assert np.allclose(np.add(react["slab_bottom"], react["punch_top"]), 0.0,
                       atol=1e-6 * s["normal_contact_force_N"])
    assert react["slab_bottom"][2] == pytest.approx(s["normal_contact_force_N"], rel=1e-5)
    # the punch is held by its top and the contact: the contact force on it (normal and
    # tangential resultants) balances its top's reaction; the friction opposes the push
    (contact,) = s["contact_forces"].values()
    force = np.add(contact["normal_force_N"], contact["tangential_force_N"])
    assert np.allclose(force + react["punch_top"], 0.0, atol=1e-6 * s["normal_contact_force_N"])
    assert contact["normal_N"] == pytest.approx(s["normal_contact_force_N"], rel=1e-12)
    assert contact["tangential_force_N"][0] < -0.01 * contact["normal_N"]
    assert contact["tangential_norm_N"] == pytest.approx(
        np.linalg.norm(contact["tangential_force_N"]))
    assert list(s["contact_forces"]) == ["punch_bottom/slab_top"] and s["warnings"] == []
    slab = Problem(geo, (Body("slab", 2e11, 0.3, 2),), dirichlet=(Dirichlet("slab_bottom"),),
                   tractions=(Traction("slab_top", pressure=1e6),),
                   solver=SolverSettings(rtol=RTOL))
    s = run_model(discretise(slab, MPI.COMM_SELF), tmp_path / "slab", MPI.COMM_SELF,
                  pictures=False)
    assert s["converged"] and s["contact_pairs"] == 0 and s["normal_contact_force_N"] == 0.0
    assert np.allclose(s["reactions"]["slab_bottom"], [0.0, 0.0, 1e6], atol=1e-5 * 1e6)
    assert (tmp_path / "slab/u.xdmf").exists() and not (tmp_path / "slab/contact.xdmf").exists()
