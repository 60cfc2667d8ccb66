"""The two-beam benchmark as one producer of the problem description.

``two_beam_model(mesh)`` turns the built-in gmsh mesh (``benchmarks.two_beams.mesh.build_mesh``)
into the
arrays of a gmsh model with physical groups: volumes "body1", "body2" (each cube its own
geometric volume, so ``subdomains = "mesh"`` gives the paper's cubes) and the named faces
("1x0", ..., "contact"). ``two_beam_problem(config, case)`` writes a configuration and a
friction case as a :class:`~orthofric.model.problem.Problem`. ``discretise(problem,
model=two_beam_model(mesh))`` then builds the same TFETI data as ``study.build_scene``.
"""

from __future__ import annotations

from mpi4py import MPI

from pathlib import Path

import numpy as np

from orthofric.benchmarks.two_beams.cases import CELLS_PER_EDGE, Configuration
from orthofric.benchmarks.two_beams.lattice import BeamLattice
from orthofric.benchmarks.two_beams.mesh import TwoBeamMesh
from orthofric.fem.mesh import PartNumbering
from orthofric.feti.decomposition import MeshPiece
from orthofric.friction.law import FrictionLaw
from orthofric.model.discretise import MeshSource, Model, ModelLoads, discretise
from orthofric.model.mesh import GmshModel, MeshRecord, PhysicalGroup
from orthofric.model.problem import (
    Body,
    Contact,
    Dirichlet,
    Problem,
    ProblemError,
    SolverSettings,
    Traction,
)

BODY_GROUPS = {1: "body1", 2: "body2"}
"""Physical volume of each two-beam body."""


def two_beam_model(mesh: TwoBeamMesh) -> GmshModel:
    """The two-beam mesh as a gmsh model with physical groups (replicated arrays)."""
    volumes = [PhysicalGroup(name, 3, b) for b, name in BODY_GROUPS.items()]
    surfaces = [PhysicalGroup(name, 2, i + 1) for i, name in enumerate(sorted(mesh.facets))]
    return GmshModel(
        cell_type=mesh.cell_type, points=mesh.points, cells=mesh.cells,
        cell_entity=mesh.cell_subdomain.astype(np.int32), groups=tuple(volumes + surfaces),
        group_cells={name: np.flatnonzero(mesh.cell_body == b)
                     for b, name in BODY_GROUPS.items()},
        group_facets=dict(mesh.facets))


class LatticeSource(MeshSource):
    """The structured two-beam mesh (``lattice.BeamLattice``) as a mesh source: each rank
    makes the piece of its subdomains from lattice coordinates, and rank 0 checks the problem
    on the boundary layer (the cells with a vertex on a body's boundary: every cell a named
    face or Γc touches, 6 % of the cells at level 8). No rank forms the whole mesh."""

    def __init__(self, level: int) -> None:
        self.lattice = BeamLattice(level)

    def checked(self, problem: Problem) -> tuple[GmshModel, MeshRecord, PartNumbering]:
        """The layer as a gmsh model and mesh record, on the lattice's body numbering."""
        names = tuple(BODY_GROUPS.values())
        if tuple(b.group for b in problem.bodies) != names or any(
                b.subdomains != "mesh" for b in problem.bodies):
            raise ProblemError(f"body: expected the bodies {list(names)} with subdomains "
                               f"\"mesh\" on the structured two-beam mesh, got "
                               f"{[(b.group, b.subdomains) for b in problem.bodies]}")
        lat = self.lattice
        layer = lat.boundary_layer()
        cell_body = layer["cell_body"]
        volumes = [PhysicalGroup(name, 3, b) for b, name in BODY_GROUPS.items()]
        surfaces = [PhysicalGroup(name, 2, i + 1)
                    for i, name in enumerate(sorted(layer["facets"]))]
        model = GmshModel(
            cell_type="hexahedron", points=layer["points"], cells=layer["cells"],
            cell_entity=layer["cell_subdomain"].astype(np.int32),
            groups=tuple(volumes + surfaces),
            group_cells={name: np.flatnonzero(cell_body == i) for i, name in enumerate(names)},
            group_facets=layer["facets"])
        record = MeshRecord(
            cell_type="hexahedron", points=layer["points"], cells=layer["cells"],
            cell_subdomain=layer["cell_subdomain"], subdomain_body=lat.subdomain_body,
            facets=layer["facets"], body_names=names, level=lat.level)
        numbering = PartNumbering.of_cells(layer["cells"], layer["primal_cells"],
                                           lat.body_of_primal(layer["primal_cells"]))
        return model, record, numbering

    def piece(self, subdomains: np.ndarray) -> MeshPiece:
        """This rank's cells, nodes and coordinates, from the lattice alone."""
        return MeshPiece(**self.lattice.piece(subdomains))

    def summary(self, record: MeshRecord) -> dict:
        """Counts of the whole lattice mesh, in closed form."""
        lat = self.lattice
        cubes = np.diff(lat.sub_offsets)
        beyond = np.array([[lat.boxes[:, 1, 0].max() + 1, 0, 0]])  # after every node
        return dict(cell_type="hexahedron", nodes=int(lat.mesh_node(beyond)[0]),
                    cells=lat.n_subdomains * CELLS_PER_EDGE ** 3,
                    body_cells=[int(c) * CELLS_PER_EDGE ** 3 for c in cubes],
                    body_nodes=[int(np.prod(s)) for s in lat.node_shape],
                    body_subdomains=[int(c) for c in cubes])

    def kept(self, record: MeshRecord, numbering: PartNumbering
             ) -> tuple[MeshRecord, PartNumbering]:
        """The boundary layer itself (already surface-sized)."""
        return record, numbering

    def costs(self, whole, mode: str) -> None:
        """None: the lattice's cubes are alike, blocks of equal counts balance them (and
        rank 0 holds only the boundary layer to count on)."""
        return None


def two_beam_problem(config: Configuration, case: FrictionLaw | None = None,
                     solver: SolverSettings | None = None) -> Problem:
    """A two-beam configuration and friction case as problem data (clamped faces as zero
    Dirichlet groups, tractions as traction vectors, Γc as a shared contact surface).
    Without a case the contact is frictionless (the friction case of a run is chosen later,
    ``Model.contact_rows``). The Dirichlet conditions are rows of B by default (the paper's
    TFETI, whose counts Table 1 reports; configurations A and B share one decomposition)."""
    case = case or FrictionLaw("a", 0.0, 0.0)
    law = "frictionless" if case.frictionless else "coulomb"
    return Problem(
        mesh=Path("two_beams.msh"),  # the mesh comes from two_beam_model, not from a file
        bodies=tuple(Body(name, config.young, config.poisson, "mesh")
                     for name in BODY_GROUPS.values()),
        dirichlet=tuple(Dirichlet(f"{b}{face}") for b, face in config.clamped),
        tractions=tuple(Traction(f"{t.body}{t.face}", value=tuple(t.vector))
                        for t in config.tractions),
        contacts=(Contact(group="contact", law=law, friction=(case.f1, case.f2),
                          axis=case.t1),),
        solver=solver or SolverSettings(dirichlet="B"),
        name=f"two_beams_{config.name}{case.name}",
    )


def discretise_two_beams(mesh: TwoBeamMesh | None, config: Configuration,
                         comm: MPI.Comm = MPI.COMM_WORLD) -> Model:
    """The two-beam mesh and a configuration through the general path (collective; the mesh
    is read on rank 0 only, the other ranks may pass None)."""
    return discretise(two_beam_problem(config), comm,
                      two_beam_model(mesh) if mesh is not None else None)


def discretise_lattice(level: int, config: Configuration,
                       comm: MPI.Comm = MPI.COMM_WORLD) -> Model:
    """The structured two-beam mesh at level k and a configuration through the general path
    (collective), each rank making only its own subdomains (``LatticeSource``)."""
    return discretise(two_beam_problem(config), comm, source=LatticeSource(level))


def two_beam_loads(model: Model, config: Configuration) -> ModelLoads:
    """The load case of another configuration on a discretised two-beam model (same mesh and
    material: ``SubdomainSolvers(model.decomp, loads, reuse=...)`` shares the factors)."""
    return model.loads_of(two_beam_problem(config))
