"""Export of the condensed (local, Delassus) contact problem in the FCLIB HDF5 format.

FCLIB (https://github.com/FrictionalContactLibrary/fclib) is the exchange format of the
frictional-contact community; Siconos' fc3d solvers and others read it. Its *local* problem
with n_c contacts in spacedim 3 is: find u, r ∈ R^{3 n_c} with

    u = W r + q,   K*_μ ∋ u + [μ_α ‖u_T^α‖, 0, 0]_α  ⊥  r ∈ K_μ,
    K_μ = Π_α {r^α : ‖r_T^α‖ ≤ μ_α r_N^α},

unknowns ordered per contact (normal first, then the two tangential components), u_N ≥ 0
meaning separation, r_N ≥ 0 compression. The term μ‖u_T‖ is De Saxcé's modification that turns
Coulomb's law into a complementarity problem over the cone and its dual.

Condensation. With the primal equilibrium K u = f - Nᵀλ_ν - T1ᵀλ_t1 - T2ᵀλ_t2 and
non-penetration N u ≤ 0, let H have per contact r the rows [-N_r; T1_r; T2_r] (so the FCLIB
normal gap is -N u ≥ 0). Then the contact velocity (here: displacement) is

    H u = H K⁻¹ Hᵀ r + H K⁻¹ f,   r = (λ_ν, -λ_t1, -λ_t2) per contact,

since Hᵀ r = -Nᵀλ_ν - T1ᵀλ_t1 - T2ᵀλ_t2. So W = H K⁻¹ Hᵀ (symmetric positive semidefinite)
and q = H K⁻¹ f. The tangential sign flip makes r_t oppose sliding, as FCLIB expects.

Orthotropic to isotropic. Our cone is ‖F_r⁻¹ r_t‖ ≤ r_N with F_r = diag(F1_r, F2_r). Put
S_r = diag(1, F1_r, F2_r) and r = S r̂: then r̂_t = F⁻¹ r_t and the cone is ‖r̂_t‖ ≤ r̂_N, an
isotropic cone with μ = 1. The velocity paired with r̂ is û = S u, because r̂ᵀû = rᵀu, so the
maximal-dissipation law -r_tᵀu_t = r_N ‖F u_t‖ reads -r̂_tᵀû_t = r̂_N ‖û_t‖: Coulomb's law with
μ = 1. Multiplying u = W r + q by S gives û = (S W S) r̂ + S q. The file holds Ŵ = S W S,
q̂ = S q and μ = 1; the unscaled W, q and the scaling are kept on the problem (and in an extra
``/orthofric`` group the FCLIB reader ignores) so that results map back by r = S r̂. A zero
friction coefficient gives zero rows of Ŵ: r̂_t is then arbitrary and r_t = S r̂ is zero.

HDF5 layout, written as FCLIB's reader (``fclib_read_local``, ``read_matrix``,
``read_local_vectors``, ``read_problem_info``, ``read_solution``) reads it. Source read:
FrictionalContactLibrary/fclib on GitHub, ``src/fclib.h`` at commit b8845f7 (the header-only
implementation: struct fclib_local, fclib_matrix, fclib_info, fclib_solution and their HDF5
I/O) and ``src/fclib.c`` at 8d03864 (same layout), plus the merit function (``fcmer.c``).
Very old fclib.c revisions wrote absolute paths ("/nzmax") and q as "a"; we follow the layout
of the current reader. Integers are HDF5 native int (int32), reals double,
every scalar a rank-1 dataset of length 1 (as written by H5LTmake_dataset_int/double), strings
scalar fixed-length null-terminated C strings (as H5LTmake_dataset_string writes them)::

    /fclib_local/spacedim         int32 (1,)       3
    /fclib_local/W/nzmax          int32 (1,)       number of stored entries
    /fclib_local/W/m, /W/n        int32 (1,)       3 n_c
    /fclib_local/W/nz             int32 (1,)       -1: compressed sparse column
    /fclib_local/W/p              int32 (n+1,)     column pointers
    /fclib_local/W/i              int32 (nzmax,)   row indices
    /fclib_local/W/x              float64 (nzmax,) values
    /fclib_local/W/comment        string           (matrix info, optional as a group)
    /fclib_local/W/conditioning   float64 (1,)     λ_max / λ_min of W (inf if singular)
    /fclib_local/W/determinant    float64 (1,)     det W (may under- or overflow)
    /fclib_local/W/rank           int32 (1,)       numerical rank
    /fclib_local/vectors/q        float64 (3 n_c,)
    /fclib_local/vectors/mu       float64 (n_c,)
    /fclib_local/info/title, description, math_info   strings
    /solution/u, /solution/r      float64 (3 n_c,) (optional; FCLIB variables û, r̂)
    /orthofric/scale              float64 (n_c, 3) diag of S_r   (orthofric only)
    /orthofric/q                  float64 (3 n_c,) unscaled q    (orthofric only)
    /orthofric/W                  float64 dense    unscaled W, only if some scale is zero
    /orthofric/metadata/<key>     string or float64 what the problem is (load, case, points)

Note that the vectors live in the ``vectors`` subgroup, not directly under ``/fclib_local``,
and W is compressed by columns (FCLIB's merit function multiplies with it as a CSparse
column-compressed matrix). No V, R, s (no equality constraints) are written.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass

import h5py
import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
import scipy.sparse.linalg as spla

log = logging.getLogger(__name__)


SPACEDIM = 3


@dataclass(frozen=True)
class FclibInfo:
    """Problem description stored in ``/fclib_local/info`` (FCLIB's struct fclib_info)."""

    title: str = "orthofric contact problem"
    description: str = (
        "Condensed (Delassus) contact problem of 3D linear elasticity with orthotropic "
        "Coulomb friction, exported by orthofric; orthotropy scaled to mu = 1."
    )
    math_info: str = "W symmetric positive semidefinite"


@dataclass(frozen=True)
class CondensedProblem:
    """The local contact problem u = W r + q in FCLIB variables, with the map back.

    Attributes:
        W: scaled Delassus matrix Ŵ = S W S, dense (3 n_c, 3 n_c), per-contact ordering.
        q: scaled free velocity q̂ = S q, (3 n_c,).
        mu: friction coefficients of the isotropic FCLIB cones, (n_c,); ones after scaling.
        scale: diagonals (1, F1_r, F2_r) of S_r, (n_c, 3).
        W_unscaled: W = H K⁻¹ Hᵀ, (3 n_c, 3 n_c).
        q_unscaled: q = H K⁻¹ f, (3 n_c,).
    """

    W: np.ndarray
    q: np.ndarray
    mu: np.ndarray
    scale: np.ndarray
    W_unscaled: np.ndarray
    q_unscaled: np.ndarray

    @property
    def n_contacts(self) -> int:
        """Number of contacts n_c."""
        return self.mu.shape[0]

    def unscale(self, r_hat: np.ndarray) -> np.ndarray:
        """Map an FCLIB reaction r̂ back to r = S r̂ = (λ_ν, -λ_t1, -λ_t2) per contact."""
        r_hat = _check_vector(r_hat, 3 * self.n_contacts, "r_hat")
        return self.scale.ravel() * r_hat

    def to_multipliers(self, r_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Contact multipliers (λ_ν (n_c,), λ_t (n_c, 2)) of an FCLIB reaction r̂."""
        r = self.unscale(r_hat).reshape(-1, 3)
        return r[:, 0].copy(), -r[:, 1:]

    def free_contacts(self) -> np.ndarray:
        """(n_c,) mask of the contacts whose three rows of Ŵ and q̂ are zero: the problem
        leaves their reaction free (e.g. pairs whose two nodes are clamped)."""
        rows = (~self.W.any(axis=1) & (self.q == 0.0)).reshape(-1, 3)
        return rows.all(axis=1)

    def from_multipliers(self, lam_n: np.ndarray, lam_t: np.ndarray) -> np.ndarray:
        """FCLIB reaction r̂ = S⁻¹ (λ_ν, -λ_t) of orthofric's multipliers.

        Where a friction coefficient is zero, r̂_t is set to zero (any value maps to r_t = 0);
        at the ``free_contacts`` the whole r̂ is set to zero (any cone point solves the
        problem there; zero is the one choice that does not depend on the solver's path).
        """
        nc = self.n_contacts
        lam_n = _check_vector(lam_n, nc, "lam_n")
        lam_t = np.asarray(lam_t, dtype=float)
        if lam_t.shape != (nc, 2):
            raise ValueError(f"lam_t must have shape ({nc}, 2), got {lam_t.shape}")
        r = np.column_stack([lam_n, -lam_t])
        with np.errstate(divide="ignore", invalid="ignore"):
            r_hat = np.where(self.scale > 0, r / self.scale, 0.0)
        r_hat[self.free_contacts()] = 0.0
        return r_hat.ravel()


def _check_vector(v: np.ndarray, size: int, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape != (size,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite array of shape ({size},), got {v.shape}")
    return v


def _coefficient(F: float | np.ndarray, m: int, name: str) -> np.ndarray:
    F = np.asarray(F, dtype=float)
    if F.ndim > 1 or (F.ndim == 1 and F.shape != (m,)):
        raise ValueError(f"{name} must be a scalar or of shape ({m},), got {F.shape}")
    F = np.broadcast_to(F, (m,)).copy()
    if not np.all(np.isfinite(F)) or np.any(F < 0):
        raise ValueError(f"{name} must be finite and non-negative")
    return F


def contact_operator(N: sp.spmatrix, T1: sp.spmatrix, T2: sp.spmatrix) -> sp.csr_matrix:
    """H with per-contact interleaved rows [-N_r; T1_r; T2_r], (3 m, n), in CSR."""
    if not (N.shape == T1.shape == T2.shape):
        raise ValueError(f"N, T1, T2 must have equal shapes, got {N.shape}, {T1.shape}, "
                         f"{T2.shape}")
    m = N.shape[0]
    stacked = sp.vstack([-sp.csr_matrix(N), sp.csr_matrix(T1), sp.csr_matrix(T2)], format="csr")
    order = np.arange(3 * m).reshape(3, m).T.ravel()  # row 3r + k <- block k, row r
    return stacked[order]


def condense_contact(
    K: sp.spmatrix,
    f: np.ndarray,
    N: sp.spmatrix,
    T1: sp.spmatrix,
    T2: sp.spmatrix,
    F1: float | np.ndarray,
    F2: float | np.ndarray,
    block: int = 256,
) -> CondensedProblem:
    """Condense the primal contact problem onto the contact unknowns in FCLIB's form.

    Factorises K once (scipy's SuperLU in symmetric mode) and solves for the columns of Hᵀ in
    blocks; W is dense, fine for m up to a few thousand contacts. Serial, process-local.

    Args:
        K: symmetric positive definite stiffness, Dirichlet dofs eliminated, n x n.
        f: load vector, (n,).
        N, T1, T2: contact operators, m x n (N u ≤ 0 is non-penetration).
        F1, F2: friction coefficients along t1, t2, ≥ 0, scalars or (m,).
        block: number of right-hand sides per solve.

    Returns:
        The scaled problem (Ŵ, q̂, μ = 1) with the unscaled W, q and the scaling.
    """
    n = K.shape[0]
    if K.ndim != 2 or K.shape != (n, n):
        raise ValueError(f"K must be square, got shape {K.shape}")
    f = _check_vector(f, n, "f")
    for name, op in (("N", N), ("T1", T1), ("T2", T2)):
        if op.ndim != 2 or op.shape[1] != n:
            raise ValueError(f"{name} must have {n} columns, got shape {op.shape}")
    if int(block) != block or block < 1:
        raise ValueError(f"block must be a positive integer, got {block!r}")
    H = contact_operator(N, T1, T2)
    m = N.shape[0]
    F1 = _coefficient(F1, m, "F1")
    F2 = _coefficient(F2, m, "F2")

    # K is SPD: symmetric ordering, no pivoting (about 4x faster than the defaults on 3D grids).
    lu = spla.splu(sp.csc_matrix(K, dtype=float), permc_spec="MMD_AT_PLUS_A",
                   diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    Ht = H.T.tocsc()
    W = np.empty((3 * m, 3 * m))
    for start in range(0, 3 * m, block):
        stop = min(start + block, 3 * m)
        X = lu.solve(Ht[:, start:stop].toarray())
        W[:, start:stop] = H @ X
    W = 0.5 * (W + W.T)
    q = H @ lu.solve(f)
    log.info("condensed %d contacts from %d dofs", m, n)

    scale = np.column_stack([np.ones(m), F1, F2])
    s = scale.ravel()
    return CondensedProblem(
        W=s[:, None] * W * s[None, :],
        q=s * q,
        mu=np.ones(m),
        scale=scale,
        W_unscaled=W,
        q_unscaled=q,
    )


def _write_int(group: h5py.Group, name: str, value: int | np.ndarray) -> None:
    group.create_dataset(name, data=np.atleast_1d(np.asarray(value, dtype=np.int32)))


def _write_double(group: h5py.Group, name: str, value: float | np.ndarray) -> None:
    group.create_dataset(name, data=np.atleast_1d(np.asarray(value, dtype=np.float64)))


def _write_string(group: h5py.Group, name: str, text: str) -> None:
    """Scalar fixed-length null-terminated string, the type H5LTmake_dataset_string writes."""
    data = text.encode("utf-8") + b"\0"
    tid = h5py.h5t.C_S1.copy()
    tid.set_size(len(data))
    tid.set_strpad(h5py.h5t.STR_NULLTERM)
    space = h5py.h5s.create(h5py.h5s.SCALAR)
    dset = h5py.h5d.create(group.id, name.encode(), tid, space)
    dset.write(h5py.h5s.ALL, h5py.h5s.ALL, np.array(data, dtype=f"S{len(data)}"), mtype=tid)


def _read_string(group: h5py.Group, name: str) -> str:
    raw = group[name][()]
    return (raw if isinstance(raw, bytes) else bytes(raw)).split(b"\0", 1)[0].decode("utf-8")


def _matrix_info(W: np.ndarray) -> tuple[float, float, int]:
    """Conditioning λ_max/λ_min, determinant and numerical rank of a symmetric W."""
    ev = np.linalg.eigvalsh(W)
    lmax = float(np.abs(ev).max()) if ev.size else 0.0
    tol = W.shape[0] * np.finfo(float).eps * lmax
    rank = int(np.sum(ev > tol))
    lmin = float(ev.min()) if ev.size else 0.0
    cond = lmax / lmin if lmin > tol else float("inf")
    det = float(np.prod(ev)) if rank == W.shape[0] else 0.0
    return cond, det, rank


def write_fclib_local(
    path: str | os.PathLike,
    problem: CondensedProblem,
    solution: np.ndarray | None = None,
    info: FclibInfo | None = None,
    matrix_info: bool = True,
    metadata: Mapping[str, str | float | npt.ArrayLike] | None = None,
) -> None:
    """Write the problem as an FCLIB local problem (file created or truncated).

    Args:
        path: HDF5 file to write.
        problem: the condensed problem; its scaled W, q, mu are the FCLIB data.
        solution: optional FCLIB reaction r̂, (3 n_c,); û = Ŵ r̂ + q̂ is written with it.
        info: title, description and math_info; a default description if None.
        matrix_info: also write W's comment, conditioning, determinant and rank (costs an
            eigen-decomposition of W).
        metadata: what the problem is, written under ``/orthofric/metadata`` (strings as
            strings, numbers and arrays as float64), e.g. the load, configuration, case and
            the contact points; :func:`read_fclib_metadata` reads it back.
    """
    nc = problem.n_contacts
    n3 = 3 * nc
    if problem.W.shape != (n3, n3) or problem.q.shape != (n3,):
        raise ValueError(f"problem W, q have shapes {problem.W.shape}, {problem.q.shape}, "
                         f"expected ({n3}, {n3}), ({n3},)")
    if solution is not None:
        solution = _check_vector(solution, n3, "solution")
    info = FclibInfo() if info is None else info

    Wc = sp.csc_matrix(problem.W)
    Wc.eliminate_zeros()
    Wc.sort_indices()
    if Wc.nnz >= np.iinfo(np.int32).max:
        raise ValueError(f"problem W has {Wc.nnz} entries, beyond FCLIB's int32 indices")

    with h5py.File(path, "w") as h5:
        local = h5.create_group("fclib_local")
        _write_int(local, "spacedim", SPACEDIM)
        g = local.create_group("W")
        _write_int(g, "nzmax", Wc.nnz)
        _write_int(g, "m", n3)
        _write_int(g, "n", n3)
        _write_int(g, "nz", -1)  # compressed columns
        _write_int(g, "p", Wc.indptr)
        _write_int(g, "i", Wc.indices)
        _write_double(g, "x", Wc.data)
        if matrix_info:
            cond, det, rank = _matrix_info(problem.W)
            _write_string(g, "comment", "Delassus matrix S H K^-1 H^T S of orthofric")
            _write_double(g, "conditioning", cond)
            _write_double(g, "determinant", det)
            _write_int(g, "rank", rank)
        vec = local.create_group("vectors")
        _write_double(vec, "q", problem.q)
        _write_double(vec, "mu", problem.mu)
        g = local.create_group("info")
        _write_string(g, "title", info.title)
        _write_string(g, "description", info.description)
        _write_string(g, "math_info", info.math_info)
        if solution is not None:
            g = h5.create_group("solution")
            _write_double(g, "u", problem.W @ solution + problem.q)
            _write_double(g, "r", solution)
        g = h5.create_group("orthofric")
        _write_double(g, "scale", problem.scale)
        _write_double(g, "q", problem.q_unscaled)
        if np.any(problem.scale == 0):
            _write_double(g, "W", problem.W_unscaled)
        meta = g.create_group("metadata")
        for key, value in (metadata or {}).items():
            if isinstance(value, str):
                _write_string(meta, key, value)
            else:
                _write_double(meta, key, value)
    log.info("wrote FCLIB local problem with %d contacts, %d entries of W, to %s",
             nc, Wc.nnz, path)


def _read_matrix(group: h5py.Group) -> np.ndarray:
    """Dense array of an FCLIB matrix group in any of its three layouts."""
    nzmax = int(group["nzmax"][0])
    m, n, nz = int(group["m"][0]), int(group["n"][0]), int(group["nz"][0])
    p, i, x = group["p"][:], group["i"][:], group["x"][:]
    if nz == -1:
        mat = sp.csc_matrix((x[:nzmax], i[:nzmax], p), shape=(m, n))
    elif nz == -2:
        mat = sp.csr_matrix((x[:nzmax], i[:nzmax], p), shape=(m, n))
    elif nz >= 0:  # triplet: p row indices, i column indices (FCLIB's fclib_matrix comment)
        mat = sp.coo_matrix((x[:nz], (p[:nz], i[:nz])), shape=(m, n))
    else:
        raise ValueError(f"unknown FCLIB matrix layout nz = {nz}")
    return mat.toarray()


def read_fclib_local(path: str | os.PathLike) -> CondensedProblem:
    """Read an FCLIB local problem (spacedim 3, no V/R part).

    Files written by orthofric also give back the unscaled W, q and the scaling; for any other
    FCLIB file the scaling is the identity with scale = (1, 1, 1) and μ taken from the file.
    """
    with h5py.File(path, "r") as h5:
        if "fclib_local" not in h5:
            raise ValueError(f"path {path!s} holds no /fclib_local problem")
        local = h5["fclib_local"]
        spacedim = int(local["spacedim"][0])
        if spacedim != SPACEDIM:
            raise ValueError(f"path {path!s}: spacedim {spacedim} unsupported, need 3")
        if "V" in local or "R" in local:
            raise ValueError(f"path {path!s}: mixed local problems (V, R) are unsupported")
        W = _read_matrix(local["W"])
        q = local["vectors/q"][:]
        mu = local["vectors/mu"][:]
        nc = mu.shape[0]
        if W.shape != (3 * nc, 3 * nc) or q.shape != (3 * nc,):
            raise ValueError(f"path {path!s}: W {W.shape}, q {q.shape}, mu {mu.shape} "
                             "are inconsistent")
        extra = h5.get("orthofric")
        if extra is not None:
            scale = extra["scale"][:].reshape(nc, 3)
            q_unscaled = extra["q"][:]
            if "W" in extra:
                W_unscaled = extra["W"][:]
            else:
                s = scale.ravel()
                W_unscaled = W / np.outer(s, s)
        else:
            scale = np.ones((nc, 3))
            W_unscaled, q_unscaled = W.copy(), q.copy()
    return CondensedProblem(W=W, q=q, mu=mu, scale=scale, W_unscaled=W_unscaled,
                            q_unscaled=q_unscaled)


def read_fclib_metadata(path: str | os.PathLike) -> dict[str, str | np.ndarray]:
    """The ``metadata`` a file was written with (empty for files from elsewhere)."""
    out: dict[str, str | np.ndarray] = {}
    with h5py.File(path, "r") as h5:
        meta = h5.get("orthofric/metadata")
        for key in meta or ():
            out[key] = (_read_string(meta, key) if meta[key].dtype.kind == "S"
                        else meta[key][:])
    return out


def read_fclib_solution(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray] | None:
    """The stored FCLIB solution (r̂, û) of a file, or None if it has no /solution group."""
    with h5py.File(path, "r") as h5:
        if "solution" not in h5:
            return None
        return h5["solution/r"][:], h5["solution/u"][:]


def _project_cone(x: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Projection of rows (x_N, x_T) of x, (n_c, 3), onto the cones ‖x_T‖ ≤ μ x_N."""
    xn = x[:, 0]
    nt = np.linalg.norm(x[:, 1:], axis=1)
    out = np.zeros_like(x)
    polar = mu * nt <= -xn  # projects to the apex
    inside = ~polar & (nt <= mu * xn)
    out[inside] = x[inside]
    side = ~polar & ~inside
    t = (xn[side] + mu[side] * nt[side]) / (1.0 + mu[side] ** 2)
    out[side, 0] = t
    out[side, 1:] = (mu[side] * t / nt[side])[:, None] * x[side, 1:]
    return out


def fclib_residual(problem: CondensedProblem, r: np.ndarray, rho: float = 1.0) -> float:
    """Natural-map residual of Coulomb's law in FCLIB's form, ‖φ(r)‖₂.

    φ(r) per contact = r - P_{K_μ}(r - ρ (u + μ‖u_T‖ e_N)), u = Ŵ r + q̂ (De Saxcé's modified
    velocity); φ = 0 exactly at solutions. With ρ = 1 this is the quantity FCLIB's MERIT_1
    (``fcmer.c``) sums; that merit value is this residual divided by 1 + ‖q̂‖^{1/2}.

    Args:
        problem: the FCLIB problem (its scaled W, q, mu are used).
        r: FCLIB reaction r̂, (3 n_c,).
        rho: positive step of the natural map.
    """
    nc = problem.n_contacts
    r = _check_vector(r, 3 * nc, "r")
    if not rho > 0:
        raise ValueError(f"rho must be positive, got {rho!r}")
    u = (problem.W @ r + problem.q).reshape(nc, 3)
    R = r.reshape(nc, 3)
    mod = u.copy()
    mod[:, 0] += problem.mu * np.linalg.norm(u[:, 1:], axis=1)
    phi = R - _project_cone(R - rho * mod, problem.mu)
    return float(np.linalg.norm(phi))
