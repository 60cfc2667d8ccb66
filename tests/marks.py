"""Marks shared by the test modules."""

from mpi4py import MPI

import pytest

parallel_only = pytest.mark.skipif(
    MPI.COMM_WORLD.size == 1,
    reason="compares a run on all ranks with a serial one: on one rank both are the same run "
           "(it runs in the mpirun -n 2 pass)")
"""For an mpi-marked test that checks parallel = serial: skipped on one rank, where it would
compare a run with itself."""
