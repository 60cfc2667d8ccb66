"""Tests of the general discretisation (orthofric.model.mesh, .discretise) on small gmsh models.

- The tearing changes the solver, not the discrete solution: with the contact rows as
  bilateral gluing, the dual solved by projected CG gives the displacement of one untorn solve
  of the glued bodies (K assembled by dolfinx on the conforming mesh, Dirichlet dofs
  eliminated with their non-zero values, a pressure load), for Q1 and P1 and 1, 2, 8
  subdomains per body.
- Refusals that need the mesh, one test each, one line naming the entry.
"""

from mpi4py import MPI

from pathlib import Path

import numpy as np
import pytest

from orthofric.fem.elasticity import assemble_primal, solve_glued
from orthofric.feti.dual import DualProblem
from orthofric.feti.kplus import SubdomainSolvers
from orthofric.feti.pcg import solve_equality_dual
from orthofric.feti.tearing import ContactRows
from orthofric.model.discretise import discretise
from orthofric.model.problem import Body, Contact, Dirichlet, Problem, ProblemError, Traction
from tests.model_helpers import partitioned_msh, punch_geo, stacked_geo

COMM = MPI.COMM_WORLD


@pytest.fixture(scope="module")
def geo_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("geo") if COMM.rank == 0 else None
    return Path(COMM.bcast(str(path) if path else None, root=0))


def stacked(geo: Path, subdomains, law: str = "frictionless") -> Problem:
    """The stacked boxes: lower clamped at x = 0 with a prescribed settlement, z fixed at its
    bottom, upper displaced at x = 1, a pressure on top."""
    return Problem(
        geo, (Body("lower", 2.0e11, 0.3, subdomains), Body("upper", 7.0e10, 0.33, subdomains)),
        dirichlet=(Dirichlet("lower_x0", (0.0, 0.0, -1e-4)),
                   Dirichlet("lower_z0", (0.0, 0.0, -1e-4), ("z",)),
                   Dirichlet(5, (1e-4, 0.0, -2e-4))),  # upper_x1 by its number
        tractions=(Traction("upper_top", pressure=1e8),),
        contacts=(Contact(group="interface", law=law, friction=0.0 if law == "frictionless"
                          else (0.5, 0.1)),))


def glued_reference(problem) -> np.ndarray:
    """u on the body numbering from one untorn solve of the bodies glued at the interface
    (the problem discretised on this rank alone)."""
    model = discretise(problem, MPI.COMM_SELF)
    return solve_glued(model.decomp, model.loads)


@pytest.mark.mpi
@pytest.mark.parametrize(("cells", "subdomains"), [("hex", 1), ("hex", 8), ("tet", 2)])
def test_bilateral_gluing_against_untorn_solve(geo_dir, cells, subdomains):
    geo = geo_dir / f"stacked_{cells}.geo"
    if COMM.rank == 0:
        stacked_geo(geo, 4, h=None if cells == "hex" else 0.3)
    COMM.barrier()
    model = discretise(stacked(geo, subdomains))
    assert model.decomp.n_subdomains >= 2 * subdomains
    solvers = SubdomainSolvers(model.decomp, model.loads, COMM)
    dual = DualProblem(solvers, ContactRows(True, model.contact_rows.t1, model.contact_rows.t2))
    lam, result = solve_equality_dual(dual, rtol=1e-11)
    assert result.reason > 0
    u = dual.recover(lam)
    reference = COMM.bcast(glued_reference(model.problem) if COMM.rank == 0 else None, root=0)
    assert np.linalg.norm(u - reference) <= 1e-8 * np.linalg.norm(reference)
    # the prescribed values hold and the pressure (1e8 Pa on the unit top) is all there
    assert np.allclose(u.ravel()[model.loads.dofs], model.loads.values, atol=1e-12)
    whole = discretise(model.problem, MPI.COMM_SELF)  # every subdomain here
    assert abs(assemble_primal(whole.decomp, whole.loads).f[2::3].sum() + 1e8) < 1e-6 * 1e8
    lam.destroy()
    dual.destroy()


@pytest.mark.mpi
def test_subdomains_from_partitions_stored_in_the_file(geo_dir):
    """``subdomains = "mesh"`` on a .msh partitioned by gmsh: one subdomain per partition of
    each body, and the gluing solve still equals the untorn solve."""
    geo = geo_dir / "stacked_parts.geo"
    msh = None
    if COMM.rank == 0:
        msh = partitioned_msh(stacked_geo(geo, 4, h=0.3), 3)
    msh = Path(COMM.bcast(str(msh) if msh else None, root=0))
    model = discretise(stacked(msh, "mesh"))
    cuts = COMM.allreduce(np.bincount(model.decomp.subdomain_body, minlength=2)).tolist()
    # gmsh cuts the whole mesh in 3: each body holds some of the parts, 4 to 6 in all
    assert 4 <= sum(cuts) <= 6 and min(cuts) >= 1, cuts
    dual = DualProblem(SubdomainSolvers(model.decomp, model.loads, COMM),
                       ContactRows(True, model.contact_rows.t1, model.contact_rows.t2))
    lam, result = solve_equality_dual(dual, rtol=1e-11)
    assert result.reason > 0
    reference = COMM.bcast(glued_reference(model.problem) if COMM.rank == 0 else None, root=0)
    assert np.linalg.norm(dual.recover(lam) - reference) <= 1e-8 * np.linalg.norm(reference)
    lam.destroy()
    dual.destroy()


def test_contact_normals_and_frames_of_a_shared_surface(geo_dir):
    geo = geo_dir / "stacked_tet_frames.geo"
    stacked_geo(geo, 4, h=0.3)
    model = discretise(Problem(geo, (Body("lower", 2e11, 0.3), Body("upper", 2e11, 0.3)),
                               dirichlet=(Dirichlet("lower_x0"), Dirichlet("upper_x1")),
                               contacts=(Contact(group="interface", friction=(0.5, 0.1),
                                                 axis=(1.0, 1.0, 0.3)),)),
                       MPI.COMM_SELF)
    contact = model.decomp.contact
    assert np.allclose(contact.normal, [0.0, 0.0, 1.0])  # outward of "lower", listed first
    s = np.sqrt(0.5)
    rows = model.contact_rows
    assert np.allclose(rows.t1, [s, s, 0.0]) and np.allclose(rows.t2, [-s, s, 0])
    assert contact.weights.sum() == pytest.approx(1.0)
    assert np.allclose(contact.gap, 0.0)


def test_slave_master_pairs_and_gap(geo_dir):
    geo = geo_dir / "punch_gap.geo"
    punch_geo(geo, 2, gap=0.01)
    model = discretise(Problem(geo, (Body("slab", 2e11, 0.3), Body("punch", 2e11, 0.3)),
                               dirichlet=(Dirichlet("slab_bottom"),
                                          Dirichlet("punch_top", (0, 0, -0.02))),
                               contacts=(Contact(slave="punch_bottom", master="slab_top",
                                                 law="frictionless", gap=0.001),)),
                       MPI.COMM_SELF)
    contact = model.decomp.contact
    assert contact.size == 9  # 3 x 3 punch-bottom nodes, each facing a slab node
    assert np.allclose(contact.gap, 0.011) and np.allclose(contact.normal, [0, 0, 1])
    assert contact.weights.sum() == pytest.approx(0.25)
    body = model.decomp.replicate(model.decomp.node_body)
    assert np.all(body[contact.primal1] == 0) and np.all(body[contact.primal2] == 1)


def refused(problem: Problem) -> str:
    with pytest.raises(ProblemError) as info:
        discretise(problem, MPI.COMM_SELF)
    assert "\n" not in str(info.value)
    return str(info.value)


@pytest.fixture(scope="module")
def punch(geo_dir):
    geo = geo_dir / "punch.geo"
    punch_geo(geo, 2)
    return Problem(geo, (Body("slab", 2e11, 0.3), Body("punch", 2e11, 0.3)),
                   dirichlet=(Dirichlet("slab_bottom"), Dirichlet("punch_top", (0, 0, -1e-4))),
                   contacts=(Contact(slave="punch_bottom", master="slab_top",
                                    law="frictionless"),))


def with_(problem: Problem, **changes) -> Problem:
    from dataclasses import replace

    return replace(problem, **changes)


def test_refuses_an_unknown_group(punch):
    message = refused(with_(punch, dirichlet=(Dirichlet("slab_bottom"), Dirichlet("lid"))))
    assert message.startswith("dirichlet 'lid': unknown group 'lid'; expected a physical "
                              "surface of the mesh, one of ['punch_bottom', 'punch_top',")


def test_refuses_a_group_of_the_wrong_dimension(punch):
    message = refused(with_(punch, bodies=(Body("slab_top", 2e11, 0.3), punch.bodies[1])))
    assert message == ("body 'slab_top': group 'slab_top' has dimension 2; expected a "
                       "physical volume")


def test_refuses_a_shared_contact_group_on_one_body(punch):
    message = refused(with_(punch, contacts=(Contact(group="slab_top", law="frictionless"),)))
    assert "bound body 'slab' only" in message
    assert "their meshes matching or not, are given as slave and master" in message


def test_non_matching_slave_and_master_give_mortar_pairs(geo_dir, punch):
    geo = geo_dir / "punch_coarse.geo"  # slab nodes every 1/2, punch nodes every 1/4
    geo.write_text(punch.mesh.read_text().replace("2 * n + 1", "n + 1"))
    model = discretise(with_(punch, mesh=geo), MPI.COMM_SELF)
    contact = model.decomp.contact
    assert contact.is_mortar and contact.size == 9  # every punch-bottom node, covered
    assert contact.weights.sum() == pytest.approx(0.25, rel=1e-13)
    assert contact.covered.sum() == pytest.approx(0.25, rel=1e-13)  # the overlap area
    assert np.allclose(contact.normal, [0, 0, 1]) and np.allclose(contact.gap, 0, atol=1e-15)
    ptr, master, coef = contact.coupling()
    assert np.allclose(np.add.reduceat(coef, ptr[:-1]), 1.0, rtol=0, atol=1e-14)
    points = model.decomp.replicate(model.decomp.points)
    # the weighted master position is the slave node's (linear fields reproduced)
    assert np.allclose(contact.master_values(points[master]), points[contact.primal2],
                       rtol=0, atol=1e-14)
    body = model.decomp.replicate(model.decomp.node_body)
    assert np.all(body[master] == 0) and np.all(body[contact.primal2] == 1)


def test_refuses_slave_and_master_that_do_not_face_each_other(geo_dir, punch):
    geo = geo_dir / "punch_coarse_top.geo"  # non-matching: mortar, whose normals must oppose
    geo.write_text(punch.mesh.read_text().replace("2 * n + 1", "n + 1"))
    message = refused(with_(punch, mesh=geo, contacts=(
        Contact(slave="punch_top", master="slab_top", law="frictionless"),)))
    assert message == ("contact 'punch_top/slab_top': the slave 'punch_top' and master "
                       "'slab_top' do not face each other (the master surface covers no slave "
                       "node); expected two surfaces in contact or close to it, their outward "
                       "normals opposite")


def test_refuses_a_singular_body(punch):
    message = refused(with_(punch, dirichlet=(Dirichlet("slab_bottom"),), contacts=()))
    assert message.startswith("body 'punch': neither supported by a dirichlet group nor in "
                              "contact (singular)")


def test_refuses_a_body_held_by_frictionless_contact_only(punch):
    message = refused(with_(punch, dirichlet=(Dirichlet("slab_bottom"),),
                            tractions=(Traction("punch_top", pressure=1e6),)))
    assert message.startswith("body 'punch': held by frictionless contact only")


def test_refuses_one_group_with_dirichlet_and_traction(punch):
    # by name and by number: the problem alone cannot tell they are the same group
    message = refused(with_(punch, tractions=(Traction(6, pressure=1e6),)))
    assert message.startswith("dirichlet 'punch_top': group: also carries a traction")


def test_refuses_conflicting_dirichlet_values(geo_dir):
    geo = geo_dir / "stacked_conflict.geo"
    stacked_geo(geo, 2)
    problem = stacked(geo, 1)
    message = refused(with_(problem, dirichlet=(Dirichlet("lower_x0"),
                                                Dirichlet("lower_z0", (0, 0, 1e-3)))))
    assert message.startswith("dirichlet 'lower_z0': value: differs from that of dirichlet "
                              "'lower_x0'")


def test_refuses_bodies_held_only_by_each_other(punch):
    """Slab and punch with friction but no Dirichlet group on either: G Gᵀ would be singular
    after set-up; refused up front, naming both bodies and what to add."""
    message = refused(with_(punch, dirichlet=(), tractions=(Traction("punch_top", pressure=1e6),),
                            contacts=(Contact(slave="punch_bottom", master="slab_top",
                                              friction=0.3),)))
    assert message.startswith("bodies 'slab', 'punch': held only by each other through "
                              "contact, with no [[dirichlet]] on any of them")
    assert message.endswith("expected a [[dirichlet]] on a surface of one of them")


def test_warns_of_an_initial_overlap(punch, caplog):
    """A negative gap is accepted, with a warning saying how much and where (the most
    negative gap and its coordinates); none for touching nodes."""
    assert discretise(punch, MPI.COMM_SELF).warnings == ()
    overlapped = with_(punch, contacts=(Contact(slave="punch_bottom", master="slab_top",
                                                law="frictionless", gap=-2e-5),))
    with caplog.at_level("WARNING", logger="orthofric.model.discretise"):
        model = discretise(overlapped, MPI.COMM_SELF)
    (warning,) = model.warnings
    assert warning.startswith("contact 'punch_bottom/slab_top': initial overlap: 9 of 9 "
                              "pair(s) start with a negative gap, the most -2e-05 m at (0.25, "
                              "0.25, 0.25)")
    assert warning in caplog.text


def test_refuses_dirichlet_values_that_differ_at_a_step(geo_dir):
    """Two groups share an edge: the same value there, but on different curves, differ at
    the steps where the curves do."""
    from orthofric.model.problem import Steps

    geo = geo_dir / "stacked_curves.geo"
    stacked_geo(geo, 2)
    z = (0.0, 0.0, -1e-4)
    base = stacked(geo, 1)
    same = with_(base, dirichlet=(
        Dirichlet("lower_x0", z, curve=((0, 0), (1, 1))),
        Dirichlet("lower_z0", z, ("z",), curve=((0, 0), (1, 1), (2, 1))), base.dirichlet[2]),
        steps=Steps((0.5, 1.0)))
    loads = discretise(same, MPI.COMM_SELF).loads
    lower = loads.dof_group < 2  # the third entry has no curve: its value at every step
    assert np.array_equal(loads.at(0.5).values, np.where(lower, 0.5, 1.0) * loads.values)
    later = with_(same, steps=Steps((0.5, 1.0, 1.5)), dirichlet=(
        same.dirichlet[0], Dirichlet("lower_z0", z, ("z",), curve=((0, 0), (1, 1), (2, 0))),
        base.dirichlet[2]))
    message = refused(later)
    assert message.startswith("dirichlet 'lower_z0': value: differs from that of dirichlet "
                              "'lower_x0' at the nodes they share at time 1.5 (value times "
                              "curve)")
