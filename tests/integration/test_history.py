"""Load histories (``[steps]``, load curves; orthofric.run.solve_history) on the small punch.

- A history of one step at the full load is today's run: the same λ, u and F applications.
- Frictionless contact from zero gap is path independent and positively homogeneous: each
  step of a proportional history is the one-step answer scaled by its factor.
- Coulomb friction on the slip increment: press, shear, shear back. At every step, in
  contact, ‖λ_t‖ ≤ μ λ_ν; where the increment of the relative tangential displacement since
  the step before is not small, λ_t lies on the circle along it (slip, Remark 3.2); strictly
  inside, no increment (stick). Shearing back after a slip makes the increment point the
  other way from the total slip: a law on the total displacement fails this.
- Path dependence: shear then press leaves no tangential force, press then shear (the
  pressing sticks) that of both at once.
- run_model: one time step per load step in u.xdmf, contact.xdmf and the .pvd files, the
  ``steps`` records of summary.json and reactions.png.
- On two ranks the history equals the serial one.
"""

from mpi4py import MPI

import json
import re
from pathlib import Path

import numpy as np
import pytest

from orthofric.model.discretise import discretise
from orthofric.model.problem import Body, Contact, Dirichlet, Problem, SolverSettings, Steps
from orthofric.post import reactions
from orthofric.run import run_model, solve_history, solve_model
from tests.marks import parallel_only
from tests.model_helpers import punch_geo

SELF = MPI.COMM_SELF
RTOL = 1e-6
MU = 0.3
PRESS, SHEAR = (0.0, 0.0, -1e-4), (1e-4, 0.0, 0.0)  # m, on the punch's top


@pytest.fixture(scope="module")
def geo(tmp_path_factory):
    return punch_geo(tmp_path_factory.mktemp("history") / "punch.geo", 2)


def punch(geo: Path, press=None, shear=None, times=None, law="coulomb") -> Problem:
    """The punch pressed along z and sheared along x on its top, each with its curve (two
    entries on one group, disjoint components); ``times``: the [steps], None for none."""
    friction = MU if law == "coulomb" else 0.0
    return Problem(geo, (Body("slab", 2e11, 0.3), Body("punch", 2e11, 0.3)),
                   dirichlet=(Dirichlet("slab_bottom"),
                              Dirichlet("punch_top", PRESS, ("z",), curve=press),
                              Dirichlet("punch_top", SHEAR, ("x", "y"), curve=shear)),
                   contacts=(Contact(slave="punch_bottom", master="slab_top", law=law,
                                     friction=friction),),
                   solver=SolverSettings(rtol=RTOL),
                   steps=None if times is None else Steps(times))


def steps(problem: Problem) -> list[dict]:
    """Per load step: λ_ν, λ_t (local pairs = all, one rank), the tangential jump (T1 u, T2 u),
    u, the run's F applications and the converged flag."""
    out = []
    for step in solve_history(discretise(problem, SELF), SELF, monitor=False):
        run = step.run
        _, t1, t2 = run.dual.contact_jumps(step.u)
        out.append(dict(time=step.time, ln=run.contact.normal(run.lam),
                        lt=run.contact.tangential(run.lam),
                        ut=np.c_[t1, t2][run.dual.contact_pairs],
                        u=step.u.values.copy(), lam=run.lam.getArray(readonly=True).copy(),
                        mults=run.result.hessian_multiplications,
                        converged=run.result.converged))
    return out


def test_one_step_history_is_todays_run(geo):
    today = punch(geo)
    run, u, _ = solve_model(discretise(today, SELF), SELF, monitor=False)
    (step,) = steps(punch(geo, times=(1.0,)))
    assert step["converged"] and step["mults"] == run.result.hessian_multiplications
    assert np.array_equal(step["lam"], run.lam.getArray(readonly=True))
    assert np.array_equal(step["u"], u.values)


def test_frictionless_proportional_history_scales_the_linear_answer(geo):
    ramp = ((0.0, 0.0), (1.0, 1.0))
    (full,) = steps(punch(geo, law="frictionless", times=(1.0,)))
    history = steps(punch(geo, ramp, ramp, (0.25, 0.5, 1.0), law="frictionless"))
    scale = np.abs(full["u"]).max()
    for step in history:
        assert step["converged"]
        assert np.abs(step["u"] - step["time"] * full["u"]).max() < 1e-5 * scale, step["time"]
        assert np.allclose(step["ln"], step["time"] * full["ln"], rtol=1e-4,
                           atol=1e-5 * full["ln"].max())


def check_incremental_coulomb(before: dict | None, step: dict) -> tuple[int, int]:
    """The Coulomb law of one step on its slip increment; returns (slipping, sticking) pairs
    among those in contact."""
    ln, lt = step["ln"], step["lt"]
    du = step["ut"] - (before["ut"] if before is not None else 0.0)
    norm_t, norm_du = np.linalg.norm(lt, axis=1), np.linalg.norm(du, axis=1)
    contact = ln > 1e-6 * ln.max()
    assert np.all(norm_t[contact] <= MU * ln[contact] * (1 + 1e-5))
    scale = np.linalg.norm(SHEAR)  # of the tangential displacements
    moving = contact & (norm_du > 1e-3 * scale)
    assert np.all(norm_t[moving] >= (1 - 1e-3) * MU * ln[moving])
    cosine = np.sum(lt[moving] * du[moving], axis=1) / (norm_t[moving] * norm_du[moving])
    assert np.all(cosine > 0.999), cosine
    inside = contact & (norm_t < (1 - 1e-2) * MU * ln)
    assert np.all(norm_du[inside] <= 1e-6 * scale), norm_du[inside]
    return int(moving.sum()), int(inside.sum())


def test_coulomb_acts_on_the_slip_increment(geo):
    """Press; shear to 0.8 of SHEAR (part of the face slips); shear back to -0.8 (the slip
    reverses: the increment points against the total slip)."""
    press = ((0.0, 0.0), (1.0, 1.0))
    shear = ((0.0, 0.0), (1.0, 0.0), (2.0, 0.8), (3.0, -0.8))
    history = steps(punch(geo, press, shear, (1.0, 2.0, 3.0)))
    counts = []
    for before, step in zip([None, *history], history, strict=False):
        assert step["converged"], step["time"]
        counts.append(check_incremental_coulomb(before, step))
    assert counts[1][0] > 0 and counts[2][0] > 0  # slipping pairs when shearing, both ways
    du = history[2]["ut"] - history[1]["ut"]  # back: against the total slip of step 2
    moving = np.linalg.norm(du, axis=1) > 1e-3 * np.linalg.norm(SHEAR)
    assert np.any(np.sum(du[moving] * history[1]["ut"][moving], axis=1) < 0)


def test_friction_is_path_dependent(geo):
    """The same final load by three paths. Shear then press: the unpressed punch slides
    freely (no friction without pressure), then is pressed where it stands: no tangential
    force. Press then shear: the pressing sticks everywhere (no slip), so the shear starts
    from the unslipped state and gives the tangential force of both at once."""
    ramp, later = ((0.0, 0.0), (1.0, 1.0)), ((0.0, 0.0), (1.0, 0.0), (2.0, 1.0))
    (once,) = steps(punch(geo, ramp, ramp, (1.0,)))
    press_then_shear = steps(punch(geo, ramp, later, (1.0, 2.0)))
    shear_then_press = steps(punch(geo, later, ramp, (1.0, 2.0)))
    force = [h["lt"].sum(axis=0) for h in (once, press_then_shear[-1], shear_then_press[-1])]
    normal = [h["ln"].sum() for h in (once, press_then_shear[-1], shear_then_press[-1])]
    assert normal[1] == pytest.approx(normal[0], rel=1e-5)
    q = abs(force[0][0])
    assert q > 0.5 * MU * normal[0]  # the shear is carried by friction, mostly slipping
    assert np.abs(press_then_shear[0]["ut"]).max() < 1e-6 * np.linalg.norm(SHEAR)
    assert np.allclose(force[1], force[0], rtol=0, atol=1e-5 * q)
    assert shear_then_press[0]["ln"].max() == 0.0
    assert np.abs(force[2]).max() < 1e-5 * q, force[2]


def test_run_model_writes_every_step(geo, tmp_path):
    press = ((0.0, 0.0), (1.0, 1.0))
    shear = ((0.0, 0.0), (1.0, 0.0), (2.0, 0.5))
    summary = run_model(discretise(punch(geo, press, shear, (0.5, 1.0, 2.0)), SELF),
                        tmp_path, SELF, pictures=True)
    assert summary["converged"] and summary["times"] == [0.5, 1.0, 2.0]
    records = summary["steps"]
    assert [r["time"] for r in records] == [0.5, 1.0, 2.0]
    assert sum(r["hessian_multiplications"] for r in records) == \
        summary["hessian_multiplications"]
    for r in records:  # each step balances: the slab's support carries the punch's
        top, bottom = np.array(r["reactions"]["punch_top"]), r["reactions"]["slab_bottom"]
        assert np.allclose(top + bottom, 0.0, atol=1e-6 * r["normal_contact_force_N"])
        (forces,) = r["contact_forces"].values()
        assert np.allclose(np.add(forces["normal_force_N"], forces["tangential_force_N"]) + top,
                           0.0, atol=1e-6 * r["normal_contact_force_N"])
        assert r["n_open"] + r["n_stick"] + r["n_slip"] == summary["contact_pairs"]
    assert records[0]["normal_contact_force_N"] == pytest.approx(
        0.5 * records[1]["normal_contact_force_N"], rel=1e-4)
    assert records[1]["reactions"]["punch_top"][0] == pytest.approx(0.0, abs=1e-6 * 1e7)
    assert records[2]["reactions"]["punch_top"][0] > 0.01 * records[2]["normal_contact_force_N"]
    assert summary["reactions"] == records[-1]["reactions"]
    for name in ("u", "contact"):
        times = re.findall(r'<Time Value="([^"]*)"', (tmp_path / f"{name}.xdmf").read_text())
        assert sorted(set(map(float, times))) == [0.5, 1.0, 2.0]
        assert (tmp_path / f"{name}.pvd").read_text().count("<DataSet") == 3
    assert (tmp_path / "reactions.png").exists() and (tmp_path / "deformed.png").exists()
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["steps"][2]["contact_forces"] == records[2]["contact_forces"]


def test_a_traction_curve_scales_the_load(geo, tmp_path):
    """The slab alone under a pressure on a curve: its support's reaction follows the curve
    (linear elasticity), and a history without contact writes u only."""
    from orthofric.model.problem import Traction

    slab = Problem(geo, (Body("slab", 2e11, 0.3),), dirichlet=(Dirichlet("slab_bottom"),),
                   tractions=(Traction("slab_top", pressure=1e6,
                                       curve=((0.0, 0.0), (2.0, 1.0), (3.0, -0.5))),),
                   solver=SolverSettings(rtol=RTOL), steps=Steps((1.0, 2.0, 3.0)))
    s = run_model(discretise(slab, SELF), tmp_path, SELF, pictures=False)
    assert s["converged"] and s["contact_pairs"] == 0
    for r, factor in zip(s["steps"], (0.5, 1.0, -0.5), strict=True):
        assert np.allclose(r["reactions"]["slab_bottom"], [0.0, 0.0, factor * 1e6],
                           atol=1e-5 * 1e6), r
    assert (tmp_path / "u.xdmf").exists() and not (tmp_path / "contact.xdmf").exists()


@pytest.mark.mpi
@parallel_only
def test_history_on_all_ranks_equals_serial(tmp_path_factory):
    """Press, shear, shear back on every rank (the slab in 2 subdomains) against one rank:
    the slip origins gathered across ranks give the same steps."""
    from dataclasses import replace

    comm = MPI.COMM_WORLD
    path = tmp_path_factory.mktemp("history_mpi") if comm.rank == 0 else None
    geo = Path(comm.bcast(str(punch_geo(path / "punch.geo", 2)) if path else None, root=0))
    shear = ((0.0, 0.0), (1.0, 0.0), (2.0, 0.8), (3.0, -0.8))
    problem = punch(geo, ((0.0, 0.0), (1.0, 1.0)), shear, (1.0, 2.0, 3.0))
    problem = replace(problem, bodies=(Body("slab", 2e11, 0.3, 2), Body("punch", 2e11, 0.3)))
    got = {}
    for name, c in (("serial", SELF), ("parallel", comm)):
        model = discretise(problem, c)
        got[name] = [(reactions(model, s.run)["punch_top"],
                      np.c_[s.run.dual.contact_jumps(s.u)[1:]].T, s.run.result.converged)
                     for s in solve_history(model, c, monitor=False)]
    scale = np.abs(got["serial"][1][0]).max()
    for (r1, j1, ok1), (r2, j2, ok2) in zip(got["serial"], got["parallel"], strict=True):
        assert ok1 and ok2
        assert np.allclose(r1, r2, rtol=0, atol=1e-4 * scale)
        assert np.allclose(j1, j2, rtol=0, atol=1e-4 * np.linalg.norm(SHEAR))
