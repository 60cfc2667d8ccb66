"""Tests of the TFETI tearing (orthofric.feti.tearing): Table 1 counts, redundant pairs, B, and
each rank's part of the decomposition and of B."""

import numpy as np
import pytest
import scipy.sparse as sp

from orthofric.benchmarks.two_beams.cases import get_configuration
from orthofric.benchmarks.two_beams.mesh import build_mesh
from orthofric.benchmarks.two_beams.problem import discretise_two_beams, two_beam_loads
from orthofric.feti.tearing import ContactRows, contact_owners, tear

# Table 1 of the paper (orthofric/data/table1.csv) and its dual split (docs/DESIGN.md §1)
TABLE1 = {
    1: dict(subdomains=4, primal=15_972, dual=2_145, equality=24, pairs=231,
            gluing=726, dirichlet=726, contact=693),
    2: dict(subdomains=32, primal=127_776, dual=24_519, equality=192, pairs=861,
            gluing=19_290, dirichlet=2_646, contact=2_583),
}


def two_beams(level: int, h: float | None = None):
    """Configuration A at level k through the general path (``model.two_beams``)."""
    return discretise_two_beams(build_mesh(level, h=h), get_configuration("A"))


@pytest.fixture(scope="module")
def decomp1(model1):
    return model1.decomp


@pytest.mark.parametrize("level", [1, 2])
def test_table1_counts(level, request):
    model = request.getfixturevalue("model1") if level == 1 else two_beams(level)
    decomp = model.decomp
    t = tear(decomp, model.loads, ContactRows())
    expected = TABLE1[level]
    assert decomp.n_subdomains == expected["subdomains"]
    assert decomp.n_primal_dofs == expected["primal"]
    assert t.n_rows == expected["dual"]
    assert 6 * decomp.n_subdomains == expected["equality"]
    assert len(t.pairs) == expected["pairs"]
    for block in ("gluing", "dirichlet", "contact"):
        assert t.counts[block] == expected[block], block
    assert len(decomp.groups) == 1  # all cubes are translates: one factorisation


def test_scenes_and_redundant_pairs(model1, decomp1):
    config = model1.loads
    frictionless = tear(decomp1, config, ContactRows(frictional=False))
    assert frictionless.counts["contact"] == 231 and frictionless.n_rows == 2145 - 462
    # configuration A: the 11 pairs on the clamped edge x = 0 have both nodes clamped
    dropped = tear(decomp1, config, ContactRows(drop_clamped_pairs=True))
    assert len(dropped.pairs) == 220
    assert np.all(decomp1.contact.points[np.setdiff1d(np.arange(231), dropped.pairs), 0] == 0.0)
    # configuration B clamps Ω² at x = 2: no pair has both nodes clamped
    assert len(tear(decomp1, two_beam_loads(model1, get_configuration("B")),
                    ContactRows(drop_clamped_pairs=True)).pairs) == 231
    with pytest.raises(ValueError, match="contact plane"):
        tear(decomp1, config, ContactRows(t1=(0.0, 0.0, 1.0), t2=(0.0, 1.0, 0.0)))
    with pytest.raises(ValueError, match="unit length"):
        tear(decomp1, config, ContactRows(t1=(1.0, 1.0, 0.0), t2=(0.0, 1.0, 0.0)))


def test_b_structure(model1, decomp1):
    t = tear(decomp1, model1.loads, ContactRows(t1=(np.sqrt(0.5), -np.sqrt(0.5), 0),
                                                           t2=(np.sqrt(0.5), np.sqrt(0.5), 0)))
    b = t.matrix()
    gram = (b @ b.T).toarray()
    # gluing + Dirichlet rows are linearly independent (non-redundant); here even orthogonal
    cs = t.contact_start
    assert np.allclose(gram[:cs, :cs],
                       np.diag(np.r_[np.full(t.n_gluing, 2.0), np.ones(t.n_dirichlet)]))
    # each contact triple is (ν, t1, t2) of (u¹ - u²): rows of norm √2, mutually orthogonal
    triples = gram[cs:, cs:].reshape(len(t.pairs), 3, len(t.pairs), 3)
    diag = triples[np.arange(len(t.pairs)), :, np.arange(len(t.pairs)), :]
    assert np.allclose(diag, 2.0 * np.eye(3))


def test_contact_owners_balance_pairs_between_their_ranks():
    """A pair stays on the rank of both its nodes; a pair between two ranks goes to the one
    with fewer pairs so far, so a surface between ranks is split evenly."""
    r1 = np.array([0, 0, 0, 0, 0, 0, 2, 1])
    r2 = np.array([1, 1, 1, 1, 0, 1, 2, 1])
    owner = contact_owners(r1, r2, 3)
    assert owner[4] == 0 and owner[6] == 2 and owner[7] == 1  # both nodes on one rank
    assert all(o in (a, b) for o, a, b in zip(owner, r1, r2, strict=True))
    assert np.bincount(owner[[0, 1, 2, 3, 5]], minlength=3).tolist() == [3, 2, 0]
    assert np.array_equal(contact_owners(r1, r1, 3), r1)


@pytest.mark.mpi
@pytest.mark.parametrize("source", ["read on rank 0", "lattice"])
def test_each_rank_holds_only_its_subdomains(source):
    """On P ranks only rank 0 holds a mesh record, and of it only the cells touching a surface
    group (read whole and cut down, or the lattice's boundary layer); each rank's
    decomposition lists only its block of subdomains, its node arrays are those of its
    subdomains' nodes, each node has one owner, and the ranks' rows of
    B together are the serial B, row by row (``Tearing.row_keys``; λ is ordered per rank)."""
    from mpi4py import MPI

    from orthofric.benchmarks.two_beams.problem import discretise_lattice
    from orthofric.feti.decomposition import block_ranges

    comm = MPI.COMM_WORLD
    if source == "lattice":  # every rank makes its own subdomains; rank 0 the boundary layer
        model = discretise_lattice(2, get_configuration("A"), comm)
    else:  # the whole mesh on rank 0, which sends the pieces
        mesh = build_mesh(2, comm=MPI.COMM_SELF) if comm.rank == 0 else None
        model = discretise_two_beams(mesh, get_configuration("A"), comm)
    decomp = model.decomp
    assert (model.record is None) == (comm.rank > 0)  # the checked mesh: only on rank 0
    if comm.rank == 0:  # and of it only the cells touching a surface, of 32,000
        assert len(model.record.cells) == 7_376
    block = decomp.ranges  # contiguous blocks: of equal counts for the lattice's alike cubes
    assert block[0] == 0 and block[-1] == 32 and np.all(np.diff(block) >= 1)
    if source == "lattice":
        assert np.array_equal(block, block_ranges(32, comm.size))
    assert np.array_equal(decomp.subdomains, np.arange(block[comm.rank], block[comm.rank + 1]))
    assert len(decomp.local_nodes) == len(decomp.group_index) == len(decomp.subdomains)
    assert all(set(g.members.tolist()) <= set(decomp.subdomains.tolist()) for g in decomp.groups)
    assert np.array_equal(decomp.nodes, np.unique(np.concatenate(decomp.local_nodes)))
    for a in (decomp.points, decomp.node_body, decomp.node_mesh, decomp.node_owner):
        assert len(a) == len(decomp.nodes)
    assert len(decomp.surface_offsets) == len(decomp.subdomains) + 1
    if comm.size > 1:
        assert len(decomp.nodes) < decomp.n_primal_nodes
    assert comm.allreduce(int(np.sum(decomp.node_owner == comm.rank))) == decomp.n_primal_nodes
    scene = ContactRows()
    t = tear(decomp, model.loads, scene)
    assert t.counts == {"gluing": 19_290, "dirichlet": 2_646, "contact": 2_583, "pairs": 861}
    held = comm.allgather(len(t.pairs))  # the contact surface is shared by the ranks
    assert sum(held) == 861 and max(held) - min(held) <= 1
    rows = comm.gather((t.row_keys(), t.matrix()), root=0)
    if comm.rank == 0:
        whole = discretise_two_beams(build_mesh(2, comm=MPI.COMM_SELF), get_configuration("A"),
                                     MPI.COMM_SELF)
        ts = tear(whole.decomp, whole.loads, scene)
        keys = np.concatenate([k for k, _ in rows])
        b = sp.vstack([m for _, m in rows]).tocsr()
        ks = ts.row_keys()
        assert len(keys) == len(ks) == t.n_rows
        bs = ts.matrix()
        diff = b[np.lexsort(keys.T[::-1])] - bs[np.lexsort(ks.T[::-1])]
        assert abs(diff).max() == 0.0
