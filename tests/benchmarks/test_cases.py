"""The two-beam benchmark data (orthofric.benchmarks.two_beams.cases): the configurations and
friction cases are data, and bad ones are refused naming the entry."""

import numpy as np
import pytest

from orthofric.benchmarks.two_beams.cases import (
    CONFIGURATIONS,
    FRICTION_CASES,
    Configuration,
    FaceTraction,
    get_configuration,
    get_friction_case,
)
from orthofric.fem.contact import check_axes
from orthofric.friction.law import FrictionLaw


def test_configurations_are_data():
    a = get_configuration()
    assert a.name == "A" and a.young == 2.1e11 and a.poisson == 0.3
    assert set(CONFIGURATIONS) >= {"A", "B"}
    assert get_configuration("B", p=2.0).tractions[0].p == 2.0
    mu, lmbda = a.lame
    assert mu == pytest.approx(2.1e11 / 2.6) and lmbda == pytest.approx(2.1e11 * 0.3 / 0.52)
    # a new configuration is a new entry, no code
    c = Configuration("C", clamped=((1, "x0"), (2, "x0"), (2, "x1")),
                      tractions=(FaceTraction(1, "y0", (0.0, 1.0, 0.0), 5.0),))
    assert c.tractions[0].vector.tolist() == [0.0, 5.0, 0.0]


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(young=-1.0), "young"), (dict(young=0.0), "young"), (dict(poisson=0.5), "poisson"),
    (dict(poisson=-1.0), "poisson"), (dict(poisson=float("nan")), "poisson"),
    (dict(clamped=((1, "x0"),)), "body 2"), (dict(clamped=((1, "z1"), (2, "x0"))), "contact"),
    (dict(clamped=((1, "w0"), (2, "x0"))), "face"), (dict(clamped=((3, "x0"),)), "body"),
])
def test_bad_configuration(kwargs, match):
    base = dict(name="X", clamped=((1, "x0"), (2, "x0")), tractions=())
    with pytest.raises(ValueError, match=match):
        Configuration(**(base | kwargs))


@pytest.mark.parametrize("p", [float("inf"), float("nan")])
def test_bad_load(p):
    with pytest.raises(ValueError, match="p must be a finite"):
        get_configuration("A", p=p)
    with pytest.raises(ValueError, match="direction"):
        FaceTraction(2, "z1", (0.0, 0.0, 0.0), 1.0)


def test_friction_cases_and_axes():
    assert set(FRICTION_CASES) == {"a", "b", "c", "d"}
    assert get_friction_case("a").frictionless and get_friction_case("b").isotropic
    d = get_friction_case("d")
    assert np.dot(d.t1, d.t2) == pytest.approx(0.0, abs=1e-15)
    nu = np.array([0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="unit length"):
        check_axes(nu, np.array([2.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match="orthogonal"):
        s = np.sqrt(0.5)
        check_axes(nu, np.array([1.0, 0.0, 0.0]), np.array([s, s, 0.0]))
    with pytest.raises(ValueError, match="contact plane"):
        check_axes(nu, np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match="contact plane"):
        FrictionLaw("x", 0.5, 0.1, t1=(0.0, 0.0, 1.0), t2=(0.0, 1.0, 0.0)).check_plane(nu)
    with pytest.raises(ValueError, match="f1"):
        FrictionLaw("x", -0.5, 0.1)
    with pytest.raises(ValueError, match="friction case"):
        get_friction_case("e")
