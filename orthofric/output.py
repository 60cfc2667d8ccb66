"""Output of the friction studies: XDMF for ParaView and the same fields as VTK (.pvd) for
pyvista, a JSON summary, the paper's tables.

Debian's VTK (9.3) has no XDMF reader (``vtkmodules.vtkIOXdmf2`` is missing), and meshio's
XDMF reader returns only the last field of a file. So every field file is written twice: XDMF
+ HDF5 for ParaView, and VTK XML (``<stem>.pvd`` -> ``<stem>000000.pvtu`` -> one ``.vtu`` per
rank, through ``dolfinx.io.VTKFile``) that ``pyvista.read`` reads with every field and node.

Units: every field file is SI (metres, pascals). Millimetres appear only where the paper
uses them: the printed tables and the summary's displacement maxima (keys ending in ``_mm``).

Pictures (pyvista, off-screen) live in :mod:`orthofric.pictures`.
"""

from __future__ import annotations

from mpi4py import MPI

import csv
import dataclasses
import json
import logging
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

import basix.ufl
import dolfinx
import dolfinx.fem
import dolfinx.io
import dolfinx.mesh
import ufl

__all__ = [
    "CONTACT_FIELDS",
    "contact_face_mesh",
    "contact_face_functions",
    "write_contact_xdmf",
    "write_displacement_xdmf",
    "field_files",
    "write_summary",
    "paper_dir",
    "paper_table1",
    "paper_table2",
    "format_comparison",
]

logger = logging.getLogger(__name__)

#: Field names the friction studies write on the contact face (scalar unless noted).
CONTACT_FIELDS = (
    "normal_stress",
    "tangential_stress",  # vector (m, 3) in xyz
    "tangential_stress_norm",
    "scaled_tangential_stress_norm",  # ||F^{-1} lambda_t||
    "relative_tangential_displacement_norm",
    "contact_status",  # 0 open, 1 stick, 2 slip (orthofric.study.contact_status)
)

#: dolfinx orders the vertices of a quadrilateral lexicographically (tensor product);
#: the input (like VTK, gmsh and pyvista) goes round the cell counter-clockwise.
_QUAD_CCW_TO_DOLFINX = np.array([0, 1, 3, 2])


# ---------------------------------------------------------------------------------------
# Contact face mesh and fields
# ---------------------------------------------------------------------------------------


def _raise_on_all(comm: MPI.Comm, error: str | None) -> None:
    """Raise ValueError on every rank if any rank found an error (collective).

    Input checks that look at rank-local data must fail everywhere, or the other ranks would
    hang in the next collective call.
    """
    errors = [e for e in comm.allgather(error) if e]
    if errors:
        raise ValueError(errors[0])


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
    _raise_on_all(comm, _face_error(points, cells))
    n_vertices = comm.allreduce(cells.shape[1] if cells.size else 0, op=MPI.MAX)
    if n_vertices == 0:
        raise ValueError("cells: the contact face has no cells on any rank")
    if cells.size == 0:
        cells = cells.reshape(0, n_vertices)
    _raise_on_all(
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


def _gather_rows(comm: MPI.Comm, values: np.ndarray) -> np.ndarray:
    """Concatenate per-rank row blocks in rank order on every rank (collective)."""
    if comm.size == 1:
        return values
    return np.concatenate(comm.allgather(values), axis=0)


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
        _raise_on_all(comm, error)
        # Empty arrays (ranks without data) take the value shape of the others.
        bs_local = 0 if local.size == 0 else (1 if local.ndim == 1 else 3)
        bs = comm.allreduce(bs_local, op=MPI.MAX) or 1
        _raise_on_all(
            comm,
            f"fields[{name!r}]: ranks disagree on scalar vs vector"
            if bs_local not in (0, bs) else None,
        )
        values = _gather_rows(comm, local.reshape(-1, bs))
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


def _write_files(path: Path, mesh: dolfinx.mesh.Mesh,
                 functions: Sequence[dolfinx.fem.Function]) -> None:
    """XDMF (+ HDF5) and VTK (.pvd) of Functions on one mesh, at time 0 (collective)."""
    with dolfinx.io.XDMFFile(mesh.comm, str(path), "w") as xdmf:
        xdmf.write_mesh(mesh)
        for f in functions:
            xdmf.write_function(f, 0.0)
    with dolfinx.io.VTKFile(mesh.comm, str(path.with_suffix(".pvd")), "w") as vtk:
        vtk.write_function(list(functions), 0.0)
    logger.info("wrote %s and %s (%d fields)", path, path.with_suffix(".pvd").name,
                len(functions))


def write_contact_xdmf(
    path: str | os.PathLike,
    comm: MPI.Comm,
    points: npt.ArrayLike,
    cells: npt.ArrayLike,
    fields: Mapping[str, npt.ArrayLike],
) -> None:
    """Write the contact face and its nodal fields to XDMF (+ HDF5) for ParaView and to VTK
    (``<stem>.pvd``, see the module docstring) for pyvista (collective).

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
    _write_files(path, mesh, contact_face_functions(mesh, fields))


def write_displacement_xdmf(
    path: str | os.PathLike, u: dolfinx.fem.Function, name: str = "displacement"
) -> None:
    """Write a displacement Function and its mesh to XDMF and VTK (``<stem>.pvd``)
    (collective over ``u``'s mesh).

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
    mesh = u.function_space.mesh
    if len(u.ufl_shape) != 1:
        raise ValueError(f"u must be vector-valued, got value shape {u.ufl_shape}")
    comm = mesh.comm
    if comm.rank == 0:
        path.parent.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    degree = mesh.geometry.cmap.degree
    element = u.function_space.ufl_element()
    if element.basix_element.discontinuous or element.embedded_superdegree != degree:
        V = dolfinx.fem.functionspace(mesh, ("Lagrange", degree, u.ufl_shape))
        out = dolfinx.fem.Function(V, name=name)
        out.interpolate(u)
    else:
        out = dolfinx.fem.Function(u.function_space, name=name)
        out.x.array[:] = u.x.array
    _write_files(path, mesh, [out])


# ---------------------------------------------------------------------------------------
# JSON summary
# ---------------------------------------------------------------------------------------


def _to_json(obj: Any, where: str = "summary") -> Any:
    """Convert numpy scalars/arrays, dataclasses and paths to JSON types; NaN/inf -> None."""
    if isinstance(obj, Mapping):
        return {str(k): _to_json(v, f"{where}[{k!r}]") for k, v in obj.items()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return _to_json(dataclasses.asdict(obj), where)
    if isinstance(obj, np.ndarray):
        return _to_json(obj.tolist(), where)
    if isinstance(obj, np.generic):
        return _to_json(obj.item(), where)
    if isinstance(obj, (list, tuple)):
        return [_to_json(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (str, bool, int)):
        return obj
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"{where}: cannot write {type(obj).__name__} to JSON")


def write_summary(
    path: str | os.PathLike, summary: Mapping[str, Any], comm: MPI.Comm = MPI.COMM_WORLD
) -> None:
    """Write a study's machine-readable summary as JSON, on rank 0 of ``comm`` only.

    Not collective (no communication), so it may also be called inside ``if rank == 0``.
    The file appears atomically: it is written to a temporary file in the same folder and
    renamed, so a failed run never leaves a half-written summary. numpy scalars and arrays,
    dataclasses (e.g. solver result records) and paths are converted; non-finite floats
    become ``null``.

    Raises:
        TypeError: if a value cannot be represented in JSON (named by its key path).
    """
    if comm.rank != 0:
        return
    path = Path(path)
    text = json.dumps(_to_json(summary), indent=2, allow_nan=False) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    logger.info("wrote %s", path)


# ---------------------------------------------------------------------------------------
# The paper's tables
# ---------------------------------------------------------------------------------------


def paper_dir() -> Path:
    """Folder of the paper's tables: $ORTHOFRIC_PAPER_DIR if set, else the copy shipped in
    ``orthofric/data`` (table1.csv and table2.csv: the paper's Tables 1 and 2, verbatim).

    Raises:
        FileNotFoundError: if $ORTHOFRIC_PAPER_DIR names a folder that does not exist.
    """
    env = os.environ.get("ORTHOFRIC_PAPER_DIR")
    folder = Path(env) if env else Path(__file__).resolve().parent / "data"
    if not folder.is_dir():
        raise FileNotFoundError(
            f"paper data folder {folder} (ORTHOFRIC_PAPER_DIR) not found; set "
            "ORTHOFRIC_PAPER_DIR to the folder holding table1.csv and table2.csv"
        )
    return folder


def _read_csv(name: str, first_column: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows of a paper CSV file.

    The header is the comment line ``# <first_column>,...``; other comment (#) and blank
    lines are skipped.
    """
    path = paper_dir() / name
    if not path.is_file():
        raise FileNotFoundError(f"paper table {path} not found")
    header: list[str] = []
    data = []
    with path.open(newline="", encoding="utf-8") as f:
        for ln in f:
            text = ln.strip()
            if text.startswith("#"):
                cols = [c.strip() for c in text.lstrip("#").split(",")]
                if cols[0] == first_column:
                    header = cols
            elif text:
                data.append(text)
    if not header:
        raise ValueError(f"{path}: no header comment '# {first_column},...'")
    rows = [[c.strip() for c in row] for row in csv.reader(data)]
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"{path}: row {row} does not match header {header}")
    return header, rows


def _number(text: str) -> int | float:
    """Parse a table entry as int when it is one, else float."""
    try:
        return int(text)
    except ValueError:
        return float(text)


def paper_table1() -> dict[tuple[str, str, str], tuple[int | float, ...]]:
    """Table 1 of the paper: (example, constraints, quantity) -> values at levels 1..4.

    ``example`` is "all" or "1".."4", ``constraints`` "" (for "all"), "none", "circle" or
    "ellipse"; e.g. ``paper_table1()[("3", "ellipse", "hessian_multiplications")][0]`` is
    the count at level 1.
    """
    _, rows = _read_csv("table1.csv", "example")
    return {(r[0], r[1], r[2]): tuple(_number(v) for v in r[3:]) for r in rows}


def paper_table2() -> dict[str, dict[str, float]]:
    """Table 2 of the paper: friction case "a".."d" -> {"max_u1", "max_u2", "max_u3",
    "max_norm_u"}, maxima of the displacement in millimetres."""
    header, rows = _read_csv("table2.csv", "case")
    return {r[0]: {k: float(v) for k, v in zip(header[1:], r[1:], strict=True)} for r in rows}


def _cell(value: Any) -> str:
    """Text of one table entry: integers plain, floats to 6 significant digits, None as '-'."""
    if value is None:
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}" if math.isfinite(value) else str(float(value))
    return str(value)


def format_comparison(rows: Sequence[Sequence[Any]], headers: Sequence[str]) -> str:
    """Format rows of (label, ours, paper, ...) as an aligned text table.

    The first column is left-aligned, the others right-aligned; floats get 6 significant
    digits and None prints as "-". Returns the table (header, rule, rows) without a final
    newline.

    Raises:
        ValueError: if a row's length differs from ``headers``.
    """
    if not headers:
        raise ValueError("headers must not be empty")
    text = [[str(h) for h in headers]]
    for i, row in enumerate(rows):
        if len(row) != len(headers):
            raise ValueError(f"rows[{i}] has {len(row)} entries, headers has {len(headers)}")
        text.append([_cell(v) for v in row])
    widths = [max(len(r[j]) for r in text) for j in range(len(headers))]

    def line(r: list[str]) -> str:
        cells = [r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:])]
        return "  ".join(cells).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(text[0]), rule] + [line(r) for r in text[1:]])
