"""A problem on its gmsh model: checks against the mesh, contact pairs, Dirichlet data and
loads, as the decomposition and load case of the TFETI path (``orthofric.feti.dual``).

``discretise(problem)`` resolves every group (name or number, right dimension), refuses a
surface that is on no body or inside one, a body that is neither supported by a Dirichlet
group nor in contact (singular), and slave and master surfaces that do not face each other;
then it builds

- the mesh record cut into subdomains (``orthofric.model.mesh``), the body numbering (nodes
  shared by two bodies get one copy each) and the decomposition, whose groups of identical
  subdomains are detected (same shape up to a translation, same material);
- the contact pairs: on a shared surface (conforming mesh) the two copies of each node, ν the
  outward normal of the first body listed; for slave and master surfaces each slave node with
  the master node facing it along the master normal, the gap their distance along it, when
  every slave node has one (matching meshes); otherwise the dual mortar pairs of each slave
  node with the master nodes under its support (``fem.contact.mortar_interface``). Nodal
  normals are area-averaged facet normals, t1 the projection of ``axis`` onto the tangent
  plane, t2 = ν x t1;
- the load case (``ModelLoads``): the material of each body, the Dirichlet dofs with their
  values, and per subdomain the tractions and pressures integrated by dolfinx over its facets.
"""

from __future__ import annotations

from mpi4py import MPI

import copy
import logging
from dataclasses import dataclass

import numpy as np
import scipy.spatial

from orthofric.fem.contact import (
    ContactInterface,
    facet_node_weights,
    mortar_interface,
    nodal_normals,
    shared_surface_interface,
    tangent_frames,
)
from orthofric.fem.elasticity import SurfaceLoads
from orthofric.fem.mesh import (
    BodyNumbering,
    PartNumbering,
    body_numbering,
    cells_touching,
    facet_cells,
)
from orthofric.fem.mortar import mortar_coupling
from orthofric.feti.decomposition import (
    Decomposition,
    MeshPiece,
    balanced_ranges,
    block_ranges,
    decompose,
    mesh_piece,
)
from orthofric.feti.kplus import subdomain_cost
from orthofric.feti.tearing import ContactRows
from orthofric.friction.law import FrictionLaw
from orthofric.model.mesh import GmshModel, MeshRecord, mesh_record, read_gmsh
from orthofric.model.problem import Contact, Problem, ProblemError

log = logging.getLogger(__name__)

Numbering = BodyNumbering | PartNumbering
"""The body numbering of a whole mesh record, or of a part of one (the lookups are the same)."""

MATCH_TOL = 1e-3
"""Largest tangential offset of a slave node from its master node, relative to the facet size
(nodes that coincide or face each other along the normal across a gap)."""

OVERLAP_TOL = 1e-6
"""A contact pair starts overlapped where its gap is below -OVERLAP_TOL times the mean edge of
the contact faces (coincident nodes have a gap of round-off)."""


@dataclass(frozen=True)
class SurfaceGroup:
    """A physical surface on the bodies: its facets, the body of each and the cell inside."""

    label: str
    facets: np.ndarray  # (k, 4 or 3) mesh nodes
    body: np.ndarray  # (k,) body of the cell on each facet (first body for a shared facet)
    other_body: np.ndarray  # (k,) body on the other side (-1 on the boundary)
    cell: np.ndarray  # (k,) a cell of ``body`` on the facet
    area: float = 0.0  # m²

    @property
    def nodes(self) -> np.ndarray:
        """Sorted mesh nodes of the group."""
        return np.unique(self.facets)


def _surface(model: GmshModel, record: MeshRecord, ref, where: str) -> SurfaceGroup:
    label = model.group(ref, 2, where).label
    facets = record.facets[label]
    if len(facets) == 0:
        raise ProblemError(f"{where}: group {ref!r} has no facets on a body; expected a "
                           f"surface of one of the physical volumes {list(record.body_names)}")
    cells = facet_cells(record.cells, record.cell_type, facets)  # only the cells near them
    missing = cells[:, 0] < 0
    if np.any(missing):
        raise ProblemError(f"{where}: group {ref!r}: {int(np.sum(missing))} facet(s) are no "
                           f"face of a body cell; expected a surface of the bodies")
    bodies = np.where(cells >= 0, record.cell_body[np.maximum(cells, 0)], -1)
    swap = (bodies[:, 1] >= 0) & (bodies[:, 1] < bodies[:, 0])  # first listed body first
    cells[swap] = cells[swap][:, ::-1]
    bodies[swap] = bodies[swap][:, ::-1]
    area = float(facet_node_weights(record.points, facets).sum())
    return SurfaceGroup(label, facets, bodies[:, 0], bodies[:, 1], cells[:, 0], area)


def _boundary(group: SurfaceGroup, where: str, record: MeshRecord) -> SurfaceGroup:
    """Refuse a surface that lies inside a body or between two bodies."""
    inside = group.other_body >= 0
    if np.any(inside):
        between = group.other_body[inside][0] != group.body[inside][0]
        raise ProblemError(f"{where}: group {group.label!r} has {int(inside.sum())} facet(s) "
                           + ("between bodies" if between else "inside a body")
                           + "; expected a boundary surface of one body")
    return group


def _outward(points: np.ndarray, cells: np.ndarray, group: SurfaceGroup) -> np.ndarray:
    """(k, 3) vectors from the centroid of the cell inside to each facet's centroid."""
    return points[group.facets].mean(axis=1) - points[cells[group.cell]].mean(axis=1)


def _shared_contact(record: MeshRecord, numbering: Numbering, group: SurfaceGroup,
                    contact: Contact, where: str) -> ContactInterface:
    """Pairs of a surface shared by two bodies in a conforming mesh."""
    if np.any(group.other_body < 0) or np.any(group.other_body == group.body):
        one = group.body[group.other_body < 0]
        side = (f"bound body {record.body_names[int(one[0])]!r} only" if len(one)
                else "lie inside one body")
        raise ProblemError(f"{where}: group {group.label!r}: its facets {side}; expected a "
                           f"surface shared by two bodies in a conforming mesh (separate "
                           f"surfaces, their meshes matching or not, are given as slave and "
                           f"master)")
    try:
        return shared_surface_interface(record.points, record.cells, record.cell_type,
                                        record.cell_body, numbering, group.facets, contact.gap)
    except ValueError:
        raise ProblemError(f"{where}: group {group.label!r} lies between more than two "
                           f"bodies; expected one interface per contact entry") from None


def _slave_master_contact(record: MeshRecord, numbering: Numbering,
                          slave: SurfaceGroup, master: SurfaceGroup, contact: Contact,
                          where: str) -> ContactInterface:
    """Pairs of slave nodes with the master nodes that coincide with them or face them along
    the master normal when every slave node has one (node to node, as before mortar);
    otherwise the dual mortar pairs of non-matching surfaces (``fem.contact.mortar_interface``,
    Ω¹ the master in both)."""
    bs, bm = set(slave.body.tolist()), set(master.body.tolist())
    if len(bs) != 1 or len(bm) != 1 or bs == bm:
        raise ProblemError(f"{where}: expected slave and master each on one body, two "
                           f"different bodies; got bodies {sorted(bs)} and {sorted(bm)}")
    b_slave, b_master = bs.pop(), bm.pop()
    pts = record.points
    ns, nm = slave.nodes, master.nodes
    normal_m = nodal_normals(pts, master.facets, _outward(pts, record.cells, master))[nm]
    edges = np.linalg.norm(pts[slave.facets] - np.roll(pts[slave.facets], 1, axis=1), axis=2)
    h = float(edges.mean())
    tree = scipy.spatial.cKDTree(pts[nm])
    k = min(8, len(nm))
    _, cand = tree.query(pts[ns], k=k)
    cand = cand.reshape(len(ns), k)
    d = pts[ns][:, None, :] - pts[nm][cand]
    nu = normal_m[cand]
    dn = np.sum(d * nu, axis=2)
    tangential = np.linalg.norm(d - dn[..., None] * nu, axis=2)
    best = np.argmin(tangential, axis=1)
    rows = np.arange(len(ns))
    match, offset = cand[rows, best], tangential[rows, best]
    if np.any(offset > MATCH_TOL * h) or len(np.unique(match)) != len(match):
        return _mortar_contact(record, numbering, slave, master, b_slave, b_master, contact,
                               where)
    return ContactInterface(
        mesh_node=ns, primal1=numbering.primal_node(b_master, nm[match]),
        primal2=numbering.primal_node(b_slave, ns), points=pts[ns], normal=normal_m[match],
        weights=facet_node_weights(pts, slave.facets)[ns], faces=np.searchsorted(ns, slave.facets),
        gap=dn[rows, best] + contact.gap)


def _mortar_contact(record: MeshRecord, numbering: Numbering, slave: SurfaceGroup,
                    master: SurfaceGroup, b_slave: int, b_master: int, contact: Contact,
                    where: str) -> ContactInterface:
    """Dual mortar pairs of a slave surface on a non-matching master surface."""
    pts, cells = record.points, record.cells
    try:
        coupling = mortar_coupling(pts, slave.facets, _outward(pts, cells, slave),
                                   master.facets, _outward(pts, cells, master))
        pairs = mortar_interface(pts, coupling, slave.facets,
                                 numbering.primal_node(b_slave, coupling.slave_nodes),
                                 numbering.primal_node(b_master, coupling.master_nodes),
                                 contact.gap)
    except ValueError as exc:
        raise ProblemError(f"{where}: the slave {slave.label!r} and master {master.label!r} "
                           f"do not face each other ({exc}); expected two surfaces in contact "
                           f"or close to it, their outward normals opposite") from None
    log.info("%s: mortar contact, %d of %d slave nodes of %r facing %r, overlap %.6g m^2 "
             "(slave %.6g, master %.6g)", where, pairs.size, len(slave.nodes), slave.label,
             master.label, float(pairs.covered.sum()), slave.area, master.area)
    return pairs


def overlap_warning(pairs: ContactInterface, where: str) -> str | None:
    """The warning for a contact whose pairs start overlapped (negative gap, beyond
    OVERLAP_TOL of the face size): how many, the most negative gap and where; None if none."""
    if pairs.size == 0 or pairs.gap is None:
        return None
    faces = pairs.points[pairs.faces]
    h = float(np.linalg.norm(faces - np.roll(faces, 1, axis=1), axis=2).mean()) \
        if len(faces) else 0.0
    over = pairs.gap < -OVERLAP_TOL * h
    if not np.any(over):
        return None
    worst = int(np.argmin(pairs.gap))
    x, y, z = pairs.points[worst]
    return (f"{where}: initial overlap: {int(over.sum())} of {pairs.size} pair(s) start with a "
            f"negative gap, the most {pairs.gap[worst]:.3g} m at ({x:.6g}, {y:.6g}, {z:.6g}); "
            f"the contact pushes the bodies apart by that much (if unintended, check the "
            f"geometry or the contact's gap)")


def floating_clusters(n_bodies: int, links: list[tuple[int, int]], held: set[int]
                      ) -> list[list[int]]:
    """The sets of bodies joined by contact (``links``: pairs of bodies) none of which is
    ``held`` by a Dirichlet group: each is free to move as one rigid body (G Gᵀ singular)."""
    root = list(range(n_bodies))

    def find(b: int) -> int:
        while root[b] != b:
            root[b] = root[root[b]]
            b = root[b]
        return b

    for a, b in links:
        root[find(a)] = find(b)
    clusters: dict[int, list[int]] = {}
    for b in range(n_bodies):
        clusters.setdefault(find(b), []).append(b)
    return [c for c in clusters.values() if not held & set(c)]


def _merge(parts: list[ContactInterface]) -> ContactInterface:
    if not parts:
        z = np.zeros(0, dtype=np.int64)
        return ContactInterface(z, z, z, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                                np.zeros((0, 4), dtype=np.int64), np.zeros(0))
    if len(parts) == 1:
        return parts[0]
    offsets = np.cumsum([0] + [p.size for p in parts])
    cat = (lambda name: np.concatenate([getattr(p, name) for p in parts]))
    mortar = {}
    if any(p.is_mortar for p in parts):  # node-to-node parts as mortar pairs of one node
        coupled = [p.coupling() for p in parts]
        ends = np.cumsum([0] + [len(c[1]) for c in coupled])
        mortar = dict(
            master_ptr=np.concatenate([c[0][:-1] + e for c, e in zip(coupled, ends,
                                                                      strict=False)]
                                      + [ends[-1:]]),
            master_nodes=np.concatenate([c[1] for c in coupled]),
            master_coef=np.concatenate([c[2] for c in coupled]),
            covered=np.concatenate([p.overlap_weights() for p in parts]))
    return ContactInterface(
        mesh_node=cat("mesh_node"), primal1=cat("primal1"), primal2=cat("primal2"),
        points=cat("points"), normal=cat("normal"), weights=cat("weights"),
        faces=np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=False)]),
        gap=cat("gap"), **mortar)


class ModelLoads:
    """The load case of a problem as the TFETI path reads it (``dual.SubdomainSolvers``).

    Attributes:
        dofs: sorted primal dofs 3 p + c fixed by the Dirichlet groups; ``values`` their values.
        dof_group: index into ``problem.dirichlet`` of the entry that fixes each dof.
        time: the time of the load history these loads are at (``at``); None: as given.
    """

    def __init__(self, problem: Problem, record: MeshRecord, numbering: Numbering,
                 dirichlet: list[SurfaceGroup], tractions: list[SurfaceGroup]) -> None:
        self.problem, self.name = problem, problem.name
        dofs, values, owner = [], [], []
        for i, (entry, group) in enumerate(zip(problem.dirichlet, dirichlet, strict=True)):
            for b in np.unique(group.body):
                nodes = np.unique(group.facets[group.body == b])
                primal = numbering.primal_node(int(b), nodes)
                comps = entry.component_indices
                dofs.append((3 * primal[:, None] + comps).ravel())
                values.append(np.tile(np.asarray(entry.value)[comps], len(primal)))
                owner.append(np.full(len(primal) * len(comps), i))
        dofs = np.concatenate(dofs + [np.zeros(0, dtype=np.int64)]).astype(np.int64)
        values = np.concatenate(values + [np.zeros(0)])
        owner = np.concatenate(owner + [np.zeros(0, dtype=np.int64)])
        self.dofs, first = np.unique(dofs, return_index=True)
        self.values, self.dof_group = values[first], owner[first]
        _, inverse = np.unique(dofs, return_inverse=True)
        for time in problem.steps.times if problem.steps is not None else (None,):
            factor = np.array([d.factor(time) for d in problem.dirichlet] + [1.0])
            at = values * factor[owner]
            differ = np.abs(at - at[first][inverse]) > 0
            if np.any(differ):
                j = int(np.flatnonzero(differ)[0])
                a = problem.dirichlet[int(self.dof_group[inverse[j]])].group
                b = problem.dirichlet[int(owner[j])].group
                when = "" if time is None else f" at time {time:g} (value times curve)"
                raise ProblemError(f"dirichlet {b!r}: value: differs from that of dirichlet "
                                   f"{a!r} at the nodes they share{when}; expected one value "
                                   f"per node")
        self.surface_loads = SurfaceLoads(record, numbering, [
            (g.facets, t.value, t.pressure) for t, g in zip(problem.tractions, tractions,
                                                            strict=True)])
        self.time: float | None = None

    def at(self, time: float) -> ModelLoads:
        """The load case at a time of the load history: each Dirichlet value and surface
        load times its curve's factor there (``Dirichlet.factor``, ``Traction.factor``); the
        dofs, facets and material are shared."""
        out = copy.copy(self)
        factor = np.array([d.factor(time) for d in self.problem.dirichlet] + [1.0])
        out.values = self.values * factor[self.dof_group]
        out.surface_loads = self.surface_loads.scaled(
            [t.factor(time) for t in self.problem.tractions])
        out.time = time
        return out

    def material(self, body: int):
        """The body entry (it has ``lame``)."""
        return self.problem.bodies[body]

    def material_key(self) -> tuple:
        """(E, ν) of every body."""
        return tuple((b.E, b.nu) for b in self.problem.bodies)

    def eliminated(self, mode: str) -> np.ndarray | None:
        """The Dirichlet dofs to eliminate from the subdomains' K for solver.dirichlet
        ``mode``: all ("K"), or none (None, "B": they are rows of B)."""
        return {"K": self.dofs, "B": None}[mode]

    def dirichlet(self, decomp: Decomposition) -> tuple[np.ndarray, np.ndarray]:
        """Fixed primal dofs and their prescribed values (m)."""
        return self.dofs, self.values

    def subdomain_load(self, decomp: Decomposition, s: int) -> np.ndarray:
        """f_s: the tractions and pressures on the facets of subdomain s, by dolfinx ``ds``."""
        return self.surface_loads.subdomain_load(decomp, s)


def _surface_resolver(model: GmshModel, record: MeshRecord,
                      surfaces: dict[str, SurfaceGroup]):
    """surface(ref, where, boundary=True): a physical surface on the bodies, recorded in
    ``surfaces``; with ``boundary`` refused unless it is a boundary surface of one body."""

    def surface(ref, where: str, boundary: bool = True) -> SurfaceGroup:
        g = _surface(model, record, ref, where)
        surfaces[g.label] = g
        return _boundary(g, where, record) if boundary else g

    return surface


def _loads(problem: Problem, surface, record: MeshRecord, numbering: Numbering
           ) -> tuple[ModelLoads, list[SurfaceGroup]]:
    """The load case of a problem (Dirichlet and traction groups resolved and checked)."""
    dirichlet = [surface(d.group, f"dirichlet {d.group!r}") for d in problem.dirichlet]
    tractions = [surface(t.group, f"traction {t.group!r}") for t in problem.tractions]
    both = {d.label for d in dirichlet} & {t.label for t in tractions}
    if both:
        raise ProblemError(f"dirichlet {sorted(both)[0]!r}: group: also carries a traction; "
                           f"expected a surface with either a prescribed displacement or a load")
    return ModelLoads(problem, record, numbering, dirichlet, tractions), dirichlet


def _per_pair(values, sizes: tuple[int, ...]) -> np.ndarray:
    """One value (or row) per contact entry, repeated over that contact's pairs."""
    return np.repeat(np.asarray(values, dtype=float), sizes, axis=0)


@dataclass
class Model:
    """A problem discretised on its mesh: on every rank its own subdomains (``decomp``) and
    the surfaces (contact pairs, load case); on rank 0 the cells touching the surface groups
    (``record``), for another load case on the same mesh. No rank keeps the whole mesh."""

    problem: Problem
    gmsh: GmshModel
    record: MeshRecord | None  # rank 0 only: the cells touching a surface group, all that
    # ``loads_of`` reads (``surface_layer``; the whole mesh is not kept)
    decomp: Decomposition
    loads: ModelLoads
    contact_rows: ContactRows
    case: FrictionLaw
    surfaces: dict[str, SurfaceGroup]
    contact_sizes: tuple[int, ...]
    body_names: tuple[str, ...] = ()
    numbering: PartNumbering | None = None  # of ``record``, on rank 0
    mesh_summary: dict | None = None  # counts of the whole mesh (``mesh_summary``), rank 0
    warnings: tuple[str, ...] = ()  # what the checks found doubtful (initial overlaps)

    @property
    def slip(self) -> np.ndarray | None:
        """Tresca nodal slip bounds s_r = ω_r g (N) at all pairs (g of each contact), or None."""
        if self.problem.law != "tresca":
            return None
        return self.decomp.contact.weights * _per_pair(
            [c.slip_bound for c in self.problem.contacts], self.contact_sizes)

    def loads_of(self, problem: Problem) -> ModelLoads:
        """The load case of another problem on the same mesh and bodies (its Dirichlet and
        traction entries; contacts and bodies are those of this model): a second load on
        the same factorisations (``SubdomainSolvers(..., reuse=...)``). Collective: resolved
        on rank 0, which holds the mesh, and broadcast (the load case is on surfaces)."""
        comm = self.decomp.comm

        def resolve() -> ModelLoads:
            surface = _surface_resolver(self.gmsh, self.record, {})
            return _loads(problem, surface, self.record, self.numbering)[0]

        return _on_root(comm, resolve)

    def rows_of(self, case: FrictionLaw, drop_clamped_pairs: bool = False
                      ) -> ContactRows:
        """The contact rows of a friction case on this model's pairs: ν only when it is
        frictionless, else ν, t1, t2 with t1 the projection of ``case.t1`` onto the tangent
        plane at each pair (``tangent_frames``), as for a problem file's ``axis``."""
        t1, t2 = tangent_frames(self.decomp.contact.normal, np.asarray(case.t1))
        return ContactRows(not case.frictionless, t1, t2, drop_clamped_pairs)


def _on_root(comm: MPI.Comm, make):
    """``make()`` on rank 0, broadcast; a ProblemError there is raised on every rank, any
    other error on rank 0 there and as a RuntimeError naming it elsewhere (collective)."""
    value, error = None, None
    if comm.rank == 0:
        try:
            value = make()
        except ProblemError as exc:
            error = ("problem", str(exc))
        except Exception as exc:
            comm.bcast(("other", f"{type(exc).__name__}: {exc}"), root=0)
            raise
    error = comm.bcast(error, root=0)
    if error is not None:
        kind, message = error
        if kind == "problem":
            raise ProblemError(message)
        raise RuntimeError(f"rank 0 failed: {message}")
    return comm.bcast(value, root=0) if comm.size > 1 else value


@dataclass(frozen=True)
class _Whole:
    """What rank 0 finds on the whole mesh, before it is cut into the ranks' pieces."""

    record: MeshRecord
    numbering: Numbering
    groups: GmshModel
    loads: ModelLoads
    contact: ContactInterface
    contact_rows: ContactRows
    case: FrictionLaw
    surfaces: dict[str, SurfaceGroup]
    sizes: tuple[int, ...]
    warnings: tuple[str, ...] = ()

    @property
    def shared(self) -> tuple:
        """What every rank gets (surfaces and totals, no volume arrays)."""
        return (self.groups, self.loads, self.contact, self.contact_rows, self.case, self.surfaces,
                self.sizes, self.record.n_subdomains, tuple(self.record.body_names),
                self.warnings)


class MeshSource:
    """Where the mesh of a problem comes from: the mesh rank 0 checks the problem on
    (``checked``) and the piece of each rank (``piece``). This one reads a gmsh model on
    rank 0, checks the problem on the whole mesh and cuts the pieces from it, which rank 0
    sends; a source of a mesh known in closed form gives each rank its piece directly and
    rank 0 only what the checks read (``benchmarks.two_beams.problem.LatticeSource``)."""

    def __init__(self, model: GmshModel | None = None) -> None:
        self.model = model  # None: read problem.mesh

    def checked(self, problem: Problem) -> tuple[GmshModel, MeshRecord, BodyNumbering]:
        """On rank 0: the gmsh groups, the mesh record the surfaces are found on (every cell
        touching a surface group at least) and its body numbering."""
        model = self.model if self.model is not None else read_gmsh(problem.mesh,
                                                                    MPI.COMM_SELF)
        body_groups = [model.group(b.group, 3, f"body {b.group!r}") for b in problem.bodies]
        labels = [g.label for g in body_groups]
        if len(set(labels)) != len(labels):
            raise ProblemError(f"body: group: the same physical volume given twice "
                               f"({labels}); expected one [[body]] per physical volume")
        record = mesh_record(model, body_groups, [b.subdomains for b in problem.bodies])
        return model, record, body_numbering(record)

    def piece(self, subdomains: np.ndarray) -> MeshPiece | None:
        """This rank's piece, or None: rank 0 cuts it from the record and sends it."""
        return None

    def summary(self, record: MeshRecord) -> dict:
        """Counts of the whole mesh (on rank 0, of the record ``checked`` gave)."""
        return mesh_summary(record)

    def kept(self, record: MeshRecord, numbering: BodyNumbering
             ) -> tuple[MeshRecord, PartNumbering]:
        """What rank 0 keeps of the checked mesh once the pieces are sent."""
        return surface_layer(record, numbering)

    def costs(self, whole: _Whole, mode: str) -> np.ndarray | None:
        """On rank 0: the estimated cost of each subdomain that the ranks' blocks are
        balanced by (``subdomain_costs``; ``mode``: solver.dirichlet), or None for blocks of
        equal counts."""
        return subdomain_costs(whole.record, whole.numbering, whole.contact,
                               whole.loads.dofs, mode == "K")


def subdomain_costs(record: MeshRecord, numbering: BodyNumbering, contact: ContactInterface,
                    dirichlet: np.ndarray, eliminated: bool) -> np.ndarray:
    """Estimated seconds of each subdomain on its rank (``kplus.subdomain_cost``) from its
    dofs and the dofs B touches: those of nodes on another subdomain too or in a contact pair,
    and the Dirichlet dofs where they are rows of B (not ``eliminated``), less those
    eliminated from K (``tearing.coupled_columns`` finds them exactly, once decomposed). On
    SCOTCH's cut of a gmsh mesh B touches 15-45 % of a subdomain's dofs, and a subdomain costs
    its rank up to 20x another (the 200k-dof punch: 0.3 ms per F by S against 5.5 ms by
    solves), so blocks of equal counts left one of two ranks 1.5x the other's F."""
    cells = numbering.cells  # primal nodes
    n_nodes, n_sub = len(numbering.mesh_node), int(record.n_subdomains)
    key = np.unique(record.cell_subdomain.repeat(cells.shape[1]).astype(np.int64) * n_nodes
                    + cells.ravel())
    sub, node = np.divmod(key, n_nodes)
    copies = np.bincount(node, minlength=n_nodes)
    special = np.zeros(n_nodes, dtype=bool)
    special[np.concatenate([contact.primal1, contact.primal2,
                            contact.master_nodes if contact.master_nodes is not None
                            else np.zeros(0, dtype=np.int64)]).astype(np.int64)] = True
    fixed = np.bincount(np.asarray(dirichlet, dtype=np.int64) // 3, minlength=n_nodes)
    if not eliminated:
        special |= fixed > 0
        fixed[:] = 0
    coupled = ((copies[node] > 1) | special[node]) * (3 - fixed[node])
    dofs = 3 * np.bincount(sub, minlength=n_sub)
    n_coupled = np.bincount(sub, weights=coupled, minlength=n_sub).astype(np.int64)
    return np.array([subdomain_cost(int(n), int(c)) for n, c in
                     zip(dofs, n_coupled, strict=True)])


def mesh_summary(record: MeshRecord) -> dict:
    """Nodes, cells, and per body cells, nodes and subdomains of a whole mesh record."""
    cell_body = record.cell_body
    bodies = range(len(record.body_names))
    return dict(cell_type=record.cell_type, nodes=len(record.points), cells=len(record.cells),
                body_cells=[int(np.sum(cell_body == b)) for b in bodies],
                body_nodes=[len(np.unique(record.cells[cell_body == b])) for b in bodies],
                body_subdomains=[int(np.sum(record.subdomain_body == b)) for b in bodies])


def surface_layer(record: MeshRecord, numbering: BodyNumbering
                  ) -> tuple[MeshRecord, PartNumbering]:
    """The cells with a node on a facet of a surface group, on their own node numbering (in
    the record's order), and their body numbering: every cell ``_surface`` and the load
    case look at, a surface-sized part of the mesh."""
    keep = cells_touching(record.cells, record.facets.values())
    nodes, cells = np.unique(record.cells[keep], return_inverse=True)
    cells = cells.reshape(len(keep), -1)
    primal_cells = numbering.cells[keep]
    layer = MeshRecord(
        cell_type=record.cell_type, points=record.points[nodes], cells=cells,
        cell_subdomain=record.cell_subdomain[keep], subdomain_body=record.subdomain_body,
        facets={k: np.searchsorted(nodes, f) for k, f in record.facets.items()},
        body_names=record.body_names, level=record.level)
    return layer, PartNumbering.of_cells(cells, primal_cells, numbering.body[primal_cells])


def discretise(problem: Problem, comm: MPI.Comm = MPI.COMM_WORLD,
               model: GmshModel | None = None, source: MeshSource | None = None) -> Model:
    """Check the problem against its mesh and build the TFETI data (collective).

    Rank 0 reads the model (gmsh is serial), checks the problem on the whole mesh and finds
    the contact pairs and the load case (surfaces, broadcast); it sends each rank the piece
    of its block of subdomains (``decomposition.mesh_piece``), which the rank decomposes
    (``decompose``), and then keeps only the cells touching a surface group
    (``surface_layer``): no other rank forms the whole mesh, and none keeps it.
    ``model``: the gmsh model, on rank 0 (ignored on the others); None reads
    ``problem.mesh``. ``source``: another ``MeshSource`` (e.g. one whose ranks make their
    own pieces, so that no rank forms the whole mesh). Refusals are ProblemError, raised on
    every rank."""
    source = source if source is not None else MeshSource(model)
    held: dict[str, _Whole] = {}

    def check_whole() -> tuple:  # the checks and pairs, on rank 0
        whole = held["whole"] = _check(problem, *source.checked(problem))
        held["summary"] = source.summary(whole.record)
        costs = source.costs(whole, problem.solver.dirichlet) if comm.size > 1 else None
        return whole.shared, costs

    shared, costs = _on_root(comm, check_whole)
    whole = held.get("whole")
    (groups, loads, contact, contact_rows, case, surfaces, sizes, n_subdomains, body_names,
     warnings) = shared
    ranges = (block_ranges(n_subdomains, comm.size) if costs is None
              else balanced_ranges(costs, comm.size))

    def block(r: int) -> np.ndarray:
        return np.arange(ranges[r], ranges[r + 1])

    piece = source.piece(block(comm.rank))  # None: cut on rank 0 and sent
    if piece is None and comm.rank == 0:
        for r in range(1, comm.size):  # one piece at a time: rank 0 holds one extra at most
            comm.send(mesh_piece(whole.record, whole.numbering, block(r)), dest=r, tag=11)
        piece = mesh_piece(whole.record, whole.numbering, block(0))
    elif piece is None:
        piece = comm.recv(source=0, tag=11)
    fixed = loads.eliminated(problem.solver.dirichlet)
    decomp = decompose(piece, contact, {b: (body.E, body.nu)
                                        for b, body in enumerate(problem.bodies)}, comm, fixed)
    del piece
    record = numbering = None
    if whole is not None:  # rank 0 keeps the cells touching the surfaces, not the mesh
        record, numbering = source.kept(whole.record, whole.numbering)
        del whole, held["whole"]
    log.info("discretise: %d bodies, %d subdomains, %d contact pairs; rank %d holds %d "
             "subdomains", len(problem.bodies), n_subdomains, contact.size, comm.rank,
             len(decomp.subdomains))
    return Model(problem, groups, record, decomp, loads, contact_rows, case, surfaces, sizes,
                 body_names, numbering, held.get("summary"), warnings)


def _check(problem: Problem, model: GmshModel, record: MeshRecord,
           numbering: Numbering) -> _Whole:
    """The checks, contact pairs and load case on the mesh record (rank 0)."""
    surfaces: dict[str, SurfaceGroup] = {}
    surface = _surface_resolver(model, record, surfaces)
    loads, dirichlet = _loads(problem, surface, record, numbering)
    parts, in_contact, axes, links, warnings = [], set(), [], [], []
    for c in problem.contacts:
        where = f"contact {c.group if c.group is not None else f'{c.slave}/{c.master}'!r}"
        if c.group is not None:
            pairs = _shared_contact(record, numbering, surface(c.group, where, False), c, where)
        else:
            slave = surface(c.slave, f"{where}: slave")
            master = surface(c.master, f"{where}: master")
            pairs = _slave_master_contact(record, numbering, slave, master, c, where)
        sides = [int(b) for b in np.unique(numbering.body_of(np.r_[pairs.primal1,
                                                                   pairs.primal2]))]
        in_contact |= set(sides)
        links += [(a, b) for a, b in zip(sides, sides[1:], strict=False)]
        overlap = overlap_warning(pairs, where)
        if overlap is not None:
            log.warning(overlap)
            warnings.append(overlap)
        try:
            t1, t2 = tangent_frames(pairs.normal, np.asarray(c.axis))
        except ValueError as exc:
            raise ProblemError(f"{where}: {exc}") from None
        parts.append(pairs)
        axes.append((t1, t2))
    held = {int(b) for g in dirichlet for b in g.body}
    for b, body in enumerate(problem.bodies):
        if b not in held | in_contact:
            raise ProblemError(f"body {body.group!r}: neither supported by a dirichlet group "
                               f"nor in contact (singular); expected a [[dirichlet]] on one of "
                               f"its surfaces or a [[contact]] with another body")
    for cluster in floating_clusters(len(problem.bodies), links, held):
        names = ", ".join(repr(problem.bodies[b].group) for b in cluster)
        raise ProblemError(f"bodies {names}: held only by each other through contact, with no "
                           f"[[dirichlet]] on any of them, so together they are free to move "
                           f"as one rigid body (singular); expected a [[dirichlet]] on a "
                           f"surface of one of them")
    for b, body in enumerate(problem.bodies):
        if b not in held and problem.law == "frictionless":
            raise ProblemError(f"body {body.group!r}: held by frictionless contact only, so "
                               f"it is free to slide and turn in the contact plane (singular); "
                               f"expected a [[dirichlet]] on one of its surfaces or a contact "
                               f"law with friction")
    contact = _merge(parts)
    law = problem.law
    f1, f2 = problem.contacts[0].friction if problem.contacts else (0.0, 0.0)
    case = FrictionLaw(law, f1, f2)
    t1 = np.concatenate([a for a, _ in axes]) if axes else np.zeros((0, 3))
    t2 = np.concatenate([b for _, b in axes]) if axes else np.zeros((0, 3))
    sizes = tuple(p.size for p in parts)
    same = len({c.friction for c in problem.contacts}) <= 1
    friction = None if same else _per_pair([c.friction for c in problem.contacts], sizes)
    contact_rows = ContactRows(law != "frictionless", t1, t2, friction=friction)
    # the model keeps its groups, not a second copy of the mesh arrays (those are in record)
    return _Whole(record, numbering, model.groups_only(), loads, contact, contact_rows, case,
                  surfaces, sizes, tuple(warnings))
