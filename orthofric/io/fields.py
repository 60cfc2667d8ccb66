"""Field files: XDMF for ParaView and the same fields as VTK (.pvd) for pyvista, and the
reader of the latter (``read_grid``).

Debian's VTK (9.3) has no XDMF reader (``vtkmodules.vtkIOXdmf2`` is missing), and meshio's
XDMF reader returns only the last field of a file. So every field file is written twice: XDMF
+ HDF5 for ParaView, and VTK XML (``<stem>.pvd`` -> ``<stem>000000.pvtu`` -> one ``.vtu`` per
rank, through ``dolfinx.io.VTKFile``) that ``pyvista.read`` reads with every field and node.

Units: every field file is SI (metres, pascals).
"""

from __future__ import annotations

from mpi4py import MPI

import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import basix.ufl
import dolfinx
import dolfinx.fem
import dolfinx.io
import dolfinx.mesh
import numpy as np
import numpy.typing as npt
import ufl

from orthofric._mpi import gather_rows, raise_on_all

if TYPE_CHECKING:
    import pyvista


logger = logging.getLogger(__name__)


#: Field names the friction studies write on the contact face (scalar unless noted).
CONTACT_FIELDS = (
    "normal_stress",
    "tangential_stress",  # vector (m, 3) in xyz
    "tangential_stress_norm",
    "scaled_tangential_stress_norm",  # ||F^{-1} lambda_t||
    "relative_tangential_displacement_norm",
    "contact_status",  # 0 open, 1 stick, 2 slip (orthofric.post.contact_status)
)


#: dolfinx orders the vertices of a quadrilateral lexicographically (tensor product);
#: the input (like VTK, gmsh and pyvista) goes round the cell counter-clockwise.
_QUAD_CCW_TO_DOLFINX = np.array([0, 1, 3, 2])



def _face_error(points: np.ndarray, cells: np.ndarray) -> str | None:
    """What is wrong with rank-local contact-face points (m, 3) and cells (n, 3|4), if anything.

    Quads must go round the cell: consecutive corner normals all agree, which fails for the
    tensor-product order dolfinx uses internally. Checked where this rank holds the points.
    """
    if points.ndim != 2 or points.shape[1] != 3:
        return f"points must have shape (m, 3), got {points.shape}"
    if cells.size == 0:
        return None
    if cells.ndim != 2 or cells.shape[1] not in (3, 4):
        return f"cells must have shape (n_cells, 3) or (n_cells, 4), got {cells.shape}"
    if cells.min() < 0:
        return "cells must hold non-negative contact-node indices"
    if cells.shape[1] == 4 and cells.max() < len(points):
        p = points[cells]  # (n, 4, 3)
        edges = np.roll(p, -1, axis=1) - p
        normals = np.cross(edges, np.roll(edges, -1, axis=1))  # (n, 4, 3)
        if np.any(np.einsum("nki,ni->nk", normals, normals.sum(axis=1)) <= 0.0):
            return (
                "cells: quadrilaterals must list their vertices round the cell "
                "(counter-clockwise, as VTK/gmsh do), not in tensor-product order"
            )
    return None


def contact_face_mesh(
    comm: MPI.Comm, points: npt.ArrayLike, cells: npt.ArrayLike
) -> dolfinx.mesh.Mesh:
    """Create the contact face as a dolfinx manifold mesh (tdim 2, gdim 3, degree 1).

    Collective. ``points`` are the contact nodes in contact-node numbering, split over the ranks
    in rank order (preferred: all on rank 0, empty ``(0, 3)`` arrays elsewhere); ``cells`` index
    them globally and may sit on any rank (preferred: rank 0, ``(0, 4)`` or ``(0, 3)``
    elsewhere). Quadrilaterals list their vertices counter-clockwise (VTK/gmsh order).
    dolfinx redistributes and renumbers the nodes; ``mesh.geometry.input_global_indices`` maps
    them back to contact-node numbers.

    Raises:
        ValueError: on badly shaped or inconsistent ``points``/``cells``.
    """
    points = np.asarray(points, dtype=np.float64)
    cells = np.asarray(cells, dtype=np.int64)
    if points.size == 0:
        points = points.reshape(0, 3)
    if cells.size == 0:
        cells = cells.reshape(0, cells.shape[-1] if cells.ndim == 2 else 0)
    raise_on_all(comm, _face_error(points, cells))
    n_vertices = comm.allreduce(cells.shape[1] if cells.size else 0, op=MPI.MAX)
    if n_vertices == 0:
        raise ValueError("cells: the contact face has no cells on any rank")
    if cells.size == 0:
        cells = cells.reshape(0, n_vertices)
    raise_on_all(
        comm,
        "cells: all ranks must pass the same cell type (3 or 4 vertices)"
        if cells.shape[1] != n_vertices else None,
    )
    m = comm.allreduce(len(points), op=MPI.SUM)
    if comm.allreduce(int(cells.max()) if cells.size else -1, op=MPI.MAX) >= m:
        raise ValueError(f"cells refer to contact nodes beyond the {m} given points")
    cell_type = "quadrilateral" if n_vertices == 4 else "triangle"
    if n_vertices == 4:
        cells = cells[:, _QUAD_CCW_TO_DOLFINX]
    domain = ufl.Mesh(basix.ufl.element("Lagrange", cell_type, 1, shape=(3,)))
    mesh = dolfinx.mesh.create_mesh(comm, cells, points, domain)
    mesh.name = "contact_face"
    return mesh



def contact_face_functions(
    mesh: dolfinx.mesh.Mesh, fields: Mapping[str, npt.ArrayLike]
) -> list[dolfinx.fem.Function]:
    """Turn nodal contact-face arrays into P1 Functions on ``mesh`` (collective).

    Args:
        mesh: Mesh from :func:`contact_face_mesh`.
        fields: name -> nodal values in contact-node numbering, shape (m,) (scalar) or (m, 3)
            (vector in xyz), rows split over the ranks like the points (preferred: all on
            rank 0, empty arrays elsewhere). The rows are gathered on every rank, which is
            cheap for a contact face (thousands of nodes).

    Returns:
        One named Function per field, in the order of ``fields``.

    Raises:
        ValueError: if a field has the wrong shape or length.
    """
    comm = mesh.comm
    m = mesh.geometry.index_map().size_global
    geom_to_input = mesh.geometry.input_global_indices
    geom_dofmap = mesh.geometry.dofmap
    spaces: dict[int, dolfinx.fem.FunctionSpace] = {}
    functions = []
    for name, local in fields.items():
        local = np.asarray(local, dtype=dolfinx.default_scalar_type)
        error = None
        if local.size and (local.ndim not in (1, 2) or (local.ndim == 2 and local.shape[1] != 3)):
            error = f"fields[{name!r}] must have shape (m,) or (m, 3), got {local.shape}"
        raise_on_all(comm, error)
        # Empty arrays (ranks without data) take the value shape of the others.
        bs_local = 0 if local.size == 0 else (1 if local.ndim == 1 else 3)
        bs = comm.allreduce(bs_local, op=MPI.MAX) or 1
        raise_on_all(
            comm,
            f"fields[{name!r}]: ranks disagree on scalar vs vector"
            if bs_local not in (0, bs) else None,
        )
        values = gather_rows(comm, local.reshape(-1, bs))
        if len(values) != m:
            raise ValueError(f"fields[{name!r}] has {len(values)} rows, the face has {m} nodes")
        if bs not in spaces:
            shape = () if bs == 1 else (3,)
            spaces[bs] = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, shape))
        V = spaces[bs]
        f = dolfinx.fem.Function(V, name=name)
        # P1 on a P1 geometry: the i-th dof of a cell sits on its i-th geometry node.
        dofs = V.dofmap.list
        f.x.array.reshape(-1, bs)[dofs.ravel()] = values[geom_to_input[geom_dofmap.ravel()]]
        functions.append(f)
    return functions


def field_files(path: str | os.PathLike) -> list[Path]:
    """The files the writers below make for ``path`` (``<stem>.xdmf``) that exist now: the
    XDMF, its HDF5 and the VTK set (.pvd, .pvtu, .vtu), e.g. to remove stale ones."""
    path = Path(path)
    stem = path.with_suffix("")
    found = [p for p in (path, stem.with_suffix(".h5"), stem.with_suffix(".pvd")) if p.exists()]
    return found + sorted(path.parent.glob(f"{stem.name}[0-9]*.pvtu")) + sorted(
        path.parent.glob(f"{stem.name}_p[0-9]*_[0-9]*.vtu"))


Series = Sequence[tuple[float, Sequence[dolfinx.fem.Function]]]
"""Time steps of a field file: (time, the Functions at that time), all on one mesh."""


def _write_files(path: Path, mesh: dolfinx.mesh.Mesh, series: Series) -> None:
    """XDMF (+ HDF5) and VTK (.pvd) of Functions on one mesh, one time step per entry of
    ``series`` (collective)."""
    with dolfinx.io.XDMFFile(mesh.comm, str(path), "w") as xdmf:
        xdmf.write_mesh(mesh)
        for t, functions in series:
            for f in functions:
                xdmf.write_function(f, t)
    with dolfinx.io.VTKFile(mesh.comm, str(path.with_suffix(".pvd")), "w") as vtk:
        for t, functions in series:
            vtk.write_function(list(functions), t)
    logger.info("wrote %s and %s (%d fields, %d time steps)", path,
                path.with_suffix(".pvd").name, len(series[0][1]) if series else 0, len(series))


def vtk_step_file(path: str | os.PathLike, step: int) -> Path:
    """The VTK file of time step ``step`` (0, 1, ...) of a field file written here
    (``<stem>NNNNNN.pvtu`` beside ``<stem>.xdmf``), e.g. to draw the last step."""
    path = Path(path)
    return path.parent / f"{path.stem}{step:06d}.pvtu"


def write_contact_xdmf(
    path: str | os.PathLike,
    comm: MPI.Comm,
    points: npt.ArrayLike,
    cells: npt.ArrayLike,
    fields: Mapping[str, npt.ArrayLike] | Sequence[tuple[float, Mapping[str, npt.ArrayLike]]],
) -> None:
    """Write the contact face and its nodal fields to XDMF (+ HDF5) for ParaView and to VTK
    (``<stem>.pvd``, see the module docstring) for pyvista (collective); ``fields`` at time
    0, or a list of (time, fields) (one time step each, a load history).

    Data convention: as :func:`contact_face_mesh` and :func:`contact_face_functions`; all data
    on rank 0 and empty arrays on the other ranks is the preferred way. Field names used by the
    studies are listed in :data:`CONTACT_FIELDS`; values are in SI units (Pa, m).

    Args:
        path: Output ``.xdmf`` file (its ``.h5`` is written beside it).
        comm: Communicator of the ranks that call this.
        points: Contact nodes (m, 3) in metres.
        cells: Contact-face cells (n, 4) quads (counter-clockwise) or (n, 3) triangles.
        fields: name -> (m,) scalar or (m, 3) vector nodal values.
    """
    path = Path(path)
    if path.suffix != ".xdmf":
        raise ValueError(f"path must end in .xdmf, got {str(path)!r}")
    if comm.rank == 0:
        path.parent.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    mesh = contact_face_mesh(comm, points, cells)
    series = [(0.0, fields)] if isinstance(fields, Mapping) else fields
    _write_files(path, mesh, [(t, contact_face_functions(mesh, f)) for t, f in series])


def write_displacement_xdmf(
    path: str | os.PathLike,
    u: dolfinx.fem.Function | Sequence[tuple[float, dolfinx.fem.Function]],
    name: str = "displacement",
) -> None:
    """Write a displacement Function and its mesh to XDMF and VTK (``<stem>.pvd``)
    (collective over ``u``'s mesh); ``u`` at time 0, or a list of (time, u) on one mesh (one
    time step each, a load history).

    Values are written as given: the solver works in SI units, so the file holds metres
    (ParaView's "Warp By Vector" then needs a scale factor to make deformation visible).
    A Function whose degree differs from the mesh geometry is interpolated onto a vector
    Lagrange space of the geometry's degree first, as XDMF requires. ``u`` is not modified.

    Args:
        path: Output ``.xdmf`` file.
        u: Vector-valued Function on the (two-body) mesh.
        name: Name of the function in the file.
    """
    path = Path(path)
    if path.suffix != ".xdmf":
        raise ValueError(f"path must end in .xdmf, got {str(path)!r}")
    series = [(0.0, u)] if isinstance(u, dolfinx.fem.Function) else list(u)
    mesh = series[0][1].function_space.mesh
    comm = mesh.comm
    if comm.rank == 0:
        path.parent.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    degree = mesh.geometry.cmap.degree
    outs, V = [], None
    for t, ut in series:
        if len(ut.ufl_shape) != 1:
            raise ValueError(f"u must be vector-valued, got value shape {ut.ufl_shape}")
        if ut.function_space.mesh is not mesh:
            raise ValueError("u: the time steps must be on one mesh")
        element = ut.function_space.ufl_element()
        if element.basix_element.discontinuous or element.embedded_superdegree != degree:
            V = V or dolfinx.fem.functionspace(mesh, ("Lagrange", degree, ut.ufl_shape))
            out = dolfinx.fem.Function(V, name=name)
            out.interpolate(ut)
        else:
            out = dolfinx.fem.Function(ut.function_space, name=name)
            out.x.array[:] = ut.x.array
        outs.append((t, [out]))
    _write_files(path, mesh, outs)


def read_grid(path: str | os.PathLike) -> pyvista.DataSet:
    """A field file written by :mod:`orthofric.io.fields` (.pvd, .pvtu or .vtu) as one pyvista
    grid with all its point fields and one copy of every node (``pyvista.read``; a .pvd's
    blocks are merged, so are the nodes that the pieces of a parallel run share).

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        ValueError: if pyvista cannot read it (e.g. an .xdmf: Debian's VTK has no XDMF reader).
    """
    pv = _pyvista()
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"path: {path} does not exist")
    if path.suffix not in (".pvd", ".pvtu", ".vtu"):
        raise ValueError(f"path: expected a .pvd, .pvtu or .vtu file (Debian's VTK reads no "
                         f"XDMF), got {str(path)!r}")
    data = pv.read(path)
    if isinstance(data, pv.MultiBlock):
        blocks = [b for b in data if b is not None]
        if not blocks:
            raise ValueError(f"path: {path} holds no data")
        data = blocks[0] if len(blocks) == 1 else data.combine()
    return _tidy(data)


# VTK Lagrange cell type -> (linear type, corner count): dolfinx writes degree-1 cells as
# Lagrange cells, whose corner order is that of the linear cell; VTK draws them tessellated
# (diagonals on every face), the linear cells as they are.
_LINEAR = {69: (5, 3), 70: (9, 4), 71: (10, 4), 72: (12, 8)}


_GHOST = "vtkGhostType"


def _tidy(grid: pyvista.DataSet) -> pyvista.DataSet:
    """One copy of every node and linear cells: the pieces of a file written on several ranks
    repeat the nodes they share, marked as ghosts (``vtkGhostType`` 1) and numbered by
    ``vtkOriginalPointIds``; those are merged into their owner, and a cell held by several
    pieces is kept once. Degree-1 Lagrange cells become linear cells. Point and cell fields
    are kept (without the ghost markers)."""
    pv = _pyvista()
    if not isinstance(grid, pv.UnstructuredGrid) or grid.n_cells == 0:
        return grid
    types = np.unique(grid.celltypes)
    conn = grid.cells.reshape(grid.n_cells, -1) if len(types) == 1 else None
    if conn is None:
        return grid  # mixed cell types: as read
    cell_type, corners = int(types[0]), conn.shape[1] - 1
    if cell_type in _LINEAR and _LINEAR[cell_type][1] == corners:
        cell_type = _LINEAR[cell_type][0]
    keep = np.arange(grid.n_points)
    new_index = keep
    if _GHOST in grid.point_data and np.any(grid.point_data[_GHOST]):
        ids = np.asarray(grid.point_data["vtkOriginalPointIds"], dtype=np.int64)
        keep = np.flatnonzero(grid.point_data[_GHOST] == 0)
        owner = np.full(ids.max() + 1, -1, dtype=np.int64)
        owner[ids[keep]] = np.arange(len(keep))
        new_index = owner[ids]
        if np.any(new_index < 0):
            return grid  # a ghost without its owner: leave the file as read
    cells = new_index[conn[:, 1:]]
    # a cell that several pieces hold (ghost cells) once
    _, first = np.unique(np.sort(cells, axis=1), axis=0, return_index=True)
    first = np.sort(first)
    out = pv.UnstructuredGrid({cell_type: cells[first]}, grid.points[keep])
    for name in grid.point_data.keys():
        if name != _GHOST:
            out.point_data[name] = np.asarray(grid.point_data[name])[keep]
    for name in grid.cell_data.keys():
        if name != _GHOST:
            out.cell_data[name] = np.asarray(grid.cell_data[name])[first]
    return out

def _pyvista() -> Any:
    """Import pyvista, or raise RuntimeError explaining that pictures need it."""
    try:
        import pyvista
    except ImportError as err:
        raise RuntimeError(
            f"pictures need pyvista (Debian package python3-pyvista): {err}"
        ) from err
    return pyvista

