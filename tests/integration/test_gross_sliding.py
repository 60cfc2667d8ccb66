"""Gross sliding of the punch (``benchmarks.gross_sliding``), orthotropic Coulomb (0.3, 0.15)
with the axes rotated 0-90° in the contact plane and the push along x, 2x2 punch elements:
every pair slips, and the friction resultant on the punch lies on the ellipse, in the
direction of maximum dissipation for the measured mean slip (the closed form); isotropic
friction opposes the slip. Errors measured at rtol 1e-8 (2026-12-21): resultant ellipse norm
within 2.9e-6 of 1 and direction within 9e-4° (both from the spread of the pair slip
directions about their mean), per pair 3.6e-7 and 2e-5°. The study script on a sweep of 60°.
"""

from __future__ import annotations

from mpi4py import MPI

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from orthofric.benchmarks.gross_sliding import (
    angle_between_deg,
    max_dissipation_force,
    run_sliding,
)
from tests.model_helpers import punch_geo

ROOT = Path(__file__).resolve().parents[2]
F = (0.3, 0.15)


@pytest.fixture(scope="module")
def geo(tmp_path_factory):
    return punch_geo(tmp_path_factory.mktemp("sliding") / "punch2.geo", 2)


def test_closed_form_is_the_maximum_of_the_dissipation_on_the_ellipse():
    rng = np.random.default_rng(19)
    phi = np.linspace(0, 2 * np.pi, 200001)
    boundary = -np.c_[F[0] * np.cos(phi), F[1] * np.sin(phi)]
    for s in rng.normal(size=(5, 2)):
        t = max_dissipation_force(F, s)
        assert np.hypot(t[0] / F[0], t[1] / F[1]) == pytest.approx(1.0, rel=1e-14)
        best = boundary[np.argmax(-boundary @ s)]
        assert np.allclose(t, best, atol=1e-4)
    with pytest.raises(ValueError, match="slip"):
        max_dissipation_force(F, (0.0, 0.0))


@pytest.mark.parametrize("theta", [0.0, 30.0, 60.0, 90.0])
def test_orthotropic_force_on_the_ellipse_in_the_direction_of_maximum_dissipation(geo, theta):
    r = run_sliding(geo, theta, F, comm=MPI.COMM_SELF)
    assert r.n_stick == 0 and r.n_slip == r.n_pairs == 9
    assert abs(r.ellipse_norm - 1) < 1e-5, r.ellipse_norm
    assert abs(r.angle_error_deg) < 5e-3, r.angle_error_deg
    assert r.node_ellipse_error < 1e-6 and r.node_angle_error_deg < 1e-3
    assert r.force @ r.slip < 0  # the force on the punch opposes its slip
    # off the axes the force is not antiparallel to the slip (closed form for s along x:
    # 21.8° at 30°, 36.6° at 60°)
    deviation = abs(angle_between_deg(-r.force, r.slip))
    expected = abs(angle_between_deg(-max_dissipation_force(F, r.slip), r.slip))
    assert deviation == pytest.approx(expected, abs=5e-3)
    assert (expected > 10) == (theta in (30.0, 60.0))


def test_isotropic_force_is_antiparallel_to_the_slip(geo):
    r = run_sliding(geo, 30.0, (0.3, 0.3), comm=MPI.COMM_SELF)
    assert r.n_stick == 0 and r.n_slip == r.n_pairs
    assert abs(r.ellipse_norm - 1) < 1e-5
    assert abs(angle_between_deg(-r.force, r.slip)) < 1e-3


def test_study_writes_the_sweep_and_its_pictures(geo, tmp_path):
    spec = importlib.util.spec_from_file_location("gross_sliding_study",
                                                  ROOT / "studies/gross_sliding.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    assert study.main(["--mesh", str(geo), "--step", "60", "--out", str(tmp_path)]) == 0
    runs = json.loads((tmp_path / "gross_sliding.json").read_text())["runs"]
    assert [r["theta_deg"] for r in runs] == [0, 60, 120, 180]
    assert all(r["n_stick"] == 0 and abs(r["ellipse_norm"] - 1) < 1e-5
               and abs(r["angle_error_deg"]) < 5e-3 for r in runs)
    assert (tmp_path / "direction.png").stat().st_size > 0
    assert (tmp_path / "ellipse.png").stat().st_size > 0
    with pytest.raises(SystemExit):
        study.main(["--step", "0"])
