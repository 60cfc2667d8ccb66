"""The contact tractions of a Hertz slice run along x, and what is measured from them.

The nodal contact stresses of ``post.contact_fields`` (λ_ν/ω_r, the multiplier over the
node's cubature weight, and the tangential (λ_t1 t1 + λ_t2 t2)/ω_r) are taken on one y face
of the slice (the other face carries the same values: the slice is symmetric about its
mid-plane) and sorted by x. The force per unit length is Σ λ_ν / t over both faces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ContactProfile:
    """Pressure p(x) and shear q(x) (Pa) at the contact nodes of the face y = 0.

    Attributes:
        x: (k,) sorted x of the slave nodes (m).
        p: (k,) contact pressure λ_ν/ω (Pa).
        q: (k,) x component of the tangential traction acting on the cylinder (Pa; Ω², the
            slave side: ``post.contact_fields`` tangential_stress).
        P: normal force per unit length Σ λ_ν / t (N/m), both faces.
        Q: tangential force per unit length along x on the cylinder, Σ λ_t·e_x / t (N/m).
    """

    x: np.ndarray
    p: np.ndarray
    q: np.ndarray
    P: float
    Q: float

    @classmethod
    def from_fields(cls, fields: dict[str, np.ndarray], t: float) -> ContactProfile:
        """From ``post.contact_fields`` of a run on a slice of thickness ``t``."""
        pts = fields["points"]
        face = np.abs(pts[:, 1] - pts[:, 1].min()) <= 1e-6 * t
        order = np.argsort(pts[face, 0])
        x = pts[face, 0][order]
        p = fields["normal_stress"][face][order]
        q = fields["tangential_stress"][face, 0][order]
        w = fields["weights"]
        return cls(x, p, q, float(np.sum(fields["lam_n"]) / t),
                   float(np.sum(fields["tangential_stress"][:, 0] * w) / t))

    @property
    def p0(self) -> float:
        """The largest nodal pressure (Pa)."""
        return float(self.p.max())

    @property
    def in_contact(self) -> np.ndarray:
        """Indices of the nodes with p > 0 (above round-off: 1e-8 p0)."""
        return np.flatnonzero(self.p > 1e-8 * self.p0)

    def edges(self) -> tuple[float, float]:
        """x of the last node in contact on each side (left < 0 < right)."""
        inside = self.in_contact
        return float(self.x[inside[0]]), float(self.x[inside[-1]])

    def half_width(self) -> float:
        """The half-width a (m) from the last node in contact on each side: p² of a Hertz
        profile is linear in x², so p² through that node and the one inside it is extrapolated
        to zero, and clamped to the first open node; the mean of the two sides."""
        inside = self.in_contact
        if len(inside) < 3:
            raise ValueError(f"half_width: {len(inside)} node(s) in contact; expected at least "
                             f"3 to interpolate the edges of the contact strip")
        found = []
        for last, inner, open_ in ((inside[0], inside[0] + 1, inside[0] - 1),
                                   (inside[-1], inside[-1] - 1, inside[-1] + 1)):
            x2, x1 = self.x[last] ** 2, self.x[inner] ** 2
            p2, p1 = self.p[last] ** 2, self.p[inner] ** 2
            a2 = x2 + p2 * (x2 - x1) / (p1 - p2) if p1 > p2 else x2
            bound = self.x[open_] ** 2 if 0 <= open_ < len(self.x) else math.inf
            found.append(math.sqrt(min(max(a2, x2), bound)))
        return 0.5 * (found[0] + found[1])

    def fit(self, inner: float = 0.8) -> tuple[float, float]:
        """(p0, a) of the Hertz profile fitted to the nodes with |x| ≤ ``inner`` times the
        ``half_width``: p² = p0² (1 - x²/a²) is linear in x², fitted by least squares.
        The edge nodes are left out (their lumped pressure averages across the edge)."""
        keep = np.abs(self.x) <= inner * self.half_width()
        keep &= self.p > 0
        if keep.sum() < 3:
            raise ValueError(f"fit: {int(keep.sum())} node(s) inside {inner} a; expected at "
                             f"least 3")
        slope, p0_2 = np.polyfit(self.x[keep] ** 2, self.p[keep] ** 2, 1)
        if p0_2 <= 0 or slope >= 0:
            raise ValueError("fit: the pressure does not decrease from the centre; not a "
                             "Hertz profile")
        return math.sqrt(p0_2), math.sqrt(-p0_2 / slope)
