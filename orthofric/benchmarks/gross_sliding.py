"""Gross sliding with orthotropic Coulomb friction: a punch pressed on a slab and pushed far
along the plane, so that every contact pair slips, with the orthotropy axes rotated in the
contact plane; the friction resultant against the force of maximum dissipation.

Closed form (``max_dissipation_force``). In the axes (t1, t2) of the plane, with
coefficients (F1, F2), normal force N and unit slip s = (s1, s2) of the body the force acts
on, the admissible forces are the ellipse E = {T: (T1/F1)² + (T2/F2)² ≤ N²} and friction is
the T in E of maximum dissipation -T·s. With T = -N (F1 cos φ, F2 sin φ) on the boundary,
-T·s = N (F1 s1 cos φ + F2 s2 sin φ), largest where (cos φ, sin φ) ∥ (F1 s1, F2 s2), i.e.

    T = -N (F1² s1, F2² s2) / sqrt(F1² s1² + F2² s2²),

on the ellipse ((T1/F1)² + (T2/F2)² = N²) and the normal of E at T is along -s. T is
antiparallel to s only if F1 = F2 or s lies along an axis.
"""

from __future__ import annotations

from mpi4py import MPI

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orthofric.model.discretise import discretise
from orthofric.model.problem import Body, Contact, Dirichlet, Problem, SolverSettings
from orthofric.post import STATUS_SLIP, STATUS_STICK, contact_fields, contact_forces
from orthofric.run import solve_model

SLAB = ("slab", 7e10, 0.33)
PUNCH = ("punch", 2.1e11, 0.3)
"""Body groups of the punch meshes (tests/model_helpers.punch_geo, examples/punch) and their
E (Pa), ν: aluminium slab, steel punch."""


def max_dissipation_force(friction: tuple[float, float] | np.ndarray, slip: np.ndarray,
                          normal: float | np.ndarray = 1.0) -> np.ndarray:
    """The friction force of maximum dissipation (T1, T2) on a body slipping along ``slip``
    ((s1, s2) in the orthotropy axes, any length, or (m, 2)) under ``normal`` N: see the
    module docstring. Raises ValueError for a zero slip or a coefficient <= 0."""
    f = np.asarray(friction, dtype=float)
    s = np.atleast_2d(np.asarray(slip, dtype=float))
    if f.shape != (2,) or np.any(f <= 0):
        raise ValueError(f"friction: expected (F1, F2) > 0, got {f.tolist()}")
    norm = np.linalg.norm(s, axis=1)
    if np.any(norm == 0):
        raise ValueError("slip: expected a non-zero slip direction")
    s = s / norm[:, None]
    g = f**2 * s
    t = -np.asarray(normal, dtype=float).reshape(-1, 1) * g / np.sqrt(np.sum(g * s, axis=1,
                                                                             keepdims=True))
    return t[0] if np.ndim(slip) == 1 else t


def angle_deg(v: np.ndarray) -> np.ndarray:
    """Polar angle (degrees, in (-180, 180]) of 2D vectors (..., 2)."""
    v = np.asarray(v)
    return np.degrees(np.arctan2(v[..., 1], v[..., 0]))


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Signed angle (degrees, in (-180, 180]) from 2D vectors b to a."""
    return (angle_deg(a) - angle_deg(b) + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class Sliding:
    """One gross-sliding run, forces on the punch (the slave, Ω²), in the axes (t1, t2).

    theta_deg: axis angle from x; t1, t2: the axes (xyz); normal_N: Σ λ_ν; force: the
    tangential resultant (T1, T2) (N); slip: the punch's mean slip relative to the slab
    (s1, s2, m; minus the mean of DualProblem.contact_jumps' (T1 u, T2 u), which are slab
    minus punch); prescribed: the push direction (s1, s2), unit; n_pairs, n_slip, n_stick;
    node_ellipse_error: max over pairs of |‖F⁻¹λ_t‖/λ_ν - 1|; node_angle_error_deg: max over
    pairs of |angle(λ_t) - angle(max_dissipation_force(pair slip))|; hessian_multiplications.
    """

    theta_deg: float
    friction: tuple[float, float]
    t1: np.ndarray
    t2: np.ndarray
    normal_N: float
    force: np.ndarray
    slip: np.ndarray
    prescribed: np.ndarray
    n_pairs: int
    n_slip: int
    n_stick: int
    node_ellipse_error: float
    node_angle_error_deg: float
    hessian_multiplications: int

    @property
    def ellipse_norm(self) -> float:
        """sqrt((T1/F1)² + (T2/F2)²) / N of the resultant: 1 on the friction ellipse."""
        return float(np.hypot(*(self.force / np.asarray(self.friction))) / self.normal_N)

    @property
    def angle_error_deg(self) -> float:
        """Angle from the closed form for the measured mean slip to the resultant."""
        ref = max_dissipation_force(self.friction, self.slip, self.normal_N)
        return float(angle_between_deg(self.force, ref))

    @property
    def angle_error_prescribed_deg(self) -> float:
        """Angle from the closed form for the prescribed push direction to the resultant."""
        ref = max_dissipation_force(self.friction, self.prescribed, self.normal_N)
        return float(angle_between_deg(self.force, ref))

    def record(self) -> dict:
        """A JSON record of the run and its errors."""
        return dict(theta_deg=self.theta_deg, friction=list(self.friction),
                    t1=self.t1.tolist(), t2=self.t2.tolist(), normal_N=self.normal_N,
                    force_N=self.force.tolist(), slip_m=self.slip.tolist(),
                    prescribed=self.prescribed.tolist(), n_pairs=self.n_pairs,
                    n_slip=self.n_slip, n_stick=self.n_stick,
                    ellipse_norm=self.ellipse_norm, angle_error_deg=self.angle_error_deg,
                    angle_error_prescribed_deg=self.angle_error_prescribed_deg,
                    slip_deviation_deg=float(angle_between_deg(self.slip, self.prescribed)),
                    closed_form_N=max_dissipation_force(self.friction, self.slip,
                                                        self.normal_N).tolist(),
                    node_ellipse_error=self.node_ellipse_error,
                    node_angle_error_deg=self.node_angle_error_deg,
                    hessian_multiplications=self.hessian_multiplications)


def sliding_problem(geo: Path | str, theta_deg: float, friction: tuple[float, float],
                    push: tuple[float, float] = (1e-2, 0.0), press: float = 1e-4,
                    subdomains: int = 1, rtol: float = 1e-8) -> Problem:
    """The punch mesh ``geo`` (groups slab, punch, slab_bottom, slab_top, punch_bottom,
    punch_top): slab bottom clamped, punch top moved by (push, -press) (m), Coulomb contact
    punch_bottom/slab_top with ``friction`` (F1, F2), F1 along (cos θ, sin θ, 0)."""
    if press <= 0:
        raise ValueError(f"press: expected a downward displacement > 0 (m), got {press}")
    if np.hypot(*push) == 0:
        raise ValueError(f"push: expected a non-zero displacement in the plane, got {push}")
    t = np.radians(theta_deg)
    return Problem(
        Path(geo), (Body(*SLAB, subdomains), Body(*PUNCH, subdomains)),
        dirichlet=(Dirichlet("slab_bottom"),
                   Dirichlet("punch_top", (float(push[0]), float(push[1]), -float(press)))),
        contacts=(Contact(slave="punch_bottom", master="slab_top", law="coulomb",
                          friction=tuple(map(float, friction)),
                          axis=(float(np.cos(t)), float(np.sin(t)), 0.0)),),
        solver=SolverSettings(rtol=rtol))


def run_sliding(geo: Path | str, theta_deg: float, friction: tuple[float, float] = (0.3, 0.15),
                push: tuple[float, float] = (1e-2, 0.0), press: float = 1e-4,
                subdomains: int = 1, rtol: float = 1e-8,
                comm: MPI.Comm = MPI.COMM_WORLD) -> Sliding:
    """Solve ``sliding_problem`` and measure (collective; the result on every rank)."""
    model = discretise(sliding_problem(geo, theta_deg, friction, push, press, subdomains,
                                       rtol), comm)
    run, u, _ = solve_model(model, comm, monitor=False)
    if not run.result.converged:
        raise RuntimeError(f"gross sliding at θ = {theta_deg}°: the solve did not converge "
                           f"({run.result.reason})")
    total = next(iter(contact_forces(model, run).values()))
    fields = contact_fields(run, u)
    _, ut1, ut2 = run.dual.contact_jumps(u)
    hessian = int(run.result.hessian_multiplications)
    run.lam.destroy()
    run.dual.destroy()
    out = None
    if comm.rank == 0:
        pairs, f = fields["pairs"], np.asarray(friction, dtype=float)
        t1, t2 = fields["t1"][0], fields["t2"][0]  # a flat surface: one frame
        tvec = np.asarray(total["tangential_force_N"])
        node_slip = -np.c_[ut1[pairs], ut2[pairs]]
        lam_n, lam_t = fields["lam_n"], fields["lam_t"]
        node_ref = max_dissipation_force(f, node_slip, lam_n)
        p = np.array([push[0], push[1], 0.0]) / np.hypot(*push)
        status = fields["contact_status"]
        out = Sliding(
            theta_deg=float(theta_deg), friction=(float(f[0]), float(f[1])), t1=t1, t2=t2,
            normal_N=total["normal_N"], force=np.array([tvec @ t1, tvec @ t2]),
            slip=node_slip.mean(axis=0), prescribed=np.array([p @ t1, p @ t2]),
            n_pairs=len(pairs), n_slip=int(np.sum(status == STATUS_SLIP)),
            n_stick=int(np.sum(status == STATUS_STICK)),
            node_ellipse_error=float(np.max(np.abs(np.hypot(*(lam_t / f).T) / lam_n - 1))),
            node_angle_error_deg=float(np.max(np.abs(angle_between_deg(lam_t, node_ref)))),
            hessian_multiplications=hessian)
    return comm.bcast(out, root=0)
