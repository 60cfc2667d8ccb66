"""The friction law of a contact: frictionless, or orthotropic Coulomb/Tresca with the
coefficients (F1, F2) along the orthotropy axes (t1, t2); F = diag(F1, F2) scales the friction
ellipse ‖F⁻¹λ_t‖ ≤ g. The law holds for any orthonormal axes; that they lie in the contact
plane of a given normal ν is checked where ν is known (``check_plane``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from orthofric.fem.contact import check_axes


@dataclass(frozen=True)
class FrictionLaw:
    """Orthotropic Coulomb friction: coefficient F1 along t1, F2 along t2 (orthonormal axes).

    A frictionless law (F1 = F2 = 0) has no tangential multipliers at all.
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
                raise ValueError(f"FrictionLaw.{label} must be a finite coefficient >= 0, "
                                 f"got {f!r}")
        if (self.f1 == 0.0) != (self.f2 == 0.0):
            raise ValueError("FrictionLaw: f1 and f2 must be both zero (frictionless) or both "
                             "positive")
        a, b = np.array(self.t1, dtype=float), np.array(self.t2, dtype=float)
        check_axes(np.cross(a, b) if a.shape == b.shape == (3,) else a, a, b)

    def check_plane(self, normal: np.ndarray) -> None:
        """Raise ValueError unless (t1, t2) lie in the contact plane of ``normal`` ν."""
        check_axes(np.asarray(normal, dtype=float), np.array(self.t1), np.array(self.t2))

    @property
    def frictionless(self) -> bool:
        """True when the law carries no friction (no tangential multipliers)."""
        return self.f1 == 0.0

    @property
    def isotropic(self) -> bool:
        """True when F1 = F2 (circular instead of elliptic constraints)."""
        return self.f1 == self.f2
