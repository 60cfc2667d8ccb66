"""Tests of the two-beam meshes (orthofric.benchmarks.two_beams.mesh): structured sizes, the
gmsh tetrahedra conforming at the contact, refused parameters, tags and the discretisation
study."""

from mpi4py import MPI

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.mesh import build_mesh
from orthofric.fem.contact import facet_node_weights, shared_surface_interface
from orthofric.fem.mesh import body_numbering


@pytest.mark.mpi
@pytest.mark.parametrize("level", [1, 2])
def test_structured_mesh_sizes(level):
    mesh = build_mesh(level)
    n = 10 * level
    assert mesh.cell_type == "hexahedron"
    assert mesh.n_subdomains == 4 * level**3
    assert len(mesh.cells) == 1000 * mesh.n_subdomains
    assert len(mesh.points) == (2 * n + 1) * (n + 1) * (2 * n + 1)  # conforming, Γc shared
    assert np.array_equal(np.bincount(mesh.cell_subdomain), np.full(mesh.n_subdomains, 1000))
    assert np.array_equal(np.bincount(mesh.subdomain_body)[1:], [2 * level**3] * 2)
    numbering = body_numbering(mesh)
    assert len(numbering.mesh_node) == 2 * (2 * n + 1) * (n + 1) ** 2  # Γc doubled
    # every face is where it should be, with its area
    for name, facets in mesh.facets.items():
        x = mesh.points[facets]
        axis = {"x": 0, "y": 1, "z": 2}[name[1]] if name != "contact" else 2
        assert np.ptp(x[..., axis]) < 1e-12, name
        area = facet_node_weights(mesh.points, facets).sum()
        expected = {"x": 1.0, "y": 2.0, "z": 2.0}[name[1]] if name != "contact" else 2.0
        assert area == pytest.approx(expected, rel=1e-12), name
    # cells are positively oriented cubes of edge h = 1/(10 k) in dolfinx vertex order
    p = mesh.points[mesh.cells]
    jac = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 4] - p[:, 0]], axis=1)
    assert np.allclose(np.linalg.det(jac), (0.1 / level) ** 3, rtol=1e-9)
    # identical on every rank
    assert MPI.COMM_WORLD.allreduce(float(mesh.points.sum()), MPI.MAX) == pytest.approx(
        float(mesh.points.sum()), abs=0)


def test_tetrahedral_mesh_conforming():
    mesh = build_mesh(1, h=0.25)
    assert mesh.cell_type == "tetrahedron" and mesh.n_subdomains == 4
    p = mesh.points[mesh.cells]
    vol = np.abs(np.linalg.det(np.stack([p[:, i] - p[:, 0] for i in (1, 2, 3)], axis=1))) / 6
    assert vol.sum() == pytest.approx(4.0, rel=1e-12)
    numbering = body_numbering(mesh)
    contact = shared_surface_interface(mesh.points, mesh.cells, mesh.cell_type, mesh.cell_body,
                                       numbering, mesh.facets["contact"])
    assert contact.weights.sum() == pytest.approx(2.0, rel=1e-12)
    assert np.allclose(contact.normal, [0.0, 0.0, 1.0])
    # both copies sit at the same point (matching meshes at Γc)
    pts = mesh.points[numbering.mesh_node]
    assert np.array_equal(pts[contact.primal1], pts[contact.primal2])
    assert set(numbering.body[contact.primal1]) == {1}
    assert set(numbering.body[contact.primal2]) == {2}


@pytest.mark.parametrize("kwargs", [dict(level=0), dict(level=9), dict(level=2.0),
                                    dict(level=1, h=-0.1), dict(level=2, h=0.8),
                                    dict(level=1, h=float("nan"))])
def test_bad_mesh_parameters(kwargs):
    with pytest.raises(ValueError, match="level|h must"):
        build_mesh(**kwargs)


def test_tagged_mesh_and_study(tmp_path):
    """The dolfinx mesh carries subdomain and face tags; the study writes XDMF, a summary and
    (--msh) gmsh's mesh, all under --out (nothing into the repository's meshes/)."""
    import json
    import runpy
    from pathlib import Path

    from orthofric.benchmarks.two_beams.mesh import tagged_dolfinx_mesh

    mesh = build_mesh(1)
    _, cell_tags, facet_tags, legend = tagged_dolfinx_mesh(mesh)
    assert np.array_equal(np.bincount(cell_tags.values), [0, 1000, 1000, 1000, 1000])
    counts = np.bincount(facet_tags.values, minlength=len(legend) + 1)
    for name, tag in legend.items():
        assert counts[tag] == len(mesh.facets[name]), name
    root = Path(__file__).parents[2]
    before = sorted((root / "meshes").iterdir())
    study = runpy.run_path(str(root / "studies" / "discretisation.py"))
    assert study["main"](["--levels", "1", "--msh", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "two_beams_k1.msh").stat().st_size > 0
    assert sorted((root / "meshes").iterdir()) == before
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["levels"]["1"]["counts"]["dual dofs"] == 2145
    assert (tmp_path / "mesh_level1.xdmf").is_file()
