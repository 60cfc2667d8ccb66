"""Tests of orthofric.output (XDMF, JSON, paper tables) and orthofric.pictures (PNG)."""

from mpi4py import MPI

import json
from pathlib import Path

import dolfinx
import dolfinx.fem
import dolfinx.mesh
import h5py
import numpy as np
import pytest

from orthofric.io import display
from orthofric.io import tables as tables_module
from orthofric.io.display import offscreen_display
from orthofric.io.fields import (
    contact_face_functions,
    contact_face_mesh,
    field_files,
    read_grid,
    write_contact_xdmf,
    write_displacement_xdmf,
)
from orthofric.io.pictures import (
    DPI,
    FIGSIZE,
    STATUS_COLOURS,
    Picture,
    plot_contact_field,
    plot_contact_status,
    plot_friction_ellipses,
    render,
    warp_factor,
)
from orthofric.io.summary import write_summary
from orthofric.io.tables import format_comparison, paper_dir, paper_table1, paper_table2

COMM = MPI.COMM_WORLD
NX, NY = 21, 11  # level-1 contact face: 21 x 11 nodes on [0,2]x[0,1], z = 1


@pytest.fixture
def shared_tmp(tmp_path):
    """A temporary folder common to all ranks (rank 0's)."""
    return type(tmp_path)(COMM.bcast(str(tmp_path), root=0))


def face_grid(kind: str, permute: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Contact face nodes (231, 3) and quads (200, 4, counter-clockwise) or triangles (400, 3).

    With ``permute`` the contact-node numbering is shuffled, so that a field placed by the
    identity map would land on wrong nodes.
    """
    x, y = np.meshgrid(np.linspace(0.0, 2.0, NX), np.linspace(0.0, 1.0, NY), indexing="ij")
    points = np.c_[x.ravel(), y.ravel(), np.ones(NX * NY)]
    idx = np.arange(NX * NY).reshape(NX, NY)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:]
    d = d.ravel()
    cells = np.c_[a, b, c, d] if kind == "quad" else np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    if permute:
        perm = np.random.default_rng(7).permutation(len(points))  # new number of old node
        inverse = np.empty_like(perm)
        inverse[perm] = np.arange(len(perm))
        points = points[inverse]
        cells = perm[cells]
    return points, cells


def scalar_field(p: np.ndarray) -> np.ndarray:
    return 1.0 + p[:, 0] + 10.0 * p[:, 1] ** 2 + 0.5 * p[:, 2]


def vector_field(p: np.ndarray) -> np.ndarray:
    return np.c_[p[:, 1], -p[:, 0] ** 2, 3.0 * p[:, 0] * p[:, 1]]


def on_rank0(*arrays: np.ndarray) -> list[np.ndarray]:
    """The preferred convention: data on rank 0, empty arrays of the same width elsewhere."""
    if COMM.rank == 0:
        return list(arrays)
    return [np.zeros((0,) + a.shape[1:], dtype=a.dtype) for a in arrays]


# ---------------------------------------------------------------------------------------
# XDMF
# ---------------------------------------------------------------------------------------


@pytest.mark.mpi
@pytest.mark.parametrize("kind", ["quad", "triangle"])
def test_contact_functions_sit_on_their_nodes(kind):
    points, cells = face_grid(kind)
    pts, cls, s, v = on_rank0(points, cells, scalar_field(points), vector_field(points))
    mesh = contact_face_mesh(COMM, pts, cls)
    assert (mesh.topology.dim, mesh.geometry.dim) == (2, 3)
    assert mesh.topology.index_map(2).size_global == len(cells)
    assert mesh.geometry.index_map().size_global == NX * NY
    fs, fv = contact_face_functions(mesh, {"normal_stress": s, "tangential_stress": v})
    assert (fs.name, fv.name) == ("normal_stress", "tangential_stress")
    xs = fs.function_space.tabulate_dof_coordinates()
    np.testing.assert_allclose(fs.x.array, scalar_field(xs), rtol=0, atol=1e-12)
    xv = fv.function_space.tabulate_dof_coordinates()
    np.testing.assert_allclose(fv.x.array.reshape(-1, 3), vector_field(xv), rtol=0, atol=1e-12)


@pytest.mark.mpi
@pytest.mark.parametrize("kind", ["quad", "triangle"])
def test_write_contact_xdmf_reads_back(kind, shared_tmp):
    points, cells = face_grid(kind)
    fields = {
        "normal_stress": scalar_field(points),
        "tangential_stress": vector_field(points),
        "tangential_stress_norm": np.linalg.norm(vector_field(points), axis=1),
    }
    pts, cls, *values = on_rank0(points, cells, *fields.values())
    path = shared_tmp / "contact" / f"face_{kind}.xdmf"
    write_contact_xdmf(path, COMM, pts, cls, dict(zip(fields, values, strict=True)))
    COMM.barrier()
    if COMM.rank == 0:
        assert path.is_file()
        with h5py.File(path.with_suffix(".h5"), "r") as h5:
            x = h5["Mesh/contact_face/geometry"][:]
            topo = h5["Mesh/contact_face/topology"][:]
            s = h5["Function/normal_stress/0"][:].ravel()
            v = h5["Function/tangential_stress/0"][:]
            n = h5["Function/tangential_stress_norm/0"][:].ravel()
        assert x.shape == (NX * NY, 3) and topo.shape == cells.shape
        # The written node set is the input node set.
        assert np.array_equal(np.unique(x.round(12), axis=0), np.unique(points.round(12), axis=0))
        np.testing.assert_allclose(s, scalar_field(x), atol=1e-12)
        np.testing.assert_allclose(v, vector_field(x), atol=1e-12)
        np.testing.assert_allclose(n, np.linalg.norm(vector_field(x), axis=1), atol=1e-12)
        text = path.read_text()
        assert "Quadrilateral" in text if kind == "quad" else "Triangle" in text
        assert 'Name="tangential_stress" AttributeType="Vector"' in text
        # the same fields as VTK, through the reader the README names (one piece per rank,
        # the nodes they share merged): every node once, every field at its node
        grid = read_grid(path.with_suffix(".pvd"))
        assert grid.n_points == NX * NY and grid.n_cells == len(cells)
        assert set(fields) <= set(grid.point_data.keys())
        np.testing.assert_allclose(grid.point_data["normal_stress"], scalar_field(grid.points),
                                   atol=1e-12)
        np.testing.assert_allclose(grid.point_data["tangential_stress"],
                                   vector_field(grid.points), atol=1e-12)
        assert len(list(path.parent.glob(f"face_{kind}_p*_000000.vtu"))) == COMM.size
        assert {p.name for p in field_files(path)} >= {
            f"face_{kind}.xdmf", f"face_{kind}.h5", f"face_{kind}.pvd"}


@pytest.mark.mpi
def test_contact_rows_split_over_ranks():
    """Points and field rows may also be split over the ranks in rank order."""
    points, cells = face_grid("quad")
    chunks = np.array_split(np.arange(len(points)), COMM.size)[COMM.rank]
    cls = cells if COMM.rank == COMM.size - 1 else np.zeros((0, 4), dtype=np.int64)
    mesh = contact_face_mesh(COMM, points[chunks], cls)
    (f,) = contact_face_functions(mesh, {"s": scalar_field(points)[chunks]})
    xs = f.function_space.tabulate_dof_coordinates()
    np.testing.assert_allclose(f.x.array, scalar_field(xs), atol=1e-12)


@pytest.mark.mpi
def test_contact_errors_raise_on_every_rank():
    """Bad data on rank 0 only must raise everywhere (no rank left waiting); plain empty
    arrays elsewhere take the shape of rank 0's."""
    points, cells = face_grid("quad")
    pts, cls = on_rank0(points, cells[:, [0, 1, 3, 2]])
    with pytest.raises(ValueError, match="counter-clockwise"):
        contact_face_mesh(COMM, pts, cls)
    pts, cls = on_rank0(points, cells)
    mesh = contact_face_mesh(COMM, pts, [] if COMM.rank else cls)
    bad = np.zeros((len(pts), 2))
    with pytest.raises(ValueError, match="shape"):
        contact_face_functions(mesh, {"t": bad})
    (f,) = contact_face_functions(
        mesh, {"t": vector_field(points) if COMM.rank == 0 else []}
    )
    x = f.function_space.tabulate_dof_coordinates()
    np.testing.assert_allclose(f.x.array.reshape(-1, 3), vector_field(x), atol=1e-12)


def test_contact_bad_input():
    points, cells = face_grid("quad", permute=False)
    with pytest.raises(ValueError, match="points"):
        contact_face_mesh(MPI.COMM_SELF, points[:, :2], cells)
    with pytest.raises(ValueError, match="cells"):
        contact_face_mesh(MPI.COMM_SELF, points, cells[:, :2])
    with pytest.raises(ValueError, match="counter-clockwise"):
        contact_face_mesh(MPI.COMM_SELF, points, cells[:, [0, 1, 3, 2]])
    with pytest.raises(ValueError, match="beyond"):
        contact_face_mesh(MPI.COMM_SELF, points[:-1], cells)
    mesh = contact_face_mesh(MPI.COMM_SELF, points, cells)
    with pytest.raises(ValueError, match="rows"):
        contact_face_functions(mesh, {"s": np.zeros(len(points) - 1)})
    with pytest.raises(ValueError, match="shape"):
        contact_face_functions(mesh, {"s": np.zeros((len(points), 2))})
    with pytest.raises(ValueError, match="xdmf"):
        write_contact_xdmf("face.h5", MPI.COMM_SELF, points, cells, {})


@pytest.mark.mpi
@pytest.mark.parametrize("degree", [1, 2])
def test_write_displacement_xdmf(degree, shared_tmp):
    mesh = dolfinx.mesh.create_box(
        COMM, [[0.0, 0.0, 0.0], [2.0, 1.0, 1.0]], [4, 2, 2], dolfinx.mesh.CellType.hexahedron
    )
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", degree, (3,)))
    u = dolfinx.fem.Function(V, name="u")

    def exact(x):
        return np.vstack([1e-3 * x[0], -2e-3 * x[1] * x[0], 3e-3 * x[2]])

    u.interpolate(exact)
    before = u.x.array.copy()
    path = shared_tmp / f"u{degree}.xdmf"
    write_displacement_xdmf(path, u)
    COMM.barrier()
    np.testing.assert_array_equal(u.x.array, before)
    assert u.name == "u"
    if COMM.rank == 0:
        with h5py.File(path.with_suffix(".h5"), "r") as h5:
            x = h5["Mesh/mesh/geometry"][:]
            values = h5["Function/displacement/0"][:]
        assert x.shape == (5 * 3 * 3, 3)
        np.testing.assert_allclose(values, exact(x.T).T, atol=1e-15)
        grid = read_grid(path.with_suffix(".pvd"))
        assert grid.n_points == 5 * 3 * 3 and grid.n_cells == 4 * 2 * 2
        np.testing.assert_allclose(grid.point_data["displacement"], exact(grid.points.T).T,
                                   atol=1e-15)


# ---------------------------------------------------------------------------------------
# JSON summary
# ---------------------------------------------------------------------------------------


@pytest.mark.mpi
def test_write_summary(shared_tmp):
    path = shared_tmp / "out" / "summary.json"
    summary = {
        "level": np.int64(1),
        "max_u3_m": np.float32(0.5),
        "history": np.array([1.0, 0.5]),
        "active": np.array([True, False]),
        "nan": float("nan"),
        "nested": {"path": path, 3: (np.float64(2.0), None)},
    }
    write_summary(path, summary)
    COMM.barrier()
    data = json.loads(path.read_text())
    assert data == {
        "level": 1,
        "max_u3_m": 0.5,
        "history": [1.0, 0.5],
        "active": [True, False],
        "nan": None,
        "nested": {"path": str(path), "3": [2.0, None]},
    }
    COMM.barrier()
    if COMM.rank == 0:
        # A failed write keeps the old file and leaves no temporary file behind.
        with pytest.raises(TypeError, match=r"summary\['bad'\]"):
            write_summary(path, {"bad": object()})
        assert json.loads(path.read_text())["level"] == 1
        assert sorted(p.name for p in path.parent.iterdir()) == ["summary.json"]


# ---------------------------------------------------------------------------------------
# Paper tables and comparison
# ---------------------------------------------------------------------------------------


def test_paper_tables():
    t1 = paper_table1()
    assert t1[("all", "", "dual_variables")] == (2145, 24519, 90957, 225291)
    assert t1[("3", "ellipse", "hessian_multiplications")] == (121, 221, 363, 469)
    assert t1[("1", "none", "bound_active")][0] == 11
    t2 = paper_table2()
    assert sorted(t2) == ["a", "b", "c", "d"]
    assert t2["a"] == {
        "max_u1": 1.93765, "max_u2": 0.13952, "max_u3": 3.64374, "max_norm_u": 4.12538
    }


def test_paper_dir_override(tmp_path, monkeypatch):
    monkeypatch.setenv("ORTHOFRIC_PAPER_DIR", str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match="ORTHOFRIC_PAPER_DIR"):
        paper_table1()
    monkeypatch.setenv("ORTHOFRIC_PAPER_DIR", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="table2.csv"):
        paper_table2()
    (tmp_path / "table2.csv").write_text("# Table 2\n# case,max_u1,max_u3\n\na,1.5,2.5\n")
    assert paper_table2() == {"a": {"max_u1": 1.5, "max_u3": 2.5}}


def test_format_comparison():
    text = format_comparison(
        [("max u3 (mm)", 3.6412345, 3.64374), ("Hessian mults", 87, None)],
        ["quantity", "ours", "paper"],
    )
    assert text.splitlines() == [
        "quantity          ours    paper",
        "-------------  -------  -------",
        "max u3 (mm)    3.64123  3.64374",
        "Hessian mults       87        -",
    ]
    with pytest.raises(ValueError, match=r"rows\[0\]"):
        format_comparison([("a", 1)], ["quantity", "ours", "paper"])


# ---------------------------------------------------------------------------------------
# Pictures
# ---------------------------------------------------------------------------------------


def read_png(path) -> np.ndarray:
    """RGB pixels of a PNG, as floats in [0, 1]."""
    import matplotlib.image

    return matplotlib.image.imread(str(path))[..., :3]


def colour_at(img: np.ndarray, pic: Picture, x: float, y: float) -> np.ndarray:
    """Median colour of a 7 x 7 pixel patch at the face point (x, y) of a top-view picture."""
    row, col = (int(round(v)) for v in pic.pixel(x, y))
    return np.median(img[row - 3 : row + 4, col - 3 : col + 4].reshape(-1, 3), axis=0)


def ink_near(img: np.ndarray, pic: Picture, x: float, y: float, r: int = 9) -> float:
    """Fraction of not-white pixels within r pixels of the face point (x, y)."""
    row, col = (int(round(v)) for v in pic.pixel(x, y))
    patch = img[row - r : row + r + 1, col - r : col + r + 1]
    return float(np.mean(np.any(patch < 0.9, axis=2)))


def hex_rgb(colour: str) -> np.ndarray:
    return np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)]) / 255.0


SIZE = (round(FIGSIZE[1] * DPI), round(FIGSIZE[0] * DPI))


@pytest.mark.parametrize("kind", ["quad", "triangle"])
def test_plot_contact_field(kind, tmp_path):
    points, cells = face_grid(kind)
    png = tmp_path / f"field_{kind}.png"
    pic = plot_contact_field(png, points, cells, 1e6 * points[:, 0], "σ_ν, ‖σ_t‖",
                                      "x (MPa)", scale=1e-6)
    img = read_png(png)
    assert img.shape[:2] == SIZE == pic.size
    # viridis: dark purple at the low end (x = 0), yellow at the high end (x = 2).
    low, high = colour_at(img, pic, 0.1, 0.55), colour_at(img, pic, 1.9, 0.55)
    assert low[2] > low[1] and high[0] > 0.6 and high[1] > 0.6 and high[2] < 0.4
    assert np.all(colour_at(img, pic, 1.0, 1.3) > 0.99)  # white outside the face


def test_plot_contact_status(tmp_path):
    points, cells = face_grid("quad")
    x = points[:, 0]
    status = np.where(x < 0.55, 0, np.where(x < 1.25, 1, 2))
    pic = plot_contact_status(tmp_path / "s.png", points, cells, status, "status")
    img = read_png(pic.path)
    assert pic.info["counts"] == {"open": 6 * NY, "stick": 7 * NY, "slip": 8 * NY}
    for xs, colour in zip((0.25, 0.9, 1.65), STATUS_COLOURS, strict=True):
        np.testing.assert_allclose(colour_at(img, pic, xs, 0.55), hex_rgb(colour), atol=0.03)
    with pytest.raises(ValueError, match="status"):
        plot_contact_status(tmp_path / "t.png", points, cells, status + 1, "status")


def fine_face(nx: int = 61, ny: int = 31) -> np.ndarray:
    """Contact nodes of the level-3 face (61 x 31 on [0,2]x[0,1])."""
    x, y = np.meshgrid(np.linspace(0.0, 2.0, nx), np.linspace(0.0, 1.0, ny), indexing="ij")
    return np.c_[x.ravel(), y.ravel(), np.ones(nx * ny)]


def test_plot_friction_ellipses(tmp_path):
    """Level-3 face: 1 node in 3 drawn (at most 24 across), the largest ellipse semi-axis at
    0.45 of the drawn spacing; with a zoom window every node; separated nodes draw no ellipse,
    and stresses (λ/ω) rather than multipliers are drawn when weights are given."""
    points = fine_face()
    h = 2.0 / 60
    lam_n = np.where(points[:, 0] < 1.5, 1e6 * (2.0 - points[:, 0]), 0.0)
    F1, F2 = 0.5, 0.1
    lam_t = np.c_[0.5 * F1 * lam_n, np.zeros(len(points))]
    t1 = np.array([np.sqrt(0.5), -np.sqrt(0.5), 0.0])
    t2 = np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0])
    pic = plot_friction_ellipses(tmp_path / "e.png", points, lam_n, lam_t, t1, t2,
                                          F1, F2)
    assert pic.info["stride"] == 3 and pic.info["drawn"] == 21 * 11
    largest = F1 * lam_n.max()
    assert pic.info["scale_m_per_unit"] * largest == pytest.approx(0.45 * 3 * h)
    zoom = plot_friction_ellipses(
        tmp_path / "z.png", points, lam_n, lam_t, np.tile(t1, (len(points), 1)), t2,
        np.full(len(points), F1), F2, zone=(0.0, 0.6, 0.0, 0.5), weights=np.full(len(points), 2.0))
    assert zoom.info["stride"] == 1 and zoom.info["drawn"] == 19 * 16
    assert zoom.info["scale_m_per_unit"] * largest / 2.0 == pytest.approx(0.45 * h)
    circle = plot_friction_ellipses(tmp_path / "c.png", points, lam_n,
                                             lam_t * 0.3 / F1, [1, 0, 0], [0, 1, 0], 0.3, 0.3)
    for p in (pic, zoom, circle):
        img = read_png(p.path)
        assert img.shape[:2] == SIZE
        dark = np.all(img < 0.3, axis=2).mean()  # ellipse outlines, text and axes
        assert 0.002 < dark < 0.2, p.path.name
    img = read_png(circle.path)
    assert ink_near(img, circle, 1.85, 0.55) == 0.0  # separated: no ellipse
    assert ink_near(img, circle, 1.0, 0.5) > 0.02  # in contact: the ellipse and the arrow


def test_render_a_field_file(tmp_path):
    """render(): the 3D view of a .pvd, warped by a 1-2-5 factor (10 % of the diagonal), two
    bodies lifted apart; bad field names refused with the names the file has."""
    mesh = dolfinx.mesh.create_box(MPI.COMM_SELF, [[0.0, 0.0, 0.0], [2.0, 1.0, 1.0]],
                                   [4, 2, 2], dolfinx.mesh.CellType.hexahedron)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,)))
    u = dolfinx.fem.Function(V, name="u")
    u.interpolate(lambda x: np.vstack([0 * x[0], 0 * x[0], -1e-4 * x[0] ** 2]))
    write_displacement_xdmf(tmp_path / "u.xdmf", u)
    assert warp_factor(mesh.geometry.x, [[0, 0, 4e-4]]) == 500.0  # 0.1·2.449/4e-4
    pic = render(tmp_path / "u.pvd", "displacement", tmp_path / "u.png",
                          warp="displacement", scale=1e3, label="‖u‖ (mm)", title="u")
    assert pic.info["factor"] == 500.0 and pic.size == SIZE
    img = read_png(pic.path)
    assert img.shape[:2] == SIZE and np.mean(np.all(img > 0.99, axis=2)) < 0.9
    with pytest.raises(ValueError, match=r"'stress' is not a point field .*'displacement'"):
        render(tmp_path / "u.pvd", "stress", tmp_path / "x.png")
    with pytest.raises(ValueError, match="XDMF"):
        render(tmp_path / "u.xdmf", "displacement", tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_plot_bad_input(tmp_path):
    points, cells = face_grid("quad")
    m = len(points)
    png = tmp_path / "x.png"
    with pytest.raises(ValueError, match="values"):
        plot_contact_field(png, points, cells, np.zeros(m - 1), "t", "l")
    args = (png, points, np.ones(m), np.zeros((m, 2)), [1, 0, 0], [0, 1, 0])
    with pytest.raises(ValueError, match="lam_t"):
        plot_friction_ellipses(png, points, np.ones(m), np.zeros((m, 3)), *args[4:], 1, 1)
    with pytest.raises(ValueError, match="t1"):
        plot_friction_ellipses(*args[:4], np.zeros((m, 2)), args[5], 1, 1)
    with pytest.raises(ValueError, match="F1 and F2"):
        plot_friction_ellipses(*args, 0.0, 1.0)
    with pytest.raises(ValueError, match="zone"):
        plot_friction_ellipses(*args, 1.0, 1.0, zone=(1.0, 0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="no contact node"):
        plot_friction_ellipses(*args, 1.0, 1.0, zone=(5.0, 6.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="weights"):
        plot_friction_ellipses(*args, 1.0, 1.0, weights=np.zeros(m))
    assert not png.exists()


def test_no_xvfb_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setattr(display.shutil, "which", lambda name: None)
    monkeypatch.setattr(display, "_vtk_needs_x", lambda: True)
    with pytest.raises(RuntimeError, match="Xvfb"), offscreen_display():
        pass


def test_shipped_paper_tables_match_the_paper_folder(monkeypatch):
    """orthofric/data holds verbatim copies of ../shared/paper/table*.csv (when that exists)."""
    monkeypatch.delenv("ORTHOFRIC_PAPER_DIR", raising=False)
    shared = Path(tables_module.__file__).resolve().parents[3] / "shared" / "paper"
    if not shared.is_dir():
        pytest.skip("no ../shared/paper beside this checkout")
    for name in ("table1.csv", "table2.csv"):
        assert (paper_dir() / name).read_bytes() == (shared / name).read_bytes()
