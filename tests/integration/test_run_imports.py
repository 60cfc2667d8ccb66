"""Solving a problem file loads nothing of the two-beam benchmark (``orthofric run``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import sys
from orthofric.cli import main
code = main(["run", "examples/half_cylinder/problem.toml", "--out", sys.argv[1], "--no-pictures"])
loaded = sorted(m for m in sys.modules if m.startswith("orthofric.benchmarks"))
print("BENCHMARK MODULES:", loaded)
sys.exit(code)
"""


def test_run_loads_no_benchmark_module(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], cwd=ROOT, env=env,
                          timeout=600, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "BENCHMARK MODULES: []" in proc.stdout, proc.stdout[-500:]
    assert (tmp_path / "summary.json").exists()
