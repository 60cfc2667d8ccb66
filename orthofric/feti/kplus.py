"""The generalised inverse K⁺ of each floating subdomain and the factory that makes one per
group of identical subdomains (``SubdomainSolvers``): the factorisations, how F applies K⁺ on
the surface Γ (a dense block S = (K⁺)_ΓΓ, or sparse solves), the kernels R and the loads of
this rank's subdomains.

How each group pays for K⁺ (``KPLUS_METHODS``, the ``kplus`` option): "dense" keeps S and F
applies it by one GEMM over the group's members (the identical cubes of the two beams: S is
shared by hundreds of members); "sparse" keeps only a sparse Cholesky factor of K + ρEEᵀ and F
applies K⁺ by solves with right-hand sides supported on Γ (a gmsh mesh cut by SCOTCH: every
subdomain its own group, where S would cost 8 n_Γ² bytes and its forming a partial
factorisation with a dense Schur block); "auto" chooses per group by the cost model
``kplus_cost``. Where S is kept it comes from MUMPS's Schur complement, beside a sparse factor
for K⁺f and the recovery.

``with BLAS_THREADS():`` gives the dense kernels OpenBLAS threads (one by default, and one
outside them).
"""

from __future__ import annotations

from mpi4py import MPI

import ctypes
import functools
import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.linalg.blas
import scipy.sparse as sp
import scipy.sparse.linalg

from orthofric._blas import BLAS_THREADS
from orthofric.fem.elasticity import assemble_stiffness
from orthofric.fem.mesh import sorted_lookup
from orthofric.feti.decomposition import Decomposition
from orthofric.feti.precision import resolve, s_seconds, single_bytes
from orthofric.feti.tearing import coupled_columns
from orthofric.profiling import timed

log = logging.getLogger(__name__)


DENSE_MAX_DOFS = 6000
"""``GeneralisedInverse`` "auto" factorises densely up to this many dofs (LAPACK Cholesky,
BLAS-3), beyond by MUMPS's Schur complement ("partial"): the dense one is the reference the
tests and benchmarks compare with. ``SubdomainSolvers`` forms every S by MUMPS's Schur complement
("partial": at level 1 half the set-up and 0.1 GB less than the dense factor)."""

KPLUS_METHODS = ("auto", "dense", "sparse", "schur")
"""The ``kplus`` option: "dense" S for every group, "sparse" solves for every group, "schur"
(the sparse factor and S on the Γ dofs B touches, formed by MUMPS's Schur complement) for
every group, or "auto" (``kplus_cost`` per group)."""

# ---- the cost model ------------------------------------------------------------------------
# Rates measured on this 2-core machine (shared with other engineers; load average 1.6-2.2 while
# measuring), one BLAS thread, 21 Dec 2026, best of 7 (``studies/benchmark_kplus.py --rates``
# for the cube): the GEMM Z = W S with S of n_Γ = 1806 (the two beams' cube) for W of m rows,
# and the solves with the CHOLMOD factor of K + ρEEᵀ of that cube (3,993 dofs, 1.11e6 factor
# entries: 1.44 ms for one right-hand side) and of a SCOTCH subdomain of examples/punch refined
# to h = 0.2/6 (5,313 dofs, 1.54e6 entries: 3.24 ms, its factor no longer in cache) for m
# right-hand sides on Γ. Per-F time of a group of m members: dense 2 m n_Γ² / GEMM_RATE(m);
# sparse m * entries * SOLVE_TIME(m), both interpolated in log m, constant beyond the table.
GEMM_RATE = {1: 3.6e9, 2: 3.3e9, 4: 5.8e9, 8: 10.0e9, 16: 15.2e9, 32: 22.3e9, 64: 26.7e9,
             256: 31.2e9}
"""Flop/s of the dense product W (m x n_Γ) S (n_Γ x n_Γ), by m (OpenBLAS DGEMM, one thread)."""
SOLVE_TIME = {1: 3.0e-9, 2: 3.0e-9, 4: 1.21e-9, 8: 0.69e-9, 16: 0.53e-9, 32: 0.42e-9,
              64: 0.42e-9}
"""Seconds per factor entry and right-hand side of the forward + backward solve, by the number
of right-hand sides m (CHOLMOD through PETSc; m ≥ 4 from the cube, where the cube and the punch
subdomain agreed within 15 %; m = 1, 2, solved one column at a time (faster here than
CHOLMOD's two-column block): 1.3e-9 on the cube, 2.1e-9 on the punch subdomain alone. Inside
the F applications of ``benchmark_kplus.py`` (20 such subdomains one after the other at
h = 0.2/10, the factors no longer in cache) the solve phase ran 1.27x slower than with S where
2.1e-9 predicted the solves 1.3x faster; 3.0e-9 (1.4x slower) is taken. Under load (other
engineers' jobs) single solves varied 1.5-5.7e-9 where the GEMV held within 2x."""
SPARSE_SOLVER: str | None = None
"""The sparse Cholesky of the "sparse" method (a PETSc solver type); None: CHOLMOD where PETSc
has it (SuiteSparse), else MUMPS. Measured as the rates above: CHOLMOD factorised the cube in
0.082 s against MUMPS's 0.087 s and the punch subdomain in 0.109 s against 0.145 s, with
25 % fewer entries (1.11e6 against 1.47e6 on the cube), and solved one right-hand side in
1.44 ms against 3.16 ms (the cube), 3.24 ms against 4.79 ms (the punch subdomain)."""
SYMV_RATE = 6.0e9
"""Flop/s (2 n² per product) of the DSYMV that applies the S of "schur" to one row: twelve
symmetric S of n = 1100 out of cache, one after the other, 4.8 ms against 8.0 ms by DGEMV
(3.6e9, ``GEMM_RATE[1]``); it reads one triangle. Measured 21 Dec 2026, load 3-4."""
SCHUR_FACTOR_TIME = 4.0e-8
"""Seconds per factor entry of MUMPS's factorisation with a Schur block (``schur_inverse``):
0.097-0.159 s for the 5.5k-dof punch subdomains (2.2-2.6e6 MUMPS entries, 1.1-1.3e6 CHOLMOD
ones, whose count the model is given; measured 21 Dec 2026, 1 rank, load 0.5)."""
SCHUR_DENSE_RATE = 1.0e10
"""Flop/s of inverting the Schur complement (dpotrf + dpotri, n³ flops): 0.02-0.12 s for
n = 670-1,280 there."""
F_APPLICATIONS = 200
"""F applications a solve is assumed to take when the set-up of "schur" is weighed against
its gain per application (measured 118-465 on the examples and the refined punch)."""
SCHUR_MIN_ENTRIES = 200_000
""""auto" keeps the sparse solves of a subdomain whose factor has fewer entries (1.6 MB):
they run from cache, several times faster than ``SOLVE_TIME`` says, so S would gain a few µs
per F (examples/half_cylinder, six subdomains of 321-426 dofs: 0.15 ms per F by solves,
0.05 ms with S, against the model's 1 ms), not worth its memory."""
SCHUR_MAX_RATIO = 1.5
""""auto" keeps the S of "schur" only if it takes at most this many times its factor's bytes
(the factor is kept beside it)."""
DENSE_MAX_BYTES = 2**30
""""auto" never keeps an S larger than this (1 GiB: n_Γ ≈ 11,600), whatever the time."""


FILL = 17.5
"""Entries of the sparse Cholesky factor of a 3D subdomain of n dofs, about FILL n^(4/3)
(CHOLMOD's nested dissection; measured: the two beams' cube, 3,993 dofs, 1.11e6 entries: 17.5;
a SCOTCH subdomain of examples/punch refined, 5,313 dofs, 1.54e6: 16.6). The memory estimate
uses it before anything is factorised."""
BASE_BYTES = int(0.35 * 2**30)
"""A rank's memory before the set-up: the interpreter, numpy/scipy, dolfinx, PETSc, gmsh
(measured 0.3-0.35 GB at import)."""
BYTES_PER_DOF = 1000
"""Memory per primal dof of a rank beside K⁺: its mesh piece, loads, the dual's vectors and
the recovery (examples/punch refined to 196k dofs: 0.86 GB peak with 0.33 GB of factors)."""


def _rate(table: dict[int, float], m: int) -> float:
    """``table`` interpolated in log m (constant beyond its first and last m)."""
    keys = np.array(sorted(table), dtype=float)
    return float(np.interp(np.log(max(m, 1)), np.log(keys), [table[int(k)] for k in keys]))


@dataclass(frozen=True)
class KplusCost:
    """What one group's K⁺ costs each way (``kplus_cost``): seconds per F application, bytes
    kept and, for "schur", the seconds of forming S; the method chosen ("dense", "sparse" or
    "schur").

    ``members`` is the group's count over all ranks, so that the choice, and with it the
    rounding and the iterations, does not depend on the number of ranks. ``n_coupled``: the
    Γ dofs a row of B can touch (``tearing.coupled_columns``; n_Γ for a group of several
    members), the size of the S of "schur"."""

    n_dofs: int
    n_gamma: int
    members: int
    factor_entries: int
    time_dense: float
    time_sparse: float
    bytes_dense: int
    bytes_sparse: int
    method: str
    n_coupled: int = 0
    time_schur: float = 0.0
    bytes_schur: int = 0
    setup_schur: float = 0.0

    @property
    def time(self) -> float:
        """Seconds per F application of the method chosen."""
        return {"dense": self.time_dense, "sparse": self.time_sparse,
                "schur": self.time_schur}[self.method]

    @property
    def nbytes(self) -> int:
        """Bytes kept by the method chosen."""
        return {"dense": self.bytes_dense, "sparse": self.bytes_sparse,
                "schur": self.bytes_schur}[self.method]


def kplus_cost(n_dofs: int, n_gamma: int, members: int, factor_entries: int,
               method: str = "auto", n_coupled: int | None = None) -> KplusCost:
    """The cost model of one group. For a group of several members (identical subdomains)
    "dense" where

    - time: one GEMM of the members against S is faster per F application than their solves
      with the sparse factor (``GEMM_RATE``, ``SOLVE_TIME``), and
    - memory: S, shared by the group's members, takes at most one factor per member
      (8 n_Γ² ≤ members * 8 entries) and at most ``DENSE_MAX_BYTES``;

    "sparse" otherwise. A lone subdomain (a gmsh mesh cut by SCOTCH) never keeps the S of its
    whole Γ (n_Γ² is 4x its factor's entries on the punch's), but "schur" where

    - time: the DSYMV with S on its ``n_coupled`` dofs (``SYMV_RATE``), plus forming S
      (``schur_setup``) spread over ``F_APPLICATIONS`` applications, is faster than the two
      triangular solves with the whole factor (B touches 43 % of Γ on the refined punch's
      subdomains at n = 8, 80 % at n = 12: S of 0.3-1.4x the factor's entries; F 5.5x
      faster at n = 8, 3x at n = 12, BENCHMARKS.md), and
    - memory: S takes at most ``SCHUR_MAX_RATIO`` factors (the factor is kept for K⁺f and
      the recovery) and at most ``DENSE_MAX_BYTES``, and the factor has at least
      ``SCHUR_MIN_ENTRIES``;

    "sparse" otherwise. ``method`` "dense", "sparse" or "schur" overrides the choice (the costs
    are reported all the same)."""
    if method not in KPLUS_METHODS:
        raise ValueError(f"kplus: expected one of {list(KPLUS_METHODS)}, got {method!r}")
    m = max(int(members), 1)
    n_b = n_gamma if n_coupled is None or m > 1 else int(n_coupled)
    t_dense = 2.0 * m * n_gamma**2 / _rate(GEMM_RATE, m)
    t_sparse = m * factor_entries * _rate(SOLVE_TIME, m)
    t_schur = 2.0 * m * n_b**2 / (SYMV_RATE if m == 1 else _rate(GEMM_RATE, m))
    setup = schur_setup(factor_entries, n_b)
    s_bytes = 8 * n_gamma**2
    factor_bytes = 8 * int(factor_entries)
    if method == "auto":
        if m > 1:
            fits = s_bytes <= min(m * factor_bytes, DENSE_MAX_BYTES)
            method = "dense" if t_dense < t_sparse and fits else "sparse"
        else:
            fits = 8 * n_b**2 <= min(SCHUR_MAX_RATIO * factor_bytes, DENSE_MAX_BYTES)
            pays = (t_schur + setup / F_APPLICATIONS < t_sparse
                    and factor_entries >= SCHUR_MIN_ENTRIES)
            method = "schur" if fits and pays else "sparse"
    return KplusCost(int(n_dofs), int(n_gamma), m, int(factor_entries), t_dense, t_sparse,
                     s_bytes + factor_bytes, factor_bytes, method, int(n_b), t_schur,
                     8 * n_b**2 + factor_bytes, setup)


def estimated_entries(n_dofs: int) -> int:
    """Entries of the sparse Cholesky factor of a 3D subdomain of n dofs (``FILL``)."""
    return int(FILL * n_dofs ** (4 / 3))


def _lone_choice(n_dofs: int, n_gamma: int, members: int, n_coupled: int, kplus: str
                 ) -> KplusCost | None:
    """The cost model's figures where the method is known before factorising: a lone
    subdomain under "auto" (the factor's entries estimated, ``estimated_entries``), every
    group under "schur"; None where the factor's entries decide ("sparse", or "auto" for a
    group of several members)."""
    if kplus == "schur" or (kplus == "auto" and members == 1):
        return kplus_cost(n_dofs, n_gamma, members, estimated_entries(n_dofs), kplus,
                          n_coupled)
    return None


FACTOR_TIME = 7.0e-8
"""Seconds per factor entry of the sparse Cholesky (CHOLMOD factorised the 5,313-dof punch
subdomain, 1.54e6 entries, in 0.109 s: ``SPARSE_SOLVER``)."""


def subdomain_cost(n_dofs: int, n_coupled: int) -> float:
    """Estimated seconds a lone subdomain of ``n_dofs`` dofs, ``n_coupled`` of them touched
    by B, costs its rank: the set-up of the method ``kplus_cost`` picks ("schur": S and the
    sparse factor; "sparse": the factor) and ``F_APPLICATIONS`` F applications. What the
    ranks' blocks of subdomains are balanced by (``decomposition.balanced_ranges``)."""
    cost = _lone_choice(n_dofs, n_coupled, 1, n_coupled, "auto")
    setup = (cost.factor_entries * FACTOR_TIME
             + (cost.setup_schur if cost.method == "schur" else 0.0))
    return setup + F_APPLICATIONS * cost.time


def schur_setup(factor_entries: int, n_coupled: int) -> float:
    """Seconds to form the S of "schur" (``schur_inverse``): MUMPS's partial factorisation
    (``SCHUR_FACTOR_TIME`` per entry of the whole factor) and the dense inverse of the Schur
    complement (n³ flops at ``SCHUR_DENSE_RATE``)."""
    return factor_entries * SCHUR_FACTOR_TIME + float(n_coupled) ** 3 / SCHUR_DENSE_RATE


def regularised(stiffness: sp.spmatrix, kernel: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """A = K + ρ E Eᵀ and the fixing dofs of E (``GeneralisedInverse``): the k dofs that
    pivoted QR of Rᵀ picks, ρ the mean diagonal of K."""
    _, piv = scipy.linalg.qr(kernel.T, mode="r", pivoting=True)
    fixing = np.sort(piv[: kernel.shape[1]])
    n = stiffness.shape[0]
    reg = sp.csr_matrix((np.full(len(fixing), float(stiffness.diagonal().mean())),
                         (fixing, fixing)), shape=(n, n))
    return (sp.csr_matrix(stiffness) + reg).tocsr(), fixing


class GeneralisedInverse:
    """K⁺ = (K + ρ E Eᵀ)⁻¹ for a floating subdomain, E = six unit columns ("fixing dofs").

    Why this one: it is SPD and an exact generalised inverse. With the six dofs chosen so that
    EᵀR is non-singular (pivoted QR of Rᵀ picks the best conditioned ones), A = K + ρEEᵀ is
    SPD and A R = ρ E EᵀR, hence Eᵀ A⁻¹ E = I/ρ and K A⁻¹ K = A - 2ρEEᵀ + ρ² E (EᵀA⁻¹E) Eᵀ = K.
    ρ is the mean diagonal of K so that A is as well scaled as K.

    One factorisation of A serves everything (S or the surface solves of F, K⁺f for d, and
    primal recovery): one consistent K⁺. With the ``surface`` dofs ordered last,
    A = [[A_II, A_IΓ], [A_ΓI, A_ΓΓ]]:

    - "dense": A = L Lᵀ (LAPACK); the trailing block L_ΓΓ of L gives
      S = (A⁻¹)_ΓΓ = (L_ΓΓ L_ΓΓᵀ)⁻¹ (``dpotri``), and K⁺ b = L⁻ᵀ L⁻¹ b;
    - "sparse": a sparse Cholesky of the whole A (``SPARSE_SOLVER``), no S: F applies K⁺ on Γ
      by ``solve_surface``, and ``surface_block`` forms S by solves only when asked;
    - "partial": S from MUMPS's factorisation of A with the ``surface`` dofs as its Schur
      block (``_SparseCholesky`` with ``schur``: S is the inverted Schur complement), then
      MUMPS freed and the solves by a sparse Cholesky as "sparse" (``kplus`` "schur", where
      ``surface`` is the part of Γ that B touches);
    - "auto": "dense" up to ``DENSE_MAX_DOFS`` dofs, else "partial" (S is formed).

    Args:
        stiffness: K (n x n, sparse, symmetric positive semidefinite).
        kernel: orthonormal basis R (n x k) of the kernel of K; k = 0 for a subdomain whose
            Dirichlet dofs were eliminated from K so that it no longer floats (K is SPD).
        surface: dofs whose block S = (K⁺)[surface, surface] is wanted (``surface_block``),
            or on which ``solve_surface`` acts; S rows are in this order.
        method: "dense", "sparse", "partial" or "auto".
        factor: a "sparse" K⁺ of the same K whose factor "partial" keeps for its solves
            instead of factorising again.
    """

    METHODS = ("auto", "dense", "sparse", "partial")

    def __init__(self, stiffness: sp.spmatrix, kernel: np.ndarray,
                 surface: np.ndarray | None = None, method: str = "auto",
                 factor: GeneralisedInverse | None = None) -> None:
        if kernel.ndim != 2 or kernel.shape[0] != stiffness.shape[0]:
            raise ValueError(f"kernel: expected an ({stiffness.shape[0]}, k) basis of the "
                             f"kernel of K, got shape {kernel.shape}")
        if method not in self.METHODS:
            raise ValueError(f"method: expected one of {list(self.METHODS)}, got {method!r}")
        a, self.fixing_dofs = regularised(stiffness, kernel)
        n = stiffness.shape[0]
        self.n = n
        self.surface = (np.zeros(0, dtype=np.int64) if surface is None
                        else np.asarray(surface, dtype=np.int64))
        is_surface = np.zeros(n, dtype=bool)
        is_surface[self.surface] = True
        if is_surface.sum() != len(self.surface):
            raise ValueError("surface: dofs must be distinct")
        self._interior = np.flatnonzero(~is_surface)
        self._perm = np.concatenate([self._interior, self.surface])
        self.method = ("dense" if n <= DENSE_MAX_DOFS else "partial") if method == "auto" \
            else method
        self._schur_inv: np.ndarray | None = None
        m = len(self.surface)
        if self.method == "sparse":
            self._factor = _SparseCholesky(a.tocsr(), SPARSE_SOLVER or _sparse_solver())
            self.factor_bytes = 8 * self._factor.entries
            return
        if self.method == "partial":  # S from MUMPS, copied out; MUMPS freed before the
            # factor that solves (CHOLMOD): MUMPS kept took 40-85 MB per 5.5k-dof punch
            # subdomain against 12-26 MB for CHOLMOD's, and S is 4-14 MB
            schur = _SparseCholesky(a, "mumps", schur=self.surface)
            self._schur_inv = np.array(schur.schur_inverse)
            del schur
            if factor is not None and factor.method == "sparse" and factor.n == n:
                self._factor = factor._factor
            else:
                self._factor = _SparseCholesky(a, SPARSE_SOLVER or _sparse_solver())
            self.factor_bytes = 8 * self._factor.entries
            return
        if self.method == "dense":
            # symmetric, so the transpose is the same matrix: its F-ordered view is
            # factorised in place (a C-ordered array would be copied by LAPACK's wrapper)
            ap = a[self._perm][:, self._perm].toarray().T
            self._chol, info = scipy.linalg.lapack.dpotrf(ap, lower=1, overwrite_a=1, clean=1)
            if info != 0:
                raise np.linalg.LinAlgError(f"K + ρEEᵀ not positive definite (dpotrf {info})")
            self.factor_bytes = self._chol.nbytes
            if m:
                s, info = scipy.linalg.lapack.dpotri(self._chol[n - m:, n - m:], lower=1)
                self._schur_inv = s
        if m:
            s = np.tril(self._schur_inv)
            self._schur_inv = s + np.tril(s, -1).T  # full symmetric (dpotri fills one triangle)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """K⁺ rhs for a vector (n,) or a block of columns (n, k)."""
        b = np.asarray(rhs, dtype=float)
        if self.method in ("sparse", "partial"):
            return self._factor.solve(b)
        bp = b[self._perm]  # "dense"
        xp, info = scipy.linalg.lapack.dpotrs(self._chol, bp, lower=1)
        out = np.empty_like(b)
        out[self._perm] = xp
        return out

    def surface_single(self) -> np.ndarray | None:
        """A float32 copy of the S that ``solve_surface`` applies ("partial"; Fortran order,
        symmetric), for F_single under mixed precision; None where F applies solves."""
        if self.method != "partial":
            return None
        return np.asfortranarray(self._schur_inv, dtype=np.float32)

    def solve_surface(self, w: np.ndarray, single: np.ndarray | None = None) -> np.ndarray:
        """(K⁺)_ΓΓ applied to the rows of w (m, n_Γ), as F needs it: each row scattered into an
        n-vector on Γ, solved, gathered on Γ. Returns (m, n_Γ); the S-free path of F.
        ``single``: ``surface_single``'s float32 S, applied by SSYMV instead (mixed
        precision: half the bytes read; float32 products and sums)."""
        if single is not None:
            w32 = np.asarray(w, dtype=np.float32)
            if w32.shape[0] == 1:
                return scipy.linalg.blas.ssymv(1.0, single, w32[0], lower=1)[None]
            return w32 @ single
        w = np.asarray(w, dtype=float)
        if self.method == "partial":  # S itself: one DSYMV per row reads half of it (1.7x
            # faster than the GEMV of the whole, measured on twelve S of n = 1100 out of cache)
            s = self._schur_inv.T  # Fortran-ordered, symmetric
            if w.shape[0] == 1:
                return scipy.linalg.blas.dsymv(1.0, s, w[0], lower=1)[None]
            return w @ self._schur_inv
        rhs = np.zeros((self.n, w.shape[0]), order="F")
        rhs[self.surface] = w.T
        return self.solve(rhs)[self.surface].T

    def surface_block(self, dofs: np.ndarray | None = None) -> np.ndarray:
        """The dense block S = (K⁺)[dofs, dofs], symmetric; from the factorisation when ``dofs``
        is the construction's ``surface`` (the default) and S was formed, else by solves with
        unit columns."""
        if dofs is None or np.array_equal(np.asarray(dofs), self.surface):
            if len(self.surface) == 0:
                return np.zeros((0, 0))
            if self._schur_inv is not None:
                return self._schur_inv
            dofs = self.surface
        rhs = np.zeros((self.n, len(dofs)))
        rhs[dofs, np.arange(len(dofs))] = 1.0
        s = self.solve(rhs)[dofs]
        return 0.5 * (s + s.T)


def group_stiffness(decomp: Decomposition, grp, loads) -> tuple[sp.csr_matrix,
                                                                  sp.csr_matrix | None]:
    """K_s of a group and, if it has fixed dofs (Dirichlet "K"), K_s with them eliminated
    and the columns K_s[:, fixed] that carry their prescribed values into the load.

    Elimination keeps the dofs: their rows and columns are zeroed and their diagonal set to
    the mean diagonal of K_s, so that K_s stays as well scaled, its kernel is R (zero on
    the fixed dofs) and K⁺ b vanishes there for any b that does."""
    k = assemble_stiffness(decomp.cell_type, grp.points, grp.cells, loads.material(grp.body))
    if len(grp.fixed) == 0:
        return k, None
    k = sp.csr_matrix(k)
    lift = k[:, grp.fixed].tocsr()
    keep = np.ones(k.shape[0])
    keep[grp.fixed] = 0.0
    diag = np.zeros(k.shape[0])
    diag[grp.fixed] = k.diagonal().mean()
    mask = sp.diags(keep)
    return (mask @ k @ mask + sp.diags(diag)).tocsr(), lift


@functools.cache
def _petsc_library() -> ctypes.CDLL:
    """The PETSc shared library petsc4py loaded, for the calls petsc4py does not wrap
    (``schur_inverse``)."""
    with open("/proc/self/maps") as fh:
        paths = sorted({ln.split()[-1] for ln in fh if "libpetsc" in ln.split()[-1]})
    if not paths:
        raise RuntimeError("schur_inverse: the PETSc library is not loaded (import petsc4py)")
    return ctypes.CDLL(paths[0])


def _sparse_solver() -> str:
    """CHOLMOD where PETSc has SuiteSparse, else MUMPS (see ``SPARSE_SOLVER``)."""
    from petsc4py import PETSc

    return "cholmod" if PETSc.Sys.hasExternalPackage("cholmod") else "mumps"


class _SparseCholesky:
    """A sparse SPD factorisation (PETSc Cholesky, serial: MUMPS by default, or ``solver``)
    with multi-column solves; ``entries``: the entries of its factor.

    ``schur``: dofs d that MUMPS keeps as the Schur block of its partial factorisation
    (ICNTL(19)): its last front is C = A_dd − A_dI A_II⁻¹ A_Id, inverted in place (LAPACK
    ``dpotrf``, ``dpotri``) into ``schur_inverse`` = C⁻¹ = (A⁻¹)_dd, which MUMPS's solves with
    the whole A then use (PETSc's condensation and expansion), so that one factorisation could
    give the dense block and the solves (``GeneralisedInverse`` "partial" copies S out and
    solves with a leaner CHOLMOD factor instead). petsc4py 3.22 does not wrap
    MatFactorSetSchurIS and MatFactorGetSchurComplement: they are called by ctypes
    (``_petsc_library``)."""

    def __init__(self, a: sp.csr_matrix, solver: str = "mumps",
                 schur: np.ndarray | None = None) -> None:
        from petsc4py import PETSc

        self._PETSc = PETSc
        self.n = a.shape[0]
        self.schur_inverse: np.ndarray | None = None
        schur = None if schur is None else np.asarray(schur, dtype=np.int64)
        if schur is not None and solver != "mumps":
            raise ValueError(f"solver: a Schur block needs 'mumps', got {solver!r}")
        self._mat = PETSc.Mat().createAIJ(size=a.shape, csr=(
            a.indptr.astype(PETSc.IntType), a.indices.astype(PETSc.IntType), a.data),
            comm=PETSc.COMM_SELF)
        self._mat.setOption(PETSc.Mat.Option.SPD, True)
        self._pc = PETSc.PC().create(PETSc.COMM_SELF)
        self._pc.setOperators(self._mat)
        self._pc.setType("cholesky")
        self._pc.setFactorSolverType(solver)
        if schur is not None and len(schur):
            self._pc.setFactorSetUpSolverType()  # the factor exists: give it the Schur dofs
            self._schur_setup(self._pc.getFactorMatrix(), schur)
        else:
            self._pc.setUp()
        self._factor = self._pc.getFactorMatrix()
        if schur is not None and len(schur) == 0:
            self.schur_inverse = np.zeros((0, 0))
        self.solver = solver
        self.entries = (int(self._factor.getMumpsInfog(29)) if solver == "mumps"
                        else int(self._factor.getInfo()["nz_used"]))

    def _schur_setup(self, factor, dofs: np.ndarray) -> None:
        """Factorise with ``dofs`` as the Schur block and invert C in place (see the class)."""
        PETSc = self._PETSc
        m = len(dofs)
        if len(np.unique(dofs)) != m or dofs.min() < 0 or dofs.max() >= self.n:
            raise ValueError(f"schur: expected distinct dofs of the {self.n} of A")
        lib, handle = _petsc_library(), ctypes.c_void_p(factor.handle)
        iset = PETSc.IS().createGeneral(dofs.astype(PETSc.IntType), comm=PETSc.COMM_SELF)
        try:
            if lib.MatFactorSetSchurIS(handle, ctypes.c_void_p(iset.handle)) != 0:
                raise RuntimeError("MatFactorSetSchurIS failed")
            self._pc.setUp()
        finally:
            iset.destroy()
        block, data = ctypes.c_void_p(), ctypes.POINTER(ctypes.c_double)()
        if (lib.MatFactorGetSchurComplement(handle, ctypes.byref(block), None) != 0
                or lib.MatDenseGetArray(block, ctypes.byref(data)) != 0):
            raise RuntimeError("MatFactorGetSchurComplement failed")
        # PETSc's dense storage is column-major: the C-ordered view is Cᵀ = C, its
        # transpose the Fortran-ordered C that LAPACK factorises in place (one triangle valid)
        view = np.ctypeslib.as_array(data, shape=(m, m))
        chol, info = scipy.linalg.lapack.dpotrf(view.T, lower=1, overwrite_a=1)
        if info == 0:
            chol, info = scipy.linalg.lapack.dpotri(chol, lower=1, overwrite_c=1)
        if info != 0 or not np.shares_memory(chol, view):
            raise np.linalg.LinAlgError(f"Schur complement: dpotrf/dpotri failed ({info})")
        lower = np.tril_indices(m, -1)  # the view's upper half holds C⁻¹ (dpotri's lower half
        view[lower] = view.T[lower]  # of the Fortran-ordered C): made full symmetric
        lib.MatDenseRestoreArray(block, ctypes.byref(data))
        inverted = 2  # MAT_FACTOR_SCHUR_INVERTED: MUMPS's solves multiply by it
        if lib.MatFactorRestoreSchurComplement(handle, ctypes.byref(block), inverted) != 0:
            raise RuntimeError("MatFactorRestoreSchurComplement failed")
        self.schur_inverse = view  # held by the factor, alive as long as this object

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """A⁻¹ rhs for a vector or a block of columns."""
        PETSc = self._PETSc
        b = np.asarray(rhs, dtype=float)
        if b.ndim == 1:
            x = np.empty_like(b)
            bv = PETSc.Vec().createWithArray(np.ascontiguousarray(b), comm=PETSc.COMM_SELF)
            xv = PETSc.Vec().createWithArray(x, comm=PETSc.COMM_SELF)
            self._factor.solve(bv, xv)
            bv.destroy()
            xv.destroy()
            return x
        if b.shape[1] == 0:
            return np.zeros_like(b)
        if b.shape[1] <= 2 and self.solver == "cholmod":  # faster than its 2-column block here
            return np.stack([self.solve(b[:, j]) for j in range(b.shape[1])], axis=1)
        bf = np.asfortranarray(b)
        xf = np.zeros_like(bf, order="F")
        bm = PETSc.Mat().createDense(bf.shape, array=bf, comm=PETSc.COMM_SELF)
        xm = PETSc.Mat().createDense(xf.shape, array=xf, comm=PETSc.COMM_SELF)
        self._factor.matSolve(bm, xm)
        out = xm.getDenseArray().copy()
        bm.destroy()
        xm.destroy()
        return out

    def __del__(self) -> None:
        for name in ("_pc", "_mat"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.destroy()


@dataclass(frozen=True)
class _GroupOperators:
    """What one rank keeps for one group of identical subdomains."""

    kplus: GeneralisedInverse
    kernel: np.ndarray  # R (n_dofs, k), orthonormal
    surface_dofs: np.ndarray  # local dofs of Γ
    schur: np.ndarray | None  # S = (K⁺)_{ΓΓ}, dense; None: F applies kplus.solve_surface
    cost: KplusCost  # the cost model's figures and the method used
    lift: sp.csr_matrix | None  # K_s[:, fixed]: the load of the prescribed values
    fixed: np.ndarray  # local dofs eliminated from K_s (Dirichlet "K"), sorted
    stiffness_gamma: sp.csr_matrix  # K_s[Γ, Γ] (eliminated): the lumped preconditioner's
    local_members: np.ndarray  # member subdomains owned by this rank
    coupled: np.ndarray | None = None  # "schur": the positions in Γ of S's rows and columns

    @property
    def method(self) -> str:
        """How F applies K⁺ here: "dense" (S on Γ), "schur" (S on the ``coupled`` part of Γ)
        or "sparse" (solves)."""
        if self.schur is None:
            return "sparse"
        return "dense" if self.coupled is None else "schur"

    @property
    def nbytes(self) -> int:
        """Bytes kept: the factor, and S if any."""
        return int(self.kplus.factor_bytes + (0 if self.schur is None else self.schur.nbytes))


def global_members(decomp: Decomposition) -> list[int]:
    """Members of each local group over all ranks (groups matched by ``SubdomainGroup.key``;
    collective): what the cost model counts, so that the choice is the same on any number of
    ranks."""
    local: dict[bytes, int] = {}
    for grp in decomp.groups:
        local[grp.key] = local.get(grp.key, 0) + len(grp.members)
    total: dict[bytes, int] = {}
    for part in decomp.comm.allgather(local):
        for key, m in part.items():
            total[key] = total.get(key, 0) + m
    return [total[grp.key] for grp in decomp.groups]


def coupled_positions(decomp: Decomposition, loads, members: list[int] | None = None
                      ) -> list[np.ndarray | None]:
    """Per local group, the positions in its Γ that a row of B can touch
    (``tearing.coupled_columns``) where the group is one subdomain over all ranks, None (all
    of Γ) for a group of several members (collective; ``members``: ``global_members``)."""
    members = global_members(decomp) if members is None else members
    mask = coupled_columns(decomp, loads)
    lo = decomp.column_range[0]
    out: list[np.ndarray | None] = []
    for grp, m in zip(decomp.groups, members, strict=True):
        if m != 1:
            out.append(None)
            continue
        a, b = decomp.columns_of(int(grp.members[0]))
        out.append(np.flatnonzero(mask[a - lo:b - lo]))
    return out


def _dense_method(n_dofs: int, n_gamma: int) -> str:
    """How a group that keeps S on all of Γ forms it: "partial" (MUMPS's Schur complement)
    where the interior has at least as many dofs as Γ (the lattice's cube: 2,187 against
    1,806) or A is beyond ``DENSE_MAX_DOFS`` (its dense factor would be 8 n² bytes), else
    "dense" (LAPACK on all of A: n³/3 flops, at most 8x the inverse of S's n_Γ³); "dense"
    where Γ is every dof (MUMPS refused a Schur block of all dofs, a one-cell subdomain; S is
    then all of A⁻¹ anyway)."""
    interior = n_dofs - n_gamma
    if interior == 0 or (interior < n_gamma and n_dofs <= DENSE_MAX_DOFS):
        return "dense"
    return "partial"


def _check_kplus(kplus: str) -> str:
    if kplus not in KPLUS_METHODS:
        raise ValueError(f"kplus: expected one of {list(KPLUS_METHODS)}, got {kplus!r}")
    return kplus


def kplus_plan(decomp: Decomposition, loads, kplus: str = "auto") -> list[KplusCost]:
    """The cost model's figures and choice for each local group, as ``SubdomainSolvers`` would
    make them (collective), without forming S: what ``orthofric check`` reports. Each group
    that ``SubdomainSolvers`` would factorise sparse is (the factor's entries are the model's
    input; a fraction of the set-up where S is formed); a lone subdomain given "schur" is
    not (its entries are estimated, as there)."""
    _check_kplus(kplus)
    costs = []
    members = global_members(decomp)
    coupled = coupled_positions(decomp, loads, members)
    with BLAS_THREADS():
        for grp, m, pos in zip(decomp.groups, members, coupled, strict=True):
            n_gamma = len(grp.surface_dofs)
            n_coupled = n_gamma if pos is None else len(pos)
            cost = _lone_choice(grp.n_dofs, n_gamma, m, n_coupled, kplus)
            if cost is None or cost.method == "sparse":
                k, _ = group_stiffness(decomp, grp, loads)
                sparse = GeneralisedInverse(k, grp.kernel, grp.surface_dofs, method="sparse")
                cost = kplus_cost(grp.n_dofs, n_gamma, m, sparse.factor_bytes // 8,
                                  kplus if cost is None else "sparse", n_coupled)
                del sparse
            costs.append(cost)
    return costs


def memory_estimate(decomp: Decomposition, kplus: str = "auto", loads=None,
                    precision: str = "double") -> float:
    """Estimated peak bytes of the busiest rank (collective), before any factorisation:
    ``BASE_BYTES``, the cost model's choice per group with the factor's entries from ``FILL``
    (S and the sparse factor where "dense" or "schur", the sparse
    factor elsewhere), the float32 copies of S of mixed precision (``precision``, "auto"
    resolved on these costs: ``feti.precision``) and ``BYTES_PER_DOF`` per primal dof of the
    rank. Without the load case ``loads`` the S of "schur" is taken on all of Γ (an upper
    bound)."""
    _check_kplus(kplus)
    members = global_members(decomp)
    coupled = ([None] * len(members) if loads is None
               else coupled_positions(decomp, loads, members))
    groups = [(kplus_cost(grp.n_dofs, len(grp.surface_dofs), m,
                          estimated_entries(grp.n_dofs), kplus,
                          None if pos is None else len(pos)), len(grp.members))
              for grp, m, pos in zip(decomp.groups, members, coupled, strict=True)]
    total = sum(cost.nbytes for cost, _ in groups)
    total += single_bytes(groups, resolve(precision, *s_seconds(groups, decomp.comm)))
    dofs = sum(3 * len(nodes) for nodes in decomp.local_nodes)
    return float(decomp.comm.allreduce(BASE_BYTES + total + BYTES_PER_DOF * dofs,
                                       op=MPI.MAX))


def available_memory(comm: MPI.Comm) -> float | None:
    """Bytes available to each rank: MemAvailable of /proc/meminfo shared by the ranks on the
    same node (collective); None where the system does not say."""
    try:
        with open("/proc/meminfo") as fh:
            fields = dict(line.split(":", 1) for line in fh)
        free = float(fields["MemAvailable"].split()[0]) * 1024
    except (OSError, KeyError, ValueError):
        free = -1.0
    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    ranks = node.size
    node.Free()
    free = comm.allreduce(free, op=MPI.MIN)
    return None if free < 0 else free / ranks


def check_memory(decomp: Decomposition, kplus: str = "auto", loads=None,
                 precision: str = "double") -> tuple[float, float | None]:
    """(estimate, available) per rank in bytes (``memory_estimate``); MemoryError, with what
    to change, where the run would not fit (collective)."""
    need = memory_estimate(decomp, kplus, loads, precision)
    have = available_memory(decomp.comm)
    if have is not None and need > have:
        raise MemoryError(
            f"the run needs about {need / 2**30:.1f} GB per rank ({decomp.n_subdomains} "
            f"subdomains on {decomp.comm.size} rank(s)) and {have / 2**30:.1f} GB is available "
            f"per rank here: run on more ranks over more nodes, or cut the bodies into more "
            f"subdomains (smaller factors: [[body]] subdomains), or kplus = \"sparse\"")
    return need, have


def kplus_totals(items: list[tuple[str, int, int]], comm: MPI.Comm) -> dict:
    """{"dense": {...}, "sparse": {...}, "schur": {...}} of (method, local members, bytes) per
    group, summed over ranks: subdomains, groups (counted on each rank that holds members)
    and memory in GB (collective)."""
    out = {}
    for method in ("dense", "sparse", "schur"):
        mine = [(m, b) for how, m, b in items if how == method]
        n_sub, n_grp, nbytes = comm.allreduce(
            np.array([sum(m for m, _ in mine), len(mine), sum(b for _, b in mine)], dtype=float))
        out[method] = dict(subdomains=int(n_sub), groups=int(n_grp),
                           memory_gb=round(nbytes / 2**30, 4))
    return out


class SubdomainSolvers:
    """Factorisations, surface operators and loads of the subdomains of this rank (collective).

    Args:
        decomp: this rank's part of the decomposition (``decomposition.decompose``).
        loads: the load case (``orthofric.model.discretise.ModelLoads``: ``material(body)``,
            ``material_key()``, ``dirichlet(decomp)``, ``subdomain_load(decomp, s)``).
        comm: the decomposition's communicator (default); subdomain s lives on the rank r
            with ``ranges[r] <= s < ranges[r + 1]``.
        reuse: solvers of the same decomposition and material (another load) whose
            factorisations and S blocks are shared instead of recomputed.
        kplus: how F applies K⁺ per group (``KPLUS_METHODS``): "auto" (``kplus_cost``),
            "dense" (S everywhere: the path before the cost model) or "sparse".
    """

    def __init__(self, decomp: Decomposition, loads, comm: MPI.Comm | None = None,
                 reuse: SubdomainSolvers | None = None, kplus: str = "auto") -> None:
        start = time.perf_counter()
        if not hasattr(loads, "subdomain_load"):
            raise TypeError(f"loads: expected a load case (ModelLoads; for the two beams "
                            f"benchmarks.two_beams.problem.two_beam_loads), got "
                            f"{type(loads).__name__}")
        self.loads = loads
        self.kplus = _check_kplus(kplus)
        if reuse is not None and (reuse.decomp is not decomp
                                  or reuse.loads.material_key() != self.loads.material_key()):
            raise ValueError("reuse: solvers must share the decomposition and the material "
                             "(E, ν) of loads")
        if reuse is not None and reuse.kplus != kplus:
            raise ValueError(f"kplus: the reused solvers were made with kplus "
                             f"{reuse.kplus!r}, got {kplus!r}")
        if comm is not None and (comm.size, comm.rank) != (decomp.comm.size, decomp.comm.rank):
            raise ValueError(f"comm: the decomposition is spread over {decomp.comm.size} "
                             f"rank(s), got a communicator of {comm.size}; decompose on it")
        self.decomp, self.comm = decomp, decomp.comm
        comm = self.comm
        self.ranges = decomp.ranges
        self.local = decomp.subdomains
        self._factorised = {} if reuse is None else dict(reuse._factorised)
        self.groups: dict[int, _GroupOperators] = {}
        members = global_members(decomp) if reuse is None else [0] * len(decomp.groups)
        coupled = (coupled_positions(decomp, loads, members)
                   if reuse is None and kplus in ("auto", "schur") else [None] * len(members))
        with BLAS_THREADS():  # see _BlasThreads: one thread outside the dense kernels
            for g, grp in enumerate(decomp.groups):
                if g not in self._factorised:
                    self._factorised[g] = self._factorise(g, members[g], coupled[g])
                *ops, positions = self._factorised[g]
                self.groups[g] = _GroupOperators(*ops, grp.members, positions)
        self.timings: dict[str, float] = {"factorise": time.perf_counter() - start}
        t0 = time.perf_counter()
        self.load = {int(s): self.loads.subdomain_load(decomp, int(s)) for s in self.local}
        self.fixed_values = self._lift_fixed()
        self.timings["load"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self.kplus_load = self.apply_kplus(self.load)
        self.timings["kplus_load"] = time.perf_counter() - t0
        e_local = np.concatenate([self.group_of(s).kernel.T @ self.load[s] for s in self.local]
                                 + [np.zeros(0)])
        self.e = np.concatenate(comm.allgather(e_local))
        log.info("SubdomainSolvers: %d local subdomains, %d group(s) set up in %.2f s",
                 len(self.local), len(self.groups), time.perf_counter() - start)

    @timed("setup_kplus")
    def _factorise(self, g: int, members: int, coupled: np.ndarray | None) -> tuple:
        """K⁺, R, the surface dofs, S (None where F solves instead), the cost model's
        figures, K_s[:, fixed], the fixed dofs of group g, K_s[Γ, Γ] and the positions in Γ
        of S's rows ("schur"; else None) (``members``: over all ranks; ``coupled``: the
        positions in Γ that B touches, or None for all; the expensive part).

        One factorisation per group serves S or the solves of F, K⁺f (d) and the recovery:
        one consistent K⁺. A lone subdomain under "auto" is decided before factorising
        (``_lone_choice``: the factor's entries estimated), then factorised: "schur" by
        MUMPS with the ``coupled`` dofs as Schur block for S, then by CHOLMOD for the solves
        (``GeneralisedInverse`` "partial"), "sparse" by CHOLMOD alone. A group of several
        members is factorised sparse first (the cost model needs the factor's entries), that
        factor kept where sparse solves win and, where "dense" wins, for the solves beside S
        on all of Γ from MUMPS's Schur complement ("partial" with ``factor``; before, a dense
        LAPACK factor of K + ρEEᵀ: 8 n² bytes, twice the set-up at level 1). ``kplus``
        "dense" forms S the same way for every group.
        """
        grp = self.decomp.groups[g]
        k, lift = group_stiffness(self.decomp, grp, self.loads)
        n_gamma = len(grp.surface_dofs)
        positions = np.arange(n_gamma) if coupled is None else coupled
        ops = (grp.kernel, grp.surface_dofs)
        kept = (lift, grp.fixed, k[grp.surface_dofs][:, grp.surface_dofs].tocsr())
        if self.kplus == "dense":
            cost = kplus_cost(grp.n_dofs, n_gamma, members, 0, "dense")
        else:
            cost = _lone_choice(grp.n_dofs, n_gamma, members, len(positions), self.kplus)
        if cost is not None and cost.method == "schur":
            kplus = GeneralisedInverse(k, grp.kernel, grp.surface_dofs[positions], "partial")
            return (kplus, *ops, kplus.surface_block(), cost, *kept, positions)
        if cost is None or cost.method == "sparse":
            kplus = GeneralisedInverse(k, grp.kernel, grp.surface_dofs, method="sparse")
            cost = kplus_cost(grp.n_dofs, n_gamma, members, kplus.factor_bytes // 8,
                              self.kplus if cost is None else "sparse", len(positions))
            if cost.method == "sparse":
                return (kplus, *ops, None, cost, *kept, None)
            # "dense" (S on all of Γ, one GEMM over the members): S by MUMPS's Schur
            # complement, the sparse factor kept for the solves
            kplus = GeneralisedInverse(k, grp.kernel, grp.surface_dofs,
                                       _dense_method(grp.n_dofs, n_gamma), factor=kplus)
            return (kplus, *ops, kplus.surface_block(), cost, *kept, None)
        kplus = GeneralisedInverse(k, grp.kernel, grp.surface_dofs,  # forced "dense"
                                   _dense_method(grp.n_dofs, n_gamma))
        return (kplus, *ops, kplus.surface_block(), cost, *kept, None)

    def _lift_fixed(self) -> dict[int, np.ndarray]:
        """Dirichlet "K": the prescribed values u_D of each local subdomain's fixed dofs, with
        f_s ← f_s − K_s[:, D] u_D and f_D ← 0 (the load of the eliminated problem)."""
        dofs, values = self.loads.dirichlet(self.decomp)
        self.fixed_load: dict[int, np.ndarray] = {}  # f_s at the fixed dofs, before lifting
        self.decomp.eliminated(dofs)  # refuses a load case on other supports
        out = {}
        for s in self.local:
            op = self.group_of(s)
            if len(op.fixed) == 0:
                continue
            pos, _ = sorted_lookup(dofs, self.decomp.primal_dofs(s, op.fixed))
            out[s] = np.asarray(values, dtype=float)[pos]
            self.fixed_load[s] = self.load[s][op.fixed].copy()
            self.load[s] = self.load[s] - op.lift @ out[s]
            self.load[s][op.fixed] = 0.0
        return out

    def kplus_report(self) -> dict:
        """What K⁺ costs by method, summed over ranks (collective): ``{"option": ..., "dense":
        {"subdomains", "groups", "memory_gb"}, "sparse": {...}}``; memory is the factors' and
        the S blocks' bytes (for summary.json)."""
        items = [(op.method, len(op.local_members), op.nbytes) for op in self.groups.values()]
        return dict(option=self.kplus, **kplus_totals(items, self.comm))

    def apply_kplus(self, vectors: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
        """K⁺_s v_s for local subdomains s (dict s -> v_s); one multi-column solve per group,
        zero vectors skipped."""
        out: dict[int, np.ndarray] = {}
        by_group: dict[int, list[int]] = {}
        for s, v in vectors.items():
            if not np.any(v):
                out[s] = np.zeros_like(v, dtype=float)
            else:
                by_group.setdefault(self.decomp.group_id(s), []).append(s)
        for g, members in by_group.items():
            x = self.groups[g].kplus.solve(np.stack([vectors[s] for s in members], axis=1))
            for j, s in enumerate(members):
                out[s] = x[:, j].copy()
        return out

    def group_of(self, s: int) -> _GroupOperators:
        """The operators of the group of local subdomain s."""
        return self.groups[self.decomp.group_id(s)]
