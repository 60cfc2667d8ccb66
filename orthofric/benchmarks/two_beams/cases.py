"""The two-beam benchmark as data: load configurations and friction cases.

A configuration says which end faces are clamped, which faces carry which traction, and the
material (E, ν). A friction case says the coefficients F1, F2 and the orthotropy axes t1, t2.
Adding a configuration or a case is adding an entry to a dictionary, never new code.

Faces are named by body (1 = lower Ω¹ = [0,2]x[0,1]x[0,1], 2 = upper Ω² = [0,2]x[0,1]x[1,2])
and by side: ``"x0"`` is the face x = x_min of that body, ``"x1"`` is x = x_max, and so on.
See ``docs/DESIGN.md`` §1 for why A is the default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from orthofric.friction.law import FrictionLaw

FACE_NAMES: tuple[str, ...] = ("x0", "x1", "y0", "y1", "z0", "z1")
"""Sides of a body box: axis letter and 0 (min) or 1 (max)."""


BODY_BOXES: dict[int, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    1: ((0.0, 0.0, 0.0), (2.0, 1.0, 1.0)),
    2: ((0.0, 0.0, 1.0), (2.0, 1.0, 2.0)),
}
"""Lower and upper corner of each body (metres)."""


CONTACT_FACES: tuple[tuple[int, str], tuple[int, str]] = ((1, "z1"), (2, "z0"))
"""The contact interface Γc as seen from Ω¹ (master, normal ν outward) and from Ω²."""


CONTACT_NORMAL: tuple[float, float, float] = (0.0, 0.0, 1.0)
"""ν on Γc: Ω¹'s outward normal on its face z = 1 (the friction axes lie in the plane z = 1)."""


def _check_face(body: int, face: str, what: str) -> None:
    if body not in BODY_BOXES:
        raise ValueError(f"{what}: body must be one of {sorted(BODY_BOXES)}, got {body!r}")
    if face not in FACE_NAMES:
        raise ValueError(f"{what}: face must be one of {FACE_NAMES}, got {face!r}")
    if (body, face) in CONTACT_FACES:
        raise ValueError(f"{what}: ({body}, {face!r}) is the contact face, not a boundary face")


@dataclass(frozen=True)
class FaceTraction:
    """A uniform surface traction p * direction (Pa) on one face of one body."""

    body: int
    face: str
    direction: tuple[float, float, float]
    p: float

    def __post_init__(self) -> None:
        _check_face(self.body, self.face, "FaceTraction")
        if not math.isfinite(self.p):
            raise ValueError(f"FaceTraction.p must be a finite number of Pa, got {self.p!r}")
        d = np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0.0:
            raise ValueError(
                f"FaceTraction.direction must be a finite non-zero 3-vector, got {self.direction!r}"
            )

    @property
    def vector(self) -> np.ndarray:
        """The traction vector p * direction / |direction| (Pa)."""
        d = np.asarray(self.direction, dtype=float)
        return self.p * d / np.linalg.norm(d)


@dataclass(frozen=True)
class Configuration:
    """Boundary conditions, load and material of the two-beam problem.

    Attributes:
        name: short label ("A", "B", ...).
        clamped: (body, face) pairs where u = 0 (all components).
        tractions: surface loads; faces not listed are traction free.
        young: Young's modulus E (Pa).
        poisson: Poisson's ratio ν, in (-1, 0.5).
    """

    name: str
    clamped: tuple[tuple[int, str], ...]
    tractions: tuple[FaceTraction, ...]
    young: float = 2.1e11
    poisson: float = 0.3
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.young) and self.young > 0.0):
            raise ValueError(f"Configuration.young (E) must be a positive finite Pa value, "
                             f"got {self.young!r}")
        if not (math.isfinite(self.poisson) and -1.0 < self.poisson < 0.5):
            raise ValueError(f"Configuration.poisson (ν) must lie in (-1, 0.5), "
                             f"got {self.poisson!r}")
        for body, face in self.clamped:
            _check_face(body, face, "Configuration.clamped")
        for body in BODY_BOXES:
            if not any(b == body for b, _ in self.clamped):
                raise ValueError(f"Configuration.clamped must clamp every body (TFETI needs "
                                 f"Γu ≠ ∅ on each); body {body} is not clamped")

    def with_load(self, p: float) -> Configuration:
        """The same configuration with every traction magnitude set to p (Pa)."""
        return replace(self, tractions=tuple(replace(t, p=p) for t in self.tractions))

    def with_material(self, young: float, poisson: float) -> Configuration:
        """The same configuration with another E (Pa) and ν."""
        return replace(self, young=young, poisson=poisson)

    @property
    def lame(self) -> tuple[float, float]:
        """Lamé parameters (μ, λ) in Pa."""
        e, nu = self.young, self.poisson
        return e / (2.0 * (1.0 + nu)), e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))


DEFAULT_P = 1.0e6
"""Default traction magnitude (Pa); the solution scales linearly with it (zero gap)."""


_TOP_LOAD = (FaceTraction(body=2, face="z1", direction=(0.0, 0.0, -1.0), p=DEFAULT_P),)


CONFIGURATIONS: dict[str, Configuration] = {
    "A": Configuration(
        name="A",
        clamped=((1, "x0"), (2, "x0")),
        tractions=_TOP_LOAD,
        description="both bodies clamped at x = 0, traction (0, 0, -p) on z = 2",
    ),
    "B": Configuration(
        name="B",
        clamped=((1, "x0"), (2, "x1")),
        tractions=_TOP_LOAD,
        description="Ω¹ clamped at x = 0, Ω² at x = 2, traction (0, 0, -p) on z = 2",
    ),
}


DEFAULT_CONFIGURATION = "A"


def get_configuration(name: str = DEFAULT_CONFIGURATION, p: float | None = None) -> Configuration:
    """Look up a configuration by name, optionally with another load magnitude p (Pa)."""
    if name not in CONFIGURATIONS:
        raise ValueError(f"configuration must be one of {sorted(CONFIGURATIONS)}, got {name!r}")
    config = CONFIGURATIONS[name]
    return config if p is None else config.with_load(p)


_S = math.sqrt(2.0) / 2.0


FRICTION_CASES: dict[str, FrictionLaw] = {law.name: law for law in (
    FrictionLaw("a", 0.0, 0.0, description="frictionless (Example 1)"),
    FrictionLaw("b", 0.3, 0.3, description="isotropic (Example 2)"),
    FrictionLaw("c", 0.5, 0.1, description="orthotropic, axes x, y (Example 3)"),
    FrictionLaw("d", 0.5, 0.1, t1=(_S, -_S, 0.0), t2=(_S, _S, 0.0),
                description="orthotropic, milled axes (Example 4)"),
)}
"""The friction cases of the paper's Examples 1-4, by name; their axes lie in the contact
plane (CONTACT_NORMAL)."""
for _law in FRICTION_CASES.values():
    _law.check_plane(np.array(CONTACT_NORMAL))


def get_friction_case(name: str) -> FrictionLaw:
    """Look up a friction case (a, b, c, d) by name."""
    if name not in FRICTION_CASES:
        raise ValueError(f"friction case must be one of {sorted(FRICTION_CASES)}, got {name!r}")
    return FRICTION_CASES[name]

STRUCTURED_LEVELS = tuple(range(1, 9))
"""Decomposition levels k of the structured mesh: the paper's Table 1 (1-4) and up to level 8
(8.18M primal dofs, 2,048 subdomains)."""


CELLS_PER_EDGE = 10
"""Hexahedra per subdomain edge in the structured mesh (H/h = 10)."""


def check_level(level: int, structured: bool) -> None:
    """Refuse a level that is no integer >= 1 (or, structured, not in ``STRUCTURED_LEVELS``)."""
    if not isinstance(level, int | np.integer) or isinstance(level, bool):
        raise ValueError(f"level must be an integer, got {level!r}")
    if structured and level not in STRUCTURED_LEVELS:
        raise ValueError(f"level k must be one of {STRUCTURED_LEVELS} for the structured "
                         f"hexahedral mesh, got {level}")
    if level < 1:
        raise ValueError(f"level k must be >= 1, got {level}")
