"""Dirichlet conditions eliminated from the subdomains' K ("K") or rows of B ("B", TFETI):
the same discrete problem, a smaller and better conditioned dual."""

from __future__ import annotations

from mpi4py import MPI

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from orthofric.fem.elasticity import rigid_body_modes
from orthofric.feti.decomposition import constrained_kernel
from orthofric.feti.kplus import group_stiffness
from orthofric.model.discretise import discretise
from orthofric.post import reactions
from orthofric.run import solve_model
from tests.integration.test_run import by_position, punch
from tests.model_helpers import punch_geo

COMM = MPI.COMM_WORLD


@pytest.fixture(scope="module")
def punch_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("dirichlet") if COMM.rank == 0 else None
    geo = Path(COMM.bcast(str(path) if path else None, root=0)) / "punch2.geo"
    if COMM.rank == 0:
        punch_geo(geo, 2)
    COMM.barrier()
    return geo


def _with(problem, **solver):
    return dataclasses.replace(problem, solver=dataclasses.replace(problem.solver, **solver))


def test_constrained_kernel_vanishes_on_the_fixed_dofs():
    """The rigid motions that leave the fixed dofs at rest: a fixed face leaves none, a fixed
    component (u_z on a face) leaves the in-plane translations and the rotation about z."""
    x = np.stack(np.meshgrid(*[np.linspace(0, 1, 3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    modes = rigid_body_modes(x)
    face = np.flatnonzero(x[:, 2] == 0)
    assert constrained_kernel(modes, (3 * face[:, None] + np.arange(3)).ravel()).shape[1] == 0
    r = constrained_kernel(modes, 3 * face + 2)
    assert r.shape[1] == 3 and np.all(r[3 * face + 2] == 0)
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-12)
    # in the span of the modes: translations x, y and the rotation about z
    assert np.allclose(modes @ (modes.T @ r), r, atol=1e-12)
    assert np.allclose(r.reshape(-1, 3, 3)[:, 2], 0.0, atol=1e-12)


@pytest.mark.mpi
def test_eliminated_stiffness_has_the_constrained_kernel(punch_file):
    """K_s with its fixed dofs eliminated annihilates the group's (smaller) kernel, and the
    subdomains on a support lose modes: all six for a clamped face."""
    model = discretise(_with(punch(punch_file, 2), dirichlet="K"), COMM)
    decomp = model.decomp
    assert decomp.fixed is not None and len(decomp.fixed) == len(model.loads.dofs)
    for grp in decomp.groups:
        k, lift = group_stiffness(decomp, grp, model.loads)
        assert np.abs(k @ grp.kernel).max(initial=0.0) < 1e-8 * abs(k).max()
        assert (lift is None) == (len(grp.fixed) == 0)
        assert grp.n_kernel == (0 if len(grp.fixed) else 6)  # every fixed face is clamped
    assert decomp.n_kernel == 6 * int(np.sum(decomp.kernel_sizes == 6))


@pytest.mark.mpi
def test_eliminated_dirichlet_solves_the_same_problem(punch_file):
    """The punch with Coulomb friction: u and the support reactions agree between "K" and "B"
    to the tolerance, "K" has no Dirichlet rows and fewer dual dofs and F applications."""
    out = {}
    for mode in ("K", "B"):
        model = discretise(_with(punch(punch_file, 2), dirichlet=mode, rtol=1e-8), COMM)
        run, _, _ = solve_model(model, COMM, monitor=False)
        assert run.result.converged
        d = model.decomp
        u = run.dual.recover(run.lam)[by_position(d.replicate(d.points),
                                                  d.replicate(d.node_body))]
        out[mode] = (u, reactions(model, run), run.dual.counts,
                     run.result.hessian_multiplications)
        run.lam.destroy()
        run.dual.destroy()
    (u_k, r_k, c_k, f_k), (u_b, r_b, c_b, f_b) = out["K"], out["B"]
    assert np.linalg.norm(u_k - u_b) < 1e-6 * np.linalg.norm(u_b)
    for group, force in r_b.items():
        assert np.allclose(r_k[group], force, rtol=0, atol=1e-5 * np.abs(force).max()), group
    assert c_k["dirichlet"] == 0 < c_b["dirichlet"]
    assert c_k["dual"] < c_b["dual"] - c_b["dirichlet"] + 1  # gluing of fixed dofs gone too
    assert c_k["contact"] == c_b["contact"] and c_k["primal"] == c_b["primal"]
    assert f_k < f_b
