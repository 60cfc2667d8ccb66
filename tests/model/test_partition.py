"""The partition of a user's mesh is the same in every run (SCOTCH with one thread)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import hashlib
import numpy as np
from mpi4py import MPI
from orthofric.model.discretise import discretise
from orthofric.model.problem import read_problem
d = discretise(read_problem("examples/punch/problem.toml"), MPI.COMM_SELF).decomp
h = hashlib.sha1(np.ascontiguousarray(d.nodes).tobytes())
for s in d.subdomains:
    h.update(np.ascontiguousarray(d.cells_of(s)).tobytes())
print(d.n_subdomains, d.n_primal_dofs, h.hexdigest())
"""


def test_same_partition_in_every_run():
    env = {k: v for k, v in os.environ.items() if k != "SCOTCH_PTHREAD_NUMBER"}
    env["PYTHONPATH"] = str(ROOT)
    runs = [subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, timeout=300,
                           capture_output=True, text=True, check=True).stdout.split()[-3:]
            for _ in range(3)]
    assert runs[0] == runs[1] == runs[2], runs
