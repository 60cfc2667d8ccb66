"""Fixtures shared by every test module."""

from mpi4py import MPI

import gc

import pytest


@pytest.fixture(autouse=True)
def _collect():
    """Free PETSc objects and keep ranks in step after each test: PETSc destroys are
    collective, so garbage collection must happen at the same point on every rank."""
    yield
    gc.collect()
    MPI.COMM_WORLD.Barrier()
