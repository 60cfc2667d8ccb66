"""A tolerance that means error (issue 9): ``rtol`` ε of the study gives a relative error in u
of at most 10 ε against a tight run of the same discrete problem; the default (ε = 1e-4)
is accurate to 1e-3 in u and in every max|u_i|; ``mpirun -n 2`` is as accurate at the
default (within 1e-3 of the tight run, so within 2e-3 of serial). Level 1, configurations A
and B, cases a (frictionless) and d (Example 4).
"""

from __future__ import annotations

from mpi4py import MPI

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.study import Scene, run_case
from orthofric.post import displacement_errors
from tests.friction_helpers import serial_and_parallel
from tests.marks import parallel_only

COMM = MPI.COMM_WORLD
TIGHT = 1e-9
"""rtol of the reference runs (error stopping)."""


def _say(msg: str) -> None:
    if COMM.rank == 0:
        print(f"\n[accuracy] {msg}")


@pytest.fixture(scope="module")
def scenes(scene1_b) -> dict[str, Scene]:
    scene_b = scene1_b
    from orthofric.benchmarks.two_beams.cases import get_configuration

    return {"A": scene_b.with_config(get_configuration("A")), "B": scene_b}


def _u(scene: Scene, case: str, **kw) -> tuple[np.ndarray, object]:
    run = run_case(scene, case, monitor=False, **kw)
    u = run.dual.recover(run.lam)
    res = run.result
    run.lam.destroy()
    run.dual.destroy()
    return u, res


@pytest.mark.parametrize("config", ["A", "B"])
@pytest.mark.parametrize("case", ["a", "d"])
def test_rtol_bounds_the_error(scenes, config, case):
    """err_u <= 10 rtol for rtol 1e-3, the default 1e-4 and 1e-6; at the default also every
    max|u_i| to 1e-3. The paper's test at its 1e-4 is far looser in B (kept as an option)."""
    scene = scenes[config]
    ref, ref_res = _u(scene, case, rtol=TIGHT)
    assert ref_res.converged
    for rtol in (1e-3, None, 1e-6):
        u, res = _u(scene, case) if rtol is None else _u(scene, case, rtol=rtol)
        err_u, err_ui = displacement_errors(u, ref)
        eps = 1e-4 if rtol is None else rtol
        _say(f"{config}{case} rtol {eps:.0e}{' (default)' if rtol is None else ''}: "
             f"{res.hessian_multiplications} F mults, err_u {err_u:.2e} = "
             f"{err_u / eps:.2f} rtol, worst max|u_i| {err_ui:.2e}")
        assert res.converged
        assert err_u <= 10 * eps
        if rtol is None:
            assert err_u <= 1e-3 and err_ui <= 1e-3
    if config == "B":
        u, res = _u(scene, case, rtol=1e-4, stopping="paper")
        err_u = displacement_errors(u, ref)[0]
        _say(f"{config}{case} paper stopping 1e-4: {res.hessian_multiplications} F mults, "
             f"err_u {err_u:.2e}")
        assert res.converged and err_u > 10 * 1e-4  # why the default changed


@pytest.mark.mpi
@parallel_only
def test_parallel_equals_serial_at_default(scenes):
    """Example 4 on B at the default settings: all ranks (COMM_SELF on rank 0, sharing the
    factorisations) are as accurate as one rank: each within the default's 1e-3 of a tight
    run in u, so within 2e-3 of each other, and both take about the same F applications.

    Not a node-wise 1e-4 between them (the former bound): the runs differ by round-off and
    the discrete decisions of the solve (active sets, M updates, fixed-point steps) amplify
    it or not, depending on the path. Measured (issue 11): with ‖F‖ estimates scaled by
    0.999 ... 1.005 the two agree to 1e-12 in four paths out of six and differ by 1.3e-4 to
    5.4e-4 in err_u in the other two; the power-iteration estimate happened to give one of
    the coinciding paths."""
    ref, out = serial_and_parallel(scenes["B"], "d")
    tight, _ = _u(scenes["B"], "d", rtol=TIGHT)
    err_u, err_ui = displacement_errors(out.u, ref.u)
    errors = [displacement_errors(r.u, tight)[0] for r in (ref, out)]
    _say(f"{COMM.size} ranks vs serial at the default, B d: err_u {err_u:.2e}, worst "
         f"max|u_i| {err_ui:.2e}; against the tight run {errors[0]:.2e} / {errors[1]:.2e}; "
         f"F mults {out.summary['hessian_multiplications']} / "
         f"{ref.summary['hessian_multiplications']}")
    assert out.summary["converged"] and ref.summary["converged"]
    assert max(errors) <= 1e-3 and err_u <= 2e-3 and err_ui <= 2e-3
    mults = [r.summary["hessian_multiplications"] for r in (ref, out)]
    assert abs(mults[1] - mults[0]) <= 0.25 * mults[0]
