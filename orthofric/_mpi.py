"""The few MPI reductions every layer uses, written once (all collective over ``comm``)."""

from __future__ import annotations

from mpi4py import MPI

import numpy as np


def global_dot(comm: MPI.Comm, u: np.ndarray, v: np.ndarray) -> float:
    """uᵀv of two distributed arrays (each rank its part)."""
    return comm.allreduce(float(np.dot(u, v)), op=MPI.SUM)


def global_min(comm: MPI.Comm, value: float) -> float:
    """The smallest of the ranks' values."""
    return comm.allreduce(value, op=MPI.MIN)


def comm_sum(comm: MPI.Comm, a: np.ndarray) -> np.ndarray:
    """Sum of an array over the ranks, on every rank (float)."""
    out = np.array(a, dtype=float)
    comm.Allreduce(MPI.IN_PLACE, out)
    return out


def gather_rows(comm: MPI.Comm, values: np.ndarray, root: int | None = None
                ) -> np.ndarray | None:
    """The ranks' row blocks concatenated in rank order: on every rank (``root`` None) or on
    ``root`` only (None elsewhere)."""
    if root is None:
        return values if comm.size == 1 else np.concatenate(comm.allgather(values), axis=0)
    parts = comm.gather(np.asarray(values), root=root)
    return np.concatenate(parts, axis=0) if comm.rank == root else None


def raise_on_all(comm: MPI.Comm, error: str | None, kind: type[Exception] = ValueError) -> None:
    """Raise ``kind`` on every rank if any rank found an error: checks of rank-local data must
    fail everywhere, or the other ranks would hang in the next collective call."""
    errors = [e for e in comm.allgather(error) if e]
    if errors:
        raise kind(errors[0])
