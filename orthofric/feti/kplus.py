"""The generalised inverse K⁺ of each floating subdomain and the factory that makes one per
group of identical subdomains (``SubdomainSolvers``): the factorisations, the surface blocks
S = (K⁺)_ΓΓ that F applies, the kernels R and the loads of this rank's subdomains.

``with BLAS_THREADS():`` gives the dense kernels OpenBLAS threads (one by default, and one
outside them).
"""

from __future__ import annotations

from mpi4py import MPI

import contextlib
import ctypes
import functools
import logging
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.linalg.blas
import scipy.sparse as sp
import scipy.sparse.linalg

from orthofric.fem.elasticity import assemble_stiffness
from orthofric.feti.decomposition import Decomposition
from orthofric.profiling import timed

log = logging.getLogger(__name__)


DENSE_MAX_DOFS = 6000
"""Subdomains up to this many dofs are factorised densely (LAPACK Cholesky, BLAS-3): for the
3,993-dof cube that is ~1 s where a sparse multi-right-hand-side solve took tens of seconds.
Larger ones use a sparse Cholesky of the interior block (MUMPS via PETSc) and a dense Schur
complement on the surface."""


class GeneralisedInverse:
    """K⁺ = (K + ρ E Eᵀ)⁻¹ for a floating subdomain, E = six unit columns ("fixing dofs").

    Why this one: it is SPD and an exact generalised inverse. With the six dofs chosen so that
    EᵀR is non-singular (pivoted QR of Rᵀ picks the best conditioned ones), A = K + ρEEᵀ is
    SPD and A R = ρ E EᵀR, hence Eᵀ A⁻¹ E = I/ρ and K A⁻¹ K = A - 2ρEEᵀ + ρ² E (EᵀA⁻¹E) Eᵀ = K.
    ρ is the mean diagonal of K so that A is as well scaled as K.

    One factorisation of A serves everything (the S block, K⁺f for d, and primal recovery), with
    the ``surface`` dofs ordered last, A = [[A_II, A_IΓ], [A_ΓI, A_ΓΓ]]:

    - dense (n ≤ ``DENSE_MAX_DOFS``): A = L Lᵀ (LAPACK); the trailing block L_ΓΓ of L gives
      S = (A⁻¹)_ΓΓ = (L_ΓΓ L_ΓΓᵀ)⁻¹ (``dpotri``), and K⁺ b = L⁻ᵀ L⁻¹ b;
    - sparse: a Cholesky of A_II (MUMPS), the Schur complement C = A_ΓΓ - A_ΓI A_II⁻¹ A_IΓ
      (dense, by multi-right-hand-side solves) and its Cholesky; S = C⁻¹, and K⁺ b by block
      elimination with the same two factors.

    Args:
        stiffness: K (n x n, sparse, symmetric positive semidefinite).
        kernel: orthonormal basis R (n x k, k ≥ 1) of the kernel of K.
        surface: dofs whose block S = (K⁺)[surface, surface] is wanted (``surface_block``);
            S rows are in this order.
        method: "dense", "sparse" or "auto" (dense up to ``DENSE_MAX_DOFS`` dofs).
    """

    def __init__(self, stiffness: sp.spmatrix, kernel: np.ndarray,
                 surface: np.ndarray | None = None, method: str = "auto") -> None:
        if kernel.shape[1] == 0:
            raise ValueError("kernel: a floating subdomain needs its rigid-body modes")
        if method not in ("auto", "dense", "sparse"):
            raise ValueError(f"method must be 'auto', 'dense' or 'sparse', got {method!r}")
        _, piv = scipy.linalg.qr(kernel.T, mode="r", pivoting=True)
        self.fixing_dofs = np.sort(piv[: kernel.shape[1]])
        rho = float(stiffness.diagonal().mean())
        n = stiffness.shape[0]
        self.n = n
        reg = sp.csr_matrix((np.full(len(self.fixing_dofs), rho),
                             (self.fixing_dofs, self.fixing_dofs)), shape=(n, n))
        a = sp.csr_matrix(stiffness) + reg
        self.surface = (np.zeros(0, dtype=np.int64) if surface is None
                        else np.asarray(surface, dtype=np.int64))
        is_surface = np.zeros(n, dtype=bool)
        is_surface[self.surface] = True
        if is_surface.sum() != len(self.surface):
            raise ValueError("surface: dofs must be distinct")
        self._interior = np.flatnonzero(~is_surface)
        self._perm = np.concatenate([self._interior, self.surface])
        self.method = ("dense" if n <= DENSE_MAX_DOFS else "sparse") if method == "auto" \
            else method
        m = len(self.surface)
        if self.method == "dense":
            # symmetric, so the transpose is the same matrix: its F-ordered view is
            # factorised in place (a C-ordered array would be copied by LAPACK's wrapper)
            ap = a[self._perm][:, self._perm].toarray().T
            self._chol, info = scipy.linalg.lapack.dpotrf(ap, lower=1, overwrite_a=1, clean=1)
            if info != 0:
                raise np.linalg.LinAlgError(f"K + ρEEᵀ not positive definite (dpotrf {info})")
            if m:
                s, info = scipy.linalg.lapack.dpotri(self._chol[n - m:, n - m:], lower=1)
                self._schur_inv = s
        else:
            ii = a[self._interior][:, self._interior].tocsr()
            self._a_gi = a[self.surface][:, self._interior].tocsr()
            self._interior_factor = _SparseCholesky(ii)
            if m:
                c = a[self.surface][:, self.surface].toarray()
                chunk = max(1, min(m, 2**27 // max(1, 8 * len(self._interior))))
                for j in range(0, m, chunk):  # C -= A_ΓI A_II⁻¹ A_IΓ, a block of columns at a time
                    x = self._interior_factor.solve(self._a_gi[j:j + chunk].T.toarray())
                    c[:, j:j + chunk] -= self._a_gi @ x
                c = 0.5 * (c + c.T)
                self._schur_chol = scipy.linalg.cho_factor(c, lower=True)
                self._schur_inv = scipy.linalg.cho_solve(self._schur_chol, np.eye(m))
        if m:
            s = np.tril(self._schur_inv)
            self._schur_inv = s + np.tril(s, -1).T  # full symmetric (dpotri fills one triangle)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """K⁺ rhs for a vector (n,) or a block of columns (n, k)."""
        b = np.asarray(rhs, dtype=float)
        bp = b[self._perm]
        if self.method == "dense":
            xp, info = scipy.linalg.lapack.dpotrs(self._chol, bp, lower=1)
        else:
            n_i = len(self._interior)
            y = self._interior_factor.solve(bp[:n_i])
            if len(self.surface):
                xg = scipy.linalg.cho_solve(self._schur_chol, bp[n_i:] - self._a_gi @ y)
                y = self._interior_factor.solve(bp[:n_i] - self._a_gi.T @ xg)
                xp = np.concatenate([y, xg])
            else:
                xp = y
        out = np.empty_like(b)
        out[self._perm] = xp
        return out

    def surface_block(self, dofs: np.ndarray | None = None) -> np.ndarray:
        """The dense block S = (K⁺)[dofs, dofs], symmetric; from the factorisation when ``dofs``
        is the construction's ``surface`` (the default), else by solves with unit columns."""
        if dofs is None or np.array_equal(np.asarray(dofs), self.surface):
            if len(self.surface) == 0:
                return np.zeros((0, 0))
            return self._schur_inv
        rhs = np.zeros((self.n, len(dofs)))
        rhs[dofs, np.arange(len(dofs))] = 1.0
        s = self.solve(rhs)[dofs]
        return 0.5 * (s + s.T)


class _SparseCholesky:
    """A sparse SPD factorisation (PETSc Cholesky by MUMPS, serial) with multi-column solves."""

    def __init__(self, a: sp.csr_matrix) -> None:
        from petsc4py import PETSc

        self._PETSc = PETSc
        self.n = a.shape[0]
        self._mat = PETSc.Mat().createAIJ(size=a.shape, csr=(
            a.indptr.astype(PETSc.IntType), a.indices.astype(PETSc.IntType), a.data),
            comm=PETSc.COMM_SELF)
        self._mat.setOption(PETSc.Mat.Option.SPD, True)
        self._pc = PETSc.PC().create(PETSc.COMM_SELF)
        self._pc.setOperators(self._mat)
        self._pc.setType("cholesky")
        self._pc.setFactorSolverType("mumps")
        self._pc.setUp()
        self._factor = self._pc.getFactorMatrix()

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
    kernel: np.ndarray  # R (n_dofs, 6), orthonormal
    surface_dofs: np.ndarray  # local dofs of Γ
    schur: np.ndarray  # S = (K⁺)_{ΓΓ}, dense
    local_members: np.ndarray  # member subdomains owned by this rank


class SubdomainSolvers:
    """Factorisations, surface blocks and loads of the subdomains of this rank (collective).

    Args:
        decomp: this rank's part of the decomposition (``decomposition.decompose``).
        loads: the load case (``orthofric.model.discretise.ModelLoads``: ``material(body)``,
            ``material_key()``, ``dirichlet(decomp)``, ``subdomain_load(decomp, s)``).
        comm: the decomposition's communicator (default); subdomain s lives on the rank r
            with ``ranges[r] <= s < ranges[r + 1]``.
        reuse: solvers of the same decomposition and material (another load) whose
            factorisations and S blocks are shared instead of recomputed.
    """

    def __init__(self, decomp: Decomposition, loads, comm: MPI.Comm | None = None,
                 reuse: SubdomainSolvers | None = None) -> None:
        start = time.perf_counter()
        if not hasattr(loads, "subdomain_load"):
            raise TypeError(f"loads: expected a load case (ModelLoads; for the two beams "
                            f"benchmarks.two_beams.problem.two_beam_loads), got "
                            f"{type(loads).__name__}")
        self.loads = loads
        if reuse is not None and (reuse.decomp is not decomp
                                  or reuse.loads.material_key() != self.loads.material_key()):
            raise ValueError("reuse: solvers must share the decomposition and the material "
                             "(E, ν) of loads")
        if comm is not None and (comm.size, comm.rank) != (decomp.comm.size, decomp.comm.rank):
            raise ValueError(f"comm: the decomposition is spread over {decomp.comm.size} "
                             f"rank(s), got a communicator of {comm.size}; decompose on it")
        self.decomp, self.comm = decomp, decomp.comm
        comm = self.comm
        self.ranges = decomp.ranges
        self.local = decomp.subdomains
        self._factorised = {} if reuse is None else dict(reuse._factorised)
        self.groups: dict[int, _GroupOperators] = {}
        with BLAS_THREADS():  # see _BlasThreads: one thread outside the dense kernels
            for g, grp in enumerate(decomp.groups):
                if g not in self._factorised:
                    self._factorised[g] = self._factorise(g)
                self.groups[g] = _GroupOperators(*self._factorised[g], grp.members)
        self.timings: dict[str, float] = {"factorise": time.perf_counter() - start}
        t0 = time.perf_counter()
        self.load = {int(s): self.loads.subdomain_load(decomp, int(s)) for s in self.local}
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
    def _factorise(self, g: int) -> tuple[GeneralisedInverse, np.ndarray, np.ndarray, np.ndarray]:
        """K⁺, R, the surface dofs and S = (K⁺)_{ΓΓ} of group g (the expensive part).

        One factorisation of K + ρEEᵀ with the surface dofs ordered last gives S from its
        trailing block, and serves K⁺f (d) and primal recovery: one consistent K⁺.
        """
        grp = self.decomp.groups[g]
        k = assemble_stiffness(self.decomp.cell_type, grp.points, grp.cells,
                               self.loads.material(grp.body))
        kplus = GeneralisedInverse(k, grp.kernel, grp.surface_dofs)
        return kplus, grp.kernel, grp.surface_dofs, kplus.surface_block()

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


class _BlasThreads:
    """OpenBLAS thread count. One thread by default, everywhere: level-1 BLAS on vectors of
    1e5 entries gains nothing from threads, and on shared cores threaded OpenBLAS loses badly
    (measured here with other jobs running: a 225k-entry axpy + dot 36x slower with 2 threads,
    the 1806 x 1806 x 256 GEMM of F 1.3x slower). ``ORTHOFRIC_BLAS_THREADS=n`` gives the dense
    kernels (factorisation, the F product) n threads, e.g. on an idle machine; the count is
    fixed, not chosen by timing, because it changes the rounding of the GEMM and with it the
    iteration counts. No-op without OpenBLAS.

    Nothing happens at import: the library is looked up and the variable read at first use;
    ``with BLAS_THREADS():`` runs the dense kernels with ``dense`` threads and leaves one."""

    def __init__(self) -> None:
        self._set: Callable[[int], None] | None = None
        self._looked_up = False

    def _setter(self) -> Callable[[int], None] | None:
        """openblas_set_num_threads of the OpenBLAS numpy/scipy/PETSc loaded (looked up once)."""
        if not self._looked_up:
            self._looked_up = True
            try:
                with open("/proc/self/maps") as fh:
                    paths = sorted({ln.split()[-1] for ln in fh
                                    if "openblas" in ln and ".so" in ln.split()[-1]})
                for p in paths:
                    self._set = ctypes.CDLL(p).openblas_set_num_threads
                    break
            except (OSError, AttributeError):
                self._set = None
        return self._set

    @functools.cached_property
    def dense(self) -> int:
        """Threads of the dense kernels: ``ORTHOFRIC_BLAS_THREADS`` (read once), default 1."""
        env = os.environ.get("ORTHOFRIC_BLAS_THREADS")
        return max(1, int(env)) if env else 1

    def set(self, n: int) -> None:
        """Set OpenBLAS's thread count to n."""
        setter = self._setter()
        if setter is not None:
            setter(int(n))

    @contextlib.contextmanager
    def __call__(self, n: int | None = None) -> Iterator[None]:
        """n threads (default ``dense``) inside the block, one after it."""
        self.set(self.dense if n is None else n)
        try:
            yield
        finally:
            self.set(1)


BLAS_THREADS = _BlasThreads()
