"""TFETI tearing: the constraint matrix B (each rank its rows) and the generalised inverse K⁺.

Every subdomain gets its own copy of the nodes it touches; the rows of B are

- gluing: a node with c copies gets c - 1 conditions per component (a chain over the copies
  sorted by subdomain), so B has full row rank on the gluing block;
- Dirichlet: one row per fixed two-body dof (node and component), on its first copy, with the
  prescribed value in the right-hand side c;
- contact: per contact pair, the rows ν, t1, t2 (ν only for a frictionless scene) of
  (u¹ - u²) taken on the first copies, the gap in c; a pair whose two nodes are both clamped
  is redundant with the Dirichlet rows and kept unless the scene drops it (Table 1 counts it).

B acts only on the dofs of each subdomain's surface Γ_s (its boundary nodes), so columns are
numbered in the "Γ space": subdomain s owns columns offset[s] .. offset[s+1], 3 per surface node
(``orthofric.decomposition``). Each rank builds only its own rows, from the gluing pairs and
first copies the decomposition's rendezvous found; λ is ordered rank by rank.
"""

from __future__ import annotations

from mpi4py import MPI

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg

from orthofric.decomposition import Decomposition
from orthofric.geometry import sorted_lookup

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ContactScene:
    """Which contact rows a dual has: ν only (frictionless) or ν, t1, t2, and the axes.

    Attributes:
        frictional: include the tangential rows t1, t2.
        t1, t2: orthotropy axes, (3,) or (m, 3) per contact pair; default e1, e2.
        drop_clamped_pairs: leave out pairs whose two nodes are both clamped (redundant rows).
        friction: (m, 2) coefficients (F1, F2) per contact pair (contacts of a problem with
            different coefficients); None: those of the friction case, at every pair.
    """

    frictional: bool = True
    t1: tuple[float, ...] | np.ndarray | None = None
    t2: tuple[float, ...] | np.ndarray | None = None
    drop_clamped_pairs: bool = False
    friction: np.ndarray | None = None


@dataclass(frozen=True)
class Tearing:
    """This rank's rows of B in Γ-space columns (COO triplets) and their meaning.

    The rank's block of λ is [gluing | Dirichlet | contact] (rows ``row_start`` onwards): its
    gluing pairs (``Decomposition.gluing``), the fixed dofs whose node has its first copy
    here, and the contact pairs whose Ω¹ node has its first copy here, pair-major: local rows
    ``contact_start + width * i + (0: ν, 1: t1, 2: t2)`` for local pair i, ``width`` 3 or 1.
    ``counts`` are totals over all ranks (Table 1).
    """

    rows: np.ndarray  # local row index
    cols: np.ndarray  # global Γ column
    vals: np.ndarray
    n_gluing: int  # local rows of each block
    n_dirichlet: int
    pairs: np.ndarray  # this rank's contact pair indices r (contact-interface numbering)
    width: int
    t1: np.ndarray  # (n_pairs, 3) axes of this rank's pairs
    t2: np.ndarray
    n_columns: int
    row_start: int
    n_rows: int  # dual dimension (all ranks)
    dirichlet_index: np.ndarray  # position in loads.dirichlet(decomp)[0] of each Dirichlet row
    counts: dict[str, int] = field(default_factory=dict)
    rhs: np.ndarray | None = None  # local c of B u = c / B u ≤ c (Dirichlet values, gaps)

    @property
    def contact_start(self) -> int:
        """First local contact row."""
        return self.n_gluing + self.n_dirichlet

    @property
    def n_local_rows(self) -> int:
        """Rows of λ on this rank."""
        return self.contact_start + self.width * len(self.pairs)

    def row_keys(self) -> np.ndarray:
        """(n_local_rows, 3) what each local row is, the same on any number of ranks:
        (0, a, b) a gluing row between Γ columns a < b, (1, column, 0) a Dirichlet row,
        (2, r, j) row j (ν, t1, t2) of contact pair r. To compare λ across rank counts."""
        g, n_dir = self.n_gluing, self.n_dirichlet
        keys = np.zeros((self.n_local_rows, 3), dtype=np.int64)
        keys[:g, 1], keys[:g, 2] = self.cols[:g], self.cols[g:2 * g]
        keys[g:g + n_dir] = np.c_[np.ones(n_dir, dtype=np.int64), self.cols[2 * g:2 * g + n_dir],
                                  np.zeros(n_dir, dtype=np.int64)]
        contact = np.arange(self.width * len(self.pairs))
        keys[g + n_dir:] = np.c_[np.full(len(contact), 2), self.pairs[contact // self.width],
                                 contact % self.width]
        return keys

    def matrix(self) -> sp.csr_matrix:
        """This rank's rows of B as a scipy CSR matrix (n_local_rows x n_columns): B itself
        on one rank, for serial checks."""
        return sp.csr_matrix((self.vals, (self.rows, self.cols)),
                             shape=(self.n_local_rows, self.n_columns))


def clamped_pairs(decomp: Decomposition, loads, clamped: np.ndarray | None = None
                  ) -> np.ndarray:
    """(m,) mask of the contact pairs whose two nodes are both clamped (all components).

    Their contact rows are redundant with the Dirichlet rows, so λ is not unique there (u is);
    ``ContactScene.drop_clamped_pairs`` leaves them out. ``clamped``: the clamped primal nodes,
    if already known.
    """
    if clamped is None:
        clamped = _clamped_nodes(loads.dirichlet(decomp)[0])
    contact = decomp.contact
    return np.isin(contact.primal1, clamped) & np.isin(contact.primal2, clamped)


def _clamped_nodes(dofs: np.ndarray) -> np.ndarray:
    """Nodes all three of whose dofs are in ``dofs``."""
    nodes, counts = np.unique(np.asarray(dofs) // 3, return_counts=True)
    return nodes[counts == 3]


def _first_columns(decomp: Decomposition, nodes: np.ndarray) -> np.ndarray:
    """The first Γ column of each given primal node, on every rank (an allreduce over the
    given nodes: for small sets such as the contact nodes); -1 if on no subdomain surface."""
    out = np.full(len(nodes), -1, dtype=np.int64)
    pos, here = sorted_lookup(decomp.first_nodes, nodes)
    out[here] = decomp.first_columns[pos[here]]
    decomp.comm.Allreduce(MPI.IN_PLACE, out, op=MPI.MAX)
    return out


def tear(decomp: Decomposition, loads, scene: ContactScene) -> Tearing:
    """This rank's rows of B = [gluing; Dirichlet; contact] and of its right-hand side c for a
    load case (``orthofric.model.discretise.ModelLoads``: ``dirichlet(decomp)``) and a contact
    scene (collective).

    B u = c on the gluing (0) and Dirichlet rows (the prescribed values), B u ≤ c on the
    normal contact rows (the gap); the tangential rows have c = 0.
    """
    comm, comp = decomp.comm, np.arange(3)
    # gluing: the chain over the copies of each node (pairs found by decompose)
    a, b = decomp.gluing[:, 0], decomp.gluing[:, 1]
    n_glue = 3 * len(a)
    g_rows = np.arange(n_glue)
    rows = [g_rows, g_rows]
    cols = [(a[:, None] + comp).ravel(), (b[:, None] + comp).ravel()]
    vals = [np.ones(n_glue), -np.ones(n_glue)]
    # Dirichlet: the fixed dofs whose node has its first copy here
    dofs, values = loads.dirichlet(decomp)
    pos, here = sorted_lookup(decomp.first_nodes, dofs // 3)
    if comm.allreduce(int(here.sum())) != len(dofs):
        raise ValueError("dirichlet: a fixed node is not on a subdomain surface")
    n_dir = int(here.sum())
    rows.append(n_glue + np.arange(n_dir))
    cols.append(decomp.first_columns[pos[here]] + dofs[here] % 3)
    vals.append(np.ones(n_dir))
    # contact: pair-major (ν, t1, t2) rows on the first copies, each pair on the rank of the
    # first copy of its Ω¹ node
    contact = decomp.contact
    t1, t2 = contact.axes(scene.t1, scene.t2)
    kept = np.arange(contact.size)
    if scene.drop_clamped_pairs:
        kept = kept[~clamped_pairs(decomp, loads, _clamped_nodes(dofs))]
    first = _first_columns(decomp, np.concatenate([contact.primal1[kept],
                                                   contact.primal2[kept]]))
    c1, c2 = first[:len(kept)], first[len(kept):]
    mine = decomp.rank_of_column(c1) == comm.rank
    pairs, c1, c2 = kept[mine], c1[mine], c2[mine]
    directions = [contact.normal[pairs]] + ([t1[pairs], t2[pairs]] if scene.frictional else [])
    width = len(directions)
    start = n_glue + n_dir
    for j, direction in enumerate(directions):
        r = np.repeat(start + width * np.arange(len(pairs)) + j, 3)
        rows += [r, r]
        cols += [(c1[:, None] + comp).ravel(), (c2[:, None] + comp).ravel()]
        vals += [direction.ravel(), -direction.ravel()]
    n_local = start + width * len(pairs)
    rhs = np.zeros(n_local)
    rhs[n_glue:start] = values[here]
    if contact.gap is not None:
        rhs[start::width] = contact.gap[pairs]
    totals = comm.allreduce(np.array([n_glue, n_dir, width * len(pairs), len(pairs)]))
    counts = dict(zip(("gluing", "dirichlet", "contact", "pairs"), map(int, totals),
                      strict=True))
    row_start = comm.exscan(n_local)  # None on rank 0
    return Tearing(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), n_glue,
                   n_dir, pairs, width, t1[pairs], t2[pairs], decomp.n_columns,
                   int(row_start or 0), int(totals[:3].sum()), np.flatnonzero(here), counts,
                   rhs)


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
