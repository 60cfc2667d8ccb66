"""Pictures of a run (PNG), one style for all, fit for a paper.

The contact-face pictures (top views: a nodal field, the contact status, the friction ellipses)
are drawn with matplotlib; 3D views of a field file (:func:`render`, e.g. the deformed bodies)
are rendered by pyvista off-screen (inside :func:`orthofric.io.display.offscreen_display`) and
framed by matplotlib, so every picture has the same size (``FIGSIZE`` at ``DPI``), the font
``FONT`` (DejaVu Sans, which has σ, λ, ‖·‖; matplotlib ships it, Debian package
python-matplotlib-data), titles above and a colour bar with round ticks.

The plotting functions are not collective: call them on one rank (rank 0) with all the data.
Coordinates are in metres; values are plotted as given times ``scale`` (e.g. 1e-6 for MPa).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from orthofric.io.display import offscreen_display
from orthofric.io.fields import _pyvista, read_grid

if TYPE_CHECKING:
    pass


logger = logging.getLogger(__name__)


FIGSIZE = (8.0, 4.5)
"""Size of every picture in inches (1200 x 675 pixels at ``DPI``)."""


DPI = 150


FONT = "DejaVu Sans"
"""The font of every picture: it has σ, λ, ν, ‖ and the subscript digits."""


STATUS_COLOURS = ("#c8c8c8", "#2b6cb0", "#e0532b")
"""Colours of open, stick, slip (contact_status 0, 1, 2)."""


_RENDER_WINDOW = (1800, 1100)  # pyvista window of render(), pixels


VIEW = (0.55, -1.0, 1.05)
"""Direction from the bodies to the camera in :func:`render` (front, right, above)."""


_FILL = 0.45  # largest ellipse semi-axis / arrow length, as a fraction of the drawn spacing


_PER_ROW = 24  # friction ellipses drawn across the width of the picture at most



@dataclasses.dataclass(frozen=True)
class Picture:
    """A written picture: its file, size in pixels, and (top views) where a point lies in it.

    ``pixel(x, y)`` maps face coordinates in metres to (row, column) of the PNG; ``None`` for
    3D views. ``info`` holds what the picture shows that is not in its data (e.g. the stride
    of the drawn friction ellipses, or the warp factor)."""

    path: Path
    size: tuple[int, int]  # (height, width)
    pixel: Callable[[float, float], tuple[float, float]] | None = None
    info: dict[str, Any] = dataclasses.field(default_factory=dict)


def _pyplot() -> Any:
    """matplotlib.pyplot on the non-interactive Agg backend, with ``FONT`` available."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import font_manager

    try:
        font_manager.findfont(font_manager.FontProperties(family=FONT),
                              fallback_to_default=False)
    except ValueError as err:
        raise RuntimeError(f"pictures need the font {FONT} (Debian packages "
                           f"python-matplotlib-data, fonts-dejavu-core): {err}") from err
    return plt


def _style() -> dict[str, Any]:
    return {
        "font.family": FONT, "mathtext.fontset": "dejavusans", "font.size": 10,
        "axes.titlesize": 11, "axes.labelsize": 10, "xtick.labelsize": 9,
        "ytick.labelsize": 9, "legend.fontsize": 9, "axes.linewidth": 0.8,
        "figure.facecolor": "white", "savefig.facecolor": "white",
    }


@contextlib.contextmanager
def _figure(png: str | os.PathLike, title: str,
            image: bool = False) -> Iterator[tuple[Any, Any, dict]]:
    """A figure of the common size and style with one axes; yields (fig, ax, info) and saves
    ``png`` on exit (``info['pixel']`` is set from the axes' data transform). ``image``: an
    axes for a picture (no frame) left of a colour-bar axes ``info['cax']``, placed by hand
    (constrained layout misplaces an image axes beside a colour bar)."""
    plt = _pyplot()
    with plt.rc_context(_style()):
        if image:
            fig = plt.figure(figsize=FIGSIZE, dpi=DPI)
            ax = fig.add_axes((0.01, 0.02, 0.82, 0.84))
            ax.set_axis_off()
            cax = fig.add_axes((0.86, 0.10, 0.022, 0.70))
            fig.suptitle(title, y=0.975, fontsize=11)
        else:
            fig, ax = plt.subplots(figsize=FIGSIZE, dpi=DPI, layout="constrained")
            ax.set_title(title)
        try:
            info: dict[str, Any] = {"cax": cax} if image else {}
            yield fig, ax, info
            png = Path(png)
            png.parent.mkdir(parents=True, exist_ok=True)
            fig.savefig(png, dpi=DPI)
            height = fig.get_size_inches()[1] * DPI
            to_display = ax.transData.frozen()
            info["pixel"] = lambda x, y: (height - to_display.transform((x, y))[1],
                                          to_display.transform((x, y))[0])
        finally:
            plt.close(fig)
    logger.info("wrote %s", png)


def _done(png: str | os.PathLike, info: dict) -> Picture:
    pixel = info.pop("pixel")
    w, h = (round(v * DPI) for v in FIGSIZE)
    return Picture(Path(png), (h, w), pixel, info)


def _colorbar(fig: Any, ax: Any, mappable: Any, label: str) -> Any:
    """Vertical colour bar on the right, round ticks (matplotlib's locator), label beside."""
    # panchor=False: a narrow equal-aspect axes stays centred (not pushed to the right edge)
    bar = fig.colorbar(mappable, ax=ax, shrink=0.92, pad=0.02, aspect=25, panchor=False)
    bar.set_label(label)
    bar.ax.tick_params(labelsize=9)
    return bar


def _top_view(ax: Any, bounds: tuple[float, float, float, float], pad: float = 0.0) -> None:
    """Equal axes in metres over (xmin, xmax, ymin, ymax)."""
    ax.set_aspect("equal")
    ax.set_xlim(bounds[0] - pad, bounds[1] + pad)
    ax.set_ylim(bounds[2] - pad, bounds[3] + pad)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _as_points(points: npt.ArrayLike) -> np.ndarray:
    """Points as a float (m, 3) array with m >= 1."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"points must have shape (m, 3) with m >= 1, got {points.shape}")
    return points


def _as_cells(cells: npt.ArrayLike, m: int) -> np.ndarray:
    cells = np.asarray(cells, dtype=np.int64)
    if cells.ndim != 2 or cells.shape[1] not in (3, 4) or len(cells) == 0:
        raise ValueError(f"cells must have shape (n_cells, 3) or (n_cells, 4), got {cells.shape}")
    if cells.min() < 0 or cells.max() >= m:
        raise ValueError(f"cells must index the {m} points")
    return cells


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


def _bounds(points: np.ndarray) -> tuple[float, float, float, float]:
    lo, hi = points.min(axis=0), points.max(axis=0)
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def _cell_edges(ax: Any, points: np.ndarray, cells: np.ndarray) -> None:
    """Thin grey outlines of the face cells."""
    from matplotlib.collections import PolyCollection

    ax.add_collection(PolyCollection(points[cells][:, :, :2], facecolors="none",
                                     edgecolors=(0.25, 0.25, 0.25, 0.45), linewidths=0.3))


CONTOUR_LEVELS = 129
"""Colour levels of the contact-face fields (fine enough to read as a smooth P1 field)."""


def plot_contact_field(
    png: str | os.PathLike,
    points: npt.ArrayLike,
    cells: npt.ArrayLike,
    values: npt.ArrayLike,
    title: str,
    label: str,
    scale: float = 1.0,
    cmap: str = "viridis",
) -> Picture:
    """Picture of a nodal scalar over the contact face, seen from above, with a colour bar.

    Not collective (call on one rank with all the data).

    Args:
        png: Output PNG file.
        points: Contact nodes (m, 3) in metres.
        cells: Face cells (n, 4) quads (counter-clockwise) or (n, 3) triangles.
        values: Nodal values (m,), e.g. the normal stress in Pa.
        title: Title above the picture.
        label: Colour-bar label (quantity and unit after ``scale``).
        scale: Factor applied to ``values`` before plotting (1e-6: Pa -> MPa).
        cmap: matplotlib colour map.

    Raises:
        ValueError: on badly shaped input.
    """
    points = _as_points(points)
    cells = _as_cells(cells, len(points))
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (len(points),):
        raise ValueError(f"values must have shape ({len(points)},), got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("values must be finite")
    from matplotlib.tri import Triangulation

    tris = cells if cells.shape[1] == 3 else np.r_[cells[:, [0, 1, 2]], cells[:, [0, 2, 3]]]
    with _figure(png, title) as (fig, ax, info):
        tri = Triangulation(points[:, 0], points[:, 1], tris)
        # filled contours of the P1 field in the colour map's own colours (Gouraud shading
        # blends vertex colours in RGB: across a steep cell it shows colours off the map)
        v = values * scale
        levels = np.linspace(v.min(), v.max(), CONTOUR_LEVELS) if np.ptp(v) > 0 else \
            np.array([v.min() - 0.5, v.min() + 0.5])
        shown = ax.tricontourf(tri, v, levels=levels, cmap=cmap)
        _cell_edges(ax, points, cells)
        _top_view(ax, _bounds(points))
        bar = _colorbar(fig, ax, shown, label)
        from matplotlib.ticker import MaxNLocator

        ticks = MaxNLocator(8).tick_values(levels[0], levels[-1])  # round ticks, not levels
        bar.set_ticks(ticks[(ticks >= levels[0]) & (ticks <= levels[-1])])
    return _done(png, info)


def plot_contact_status(
    png: str | os.PathLike,
    points: npt.ArrayLike,
    cells: npt.ArrayLike,
    status: npt.ArrayLike,
    title: str,
) -> Picture:
    """Picture of the contact status over the face: each node's tile (a square of the node
    spacing, cut at the face's bounding box) coloured open / stick / slip (0, 1, 2), with the
    counts in the legend. Not collective.

    Raises:
        ValueError: on badly shaped input or a status outside {0, 1, 2}.
    """
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Patch

    points = _as_points(points)
    cells = _as_cells(cells, len(points))
    status = np.asarray(status)
    if status.shape != (len(points),) or not np.isin(status, (0, 1, 2)).all():
        raise ValueError(f"status must be ({len(points)},) values in {{0, 1, 2}}")
    status = status.astype(np.int64)
    h = _node_spacing(points)
    x0, x1, y0, y1 = _bounds(points)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * (0.5 * h)
    tiles = points[:, None, :2] + corners[None]
    tiles[..., 0] = tiles[..., 0].clip(x0, x1)
    tiles[..., 1] = tiles[..., 1].clip(y0, y1)
    colours = np.array(STATUS_COLOURS)[status]
    counts = np.bincount(status, minlength=3)
    with _figure(png, title) as (fig, ax, info):
        ax.add_collection(PolyCollection(tiles, facecolors=colours, edgecolors="none"))
        _cell_edges(ax, points, cells)
        _top_view(ax, (x0, x1, y0, y1))
        names = ("open", "stick", "slip")
        ax.legend(handles=[Patch(color=c, label=f"{n} ({k})")
                           for c, n, k in zip(STATUS_COLOURS, names, counts, strict=True)],
                  loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False,
                  title="contact status")
        info["counts"] = dict(zip(names, counts.tolist(), strict=True))
    return _done(png, info)


def _lattice_nodes(points: np.ndarray, bounds: tuple[float, float, float, float], h: float,
                   per_row: int) -> tuple[np.ndarray, int]:
    """Indices of about ``per_row`` nodes across the width of ``bounds``, on a square lattice
    of spacing s·h (the nearest node to each lattice point within half of it), and s."""
    from scipy.spatial import cKDTree

    width = bounds[1] - bounds[0]
    stride = max(1, math.ceil(width / (per_row * h) - 1e-9))
    H = stride * h
    xs = np.arange(bounds[0], bounds[1] + 0.5 * h, H)
    ys = np.arange(bounds[2], bounds[3] + 0.5 * h, H)
    lattice = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    dist, idx = cKDTree(points[:, :2]).query(lattice)
    return np.unique(idx[dist <= 0.5 * H]), stride


def _slip_colormap() -> Any:
    """From the stick colour (‖F⁻¹λ_t‖/λ_ν = 0) to the slip colour (1) of the status picture,
    both dark enough to show on white."""
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("slip", STATUS_COLOURS[1:], N=256)


def _round_value(x: float) -> float:
    """The 1-2-5 number nearest below x (> 0)."""
    e = math.floor(math.log10(x))
    m = x / 10**e
    return (5 if m >= 5 else 2 if m >= 2 else 1) * 10.0**e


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
    weights: npt.ArrayLike | None = None,
    per_row: int = _PER_ROW,
) -> Picture:
    """Picture of the contact zone from above: friction ellipses and tangential stress arrows.

    As the paper's Figs. 8, 13, 14: at contact nodes with λ_ν > 0 an ellipse with semi-axes
    F1·σ_ν along t1 and F2·σ_ν along t2 (a circle when F1 = F2) and the tangential stress σ_t
    as an arrow from the node, σ = λ/ω with the cubature ``weights`` ω (without them, the
    multipliers λ themselves). Legible at every level: at most ``per_row`` nodes are drawn
    across the width (every s-th node of the lattice, s stated under the picture), and
    ellipses and arrows share one scale, chosen so that the largest of them reaches 0.45 of the
    drawn spacing (a scale bar states it). Arrows are coloured by ‖F⁻¹λ_t‖/λ_ν (1: on the
    ellipse, slip; below 1: stick). Drawn nodes with λ_ν = 0 (open) show as grey dots. Not
    collective.

    Args:
        png: Output PNG file.
        points: Contact nodes (m, 3) in metres.
        lam_n: Normal contact multipliers λ_ν (m,), >= 0.
        lam_t: Tangential contact multipliers (m, 2) in (t1, t2) components.
        t1, t2: Unit tangent directions, (3,) or (m, 3).
        F1, F2: Friction coefficients along t1 and t2, > 0, scalars or (m,).
        zone: Optional zoom window (xmin, xmax, ymin, ymax) in metres.
        title: Title above the picture.
        weights: Cubature weights ω (m,) in m², > 0, to draw stresses (Pa).
        per_row: Most nodes drawn across the width.

    Raises:
        ValueError: on badly shaped or invalid input.
    """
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
    w = np.ones(m) if weights is None else _per_node("weights", weights, m)
    if np.any(w <= 0.0):
        raise ValueError("weights must be positive")
    if zone is not None:
        if len(zone) != 4 or not (zone[0] < zone[1] and zone[2] < zone[3]):
            raise ValueError(f"zone must be (xmin, xmax, ymin, ymax) with min < max, got {zone}")
    if not (np.all(np.isfinite(lam_n)) and np.all(np.isfinite(lam_t))):
        raise ValueError("lam_n and lam_t must be finite")
    if not (isinstance(per_row, int) and per_row >= 2):
        raise ValueError(f"per_row must be an integer >= 2, got {per_row!r}")

    bounds = _bounds(points) if zone is None else tuple(float(z) for z in zone)
    x, y = points[:, 0], points[:, 1]
    h = _node_spacing(points)
    tol = 1e-3 * h  # nodes on the window's edge count as inside it
    inside = ((x >= bounds[0] - tol) & (x <= bounds[1] + tol) & (y >= bounds[2] - tol)
              & (y <= bounds[3] + tol))
    if not inside.any():
        raise ValueError(f"zone {zone} contains no contact node")
    sub = np.flatnonzero(inside)
    picked, stride = _lattice_nodes(points[sub], bounds, h, per_row)
    picked = sub[picked]
    spacing = stride * h
    sn = lam_n / w
    st = lam_t / w[:, None]
    contact = picked[lam_n[picked] > 0.0]
    open_ = picked[lam_n[picked] <= 0.0]
    arrows = st[:, :1] * t1[:, :2] + st[:, 1:] * t2[:, :2]
    largest = max(float(np.max(np.maximum(F1, F2)[contact] * sn[contact], initial=0.0)),
                  float(np.max(np.linalg.norm(arrows[contact], axis=1), initial=0.0)))
    scale = _FILL * spacing / largest if largest > 0.0 else 0.0  # metres per unit of σ
    ratio = np.hypot(lam_t[:, 0] / F1, lam_t[:, 1] / F2) / np.where(lam_n > 0, lam_n, 1.0)
    unit, per_unit = ("N", 1.0) if weights is None else ("MPa", 1e-6)

    from matplotlib.collections import EllipseCollection

    pad = _FILL * spacing * 1.1
    with _figure(png, title) as (fig, ax, info):
        if open_.size:
            ax.scatter(x[open_], y[open_], s=6, color="#9a9a9a", zorder=2, label="open")
        if contact.size and scale > 0.0:
            angle = np.degrees(np.arctan2(t1[contact, 1], t1[contact, 0]))
            ax.add_collection(EllipseCollection(
                2 * scale * F1[contact] * sn[contact], 2 * scale * F2[contact] * sn[contact],
                angle, units="xy", offsets=np.c_[x[contact], y[contact]],
                offset_transform=ax.transData, facecolors="none", edgecolors="black",
                linewidths=0.7, zorder=3))
            q = ax.quiver(x[contact], y[contact], arrows[contact, 0], arrows[contact, 1],
                          ratio[contact], cmap=_slip_colormap(), clim=(0.0, 1.0),
                          angles="xy", scale_units="xy", scale=1.0 / scale, units="xy",
                          width=0.035 * spacing, headwidth=3.5, headlength=4.0,
                          headaxislength=3.6, minlength=0.0, pivot="tail", zorder=4)
            _colorbar(fig, ax, q, "$‖F^{-1}λ_t‖\\,/\\,λ_ν$   (1: slip)")
            bar = _round_value(largest * per_unit)
            note = (f"ellipses: semi-axes $F_1σ_ν$, $F_2σ_ν$; arrows: $σ_t$\none scale, "
                    f"{scale * bar / per_unit:.3g} m ≙ {bar:.3g} {unit}")
            if weights is None:
                note = note.replace("σ", "λ")
        _top_view(ax, bounds, pad)
        if contact.size and scale > 0.0:
            ax.set_xlabel("x (m)\n" + note + (f"; 1 node in {stride} along x and y drawn"
                                               if stride > 1 else "; every node drawn"))
        info.update(stride=stride, drawn=int(picked.size), scale_m_per_unit=scale)
    return _done(png, info)


def plot_history(
    png: str | os.PathLike,
    times: npt.ArrayLike,
    curves: dict[str, npt.ArrayLike],
    title: str,
    ylabel: str,
    components: Sequence[str] = ("x", "y", "z"),
) -> Path:
    """Vector quantities against the pseudo-time of a load history (e.g. the reaction of
    each Dirichlet group): one panel per curve (its own scale), one line per component,
    markers at the load steps; a component that stays below 1e-6 of the panel's largest
    value is left out.

    Args:
        times: (n,) the times of the load steps.
        curves: label -> (n, len(components)) values at those times.
    """
    plt = _pyplot()
    t = np.asarray(times, dtype=float)
    data = {k: np.asarray(v, dtype=float).reshape(len(t), -1) for k, v in curves.items()}
    n = max(len(data), 1)
    with plt.rc_context(_style()):
        fig, axes = plt.subplots(n, 1, figsize=(FIGSIZE[0], max(FIGSIZE[1], 2.2 * n)),
                                 dpi=DPI, layout="constrained", sharex=True, squeeze=False)
        fig.suptitle(title, fontsize=11)
        for ax, (label, v) in zip(axes[:, 0], data.items(), strict=False):
            top = float(np.abs(v).max(initial=0.0))
            for j, comp in enumerate(components):
                if np.abs(v[:, j]).max(initial=0.0) > 1e-6 * top:
                    ax.plot(t, v[:, j], marker="o", ms=3, label=comp)
            ax.axhline(0.0, color="0.6", lw=0.6)
            ax.set_title(label, fontsize=10)
            ax.set_ylabel(ylabel)
            ax.grid(True, lw=0.4, alpha=0.5)
            if ax.lines[:-1]:
                ax.legend(loc="best")
        axes[-1, 0].set_xlabel("time (load step)")
        png = Path(png)
        png.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(png, dpi=DPI)
        plt.close(fig)
    logger.info("wrote %s", png)
    return png


def warp_factor(points: npt.ArrayLike, displacement: npt.ArrayLike,
                fraction: float = 0.1) -> float:
    """The 1-2-5 number that makes the largest displacement about ``fraction`` of the
    diagonal of the points' bounding box (1 when nothing moves)."""
    largest = float(np.linalg.norm(np.asarray(displacement, dtype=np.float64), axis=1).max())
    return warp_factor_of_largest(points, largest, fraction)


def warp_factor_of_largest(points: npt.ArrayLike, largest: float,
                           fraction: float = 0.1) -> float:
    """``warp_factor`` from the largest displacement norm (m) alone (a field held per rank
    gives it by a reduction)."""
    points = np.asarray(points, dtype=np.float64)
    diagonal = float(np.linalg.norm(np.ptp(points, axis=0)))
    return _round_value(fraction * diagonal / largest) if largest > 0 else 1.0


def render(
    path: str | os.PathLike,
    field: str,
    png: str | os.PathLike,
    *,
    warp: str | None = None,
    factor: float | None = None,
    explode: float = 0.0,
    scale: float = 1.0,
    label: str | None = None,
    title: str | None = None,
    cmap: str = "viridis",
    edges: bool | None = None,
) -> Picture:
    """Render a point field of a field file in 3D, off-screen, framed like the other pictures.

    Works without a display (see the module docstring). Vector fields are coloured by their
    norm. Not collective.

    Args:
        path: A .pvd/.pvtu/.vtu file (:func:`read_grid`), e.g. ``output/example4/u.pvd``.
        field: Name of the point field to colour by (e.g. "displacement", "normal_stress").
        png: Output PNG file.
        warp: Name of a vector point field to displace the points by (e.g. "displacement").
        factor: Warp factor; default: the 1-2-5 number that makes the largest displacement
            about 10 % of the grid's diagonal. Recorded in ``Picture.info['factor']``.
        explode: Lift the i-th connected body (by height) by i·explode metres, so that faces
            between bodies show (0: as they are).
        scale: Factor applied to the field's values (1e3: m -> mm).
        label: Colour-bar label (default: the field name).
        title: Title (default: the field name and file).
        cmap: matplotlib colour map.
        edges: Draw cell edges (default: when there are at most 20,000 cells).

    Raises:
        ValueError: if the field (or ``warp``) is not in the file, or ``factor``/``scale``
            are not positive finite numbers.
        RuntimeError: if pyvista cannot render.
    """
    grid = read_grid(path)
    names = list(grid.point_data.keys())
    for what, name in (("field", field), ("warp", warp)):
        if name is not None and name not in grid.point_data:
            raise ValueError(f"{what}: {name!r} is not a point field of {path}; it has {names}")
    for what, v in (("factor", factor), ("scale", scale), ("explode", explode)):
        if v is not None and not (math.isfinite(v) and (v > 0 or (what == "explode"
                                                                    and v == 0))):
            raise ValueError(f"{what}: expected a positive finite number, got {v!r}")
    values = np.asarray(grid.point_data[field], dtype=np.float64)
    values = (np.linalg.norm(values, axis=1) if values.ndim == 2 else values) * scale
    grid = grid.copy()
    grid.clear_data()
    grid.point_data["shown"] = values
    info: dict[str, Any] = {}
    if warp is not None:
        vec = np.asarray(read_grid(path).point_data[warp], dtype=np.float64)
        if factor is None:
            factor = warp_factor(grid.points, vec)
        grid.points = grid.points + factor * vec
        info["factor"] = factor
    pv = _pyvista()
    bodies = [grid]
    if explode > 0:
        bodies = sorted(grid.split_bodies(), key=lambda b: b.center[2])
        for i, b in enumerate(bodies):
            b.points = b.points + [0.0, 0.0, i * explode]
    if edges is None:
        edges = grid.n_cells <= 20000
    clim = (float(values.min()), float(values.max()))
    if clim[0] == clim[1]:
        clim = (clim[0] - 0.5, clim[1] + 0.5)
    from matplotlib import colormaps

    with offscreen_display():
        plotter = pv.Plotter(off_screen=True, window_size=_RENDER_WINDOW)
        try:
            plotter.set_background("white")
            for b in bodies:
                plotter.add_mesh(b, scalars="shown", cmap=colormaps[cmap], clim=clim,
                                 show_edges=edges, edge_color="#303030", line_width=0.4,
                                 show_scalar_bar=False)
            plotter.add_axes(color="black", line_width=3)
            plotter.view_vector(VIEW, viewup=(0.0, 0.0, 1.0))
            plotter.reset_camera()
            image = plotter.screenshot(None, return_img=True)
        finally:
            plotter.close()
    image = _crop_white(np.asarray(image))
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    label = label or field
    with _figure(png, title or f"{field} ({Path(path).name})", image=True) as (fig, ax,
                                                                                fig_info):
        ax.imshow(image, interpolation="lanczos")
        bar = fig.colorbar(ScalarMappable(Normalize(*clim), colormaps[cmap]),
                           cax=fig_info.pop("cax"))
        bar.set_label(label)
    fig_info["pixel"] = None
    picture = _done(png, fig_info)
    picture.info.update(info)
    return picture


def _crop_white(image: np.ndarray, margin: int = 10) -> np.ndarray:
    """The image cut to its non-white content plus ``margin`` pixels."""
    ink = np.any(image[..., :3] < 250, axis=2)
    rows, cols = np.flatnonzero(ink.any(axis=1)), np.flatnonzero(ink.any(axis=0))
    if rows.size == 0:
        return image
    r0, r1 = max(rows[0] - margin, 0), min(rows[-1] + margin + 1, image.shape[0])
    c0, c1 = max(cols[0] - margin, 0), min(cols[-1] + margin + 1, image.shape[1])
    return image[r0:r1, c0:c1]
