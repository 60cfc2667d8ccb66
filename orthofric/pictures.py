"""Pictures of the contact face with pyvista, rendered off-screen (PNG).

Rendering needs OpenGL. Debian's VTK 9.3 renders only through X (``vtkXOpenGLRenderWindow``;
no EGL or OSMesa build), and aborts the whole process when it finds no X server. So every
picture is drawn inside :func:`offscreen_display`: it uses ``$DISPLAY`` when set; otherwise it
starts a private ``Xvfb`` (Debian package ``xvfb``) on a display number the server picks itself
(``-displayfd``, no race with other users), points ``$DISPLAY`` at it for the duration of the
rendering and stops it afterwards. ``Xvfb`` is started under ``setpriv --pdeathsig`` when
available, so it dies with the process even if this is killed. Wrap several pictures in one
``with offscreen_display():`` to share one server. There is no fallback renderer: when pyvista
cannot render, a RuntimeError says why.

The plotting functions are not collective: call them on one rank (rank 0) with all the data.
Coordinates are in metres.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    import pyvista

__all__ = ["offscreen_display", "plot_contact_field", "plot_friction_ellipses"]

logger = logging.getLogger(__name__)

_WINDOW_SIZE = (1400, 800)
_XVFB_START_TIMEOUT = 20.0  # seconds
_ELLIPSE_SEGMENTS = 48
_FILL = 0.45  # largest ellipse semi-axis / arrow length, as a fraction of the node spacing

_display_depth = 0  # nesting depth of offscreen_display()


def _pyvista() -> Any:
    """Import pyvista, or raise RuntimeError explaining that pictures need it."""
    try:
        import pyvista
    except ImportError as err:
        raise RuntimeError(
            f"pictures need pyvista (Debian package python3-pyvista): {err}"
        ) from err
    return pyvista


def _vtk_needs_x() -> bool:
    """Whether this VTK renders through X (True for Debian's build)."""
    from vtkmodules.vtkRenderingCore import vtkRenderWindow

    import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL window class)

    return vtkRenderWindow().GetClassName() == "vtkXOpenGLRenderWindow"


def _start_xvfb() -> tuple[subprocess.Popen, str]:
    """Start Xvfb on a free display number; return the process and ``":<n>"``."""
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        raise RuntimeError(
            "cannot render pictures: DISPLAY is not set and Xvfb is not installed "
            "(Debian package xvfb; VTK here renders only through an X server)"
        )
    read_fd, write_fd = os.pipe()
    cmd = [xvfb, "-displayfd", str(write_fd), "-screen", "0", "1920x1200x24", "-nolisten", "tcp"]
    setpriv = shutil.which("setpriv")
    if setpriv is not None:
        cmd = [setpriv, "--pdeathsig", "TERM", *cmd]
    try:
        proc = subprocess.Popen(
            cmd, pass_fds=(write_fd,), stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )
    finally:
        os.close(write_fd)
    number = b""
    try:
        while not number.endswith(b"\n"):
            ready, _, _ = select.select([read_fd], [], [], _XVFB_START_TIMEOUT)
            chunk = os.read(read_fd, 32) if ready else b""
            if not chunk:
                break
            number += chunk
    finally:
        os.close(read_fd)
    if not number.strip().isdigit():
        _stop_xvfb(proc)
        err = proc.stderr.read().decode(errors="replace")[-2000:] if proc.stderr else ""
        raise RuntimeError(f"cannot render pictures: Xvfb did not start ({' '.join(cmd)}): {err}")
    display = ":" + number.decode().strip()
    logger.debug("started Xvfb pid %d on display %s", proc.pid, display)
    return proc, display


def _stop_xvfb(proc: subprocess.Popen) -> None:
    """Terminate an Xvfb started by :func:`_start_xvfb` and reap it."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stderr is not None:
        proc.stderr.close()


@contextlib.contextmanager
def offscreen_display() -> Iterator[None]:
    """Make VTK able to render off-screen for the duration of the block.

    Uses ``$DISPLAY`` when set; else, if VTK renders through X, starts a private Xvfb and sets
    ``$DISPLAY`` to it, restoring the environment and stopping the server on exit. Nested
    blocks share the outer one's display.

    Raises:
        RuntimeError: if no display is available and Xvfb cannot be started.
    """
    global _display_depth
    if _display_depth > 0 or os.environ.get("DISPLAY") or not _vtk_needs_x():
        _display_depth += 1
        try:
            yield
        finally:
            _display_depth -= 1
        return
    proc, display = _start_xvfb()
    os.environ["DISPLAY"] = display
    _display_depth += 1
    try:
        yield
    finally:
        _display_depth -= 1
        os.environ.pop("DISPLAY", None)
        _stop_xvfb(proc)


# ---------------------------------------------------------------------------------------
# Input checks
# ---------------------------------------------------------------------------------------


def _as_points(points: npt.ArrayLike) -> np.ndarray:
    """Points as a float (m, 3) array with m >= 1."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"points must have shape (m, 3) with m >= 1, got {points.shape}")
    return points


def _per_node(name: str, value: npt.ArrayLike, m: int, shape: tuple[int, ...] = ()) -> np.ndarray:
    """Broadcast a per-node quantity (a constant of ``shape`` or an (m, *shape) array)."""
    value = np.asarray(value, dtype=np.float64)
    if value.shape == shape:
        return np.broadcast_to(value, (m, *shape))
    if value.shape != (m, *shape):
        want = f"{shape} or {(m, *shape)}" if shape else f"a scalar or ({m},)"
        raise ValueError(f"{name} must have shape {want}, got {value.shape}")
    return value


def _node_spacing(points: np.ndarray) -> float:
    """Typical distance between neighbouring nodes (median nearest-neighbour distance)."""
    if len(points) < 2:
        return 1.0
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(points).query(points, k=2)
    nearest = dist[:, 1][dist[:, 1] > 0.0]
    return float(np.median(nearest)) if nearest.size else 1.0


def _face_polydata(points: np.ndarray, cells: npt.ArrayLike) -> pyvista.PolyData:
    """PolyData of the contact face from (n, 3|4) cells (quads counter-clockwise)."""
    pv = _pyvista()
    cells = np.asarray(cells, dtype=np.int64)
    if cells.ndim != 2 or cells.shape[1] not in (3, 4) or len(cells) == 0:
        raise ValueError(f"cells must have shape (n_cells, 3) or (n_cells, 4), got {cells.shape}")
    if cells.min() < 0 or cells.max() >= len(points):
        raise ValueError(f"cells must index the {len(points)} points")
    faces = np.hstack([np.full((len(cells), 1), cells.shape[1]), cells]).ravel()
    return pv.PolyData(points, faces=faces)


# ---------------------------------------------------------------------------------------
# Plotting
# ---------------------------------------------------------------------------------------


def _new_plotter(title: str) -> pyvista.Plotter:
    """An off-screen plotter with a white background and a title."""
    pv = _pyvista()
    plotter = pv.Plotter(off_screen=True, window_size=_WINDOW_SIZE)
    plotter.set_background("white")
    if title:
        plotter.add_title(title, font_size=14, color="black")
    return plotter


def _finish_top_view(
    plotter: pyvista.Plotter, bounds: tuple[float, ...], png: str | os.PathLike
) -> None:
    """Axes in metres over ``bounds``, parallel view from above fitted to them, save ``png``
    and close the plotter."""
    axes = plotter.show_bounds(
        bounds=bounds, xtitle="x (m)", ytitle="y (m)", ztitle="", show_zaxis=False,
        show_zlabels=False, color="black", location="outer", ticks="outside", fmt="%.2f",
    )
    # Screen-aligned text: seen from above, the 3D x title of the cube axes is edge-on.
    axes.SetUse2DMode(True)
    for i in range(3):
        axes.GetTitleTextProperty(i).SetFontSize(20)
        axes.GetLabelTextProperty(i).SetFontSize(16)
    axes.SetTitleOffset((0.0, 30.0))
    axes.SetLabelOffset(12.0)
    for bar in plotter.scalar_bars.values():
        bar.SetTextPositionToPrecedeScalarBar()  # labels under the bar, title above
    plotter.enable_parallel_projection()
    plotter.view_xy(bounds=bounds)
    # Place the data between 27 % and 87 % of the window height (above: the title; below: the
    # axis labels and the colour bar) and within 80 % of its width; reset_camera would fit
    # the bounding sphere and leave the picture small.
    width, height = _WINDOW_SIZE
    cx, cy = (bounds[0] + bounds[1]) / 2, (bounds[2] + bounds[3]) / 2
    half_x, half_y = (bounds[1] - bounds[0]) / 2, (bounds[3] - bounds[2]) / 2
    scale = max(half_y / 0.60, half_x * height / width / 0.80)
    focal = np.array([cx, cy - 0.14 * scale, bounds[4]])
    distance = np.linalg.norm(np.subtract(plotter.camera.position, plotter.camera.focal_point))
    plotter.camera.focal_point = focal
    plotter.camera.position = focal + [0.0, 0.0, distance]
    plotter.camera.up = (0.0, 1.0, 0.0)
    plotter.camera.parallel_scale = scale
    plotter.reset_camera_clipping_range()
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    try:
        plotter.screenshot(str(png))
    finally:
        plotter.close()
    if not png.is_file():
        raise RuntimeError(f"pyvista did not write {png}")
    logger.info("wrote %s", png)


def _scalar_bar(label: str) -> dict[str, Any]:
    """Horizontal colour bar under the picture."""
    return {
        "title": label, "color": "black", "vertical": False, "position_x": 0.25,
        "position_y": 0.03, "width": 0.5, "height": 0.1, "title_font_size": 16,
        "label_font_size": 14, "fmt": "%.3g",
    }


def plot_contact_field(
    png: str | os.PathLike,
    points: npt.ArrayLike,
    cells: npt.ArrayLike,
    values: npt.ArrayLike,
    title: str,
    label: str,
) -> None:
    """Picture of a nodal scalar over the contact face, seen from above, with a colour bar.

    Not collective (call on one rank with all the data).

    Args:
        png: Output PNG file.
        points: Contact nodes (m, 3) in metres.
        cells: Face cells (n, 4) quads (counter-clockwise) or (n, 3) triangles.
        values: Nodal values (m,), e.g. the normal stress in Pa.
        title: Title above the picture.
        label: Colour-bar title (quantity and unit).

    Raises:
        ValueError: on badly shaped input.
        RuntimeError: if pyvista cannot render.
    """
    points = _as_points(points)
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (len(points),):
        raise ValueError(f"values must have shape ({len(points)},), got {values.shape}")
    face = _face_polydata(points, cells)
    face.point_data[label] = values
    with offscreen_display():
        plotter = _new_plotter(title)
        plotter.add_mesh(
            face, scalars=label, cmap="viridis", show_edges=True, edge_color="#606060",
            line_width=0.5, lighting=False, scalar_bar_args=_scalar_bar(label),
        )
        _finish_top_view(plotter, face.bounds, png)


def _ellipse_lines(
    centres: np.ndarray, axis1: np.ndarray, axis2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closed polylines c + cos(θ) a1 + sin(θ) a2; returns points and a VTK lines array."""
    theta = np.linspace(0.0, 2.0 * np.pi, _ELLIPSE_SEGMENTS, endpoint=False)
    pts = (
        centres[:, None, :]
        + np.cos(theta)[None, :, None] * axis1[:, None, :]
        + np.sin(theta)[None, :, None] * axis2[:, None, :]
    ).reshape(-1, 3)
    n = len(centres)
    ring = np.arange(_ELLIPSE_SEGMENTS + 1) % _ELLIPSE_SEGMENTS
    ids = np.arange(n)[:, None] * _ELLIPSE_SEGMENTS + ring[None, :]
    lines = np.hstack([np.full((n, 1), _ELLIPSE_SEGMENTS + 1), ids]).ravel()
    return pts, lines


def _flat_arrows(
    tails: np.ndarray, vectors: np.ndarray, normals: np.ndarray, width: float
) -> tuple[np.ndarray, np.ndarray]:
    """Flat arrows (a shaft quad + a triangular head) lying in the face plane.

    The head is ``width`` wide (shaft: a third of it) and at most half the arrow long, so
    short arrows stay visible. Returns points and a VTK faces array.
    """
    length = np.linalg.norm(vectors, axis=1, keepdims=True)
    along = vectors / np.where(length > 0.0, length, 1.0)
    across = np.cross(normals, along)
    head_len = np.minimum(0.5 * length, 1.2 * width)
    head_half, shaft_half = 0.5 * width, width / 6
    base = tails + vectors - head_len * along
    tips = tails + vectors
    corners = np.stack(
        [
            tails - shaft_half * across, tails + shaft_half * across,
            base + shaft_half * across, base - shaft_half * across,
            base - head_half * across, base + head_half * across, tips,
        ],
        axis=1,
    )  # (n, 7, 3)
    off = 7 * np.arange(len(tails))[:, None]
    n = np.ones((len(tails), 1), dtype=np.int64)
    # Per arrow: the shaft quad (4, ids...) then the head triangle (3, ids...).
    faces = np.hstack([4 * n, off + [0, 1, 2, 3], 3 * n, off + [4, 6, 5]])
    return corners.reshape(-1, 3), faces.ravel()


def _slip_colormap() -> Any:
    """plasma without its pale yellow end, so that every arrow shows on white."""
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap

    return ListedColormap(colormaps["plasma"](np.linspace(0.0, 0.85, 256)), name="slip")


def plot_friction_ellipses(
    png: str | os.PathLike,
    points: npt.ArrayLike,
    lam_n: npt.ArrayLike,
    lam_t: npt.ArrayLike,
    t1: npt.ArrayLike,
    t2: npt.ArrayLike,
    F1: float | npt.ArrayLike,
    F2: float | npt.ArrayLike,
    zone: tuple[float, float, float, float] | None = None,
    title: str = "Friction ellipses and tangential contact stress",
) -> None:
    """Picture of the contact zone from above: friction ellipses and tangential stress arrows.

    As the paper's Figs. 8, 13, 14: at each contact node with λ_ν > 0 an ellipse with
    semi-axes F1·λ_ν along t1 and F2·λ_ν along t2 (a circle when F1 = F2) and the tangential
    stress λ_t as an arrow from the node. Ellipses and arrows share one scale factor, chosen
    so that the largest of them reaches 0.45 of the (median nearest-neighbour) node spacing;
    arrows are coloured by ‖F⁻¹λ_t‖/λ_ν (1: on the ellipse, slip; below 1: stick). Nodes
    with λ_ν = 0 (no contact) show as grey dots only. Not collective (call on one rank with
    all the data).

    Args:
        png: Output PNG file.
        points: Contact nodes (m, 3) in metres.
        lam_n: Normal contact stress λ_ν (m,), >= 0.
        lam_t: Tangential contact stress (m, 2) in (t1, t2) components.
        t1, t2: Unit tangent directions, (3,) or (m, 3).
        F1, F2: Friction coefficients along t1 and t2, > 0, scalars or (m,).
        zone: Optional zoom window (xmin, xmax, ymin, ymax) in metres.
        title: Title above the picture.

    Raises:
        ValueError: on badly shaped or invalid input.
        RuntimeError: if pyvista cannot render.
    """
    pv = _pyvista()
    points = _as_points(points)
    m = len(points)
    lam_n = np.asarray(lam_n, dtype=np.float64)
    if lam_n.shape != (m,):
        raise ValueError(f"lam_n must have shape ({m},), got {lam_n.shape}")
    lam_t = np.asarray(lam_t, dtype=np.float64)
    if lam_t.shape != (m, 2):
        raise ValueError(f"lam_t must have shape ({m}, 2), got {lam_t.shape}")
    t1 = _per_node("t1", t1, m, (3,))
    t2 = _per_node("t2", t2, m, (3,))
    F1 = _per_node("F1", F1, m)
    F2 = _per_node("F2", F2, m)
    if np.any(F1 <= 0.0) or np.any(F2 <= 0.0):
        raise ValueError("F1 and F2 must be positive")
    if zone is not None:
        if len(zone) != 4 or not (zone[0] < zone[1] and zone[2] < zone[3]):
            raise ValueError(f"zone must be (xmin, xmax, ymin, ymax) with min < max, got {zone}")
    if not (np.all(np.isfinite(lam_n)) and np.all(np.isfinite(lam_t))):
        raise ValueError("lam_n and lam_t must be finite")

    h = _node_spacing(points)
    in_contact = lam_n > 0.0
    axis1 = (F1 * lam_n)[:, None] * t1
    axis2 = (F2 * lam_n)[:, None] * t2
    arrows = lam_t[:, :1] * t1 + lam_t[:, 1:] * t2
    largest = max(
        np.linalg.norm(axis1, axis=1).max(), np.linalg.norm(axis2, axis=1).max(),
        np.linalg.norm(arrows, axis=1).max(),
    )
    scale = _FILL * h / largest if largest > 0.0 else 0.0
    slip = np.hypot(lam_t[:, 0] / F1, lam_t[:, 1] / F2) / np.where(in_contact, lam_n, 1.0)

    shown = np.ones(m, dtype=bool)
    if zone is not None:
        x, y = points[:, 0], points[:, 1]
        shown = (x >= zone[0]) & (x <= zone[1]) & (y >= zone[2]) & (y <= zone[3])
        if not shown.any():
            raise ValueError(f"zone {zone} contains no contact node")
    drawn = shown & in_contact & (scale > 0.0)
    normals = np.cross(t1, t2)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)

    with offscreen_display():
        plotter = _new_plotter(title)
        if (shown & ~in_contact).any():
            plotter.add_mesh(
                pv.PolyData(points[shown & ~in_contact]), color="#9a9a9a", point_size=5,
                render_points_as_spheres=True,
            )
        if drawn.any():
            pts, lines = _ellipse_lines(
                points[drawn], scale * axis1[drawn], scale * axis2[drawn]
            )
            plotter.add_mesh(pv.PolyData(pts, lines=lines), color="black", line_width=1.5)
        with_arrow = drawn & (np.linalg.norm(arrows, axis=1) > 0.0)
        if with_arrow.any():
            pts, faces = _flat_arrows(
                points[with_arrow], scale * arrows[with_arrow], normals[with_arrow], 0.12 * h
            )
            glyphs = pv.PolyData(pts, faces=faces)
            label = "|F^-1 lambda_t| / lambda_n   (1 = slip)"
            glyphs.cell_data[label] = np.repeat(slip[with_arrow], 2)
            plotter.add_mesh(
                glyphs, scalars=label, cmap=_slip_colormap(), clim=(0.0, 1.0), lighting=False,
                scalar_bar_args=_scalar_bar(label),
            )
        # Room for the ellipses of the outermost nodes.
        pad = _FILL * h
        z = float(points[shown, 2].mean())
        if zone is None:
            lo, hi = points.min(axis=0), points.max(axis=0)
            bounds = (lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad, z, z)
        else:
            bounds = (zone[0] - pad, zone[1] + pad, zone[2] - pad, zone[3] + pad, z, z)
        _finish_top_view(plotter, bounds, png)
