"""Tests of the problem description (orthofric.model.problem): the TOML reader and the
refusals that need no mesh, one test per refused input, each a one-line message naming the
entry."""

import textwrap
from pathlib import Path

import pytest

from orthofric.model.problem import Body, Contact, ProblemError, Traction, read_problem

GOOD = """
[mesh]
file = "model.msh"

[[body]]
group = "slab"
E = 2.1e11
nu = 0.3
subdomains = 2

[[body]]
group = "punch"
E = 7e10
nu = 0.33
subdomains = "mesh"

[[dirichlet]]
group = "slab_bottom"

[[dirichlet]]
group = "punch_top"
value = [0.0, 0.0, -1e-4]
components = ["z"]

[[traction]]
group = "slab_side"
pressure = 1e6

[[contact]]
slave = "punch_bottom"
master = "slab_top"
law = "coulomb"
friction = [0.5, 0.1]
axis = [1.0, 1.0, 0.0]

[solver]
rtol = 1e-5
petsc = ["-qps_monitor"]

[output]
dir = "out/punch"
pictures = false
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "problem.toml"
    path.write_text(textwrap.dedent(text))
    return path


def refused(tmp_path: Path, text: str) -> str:
    with pytest.raises(ProblemError) as info:
        read_problem(write(tmp_path, text))
    message = str(info.value)
    assert "\n" not in message
    return message


def test_reads_every_entry_with_paths_relative_to_the_file(tmp_path):
    problem = read_problem(write(tmp_path, GOOD))
    assert problem.mesh == tmp_path / "model.msh"
    assert problem.output.dir == tmp_path / "out/punch" and not problem.output.pictures
    assert [b.group for b in problem.bodies] == ["slab", "punch"]
    assert problem.bodies[1].subdomains == "mesh" and problem.bodies[1].E == 7e10
    assert problem.dirichlet[0].value == (0.0, 0.0, 0.0)
    assert problem.dirichlet[0].components == ("x", "y", "z")
    assert list(problem.dirichlet[1].component_indices) == [2]
    assert problem.tractions[0].pressure == 1e6 and problem.tractions[0].value is None
    c = problem.contacts[0]
    assert (c.slave, c.master, c.friction, c.axis) == ("punch_bottom", "slab_top", (0.5, 0.1),
                                                       (1.0, 1.0, 0.0))
    assert problem.solver.rtol == 1e-5 and problem.solver.petsc == ("-qps_monitor",)
    assert problem.law == "coulomb"
    mu, lmbda = problem.bodies[0].lame
    assert mu == pytest.approx(2.1e11 / 2.6) and lmbda == pytest.approx(2.1e11 * 0.3 / 0.52)


def test_isotropic_friction_from_one_number():
    assert Contact(group=3, friction=0.3).friction == (0.3, 0.3)


def test_refuses_an_unknown_key(tmp_path):
    message = refused(tmp_path, GOOD.replace("nu = 0.3\n", "nu = 0.3\npoisson = 0.3\n"))
    assert "body[0]" in message and "unknown key 'poisson'" in message


def test_refuses_an_unknown_table(tmp_path):
    assert "unknown table 'materials'" in refused(tmp_path, GOOD + "\n[materials]\nE = 1\n")


def test_refuses_a_missing_young_modulus(tmp_path):
    message = refused(tmp_path, GOOD.replace("E = 2.1e11\n", ""))
    assert message == "body[0] (group 'slab'): E: missing (required)"


def test_refuses_a_missing_poisson_ratio(tmp_path):
    message = refused(tmp_path, GOOD.replace("nu = 0.33\n", ""))
    assert message == "body[1] (group 'punch'): nu: missing (required)"


def test_refuses_a_group_with_dirichlet_and_traction(tmp_path):
    message = refused(tmp_path, GOOD.replace('group = "slab_side"', 'group = "slab_bottom"'))
    assert message.startswith("dirichlet 'slab_bottom': group: also carries a traction")


@pytest.mark.parametrize("bad", ["nan", "inf", "-0.1"])
def test_refuses_friction_that_is_not_finite_or_negative(tmp_path, bad):
    message = refused(tmp_path, GOOD.replace("friction = [0.5, 0.1]", f"friction = [{bad}, 0.1]"))
    assert message.startswith("contact 'punch_bottom/slab_top': friction: expected")


def test_refuses_a_gap_that_is_not_finite(tmp_path):
    message = refused(tmp_path, GOOD.replace('law = "coulomb"', 'law = "coulomb"\ngap = inf'))
    assert message == "contact 'punch_bottom/slab_top': gap: expected a finite gap in m, got inf"


def test_refuses_a_load_that_is_not_finite(tmp_path):
    message = refused(tmp_path, GOOD.replace("pressure = 1e6", "pressure = nan"))
    assert message == "traction 'slab_side': pressure: expected a finite pressure in Pa, got nan"
    message = refused(tmp_path, GOOD.replace("value = [0.0, 0.0, -1e-4]", "value = [0, 0, -inf]"))
    assert message.startswith("dirichlet 'punch_top': value: expected a finite displacement")
    with pytest.raises(ProblemError, match="traction 'top': value: expected a finite traction"):
        Traction("top", value=(0.0, float("nan"), 0.0))


def test_refuses_bad_values_in_the_python_api():
    with pytest.raises(ProblemError, match="body 'b': nu: expected a Poisson ratio"):
        Body("b", E=1e9, nu=0.5)
    with pytest.raises(ProblemError, match="slip_bound: expected a positive finite slip bound"):
        Contact(group="c", law="tresca", friction=0.2)
    with pytest.raises(ProblemError, match="law: expected one of"):
        Contact(group="c", law="stick")


def test_reads_and_checks_the_precision_of_f(tmp_path):
    assert read_problem(write(tmp_path, GOOD)).solver.precision == "auto"  # the default
    mixed = GOOD.replace("rtol = 1e-5\n", "rtol = 1e-5\nprecision = \"mixed\"\n")
    assert read_problem(write(tmp_path, mixed)).solver.precision == "mixed"
    message = refused(tmp_path, mixed.replace('"mixed"', '"single"'))
    assert message == "solver: precision: expected one of ['auto', 'double', 'mixed'], got 'single'"


def test_refuses_a_file_that_is_not_toml(tmp_path):
    assert "not valid TOML" in refused(tmp_path, "[mesh\nfile = 1\n")


HISTORY = GOOD.replace('components = ["z"]', '''components = ["z"]
curve = [[0.0, 0.0], [1.0, 1.0]]

[[dirichlet]]
group = "punch_top"
value = [2e-5, 0.0, 0.0]
components = ["x", "y"]
curve = [[0, 0], [1, 0], [3, 1]]''').replace("pressure = 1e6",
                                             "pressure = 1e6\ncurve = [[0, 1], [2, 0]]") + """
[steps]
times = [0.5, 1.0, 2.0, 3.0]
"""


def test_reads_a_load_history(tmp_path):
    """Curves on two entries of one group (disjoint components) and on a traction; the
    factors piecewise linear between the points and constant beyond them."""
    problem = read_problem(write(tmp_path, HISTORY))
    assert problem.steps.times == (0.5, 1.0, 2.0, 3.0)
    press, shear = problem.dirichlet[1:]
    assert press.group == shear.group == "punch_top"
    assert shear.curve == ((0.0, 0.0), (1.0, 0.0), (3.0, 1.0))
    assert [press.factor(t) for t in (0.5, 1.0, 2.0, 5.0)] == [0.5, 1.0, 1.0, 1.0]
    assert [shear.factor(t) for t in (0.5, 1.0, 2.0, 3.0)] == [0.0, 0.0, 0.5, 1.0]
    assert [problem.tractions[0].factor(t) for t in (0.0, 1.0, 3.0)] == [1.0, 0.5, 0.0]
    assert problem.dirichlet[0].factor(2.0) == 1.0  # no curve: the value at every step
    assert read_problem(write(tmp_path, GOOD)).steps is None


@pytest.mark.parametrize(("curve", "expected"), [
    ("[[0, 0]]", "expected a load curve [[t0, a0], [t1, a1], ...] of at least two"),
    ("[[0, 0], [1]]", "expected a load curve [[t0, a0], [t1, a1], ...] of at least two"),
    ("[[0, 0], [0, 1]]", "expected strictly increasing times, got [0.0, 0.0]"),
    ("[[1, 0], [0.5, 1]]", "expected strictly increasing times, got [1.0, 0.5]"),
    ("[[0, 0], [1, nan]]", "expected finite factors in a load curve"),
    ("[[0, 0], [inf, 1]]", "expected finite times in a load curve"),
    ("3.0", "expected a load curve"),
])
def test_refuses_a_bad_curve_by_name(tmp_path, curve, expected):
    message = refused(tmp_path, HISTORY.replace("curve = [[0, 0], [1, 0], [3, 1]]",
                                                f"curve = {curve}"))
    assert message.startswith("dirichlet 'punch_top': curve: ") and expected in message


@pytest.mark.parametrize(("times", "expected"), [
    ("[1.0, 0.5]", "steps: times: expected strictly increasing times, got [1.0, 0.5]"),
    ("[1.0, 1.0]", "steps: times: expected strictly increasing times, got [1.0, 1.0]"),
    ("[]", "steps: times: expected a list of at least one time, got []"),
    ("[0.5, nan]", "steps: times: expected finite times, got nan"),
])
def test_refuses_bad_step_times(tmp_path, times, expected):
    assert refused(tmp_path, HISTORY.replace("times = [0.5, 1.0, 2.0, 3.0]",
                                             f"times = {times}")) == expected


def test_refuses_a_curve_without_steps_and_overlapping_components(tmp_path):
    message = refused(tmp_path, HISTORY.replace("[steps]\ntimes = [0.5, 1.0, 2.0, 3.0]\n", ""))
    assert message.startswith("dirichlet 'punch_top': curve: given without [steps]; expected "
                              "[steps] times")
    message = refused(tmp_path, HISTORY.replace('components = ["x", "y"]',
                                                'components = ["x", "z"]'))
    assert message == ("dirichlet 'punch_top': group: given more than once on component(s) "
                       "['z']; expected disjoint components for entries on one group")
    assert "unknown key 'time'" in refused(tmp_path, HISTORY.replace("times =", "time ="))
