"""Problem files of any size on the general path (a gmsh model, SCOTCH subdomains), and one
``orthofric run`` of them in a process of its own: what the scaling benchmarks run.

- ``refined_punch``: examples/punch with the mesh size h = 0.2 / n (n = 12, 18, 22 give about
  0.2M, 0.55M and 1M primal dofs), subdomains raised with size;
- ``general_two_beams``: the two beams at level k as two gmsh volumes, one per body (not the
  lattice's cubes), 10 k Q1 cells per unit length, cut by SCOTCH (or into boxes) into 2 k³
  subdomains each: the benchmark's problem through the path a user's own mesh takes;
- ``with_solver``: a copy of a problem file with another law, rtol or ``solver.kplus``;
- ``run_problem``: ``orthofric run`` on 1 or more ranks (``run_process``); the figures of its
  summary.json.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PUNCH = ROOT / "examples" / "punch"
TWO_BEAMS = ROOT / "examples" / "two_beams"


def refined_punch(folder: Path, n: int, dofs_per_subdomain: int = 5000) -> tuple[Path, dict]:
    """examples/punch refined to h = 0.2 / n in ``folder``: punch.geo and problem.toml with
    subdomains ≈ body dofs / ``dofs_per_subdomain`` (at least one per body). Returns the
    problem file and the subdomains of each body."""
    folder.mkdir(parents=True, exist_ok=True)
    geo, count = re.subn(r"^h = [^;]*;", f"h = 0.2 / {n};", (PUNCH / "punch.geo").read_text(),
                         flags=re.M)
    if count != 1:
        raise ValueError("punch.geo: expected one line 'h = ...;' to scale")
    (folder / "punch.geo").write_text(geo)
    slab = 3 * (5 * n + 1) ** 2 * (n + 1)  # nodes on the Q1 grids of punch.geo, times 3
    punch = 3 * (2 * n + 1) ** 2 * (n + 1)
    parts = {"slab": max(1, round(slab / dofs_per_subdomain)),
             "punch": max(1, round(punch / dofs_per_subdomain))}
    blocks = (PUNCH / "problem.toml").read_text().split("[[body]]")
    for i, block in enumerate(blocks[1:], start=1):
        name = re.search(r'group = "(\w+)"', block).group(1)
        blocks[i] = re.sub(r"subdomains = \d+", f"subdomains = {parts[name]}", block)
    (folder / "problem.toml").write_text("[[body]]".join(blocks))
    return folder / "problem.toml", parts


GENERAL_TWO_BEAMS_GEO = """// The two beams at level {k} as one gmsh volume per body (conforming at
// z = 1), {c} Q1 cells per unit length; subdomains by SCOTCH, not the lattice's cubes.
SetFactory("OpenCASCADE");
Box(1) = {{0, 0, 0, 2, 1, 1}};
Box(2) = {{0, 0, 1, 2, 1, 1}};
Coherence;
e = 1e-6;
Physical Volume("lower") = Volume In BoundingBox{{-e, -e, -e, 2+e, 1+e, 1+e}};
Physical Volume("upper") = Volume In BoundingBox{{-e, -e, 1-e, 2+e, 1+e, 2+e}};
Physical Surface("lower_x0") = Surface In BoundingBox{{-e, -e, -e, e, 1+e, 1+e}};
Physical Surface("upper_x0") = Surface In BoundingBox{{-e, -e, 1-e, e, 1+e, 2+e}};
Physical Surface("upper_x1") = Surface In BoundingBox{{2-e, -e, 1-e, 2+e, 1+e, 2+e}};
Physical Surface("upper_top") = Surface In BoundingBox{{-e, -e, 2-e, 2+e, 1+e, 2+e}};
Physical Surface("contact") = Surface In BoundingBox{{-e, -e, 1-e, 2+e, 1+e, 1+e}};
Transfinite Curve{{:}} = {c} + 1;
long() = Curve In BoundingBox{{-e, -e, -e, 2+e, e, 2+e}};
long() += Curve In BoundingBox{{-e, 1-e, -e, 2+e, 1+e, 2+e}};
For i In {{0:#long()-1}}
  b() = BoundingBox Curve{{long(i)}};
  If (b(3) - b(0) > 1.5)
    Transfinite Curve{{long(i)}} = {c2} + 1;
  EndIf
EndFor
Transfinite Surface{{:}};
Recombine Surface{{:}};
Transfinite Volume{{:}};
"""


def general_two_beams(folder: Path, level: int, partition: str = "scotch") -> Path:
    """The two beams (configuration B, Example 4: examples/two_beams) at ``level`` through the
    general path: two gmsh volumes of 20k x 10k x 10k Q1 cells, 2 k³ subdomains each (the
    lattice's count), by SCOTCH (``partition`` "scotch") or as 2k x k x k boxes ("boxes":
    ``subdomains = [2k, k, k]``, translates of the lattice's cubes). Returns the problem
    file."""
    if partition not in ("scotch", "boxes"):
        raise ValueError(f"partition: expected 'scotch' or 'boxes', got {partition!r}")
    folder.mkdir(parents=True, exist_ok=True)
    c = 10 * level
    (folder / "two_beams.geo").write_text(GENERAL_TWO_BEAMS_GEO.format(k=level, c=c, c2=2 * c))
    text = (TWO_BEAMS / "problem.toml").read_text()
    parts = (f"{2 * level ** 3}" if partition == "scotch"
             else f"[{2 * level}, {level}, {level}]")
    text, count = re.subn(r'subdomains = "mesh"', f"subdomains = {parts}", text)
    if count != 2:
        raise ValueError("examples/two_beams/problem.toml: expected two subdomains = \"mesh\"")
    (folder / "problem.toml").write_text(text)
    return folder / "problem.toml"


def with_solver(problem: Path, name: str, law: str = "problem", rtol: float | None = None,
                kplus: str | None = None) -> Path:
    """A copy ``name``.toml of a problem file beside it: frictionless if ``law`` says so
    (else the file's law), at another ``rtol``, with ``solver.kplus`` = ``kplus``."""
    if law not in ("problem", "frictionless"):
        raise ValueError(f"law: expected 'problem' or 'frictionless', got {law!r}")
    text = problem.read_text()
    if law == "frictionless":
        text = re.sub(r'law = "\w+"', 'law = "frictionless"', text)
        text = re.sub(r"^friction = .*$", "", text, flags=re.M)
    if rtol is not None:
        text = re.sub(r"^rtol = .*$", f"rtol = {rtol:g}", text, flags=re.M)
    if kplus is not None:
        text, count = re.subn(r"^\[solver\]\n", f'[solver]\nkplus = "{kplus}"\n', text,
                              flags=re.M)
        if count != 1:
            raise ValueError(f"{problem}: expected one [solver] table to set kplus in")
    path = problem.with_name(f"{name}.toml")
    path.write_text(text)
    return path


def run_process(cmd: list[str], ranks: int = 1, timeout: float | None = None
                ) -> tuple[subprocess.CompletedProcess, float]:
    """A Python command of this checkout in a process of its own (``mpirun -n ranks`` for
    more than one, OpenMPI's variables for root set), so that its peak memory is its own;
    the finished process and its wall time (s)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMPI_ALLOW_RUN_AS_ROOT="1",
               OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_btl="self,sm",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    cmd = [sys.executable, *cmd]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks)] + cmd
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    return proc, time.perf_counter() - t0


def run_problem(problem: Path, out: Path, ranks: int = 1, timeout: float | None = None
                ) -> dict:
    """``orthofric run`` of a problem file in a process of its own (``run_process``); the
    figures of its summary.json with the wall time of the process."""
    proc, wall = run_process(["-m", "orthofric.cli", "run", str(problem), "--out", str(out),
                              "--no-pictures"], ranks, timeout)
    if proc.returncode not in (0, 2) or not (out / "summary.json").exists():
        raise RuntimeError(f"{problem}: orthofric run failed ({proc.returncode}):\n"
                           f"{proc.stderr[-3000:]}")
    s = json.loads((out / "summary.json").read_text())
    return dict(primal_dofs=s["primal_dofs"], dual_dofs=s["dual_dofs"],
                subdomains=s["subdomains"], ranks=ranks, setup_s=s["setup_time_s"],
                solve_s=s["solve_time_s"], wall_s=wall,
                f_applications=s["hessian_multiplications"],
                f_applications_setup=s["hessian_multiplications_setup"],
                peak_gb=max(s["peak_memory_per_rank_gb"]), max_u_mm=s["max_norm_u_mm"],
                kplus=s["kplus"], converged=s["converged"], reason=s["reason"],
                summary=str(out / "summary.json"))
