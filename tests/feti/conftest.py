"""Fixtures shared by the tests of orthofric.feti."""

from mpi4py import MPI

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def punch():
    """examples/punch on COMM_WORLD: 6 subdomains, no two alike but the punch's pair."""
    from orthofric.model.discretise import discretise
    from orthofric.model.problem import read_problem

    return discretise(read_problem(ROOT / "examples/punch/problem.toml"), MPI.COMM_WORLD)
