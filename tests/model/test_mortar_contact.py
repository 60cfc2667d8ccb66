"""Mortar contact of non-matching surfaces through the problem file (slave, master).

- The contact patch test: two blocks meshed separately with different sizes (hexahedra 3 on
  4 per edge, tetrahedra of sizes 0.35 and 0.25), pressed together by a prescribed
  displacement of the top, rollers on the bottom and on the faces x = 0 and y = 0: uniaxial
  stress, σ = δ / (h/E1 + h/E2). The mortar rows pass it exactly: the contact pressure
  λ_r / ω_r is σ at every slave node to 1e-8 relative and u is the closed-form linear field
  (u_z piecewise linear in z, u_x = ν_i σ x / E_i) to 1e-8 of its largest value.
  With two subdomains per body, on one rank and (mpi) on two, where master nodes of a pair
  are on the other rank.
- ``orthofric check`` reports the overlap against both surfaces' areas; ``run`` writes the
  contact output of mortar pairs, and the support carries the contact force.
- Orthotropic Coulomb on non-matching meshes: the dual with the mortar rows against the
  primal Clarabel reference on the same operators.
- Two contacts, one node to node and one mortar, merged: each keeps its kind, against Clarabel.
- On matching surfaces discretise keeps the node-to-node pairs, and the mortar rows built on
  the same surfaces are those pairs to rounding.
"""

from mpi4py import MPI

import json
from pathlib import Path

import numpy as np
import pytest

from orthofric.fem.contact import mortar_interface
from orthofric.fem.mortar import mortar_coupling
from orthofric.model.discretise import discretise
from orthofric.model.problem import Body, Contact, Dirichlet, Problem, SolverSettings
from orthofric.post import contact_fields
from orthofric.run import solve_model
from tests.model_helpers import (
    blocks_geo,
    problem_toml,
    punch_geo,
    two_punches_geo,
    two_punches_problem,
)

DELTA = 1e-4  # m, the top pressed down
LOWER, UPPER = Body("lower", 2.0e11, 0.3, 2), Body("upper", 7.0e10, 0.33, 2)
COMM = MPI.COMM_WORLD


def blocks(geo: Path) -> Problem:
    rollers = tuple(Dirichlet(f"{b}_{x}", (0.0, 0.0, 0.0), (c,))
                    for b in ("lower", "upper") for x, c in (("x0", "x"), ("y0", "y")))
    return Problem(
        geo, (LOWER, UPPER),
        dirichlet=(Dirichlet("lower_bottom", (0.0, 0.0, 0.0), ("z",)),
                   Dirichlet("upper_top", (0.0, 0.0, -DELTA), ("z",))) + rollers,
        contacts=(Contact(slave="upper_bottom", master="lower_top", law="frictionless"),),
        solver=SolverSettings(rtol=1e-12))


def closed_form(points: np.ndarray, body: np.ndarray) -> tuple[float, np.ndarray]:
    """σ (compression, Pa) and u of the uniaxial stress state (lower body 0, upper 1)."""
    h = 0.5
    sigma = DELTA / (h / LOWER.E + h / UPPER.E)
    E = np.where(body == 0, LOWER.E, UPPER.E)
    nu = np.where(body == 0, LOWER.nu, UPPER.nu)
    z = points[:, 2]
    uz = np.where(body == 0, -sigma * z / LOWER.E,
                  -sigma * h / LOWER.E - sigma * (z - h) / UPPER.E)
    lateral = (nu * sigma / E)[:, None] * points[:, :2]
    return sigma, np.c_[lateral, uz]


@pytest.mark.mpi
@pytest.mark.parametrize(("cells", "lower", "upper"), [("hex", 3, 4), ("tet", 0.35, 0.25)])
def test_contact_patch_test_on_non_matching_meshes(tmp_path_factory, cells, lower, upper):
    geo = (blocks_geo(tmp_path_factory.mktemp("blocks") / "blocks.geo", lower, upper, cells)
           if COMM.rank == 0 else None)
    model = discretise(blocks(Path(COMM.bcast(str(geo) if geo else None, root=0))), COMM)
    contact = model.decomp.contact
    assert contact.is_mortar
    assert contact.covered.sum() == pytest.approx(1.0, rel=1e-12)  # the overlap: the square
    run, field, _ = solve_model(model, COMM, monitor=False)
    assert run.result.converged
    u = run.dual.recover(run.lam)
    points = run.dual.primal_points
    sigma, u_ref = closed_form(points, model.decomp.replicate(model.decomp.node_body))
    fields = contact_fields(run, field)
    assert np.abs(u - u_ref).max() < 1e-8 * np.abs(u_ref).max()
    if COMM.rank == 0:
        assert len(fields["normal_stress"]) == contact.size
        assert np.abs(fields["normal_stress"] / sigma - 1.0).max() < 1e-8


def test_matching_surfaces_keep_the_node_to_node_rows(tmp_path):
    geo = punch_geo(tmp_path / "punch.geo", 2, gap=0.01)
    problem = Problem(geo, (Body("slab", 2e11, 0.3), Body("punch", 2e11, 0.3)),
                      dirichlet=(Dirichlet("slab_bottom"), Dirichlet("punch_top", (0, 0, -0.02))),
                      contacts=(Contact(slave="punch_bottom", master="slab_top",
                                        law="frictionless"),))
    model = discretise(problem, MPI.COMM_SELF)
    pairs = model.decomp.contact
    assert not pairs.is_mortar and pairs.size == 9
    # the mortar rows of the same surfaces, built from the record discretise kept
    record, numbering = model.record, model.numbering
    s, m = model.surfaces["punch_bottom"], model.surfaces["slab_top"]
    pts, cells = record.points, record.cells
    out = (lambda g: pts[g.facets].mean(axis=1) - pts[cells[g.cell]].mean(axis=1))
    coupling = mortar_coupling(pts, s.facets, out(s), m.facets, out(m))
    mortar = mortar_interface(pts, coupling, s.facets,
                              numbering.primal_node(1, coupling.slave_nodes),
                              numbering.primal_node(0, coupling.master_nodes))
    ptr, master, coef = mortar.coupling()
    assert np.array_equal(np.diff(ptr), np.ones(9))  # one master node per slave node
    assert np.allclose(coef, 1.0, rtol=0, atol=1e-13)
    for name in ("primal1", "primal2"):
        assert np.array_equal(getattr(mortar, name), getattr(pairs, name))
    for name in ("normal", "weights", "gap"):
        assert np.allclose(getattr(mortar, name), getattr(pairs, name), rtol=1e-13, atol=1e-15)


def test_check_reports_the_overlap_and_run_writes_the_mortar_contact(tmp_path, capsys):
    from orthofric.cli import main

    blocks_geo(tmp_path / "blocks.geo", 3, 4)
    problem = problem_toml(tmp_path / "problem.toml", f"""
        [mesh]
        file = "blocks.geo"
        [[body]]
        group = "lower"
        E = {LOWER.E}
        nu = {LOWER.nu}
        [[body]]
        group = "upper"
        E = {UPPER.E}
        nu = {UPPER.nu}
        [[dirichlet]]
        group = "lower_bottom"
        [[dirichlet]]
        group = "upper_top"
        value = [0.0, 0.0, {-DELTA}]
        [[contact]]
        slave = "upper_bottom"
        master = "lower_top"
        law = "coulomb"
        friction = 0.3
        [solver]
        rtol = 1e-6
        """)
    assert main(["check", str(problem)]) == 0
    out = capsys.readouterr().out
    assert ("25 pairs, gap " in out and "mortar (non-matching meshes), overlap 1 m^2: "
            "slave upper_bottom 1 m^2, master lower_top 1 m^2" in out)
    assert main(["run", str(problem), "--out", str(tmp_path / "out"), "--no-pictures"]) == 0
    summary = json.loads((tmp_path / "out/summary.json").read_text())
    assert summary["converged"] and (tmp_path / "out/contact.xdmf").exists()
    # the bottom carries the contact force: Σ_r λ_r on the slave nodes
    react = summary["reactions"]
    assert react["lower_bottom"][2] == pytest.approx(summary["normal_contact_force_N"], rel=1e-5)


def test_coulomb_on_non_matching_meshes_against_clarabel(tmp_path):
    """A punch (nodes every 1/4) dragged sideways on a slab (nodes every 1/2) with orthotropic
    friction: the TFETI dual with the mortar rows against the primal Clarabel fixed point on
    the untorn K with the same mortar operators N, T1, T2 (``ContactInterface.operators``)."""
    from tests.integration.test_run import clarabel_reference

    geo = punch_geo(tmp_path / "punch.geo", 2)
    geo.write_text(geo.read_text().replace("2 * n + 1", "n + 1"))
    problem = Problem(geo, (Body("slab", 7e10, 0.33, 2), Body("punch", 2.1e11, 0.3)),
                      dirichlet=(Dirichlet("slab_bottom"),
                                 Dirichlet("punch_top", (2e-5, 0.0, -1e-4))),
                      contacts=(Contact(slave="punch_bottom", master="slab_top",
                                        friction=(0.4, 0.2), axis=(1.0, 1.0, 0.0)),),
                      solver=SolverSettings(rtol=1e-6))
    model = discretise(problem, MPI.COMM_SELF)
    assert model.decomp.contact.is_mortar
    run, _, _ = solve_model(model, MPI.COMM_SELF, monitor=False)
    assert run.result.converged
    u = run.dual.recover(run.lam)
    u_ref, lam_ref = clarabel_reference(model)
    assert np.abs(u - u_ref).max() < 1e-4 * np.abs(u_ref).max()
    lam_n = run.contact.normal(run.lam)[np.argsort(run.dual.contact_pairs)]
    assert np.linalg.norm(lam_n - lam_ref) < 1e-3 * np.linalg.norm(lam_ref)


def test_node_to_node_and_mortar_contacts_in_one_problem(tmp_path):
    """Two punches on one slab, the first on the slab's grid (node to node), the second not
    (mortar): the merged pairs keep each kind, check says which, and the dual with both
    against the primal Clarabel reference."""
    from orthofric.cli import describe
    from tests.integration.test_run import clarabel_reference

    geo = two_punches_geo(tmp_path / "two_punches.geo")
    geo.write_text(geo.read_text().replace("Transfinite Curve{5, 7, 9, 11} = 4;",
                                           "Transfinite Curve{5, 7} = 4;\nTransfinite Curve"
                                           "{9, 11} = 3;")
                   .replace("Transfinite Curve{6, 8, 10, 12} = 5;",
                            "Transfinite Curve{6, 8} = 5;\nTransfinite Curve{10, 12} = 4;"))
    problem = two_punches_problem(geo, 1e-6)
    model = discretise(problem, MPI.COMM_SELF)
    contact, (n_a, n_b) = model.decomp.contact, model.contact_sizes
    assert (n_a, n_b) == (20, 12) and contact.is_mortar
    mortar = contact.mortar_pairs()
    assert not mortar[:n_a].any() and mortar[n_a:].all()
    text = describe(model)
    assert "node to node, overlap 0.12 m^2" in text and "mortar (non-matching meshes)" in text
    run, _, _ = solve_model(model, MPI.COMM_SELF, monitor=False)
    assert run.result.converged
    u = run.dual.recover(run.lam)
    u_ref, _ = clarabel_reference(model)
    assert np.abs(u - u_ref).max() < 1e-4 * np.abs(u_ref).max()
