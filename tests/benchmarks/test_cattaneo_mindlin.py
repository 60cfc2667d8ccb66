"""Cattaneo–Mindlin on the Hertz slice (orthofric.benchmarks.hertz.cattaneo_mindlin): the load
history it builds, the stick half-width it reads, and on a coarse slice the stick zone of one
tangential load against a sqrt(1 - Q/(μP)) within one element."""

from mpi4py import MPI

import numpy as np
import pytest

from orthofric.benchmarks.hertz.cattaneo_mindlin import (
    run_history,
    stick_half_width,
    tangential_history,
)
from orthofric.benchmarks.hertz.mesh import HertzMesh
from orthofric.benchmarks.hertz.problem import approach, hertz_problem, johnson
from orthofric.post import STATUS_OPEN, STATUS_SLIP, STATUS_STICK


def test_tangential_history_presses_then_shifts():
    problem = hertz_problem("x.msh", HertzMesh(), "stress", 0.3, 1e-4)
    history = tangential_history(problem, 1e-4, [2e-5, 4e-5, -4e-5])
    assert history.steps.times == (1.0, 2.0, 3.0, 4.0)
    press, shift = [d for d in history.dirichlet if d.group == "cylinder_top"]
    assert press.components == ("z",) and shift.components == ("x", "y")
    assert [press.factor(t) * press.value[2] for t in (1, 2, 4)] == [-1e-4] * 3
    assert [shift.factor(t) * shift.value[0] for t in (1, 2, 3, 4)] == pytest.approx(
        [0.0, 2e-5, 4e-5, -4e-5])
    with pytest.raises(ValueError, match="shifts: expected at least one"):
        tangential_history(problem, 1e-4, [])


def test_stick_half_width_between_the_last_stick_and_the_first_slip_node():
    x = np.arange(-5.0, 6.0)
    o, k, s = STATUS_OPEN, STATUS_STICK, STATUS_SLIP
    status = np.array([o, s, s, k, k, k, k, k, s, s, o])  # stick from -2 to 2, slip at ±3
    assert stick_half_width(x, status) == 2.5
    status = np.array([o, s, k, s, k, k, k, s, s, s, o])  # a stray stick node outside
    assert stick_half_width(x, status) == 1.5
    assert stick_half_width(x, np.full(11, s)) == 0.0


@pytest.mark.slow
def test_stick_zone_of_a_coarse_slice(tmp_path):
    """n = 10 (h = a/5), plane strain, μ = 0.3: press, then a shift that gives Q/(μP) about
    0.5: the stick half-width within one element of a sqrt(1 - Q/(μP))."""
    mesh = HertzMesh(n=10)
    path = mesh.write(tmp_path / "hertz.msh")
    delta = approach(mesh, "strain")
    problem = hertz_problem(path, mesh, "strain", 0.3, delta, out=tmp_path)
    steps, _ = run_history(mesh, problem, delta, [0.22 * delta], MPI.COMM_SELF)
    press, load = steps
    assert press.converged and load.converged
    assert abs(press.Q) < 1e-3 * 0.3 * press.P and press.n_slip <= 2  # identical materials
    ratio = load.Q / (0.3 * load.P)
    assert 0.3 < ratio < 0.7, ratio
    c = johnson(mesh, load.P, "strain").a * np.sqrt(1 - ratio)
    assert abs(load.c - c) <= mesh.h, (load.c, c, mesh.h)
