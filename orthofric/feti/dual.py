"""The TFETI dual problem as PETSc objects: F = B K⁺ Bᵀ, d = B K⁺ f, Gᵀ = B R, e = Rᵀ f.

Set-up is split in two so that the expensive part is done once per study:

- ``kplus.SubdomainSolvers`` (collective): subdomains distributed over ranks in contiguous blocks;
  per group of identical subdomains one assembly of K_s, one factorisation of K⁺ and, where
  the cost model says it pays (``kplus.kplus_cost``), one dense block S = (K⁺)_{ΓΓ} on the
  surface dofs; per local subdomain its load f_s and K⁺ f_s.
- ``DualProblem(solvers, contact_rows)`` (collective): B for the contact rows, the shell F,
  d, Gᵀ, e and the λ layout (see docs/INTERFACES.md).

F is applied as ``B (K⁺_ΓΓ (Bᵀ λ))``: Bᵀ λ and B z are PETSc AIJ products (the scatters
between ranks), K⁺_ΓΓ is applied per group as one dense product S over all local members, or
by ``GeneralisedInverse.solve_surface``: sparse solves on Γ, or for "schur" S on the part of Γ
that B touches.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from orthofric._blas import BLAS_THREADS
from orthofric.fem.mesh import sorted_lookup
from orthofric.feti.kplus import SubdomainSolvers
from orthofric.feti.precision import PRECISIONS, resolve, s_seconds
from orthofric.feti.tearing import ContactRows, tear
from orthofric.profiling import timed
from orthofric.qp.coarse import CoarseSpace

log = logging.getLogger(__name__)


def _aij(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, row_range: tuple[int, int],
         shape: tuple[int, int], local_cols: int, comm: MPI.Comm) -> PETSc.Mat:
    """A distributed AIJ matrix from this rank's COO triplets (local row indices)."""
    r0, r1 = row_range
    a = sp.csr_matrix((vals, (rows, cols)), shape=(r1 - r0, shape[1]))
    a.sum_duplicates()
    mat = PETSc.Mat().createAIJ(
        size=((r1 - r0, shape[0]), (local_cols, shape[1])),
        csr=(a.indptr.astype(PETSc.IntType), a.indices.astype(PETSc.IntType), a.data),
        comm=comm)
    mat.assemble()
    return mat


def _kernel_rows(decomp, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray,
                 n_local_rows: int, n_rows: int, local_cols: int, comm: MPI.Comm) -> PETSc.Mat:
    """Gᵀ = B R as a distributed AIJ matrix, in CSR built directly from B's triplets: the
    entries of a row in one subdomain s summed into the k ≤ 6 columns of s (contact rows have
    three per side), exact zeros of R left out (a translation row of R has 3 of 6). No COO
    copy of Gᵀ is formed: the transient is one (nnz(B), 6) array, R written into it by
    ``Decomposition.kernel_at`` (level 6: 80 MB; the COO path peaked 0.6 GB above the start)."""
    order = np.lexsort((cols, rows))  # by row, then column: a subdomain's columns are
    # contiguous, so the entries of one (row, subdomain) are adjacent, subdomains ascending
    sub, entries = decomp.kernel_at(cols[order])  # (nnz(B), 6): the one transient of its size
    entries *= vals[order, None]
    r_sorted = rows[order]
    start = np.flatnonzero(np.r_[True, (r_sorted[1:] != r_sorted[:-1])
                                 | (sub[1:] != sub[:-1])]) if len(order) else \
        np.zeros(0, dtype=np.int64)
    blocks = np.add.reduceat(entries, start, axis=0) if len(order) else np.zeros((0, 6))
    del entries
    block_row, block_sub = r_sorted[start], sub[start]
    keep = (blocks != 0.0) & (np.arange(6) < decomp.kernel_sizes[block_sub][:, None])
    per_row = np.bincount(np.repeat(block_row, keep.sum(axis=1)), minlength=n_local_rows)
    indptr = np.concatenate([[0], np.cumsum(per_row)]).astype(PETSc.IntType)
    indices = (decomp.kernel_offsets[block_sub][:, None] + np.arange(6))[keep].astype(
        PETSc.IntType)
    mat = PETSc.Mat().createAIJ(
        size=((n_local_rows, n_rows), (local_cols, decomp.n_kernel)),
        csr=(indptr, indices, blocks[keep]), comm=comm)
    mat.assemble()
    return mat


class _Single:
    """Python context of F_single: the shell's F with the float32 S."""

    def __init__(self, shell: _FShell) -> None:
        self.mult = shell.mult_single


class _FShell:
    """Python context of the shell matrix F: λ -> B K⁺_ΓΓ Bᵀ λ.

    Per group of identical subdomains, the local members' Γ blocks are contiguous rows of
    W = (Bᵀλ) viewed as (n_members, n_Γ), so S is applied as one GEMM Z = W S (S symmetric)
    straight into the Γ array, no gather or scatter; a group without S (an object with
    ``solve_surface`` in its place) by its sparse solves on the same rows. ``time``
    accumulates the wall time of each part (Bᵀ, dense, sparse, B) for the benchmarks. (Bᵀ
    stored as AIJ was tried for Bᵀλ: not bitwise B's transposed product, it moved level 1
    A d from 134 to 141 F applications, for a gain within the machine's noise.)
    """

    def __init__(self, b: PETSc.Mat, blocks: list[tuple[object, np.ndarray]]) -> None:
        self.b = b
        self.w, self.z = b.createVecRight(), b.createVecRight()
        self._w32 = self._z32 = None  # float32 Γ arrays of the float32 S (set_precision)
        self.blocks = []  # (S (C order, symmetric) or K⁺, start, n_members, n_Γ, idx or None)
        n_local = self.w.getLocalSize()
        covered = np.zeros(n_local, dtype=bool)
        for schur, idx in blocks:
            if isinstance(schur, np.ndarray):
                schur = np.ascontiguousarray(schur)
            n_members, n_gamma = idx.shape
            start = int(idx[0, 0]) if n_members else 0
            contiguous = n_members == 0 or np.array_equal(
                idx, start + np.arange(n_members * n_gamma).reshape(n_members, n_gamma))
            self.blocks.append((schur, start, n_members, n_gamma, None if contiguous else idx))
            covered[idx.ravel()] = True
        self.uncovered = np.flatnonzero(~covered)
        self.precision = "double"
        self.single: list[np.ndarray | None] | None = None  # float32 S (set_precision)
        self.count = 0
        self.count_single = 0  # of ``count``: the applications with float32 S
        self.time = {"Bt": 0.0, "dense": 0.0, "sparse": 0.0, "B": 0.0}
        self.dense_single = 0.0  # of time["dense"]: the float32 applications'
        self.flops = sum(2.0 * m * n * n if isinstance(op, np.ndarray)
                         else 4.0 * m * op.factor_bytes / 8 for op, _, m, n, _ in self.blocks)
        self._threads = BLAS_THREADS.dense

    def set_precision(self, precision: str) -> None:
        """How F applies the dense S (``PRECISIONS``): "double" (the default); "single", S
        stored in float32 and applied by SGEMM (float32 products and sums; numpy has no
        float32-storage, float64-accumulation GEMM), the experiment of BENCHMARKS.md whose
        KKT test meets a float32 floor; "mixed", F itself stays double and ``mult_single``
        applies the float32 copy (F_single of ``DualProblem.set_precision``: SMALSE-M's
        search directions, the gradient at the iterate by F); the S of a "schur" group
        (``GeneralisedInverse.surface_single``) is applied by SSYMV then. Vectors, Bᵀ, B and
        the groups without S (sparse solves) stay float64. "auto" is resolved by
        ``DualProblem.set_precision``."""
        if precision not in PRECISIONS or precision == "auto":
            raise ValueError(f"precision: expected one of {list(PRECISIONS[1:])}, "
                             f"got {precision!r}")
        self.precision = precision
        self.single = None if precision == "double" else [  # groups without S stay double
            schur.astype(np.float32) if isinstance(schur, np.ndarray)
            else schur.surface_single()  # the S of "schur" (SSYMV), None for solves
            for schur, *_ in self.blocks]
        if self.single is None:
            self._w32 = self._z32 = None
        else:  # kept: fresh arrays cost page faults every application
            n_local = self.w.getLocalSize()
            self._w32, self._z32 = (np.empty(n_local, np.float32) for _ in range(2))

    @property
    def single_bytes(self) -> int:
        """Bytes of the float32 copies of S (0 in double precision)."""
        return sum(s.nbytes for s in self.single or () if s is not None)

    def mult(self, mat: PETSc.Mat, x: PETSc.Vec, y: PETSc.Vec) -> None:
        self.apply(x, y, self.precision == "single")

    def mult_single(self, mat: PETSc.Mat, x: PETSc.Vec, y: PETSc.Vec) -> None:
        """F with the float32 S (``set_precision`` "single" or "mixed")."""
        if self.single is None:
            raise ValueError("precision: F_single needs set_precision('mixed') first")
        self.apply(x, y, True)

    @timed("F")
    def apply(self, x: PETSc.Vec, y: PETSc.Vec, single: bool) -> None:
        """y = F x, the dense S in float32 if ``single``."""
        t0 = time.perf_counter()
        self.b.multTranspose(x, self.w)
        t1 = time.perf_counter()
        w = self.w.getArray(readonly=True)
        z = self.z.getArray()
        t_sparse = 0.0
        with BLAS_THREADS(self._threads):
            for k, (schur, start, m, n, idx) in enumerate(self.blocks):
                if m == 0:
                    continue
                if not isinstance(schur, np.ndarray):  # sparse solves on Γ, or "schur"'s S
                    ts = time.perf_counter()
                    rows = idx if idx is not None else slice(start, start + m * n)
                    z[rows] = schur.solve_surface(
                        w[rows].reshape(m, n), self.single[k] if single else None
                    ).reshape(z[rows].shape)
                    t_sparse += time.perf_counter() - ts
                elif single and idx is None:  # float32 in the kept arrays, no temporaries
                    rows = slice(start, start + m * n)
                    w32, z32 = self._w32[rows].reshape(m, n), self._z32[rows].reshape(m, n)
                    w32[...] = w[rows].reshape(m, n)
                    np.matmul(w32, self.single[k], out=z32)
                    z[rows] = self._z32[rows]
                elif single:
                    z[idx] = (w[idx].astype(np.float32) @ self.single[k]).reshape(z[idx].shape)
                elif idx is None:
                    np.matmul(w[start:start + m * n].reshape(m, n), schur,
                              out=z[start:start + m * n].reshape(m, n))
                else:
                    z[idx] = w[idx] @ schur
        if len(self.uncovered):
            z[self.uncovered] = 0.0
        t2 = time.perf_counter()
        self.b.mult(self.z, y)
        t3 = time.perf_counter()
        self.time["Bt"] += t1 - t0
        self.time["dense"] += t2 - t1 - t_sparse
        self.time["sparse"] += t_sparse
        self.time["B"] += t3 - t2
        self.count += 1
        if single:
            self.count_single += 1
            self.dense_single += t2 - t1 - t_sparse

    def multTranspose(self, mat: PETSc.Mat, x: PETSc.Vec, y: PETSc.Vec) -> None:  # noqa: N802
        self.mult(mat, x, y)  # F is symmetric


@dataclass(frozen=True)
class NodalField:
    """A nodal vector field held per rank: the values at the nodes of the rank's subdomains.

    Attributes:
        nodes: sorted primal (body-numbering) nodes this rank holds.
        values: (n, 3) the field there.
        owned: (n,) the rank that reports and writes each node (exactly one rank per node):
            reductions (maxima, sums) and the parallel files use the owned rows only.
    """

    nodes: np.ndarray
    values: np.ndarray
    owned: np.ndarray

    @classmethod
    def replicated(cls, u: np.ndarray, comm: MPI.Comm) -> NodalField:
        """A field given in full on every rank (rank 0 owns every node)."""
        u = np.asarray(u, dtype=float).reshape(-1, 3)
        return cls(np.arange(len(u)), u, np.full(len(u), comm.rank == 0))

    def gather(self, nodes: np.ndarray, comm: MPI.Comm) -> np.ndarray:
        """(k, 3) values at the given primal nodes on every rank, from their owners (an
        allreduce of k rows: for small sets such as the contact nodes). Collective."""
        out = np.zeros((len(nodes), 3))
        pos, found = sorted_lookup(self.nodes, nodes)
        have = found.copy()
        have[found] = self.owned[pos[found]]
        out[have] = self.values[pos[have]]
        comm.Allreduce(MPI.IN_PLACE, out)
        return out


FLOATING_PC_MAX = 0.25
"""``DualProblem.suggested_preconditioner`` takes the lumped M⁻¹ where the coarse space holds
at most this fraction of the rigid modes of a decomposition whose every subdomain floats (6
per subdomain). Where the Dirichlet conditions are eliminated from K (solver.dirichlet "K")
and most subdomains touch them, G has few columns and F's spectrum spreads with the number of
subdomains (examples/punch refined to h = 0.2/6: 99, 165, 310 F for 5, 15, 40 subdomains, none
floating), which the lumped M⁻¹ undoes (310 → 198; the 200k-dof punch 324 → 169, the
plane-stress Hertz slice 856 → 152, examples/punch 109 → 69, half_cylinder 168 → 132). Where
every subdomain floats (TFETI, the two beams' lattice) the projector P does that work: the
lumped M⁻¹ gained nothing there (level 1, cases a-d: 49/102/111/134 → 56/101/127/135) nor on
examples/two_beams (half of its subdomains float: 120 → 147). BENCHMARKS.md, 21 Dec 2026."""


class DualProblem:
    """The TFETI dual of one set of contact rows: min ½λᵀFλ - λᵀd s.t. Gλ = e and contact sets.

    Attributes (see docs/INTERFACES.md): ``F`` (shell), ``d``, ``Gt`` (AIJ, rows as λ),
    ``e`` (replicated), ``coarse`` (``coarse.CoarseSpace``: G Gᵀ sparse, factorised once, shared
    by the solvers and the recovery), ``normal_idx``, ``tangent_idx`` (local
    indices), ``contact_pairs`` (global contact index r of each local pair), ``contact_weights``,
    ``contact_points``, ``contact_t1``, ``contact_t2``, ``contact_normal``; ``counts`` (all
    ranks) and ``tearing`` (this rank's block [gluing | Dirichlet | contact]) describe λ;
    ``c`` (local) is the right-hand side of B u = c / B u ≤ c: prescribed values, gaps and,
    in a load history, the previous step's tangential displacement (``slip_origin``).
    """

    @timed("setup_dual")
    def __init__(self, solvers: SubdomainSolvers, contact_rows: ContactRows,
                 slip_origin: np.ndarray | None = None) -> None:
        """``slip_origin``: (m, 2) relative tangential displacements (T1 u, T2 u) at all contact
        pairs (``contact_jumps`` of the previous load step's u) from which the friction law
        measures the slip: the tangential rows get c_t = B_t u_{k-1}, so that friction acts
        on the slip increment B_t (u - u_{k-1}); the normal rows keep the gap on the total u.
        None: from u = 0 (one load step)."""
        start = time.perf_counter()
        comm, decomp = solvers.comm, solvers.decomp
        self.solvers, self.contact_rows, self.comm = solvers, contact_rows, comm
        self.tearing = t = tear(decomp, solvers.loads, contact_rows)
        # c of B u = c / B u ≤ c, with the slip origin
        self.c = t.rhs.copy() if t.rhs is not None else np.zeros(t.n_local_rows)
        if slip_origin is not None and t.width == 3:
            origin = np.asarray(slip_origin, dtype=float)
            if origin.shape != (decomp.contact.size, 2) or not np.all(np.isfinite(origin)):
                raise ValueError(f"slip_origin: expected ({decomp.contact.size}, 2) finite "
                                 f"tangential displacements, got shape {origin.shape}")
            for j in (1, 2):
                # += : with Dirichlet dofs eliminated from K the row's fixed entries are
                # already in c (-B_D u_D); T u_{k-1} is the whole relative displacement
                self.c[t.contact_start + j::3] += origin[t.pairs, j - 1]
        self.counts = dict(t.counts, dual=t.n_rows, primal=decomp.n_primal_dofs,
                           equality=decomp.n_kernel, subdomains=decomp.n_subdomains)
        self.row_range = (t.row_start, t.row_start + t.n_local_rows)
        self.col_range = col_range = decomp.column_range
        rows, cols, vals = t.rows, t.cols, t.vals
        self.B = _aij(rows, cols, vals, self.row_range, (t.n_rows, t.n_columns),
                      col_range[1] - col_range[0], comm)

        # F: per group, the local Γ positions of each local member
        blocks = []
        for op in solvers.groups.values():
            n_gamma = len(op.surface_dofs)
            starts = np.array([decomp.columns_of(s)[0] for s in op.local_members], dtype=np.int64)
            idx = (starts - col_range[0])[:, None] + np.arange(n_gamma)
            if op.coupled is not None:  # "schur": S on the part of Γ that B touches, applied
                idx = idx[:, op.coupled]  # by op.kplus.solve_surface (DSYMV)
            blocks.append((op.schur if op.method == "dense" else op.kplus, idx))
        self._shell = _FShell(self.B, blocks)
        self.F = PETSc.Mat().createPython(
            ((self.row_range[1] - self.row_range[0], t.n_rows),) * 2, self._shell, comm=comm)
        self.F.setUp()
        self.F.setOption(PETSc.Mat.Option.SYMMETRIC, True)
        self.F_single: PETSc.Mat | None = None  # F with float32 S (set_precision "mixed")
        # the cost model's seconds of the S products and of the sparse solves per F over all
        # ranks: the figures of precision "auto" (``precision.auto_precision``)
        self.s_time, self.solve_time = s_seconds(
            ((op.cost, len(op.local_members)) for op in solvers.groups.values()), comm)
        self._asked = "double"

        # d = B K⁺ f
        self.d = self.B.createVecLeft()
        self._gamma = self.B.createVecRight()
        self._gamma.getArray()[:] = self._surface_values(solvers.kplus_load)
        self.B.mult(self._gamma, self.d)
        self.d.getArray()[:] -= self.c  # d = B K⁺ f - c: prescribed values, gaps, slip origin

        # Gᵀ = B R (rows as λ), e = Rᵀ f; G Gᵀ sparse, factorised once (coarse.CoarseSpace).
        # R at the columns of other ranks' subdomains is asked of them (kernel_at).
        lo, hi = decomp.subdomains[[0, -1]] if len(decomp.subdomains) else (0, -1)
        self.Gt = _kernel_rows(decomp, rows, cols, vals, t.n_local_rows, t.n_rows,
                               int(decomp.kernel_offsets[hi + 1] - decomp.kernel_offsets[lo]),
                               comm)
        self.e = solvers.e
        self.coarse = CoarseSpace(self.Gt, self.e)

        # contact data of the local pairs, in the INTERFACES.md layout
        self.normal_idx = (t.contact_start + t.width * np.arange(len(t.pairs))).astype(np.int32)
        self.tangent_idx = (np.stack([self.normal_idx + 1, self.normal_idx + 2], axis=1)
                            if t.width == 3 else None)
        interface = decomp.contact
        self.contact_pairs = t.pairs
        self.contact_weights = interface.weights[self.contact_pairs]
        self.contact_points = interface.points[self.contact_pairs]
        self.contact_normal = interface.normal[self.contact_pairs]
        self.contact_t1, self.contact_t2 = t.t1, t.t2
        friction = contact_rows.friction
        self.contact_friction = (None if friction is None
                                 else np.asarray(friction, dtype=float)[self.contact_pairs])
        log.info("DualProblem: %d dual dofs (%s) built in %.2f s", t.n_rows, t.counts,
                 time.perf_counter() - start)

    # ---- helpers ----------------------------------------------------------------------------
    def _surface_values(self, per_subdomain: dict[int, np.ndarray]) -> np.ndarray:
        """Concatenate the Γ parts of local per-subdomain vectors (local Γ array)."""
        parts = [per_subdomain[s][self.solvers.group_of(s).surface_dofs]
                 for s in self.solvers.local]
        return np.concatenate(parts) if parts else np.zeros(0)

    @property
    def hessian_multiplications(self) -> int:
        """Applications of F so far (the unit of Table 1), F_single's included."""
        return self._shell.count

    @property
    def precision(self) -> str:
        """How F applies the dense S (``PRECISIONS``, ``set_precision``)."""
        return self._shell.precision

    def set_precision(self, precision: str) -> None:
        """"double" (the initial one), "mixed" (F stays float64; ``F_single`` applies the S
        in float32, for the QP's search directions: ``QPProblem(A_fast=...)``), "single"
        (F itself with float32 S; the experiment of BENCHMARKS.md) or "auto" (mixed where the
        S products dominate F and take long enough: ``precision.auto_precision`` on
        ``s_time`` and ``solve_time``, double elsewhere). Where no group has an S
        (``kplus`` sparse), F_single would be F: "mixed" then leaves it None (double).
        Collective."""
        used = resolve(precision, self.s_time, self.solve_time)
        self._asked = precision
        self._shell.set_precision(used)
        if self.F_single is not None:
            self.F_single.destroy()
            self.F_single = None
        if used == "mixed" and self.comm.allreduce(self._shell.single_bytes, op=MPI.MAX):
            self.F_single = PETSc.Mat().createPython(self.F.getSizes(), _Single(self._shell),
                                                     comm=self.comm)
            self.F_single.setUp()

    def precision_report(self) -> dict:
        """The precision of F for summary.json: the precision used (``option``), the option
        asked (``asked``: "auto" resolves to double or mixed), the cost model's ms of the S
        products and of the sparse solves per F application (the figures of "auto"),
        applications of F with float32 S and with float64 S, and the bytes of the float32
        copies of S (all ranks; under mixed the float64 S is kept beside them)."""
        sh = self._shell
        single = self.comm.allreduce(sh.single_bytes)
        return dict(option=sh.precision, asked=self._asked,
                    s_ms_per_f=round(1e3 * self.s_time, 3),
                    solves_ms_per_f=round(1e3 * self.solve_time, 3), f_single=sh.count_single,
                    f_double=sh.count - sh.count_single, single_s_bytes=single)

    @property
    def suggested_preconditioner(self) -> str:
        """What ``-qps_pc auto`` applies: "lumped" where few subdomains float
        (``FLOATING_PC_MAX``), else "none"."""
        floating = self.counts["equality"] / (6.0 * max(self.counts["subdomains"], 1))
        return "lumped" if floating <= FLOATING_PC_MAX else "none"

    @property
    def n_equality_rows(self) -> int:
        """Rows of the gluing and Dirichlet blocks, over all ranks."""
        return self.counts["gluing"] + self.counts["dirichlet"]

    def create_vec(self) -> PETSc.Vec:
        """A zero vector with the layout of λ."""
        v = self.B.createVecLeft()
        v.set(0.0)
        return v

    # ---- primal recovery --------------------------------------------------------------------
    def equality_rows(self) -> np.ndarray:
        """Local mask of the gluing and Dirichlet rows (those that hold with equality): the
        leading part of each rank's block of λ."""
        return np.arange(self.tearing.n_local_rows) < self.tearing.contact_start

    def rigid_coefficients(self, lam: PETSc.Vec, sticking: np.ndarray | None = None
                           ) -> np.ndarray:
        """α (n_eq,) of u = K⁺(f - Bᵀλ) + Rα from the rows where B u = c (collective).

        The gluing and Dirichlet rows E hold with equality at any solution, so B_E u = c_E
        gives α = (G_E G_Eᵀ)⁻¹ G_E (Fλ - d) exactly when every body has a Dirichlet part
        (G_E G_Eᵀ from ``coarse.restricted``, the factor SMALSE-M's homogenisation uses too).
        If some body is held by contact only (G_E G_Eᵀ singular), the normal contact rows with
        λ_ν > 0 (in contact, B u = c there too) are added, then the tangential rows of the
        local pairs in ``sticking`` (``ContactQP.sticking``: strictly inside their friction
        ellipse, so no relative tangential displacement, B_t u = 0). If the rigid motion is
        still not fixed (e.g. a body that only slides on its contact), ValueError.
        """
        rows = self.equality_rows()
        space = self.coarse.restricted(rows)
        if space.singular:
            ln = lam.getArray(readonly=True)[self.normal_idx]
            scale = self.comm.allreduce(float(np.max(ln, initial=0.0)), op=MPI.MAX)
            rows[self.normal_idx[ln > 1e-10 * scale]] = True
            space = self.coarse.restricted(rows)
            if space.singular and sticking is not None and self.tangent_idx is not None:
                rows[self.tangent_idx[np.asarray(sticking, dtype=bool)].ravel()] = True
                space = self.coarse.restricted(rows)
            if space.singular:
                raise ValueError(
                    f"lam: the rigid motions of the subdomains are not fixed by the gluing, "
                    f"Dirichlet, active normal contact and sticking rows (G_S G_Sᵀ has "
                    f"condition estimate {space.condition:.1e}): a body held by contact only "
                    f"must be pressed onto its contact, and stick to it where it is free to "
                    f"slide, so that those rows fix its rigid motion")
        r, c, alpha = self.create_vec(), space.create_vec(), space.create_vec()
        self.F.mult(lam, r)
        r.axpy(-1.0, self.d)
        space.G(r, c)
        space.solve(c, alpha)
        out = space.gather(alpha)
        for v in (r, c, alpha):
            v.destroy()
        return out

    def _subdomain_displacements(self, lam: PETSc.Vec, sticking: np.ndarray | None = None
                                 ) -> dict[int, np.ndarray]:
        """u_s = K⁺(f_s - B_sᵀλ) + R_s α_s of every local subdomain, the prescribed values at
        dofs eliminated from K (collective: Bᵀλ and α; ``sticking`` as in
        ``rigid_coefficients``)."""
        alpha = self.rigid_coefficients(lam, sticking)
        self.B.multTranspose(lam, self._gamma)
        btl = self._gamma.getArray(readonly=True)
        decomp = self.solvers.decomp
        c0 = self.col_range[0]
        rhs = {}
        for s in self.solvers.local:
            op = self.solvers.group_of(s)
            rhs[s] = self.solvers.load[s].copy()
            a, b = decomp.columns_of(s)
            rhs[s][op.surface_dofs] -= btl[a - c0: b - c0]
        sol = self.solvers.apply_kplus(rhs)
        for s in self.solvers.local:
            op = self.solvers.group_of(s)
            sol[s] += op.kernel @ alpha[decomp.kernel_slice(s)]
            if len(op.fixed):  # eliminated from K: the prescribed values
                sol[s][op.fixed] = self.solvers.fixed_values[s]
        return sol

    def _recover_sums(self, lam: PETSc.Vec, sticking: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(nodes, Σ u_s over the local copies, number of local copies) at the sorted primal
        nodes of this rank's subdomains (collective, as ``_subdomain_displacements``)."""
        sol = self._subdomain_displacements(lam, sticking)
        decomp = self.solvers.decomp
        nodes = decomp.nodes
        acc = np.zeros((len(nodes), 3))
        hits = np.zeros(len(nodes))
        for s in self.solvers.local:
            u_s = sol[s]
            at = decomp.position(decomp.nodes_of(s))
            acc[at] += u_s.reshape(-1, 3)
            hits[at] += 1.0
        return nodes, acc, hits

    def recover_local(self, lam: PETSc.Vec, sticking: np.ndarray | None = None) -> NodalField:
        """u = K⁺(f - Bᵀλ) + Rα at the nodes of this rank's subdomains, averaged over their
        local copies (they agree where the gluing holds); nothing of other ranks is formed.
        Collective."""
        nodes, acc, hits = self._recover_sums(lam, sticking)
        owned = self.solvers.decomp.node_owner == self.comm.rank
        return NodalField(nodes, acc / hits[:, None], owned)

    def recover(self, lam: PETSc.Vec, sticking: np.ndarray | None = None) -> np.ndarray:
        """Primal displacement u (n_primal_nodes, 3) on the two-body nodes, replicated on
        every rank: the average over all copies of each node (collective; for checks and
        small problems; the studies use ``recover_local``)."""
        nodes, acc, hits = self._recover_sums(lam, sticking)
        n_nodes = self.solvers.decomp.n_primal_nodes
        total, count = np.zeros((n_nodes, 3)), np.zeros(n_nodes)
        total[nodes], count[nodes] = acc, hits
        self.comm.Allreduce(MPI.IN_PLACE, total)
        self.comm.Allreduce(MPI.IN_PLACE, count)
        return total / count[:, None]

    def reactions(self, lam: PETSc.Vec, sticking: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """(dofs, forces): the force each support exerts at the fixed primal dofs, summed on
        this rank (add over ranks); collective.

        At a Dirichlet row: −λ of the row (K u = f − Bᵀλ, the rows are +1 on their dof). At
        a dof eliminated from K: the same force from the primal, (K_s u_s − f_s) there on
        every local copy, plus the contact force there that B no longer carries
        (``Tearing.fixed_entries``), so that both give one number."""
        t, decomp = self.tearing, self.solvers.decomp
        dofs, _ = self.solvers.loads.dirichlet(decomp)
        lam_local = lam.getArray(readonly=True)
        out_dofs = [dofs[t.dirichlet_index]]
        out = [-lam_local[t.n_gluing:t.contact_start]]
        if decomp.fixed is None or len(decomp.fixed) == 0:
            return out_dofs[0], out[0]
        sol = self._subdomain_displacements(lam, sticking)
        for s in self.solvers.local:
            op = self.solvers.group_of(s)
            if len(op.fixed):
                out_dofs.append(decomp.primal_dofs(s, op.fixed))
                out.append(op.lift.T @ sol[s] - self.solvers.fixed_load[s])
        if t.fixed_entries is not None:
            rows, primal, vals = t.fixed_entries
            out_dofs.append(primal)
            out.append(vals * lam_local[rows])
        return np.concatenate(out_dofs), np.concatenate(out)

    @property
    def primal_points(self) -> np.ndarray:
        """(n_primal_nodes, 3) coordinates of the two-body nodes (order of ``recover``),
        replicated (collective; for checks and small problems)."""
        decomp = self.solvers.decomp
        return decomp.replicate(decomp.points)

    def contact_jumps(self, u: np.ndarray | NodalField
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N u, T1 u, T2 u) at all contact pairs (contact-interface numbering), on every rank,
        from ``recover`` or ``recover_local`` (then the pair nodes' values are gathered).
        Collective for a NodalField."""
        contact = self.solvers.decomp.contact
        master = contact.coupling()[1]
        if isinstance(u, NodalField):
            both = u.gather(np.concatenate([master, contact.primal2]), self.comm)
            jump = contact.master_values(both[:len(master)]) - both[len(master):]
        else:
            jump = contact.master_values(u[master]) - u[contact.primal2]
        return contact.project(jump, self.contact_rows.t1, self.contact_rows.t2)

    def destroy(self) -> None:
        """Free the PETSc objects (collective)."""
        self.coarse.destroy()
        for obj in (self.F, self.F_single, self.B, self.Gt, self.d, self._gamma,
                    self._shell.w, self._shell.z):
            if obj is not None:
                obj.destroy()
