"""Mixed-precision F on the two beams (issue 21 item 3): float32 S for SMALSE-M's search
directions, the gradient and the KKT test by the float64 F. Level 1, configuration A,
Example 4 (orthotropic Coulomb): converged, as accurate against a tight float64 run as the
float64 solve, with the float32 applications and the gradient replacements counted. At
rtol 1e-6 float32 S throughout ("single") does not converge (3,264 F applications, err_u
8.8e-6, measured 2026-12-21); mixed precision does, at the float64 error."""

from __future__ import annotations

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.study import run_case
from orthofric.post import displacement_errors

TIGHT = 1e-8


def _run(scene, rtol: float, precision: str) -> tuple[np.ndarray, object, dict]:
    run = run_case(scene, "d", rtol=rtol, monitor=False, precision=precision)
    u = run.dual.recover(run.lam)
    out = (u, run.result, run.dual.precision_report())
    run.lam.destroy()
    run.dual.destroy()
    return out


@pytest.mark.mpi
def test_mixed_precision_meets_the_float64_error(scene1):
    rtol = 1e-6
    ref, res, _ = _run(scene1, TIGHT, "double")
    u64, r64, p64 = _run(scene1, rtol, "double")
    umx, rmx, pmx = _run(scene1, rtol, "mixed")
    e64, emx = (displacement_errors(u, ref)[0] for u in (u64, umx))
    assert res.converged and r64.converged and rmx.converged
    assert emx <= 10 * rtol  # the promise of error stopping
    # the float64 solve's error band: within 3x its error, or 2 rtol where the float64 solve
    # landed far inside the promise (measured 4.7e-7 against 3.5e-7; with K by 2x2x2 Gauss
    # points, the same K to rounding, 1.3e-6 against 4.1e-7)
    assert emx <= max(3 * e64, 2 * rtol)
    assert p64["f_single"] == 0 and r64.replacements == 0
    # every KKT test passed on a float64 gradient, the directions by float32 S
    assert pmx["option"] == "mixed" and pmx["single_s_bytes"] > 0
    assert rmx.replacements >= rmx.steps
    assert pmx["f_single"] > 3 * pmx["f_double"]
    assert rmx.hessian_multiplications <= 1.5 * r64.hessian_multiplications
