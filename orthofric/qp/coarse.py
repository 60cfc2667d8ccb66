"""The coarse space of TFETI: G = (Gt)ᵀ, G Gᵀ assembled sparse and factorised once.

One object serves every use of (G Gᵀ)⁻¹: the projector P = I - Gᵀ(G Gᵀ)⁻¹G onto ker G
(SMALSE-M, the projected CG), the least-norm solution Gᵀ(G Gᵀ)⁻¹e (homogenisation) and, on
a subset of the rows, the rigid-body coefficients of the primal recovery.

G Gᵀ = Gtᵀ Gt is a PETSc AIJ product: subdomain i couples only with its neighbours, so it is
sparse, with 6 x 6 blocks. It is factorised by a sparse Cholesky through PETSc (CHOLMOD by
default; MUMPS or PETSc's own on request; dense LAPACK on request up to ``DENSE_MAX``
unknowns). On several ranks the factor is redundant: each rank assembles the whole G Gᵀ
from the ranks' sequential products of their rows of Gt (one allgather of sparse entries) and
factorises it, and a coarse solve is one gather of the right-hand side, no communication in
the triangular solves. Measured (BENCHMARKS.md, "Coarse space"): CHOLMOD solves fastest from
192 unknowns on (level 2) to 12,288 (level 8, synthetic), on 1 and 2 ranks; a distributed
MUMPS factor is 3-6x slower per solve on 2 ranks; dense LAPACK is slower from level 2 on.

Coarse vectors are PETSc Vecs in the column layout of Gt (``create_vec``); e is replicated.
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import numpy as np
import scipy.sparse as sp

from orthofric.profiling import event, timed

DENSE_MAX = 600
"""Largest n_eq that may be factorised dense (LAPACK through PETSc's SeqDense)."""


SOLVERS = ("auto", "mumps", "cholmod", "petsc", "dense")
"""Factorisations: auto (CHOLMOD, MUMPS for the distributed layout), or one by name."""


LAYOUTS = ("redundant", "distributed")
"""Redundant: one sequential factor per rank; distributed: one MUMPS factor over the ranks."""


SINGULAR_CONDITION = 1e10
"""G Gᵀ counts as singular when its condition estimate exceeds this (rigid motions of a body
not fixed by the rows: the eigenvalue ratio of such a G Gᵀ is round-off, about 1e-16)."""


_INVERSE_ITS = 3  # inverse iterations of the condition estimate


class CoarseSpace:
    """G x = e with G Gᵀ factorised once (collective).

    Args:
        Gt: Gᵀ (n x n_eq AIJ, rows distributed like x).
        e: right-hand side of G x = e (replicated, n_eq); zeros if None.
        rows: local boolean mask of the rows of Gt to keep (G_S = Gtᵀ diag(rows)), or None.
        solver: one of :data:`SOLVERS`.
        weights: local row weights w (G = Gtᵀ diag(w), e.g. the scaling of the circular
            variables), or None. Rows and weights are applied in the products, so every
            space on one Gt shares it (no copy per restriction or scaling).
        layout: one of :data:`LAYOUTS`.
        require_full_rank: refuse a singular G Gᵀ (ValueError naming Gt); otherwise
            ``singular`` tells and the solves must not be used.

    Attributes:
        n_eq: number of equality constraints (columns of Gt).
        e: replicated right-hand side.
        matrix: G Gᵀ (AIJ): in the column layout of Gt for the distributed layout, the whole
            matrix on every rank (SeqAIJ) for the redundant one.
        condition: estimate of the condition number of G Gᵀ (inverse iteration).
        singular: condition > SINGULAR_CONDITION.
        solver: the factorisation used.
        weights: the local row weights (rows mask times weights), or None.
    """

    def __init__(self, Gt: PETSc.Mat, e: np.ndarray | None = None,
                 rows: np.ndarray | None = None, solver: str = "auto",
                 layout: str = "redundant", require_full_rank: bool = True,
                 weights: np.ndarray | None = None) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver: expected one of {SOLVERS}, got {solver!r}")
        if layout not in LAYOUTS:
            raise ValueError(f"layout: expected one of {LAYOUTS}, got {layout!r}")
        self.comm: MPI.Comm = Gt.getComm().tompi4py()
        n_eq = Gt.getSize()[1]
        self.n_eq = n_eq
        e = np.zeros(n_eq) if e is None else np.asarray(e, dtype=float)
        if e.shape != (n_eq,):
            raise ValueError(f"e: expected a replicated array of shape ({n_eq},), got {e.shape}")
        if not np.all(np.isfinite(e)):
            raise ValueError("e: expected finite entries")
        self.e = e.copy()
        if solver == "dense" and n_eq > DENSE_MAX:
            raise ValueError(f"solver: dense only up to DENSE_MAX = {DENSE_MAX} unknowns, "
                             f"got n_eq = {n_eq}")
        self._owns_gt = Gt.getType() in (PETSc.Mat.Type.DENSE, PETSc.Mat.Type.SEQDENSE,
                                         PETSc.Mat.Type.MPIDENSE)
        if self._owns_gt:
            Gt = Gt.convert(PETSc.Mat.Type.AIJ, PETSc.Mat())  # a copy: the caller's stays
        # finite entries: the ∞-norm (largest row sum) is finite; no copy of the values
        if not np.isfinite(Gt.norm(PETSc.NormType.INFINITY)):
            raise ValueError("Gt: expected finite entries")
        n_loc = Gt.getLocalSize()[0]
        w = None  # rows mask times weights
        if rows is not None:
            rows = np.asarray(rows, dtype=bool)
            if rows.shape != (n_loc,):
                raise ValueError(f"rows: expected a local mask of {n_loc} entries, got shape "
                                 f"{rows.shape}")
            w = rows.astype(float)
        if weights is not None:
            weights = np.asarray(weights, dtype=float)
            if weights.shape != (n_loc,):
                raise ValueError(f"weights: expected a local array of {n_loc} entries, got "
                                 f"shape {weights.shape}")
            if not np.all(np.isfinite(weights)):
                raise ValueError("weights: expected finite entries")
            w = weights.copy() if w is None else w * weights  # not the caller's buffer
        self.weights = w  # G = Gtᵀ diag(w): local row weights of Gt, or None (all ones)
        # PETSc's inode kernels (rows of equal pattern: here the 12 entries of every row of
        # B R) make Gᵀy 3.5x slower than the plain CSR product (measured at level 3)
        Gt.setOption(PETSc.Mat.Option.USE_INODES, False)
        self.Gt = Gt  # shared, not copied: the weights are applied in the products
        self._restricted: list[tuple[np.ndarray, CoarseSpace]] = []
        self._solver_arg = solver
        self._c, self._c2, self._y = Gt.createVecRight(), Gt.createVecRight(), Gt.createVecRight()
        self._v = Gt.createVecLeft()
        self._w = self._xw = None
        if w is not None:
            self._w, self._xw = Gt.createVecLeft(), Gt.createVecLeft()
            self._w.getArray()[:] = w
        lo, hi = self._c.getOwnershipRange()
        self._e_vec = Gt.createVecRight()
        self._e_vec.getArray()[:] = self.e[lo:hi]
        self._range = (lo, hi)
        with event("setup_coarse"):
            self.layout = "redundant" if self.comm.size == 1 else layout
            self.solver = solver if solver != "auto" else (
                "mumps" if self.layout == "distributed" else "cholmod")
            if self.layout == "distributed" and self.solver != "mumps":
                raise ValueError(f"layout: distributed needs solver mumps, got {self.solver!r}")
            if self.layout == "redundant" and self.comm.size > 1:
                self.matrix = self._gram_everywhere(w)
            elif self._w is None:
                self.matrix = Gt.transposeMatMult(Gt)
            else:  # (diag(w) Gt)ᵀ(diag(w) Gt) from a copy that lives only for the product
                scaled = Gt.copy()
                scaled.diagonalScale(L=self._w)
                self.matrix = scaled.transposeMatMult(scaled)
                scaled.destroy()
            self.matrix.setOption(PETSc.Mat.Option.SYMMETRIC, True)
            self._factorise()
            self.condition = self._condition_estimate()
        self.singular = not self.condition <= SINGULAR_CONDITION
        if self.singular and require_full_rank:
            self.destroy()
            raise ValueError(f"Gt: G Gᵀ is singular (condition estimate {self.condition:.1e} "
                             f"> {SINGULAR_CONDITION:.0e}), expected G of full row rank")

    def scaled(self, weights: np.ndarray) -> CoarseSpace:
        """The coarse space of G diag(weights) (same Gt and e, no copy of Gt; collective):
        the equality constraints in variables x = diag(weights) y."""
        w = np.asarray(weights, dtype=float)
        return CoarseSpace(self.Gt, self.e, None, self._solver_arg, self.layout,
                           weights=w if self.weights is None else self.weights * w)

    def _gram_everywhere(self, w: np.ndarray | None) -> PETSc.Mat:
        """The whole G Gᵀ on every rank (SeqAIJ), for the redundant factor: each rank's rows
        r of Gt give (diag(w) Gt_r)ᵀ(diag(w) Gt_r) by a sequential product, and one
        allgather of those sparse products' entries sums them (G Gᵀ has 76 entries a row).
        The parallel MPIAIJ product and the gather of its result cost each rank 3x the
        serial product's memory (level 6 on 2 ranks: +0.14 GB per restricted space)."""
        comm, n_eq = self.comm, self.n_eq
        ai, aj, av = self.Gt.getValuesCSR()  # local rows, global columns
        if w is not None:
            av = av * np.repeat(w, np.diff(ai))
        local = PETSc.Mat().createAIJ(size=(len(ai) - 1, n_eq), csr=(ai, aj, av),
                                      comm=PETSc.COMM_SELF)
        del ai, aj, av
        part = local.transposeMatMult(local)
        local.destroy()
        pi, pj, pv = part.getValuesCSR()
        part.destroy()
        pr = np.repeat(np.arange(n_eq, dtype=np.int64), np.diff(pi))
        counts = np.array(comm.allgather(len(pv)), dtype=np.int64)
        everything = []
        for mine, dtype in ((pr, np.int64), (pj.astype(np.int64), np.int64), (pv, float)):
            out = np.empty(int(counts.sum()), dtype=dtype)
            comm.Allgatherv(np.ascontiguousarray(mine, dtype=dtype), [out, counts])
            everything.append(out)
        total = sp.csr_matrix((everything[2], (everything[0], everything[1])),
                              shape=(n_eq, n_eq))
        del everything
        total.sum_duplicates()
        return PETSc.Mat().createAIJ(
            size=(n_eq, n_eq), csr=(total.indptr.astype(PETSc.IntType),
                                    total.indices.astype(PETSc.IntType), total.data),
            comm=PETSc.COMM_SELF)

    # ---- factorisation ----------------------------------------------------------------------
    def _factorise(self) -> None:
        if self.layout == "distributed":
            mat, comm = self.matrix, self.comm
            self._scatter = None
        else:
            mat = self.matrix  # the whole G Gᵀ on every rank (``_gram_everywhere``)
            comm = PETSc.COMM_SELF
            self._scatter, self._full = PETSc.Scatter.toAll(self._c)
            self._full_out = self._full.duplicate()
        if self.solver == "dense":
            mat = mat.convert(PETSc.Mat.Type.SEQDENSE, PETSc.Mat())
        self._factored = mat
        ksp = PETSc.KSP().create(comm)
        ksp.setOperators(mat)
        ksp.setType(PETSc.KSP.Type.PREONLY)
        pc = ksp.getPC()
        pc.setType(PETSc.PC.Type.CHOLESKY)
        pc.setFactorSolverType("petsc" if self.solver == "dense" else self.solver)
        try:
            ksp.setUp()
            failed = pc.getFailedReason() != 0
        except PETSc.Error:
            failed = True
        self._ksp = ksp
        self._failed = bool(self.comm.allreduce(int(failed), op=MPI.MAX))

    def _condition_estimate(self) -> float:
        """‖GGᵀ‖_∞ ‖(GGᵀ)⁻¹x‖ / ‖x‖ after a few inverse iterations from a deterministic
        start: a lower bound of ‖GGᵀ‖_∞ / λ_min, sharp enough to tell round-off pivots."""
        if self._failed:
            return np.inf
        if self.n_eq == 0:
            return 1.0
        norm = self.matrix.norm(PETSc.NormType.INFINITY)
        if norm == 0.0:
            return np.inf
        x, y = self._c2, self.create_vec()
        lo, hi = self._range
        x.getArray()[:] = 1.0 + 0.5 * np.sin(np.arange(lo, hi) * 0.9871 + 0.3)
        x.scale(1.0 / x.norm())
        growth = 0.0
        for _ in range(_INVERSE_ITS):
            self._solve(x, y)
            growth = y.norm()
            if not np.isfinite(growth) or growth == 0.0:
                y.destroy()
                return np.inf
            y.copy(x)
            x.scale(1.0 / growth)
        y.destroy()
        return float(norm * growth)

    def _solve(self, y: PETSc.Vec, out: PETSc.Vec) -> None:
        if self._scatter is None:
            self._ksp.solve(y, out)
            return
        self._scatter.scatter(y, self._full, PETSc.InsertMode.INSERT_VALUES,
                              PETSc.ScatterMode.FORWARD)
        self._ksp.solve(self._full, self._full_out)
        lo, hi = self._range
        out.getArray()[:] = self._full_out.getArray(readonly=True)[lo:hi]

    # ---- the operations ---------------------------------------------------------------------
    def create_vec(self) -> PETSc.Vec:
        """A zero coarse vector (the column layout of Gt)."""
        v = self.Gt.createVecRight()
        v.set(0.0)
        return v

    def local_part(self, y: np.ndarray) -> np.ndarray:
        """The entries of a replicated coarse array owned by this rank."""
        lo, hi = self._range
        return np.asarray(y)[lo:hi]

    def gather(self, y: PETSc.Vec) -> np.ndarray:
        """A coarse Vec as a replicated numpy array (collective)."""
        return np.concatenate(self.comm.allgather(y.getArray(readonly=True).copy()))

    def G(self, x: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = G x (coarse, collective)."""
        if self._w is None:
            self.Gt.multTranspose(x, out)
            return
        self._xw.pointwiseMult(x, self._w)
        self.Gt.multTranspose(self._xw, out)

    def Gt_mult(self, y: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = Gᵀ y (layout of x, collective)."""
        self.Gt.mult(y, out)
        if self._w is not None:
            out.pointwiseMult(out, self._w)

    @timed("coarse")
    def solve(self, y: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = (G Gᵀ)⁻¹ y (collective; out may be y)."""
        if self.singular:
            raise ValueError(f"G Gᵀ is singular (condition estimate {self.condition:.1e}): "
                             "no solve")
        self._solve(y, out)

    def range_part(self, x: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = Q x = Gᵀ(G Gᵀ)⁻¹G x, the part of x in range Gᵀ (collective; out ≠ x)."""
        with event("coarse_projector"):
            self.G(x, self._c)
            self.solve(self._c, self._y)
            self.Gt_mult(self._y, out)

    def project(self, x: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = P x = x - Gᵀ(G Gᵀ)⁻¹G x, the projection onto ker G (collective; out may
        be x)."""
        self.range_part(x, self._v)
        if out.handle != x.handle:
            x.copy(out)
        out.axpy(-1.0, self._v)

    def energy(self, gx: PETSc.Vec, out: PETSc.Vec) -> float:
        """(gx)ᵀ(G Gᵀ)⁻¹ gx = ‖L⁻¹ gx‖² for G Gᵀ = L Lᵀ, with out = (G Gᵀ)⁻¹ gx (collective;
        out ≠ gx). The squared norm of Ĝ x = L⁻¹G x of SMALSE-M without L."""
        self.solve(gx, out)
        return max(0.0, gx.dot(out))

    def least_norm(self, out: PETSc.Vec, free: np.ndarray | None = None) -> None:
        """out = Gᵀ(G Gᵀ)⁻¹ e, the least-norm solution of G x = e (collective).

        With a local boolean mask ``free`` (the unconstrained entries), the least-norm solution
        supported on those entries only, G_fᵀ(G_f G_fᵀ)⁻¹ e, when G_f has full row rank (for
        the TFETI dual: the gluing and Dirichlet multipliers, whose G_f G_fᵀ is the one the
        recovery factorises too, see :meth:`restricted`). Then x has zero contact part, the
        homogenisation shifts no bound or ellipse centre, and 0 is feasible for every set
        containing 0. Falls back to the full least-norm solution otherwise.
        """
        space = self if free is None else self.restricted(free)
        if space.singular:
            space = self
        space.solve(space._e_vec, space._y)
        space.Gt_mult(space._y, out)

    def residual_norm(self, x: PETSc.Vec) -> float:
        """‖G x - e‖ (collective)."""
        self.G(x, self._c2)
        self._c2.axpy(-1.0, self._e_vec)
        return self._c2.norm()

    def restricted(self, rows: np.ndarray) -> CoarseSpace:
        """The coarse space of the rows ``rows`` (local mask) of Gt, same e; built once per
        mask and kept (collective). May be ``singular``: check before solving."""
        rows = np.asarray(rows, dtype=bool)
        for mask, space in self._restricted:
            same = mask.shape == rows.shape and bool(np.array_equal(mask, rows))
            if self.comm.allreduce(int(same), op=MPI.MIN):
                return space
        space = CoarseSpace(self.Gt, self.e, rows, self._solver_arg, self.layout,
                            require_full_rank=False, weights=self.weights)
        self._restricted.append((rows.copy(), space))
        return space

    def destroy(self) -> None:
        """Free the PETSc objects (collective)."""
        for _, space in self._restricted:
            space.destroy()
        self._restricted = []
        objs = [self._c, self._c2, self._y, self._v, self._e_vec, self._w, self._xw,
                getattr(self, "matrix", None), getattr(self, "_ksp", None)]
        if self._owns_gt:
            objs.append(self.Gt)
        if getattr(self, "_factored", None) is not None and self._factored is not self.matrix:
            objs.append(self._factored)
        if getattr(self, "_scatter", None) is not None:
            objs += [self._scatter, self._full, self._full_out]
        for obj in objs:
            if obj is not None:
                obj.destroy()
