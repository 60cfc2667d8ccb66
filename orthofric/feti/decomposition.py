"""The mesh cut into subdomains, held per rank: each rank has only its own subdomains.

Subdomains are spread over the ranks in contiguous blocks (``block_ranges``, or
``balanced_ranges`` by the estimated cost of each subdomain). A rank gets its
piece of the mesh (``MeshPiece``: the cells of its subdomains on the body numbering, where a
node shared by two bodies has one copy per body), orders each subdomain's nodes canonically
and groups identical subdomains (``decompose``). Its subdomains' surface dofs are the rank's
contiguous block of the "Γ space", the columns of B.

What couples subdomains on different ranks, the copies of a node on several subdomain
surfaces, is matched by a rendezvous on the node (``Exchange``, MPI all-to-all): every copy
(node, Γ column) goes to the rank ``node * size // n_primal_nodes``, which sorts the copies of
each node by column and returns the first one to every holder. That gives

- the gluing pairs (consecutive copies of a node, a chain: c - 1 pairs for c copies), each
  kept by the rank of its first column, where its three rows of B will live;
- the first copy of each node (the Dirichlet and contact rows act on it) and the owner of
  each node (the rank of its first copy: the rank that reports and writes it).

Dirichlet conditions go either into B (TFETI, the paper: every subdomain floats, its kernel
R the six rigid-body modes) or, with ``fixed`` given to ``decompose``, into each subdomain's
stiffness ("K": the fixed dofs are eliminated from K_s, whose kernel shrinks to the rigid
motions that leave them at rest, possibly none). Then the coarse space has one column per
remaining mode (``kernel_offsets``), not six per subdomain.

Nothing of another rank's subdomains is formed; the arrays of this module are of the size of
the rank's piece, plus the contact pairs (a surface, replicated) and a few numbers per rank.
"""

from __future__ import annotations

from mpi4py import MPI

import hashlib
import logging
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from orthofric.fem.contact import ContactInterface
from orthofric.fem.elasticity import rigid_body_modes
from orthofric.fem.mesh import FaceIndex, sorted_lookup

log = logging.getLogger(__name__)


_KEY_RESOLUTION = 1e-7
"""Coordinates are compared at this fraction of the subdomain size when grouping."""


def block_ranges(n: int, size: int) -> np.ndarray:
    """(size + 1,) starts of ``size`` contiguous nearly equal blocks of range(n)."""
    return np.array([(n * r) // size for r in range(size + 1)], dtype=np.int64)


def balanced_ranges(costs: np.ndarray, size: int) -> np.ndarray:
    """(size + 1,) starts of ``size`` contiguous blocks of the subdomains whose summed
    ``costs`` are nearly equal: block r ends where the running sum is nearest r/size of the
    total, each block keeping at least one subdomain where there are enough. Equal costs give
    ``block_ranges``. Deterministic: the same costs give the same blocks."""
    costs = np.asarray(costs, dtype=float)
    n = len(costs)
    if n == 0 or np.all(costs == costs[0]) or size == 1:
        return block_ranges(n, size)
    if np.any(costs < 0) or not np.all(np.isfinite(costs)):
        raise ValueError("costs: expected finite non-negative subdomain costs")
    total = np.concatenate([[0.0], np.cumsum(costs)])
    ranges = [0]
    for r in range(1, size):
        k = int(np.argmin(np.abs(total - total[-1] * r / size)))
        lo = ranges[-1] + (1 if n - ranges[-1] > size - r else 0)  # one subdomain at least
        hi = n - (size - r) if n >= size else n
        ranges.append(min(max(k, lo), max(hi, lo)))
    ranges.append(n)
    return np.array(ranges, dtype=np.int64)


class Exchange:
    """Rows sent to other ranks (row i to rank ``dest[i]``) and the replies to them, by MPI
    all-to-all (collective). ``send`` delivers rows, grouped by source rank in their order;
    ``reply`` returns one row per received row to its sender, in the sender's order."""

    def __init__(self, comm: MPI.Comm, dest: np.ndarray) -> None:
        dest = np.asarray(dest, dtype=np.int64)
        self.comm = comm
        self.order = np.argsort(dest, kind="stable")
        self.counts = np.bincount(dest, minlength=comm.size).astype(np.int64)
        self.recv_counts = np.empty(comm.size, dtype=np.int64)
        comm.Alltoall(self.counts, self.recv_counts)
        self.source = np.repeat(np.arange(comm.size), self.recv_counts)

    @staticmethod
    def _move(comm, rows: np.ndarray, counts: np.ndarray, recv_counts: np.ndarray
              ) -> np.ndarray:
        width = int(np.prod(rows.shape[1:]))
        flat = np.ascontiguousarray(rows).reshape(len(rows), width)
        out = np.empty((int(recv_counts.sum()), width), dtype=rows.dtype)
        sd = np.concatenate([[0], np.cumsum(counts)[:-1]]) * width
        rd = np.concatenate([[0], np.cumsum(recv_counts)[:-1]]) * width
        comm.Alltoallv([flat, (counts * width, sd)], [out, (recv_counts * width, rd)])
        return out.reshape((len(out),) + rows.shape[1:])

    def send(self, rows: np.ndarray) -> np.ndarray:
        """The rows other ranks sent here (and this rank to itself), by source rank."""
        return self._move(self.comm, np.asarray(rows)[self.order], self.counts,
                          self.recv_counts)

    def reply(self, rows: np.ndarray) -> np.ndarray:
        """Rows aligned with those received, back to their senders: aligned with theirs."""
        back = self._move(self.comm, np.asarray(rows), self.recv_counts, self.counts)
        out = np.empty_like(back)
        out[self.order] = back
        return out


@dataclass(frozen=True)
class MeshPiece:
    """The cells of one rank's subdomains on the body numbering (what ``decompose`` reads).

    Attributes:
        cell_type: "hexahedron" or "tetrahedron".
        cells: (n_cells, 8 or 4) body-numbering (primal) nodes, dolfinx vertex order.
        cell_subdomain: (n_cells,) subdomain of each cell (global index).
        nodes: sorted primal nodes of the cells; ``points``, ``node_body`` and ``node_mesh``
            (the node of the conforming mesh) aligned with them.
        subdomains: this rank's subdomains, contiguous and ascending; ``subdomain_body``
            aligned with them.
        n_subdomains, n_primal_nodes: totals over all ranks.
    """

    cell_type: str
    cells: np.ndarray
    cell_subdomain: np.ndarray
    nodes: np.ndarray
    points: np.ndarray
    node_body: np.ndarray
    node_mesh: np.ndarray
    subdomains: np.ndarray
    subdomain_body: np.ndarray
    n_subdomains: int
    n_primal_nodes: int


def mesh_piece(record, numbering, subdomains: np.ndarray) -> MeshPiece:
    """The piece of a whole mesh record (``MeshRecord`` or ``TwoBeamMesh``, with its
    ``body_numbering``) that holds the given subdomains."""
    subdomains = np.asarray(subdomains, dtype=np.int64)
    lo, hi = (int(subdomains[0]), int(subdomains[-1]) + 1) if len(subdomains) else (0, 0)
    sel = np.flatnonzero((record.cell_subdomain >= lo) & (record.cell_subdomain < hi))
    cells = numbering.cells[sel]
    nodes = np.unique(cells)
    return MeshPiece(
        cell_type=record.cell_type, cells=cells, cell_subdomain=record.cell_subdomain[sel],
        nodes=nodes, points=record.points[numbering.mesh_node[nodes]],
        node_body=numbering.body[nodes], node_mesh=numbering.mesh_node[nodes],
        subdomains=subdomains, subdomain_body=np.asarray(record.subdomain_body)[subdomains],
        n_subdomains=int(record.n_subdomains), n_primal_nodes=len(numbering.mesh_node))


@dataclass(frozen=True)
class SubdomainGroup:
    """Subdomains that are translates of each other with the same local mesh: identical K_s.

    Attributes:
        members: this rank's member subdomains, ascending.
        points: (n, 3) local node coordinates of the first member, canonical order.
        cells: local cells (dolfinx vertex order).
        surface: (n_Γ,) sorted local nodes on the subdomain boundary (the dofs B touches).
        body: the body of the first member (all members share its material; a group may
            hold subdomains of several bodies of one material).
        key: a digest of the grouping key, the same on every rank for identical subdomains
            (groups are per rank; ``kplus.global_members`` matches them by it).
        fixed: sorted local dofs eliminated from K_s (Dirichlet "K"; part of the key).
    """

    members: np.ndarray
    points: np.ndarray
    cells: np.ndarray
    surface: np.ndarray
    body: int = 0
    key: bytes = b""
    fixed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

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
        """Orthonormal basis R (n_dofs x k) of the kernel of K_s, the same for every member:
        the six rigid-body modes, or (``fixed`` dofs) those of their combinations that vanish
        on the fixed dofs, k < 6 (the null space of R[fixed], by SVD)."""
        return constrained_kernel(rigid_body_modes(self.points), self.fixed)

    @property
    def n_kernel(self) -> int:
        """k: the columns of R (6 for a floating subdomain)."""
        return int(self.kernel.shape[1])

    @cached_property
    def surface_kernel(self) -> np.ndarray:
        """The rows of R at the surface dofs (n_Γ x 6, zero beyond its k columns): R at a
        member's Γ columns."""
        out = np.zeros((len(self.surface_dofs), 6))
        out[:, :self.n_kernel] = self.kernel[self.surface_dofs]
        return out


def constrained_kernel(modes: np.ndarray, fixed: np.ndarray, tol: float = 1e-10
                       ) -> np.ndarray:
    """The combinations of ``modes`` (orthonormal, n x 6) that vanish on the ``fixed`` dofs,
    orthonormal (n x k): R N with N the null space of R[fixed]; exactly zero on ``fixed``."""
    if len(fixed) == 0:
        return modes
    _, sv, vt = np.linalg.svd(modes[fixed], full_matrices=True)
    rank = int(np.sum(sv > tol * max(1.0, float(sv[0]) if len(sv) else 1.0)))
    out = modes @ vt[rank:].T
    out[fixed] = 0.0
    return out


@dataclass(frozen=True, eq=False)
class Decomposition:
    """This rank's subdomains with canonical local node orderings and groups, and how their
    surfaces meet those of the other ranks' subdomains (see the module docstring).

    Attributes:
        cell_type: "hexahedron" or "tetrahedron".
        comm: the communicator the subdomains are spread over.
        n_subdomains, n_primal_nodes, n_primal_dofs: totals over all ranks (Table 1's
            "primal variables" is ``n_primal_dofs``, the dofs of the torn problem).
        ranges: (size + 1,) first subdomain of each rank (contiguous blocks:
            ``block_ranges``, or ``balanced_ranges`` by estimated cost).
        subdomains: this rank's subdomains; ``local_nodes`` (primal nodes of each, canonical
            order), ``group_index`` (into ``groups``), ``subdomain_body`` and
            ``surface_offsets`` (n + 1, global Γ columns of each) aligned with them.
        groups: the groups of identical subdomains among this rank's.
        nodes: sorted primal nodes of this rank's subdomains; ``points``, ``node_body``,
            ``node_mesh`` and ``node_owner`` (the rank of the node's first copy) aligned.
        column_ranges: (size + 1,) first Γ column of each rank; ``n_columns`` the total.
        gluing: (k, 2) Γ columns (a, b), a < b, of consecutive copies of a node, a here.
        first_nodes, first_columns: the surface nodes whose first copy (lowest column) is
            here, sorted, and that column.
        contact: the contact pairs (all of them: a surface, replicated).
        fixed: sorted primal dofs eliminated from the subdomains' K (Dirichlet "K"), None:
            the Dirichlet conditions are rows of B (TFETI).
        kernel_sizes: (n_subdomains,) k of every subdomain, on every rank;
            ``kernel_offsets`` (n_subdomains + 1) the first coarse column of each.
    """

    cell_type: str
    comm: MPI.Comm
    n_subdomains: int
    n_primal_nodes: int
    n_primal_dofs: int
    ranges: np.ndarray
    subdomains: np.ndarray
    local_nodes: list[np.ndarray]
    group_index: np.ndarray
    subdomain_body: np.ndarray
    surface_offsets: np.ndarray
    groups: list[SubdomainGroup]
    nodes: np.ndarray
    points: np.ndarray
    node_body: np.ndarray
    node_mesh: np.ndarray
    node_owner: np.ndarray
    column_ranges: np.ndarray
    gluing: np.ndarray
    first_nodes: np.ndarray
    first_columns: np.ndarray
    contact: ContactInterface
    kernel_sizes: np.ndarray
    fixed: np.ndarray | None = None

    @cached_property
    def kernel_offsets(self) -> np.ndarray:
        """(n_subdomains + 1,) first coarse column (of G's rows, α's entries) of each."""
        return np.concatenate([[0], np.cumsum(self.kernel_sizes)]).astype(np.int64)

    @property
    def n_kernel(self) -> int:
        """Columns of R over all subdomains: the size of α and e."""
        return int(self.kernel_offsets[-1])

    def kernel_slice(self, s: int) -> slice:
        """The entries of α (or e) of subdomain s."""
        return slice(int(self.kernel_offsets[s]), int(self.kernel_offsets[s + 1]))

    @property
    def n_columns(self) -> int:
        """Columns of B: the surface dofs of all subdomains."""
        return int(self.column_ranges[-1])

    @property
    def column_range(self) -> tuple[int, int]:
        """This rank's Γ columns."""
        r = self.comm.rank
        return int(self.column_ranges[r]), int(self.column_ranges[r + 1])

    @property
    def complete(self) -> bool:
        """Whether this rank holds every subdomain (one rank)."""
        return len(self.subdomains) == self.n_subdomains

    def _at(self, s: int) -> int:
        i = int(s) - int(self.ranges[self.comm.rank])
        if not 0 <= i < len(self.subdomains):
            raise IndexError(f"subdomain {s} is not on rank {self.comm.rank}")
        return i

    def nodes_of(self, s: int) -> np.ndarray:
        """Primal nodes of local subdomain s, in its canonical local order."""
        return self.local_nodes[self._at(s)]

    def group_id(self, s: int) -> int:
        """Index into ``groups`` of local subdomain s."""
        return int(self.group_index[self._at(s)])

    def group(self, s: int) -> SubdomainGroup:
        """The group of local subdomain s."""
        return self.groups[self.group_id(s)]

    def columns_of(self, s: int) -> tuple[int, int]:
        """Global Γ columns of local subdomain s."""
        i = self._at(s)
        return int(self.surface_offsets[i]), int(self.surface_offsets[i + 1])

    def body_of(self, s: int) -> int:
        """The body of local subdomain s."""
        return int(self.subdomain_body[self._at(s)])

    def cells_of(self, s: int) -> np.ndarray:
        """Cells of local subdomain s on the primal nodes."""
        return self.nodes_of(s)[self.group(s).cells]

    def points_of(self, nodes: np.ndarray) -> np.ndarray:
        """Coordinates of primal nodes of this rank."""
        return self.points[self.position(nodes)]

    def position(self, nodes: np.ndarray) -> np.ndarray:
        """Index into ``nodes`` of primal nodes of this rank (KeyError for another's)."""
        pos, found = sorted_lookup(self.nodes, nodes)
        if not np.all(found):
            raise KeyError(f"nodes: some are on no subdomain of rank {self.comm.rank}")
        return pos

    def replicate(self, values: np.ndarray) -> np.ndarray:
        """A nodal array given at ``nodes`` (e.g. ``points``, ``node_body``) on all primal
        nodes, on every rank (collective: an allreduce of the whole array; for checks and
        small problems)."""
        values = np.asarray(values)
        mine = self.node_owner == self.comm.rank
        out = np.zeros((self.n_primal_nodes,) + values.shape[1:], dtype=np.float64)
        out[self.nodes[mine]] = values[mine]
        self.comm.Allreduce(MPI.IN_PLACE, out)
        return out.astype(values.dtype)

    def bounding_box(self) -> np.ndarray:
        """(2, 3) lower and upper corner of all subdomains (collective)."""
        lo = self.points.min(axis=0, initial=np.inf)
        hi = self.points.max(axis=0, initial=-np.inf)
        self.comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
        self.comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
        return np.stack([lo, hi])

    def rank_of_column(self, cols: np.ndarray) -> np.ndarray:
        """The rank whose subdomain holds each Γ column."""
        return np.searchsorted(self.column_ranges, cols, side="right") - 1

    def kernel_at(self, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(subdomain, (k, 6) rows of R) at Γ columns of any rank (collective: columns of
        other ranks are asked of the ranks that hold them, ``Exchange``, once each). The rows
        are written into one (k, 6) array: no temporary of that size."""
        cols = np.asarray(cols, dtype=np.int64)
        sub, rows = np.empty(len(cols), dtype=np.int64), np.empty((len(cols), 6))
        far = self.rank_of_column(cols) != self.comm.rank
        if not far.any():
            self._kernel_here(cols, sub, rows)
        else:
            here = np.flatnonzero(~far)
            s_here, r_here = np.empty(len(here), dtype=np.int64), np.empty((len(here), 6))
            self._kernel_here(cols[here], s_here, r_here)
            sub[here], rows[here] = s_here, r_here
            del s_here, r_here
        uniq, inverse = np.unique(cols[far], return_inverse=True)
        ask = Exchange(self.comm, self.rank_of_column(uniq))  # collective, also when empty
        asked = ask.send(uniq)
        s_asked, r_asked = np.empty(len(asked), dtype=np.int64), np.empty((len(asked), 6))
        self._kernel_here(asked, s_asked, r_asked)
        sub[far] = ask.reply(s_asked)[inverse.ravel()]
        rows[far] = ask.reply(r_asked)[inverse.ravel()]
        return sub, rows

    def _kernel_here(self, cols: np.ndarray, sub: np.ndarray, rows: np.ndarray) -> None:
        """Subdomain and R rows at Γ columns of this rank, written into ``sub``, ``rows``."""
        at = np.searchsorted(self.surface_offsets, cols, side="right") - 1
        sub[:] = self.subdomains[at]
        local = cols - self.surface_offsets[at]
        if len(self.groups) == 1:  # every cube a translate: straight into ``rows``
            np.take(self.groups[0].surface_kernel, local, axis=0, out=rows)
            return
        group = self.group_index[at]
        for g, grp in enumerate(self.groups):
            sel = np.flatnonzero(group == g)
            rows[sel] = grp.surface_kernel[local[sel]]

    def primal_dofs(self, s: int, local: np.ndarray) -> np.ndarray:
        """Primal dofs 3 p + c of local dofs 3 i + c of local subdomain s."""
        local = np.asarray(local, dtype=np.int64)
        return 3 * self.nodes_of(s)[local // 3] + local % 3

    def eliminated(self, dofs: np.ndarray) -> np.ndarray:
        """Mask of the sorted Dirichlet dofs ``dofs`` of a load case that are eliminated from
        K (``fixed``); ValueError unless every eliminated dof is among them (a load case on
        other supports needs another decomposition)."""
        dofs = np.asarray(dofs, dtype=np.int64)
        if self.fixed is None:
            return np.zeros(len(dofs), dtype=bool)
        mask = np.isin(dofs, self.fixed)
        if int(mask.sum()) != len(self.fixed):
            raise ValueError("loads: its Dirichlet dofs do not hold those the decomposition "
                             "eliminated from K (decompose(fixed=...)); decompose again for "
                             "them")
        return mask

    def fixed_columns(self, cols: np.ndarray) -> np.ndarray:
        """Mask of the Γ columns of this rank that are dofs eliminated from K (``fixed``)."""
        cols = np.asarray(cols, dtype=np.int64)
        out = np.zeros(len(cols), dtype=bool)
        if self.fixed is None or len(cols) == 0:
            return out
        at = np.searchsorted(self.surface_offsets, cols, side="right") - 1
        local = cols - self.surface_offsets[at]
        group = self.group_index[at]
        for g, grp in enumerate(self.groups):
            sel = np.flatnonzero(group == g)
            if len(grp.fixed) and len(sel):
                out[sel] = np.isin(grp.surface_dofs[local[sel]], grp.fixed)
        return out

    def require_complete(self, what: str) -> None:
        """Refuse a serial check on a decomposition spread over ranks."""
        if not self.complete:
            raise ValueError(f"{what}: needs every subdomain on one rank (a decomposition on "
                             f"MPI.COMM_SELF); this one holds {len(self.subdomains)} of "
                             f"{self.n_subdomains}")


def _surface_nodes(cells: np.ndarray, cell_type: str) -> np.ndarray:
    return np.unique(FaceIndex.build(cells, cell_type).boundary)


def decompose(piece: MeshPiece, contact: ContactInterface,
              materials: dict[int, tuple] | None = None,
              comm: MPI.Comm = MPI.COMM_WORLD, fixed: np.ndarray | None = None
              ) -> Decomposition:
    """Order this rank's subdomains canonically, group identical ones and match their
    surfaces with the other ranks' (collective; see the module docstring).

    Local nodes are ordered lexicographically by coordinates relative to the subdomain's lower
    corner, so translates with the same mesh get the same local ordering and the same key:
    relative coordinates at ``_KEY_RESOLUTION``, the sorted cells and the material of the
    body. Equal keys mean equal stiffness (a detected, not assumed, sharing).

    Args:
        piece: this rank's cells (``mesh_piece``, or from the producer that read the mesh).
        contact: the contact pairs on the body numbering (``model.discretise``).
        materials: body -> material (e.g. (E, ν)) when bodies differ; default one material.
        comm: the ranks the subdomains are spread over (``piece`` holds this rank's block).
        fixed: primal dofs 3 p + c to eliminate from the subdomains' stiffness (Dirichlet
            "K"; the same on every rank); None: none, they become rows of B (TFETI).
    """
    counts = comm.allgather(len(piece.subdomains))  # contiguous blocks, in rank order
    ranges = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    expected = np.arange(ranges[comm.rank], ranges[comm.rank + 1])
    if ranges[-1] != piece.n_subdomains or not np.array_equal(piece.subdomains, expected):
        raise ValueError(f"piece: expected subdomains {expected[:1]}..{expected[-1:]} of "
                         f"rank {comm.rank} (contiguous blocks in rank order covering all "
                         f"{piece.n_subdomains}), got {len(piece.subdomains)} others")
    keys: dict[bytes, int] = {}
    members: list[list[int]] = []
    reps: list[tuple[np.ndarray, np.ndarray, int, bytes]] = []
    local_nodes, group_index = [], []
    order = np.argsort(piece.cell_subdomain, kind="stable")
    bounds = np.searchsorted(piece.cell_subdomain[order], np.r_[expected, ranges[comm.rank + 1]])
    for i, s in enumerate(expected):
        primal_cells = piece.cells[order[bounds[i]:bounds[i + 1]]]
        nodes = np.unique(primal_cells)
        x = piece.points[np.searchsorted(piece.nodes, nodes)]
        rel = x - x.min(axis=0)
        q = np.rint(rel / (_KEY_RESOLUTION * np.ptp(x, axis=0).max())).astype(np.int64)
        perm = np.lexsort((q[:, 0], q[:, 1], q[:, 2]))
        nodes, q, x = nodes[perm], q[perm], x[perm]
        lookup = np.full(nodes.max() - nodes.min() + 1, -1, dtype=np.int64)
        lookup[nodes - nodes.min()] = np.arange(len(nodes))
        cells = lookup[primal_cells - nodes.min()]
        canon = np.sort(cells, axis=1)
        canon = canon[np.lexsort(canon.T[::-1])]
        body = int(piece.subdomain_body[i])
        material = () if materials is None else materials[body]
        local_fixed = _local_fixed(nodes, fixed)
        key = (piece.cell_type.encode() + repr(material).encode() + q.tobytes()
               + canon.tobytes() + b"fixed" + local_fixed.tobytes())
        if key not in keys:
            keys[key] = len(members)
            members.append([])
            reps.append((x, cells, body, hashlib.sha1(key).digest(), local_fixed))
        group_index.append(keys[key])
        members[keys[key]].append(int(s))
        local_nodes.append(nodes)
    groups = [SubdomainGroup(np.array(m, dtype=np.int64), pts, cells,
                             _surface_nodes(cells, piece.cell_type), body, digest, fix)
              for m, (pts, cells, body, digest, fix) in zip(members, reps, strict=True)]
    group_index = np.array(group_index, dtype=np.int64)
    kernel_sizes = np.concatenate(comm.allgather(
        np.array([groups[g].n_kernel for g in group_index], dtype=np.int64)))
    sizes = np.array([3 * len(groups[g].surface) for g in group_index], dtype=np.int64)
    column_ranges = np.concatenate([[0], np.cumsum(comm.allgather(int(sizes.sum())))])
    offsets = column_ranges[comm.rank] + np.concatenate([[0], np.cumsum(sizes)])
    # every copy of a surface node here: (primal node, first Γ column of its three)
    prim = np.concatenate([local_nodes[i][groups[g].surface] for i, g in enumerate(group_index)]
                          + [np.zeros(0, dtype=np.int64)])
    col = np.concatenate([offsets[i] + 3 * np.arange(len(groups[g].surface))
                          for i, g in enumerate(group_index)] + [np.zeros(0, dtype=np.int64)])
    first_col, gluing = _match_copies(comm, prim, col, piece.n_primal_nodes, column_ranges)
    is_first = first_col == col
    first_nodes, first_columns = prim[is_first], col[is_first]
    by_node = np.argsort(first_nodes)
    owner = np.full(len(piece.nodes), comm.rank, dtype=np.int32)  # interior nodes: here
    owner[np.searchsorted(piece.nodes, prim)] = (
        np.searchsorted(column_ranges, first_col, side="right") - 1)
    n_primal_dofs = comm.allreduce(int(sum(3 * len(n) for n in local_nodes)))
    log.info("decompose: %d of %d subdomains on rank %d in %d group(s) of identical stiffness",
             len(expected), piece.n_subdomains, comm.rank, len(groups))
    return Decomposition(
        cell_type=piece.cell_type, comm=comm, n_subdomains=piece.n_subdomains,
        n_primal_nodes=piece.n_primal_nodes, n_primal_dofs=n_primal_dofs, ranges=ranges,
        subdomains=expected, local_nodes=local_nodes, group_index=group_index,
        subdomain_body=np.asarray(piece.subdomain_body), surface_offsets=offsets, groups=groups,
        nodes=piece.nodes, points=piece.points,
        node_body=piece.node_body, node_mesh=piece.node_mesh, node_owner=owner,
        column_ranges=column_ranges, gluing=gluing, first_nodes=first_nodes[by_node],
        first_columns=first_columns[by_node], contact=contact, kernel_sizes=kernel_sizes,
        fixed=None if fixed is None else np.asarray(fixed, dtype=np.int64))


def _local_fixed(nodes: np.ndarray, fixed: np.ndarray | None) -> np.ndarray:
    """Sorted local dofs 3 i + c of a subdomain (primal ``nodes`` in local order) that are in
    the sorted primal dofs ``fixed``."""
    if fixed is None or len(fixed) == 0:
        return np.zeros(0, dtype=np.int64)
    dofs = (3 * nodes[:, None] + np.arange(3)).ravel()
    _, found = sorted_lookup(np.asarray(fixed, dtype=np.int64), dofs)
    return np.flatnonzero(found).astype(np.int64)


def _match_copies(comm: MPI.Comm, prim: np.ndarray, col: np.ndarray, n_nodes: int,
                  column_ranges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rendezvous: the first column of each copy's node (aligned with ``prim``), and the
    gluing pairs (a, b) whose a is on this rank (sorted)."""
    home = Exchange(comm, prim * comm.size // max(n_nodes, 1))
    p, c = home.send(prim), home.send(col)
    order = np.lexsort((c, p))  # by node, then by column (columns grow with subdomain)
    p, c = p[order], c[order]
    start = np.r_[True, p[1:] != p[:-1]] if len(p) else np.zeros(0, dtype=bool)
    first = c[np.flatnonzero(start)[np.cumsum(start) - 1]] if len(p) else c
    reply = np.empty_like(first)
    reply[order] = first
    same = ~start[1:]
    pairs = np.stack([c[:-1][same], c[1:][same]], axis=1) if len(p) else np.zeros((0, 2), int)
    to_owner = Exchange(comm, np.searchsorted(column_ranges, pairs[:, 0], side="right") - 1)
    gluing = to_owner.send(pairs).reshape(-1, 2)
    gluing = gluing[np.lexsort((gluing[:, 1], gluing[:, 0]))]
    return home.reply(reply), gluing
