"""Tests of the Hertz line-contact benchmark (orthofric.benchmarks.hertz): Johnson's closed
forms, the slice's mesh (hexahedra one thick, node-matching contact, the non-matching
variant refused by node-to-node pairing) and the plane-stress slice against Johnson."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate

from orthofric.benchmarks.hertz.closed_form import (
    CattaneoMindlin,
    HertzLine,
    effective_modulus,
    effective_radius,
)
from orthofric.benchmarks.hertz.mesh import SURFACES, VOLUMES, HertzMesh
from orthofric.benchmarks.hertz.problem import hertz_problem
from orthofric.model.problem import ProblemError

E, NU = 2.1e11, 0.3


# ---- closed forms ---------------------------------------------------------------------------
def test_hertz_line_closed_forms():
    hertz = HertzLine(1.0e6, 0.05, effective_modulus(E, NU, E, NU))
    a, p0 = hertz.a, hertz.p0
    P, _ = scipy.integrate.quad(hertz.pressure, -a, a)
    assert P == pytest.approx(hertz.P, rel=1e-10)
    assert P == pytest.approx(math.pi * a * p0 / 2, rel=1e-12)
    assert p0 == pytest.approx(math.sqrt(hertz.P * hertz.E_star / (math.pi * hertz.R)), rel=1e-12)
    assert a == pytest.approx(math.sqrt(4 * hertz.P * hertz.R / (math.pi * hertz.E_star)))
    assert hertz.pressure(np.array([0.0, a, 1.5 * a])) == pytest.approx([p0, 0.0, 0.0])
    assert HertzLine.from_half_width(a, hertz.R, hertz.E_star).P == pytest.approx(hertz.P)


def test_effective_modulus_and_radius():
    strain, stress = effective_modulus(E, NU, E, NU), effective_modulus(E, NU, E, NU, "stress")
    assert strain == pytest.approx(E / (2 * (1 - NU**2)))
    assert stress == pytest.approx(E / 2)
    assert effective_modulus(E, NU, 1e30, NU) == pytest.approx(  # on a rigid half-space
        E / (1 - NU**2), rel=1e-12)
    assert effective_radius(0.05) == 0.05
    assert effective_radius(0.05, 0.05) == pytest.approx(0.025)
    with pytest.raises(ValueError, match="plane"):
        effective_modulus(E, NU, E, NU, "axisymmetric")
    with pytest.raises(ValueError, match="nu"):
        effective_modulus(E, 0.5, E, NU)


@pytest.mark.parametrize("ratio", [0.0, 0.3, 0.8, 1.0])
def test_cattaneo_mindlin(ratio):
    hertz = HertzLine(1.0e6, 0.05, effective_modulus(E, NU, E, NU))
    mu = 0.3
    cm = CattaneoMindlin(hertz, mu, ratio * mu * hertz.P)
    a, c = hertz.a, cm.c
    assert c == pytest.approx(a * math.sqrt(1 - ratio))
    Q, _ = scipy.integrate.quad(cm.shear, -a, a, points=[-c, c] if c > 0 else None)
    assert Q == pytest.approx(cm.Q, rel=1e-8, abs=1e-8 * hertz.P)
    x = np.linspace(-1.2 * a, 1.2 * a, 241)
    q = cm.shear(x)
    assert np.all(q <= mu * hertz.pressure(x) + 1e-9 * hertz.p0)  # inside the Coulomb bound
    slip = (np.abs(x) >= c) & (np.abs(x) <= a)
    assert q[slip] == pytest.approx(mu * hertz.pressure(x[slip]))
    with pytest.raises(ValueError, match="Q"):
        CattaneoMindlin(hertz, mu, 1.01 * mu * hertz.P)


def test_profile_measures_an_exact_hertz_profile():
    from orthofric.benchmarks.hertz.profile import ContactProfile

    hertz = HertzLine(1.0e6, 0.05, effective_modulus(E, NU, E, NU))
    x = np.linspace(-1.5, 1.5, 31) * hertz.a * 1.013  # a falls between nodes
    p = hertz.pressure(x)
    prof = ContactProfile(x, p, np.zeros_like(x), hertz.P, 0.0)
    assert prof.half_width() == pytest.approx(hertz.a, rel=1e-12)  # p² is linear in x²
    assert prof.fit() == pytest.approx((hertz.p0, hertz.a), rel=1e-10)
    left, right = prof.edges()
    assert -hertz.a < left < -hertz.a + 0.11 * hertz.a and right == pytest.approx(-left)


# ---- the mesh -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """The coarse slice (10 elements across 2a) and its .msh."""
    mesh = HertzMesh(n=10)
    return mesh, mesh.write(tmp_path_factory.mktemp("hertz") / "hertz.msh")


def test_mesh_is_one_hexahedron_thick(coarse):
    from orthofric.model.mesh import read_gmsh

    mesh, path = coarse
    g = read_gmsh(path)
    assert g.cell_type == "hexahedron"
    assert {grp.name for grp in g.groups} == set(VOLUMES) | set(SURFACES)
    y = g.points[:, 1]
    assert np.all(np.isclose(y, 0.0, atol=1e-12) | np.isclose(y, mesh.t, atol=1e-12))
    faces = np.unique(np.r_[g.group_facets["cylinder_y_faces"].ravel(),
                            g.group_facets["block_y_faces"].ravel()])
    assert np.array_equal(faces, np.arange(len(g.points)))  # a y-Dirichlet holds every node
    contact = g.points[np.unique(g.group_facets["cylinder_contact"])]
    assert np.abs(contact[:, 0]).max() == pytest.approx(mesh.x_c)
    assert contact[:, 2] == pytest.approx(mesh.arc_z(contact[:, 0]), abs=1e-15)


def test_mesh_is_node_matching(coarse):
    from orthofric.model.discretise import discretise

    mesh, path = coarse
    model = discretise(hertz_problem(path, mesh, "stress"))
    pairs = model.decomp.contact
    slave = model.surfaces["cylinder_contact"].nodes
    assert pairs.size == len(slave) == 2 * (mesh.segments + 1)  # every slave node paired
    assert np.allclose(pairs.normal, [0.0, 0.0, 1.0])
    assert pairs.gap == pytest.approx(mesh.arc_z(pairs.points[:, 0]), abs=1e-15)
    x = mesh.contact_x("cylinder")
    chords = np.hypot(np.diff(x), np.diff(mesh.arc_z(x))).sum()  # the slave facets' length
    assert pairs.weights.sum() == pytest.approx(chords * mesh.t, rel=1e-12)


def test_nonmatching_mesh_is_refused_by_node_to_node(tmp_path):
    from orthofric.model.discretise import discretise
    from orthofric.model.mesh import read_gmsh

    mesh = HertzMesh(n=10, matching=False)
    path = mesh.write(tmp_path / "hertz.msh")
    g = read_gmsh(path)
    xs = np.unique(np.round(g.points[np.unique(g.group_facets["cylinder_contact"]), 0], 12))
    xm = np.unique(np.round(g.points[np.unique(g.group_facets["block_contact"]), 0], 12))
    assert len(xs) == mesh.slave_segments + 1 != len(xm) == mesh.segments + 1
    with pytest.raises(ProblemError, match="do not match"):
        discretise(hertz_problem(path, mesh, "stress"))


def test_bad_parameters():
    with pytest.raises(ValueError, match="n"):
        HertzMesh(n=1)
    with pytest.raises(ValueError, match="zone"):
        HertzMesh(zone=0.5)
    with pytest.raises(ValueError, match="plane"):
        hertz_problem("x.msh", HertzMesh(), "axisymmetric")
    with pytest.raises(ValueError, match="friction"):
        hertz_problem("x.msh", HertzMesh(), friction=-0.1)


# ---- the plane-stress slice against Johnson -------------------------------------------------
@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The plane-stress slice, 10 elements across 2a, frictionless and μ = 0.3."""
    from orthofric.benchmarks.hertz.study import run_hertz

    out = tmp_path_factory.mktemp("hertz_runs")
    return {mu: run_hertz(HertzMesh(n=10), out, "stress", mu) for mu in (0.0, 0.3)}


def test_plane_stress_slice_against_johnson(runs):
    # measured (a/R = 0.05; studies/hertz.py): p0 +0.46 %, a +0.89 % at n = 10; +0.35 %,
    # +0.50 % at n = 20; +0.27 %, +0.26 % at n = 40; +0.27 %, +0.13 % at n = 80
    for mu, (run, profile, hertz) in runs.items():
        assert run.converged, mu
        assert run.a_johnson == pytest.approx(HertzMesh().a, rel=0.05)  # problem.approach
        assert run.P == pytest.approx(run.P_reaction, rel=1e-5)  # contact force = reaction
        assert abs(run.p0_error) < 0.01, mu
        assert abs(run.a_error) < 0.015, mu
        assert np.all(np.abs(profile.x[profile.in_contact]) < hertz.a + 1.01 * run.h)
        inside = np.abs(profile.x) < 0.8 * hertz.a
        # measured: within 1.3 % of p0 (n = 10)
        assert profile.p[inside] == pytest.approx(hertz.pressure(profile.x[inside]),
                                                  abs=0.02 * hertz.p0)


def test_friction_leaves_the_pressure(runs):
    (_, free, _), (run, coulomb, hertz) = runs[0.0], runs[0.3]
    assert np.array_equal(free.x, coulomb.x)
    # measured (n = 10): 9e-5 p0 apart, Q/P = -2e-5
    assert np.abs(coulomb.p - free.p).max() < 0.01 * hertz.p0
    assert abs(run.Q) < 1e-3 * run.P  # identical materials: no net shear
