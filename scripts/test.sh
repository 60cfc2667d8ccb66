#!/usr/bin/env bash
# Set up (if needed) and run the test suite: serially, then the MPI-marked tests on 2 ranks.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
bash scripts/setup.sh
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_btl=self,sm
export OMPI_MCA_rmaps_base_oversubscribe=1 PYTHONDONTWRITEBYTECODE=1
echo "[test] ruff check (lint and import order)"
.venv/bin/ruff check orthofric tests studies
echo "[test] serial: pytest"
.venv/bin/python -m pytest -q tests "$@"
echo "[test] parallel: mpirun -n 2 pytest -m mpi"
timeout 1200 mpirun -n 2 .venv/bin/python -m pytest -q -m mpi -p no:cacheprovider tests "$@"
