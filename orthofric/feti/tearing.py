"""TFETI tearing: the constraint matrix B (each rank its rows) and the rows it holds.

Every subdomain gets its own copy of the nodes it touches; the rows of B are

- gluing: a node with c copies gets c - 1 conditions per component (a chain over the copies
  sorted by subdomain), so B has full row rank on the gluing block;
- Dirichlet: one row per fixed two-body dof (node and component), on its first copy, with the
  prescribed value in the right-hand side c; none for the dofs the decomposition eliminated
  from the subdomains' K (``Decomposition.fixed``, solver.dirichlet "K"): their
  gluing rows are left out (every copy is fixed to the same value), and a contact row's
  entries there move to its right-hand side (c - B_D u_D), pairs clamped on both sides
  dropped;
- contact: per contact pair, the rows ν, t1, t2 (ν only for a frictionless problem) of
  (u¹ - u²) taken on the first copies, the gap in c; a pair whose nodes are all clamped
  is redundant with the Dirichlet rows and kept unless ``ContactRows`` drops it (Table 1
  counts it). On a mortar pair u¹ is the weighted sum Σ_k c_rk u_k over its master nodes
  (``fem.contact``: the scaled dual mortar row, its coefficient 1 on the slave node keeping
  the contact block of full row rank), whose first copies may be on any rank.

B acts only on the dofs of each subdomain's surface Γ_s (its boundary nodes), so columns are
numbered in the "Γ space": subdomain s owns columns offset[s] .. offset[s+1], 3 per surface node
(``orthofric.feti.decomposition``). Each rank builds only its own rows, from the gluing pairs
and first copies the decomposition's rendezvous found; λ is ordered rank by rank.
"""

from __future__ import annotations

from mpi4py import MPI

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from orthofric.fem.mesh import sorted_lookup
from orthofric.feti.decomposition import Decomposition

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ContactRows:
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
    here, and the contact pairs kept here (``contact_owners``), pair-major: local rows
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
    fixed_entries: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    # Dirichlet "K": the contact entries left out at fixed dofs (local row, primal dof,
    # value): the contact force there that the support carries (``DualProblem.reactions``)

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
    """(m,) mask of the contact pairs whose nodes are all clamped (all components).

    Their contact rows are redundant with the Dirichlet rows, so λ is not unique there (u is);
    ``ContactRows.drop_clamped_pairs`` leaves them out. ``clamped``: the clamped primal nodes,
    if already known.
    """
    if clamped is None:
        clamped = _clamped_nodes(loads.dirichlet(decomp)[0])
    contact = decomp.contact
    _, master, _ = contact.coupling()
    free = np.bincount(contact.entry_pair(), ~np.isin(master, clamped), contact.size)
    return (free == 0) & np.isin(contact.primal2, clamped)


def _clamped_nodes(dofs: np.ndarray) -> np.ndarray:
    """Nodes all three of whose dofs are in ``dofs``."""
    nodes, counts = np.unique(np.asarray(dofs) // 3, return_counts=True)
    return nodes[counts == 3]


def _fixed_values(dofs: np.ndarray, values: np.ndarray, nodes: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(free, u): (m, 3) masks of the components of ``nodes`` not among the sorted fixed
    ``dofs``, and their prescribed values (0 where free)."""
    pos, found = sorted_lookup(dofs, (3 * nodes[:, None] + np.arange(3)).ravel())
    u = np.where(found, values[pos] if len(values) else 0.0, 0.0)
    return ~found.reshape(-1, 3), u.reshape(-1, 3)


def _first_columns(decomp: Decomposition, nodes: np.ndarray) -> np.ndarray:
    """The first Γ column of each given primal node, on every rank (an allreduce over the
    given nodes: for small sets such as the contact nodes); -1 if on no subdomain surface."""
    out = np.full(len(nodes), -1, dtype=np.int64)
    pos, here = sorted_lookup(decomp.first_nodes, nodes)
    out[here] = decomp.first_columns[pos[here]]
    decomp.comm.Allreduce(MPI.IN_PLACE, out, op=MPI.MAX)
    return out


def contact_owners(rank1: np.ndarray, rank2: np.ndarray, size: int) -> np.ndarray:
    """The rank that keeps each contact pair's rows: the rank of its Ω¹ node's first copy or
    of its Ω² node's, whichever has fewer pairs so far (greedy in pair order, the same on every
    rank). A surface between bodies held by different ranks (the two beams on two ranks: the
    lower on one, the upper on the other) is then split between them, so the projections onto
    the ellipses and the contact rows' vector work are shared, not all on one rank."""
    rank1, rank2 = np.asarray(rank1, dtype=np.int64), np.asarray(rank2, dtype=np.int64)
    owner = rank1.copy()
    counts = np.bincount(rank1[rank1 == rank2], minlength=size)
    for i in np.flatnonzero(rank1 != rank2):
        a, b = rank1[i], rank2[i]
        owner[i] = a if counts[a] <= counts[b] else b
        counts[owner[i]] += 1
    return owner


def tear(decomp: Decomposition, loads, contact_rows: ContactRows) -> Tearing:
    """This rank's rows of B = [gluing; Dirichlet; contact] and of its right-hand side c for a
    load case (``orthofric.model.discretise.ModelLoads``: ``dirichlet(decomp)``) and a contact
    contact rows (collective).

    B u = c on the gluing (0) and Dirichlet rows (the prescribed values), B u ≤ c on the
    normal contact rows (the gap); the tangential rows have c = 0.
    """
    comm, comp = decomp.comm, np.arange(3)
    dofs, values = loads.dirichlet(decomp)
    fixed = np.zeros(0, dtype=np.int64) if decomp.fixed is None else decomp.fixed
    in_k = decomp.eliminated(dofs)  # the Dirichlet dofs eliminated from K: no rows
    eliminated = len(fixed) > 0
    # gluing: the chain over the copies of each node (pairs found by decompose)
    a = (decomp.gluing[:, 0, None] + comp).ravel()
    b = (decomp.gluing[:, 1, None] + comp).ravel()
    if eliminated:  # all copies of a fixed dof are fixed to one value: no gluing row
        free = ~decomp.fixed_columns(a)
        a, b = a[free], b[free]
    n_glue = len(a)
    g_rows = np.arange(n_glue)
    rows = [g_rows, g_rows]
    cols = [a, b]
    vals = [np.ones(n_glue), -np.ones(n_glue)]
    # Dirichlet: the fixed dofs whose node has its first copy here
    pos, here = sorted_lookup(decomp.first_nodes, dofs // 3)
    if comm.allreduce(int(here.sum())) != len(dofs):
        raise ValueError("dirichlet: a fixed node is not on a subdomain surface")
    here &= ~in_k
    n_dir = int(here.sum())
    rows.append(n_glue + np.arange(n_dir))
    cols.append(decomp.first_columns[pos[here]] + dofs[here] % 3)
    vals.append(np.ones(n_dir))
    # contact: pair-major (ν, t1, t2) rows on the first copies, each pair on the rank of the
    # first copy of its Ω¹ or its Ω² node (contact_owners)
    contact = decomp.contact
    t1, t2 = contact.axes(contact_rows.t1, contact_rows.t2)
    kept = np.arange(contact.size)
    if contact_rows.drop_clamped_pairs or eliminated:  # clamped in K: rows without entries
        kept = kept[~clamped_pairs(decomp, loads, _clamped_nodes(
            dofs if contact_rows.drop_clamped_pairs else fixed))]
    _, master, coef = contact.coupling()
    entry_pair = contact.entry_pair()
    entries = np.flatnonzero(np.isin(entry_pair, kept))
    first = _first_columns(decomp, np.concatenate([contact.primal1[kept],
                                                   contact.primal2[kept], master[entries]]))
    c1, c2, ce = np.split(first, [len(kept), 2 * len(kept)])
    mine = contact_owners(decomp.rank_of_column(c1), decomp.rank_of_column(c2),
                          comm.size) == comm.rank
    pairs, c2 = kept[mine], c2[mine]
    local = np.full(contact.size, -1, dtype=np.int64)
    local[pairs] = np.arange(len(pairs))
    ours = local[entry_pair[entries]] >= 0
    entries, ce = entries[ours], ce[ours]
    e_local = local[entry_pair[entries]]
    tangential = [t1, t2] if contact_rows.frictional else []
    directions = [contact.normal] + tangential
    width = len(directions)
    start = n_glue + n_dir
    n_local = start + width * len(pairs)
    rhs = np.zeros(n_local)
    rhs[n_glue:start] = values[here]
    if contact.gap is not None:
        rhs[start::width] = contact.gap[pairs]
    # Dirichlet "K": the entries at fixed dofs (Ω¹ entries, Ω² slave nodes) and their values
    free_e = np.ones((len(entries), 3), dtype=bool)
    free2 = np.ones((len(pairs), 3), dtype=bool)
    u_e, u2 = np.zeros((len(entries), 3)), np.zeros((len(pairs), 3))
    if eliminated:
        free_e, u_e = _fixed_values(fixed, values[in_k], master[entries])
        free2, u2 = _fixed_values(fixed, values[in_k], contact.primal2[pairs])
    dofs_e = 3 * master[entries][:, None] + comp
    dofs2 = 3 * contact.primal2[pairs][:, None] + comp
    dropped: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for j, direction in enumerate(directions):  # Ω¹: Σ_k c_rk u_k, Ω²: u at the slave node
        at = start + width * np.arange(len(pairs)) + j
        r_e, r2 = np.repeat(start + width * e_local + j, 3), np.repeat(at, 3)
        v_e = coef[entries, None] * direction[entry_pair[entries]]
        v2 = -direction[pairs]
        rows += [r_e[free_e.ravel()], r2[free2.ravel()]]
        cols += [(ce[:, None] + comp)[free_e], (c2[:, None] + comp)[free2]]
        vals += [v_e[free_e], v2[free2]]
        if eliminated:  # c - B_D u_D
            shift = np.sum(v2 * u2, axis=1)
            np.add.at(shift, e_local, np.sum(v_e * u_e, axis=1))
            rhs[at] -= shift
            dropped += [(r_e[~free_e.ravel()], dofs_e[~free_e], v_e[~free_e]),
                        (r2[~free2.ravel()], dofs2[~free2], v2[~free2])]
    totals = comm.allreduce(np.array([n_glue, n_dir, width * len(pairs), len(pairs)]))
    counts = dict(zip(("gluing", "dirichlet", "contact", "pairs"), map(int, totals),
                      strict=True))
    row_start = comm.exscan(n_local)  # None on rank 0
    fixed_entries = (tuple(np.concatenate(x) for x in zip(*dropped, strict=True))
                     if dropped else None)
    return Tearing(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), n_glue,
                   n_dir, pairs, width, t1[pairs], t2[pairs], decomp.n_columns,
                   int(row_start or 0), int(totals[:3].sum()), np.flatnonzero(here), counts,
                   rhs, fixed_entries)


def coupled_columns(decomp: Decomposition, loads) -> np.ndarray:
    """Mask of this rank's Γ columns (``decomp.column_range``) that a row of B can touch for
    this load case, whatever the contact rows (collective): the columns of the gluing,
    Dirichlet and contact rows with all three directions (frictionless rows touch the same
    columns). The rest of Γ (free surface, dofs eliminated from K) is never read or written by
    B, so K⁺ need only be applied on these columns (``kplus`` "schur": a smaller S)."""
    from petsc4py import PETSc

    normal = decomp.contact.normal  # any tangent frame: the columns do not depend on it
    axis = np.eye(3)[np.argmin(np.abs(normal), axis=1)]
    t1 = axis - np.sum(normal * axis, axis=1)[:, None] * normal
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    t = tear(decomp, loads, ContactRows(True, t1, np.cross(normal, t1)))
    lo, hi = decomp.column_range
    marks = PETSc.Vec().createMPI((hi - lo, decomp.n_columns), comm=decomp.comm)
    marks.set(0.0)
    cols = np.unique(t.cols).astype(PETSc.IntType)
    marks.setValues(cols, np.ones(len(cols)), addv=PETSc.InsertMode.ADD_VALUES)
    marks.assemble()
    out = marks.getArray(readonly=True) > 0
    marks.destroy()
    return out
