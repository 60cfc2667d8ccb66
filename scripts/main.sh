#!/usr/bin/env bash
# Set up (if needed) and run the main job: a small Example 4 study (orthotropic Coulomb
# friction, case (d), exact ellipses, level 1) with its XDMF, pictures and summary.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
bash scripts/setup.sh
out="${1:-output/example4}"
echo "[main] studies/two_beams.py --level 1 --case d --constraints ellipse --out $out"
.venv/bin/python studies/two_beams.py --level 1 --case d --constraints ellipse --out "$out"
echo "[main] done: results in $(cd "$out" && pwd) (summary.json, *.xdmf for ParaView, *.pvd for pyvista, *.png)"
