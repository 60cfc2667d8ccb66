"""FCLIB export: condensation, orthotropic scaling, HDF5 layout and the natural-map residual."""

import h5py
import numpy as np
import pytest
import scipy.sparse as sp

from orthofric.friction.reference import solve_coulomb_clarabel, solve_tresca_clarabel
from orthofric.io.fclib import (
    CondensedProblem,
    FclibInfo,
    condense_contact,
    contact_operator,
    fclib_residual,
    read_fclib_local,
    read_fclib_metadata,
    read_fclib_solution,
    write_fclib_local,
)

F1, F2 = 0.5, 0.1


def _random_contact(n=60, m=6, seed=0):
    rng = np.random.default_rng(seed)
    Q = rng.standard_normal((n, n))
    K = sp.csc_matrix(Q @ Q.T + n * np.eye(n))
    f = rng.standard_normal(n)
    N, T1, T2 = (sp.random(m, n, density=0.3, random_state=rng, format="csr",
                           data_rvs=rng.standard_normal) for _ in range(3))
    return K, f, N, T1, T2


@pytest.fixture(scope="module")
def contact():
    return _random_contact()


@pytest.fixture(scope="module")
def problem(contact):
    return condense_contact(*contact, F1=F1, F2=F2, block=5)


def test_delassus_matches_dense_formula_and_is_psd(contact, problem):
    K, f, N, T1, T2 = contact
    H = contact_operator(N, T1, T2).toarray()
    Kd = K.toarray()
    W = H @ np.linalg.solve(Kd, H.T)
    assert np.allclose(problem.W_unscaled, W, rtol=0, atol=1e-13 * np.abs(W).max())
    assert np.allclose(problem.q_unscaled, H @ np.linalg.solve(Kd, f), rtol=1e-12, atol=1e-14)
    assert np.array_equal(H[0], -N.toarray()[0]) and np.array_equal(H[4], T1.toarray()[1])
    for Wm in (problem.W, problem.W_unscaled):
        assert np.array_equal(Wm, Wm.T)
        ev = np.linalg.eigvalsh(Wm)
        assert ev.min() >= -1e-12 * ev.max()
    s = np.tile([1.0, F1, F2], N.shape[0])
    assert np.allclose(problem.W, s[:, None] * problem.W_unscaled * s, rtol=1e-15, atol=0)
    assert np.array_equal(problem.mu, np.ones(N.shape[0]))


def test_tresca_multipliers_satisfy_local_relation(contact, problem):
    """H u = W r + q for r = (λ_ν, -λ_t) of an independent primal solve, scaled and unscaled."""
    K, f, N, T1, T2 = contact
    slip = np.linspace(0.2, 2.0, N.shape[0])
    sol = solve_tresca_clarabel(K, f, N, T1, T2, slip=slip, F1=F1, F2=F2)
    u_loc = contact_operator(N, T1, T2) @ sol.u
    r = np.column_stack([sol.lam_n, -sol.lam_t]).ravel()
    scale = np.abs(u_loc).max()
    assert np.abs(problem.W_unscaled @ r + problem.q_unscaled - u_loc).max() < 1e-7 * scale
    r_hat = problem.from_multipliers(sol.lam_n, sol.lam_t)
    assert np.allclose(problem.unscale(r_hat), r, rtol=1e-14, atol=0)
    u_hat = problem.scale.ravel() * u_loc
    assert np.abs(problem.W @ r_hat + problem.q - u_hat).max() < 1e-7 * scale
    lam_n, lam_t = problem.to_multipliers(r_hat)
    assert np.allclose(lam_n, sol.lam_n, rtol=1e-14)
    assert np.allclose(lam_t, sol.lam_t, rtol=1e-14)


def test_coulomb_solution_has_small_residual(contact, problem):
    """The orthotropic Coulomb solution, mapped to r̂, solves the isotropic μ = 1 FCLIB problem."""
    K, f, N, T1, T2 = contact
    sol = solve_coulomb_clarabel(K, f, N, T1, T2, F1=F1, F2=F2)
    r_hat = problem.from_multipliers(sol.lam_n, sol.lam_t)
    # The solution is non-trivial: some contacts press, some slide.
    assert sol.lam_n.max() > 0.1 * np.abs(r_hat).max()
    res = fclib_residual(problem, r_hat)
    ref = np.linalg.norm(r_hat)
    assert res < 1e-5 * ref  # interior-point accuracy of the reference, here about 4e-7
    assert fclib_residual(problem, 1.1 * r_hat) > 1e-3 * ref
    assert fclib_residual(problem, np.zeros_like(r_hat)) > 1e-2 * ref


def test_residual_on_single_contact():
    W = np.eye(3)
    sep = CondensedProblem(W=W, q=np.array([1.0, 0.3, 0.0]), mu=np.array([0.5]),
                           scale=np.ones((1, 3)), W_unscaled=W, q_unscaled=np.zeros(3))
    assert fclib_residual(sep, np.zeros(3)) == 0.0
    assert fclib_residual(sep, np.array([1.0, 0.0, 0.0])) > 0.5
    # Sticking: q = (-1, -0.2, 0) is balanced by r = (1, 0.2, 0), inside the cone μ = 0.5.
    stick = CondensedProblem(W=W, q=np.array([-1.0, -0.2, 0.0]), mu=np.array([0.5]),
                             scale=np.ones((1, 3)), W_unscaled=W, q_unscaled=np.zeros(3))
    assert fclib_residual(stick, np.array([1.0, 0.2, 0.0])) < 1e-15
    with pytest.raises(ValueError, match="rho"):
        fclib_residual(stick, np.zeros(3), rho=0.0)


def test_round_trip(tmp_path, problem):
    path = tmp_path / "local.hdf5"
    r_hat = np.arange(problem.q.size, dtype=float)
    write_fclib_local(path, problem, solution=r_hat, info=FclibInfo(title="round trip"))
    back = read_fclib_local(path)
    assert np.array_equal(back.W, problem.W)
    assert np.array_equal(back.q, problem.q)
    assert np.array_equal(back.mu, problem.mu)
    assert np.array_equal(back.scale, problem.scale)
    assert np.array_equal(back.q_unscaled, problem.q_unscaled)
    assert np.allclose(back.W_unscaled, problem.W_unscaled, rtol=1e-15, atol=0)
    r, u = read_fclib_solution(path)
    assert np.array_equal(r, r_hat)
    assert np.allclose(u, problem.W @ r_hat + problem.q, rtol=1e-15, atol=0)


def test_metadata_round_trip(tmp_path, problem):
    """Load, configuration, case and contact points come back as written."""
    path = tmp_path / "meta.hdf5"
    points = np.random.default_rng(1).random((problem.n_contacts, 3))
    write_fclib_local(path, problem, matrix_info=False,
                      metadata=dict(configuration="A", load_p_Pa=1e6, contact_points_m=points))
    meta = read_fclib_metadata(path)
    assert meta["configuration"] == "A" and meta["load_p_Pa"].tolist() == [1e6]
    assert np.array_equal(meta["contact_points_m"], points)
    assert read_fclib_local(path).n_contacts == problem.n_contacts  # still an FCLIB file


def test_free_contacts_get_zero_reactions():
    """A contact whose rows of H vanish (both nodes clamped) has zero rows of W and q: its
    reaction is free, and from_multipliers stores zero there (and only there); the residual
    is the same as with the arbitrary values a solver may leave there."""
    K, f, N, T1, T2 = _random_contact()
    for op in (N, T1, T2):
        op.data[op.indptr[2]:op.indptr[3]] = 0.0
        op.eliminate_zeros()
    problem = condense_contact(K, f, N, T1, T2, F1=F1, F2=F2)
    assert problem.free_contacts().tolist() == [False, False, True, False, False, False]
    sol = solve_tresca_clarabel(K, f, N, T1, T2, slip=np.full(6, 0.5), F1=F1, F2=F2)
    lam_n, lam_t = sol.lam_n.copy(), sol.lam_t.copy()
    lam_n[2], lam_t[2] = 127.0, [10.0, -3.0]  # what a solver may leave on a free contact
    r_hat = problem.from_multipliers(lam_n, lam_t).reshape(-1, 3)
    assert np.all(r_hat[2] == 0.0) and np.any(r_hat[[0, 1, 3, 4, 5], 0] > 0)
    with_junk = np.column_stack([lam_n, -lam_t]) / problem.scale
    assert fclib_residual(problem, r_hat.ravel()) == pytest.approx(
        fclib_residual(problem, with_junk.ravel()), rel=1e-12, abs=1e-15)


def test_frictionless_round_trip_keeps_unscaled(tmp_path, contact):
    problem = condense_contact(*contact, F1=0.0, F2=np.full(contact[2].shape[0], 0.2))
    path = tmp_path / "frictionless.hdf5"
    write_fclib_local(path, problem, matrix_info=False)
    back = read_fclib_local(path)
    assert np.array_equal(back.W_unscaled, problem.W_unscaled)
    assert read_fclib_solution(path) is None
    with h5py.File(path) as h5:
        assert "conditioning" not in h5["fclib_local/W"]


def test_file_has_fclib_dataset_names_and_types(tmp_path, problem):
    """Read back with raw h5py: the names, types and shapes FCLIB's fclib_read_local reads."""
    path = tmp_path / "layout.hdf5"
    nc = problem.n_contacts
    write_fclib_local(path, problem, solution=np.zeros(3 * nc))
    with h5py.File(path, "r") as h5:
        loc = h5["fclib_local"]
        ints = ["spacedim", "W/nzmax", "W/m", "W/n", "W/nz", "W/p", "W/i", "W/rank"]
        for name in ints:
            assert loc[name].dtype == np.int32, name
        for name in ["W/x", "W/conditioning", "W/determinant", "vectors/q", "vectors/mu"]:
            assert loc[name].dtype == np.float64, name
        for name in ["spacedim", "W/nzmax", "W/m", "W/n", "W/nz", "W/rank", "W/conditioning"]:
            assert loc[name].shape == (1,), name
        assert loc["spacedim"][0] == 3
        assert loc["W/m"][0] == loc["W/n"][0] == 3 * nc
        assert loc["W/nz"][0] == -1
        nzmax = loc["W/nzmax"][0]
        assert loc["W/p"].shape == (3 * nc + 1,)
        assert loc["W/i"].shape == loc["W/x"].shape == (nzmax,)
        W = sp.csc_matrix((loc["W/x"][:], loc["W/i"][:], loc["W/p"][:]),
                          shape=(3 * nc, 3 * nc)).toarray()
        assert np.array_equal(W, problem.W)
        assert loc["W/rank"][0] == 3 * nc
        assert np.array_equal(loc["vectors/q"][:], problem.q)
        assert loc["vectors/mu"].shape == (nc,)
        for name in ["title", "description", "math_info"]:
            dset = loc["info"][name]
            assert dset.shape == ()
            tid = dset.id.get_type()
            assert tid.get_class() == h5py.h5t.STRING and not tid.is_variable_str()
            assert tid.get_strpad() == h5py.h5t.STR_NULLTERM
            assert tid.get_size() == len(dset[()]) + 1  # stored with its terminating null
        assert loc["info/title"][()] == FclibInfo().title.encode()
        assert set(h5["solution"]) == {"r", "u"}
        assert h5["solution/r"].shape == h5["solution/u"].shape == (3 * nc,)
        assert "V" not in loc and "R" not in loc


def test_bad_input_rejected(contact):
    K, f, N, T1, T2 = contact
    with pytest.raises(ValueError, match="F1"):
        condense_contact(K, f, N, T1, T2, F1=-0.1, F2=0.1)
    with pytest.raises(ValueError, match="F2"):
        condense_contact(K, f, N, T1, T2, F1=0.1, F2=np.ones(3))
    with pytest.raises(ValueError, match="f"):
        condense_contact(K, f[:-1], N, T1, T2, F1=0.1, F2=0.1)
    with pytest.raises(ValueError, match="T1"):
        condense_contact(K, f, N, T1[:, :-1], T2, F1=0.1, F2=0.1)


def test_export_study_names_and_records(tmp_path):
    """studies/export_fclib.py at level 1, configuration A: the configuration in the file name
    (A and B side by side in one --out), load, configuration, case and pair coordinates in
    the file, zero reactions at the 11 clamped pairs (zero rows of W and q)."""
    from mpi4py import MPI

    import runpy
    from pathlib import Path

    if MPI.COMM_WORLD.size > 1:
        pytest.skip("the export is serial")
    study = runpy.run_path(str(Path(__file__).parents[2] / "studies" / "export_fclib.py"))
    for config in ("A", "B"):
        assert study["main"](["--levels", "1", "--case", "d", "--config", config, "--rtol",
                              "1e-4", "--out", str(tmp_path)]) == 0
    path = tmp_path / "two_beams_k1_A_d.hdf5"
    assert path.is_file() and (tmp_path / "two_beams_k1_B_d.hdf5").is_file()
    meta = read_fclib_metadata(path)
    assert meta["configuration"] == "A" and meta["case"] == "d"
    assert meta["load_p_Pa"].tolist() == [1e6]
    points = meta["contact_points_m"]
    assert points.shape == (231, 3) and np.allclose(points[:, 2], 1.0)
    problem = read_fclib_local(path)
    r, _ = read_fclib_solution(path)
    free = problem.free_contacts()
    assert free.sum() == 11 and np.allclose(points[free, 0], 0.0)  # the clamped edge x = 0
    assert np.all(r.reshape(-1, 3)[free] == 0.0) and r.reshape(-1, 3)[~free, 0].min() > 0
    assert not read_fclib_local(tmp_path / "two_beams_k1_B_d.hdf5").free_contacts().any()
