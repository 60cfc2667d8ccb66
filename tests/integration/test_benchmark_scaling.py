"""studies/benchmark_scaling.py: the profile from the PETSc log events adds up and counts the
solver's F applications, the tables carry Table 1's sizes, and a run over its memory limit is
killed and reported, not recorded."""

from mpi4py import MPI

import json
import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]


@pytest.fixture(scope="module")
def study():
    return runpy.run_path(str(ROOT / "studies" / "benchmark_scaling.py"))


def test_level1_record(study, tmp_path):
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("the driver starts its own processes")
    assert study["main"](["--levels", "1", "--ranks", "1", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "scaling.json").read_text())
    (rec,) = data["records"]
    assert (rec["subdomains"], rec["primal_dofs"], rec["dual_dofs"]) == (4, 15_972, 2_145)
    # event F counts every F application: the solve's and the norm estimate's
    assert rec["events"]["F"]["count"] == (rec["hessian_multiplications"]
                                           + rec["hessian_multiplications_setup"])
    assert rec["events"]["setup_dual"]["count"] == 1
    prof = rec["profile_s"]
    assert all(v >= 0.0 for k, v in prof.items() if k != "unaccounted"), prof
    assert abs(prof["unaccounted"]) < 0.1 * rec["wall_total_s"], prof
    assert len(rec["peak_memory_per_rank_gb"]) == 1
    assert "orthofric: F = B S B^T" in (tmp_path / "runs" / rec["tag"] / "log_view.txt"
                                        ).read_text()
    table = study["markdown"](tmp_path / "scaling.json")
    assert "| 1 | d ellipse exact | 1 | 4 | 15,972 | 2,145 |" in table


def test_memory_limit_kills_the_run(study, tmp_path, capsys):
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("the driver starts its own processes")
    argv = ["--levels", "1", "--ranks", "1", "--out", str(tmp_path), "--max-memory-gb", "0.05"]
    assert study["main"](argv) == 2
    assert "memory" in capsys.readouterr().err
    assert not (tmp_path / "runs" / "k1_d_ellipse_exact_np1" / "record.json").exists()
    assert not (tmp_path / "scaling.json").exists()
