"""dolfinx assembly of linear elasticity: stiffness K, traction load f, rigid-body modes R.

Meshes are given as arrays (``geometry.TwoBeamMesh`` or one subdomain of it); each call builds
a serial dolfinx mesh (``MPI.COMM_SELF``) from them, assembles with Q1/P1 vector elements and
returns scipy/numpy objects in the *caller's* node numbering, dof 3 n + c for component c of
node n. This is what TFETI needs: per-subdomain matrices in a local ordering of our choosing.

Also here, for independent checks by other modules: the untorn primal problem of a load case
(``assemble_primal``) and a one-piece dolfinx solve of the bodies glued at their contact
interfaces (``solve_glued``).
"""

from __future__ import annotations

from mpi4py import MPI
from petsc4py import PETSc

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import basix.ufl
import dolfinx
import dolfinx.graph
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg
import ufl

from orthofric.fem.contact import ContactInterface
from orthofric.fem.mesh import BodyNumbering, facet_cells

log = logging.getLogger(__name__)


def create_dolfinx_mesh(
    cell_type: str, points: np.ndarray, cells: np.ndarray, comm: MPI.Comm = MPI.COMM_SELF,
    partitioner=None,
) -> dolfinx.mesh.Mesh:
    """A degree-1 dolfinx mesh from node coordinates and cells (dolfinx vertex order).

    Collective over ``comm``; with COMM_SELF (the default) every node and cell is local. In
    parallel ``points`` are this rank's rows of the global node array (in rank order),
    ``cells`` index it globally, and ``partitioner`` (dolfinx's by default) places them.
    """
    element = basix.ufl.element("Lagrange", cell_type, 1, shape=(3,))
    return dolfinx.mesh.create_mesh(comm, np.asarray(cells, dtype=np.int64),
                                    np.asarray(points, dtype=np.float64), ufl.Mesh(element),
                                    partitioner=partitioner)


def node_dofs(msh: dolfinx.mesh.Mesh, space: dolfinx.fem.FunctionSpace, n_nodes: int) -> np.ndarray:
    """Block dof of ``space`` (degree-1 Lagrange) at each input node 0..n_nodes-1 (serial mesh).

    For degree 1 the geometry nodes and the dofs of a cell are listed in the same order, so the
    input index of a geometry node (``input_global_indices``) names its dof.
    """
    inputs = np.asarray(msh.geometry.input_global_indices, dtype=np.int64)
    out = np.full(n_nodes, -1, dtype=np.int64)
    out[inputs[msh.geometry.dofmap.ravel()]] = space.dofmap.list.ravel()
    if np.any(out < 0):
        raise ValueError("node_dofs: some input nodes are not vertices of any cell")
    return out


def node_facet_tags(msh: dolfinx.mesh.Mesh, n_nodes: int, facets: np.ndarray,
                    values: np.ndarray) -> dolfinx.mesh.MeshTags:
    """Facet tags of a serial degree-1 mesh from facets given by input node indices."""
    tdim = msh.topology.dim
    # input node -> dolfinx vertex (degree 1: geometry node and vertex share the cell position)
    msh.topology.create_connectivity(tdim, 0)
    vertex_of_geom = np.empty(msh.geometry.x.shape[0], dtype=np.int32)
    n_cells = msh.topology.index_map(tdim).size_local
    cell_vertices = msh.topology.connectivity(tdim, 0).array.reshape(n_cells, -1)
    vertex_of_geom[msh.geometry.dofmap.ravel()] = cell_vertices.ravel()
    vertex = np.empty(n_nodes, dtype=np.int32)
    vertex[np.asarray(msh.geometry.input_global_indices)] = vertex_of_geom
    msh.topology.create_connectivity(tdim - 1, 0)
    msh.topology.create_connectivity(tdim - 1, tdim)
    return dolfinx.mesh.meshtags_from_entities(
        msh, tdim - 1,
        dolfinx.graph.adjacencylist(np.ascontiguousarray(vertex[facets], dtype=np.int32)),
        np.asarray(values, dtype=np.int32))



def _blocked(dofs: np.ndarray) -> np.ndarray:
    """Scalar dof indices 3 d + c of block dofs d, ordered node-major."""
    return (3 * dofs[:, None] + np.arange(3)).ravel()


def _sigma(u: ufl.core.expr.Expr, material) -> ufl.core.expr.Expr:
    """Hooke's law; ``material`` has ``lame`` = (μ, λ) (a model Body)."""
    mu, lmbda = material.lame
    eps = ufl.sym(ufl.grad(u))
    return 2.0 * mu * eps + lmbda * ufl.tr(eps) * ufl.Identity(3)


@dataclass(frozen=True)
class _VectorSpace:
    """A serial dolfinx vector P1/Q1 space with the dof permutation to the caller's nodes."""

    mesh: dolfinx.mesh.Mesh
    space: dolfinx.fem.FunctionSpace
    dofs: np.ndarray  # scalar dof of (node n, component c) at 3 n + c

    @classmethod
    def create(cls, cell_type: str, points: np.ndarray, cells: np.ndarray) -> _VectorSpace:
        msh = create_dolfinx_mesh(cell_type, points, cells)
        space = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (3,)))
        return cls(msh, space, _blocked(node_dofs(msh, space, len(points))))


STIFFNESS_QUADRATURE = {"hexahedron": 2}
"""Quadrature degree of K per cell type where UFL's estimate is not used: on Q1 hexahedra
degree 2 (2 x 2 x 2 Gauss points, the standard full integration: exact on parallelepipeds)
instead of the estimate for the trilinear geometry (about 8x the points, the same K to
rounding on the benchmark's cubes); P1 tetrahedra keep UFL's (one point)."""


def _stiffness(vs: _VectorSpace, material) -> sp.csr_matrix:
    u, v = ufl.TrialFunction(vs.space), ufl.TestFunction(vs.space)
    degree = STIFFNESS_QUADRATURE.get(vs.mesh.topology.cell_name())
    dx = ufl.dx if degree is None else ufl.dx(metadata={"quadrature_degree": degree})
    form = dolfinx.fem.form(ufl.inner(_sigma(u, material), ufl.sym(ufl.grad(v))) * dx)
    k = dolfinx.fem.assemble_matrix(form).to_scipy().tocsr()
    return k[vs.dofs][:, vs.dofs].tocsr()


def assemble_stiffness(
    cell_type: str, points: np.ndarray, cells: np.ndarray, material
) -> sp.csr_matrix:
    """Stiffness K (3n x 3n, scipy CSR) of the mesh (points, cells), dof 3 node + component;
    ``material.lame`` = (μ, λ)."""
    return _stiffness(_VectorSpace.create(cell_type, points, cells), material)


def _facet_load(vs: _VectorSpace, n_nodes: int, loads: Sequence[tuple]) -> np.ndarray:
    """∫ t·v ds over tagged facets: loads are (facets by node, traction (3,) or None,
    pressure or None); a pressure p is the traction -p n (n the outward unit normal)."""
    loads = [ld for ld in loads if len(ld[0])]
    f = np.zeros(len(vs.dofs))
    if not loads:
        return f
    tags = node_facet_tags(vs.mesh, n_nodes, np.concatenate([ld[0] for ld in loads]),
                           np.concatenate([np.full(len(ld[0]), i + 1) for i, ld in
                                           enumerate(loads)]))
    ds = ufl.Measure("ds", domain=vs.mesh, subdomain_data=tags)
    v = ufl.TestFunction(vs.space)
    n = ufl.FacetNormal(vs.mesh)
    form = 0
    for i, (_, traction, pressure) in enumerate(loads):
        if traction is not None:
            t = dolfinx.fem.Constant(vs.mesh, np.asarray(traction, dtype=PETSc.ScalarType))
            form += ufl.inner(t, v) * ds(i + 1)
        else:
            p = dolfinx.fem.Constant(vs.mesh, PETSc.ScalarType(pressure))
            form += -p * ufl.inner(n, v) * ds(i + 1)
    vec = dolfinx.fem.assemble_vector(dolfinx.fem.form(form))
    return vec.array[vs.dofs]


def assemble_facet_load(cell_type: str, points: np.ndarray, cells: np.ndarray,
                        loads: Sequence[tuple]) -> np.ndarray:
    """Load f (3n,) of surface loads on facets of the mesh (points, cells), dof 3 node + c.

    Args:
        loads: (facets, traction, pressure) triplets: facets (k, 4 or 3) by node index
            (boundary facets of the mesh), and either a traction vector (Pa) or a pressure
            (Pa, acting along the inward normal), integrated by dolfinx with ``ds``.
    """
    return _facet_load(_VectorSpace.create(cell_type, points, cells), len(points), loads)


def rigid_body_modes(points: np.ndarray) -> np.ndarray:
    """Orthonormal basis (3n x 6) of rigid-body displacements of the nodes.

    Three translations and three rotations about the centroid, orthonormalised by QR. For
    translates with the same local node order the basis is the same (it uses relative
    coordinates only).
    """
    x = points - points.mean(axis=0)
    n = len(points)
    r = np.zeros((n, 3, 6))
    r[:, 0, 0] = r[:, 1, 1] = r[:, 2, 2] = 1.0
    # rotations ω x x about e1, e2, e3
    r[:, 1, 3], r[:, 2, 3] = -x[:, 2], x[:, 1]
    r[:, 0, 4], r[:, 2, 4] = x[:, 2], -x[:, 0]
    r[:, 0, 5], r[:, 1, 5] = -x[:, 1], x[:, 0]
    q, _ = np.linalg.qr(r.reshape(3 * n, 6))
    return q


@dataclass(frozen=True)
class PrimalProblem:
    """The untorn primal problem on the body numbering (contact interfaces doubled).

    u = ``dirichlet_values`` on ``dirichlet_dofs``; K u = f elsewhere up to contact; contact
    rows N, T1, T2 give the relative displacements (u¹ - u²)·ν, ·t1, ·t2 at the contact
    pairs. Dof 3 p + c.
    """

    K: sp.csr_matrix
    f: np.ndarray
    dirichlet_dofs: np.ndarray
    N: sp.csr_matrix
    T1: sp.csr_matrix
    T2: sp.csr_matrix
    points: np.ndarray
    contact: ContactInterface
    dirichlet_values: np.ndarray | None = None  # None: 0

    @property
    def free_dofs(self) -> np.ndarray:
        """Dofs not fixed by the Dirichlet condition."""
        return np.setdiff1d(np.arange(len(self.f)), self.dirichlet_dofs)


class SurfaceLoads:
    """Per-subdomain loads of tractions and pressures on facet groups, by dolfinx ``ds``.

    Each facet belongs to the one subdomain whose cell it bounds; f_s integrates the loads on
    the facets of s over its own mesh. Subdomains of one group (identical local meshes) with
    the same loaded local facets get the same f_s: assembled once (a detected sharing).

    Args:
        mesh: mesh record (points, cells, cell_type, cell_subdomain, subdomain_body).
        numbering: its body numbering.
        loads: (facets by mesh node (k, 4 or 3), traction (3,) or None, pressure or None).
    """

    def __init__(self, mesh, numbering: BodyNumbering,
                 loads: Sequence[tuple[np.ndarray, np.ndarray | None, float | None]]) -> None:
        self.loads = []
        for facets, traction, pressure in loads:
            cell = facet_cells(mesh.cells, mesh.cell_type, facets)
            if np.any(cell[:, 0] < 0) or np.any(cell[:, 1] >= 0):
                raise ValueError("loads: expected boundary facets of the mesh")
            body = mesh.subdomain_body[mesh.cell_subdomain[cell[:, 0]]]
            primal = np.empty(facets.shape, dtype=np.int64)
            for b in np.unique(body):
                sel = body == b
                primal[sel] = numbering.primal_node(int(b), facets[sel].ravel()).reshape(
                    -1, facets.shape[1])
            self.loads.append((mesh.cell_subdomain[cell[:, 0]], primal, traction, pressure))
        self._cache: dict[tuple, np.ndarray] = {}

    def scaled(self, factors: Sequence[float]) -> SurfaceLoads:
        """The same loads, each multiplied by its factor (a step of a load history); the
        facets are not looked up again."""
        if len(factors) != len(self.loads):
            raise ValueError(f"factors: expected {len(self.loads)}, got {len(factors)}")
        out = object.__new__(SurfaceLoads)
        out.loads = [(sub, primal, None if t is None else np.asarray(t, dtype=float) * a,
                      None if p is None else p * a)
                     for (sub, primal, t, p), a in zip(self.loads, factors, strict=True)]
        out._cache = {}
        return out

    def subdomain_load(self, decomp, s: int) -> np.ndarray:
        """f_s (local dofs 3 n + c) of subdomain s."""
        nodes = decomp.nodes_of(s)
        order = None
        local = []
        for i, (sub, primal, traction, pressure) in enumerate(self.loads):
            sel = sub == s
            if np.any(sel):
                if order is None:
                    order = np.argsort(nodes)
                local.append((i, order[np.searchsorted(nodes[order], primal[sel])], traction,
                              pressure))
        if not local:
            return np.zeros(3 * len(nodes))
        g = decomp.group_id(s)
        key = (g, tuple((i, np.sort(f, axis=1).tobytes()) for i, f, _, _ in local))
        if key not in self._cache:
            self._cache[key] = assemble_facet_load(decomp.cell_type, decomp.points_of(nodes),
                                                   decomp.groups[g].cells,
                                                   [(f, t, p) for _, f, t, p in local])
        return self._cache[key].copy()


def _primal_system(decomp, loads) -> tuple[sp.csr_matrix, np.ndarray]:
    """Untorn K and f on the body numbering: each body assembled by dolfinx in one piece
    with its own material, the loads of ``loads.surface_loads`` integrated by ``ds``."""
    decomp.require_complete("the untorn primal problem")
    points = decomp.points  # every primal node, in order (one rank)
    blocks, f = [], []
    for b in map(int, np.unique(decomp.node_body)):
        sel = np.flatnonzero(decomp.node_body == b)  # a body's nodes are contiguous
        cells = np.concatenate([decomp.cells_of(s) for s in decomp.subdomains
                                if decomp.body_of(s) == b]) - sel[0]
        vs = _VectorSpace.create(decomp.cell_type, points[sel], cells)
        blocks.append(_stiffness(vs, loads.material(b)))
        body_loads = []
        for _, primal, traction, pressure in loads.surface_loads.loads:
            keep = np.all((primal >= sel[0]) & (primal <= sel[-1]), axis=1)
            body_loads.append((primal[keep] - sel[0], traction, pressure))
        f.append(_facet_load(vs, len(sel), body_loads))
    return sp.block_diag(blocks, format="csr"), np.concatenate(f)


def assemble_primal(decomp, loads, t1: np.ndarray | None = None,
                    t2: np.ndarray | None = None) -> PrimalProblem:
    """The untorn primal problem of a load case on a decomposition's bodies, assembled by
    dolfinx body by body, independent of the tearing (serial, for checks).

    Args:
        decomp: the decomposition (its mesh, body numbering and contact pairs).
        loads: the load case (``orthofric.model.discretise.ModelLoads``).
        t1, t2: orthotropy axes, (3,) or (m, 3); default e1, e2.
    """
    k, f = _primal_system(decomp, loads)
    points = decomp.points
    contact = decomp.contact
    n, t1_op, t2_op = contact.operators(len(points), t1, t2)
    dofs, values = loads.dirichlet(decomp)
    return PrimalProblem(k, f, dofs, n, t1_op, t2_op, points, contact, values)


def solve_elasticity(matrix: sp.spmatrix, rhs: np.ndarray, points: np.ndarray,
                     rtol: float = 1e-13) -> np.ndarray:
    """Solve an SPD elasticity system (3 dofs per node) by CG + GAMG (serial, COMM_SELF).

    GAMG gets the rigid-body modes of ``points`` (one row per node of the system) as near
    null space; the stopping test is on the true (unpreconditioned) residual, relative rtol.
    A sparse direct solve is not used: with this machine's reference BLAS it takes minutes at
    100k dofs, where this takes seconds.
    """
    a = sp.csr_matrix(matrix)
    if a.shape[0] != 3 * len(points):
        raise ValueError(f"points: expected {a.shape[0] // 3} nodes, got {len(points)}")
    mat = PETSc.Mat().createAIJ(size=a.shape, bsize=3,
                                csr=(a.indptr, a.indices, a.data), comm=PETSc.COMM_SELF)
    modes = rigid_body_modes(points)
    vecs = [PETSc.Vec().createWithArray(modes[:, i].copy(), comm=PETSc.COMM_SELF)
            for i in range(6)]
    nullspace = PETSc.NullSpace().create(vectors=vecs, comm=PETSc.COMM_SELF)
    mat.setNearNullSpace(nullspace)
    ksp = PETSc.KSP().create(PETSc.COMM_SELF)
    ksp.setOperators(mat)
    ksp.setType("cg")
    ksp.getPC().setType("gamg")
    ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    ksp.setTolerances(rtol=rtol, atol=0.0, max_it=5000)
    b = PETSc.Vec().createWithArray(np.ascontiguousarray(rhs, dtype=float), comm=PETSc.COMM_SELF)
    x = b.duplicate()
    ksp.solve(b, x)
    if (reason := ksp.getConvergedReason()) <= 0:
        raise RuntimeError(f"solve_elasticity: KSP did not converge (reason {reason})")
    out = x.getArray().copy()
    for obj in (ksp, mat, nullspace, b, x, *vecs):
        obj.destroy()
    return out


GLUED_DIRECT_MAX_DOFS = 30_000
"""Largest glued system solved directly by ``solve_glued`` (SuperLU with this machine's
reference BLAS takes minutes at 100k dofs, where CG + GAMG takes seconds)."""


def solve_glued(decomp, loads) -> np.ndarray:
    """Displacement (n_primal_nodes, 3) of the bodies glued at their contact interfaces: one
    untorn solve (serial), independent of the TFETI path (for checks).

    K and f of ``assemble_primal`` are summed over the copies of each mesh node (the glued
    conforming mesh) and the prescribed values imposed by symmetric elimination. Up to
    ``GLUED_DIRECT_MAX_DOFS`` unknowns a sparse direct solve (SuperLU), above that CG + GAMG
    to a relative residual of 1e-13 (the fixed rows become identity rows scaled by the mean
    diagonal, so that GAMG keeps three dofs per node). Returned on the body numbering.
    """
    k, f = _primal_system(decomp, loads)
    mesh_node = decomp.node_mesh
    mesh_points = np.zeros((int(mesh_node.max(initial=-1)) + 1, 3))
    mesh_points[mesh_node] = decomp.points
    to_mesh = (3 * mesh_node[:, None] + np.arange(3)).ravel()
    n = 3 * len(mesh_points)
    p = sp.csr_matrix((np.ones(len(to_mesh)), (np.arange(len(to_mesh)), to_mesh)),
                      shape=(len(to_mesh), n))
    kg, fg = (p.T @ k @ p).tocsr(), p.T @ f
    dofs, values = loads.dirichlet(decomp)
    fixed = np.unique(to_mesh[dofs])
    u_fixed = np.zeros(n)
    u_fixed[to_mesh[dofs]] = values
    rhs = fg - kg @ u_fixed
    if n - len(fixed) <= GLUED_DIRECT_MAX_DOFS:
        free = np.setdiff1d(np.arange(n), fixed)
        u = u_fixed.copy()
        u[free] = scipy.sparse.linalg.spsolve(kg[free][:, free].tocsc(), rhs[free])
        return u.reshape(-1, 3)[mesh_node]
    keep = np.ones(n)
    keep[fixed] = 0.0
    mask = sp.diags(keep)
    scale = float(kg.diagonal().mean())
    a = mask @ kg @ mask + sp.diags(scale * (1.0 - keep))
    rhs = keep * rhs + scale * (1.0 - keep) * u_fixed
    u = solve_elasticity(a, rhs, mesh_points)
    return u.reshape(-1, 3)[mesh_node]
