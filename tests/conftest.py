"""Fixtures shared by every test module: the gc + barrier after each test, and the small
two-beam scenes and models built once per session.

The session fixtures are built collectively on every rank of COMM_WORLD (a fixture is set up
when the first test that asks for it runs, and under ``mpirun`` every rank runs the same tests
in the same order). They are shared and must not be changed: a test that changes a scene or a
model (its loads, solvers, decomposition) builds its own; ``Scene.with_config`` makes a new
scene and is fine. Destroying a run's duals and vectors is the test's business, as before."""

from __future__ import annotations

from mpi4py import MPI

import gc
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:  # the fixtures import orthofric when first used: quick tests stay quick
    from orthofric.benchmarks.two_beams.study import Scene
    from orthofric.model.discretise import Model


@pytest.fixture(autouse=True)
def _collect():
    """Free PETSc objects and keep ranks in step after each test: PETSc destroys are
    collective, so garbage collection must happen at the same point on every rank."""
    yield
    gc.collect()
    MPI.COMM_WORLD.Barrier()


@pytest.fixture(scope="session")
def scene1() -> Scene:
    """Level 1, configuration A on COMM_WORLD: ``build_scene(1, "A")`` (collective)."""
    from orthofric.benchmarks.two_beams.study import build_scene

    return build_scene(1, "A", comm=MPI.COMM_WORLD)


@pytest.fixture(scope="session")
def scene1_b() -> Scene:
    """Level 1, configuration B on COMM_WORLD: ``build_scene(1, "B")`` (collective)."""
    from orthofric.benchmarks.two_beams.study import build_scene

    return build_scene(1, "B", comm=MPI.COMM_WORLD)


@pytest.fixture(scope="session")
def model1() -> Model:
    """Level 1, configuration A through the whole-mesh path: ``discretise_two_beams`` of the
    structured ``build_mesh(1)`` (collective; the tearing and K⁺ tests)."""
    return _whole_mesh_model(h=None)


@pytest.fixture(scope="session")
def model1_tet() -> Model:
    """As ``model1`` on gmsh's P1 tetrahedra of size 0.3 (``build_mesh(1, h=0.3)``)."""
    return _whole_mesh_model(h=0.3)


def _whole_mesh_model(h: float | None) -> Model:
    """Configuration A at level 1 through ``discretise_two_beams`` of ``build_mesh(1, h=h)``."""
    from orthofric.benchmarks.two_beams.cases import get_configuration
    from orthofric.benchmarks.two_beams.mesh import build_mesh
    from orthofric.benchmarks.two_beams.problem import discretise_two_beams

    return discretise_two_beams(build_mesh(1, h=h), get_configuration("A"))
