"""A contact problem as plain data, and its TOML form.

The dataclasses check what can be checked without the mesh (finite numbers, known laws and
components, E and ν in range) when they are made; ``read_problem`` also refuses unknown keys
and missing entries. Every refusal is a :class:`ProblemError` whose message is one line naming
the entry and what was expected. Groups are physical groups of the gmsh model, by name or by
number; they are checked against the mesh in :mod:`orthofric.model.discretise`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

LAWS = ("frictionless", "tresca", "coulomb")
COMPONENTS = ("x", "y", "z")
CONSTRAINTS = ("ellipse", "circle")
VARIANTS = ("exact", "inexact")
STOPPING = ("error", "paper")
"""What solver.rtol means (orthofric.friction.contact_qp.tolerances; kept here so that reading a
problem
file imports no PETSc)."""
DIRICHLET = ("K", "B")
"""Where the Dirichlet conditions go (solver.dirichlet): "K", the default, eliminated from the
stiffness of the subdomains they touch (their kernel shrinks, and with it the coarse space;
the dual keeps only gluing and contact rows), or "B", rows of B as in TFETI (the paper: every
subdomain floats; a volume of fixed dofs, as in a plane-strain slice, then makes the dual as
ill-conditioned as K: studies/benchmark_dirichlet.py)."""
KPLUS = ("auto", "dense", "sparse", "schur")
"""How F applies K⁺ per group of subdomains (solver.kplus: orthofric.feti.kplus.KPLUS_METHODS,
kept here for the same reason)."""
PRECISIONS = ("auto", "double", "mixed")
"""How F applies its dense blocks S (solver.precision: orthofric.feti.precision.PRECISIONS but
the experiment "single", kept here for the same reason): "auto" (the default) mixed where the
cost model says the S products dominate F and take long enough (``precision.auto_precision``:
the two beams from level 3), double elsewhere (the examples, the refined punch); "double"
float64; "mixed" float32 S for SMALSE-M's search directions, the gradient at the iterate and
the stopping test by the float64 F (the tolerance means what it means in double precision)."""


class ProblemError(ValueError):
    """A refused problem description (one line: the entry and what was expected)."""


Group = str | int
"""A physical group: its name, or its number (the gmsh physical tag)."""


def _group(value: Any, where: str) -> Group:
    if isinstance(value, bool) or not isinstance(value, str | int) or value == "":
        raise ProblemError(f"{where}: expected a physical group name or number, got {value!r}")
    return value


def _finite(value: Any, where: str, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ProblemError(f"{where}: expected {what}, got {value!r}")
    return float(value)


def _vector(value: Any, where: str, what: str, n: int = 3) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise ProblemError(f"{where}: expected {what} ({n} numbers), got {value!r}")
    return tuple(_finite(v, where, what) for v in value)


def _curve(value: Any, where: str) -> tuple[tuple[float, float], ...] | None:
    """A load curve [[t0, a0], [t1, a1], ...]: at least two points, finite, times strictly
    increasing (None: no curve)."""
    if value is None:
        return None
    what = "a load curve [[t0, a0], [t1, a1], ...] of at least two [time, factor] points"
    if (not isinstance(value, list | tuple) or len(value) < 2
            or not all(isinstance(p, list | tuple) and len(p) == 2 for p in value)):
        raise ProblemError(f"{where}: expected {what}, got {value!r}")
    points = tuple((_finite(t, where, f"finite times in {what}"),
                    _finite(a, where, f"finite factors in {what}")) for t, a in value)
    times = [t for t, _ in points]
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise ProblemError(f"{where}: expected strictly increasing times, got {times}")
    return points


def curve_factor(curve: tuple[tuple[float, float], ...] | None, time: float | None) -> float:
    """The factor of a load curve at ``time``: piecewise linear between its points, constant
    beyond its ends; 1 without a curve or without a time (a problem without [steps])."""
    if curve is None or time is None:
        return 1.0
    t, a = np.array(curve).T
    return float(np.interp(time, t, a))


@dataclass(frozen=True)
class Body:
    """A body: a physical volume with its material and its TFETI subdomains.

    Attributes:
        group: the physical volume.
        E: Young's modulus (Pa), positive.
        nu: Poisson's ratio, in (-1, 0.5).
        subdomains: number of subdomains (graph partitioner), "mesh" (one per geometric
            volume of the group in the file), or [nx, ny, nz]: the body's bounding box cut
            into nx x ny x nz equal boxes, each cell to the box of its centroid (on a
            structured mesh the boxes are translates of each other, which share one K⁺).
    """

    group: Group
    E: float
    nu: float
    subdomains: int | str | tuple[int, int, int] = 1

    def __post_init__(self) -> None:
        where = f"body {self.group!r}"
        _group(self.group, f"{where}: group")
        if not (_finite(self.E, f"{where}: E", "a positive Young's modulus in Pa") > 0):
            raise ProblemError(f"{where}: E: expected a positive Young's modulus in Pa, "
                               f"got {self.E!r}")
        if not -1.0 < _finite(self.nu, f"{where}: nu", "a Poisson ratio in (-1, 0.5)") < 0.5:
            raise ProblemError(f"{where}: nu: expected a Poisson ratio in (-1, 0.5), "
                               f"got {self.nu!r}")
        s = self.subdomains
        if isinstance(s, (list, tuple)):
            if len(s) != 3 or any(isinstance(n, bool) or not isinstance(n, int) or n < 1
                                  for n in s):
                raise ProblemError(f"{where}: subdomains: expected [nx, ny, nz], three "
                                   f"positive integers (boxes along x, y, z), got {s!r}")
            object.__setattr__(self, "subdomains", tuple(s))
        elif s != "mesh" and (isinstance(s, bool) or not isinstance(s, int) or s < 1):
            raise ProblemError(f"{where}: subdomains: expected a positive integer, \"mesh\" "
                               f"or [nx, ny, nz], got {s!r}")

    @property
    def lame(self) -> tuple[float, float]:
        """Lamé parameters (μ, λ) in Pa."""
        e, nu = self.E, self.nu
        return e / (2.0 * (1.0 + nu)), e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))


@dataclass(frozen=True)
class Dirichlet:
    """A prescribed displacement (m) on a physical surface, on some or all components;
    ``curve``: a load curve (``curve_factor``) on ``value`` over the pseudo-time of [steps]."""

    group: Group
    value: tuple[float, float, float] = (0.0, 0.0, 0.0)
    components: tuple[str, ...] = COMPONENTS
    curve: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self) -> None:
        where = f"dirichlet {self.group!r}"
        _group(self.group, f"{where}: group")
        object.__setattr__(self, "value", _vector(self.value, f"{where}: value",
                                                  "a finite displacement in m"))
        comps = self.components
        if (not isinstance(comps, list | tuple) or not comps
                or any(c not in COMPONENTS for c in comps) or len(set(comps)) != len(comps)):
            raise ProblemError(f"{where}: components: expected distinct names from "
                               f"{list(COMPONENTS)}, got {comps!r}")
        object.__setattr__(self, "components", tuple(comps))
        object.__setattr__(self, "curve", _curve(self.curve, f"{where}: curve"))

    def factor(self, time: float | None) -> float:
        """The factor on ``value`` at a time of [steps] (``curve_factor``)."""
        return curve_factor(self.curve, time)

    @property
    def component_indices(self) -> np.ndarray:
        """Indices 0..2 of the prescribed components."""
        return np.array([COMPONENTS.index(c) for c in self.components], dtype=np.int64)


@dataclass(frozen=True)
class Traction:
    """A surface load on a physical surface: a traction vector (Pa) or a pressure (Pa) along
    the inward normal (exactly one of the two); ``curve``: a load curve (``curve_factor``) on
    it over the pseudo-time of [steps]."""

    group: Group
    value: tuple[float, float, float] | None = None
    pressure: float | None = None
    curve: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self) -> None:
        where = f"traction {self.group!r}"
        _group(self.group, f"{where}: group")
        if (self.value is None) == (self.pressure is None):
            raise ProblemError(f"{where}: expected exactly one of value (a traction vector in "
                               f"Pa) or pressure (Pa)")
        if self.value is not None:
            object.__setattr__(self, "value", _vector(self.value, f"{where}: value",
                                                      "a finite traction in Pa"))
        else:
            object.__setattr__(self, "pressure", _finite(self.pressure, f"{where}: pressure",
                                                         "a finite pressure in Pa"))
        object.__setattr__(self, "curve", _curve(self.curve, f"{where}: curve"))

    def factor(self, time: float | None) -> float:
        """The factor on the load at a time of [steps] (``curve_factor``)."""
        return curve_factor(self.curve, time)


@dataclass(frozen=True)
class Contact:
    """A contact interface: one surface shared by two bodies (``group``), or ``slave`` and
    ``master`` surfaces whose nodes coincide or face each other along the master normal.

    Attributes:
        law: "frictionless", "tresca" or "coulomb".
        friction: (F1, F2), F1 along ``axis`` projected onto the tangent plane; one number is
            isotropic.
        axis: direction of F1.
        slip_bound: Tresca slip bound g (Pa).
        gap: an initial normal gap (m) added to the geometric one.
    """

    group: Group | None = None
    slave: Group | None = None
    master: Group | None = None
    law: str = "coulomb"
    friction: tuple[float, float] | float = 0.0
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    slip_bound: float | None = None
    gap: float = 0.0

    def __post_init__(self) -> None:
        name = self.group if self.group is not None else f"{self.slave}/{self.master}"
        where = f"contact {name!r}"
        if self.group is not None:
            _group(self.group, f"{where}: group")
            if self.slave is not None or self.master is not None:
                raise ProblemError(f"{where}: expected either group or slave and master, "
                                   f"not both")
        elif self.slave is None or self.master is None:
            raise ProblemError(f"{where}: expected group, or both slave and master")
        else:
            _group(self.slave, f"{where}: slave")
            _group(self.master, f"{where}: master")
        if self.law not in LAWS:
            raise ProblemError(f"{where}: law: expected one of {list(LAWS)}, got {self.law!r}")
        f = self.friction
        f = (f, f) if isinstance(f, int | float) and not isinstance(f, bool) else f
        f = _vector(f, f"{where}: friction", "finite coefficients F1, F2 >= 0", 2)
        if min(f) < 0:
            raise ProblemError(f"{where}: friction: expected coefficients >= 0, got {f!r}")
        if self.law == "frictionless":
            if max(f) > 0:
                raise ProblemError(f"{where}: friction: expected none for law "
                                   f"\"frictionless\", got {self.friction!r}")
        elif min(f) == 0:
            raise ProblemError(f"{where}: friction: expected positive coefficients for law "
                               f"{self.law!r}, got {self.friction!r}")
        object.__setattr__(self, "friction", f)
        axis = _vector(self.axis, f"{where}: axis", "a finite direction")
        if np.linalg.norm(axis) == 0:
            raise ProblemError(f"{where}: axis: expected a non-zero direction, got {axis!r}")
        object.__setattr__(self, "axis", axis)
        if self.law == "tresca":
            g = self.slip_bound
            if g is None or _finite(g, f"{where}: slip_bound", "a slip bound in Pa") <= 0:
                raise ProblemError(f"{where}: slip_bound: expected a positive finite slip "
                                   f"bound in Pa for law \"tresca\", got {g!r}")
        elif self.slip_bound is not None:
            raise ProblemError(f"{where}: slip_bound: only for law \"tresca\", got law "
                               f"{self.law!r}")
        object.__setattr__(self, "gap", _finite(self.gap, f"{where}: gap", "a finite gap in m"))

    @property
    def groups(self) -> tuple[Group, ...]:
        """The surfaces named by this contact."""
        return (self.group,) if self.group is not None else (self.slave, self.master)


@dataclass(frozen=True)
class SolverSettings:
    """The options of studies/two_beams.py: constraints, Coulomb variant, tolerance and what
    it means (``stopping``: "error", rtol is the target relative error in u; "paper"), how F
    applies K⁺ (``kplus``: "auto", the cost model per group; "dense" S; "sparse" solves;
    "schur" the sparse factor and S on the Γ dofs B touches), where
    the Dirichlet conditions go (``dirichlet``: "K" eliminated from the subdomains' stiffness,
    "B" rows of B as in TFETI; see ``DIRICHLET``), in which precision F applies its dense
    blocks (``precision``: "auto", "double" or "mixed"; see ``PRECISIONS``) and PETSc options
    (e.g. ["-qps_monitor"])."""

    constraints: str = "ellipse"
    variant: str = "exact"
    rtol: float = 1e-4
    stopping: str = "error"
    kplus: str = "auto"
    dirichlet: str = "K"
    petsc: tuple[str, ...] = ()
    precision: str = "auto"

    def __post_init__(self) -> None:
        if self.constraints not in CONSTRAINTS:
            raise ProblemError(f"solver: constraints: expected one of {list(CONSTRAINTS)}, "
                               f"got {self.constraints!r}")
        if self.variant not in VARIANTS:
            raise ProblemError(f"solver: variant: expected one of {list(VARIANTS)}, "
                               f"got {self.variant!r}")
        if not 0 < _finite(self.rtol, "solver: rtol", "a tolerance in (0, 1)") < 1:
            raise ProblemError(f"solver: rtol: expected a tolerance in (0, 1), got {self.rtol!r}")
        if self.stopping not in STOPPING:
            raise ProblemError(f"solver: stopping: expected one of {list(STOPPING)}, "
                               f"got {self.stopping!r}")
        if self.dirichlet not in DIRICHLET:
            raise ProblemError(f"solver: dirichlet: expected one of {list(DIRICHLET)}, "
                               f"got {self.dirichlet!r}")
        if self.kplus not in KPLUS:
            raise ProblemError(f"solver: kplus: expected one of {list(KPLUS)}, "
                               f"got {self.kplus!r}")
        if self.precision not in PRECISIONS:
            raise ProblemError(f"solver: precision: expected one of {list(PRECISIONS)}, "
                               f"got {self.precision!r}")
        if not isinstance(self.petsc, list | tuple) or not all(
                isinstance(p, str) for p in self.petsc):
            raise ProblemError(f"solver: petsc: expected a list of strings, got {self.petsc!r}")
        object.__setattr__(self, "petsc", tuple(self.petsc))


@dataclass(frozen=True)
class OutputSettings:
    """Where the results go and whether PNG pictures are drawn."""

    dir: Path = Path("output/problem")
    pictures: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.dir, str | Path) or str(self.dir) == "":
            raise ProblemError(f"output: dir: expected a folder name, got {self.dir!r}")
        object.__setattr__(self, "dir", Path(self.dir))
        if not isinstance(self.pictures, bool):
            raise ProblemError(f"output: pictures: expected true or false, "
                               f"got {self.pictures!r}")


@dataclass(frozen=True)
class Steps:
    """A load history: the pseudo-times at which the problem is solved, one load step each
    (the loads at each time from their curves; friction acts on the slip since the step
    before)."""

    times: tuple[float, ...]

    def __post_init__(self) -> None:
        t = self.times
        if not isinstance(t, list | tuple) or not t:
            raise ProblemError(f"steps: times: expected a list of at least one time, got {t!r}")
        t = tuple(_finite(x, "steps: times", "finite times") for x in t)
        if any(b <= a for a, b in zip(t, t[1:], strict=False)):
            raise ProblemError(f"steps: times: expected strictly increasing times, got "
                               f"{list(t)}")
        object.__setattr__(self, "times", t)


@dataclass(frozen=True)
class Problem:
    """A contact problem: the mesh file, bodies, boundary conditions, contacts and settings."""

    mesh: Path
    bodies: tuple[Body, ...]
    dirichlet: tuple[Dirichlet, ...] = ()
    tractions: tuple[Traction, ...] = ()
    contacts: tuple[Contact, ...] = ()
    solver: SolverSettings = field(default_factory=SolverSettings)
    output: OutputSettings = field(default_factory=OutputSettings)
    name: str = "problem"
    steps: Steps | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "mesh", Path(self.mesh))
        if self.mesh.suffix not in (".msh", ".geo"):
            raise ProblemError(f"mesh: file: expected a gmsh .msh or .geo file, got "
                               f"{str(self.mesh)!r}")
        if not self.bodies:
            raise ProblemError("body: expected at least one [[body]]")
        for what, items in (("body", self.bodies), ("traction", self.tractions)):
            seen = [x.group for x in items]
            for g in seen:
                if seen.count(g) > 1:
                    raise ProblemError(f"{what} {g!r}: group: given more than once; expected "
                                       f"one entry per group" + (" (sum the loads into one)"
                                                                 if what == "traction" else ""))
        for i, d in enumerate(self.dirichlet):  # one group: disjoint components only
            for e in self.dirichlet[:i]:
                both = [c for c in d.components if c in e.components]
                if e.group == d.group and both:
                    raise ProblemError(f"dirichlet {d.group!r}: group: given more than once "
                                       f"on component(s) {both}; expected disjoint components "
                                       f"for entries on one group")
        both = {d.group for d in self.dirichlet} & {t.group for t in self.tractions}
        if both:
            g = sorted(both, key=str)[0]
            raise ProblemError(f"dirichlet {g!r}: group: also carries a traction; expected a "
                               f"surface with either a prescribed displacement or a load")
        if self.steps is not None and not isinstance(self.steps, Steps):
            raise ProblemError(f"steps: expected a [steps] table, got {self.steps!r}")
        if self.steps is None:
            for what, items in (("dirichlet", self.dirichlet), ("traction", self.tractions)):
                for x in items:
                    if x.curve is not None:
                        raise ProblemError(f"{what} {x.group!r}: curve: given without [steps]; "
                                           f"expected [steps] times = [...] at which to solve "
                                           f"(or no curve)")
        laws = {c.law for c in self.contacts}
        if len(laws) > 1:
            raise ProblemError(f"contact: law: expected the same on every contact (one "
                               f"friction law per problem; the coefficients may differ), got "
                               f"{sorted(laws)}")

    @property
    def law(self) -> str:
        """The contact law ("frictionless" without contacts)."""
        return self.contacts[0].law if self.contacts else "frictionless"


# ---- TOML -----------------------------------------------------------------------------------
_TABLES = {
    "mesh": ("file",),
    "body": ("group", "E", "nu", "subdomains"),
    "dirichlet": ("group", "value", "components", "curve"),
    "traction": ("group", "value", "pressure", "curve"),
    "contact": ("group", "slave", "master", "law", "friction", "axis", "slip_bound", "gap"),
    "solver": ("constraints", "variant", "rtol", "stopping", "kplus", "dirichlet", "petsc",
               "precision"),
    "output": ("dir", "pictures"),
    "steps": ("times",),
}
_ARRAYS = ("body", "dirichlet", "traction", "contact")
_REQUIRED = {"mesh": ("file",), "body": ("group", "E", "nu"), "dirichlet": ("group",),
             "traction": ("group",), "steps": ("times",)}


def _entries(data: dict, table: str) -> list[dict]:
    raw = data.get(table, [] if table in _ARRAYS else {})
    if table in _ARRAYS:
        if not isinstance(raw, list) or not all(isinstance(x, dict) for x in raw):
            raise ProblemError(f"{table}: expected an array of tables [[{table}]]")
    elif not isinstance(raw, dict):
        raise ProblemError(f"{table}: expected a table [{table}]")
    items = raw if table in _ARRAYS else [raw]
    for i, item in enumerate(items):
        where = f"{table}[{i}]" if table in _ARRAYS else table
        for key in item:
            if key not in _TABLES[table]:
                raise ProblemError(f"{where}: unknown key {key!r}; expected one of "
                                   f"{list(_TABLES[table])}")
        for key in _REQUIRED.get(table, ()):
            if key not in item:
                label = f"{where} (group {item['group']!r})" if "group" in item else where
                raise ProblemError(f"{label}: {key}: missing (required)")
    return items


def problem_from_dict(data: dict, base: Path | str = ".", name: str = "problem") -> Problem:
    """A Problem from the parsed TOML data; relative paths are taken relative to ``base``."""
    base = Path(base)
    for key in data:
        if key not in _TABLES:
            raise ProblemError(f"unknown table {key!r}; expected one of {list(_TABLES)}")
    if "mesh" not in data:
        raise ProblemError("mesh: missing table [mesh] with file = \"model.msh\"")
    mesh = _entries(data, "mesh")[0]
    if not isinstance(mesh["file"], str):
        raise ProblemError(f"mesh: file: expected a path, got {mesh['file']!r}")
    output = dict(_entries(data, "output")[0])
    if "dir" in output:
        if not isinstance(output["dir"], str):
            raise ProblemError(f"output: dir: expected a folder name, got {output['dir']!r}")
        output["dir"] = base / output["dir"]
    else:
        output["dir"] = base / "output" / name
    return Problem(
        mesh=base / mesh["file"],
        bodies=tuple(Body(**b) for b in _entries(data, "body")),
        dirichlet=tuple(Dirichlet(**d) for d in _entries(data, "dirichlet")),
        tractions=tuple(Traction(**t) for t in _entries(data, "traction")),
        contacts=tuple(Contact(**c) for c in _entries(data, "contact")),
        solver=SolverSettings(**_entries(data, "solver")[0]),
        output=OutputSettings(**output),
        name=name,
        steps=Steps(**_entries(data, "steps")[0]) if "steps" in data else None,
    )


def read_problem(path: Path | str) -> Problem:
    """Read and check a problem file (TOML). Paths in it are relative to the file."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ProblemError(f"{path}: cannot read the problem file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"{path}: not valid TOML ({exc})") from None
    return problem_from_dict(data, path.resolve().parent, path.stem if path.stem != "problem"
                             else path.resolve().parent.name)
