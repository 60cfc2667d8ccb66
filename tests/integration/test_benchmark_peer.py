"""studies/benchmark_peer.py without the peer: it says the peer is absent, how to build it,
and runs orthofric alone (examples/punch frictionless, two tolerances, each in its own
process), its error against its own tight run within the asked tolerance."""

from mpi4py import MPI

import json
import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]


def test_absent_peer_runs_orthofric_alone(tmp_path, monkeypatch, capsys):
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("the driver starts its own processes")
    monkeypatch.setenv("PEER_PREFIX", str(tmp_path / "no_peer"))
    study = runpy.run_path(str(ROOT / "studies" / "benchmark_peer.py"))
    available, why = study["peer_status"]()
    assert not available and "scripts/build_peer.sh" in why
    out = tmp_path / "out"
    argv = ["--scenes", "punch4", "--laws", "frictionless", "--rtols", "1e-2",
            "--tight-rtol", "1e-4", "--no-plot", "--out", str(out)]
    assert study["main"](argv) == 0
    printed = capsys.readouterr().out
    assert "PEER ABSENT" in printed and "running orthofric alone" in printed
    result = json.loads((out / "benchmark_peer.json").read_text())
    assert result["peer"]["available"] is False
    scene = result["scenes"]["punch4"]["frictionless"]
    assert "peer" not in scene and scene["discretisation_difference"] is None
    rows = {row["tol"]: row for row in scene["rows"]}
    assert set(rows) == {1e-2, 1e-4} and {r["method"] for r in rows.values()} == {"orthofric"}
    assert rows[1e-4]["err_u"] == 0.0  # the tight run is its own reference
    assert 0.0 < rows[1e-2]["err_u"] < 1e-2  # stopping "error": rtol bounds the error in u
    assert rows[1e-2]["peak_rss_gb"] > 0.0
