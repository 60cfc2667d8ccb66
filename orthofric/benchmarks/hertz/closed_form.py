"""Closed forms of the line contact of two elastic cylinders, or of a cylinder on a half-space
(K. L. Johnson, Contact Mechanics, Cambridge University Press 1985): Hertz's pressure (§4.2)
and the Cattaneo–Mindlin shear traction under a tangential force below sliding (§7.1).

Everything is per unit length of the contact line: the normal force P and the tangential
force Q are in N/m, moduli and tractions in Pa, lengths in m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PLANES = ("strain", "stress")
"""The 2D states: plane strain (a long cylinder, Johnson's case) or plane stress (a thin
slice with free faces)."""


def _positive(value: float, name: str) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")
    return float(value)


def plane_modulus(E: float, nu: float, plane: str = "strain") -> float:
    """The modulus a body contributes to 1/E*: E/(1-ν²) in plane strain, E in plane stress
    (the plane-stress form of Johnson's formulas replaces E/(1-ν²) by E)."""
    _positive(E, "E")
    if not -1.0 < nu < 0.5:
        raise ValueError(f"nu: expected a Poisson ratio in (-1, 0.5), got {nu!r}")
    if plane not in PLANES:
        raise ValueError(f"plane: expected one of {list(PLANES)}, got {plane!r}")
    return E / (1.0 - nu * nu) if plane == "strain" else E


def effective_modulus(E1: float, nu1: float, E2: float, nu2: float,
                      plane: str = "strain") -> float:
    """E* of two bodies: 1/E* = (1-ν1²)/E1 + (1-ν2²)/E2 (Johnson eq. 4.22 with 3.43);
    in plane stress 1/E* = 1/E1 + 1/E2."""
    return 1.0 / (1.0 / plane_modulus(E1, nu1, plane) + 1.0 / plane_modulus(E2, nu2, plane))


def effective_radius(R1: float, R2: float = math.inf) -> float:
    """R of two cylinders with parallel axes, 1/R = 1/R1 + 1/R2 (convex; R2 = inf: a
    cylinder on a half-space)."""
    _positive(R1, "R1")
    if R2 != math.inf:
        _positive(R2, "R2")
    return 1.0 / (1.0 / R1 + 1.0 / R2)


@dataclass(frozen=True)
class HertzLine:
    """Hertz's line contact (Johnson §4.2, eqs. 4.43-4.45): a load P per unit length pressing
    two cylinders of effective radius R and modulus E* together.

    Half-width a = sqrt(4 P R / (π E*)), peak pressure p0 = 2 P / (π a) = sqrt(P E* / (π R)),
    pressure p(x) = p0 sqrt(1 - x²/a²) for |x| ≤ a, 0 outside; P = ∫ p dx = π a p0 / 2.

    Attributes:
        P: normal force per unit length (N/m).
        R: effective radius (m), ``effective_radius``.
        E_star: effective modulus (Pa), ``effective_modulus``.
    """

    P: float
    R: float
    E_star: float

    def __post_init__(self) -> None:
        for name in ("P", "R", "E_star"):
            _positive(getattr(self, name), name)

    @classmethod
    def from_half_width(cls, a: float, R: float, E_star: float) -> HertzLine:
        """The contact whose half-width is ``a``: P = π a² E* / (4 R)."""
        return cls(math.pi * _positive(a, "a") ** 2 * E_star / (4.0 * R), R, E_star)

    @property
    def a(self) -> float:
        """Half-width of the contact strip (m)."""
        return math.sqrt(4.0 * self.P * self.R / (math.pi * self.E_star))

    @property
    def p0(self) -> float:
        """Peak (centre) pressure (Pa)."""
        return 2.0 * self.P / (math.pi * self.a)

    def pressure(self, x: np.ndarray | float) -> np.ndarray:
        """p(x) (Pa) at the distances x from the centre line (m); 0 outside the strip."""
        s = 1.0 - (np.asarray(x, dtype=float) / self.a) ** 2
        return self.p0 * np.sqrt(np.maximum(s, 0.0))


@dataclass(frozen=True)
class CattaneoMindlin:
    """The Cattaneo–Mindlin shear traction of a Hertz line contact under a tangential force
    Q < μ P applied after P, for identical materials (no normal-tangential coupling; Johnson
    §7.1, eqs. 7.7-7.10 in their 2D form).

    Stick half-width c = a sqrt(1 - Q/(μ P)); shear traction
    q(x) = μ p0 (sqrt(1 - x²/a²) - (c/a) sqrt(1 - x²/c²)) for |x| < c (stick),
    q(x) = μ p(x) for c ≤ |x| ≤ a (slip), 0 outside; ∫ q dx = Q.

    Attributes:
        hertz: the normal contact.
        mu: Coulomb friction coefficient.
        Q: tangential force per unit length (N/m), 0 ≤ Q ≤ μ P.
    """

    hertz: HertzLine
    mu: float
    Q: float

    def __post_init__(self) -> None:
        _positive(self.mu, "mu")
        if not 0.0 <= self.Q <= self.mu * self.hertz.P:
            raise ValueError(f"Q: expected a tangential force in [0, mu P] = "
                             f"[0, {self.mu * self.hertz.P!r}] N/m, got {self.Q!r}")

    @property
    def c(self) -> float:
        """Half-width of the stick zone (m)."""
        return self.hertz.a * math.sqrt(1.0 - self.Q / (self.mu * self.hertz.P))

    def shear(self, x: np.ndarray | float) -> np.ndarray:
        """q(x) (Pa), along the tangential force, at the distances x from the centre (m)."""
        x = np.asarray(x, dtype=float)
        a, c = self.hertz.a, self.c
        q = self.mu * self.hertz.pressure(x)
        if c > 0:
            stick = c / a * np.sqrt(np.maximum(1.0 - (x / c) ** 2, 0.0))
            q = q - self.mu * self.hertz.p0 * stick
        return q
