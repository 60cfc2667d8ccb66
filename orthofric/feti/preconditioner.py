"""Preconditioners of the TFETI dual F = B K⁺ Bᵀ: M⁻¹ = B_D S B_Dᵀ (Farhat, Mandel, Roux;
Klawonn and Widlund for the scaling), handed to the QP solver, which applies it in face
(``-qps_pc``: only in KPRGP's CG steps on the free variables, so that the bounds and
ellipses stay separable; Dostál, *Optimal Quadratic Programming Algorithms*, §5.10).

- "lumped": S_s = K_s restricted to the dofs t of subdomain s that B acts on (a sparse
  product; taken from the K_ΓΓ the subdomain solvers keep, no assembly);
- "dirichlet": S_s = K_tt - K_tI K_II⁻¹ K_It, the Schur complement of the rest I (interior
  and the free surface), the operator whose inverse is K⁺_tt where K_s is non-singular (dense
  where F keeps the dense S = (K⁺)_ΓΓ of the group, applied by sparse solves with K_II where
  F solves). Members of a group with the same dofs t share it.

K_s is the stiffness with the Dirichlet dofs eliminated (``kplus.group_stiffness``). The
scaling is the stiffness scaling B_D = (B W⁻¹ Bᵀ)⁻¹ B W⁻¹ with W the diagonal of K_s at Γ
(Rixen and Farhat's for non-redundant multipliers), B_D Bᵀ = I: for two identical
neighbours each side of a row weighted 1/2; a contact row on a node that is also glued is
spread over the node's copies. Its diagonal alone (diag(B W⁻¹ Bᵀ)⁻¹ B W⁻¹) preconditioned
the gluing and contact blocks of examples/punch each well (κ 144 → 18, 36 → 4) but the
whole dual worse than none (κ 168 → 701). The QP layer projects M⁻¹ (P M⁻¹ P on ker G,
``qp.preconditioning``).
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import time

import numpy as np
import scipy.sparse as sp

from orthofric.feti.kplus import _SparseCholesky, group_stiffness
from orthofric.qp.coarse import CoarseSpace

PRECONDITIONERS = ("lumped", "dirichlet")
"""The kinds of M⁻¹ a dual offers (the values of ``-qps_pc`` besides "none")."""


REGULARISATION = 1e-8
"""δ / max diag(B W⁻¹ Bᵀ) of the scaling's B W⁻¹ Bᵀ + δI (redundant rows make it singular;
the round-off of its solves then stays near ε/δ relative)."""


def _stacked_transpose(B: PETSc.Mat, sqrt_delta: float) -> PETSc.Mat:
    """[Bᵀ; √δ I] as an AIJ Mat: each rank its rows of Bᵀ (its Γ columns) and then √δ times
    the identity on its rows of λ, the columns in λ's layout."""
    bt = B.transpose(PETSc.Mat())
    ai, aj, av = bt.getValuesCSR()
    (n_gamma, big_gamma), (n_lam, big_lam) = bt.getSizes()
    bt.destroy()
    r0 = B.getOwnershipRange()[0]
    indptr = np.concatenate([ai, ai[-1] + 1 + np.arange(n_lam)]).astype(PETSc.IntType)
    indices = np.concatenate([aj, r0 + np.arange(n_lam)]).astype(PETSc.IntType)
    values = np.concatenate([av, np.full(n_lam, sqrt_delta)])
    mat = PETSc.Mat().createAIJ(size=((n_gamma + n_lam, big_gamma + big_lam), (n_lam, big_lam)),
                                csr=(indptr, indices, values), comm=B.comm)
    mat.assemble()
    return mat


class _SchurOperator:
    """S = K_ΓΓ - K_ΓI K_II⁻¹ K_IΓ of one group, applied to the rows of W (m, n_Γ): dense
    (formed once) or by sparse solves with K_II."""

    def __init__(self, k: sp.csr_matrix, surface: np.ndarray, dense: bool) -> None:
        n = k.shape[0]
        interior = np.setdiff1d(np.arange(n), surface)
        self.k_gg = k[surface][:, surface].tocsr()
        self.k_ig = k[interior][:, surface].tocsr()
        self.dense = None
        if len(interior) == 0:
            self.factor = None
            return
        self.factor = _SparseCholesky(k[interior][:, interior].tocsr())
        if dense:
            x = self.factor.solve(self.k_ig.toarray())
            s = self.k_gg.toarray() - self.k_ig.T @ x
            self.dense = 0.5 * (s + s.T)
            self.factor = None

    def apply(self, w: np.ndarray) -> np.ndarray:
        if self.dense is not None:
            return w @ self.dense
        out = (self.k_gg @ w.T).T
        if self.factor is not None:
            out -= (self.k_ig.T @ self.factor.solve(self.k_ig @ w.T)).T
        return out


class DualPreconditioner:
    """M⁻¹ = B_D S B_Dᵀ of a ``DualProblem`` as a PETSc shell Mat (``mat``). Collective.

    Args:
        dual: the TFETI dual (``feti.dual.DualProblem``).
        kind: one of :data:`PRECONDITIONERS`.

    Attributes:
        mat: the shell Mat (rows and columns as λ).
        setup_time: seconds of the set-up (assembly, factorisations, dense S).
        count: applications so far.
    """

    def __init__(self, dual, kind: str) -> None:
        if kind not in PRECONDITIONERS:
            raise ValueError(f"kind: expected one of {PRECONDITIONERS}, got {kind!r}")
        t0 = time.perf_counter()
        self.kind = kind
        solvers = dual.solvers
        decomp = solvers.decomp
        c0 = dual.col_range[0]
        ai, aj, av = dual.B.getValuesCSR()  # local rows, global columns
        squares = PETSc.Mat().createAIJ(size=dual.B.getSizes(), csr=(ai, aj, av * av),
                                        comm=dual.B.comm)
        ones, touched = dual.B.createVecLeft(), dual.B.createVecRight()
        ones.set(1.0)
        squares.multTranspose(ones, touched)  # Σ_i b_ij²: the Γ columns B acts on
        acts = touched.getArray(readonly=True) > 0
        self.blocks = []  # (K_tt sparse or _SchurOperator, Γ columns of the members) per class
        diag = dual.B.createVecRight()
        d = diag.getArray()
        d[:] = 1.0  # columns of no local subdomain (none): unit weight
        for g, op in solvers.groups.items():
            if len(op.local_members) == 0:
                continue
            k = None  # K_s, only for "dirichlet" (its interior): lumped needs K_ΓΓ alone
            if kind == "dirichlet":
                k = sp.csr_matrix(group_stiffness(decomp, decomp.groups[g], solvers.loads)[0])
            surface = op.surface_dofs
            starts = np.array([decomp.columns_of(s)[0] for s in op.local_members]) - c0
            idx = starts[:, None] + np.arange(len(surface))
            d[idx] = np.asarray(op.stiffness_gamma.diagonal())[None, :]
            # members with the same columns acted on share one operator
            classes: dict[bytes, list[int]] = {}
            for j in range(len(starts)):
                classes.setdefault(np.packbits(acts[idx[j]]).tobytes(), []).append(j)
            for members in classes.values():
                cols = np.flatnonzero(acts[idx[members[0]]])
                if len(cols) == 0:
                    continue
                if kind == "lumped":  # K_tt from the solvers' K_ΓΓ: no assembly
                    block = op.stiffness_gamma[cols][:, cols].tocsr()
                else:
                    block = _SchurOperator(k, surface[cols], dense=op.schur is not None)
                self.blocks.append((block, idx[members][:, cols]))
        # B_D = (B W⁻¹ Bᵀ)⁻¹ B W⁻¹ (W = diag K at Γ): B W⁻¹ Bᵀ + δI = Gtᵀ diag(w)² Gt with
        # Gt = [Bᵀ; √δ I] and w = [W^-½; 1], factorised once by the coarse-space machinery
        # (sparse: it couples only the rows on copies of one node, and a mortar row's master
        # nodes). δ = REGULARISATION x its largest diagonal: rows redundant with others (the
        # two beams' clamped contact pairs) make B W⁻¹ Bᵀ singular, along vectors v with
        # Bᵀv = 0, which M⁻¹ then maps to zero, as F does.
        self.inv_w = diag.copy()
        self.inv_w.reciprocal()
        row = dual.B.createVecLeft()
        squares.mult(self.inv_w, row)
        squares.destroy()
        comm = dual.B.getComm().tompi4py()
        delta = REGULARISATION * comm.allreduce(float(np.max(row.getArray(readonly=True),
                                                             initial=0.0)), op=MPI.MAX)
        row.destroy()
        self._gt = _stacked_transpose(dual.B, np.sqrt(delta))
        weights = np.concatenate([np.sqrt(self.inv_w.getArray(readonly=True)),
                                  np.ones(dual.B.getLocalSize()[0])])
        self.gram = CoarseSpace(self._gt, weights=weights)
        self.B = dual.B
        for v in (diag, ones, touched):
            v.destroy()
        self.w, self.z = dual.B.createVecRight(), dual.B.createVecRight()
        self.a, self.b = dual.B.createVecLeft(), dual.B.createVecLeft()
        self.count = 0
        n = dual.B.getSizes()[0]
        self.mat = PETSc.Mat().createPython((n, n), self, comm=dual.B.comm)
        self.mat.setUp()
        self.setup_time = time.perf_counter() - t0

    def mult(self, mat: PETSc.Mat, x: PETSc.Vec, y: PETSc.Vec) -> None:
        """y = B_D S B_Dᵀ x = A⁻¹ B W⁻¹ S W⁻¹ Bᵀ A⁻¹ x, A = B W⁻¹ Bᵀ."""
        self.gram.solve(x, self.a)
        self.B.multTranspose(self.a, self.w)
        self.w.pointwiseMult(self.w, self.inv_w)
        w = self.w.getArray(readonly=True)
        z = self.z.getArray()
        z[:] = 0.0
        for block, idx in self.blocks:
            rows = w[idx]
            z[idx] = (block @ rows.T).T if sp.issparse(block) else block.apply(rows)
        self.z.pointwiseMult(self.z, self.inv_w)
        self.B.mult(self.z, self.b)
        self.gram.solve(self.b, y)
        self.count += 1

    def free(self) -> None:
        """Destroy the PETSc objects (collective; not ``destroy``, which PETSc calls on the
        context of the shell Mat)."""
        self.gram.destroy()
        for obj in (self.mat, self._gt, self.inv_w, self.w, self.z, self.a, self.b):
            obj.destroy()
