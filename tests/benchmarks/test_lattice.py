"""The structured two-beam generator (numpy tensor grid) against the gmsh OCC fragment it
replaces, its .msh output read back through gmsh, and its sizes at the large levels."""

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.cases import CELLS_PER_EDGE, STRUCTURED_LEVELS
from orthofric.benchmarks.two_beams.lattice import BeamLattice
from orthofric.benchmarks.two_beams.mesh import _generate, build_mesh
from orthofric.fem.mesh import body_numbering
from orthofric.model.mesh import read_gmsh


def _keys(points: np.ndarray, level: int) -> np.ndarray:
    """Node coordinates in lattice units (integers: h = 1/(10 k)), checked to be on it."""
    q = points * CELLS_PER_EDGE * level
    keys = np.rint(q).astype(np.int64)
    assert np.abs(q - keys).max() < 1e-9
    return keys


def _entities(points: np.ndarray, conn: np.ndarray, level: int) -> set:
    """Cells or facets as a set of frozensets of lattice coordinates (numbering-free)."""
    keys = [tuple(k) for k in _keys(points, level)]
    return {frozenset(keys[i] for i in row) for row in conn.tolist()}


def _same_mesh(points, cells, by_subdomain, facets, mesh) -> None:
    """A mesh given by arrays equals ``mesh`` up to node and cell numbering."""
    k = mesh.level
    assert {tuple(r) for r in _keys(points, k)} == {tuple(r) for r in _keys(mesh.points, k)}
    assert len(by_subdomain) == mesh.n_subdomains
    for s, sel in enumerate(by_subdomain):
        assert _entities(points, cells[sel], k) == _entities(
            mesh.points, mesh.cells[mesh.cell_subdomain == s], k), f"subdomain {s}"
    assert sorted(facets) == sorted(mesh.facets)
    for name, f in facets.items():
        assert _entities(points, f, k) == _entities(mesh.points, mesh.facets[name], k), name


@pytest.mark.parametrize("level", [1, 2])
def test_same_mesh_as_occ_fragment(level):
    """Same nodes, the same cells in every subdomain, the same facets under every label as the
    gmsh OCC fragment of 2k³ transfinite cubes (the generator before)."""
    occ = _generate(level, None, None)
    mesh = build_mesh(level)
    assert occ["cell_type"] == mesh.cell_type == "hexahedron"
    assert np.array_equal(occ["subdomain_body"], mesh.subdomain_body)
    assert len(occ["cells"]) == len(mesh.cells) and len(occ["points"]) == len(mesh.points)
    by_subdomain = [occ["cell_subdomain"] == s for s in range(mesh.n_subdomains)]
    _same_mesh(occ["points"], occ["cells"], by_subdomain, occ["facets"], mesh)
    assert list(mesh.facets) == list(occ["facets"])  # same labels in the same order
    for a in ("cells", "cell_subdomain", "subdomain_body"):
        assert getattr(mesh, a).dtype == occ[a].dtype, a


def test_msh_reads_back(tmp_path):
    """The .msh written from the arrays holds the same mesh under the OCC path's group names."""
    path = tmp_path / "k2.msh"
    mesh = build_mesh(2, msh_path=path)
    model = read_gmsh(path)
    by_subdomain = [model.group_cells[f"subdomain_{s}"] for s in range(mesh.n_subdomains)]
    facets = {name: f for name, f in model.group_facets.items()
              if not name.startswith("subdomain_")}
    _same_mesh(model.points, model.cells, by_subdomain, facets, mesh)
    # the reader permutes gmsh's vertex order to dolfinx's: the cells come back the same
    p = model.points[model.cells]
    jac = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 4] - p[:, 0]], axis=1)
    assert np.allclose(np.linalg.det(jac), 0.05**3, rtol=1e-9)


@pytest.mark.parametrize("level", [5, 8])
def test_large_level_sizes(level):
    """The issue's sizes (level 8: 8.18M torn dofs, 2,048 subdomains), one subdomain per cube
    at its place in the numbering, cells positively oriented with the right volume, faces with
    the right number of facets."""
    mesh = build_mesh(level)
    n = 10 * level
    assert level in STRUCTURED_LEVELS and mesh.n_subdomains == 4 * level**3
    assert len(mesh.points) == (2 * n + 1) * (n + 1) * (2 * n + 1)
    assert np.array_equal(np.bincount(mesh.cell_subdomain), np.full(mesh.n_subdomains, 1000))
    numbering = body_numbering(mesh)
    assert len(numbering.mesh_node) == 2 * (2 * n + 1) * (n + 1) ** 2
    # every subdomain is one cube of edge 1/k at its lattice place, cubes numbered x fastest
    lo = np.full((mesh.n_subdomains, 3), np.inf)
    np.minimum.at(lo, mesh.cell_subdomain, mesh.points[mesh.cells[:, 0]])
    cube = np.rint(lo * level).astype(np.int64)
    per_body = 2 * level**3
    s = np.arange(mesh.n_subdomains) % per_body
    assert np.array_equal(cube[:, 0], s % (2 * level))
    assert np.array_equal(cube[:, 1], (s // (2 * level)) % level)
    assert np.array_equal(cube[:, 2], s // (2 * level**2) + level * (mesh.subdomain_body - 1))
    p = mesh.points[mesh.cells]
    jac = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 4] - p[:, 0]], axis=1)
    assert np.allclose(np.linalg.det(jac), (0.1 / level) ** 3, rtol=1e-9)
    for name, facets in mesh.facets.items():
        expected = 1.0 if name[1:2] == "x" else 2.0
        assert len(facets) == expected * n**2, name
    # torn primal dofs: 3 per node of each subdomain (Table 1's count, the issue's 8.18M)
    pairs = np.unique(mesh.cell_subdomain[:, None].astype(np.int64) * len(mesh.points)
                      + mesh.cells)
    assert 3 * len(pairs) == {5: 1_996_500, 8: 8_177_664}[level]


@pytest.mark.parametrize("level", [1, 3])
def test_lattice_pieces_are_the_pieces_of_the_whole_mesh(level):
    """Each rank's piece made from lattice coordinates alone (``BeamLattice.piece``) is
    exactly the piece cut from the whole mesh record (``decomposition.mesh_piece``): same
    cells, nodes, coordinates, body and mesh numbering, for the whole mesh and for a block."""
    from orthofric.benchmarks.two_beams.problem import two_beam_model
    from orthofric.feti.decomposition import mesh_piece
    from orthofric.model.mesh import mesh_record

    model = two_beam_model(build_mesh(level))
    record = mesh_record(model, [g for g in model.groups if g.dim == 3], ["mesh", "mesh"])
    numbering = body_numbering(record)
    lattice = BeamLattice(level)
    n = lattice.n_subdomains
    assert n == record.n_subdomains
    for block in (np.arange(n), np.arange(n // 3, n // 2 + 1)):
        whole, made = mesh_piece(record, numbering, block), lattice.piece(block)
        for key, value in made.items():
            assert np.array_equal(np.asarray(getattr(whole, key)), np.asarray(value)), key


@pytest.mark.parametrize("config", ["A", "B"])
def test_lattice_source_gives_the_model_of_the_whole_mesh(config):
    """The problem checked on the boundary layer only (``LatticeSource``) gives the contact
    pairs, Dirichlet dofs, subdomain loads and gluing of the whole mesh, bit for bit; what
    rank 0 keeps afterwards (the cells touching a surface: 7,376 of 32,000) gives another
    load case as the whole mesh does."""
    from mpi4py import MPI

    from orthofric.benchmarks.two_beams.cases import get_configuration
    from orthofric.benchmarks.two_beams.problem import (
        discretise_lattice,
        discretise_two_beams,
        two_beam_problem,
    )

    cfg = get_configuration(config)
    a = discretise_two_beams(build_mesh(2, comm=MPI.COMM_SELF), cfg, MPI.COMM_SELF)
    b = discretise_lattice(2, cfg, MPI.COMM_SELF)
    for f in ("primal1", "primal2", "points", "normal", "weights", "faces", "gap"):
        assert np.array_equal(getattr(a.decomp.contact, f), getattr(b.decomp.contact, f)), f
    assert np.array_equal(a.loads.dofs, b.loads.dofs)
    assert np.array_equal(a.loads.values, b.loads.values)
    for s in range(a.decomp.n_subdomains):
        assert np.array_equal(a.loads.subdomain_load(a.decomp, s),
                              b.loads.subdomain_load(b.decomp, s)), s
    for f in ("nodes", "points", "node_owner", "gluing", "first_nodes", "first_columns"):
        assert np.array_equal(getattr(a.decomp, f), getattr(b.decomp, f)), f
    assert a.mesh_summary == b.mesh_summary  # counts of the whole mesh, kept by neither
    # another load case on what rank 0 kept (the cells touching a surface) is the load case
    # of the whole mesh: a.loads was resolved on the whole record
    other = two_beam_problem(get_configuration("B" if config == "A" else "A"))
    again = two_beam_problem(cfg)
    for model in (a, b):
        assert len(model.record.cells) == 7_376
        kept = model.loads_of(again)
        assert np.array_equal(kept.dofs, a.loads.dofs)
        for s in range(a.decomp.n_subdomains):
            assert np.array_equal(kept.subdomain_load(model.decomp, s),
                                  a.loads.subdomain_load(a.decomp, s)), s
    la, lb = a.loads_of(other), b.loads_of(other)
    assert np.array_equal(la.dofs, lb.dofs) and np.array_equal(la.values, lb.values)
    for s in range(a.decomp.n_subdomains):
        assert np.array_equal(la.subdomain_load(a.decomp, s), lb.subdomain_load(b.decomp, s))


def test_lattice_source_refuses_other_bodies():
    """A problem whose bodies are not the lattice's is refused by name before any work."""
    from mpi4py import MPI

    import dataclasses

    from orthofric.benchmarks.two_beams.cases import get_configuration
    from orthofric.benchmarks.two_beams.problem import LatticeSource, two_beam_problem
    from orthofric.model.discretise import discretise
    from orthofric.model.problem import ProblemError

    problem = two_beam_problem(get_configuration("A"))
    body = dataclasses.replace(problem.bodies[0], subdomains=4)
    problem = dataclasses.replace(problem, bodies=(body, problem.bodies[1]))
    with pytest.raises(ProblemError, match="body: expected the bodies"):
        discretise(problem, MPI.COMM_SELF, source=LatticeSource(1))
