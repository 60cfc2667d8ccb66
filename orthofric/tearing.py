"""TFETI tearing: subdomains, groups of identical stiffness, the constraint matrix B, K⁺.

Every subdomain gets its own copy of the nodes it touches; the rows of B are

- gluing: a node with c copies gets c - 1 conditions per component (a chain over the copies
  sorted by subdomain), so B has full row rank on the gluing block;
- Dirichlet: one row per fixed two-body dof (node and component), on its first copy, with the
  prescribed value in the right-hand side c;
- contact: per contact pair, the rows ν, t1, t2 (ν only for a frictionless scene) of
  (u¹ - u²) taken on the first copies, the gap in c; a pair whose two nodes are both clamped
  is redundant with the Dirichlet rows and kept unless the scene drops it (Table 1 counts it).

B acts only on the dofs of each subdomain's surface Γ_s (its boundary nodes), so columns are
numbered in the "Γ space": subdomain s owns columns offset[s] .. offset[s+1], 3 per surface node.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg

from orthofric.contact import ContactInterface
from orthofric.elasticity import rigid_body_modes
from orthofric.geometry import FaceIndex, TwoBeamMesh, TwoBodyNumbering, two_body_numbering

log = logging.getLogger(__name__)

_KEY_RESOLUTION = 1e-7
"""Coordinates are compared at this fraction of the subdomain size when grouping."""


@dataclass(frozen=True)
class SubdomainGroup:
    """Subdomains that are translates of each other with the same local mesh: identical K_s.

    Attributes:
        members: subdomain indices, ascending.
        points: (n, 3) local node coordinates of the first member, canonical order.
        cells: local cells (dolfinx vertex order).
        surface: (n_Γ,) sorted local nodes on the subdomain boundary (the dofs B touches).
    """

    members: np.ndarray
    points: np.ndarray
    cells: np.ndarray
    surface: np.ndarray

    @property
    def n_dofs(self) -> int:
        """Dofs of one member."""
        return 3 * len(self.points)

    @property
    def surface_dofs(self) -> np.ndarray:
        """Local dofs 3 n + c of the surface nodes, node-major."""
        return (3 * self.surface[:, None] + np.arange(3)).ravel()

    @cached_property
    def kernel(self) -> np.ndarray:
        """Orthonormal rigid-body modes R (n_dofs x 6), the same for every member."""
        return rigid_body_modes(self.points)


@dataclass(frozen=True)
class Decomposition:
    """The mesh cut into subdomains with canonical local node orderings and groups.

    Attributes:
        mesh: the conforming two-beam mesh.
        numbering: two-body node numbering (Γc doubled).
        contact: the contact pairs of Γc.
        local_nodes: per subdomain, (n_s,) two-body primal node of each local node.
        group_of: (n_subdomains,) group index of each subdomain.
        groups: the groups of identical subdomains.
    """

    mesh: TwoBeamMesh
    numbering: TwoBodyNumbering
    contact: ContactInterface
    local_nodes: list[np.ndarray]
    group_of: np.ndarray
    groups: list[SubdomainGroup]

    @property
    def n_subdomains(self) -> int:
        """Number of subdomains."""
        return len(self.group_of)

    @property
    def n_primal_dofs(self) -> int:
        """Dofs of the torn problem (Table 1 "primal variables")."""
        return int(sum(3 * len(n) for n in self.local_nodes))

    @property
    def surface_offsets(self) -> np.ndarray:
        """(n_subdomains + 1,) start of each subdomain's columns in the Γ space."""
        sizes = [3 * len(self.groups[g].surface) for g in self.group_of]
        return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)


def _surface_nodes(cells: np.ndarray, cell_type: str) -> np.ndarray:
    return np.unique(FaceIndex.build(cells, cell_type).boundary)


def decompose(mesh: TwoBeamMesh, contact: ContactInterface,
              materials: dict[int, tuple] | None = None,
              numbering: TwoBodyNumbering | None = None) -> Decomposition:
    """Cut the mesh into its subdomains and group identical ones (serial, replicated).

    Local nodes are ordered canonically (lexicographically by coordinates relative to the
    subdomain's lower corner), so translates with the same mesh get the same local ordering
    and the same key: relative coordinates at ``_KEY_RESOLUTION``, the sorted cells and the
    material of the body. Equal keys mean equal stiffness (a detected, not assumed, sharing).

    Args:
        mesh: a ``TwoBeamMesh`` or any mesh record with the same arrays.
        contact: the contact pairs on the two-body numbering (``model.discretise``).
        materials: body -> material (e.g. (E, ν)) when bodies differ; default one material.
        numbering: ``two_body_numbering(mesh)``, if already built.
    """
    numbering = two_body_numbering(mesh) if numbering is None else numbering
    keys: dict[bytes, int] = {}
    members: list[list[int]] = []
    reps: list[tuple[np.ndarray, np.ndarray]] = []
    local_nodes, group_of = [], []
    order = np.argsort(mesh.cell_subdomain, kind="stable")
    bounds = np.searchsorted(mesh.cell_subdomain[order], np.arange(mesh.n_subdomains + 1))
    for s in range(mesh.n_subdomains):
        primal_cells = numbering.cells[order[bounds[s]:bounds[s + 1]]]
        nodes = np.unique(primal_cells)
        x = mesh.points[numbering.mesh_node[nodes]]
        rel = x - x.min(axis=0)
        q = np.rint(rel / (_KEY_RESOLUTION * np.ptp(x, axis=0).max())).astype(np.int64)
        perm = np.lexsort((q[:, 0], q[:, 1], q[:, 2]))
        nodes, q = nodes[perm], q[perm]
        lookup = np.full(nodes.max() + 1, -1, dtype=np.int64)
        lookup[nodes] = np.arange(len(nodes))
        cells = lookup[primal_cells]
        canon = np.sort(cells, axis=1)
        canon = canon[np.lexsort(canon.T[::-1])]
        material = () if materials is None else materials[int(mesh.subdomain_body[s])]
        key = mesh.cell_type.encode() + repr(material).encode() + q.tobytes() + canon.tobytes()
        if key not in keys:
            keys[key] = len(members)
            members.append([])
            reps.append((mesh.points[numbering.mesh_node[nodes]], cells))
        group_of.append(keys[key])
        members[keys[key]].append(s)
        local_nodes.append(nodes)
    groups = [SubdomainGroup(np.array(m), pts, cells, _surface_nodes(cells, mesh.cell_type))
              for m, (pts, cells) in zip(members, reps, strict=True)]
    log.info("decompose: %d subdomains in %d group(s) of identical stiffness",
             mesh.n_subdomains, len(groups))
    return Decomposition(mesh, numbering, contact, local_nodes, np.array(group_of), groups)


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
    """The rows of B in Γ-space columns (replicated COO triplets) and their meaning.

    λ = [gluing | Dirichlet | contact]; the contact block is pair-major: rows
    ``contact_start + width * i + (0: ν, 1: t1, 2: t2)`` for kept pair i, ``width`` 3 or 1.
    """

    rows: np.ndarray
    cols: np.ndarray
    vals: np.ndarray
    n_gluing: int
    n_dirichlet: int
    pairs: np.ndarray  # kept contact pair indices r (contact-interface numbering)
    width: int
    t1: np.ndarray  # (n_pairs, 3) axes of the kept pairs
    t2: np.ndarray
    n_columns: int
    counts: dict[str, int] = field(default_factory=dict)
    rhs: np.ndarray | None = None  # c of B u = c / B u ≤ c (Dirichlet values, gaps); None: 0

    @property
    def contact_start(self) -> int:
        """First contact row."""
        return self.n_gluing + self.n_dirichlet

    @property
    def n_rows(self) -> int:
        """Dual dimension."""
        return self.contact_start + self.width * len(self.pairs)

    def matrix(self) -> sp.csr_matrix:
        """B as a scipy CSR matrix (n_rows x n_columns), for serial checks."""
        return sp.csr_matrix((self.vals, (self.rows, self.cols)),
                             shape=(self.n_rows, self.n_columns))


def clamped_pairs(decomp: Decomposition, loads, clamped: np.ndarray | None = None
                  ) -> np.ndarray:
    """(m,) mask of the contact pairs whose two nodes are both clamped (all components).

    Their contact rows are redundant with the Dirichlet rows, so λ is not unique there (u is);
    ``ContactScene.drop_clamped_pairs`` leaves them out. ``clamped``: the clamped primal nodes,
    if already known.
    """
    if clamped is None:
        clamped = _clamped_nodes(loads.dirichlet(decomp)[0])
    is_clamped = np.zeros(len(decomp.numbering.mesh_node), dtype=bool)
    is_clamped[clamped] = True
    contact = decomp.contact
    return is_clamped[contact.primal1] & is_clamped[contact.primal2]


def _clamped_nodes(dofs: np.ndarray) -> np.ndarray:
    """Nodes all three of whose dofs are in ``dofs``."""
    nodes, counts = np.unique(np.asarray(dofs) // 3, return_counts=True)
    return nodes[counts == 3]


def tear(decomp: Decomposition, loads, scene: ContactScene) -> Tearing:
    """Build B = [gluing; Dirichlet; contact] and its right-hand side c for a load case
    (``orthofric.model.discretise.ModelLoads``: ``dirichlet(decomp)``) and a contact scene.

    B u = c on the gluing (0) and Dirichlet rows (the prescribed values), B u ≤ c on the
    normal contact rows (the gap); the tangential rows have c = 0.
    """
    offsets = decomp.surface_offsets
    n_primal = len(decomp.numbering.mesh_node)
    # every copy of a surface node: (primal node, subdomain, first Γ column)
    prim, col = [], []
    for s, nodes in enumerate(decomp.local_nodes):
        surface = decomp.groups[decomp.group_of[s]].surface
        prim.append(nodes[surface])
        col.append(offsets[s] + 3 * np.arange(len(surface)))
    prim, col = np.concatenate(prim), np.concatenate(col)
    order = np.lexsort((col, prim))  # by node, then by subdomain (columns grow with s)
    prim, col = prim[order], col[order]
    same = prim[1:] == prim[:-1]
    first_col = np.full(n_primal, -1, dtype=np.int64)
    first_col[prim[np.r_[True, ~same]]] = col[np.r_[True, ~same]]

    comp = np.arange(3)
    # gluing: chain over the copies of each node
    a, b = col[:-1][same], col[1:][same]
    n_glue = 3 * len(a)
    g_rows = np.arange(n_glue)
    rows = [g_rows, g_rows]
    cols = [(a[:, None] + comp).ravel(), (b[:, None] + comp).ravel()]
    vals = [np.ones(n_glue), -np.ones(n_glue)]
    # Dirichlet: first copy of each fixed dof
    dofs, values = loads.dirichlet(decomp)
    if np.any(first_col[dofs // 3] < 0):
        raise ValueError("dirichlet: a fixed node is not on a subdomain surface")
    n_dir = len(dofs)
    rows.append(n_glue + np.arange(n_dir))
    cols.append(first_col[dofs // 3] + dofs % 3)
    vals.append(np.ones(n_dir))
    clamped = _clamped_nodes(dofs)
    # contact: pair-major (ν, t1, t2) rows on the first copies
    contact = decomp.contact
    t1, t2 = contact.axes(scene.t1, scene.t2)
    pairs = np.arange(contact.size)
    if scene.drop_clamped_pairs:
        pairs = pairs[~clamped_pairs(decomp, loads, clamped)]
    directions = [contact.normal[pairs]] + ([t1[pairs], t2[pairs]] if scene.frictional else [])
    width = len(directions)
    start = n_glue + n_dir
    c1 = first_col[contact.primal1[pairs]]
    c2 = first_col[contact.primal2[pairs]]
    for j, direction in enumerate(directions):
        r = np.repeat(start + width * np.arange(len(pairs)) + j, 3)
        rows += [r, r]
        cols += [(c1[:, None] + comp).ravel(), (c2[:, None] + comp).ravel()]
        vals += [direction.ravel(), -direction.ravel()]
    counts = {"gluing": n_glue, "dirichlet": n_dir, "contact": width * len(pairs),
              "pairs": len(pairs)}
    rhs = np.zeros(start + width * len(pairs))
    rhs[n_glue:start] = values
    if contact.gap is not None:
        rhs[start::width] = contact.gap[pairs]
    return Tearing(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), n_glue,
                   n_dir, pairs, width, t1[pairs], t2[pairs], int(offsets[-1]), counts, rhs)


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
            ap = a[self._perm][:, self._perm].toarray()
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
