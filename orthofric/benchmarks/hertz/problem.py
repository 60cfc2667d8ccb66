"""The Hertz slice as a contact problem (``model.problem``): steel on steel, the block's
bottom clamped, the cylinder's top moved down by δ, node-to-node contact of the cylinder's
arc (slave) on the block's top (master), frictionless or Coulomb.

Plane stress: the y faces are free. Plane strain: u_y = 0 on the y faces of both bodies
(``components = ["y"]``), i.e. on every node of the one-element-thick slice. The force per
unit length P is the block bottom's reaction (or the total normal contact force) over t.
"""

from __future__ import annotations

import math
from pathlib import Path

from orthofric.benchmarks.hertz.closed_form import PLANES, HertzLine, effective_modulus
from orthofric.benchmarks.hertz.mesh import HertzMesh
from orthofric.model.problem import Problem, problem_from_dict

STEEL = (2.1e11, 0.3)
"""E (Pa) and ν of both bodies."""

COMPLIANCE = {"stress": 2.42, "strain": 2.39}
"""δ E*/P of the default slice (HertzMesh() geometry, measured on it at n = 10): the
approach of the cylinder's top to the block's bottom per load, in units of 1/E*, used to
choose δ for a wanted half-width (``approach``). In 2D the approach is not local (it grows
with the logarithm of the bodies' size over a), so this is only a starting value for other
geometries: the run's own P is what the closed forms are given."""


def johnson(mesh: HertzMesh, P: float, plane: str = "stress",
            material: tuple[float, float] = STEEL) -> HertzLine:
    """Johnson's line contact for the force per unit length P (N/m) on the slice's
    cylinder (radius R on a half-space), both bodies of ``material``."""
    E, nu = material
    return HertzLine(P, mesh.R, effective_modulus(E, nu, E, nu, plane))


def approach(mesh: HertzMesh, plane: str = "stress", a: float | None = None,
             material: tuple[float, float] = STEEL) -> float:
    """δ (m) that gives about the half-width ``a`` (default the mesh's design a):
    δ = COMPLIANCE · P / E* with P = π a² E* / (4 R)."""
    if plane not in PLANES:
        raise ValueError(f"plane: expected one of {list(PLANES)}, got {plane!r}")
    a = mesh.a if a is None else a
    P = math.pi * a * a / (4.0 * mesh.R)  # P / E*
    return COMPLIANCE[plane] * P


def hertz_problem_data(mesh_file: Path | str, mesh: HertzMesh, plane: str = "stress",
                       friction: float = 0.0, delta: float | None = None, shift: float = 0.0,
                       material: tuple[float, float] = STEEL,
                       subdomains: tuple[int, int] = (1, 1), rtol: float = 1e-4,
                       out: Path | str = "output/hertz") -> dict:
    """The problem on the slice written to ``mesh_file`` (``mesh.write``) in its TOML form
    (the tables of ``model.problem.problem_from_dict``), to be changed before it is read.

    Args:
        mesh_file: the .msh of ``mesh``.
        mesh: the slice's geometry (for δ).
        plane: "stress" (free y faces) or "strain" (u_y = 0 on the y faces).
        friction: Coulomb μ on the contact; 0 is frictionless.
        delta: downward displacement of the cylinder's top (m); None: ``approach``.
        shift: displacement of the cylinder's top along x (m), a tangential load.
        material: (E, ν) of both bodies.
        subdomains: TFETI subdomains of the cylinder and of the block.
        rtol: the solver's tolerance.
        out: output directory of a run.
    """
    if plane not in PLANES:
        raise ValueError(f"plane: expected one of {list(PLANES)}, got {plane!r}")
    if not (isinstance(friction, int | float) and math.isfinite(friction) and friction >= 0):
        raise ValueError(f"friction: expected a coefficient >= 0, got {friction!r}")
    delta = approach(mesh, plane, material=material) if delta is None else delta
    if not (isinstance(delta, int | float) and math.isfinite(delta) and delta > 0):
        raise ValueError(f"delta: expected a positive displacement in m, got {delta!r}")
    if not (isinstance(shift, int | float) and math.isfinite(shift)):
        raise ValueError(f"shift: expected a finite displacement in m, got {shift!r}")
    E, nu = material
    mesh_file = Path(mesh_file).resolve()
    dirichlet = [dict(group="block_bottom"),
                 dict(group="cylinder_top", value=[float(shift), 0.0, -float(delta)])]
    if plane == "strain":
        dirichlet += [dict(group=f"{body}_y_faces", components=["y"])
                      for body in ("cylinder", "block")]
    contact = dict(slave="cylinder_contact", master="block_contact", axis=[1.0, 0.0, 0.0])
    contact.update(dict(law="coulomb", friction=float(friction)) if friction > 0
                   else dict(law="frictionless"))
    return dict(
        mesh=dict(file=str(mesh_file)),
        body=[dict(group="cylinder", E=E, nu=nu, subdomains=subdomains[0]),
              dict(group="block", E=E, nu=nu, subdomains=subdomains[1])],
        dirichlet=dirichlet, contact=[contact], solver=dict(rtol=rtol),
        output=dict(dir=str(Path(out).resolve()), pictures=False))


def hertz_problem(mesh_file: Path | str, mesh: HertzMesh, plane: str = "stress",
                  friction: float = 0.0, delta: float | None = None, shift: float = 0.0,
                  **options) -> Problem:
    """The Problem of ``hertz_problem_data`` (same arguments; ``options``: material,
    subdomains, rtol, out), named hertz_plane_<plane>_<frictionless or mu...>."""
    data = hertz_problem_data(mesh_file, mesh, plane, friction, delta, shift, **options)
    name = f"hertz_plane_{plane}_" + (f"mu{friction:g}" if friction > 0 else "frictionless")
    return problem_from_dict(data, Path(mesh_file).resolve().parent, name)
