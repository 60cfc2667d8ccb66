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

FACE_NAMES: tuple[str, ...] = ("x0", "x1", "y0", "y1", "z0", "z1")
"""Sides of a body box: axis letter and 0 (min) or 1 (max)."""

BODY_BOXES: dict[int, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    1: ((0.0, 0.0, 0.0), (2.0, 1.0, 1.0)),
    2: ((0.0, 0.0, 1.0), (2.0, 1.0, 2.0)),
}
"""Lower and upper corner of each body (metres)."""

CONTACT_FACES: tuple[tuple[int, str], tuple[int, str]] = ((1, "z1"), (2, "z0"))
"""The contact interface Γc as seen from Ω¹ (master, normal ν outward) and from Ω²."""


def _check_face(body: int, face: str, what: str) -> None:
    if body not in BODY_BOXES:
        raise ValueError(f"{what}: body must be one of {sorted(BODY_BOXES)}, got {body!r}")
    if face not in FACE_NAMES:
        raise ValueError(f"{what}: face must be one of {FACE_NAMES}, got {face!r}")
    if (body, face) in CONTACT_FACES:
        raise ValueError(f"{what}: ({body}, {face!r}) is the contact face, not a boundary face")


@dataclass(frozen=True)
class Traction:
    """A uniform surface traction p * direction (Pa) on one face of one body."""

    body: int
    face: str
    direction: tuple[float, float, float]
    p: float

    def __post_init__(self) -> None:
        _check_face(self.body, self.face, "Traction")
        if not math.isfinite(self.p):
            raise ValueError(f"Traction.p must be a finite number of Pa, got {self.p!r}")
        d = np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0.0:
            raise ValueError(
                f"Traction.direction must be a finite non-zero 3-vector, got {self.direction!r}"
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
    tractions: tuple[Traction, ...]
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

_TOP_LOAD = (Traction(body=2, face="z1", direction=(0.0, 0.0, -1.0), p=DEFAULT_P),)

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


def check_axes(normal: np.ndarray, t1: np.ndarray, t2: np.ndarray, tol: float = 1e-10) -> None:
    """Check that (t1, t2) are orthonormal and lie in the plane orthogonal to the normal ν.

    Arrays are (3,) or (m, 3) (one frame per contact node). Raises ValueError otherwise.
    """
    nu, a, b = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (normal, t1, t2))
    for name, v in (("t1", a), ("t2", b)):
        if v.shape[-1] != 3 or not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite 3-vectors, got shape {v.shape}")
        if np.any(np.abs(np.linalg.norm(v, axis=1) - 1.0) > tol):
            raise ValueError(f"{name} must have unit length (orthonormal axes)")
        if np.any(np.abs(np.sum(v * nu, axis=1)) > tol):
            raise ValueError(f"{name} must lie in the contact plane (orthogonal to ν)")
    if np.any(np.abs(np.sum(a * b, axis=1)) > tol):
        raise ValueError("t1 and t2 must be orthogonal (orthonormal axes)")


@dataclass(frozen=True)
class FrictionCase:
    """Orthotropic Coulomb friction: coefficient F1 along t1, F2 along t2.

    A frictionless case (F1 = F2 = 0) has no tangential multipliers at all.
    """

    name: str
    f1: float
    f2: float
    t1: tuple[float, float, float] = (1.0, 0.0, 0.0)
    t2: tuple[float, float, float] = (0.0, 1.0, 0.0)
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        for label, f in (("f1", self.f1), ("f2", self.f2)):
            if not (math.isfinite(f) and f >= 0.0):
                raise ValueError(f"FrictionCase.{label} must be a finite coefficient >= 0, "
                                 f"got {f!r}")
        if (self.f1 == 0.0) != (self.f2 == 0.0):
            raise ValueError("FrictionCase: f1 and f2 must be both zero (frictionless) or both "
                             "positive")
        check_axes(np.array([0.0, 0.0, 1.0]), np.array(self.t1), np.array(self.t2))

    @property
    def frictionless(self) -> bool:
        """True when the case carries no friction (no tangential multipliers)."""
        return self.f1 == 0.0

    @property
    def isotropic(self) -> bool:
        """True when F1 = F2 (circular instead of elliptic constraints)."""
        return self.f1 == self.f2


_S = math.sqrt(2.0) / 2.0
FRICTION_CASES: dict[str, FrictionCase] = {
    "a": FrictionCase("a", 0.0, 0.0, description="frictionless (Example 1)"),
    "b": FrictionCase("b", 0.3, 0.3, description="isotropic (Example 2)"),
    "c": FrictionCase("c", 0.5, 0.1, description="orthotropic, axes x, y (Example 3)"),
    "d": FrictionCase("d", 0.5, 0.1, t1=(_S, -_S, 0.0), t2=(_S, _S, 0.0),
                      description="orthotropic, milled axes (Example 4)"),
}


def get_friction_case(name: str) -> FrictionCase:
    """Look up a friction case (a, b, c, d) by name."""
    if name not in FRICTION_CASES:
        raise ValueError(f"friction case must be one of {sorted(FRICTION_CASES)}, got {name!r}")
    return FRICTION_CASES[name]
