"""The plots: target trajectories (thesis Figures 14–16) and ankle angles
against time (Figures 17–19), as PNG.

matplotlib is used through its object API with the Agg canvas created inside
each function: importing this module does no work and changes no global
state (no ``pyplot``, no backend switch), so it is safe in any process.

Views of the trajectories, in the structure's frame (its ``z`` axis is the
structure's vertical for the thesis structure, whose bead layers are at
z ≈ 17, 0 and −46.5 cm):

* **3D**: an oblique view;
* **side**: ``x`` across, ``z`` up (looking along ``y``);
* **top**: ``x`` across, ``y`` up (looking down ``z``);
* **front**: ``y`` across, ``z`` up (looking along ``x``).

The control volume (the bounding box of the structure's points) is drawn in
every view: 3D accuracy degrades outside it (thesis Table 8).
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tracker.errors import InputError
from tracker.formats.atomic import atomic_write_bytes
from tracker.formats.angles_csv import ANGLE_NAMES

__all__ = [
    "render_trajectories",
    "render_angles",
    "plot_trajectories",
    "plot_angles",
    "VIEWS",
    "import_matplotlib",
]

VIEWS: dict[str, tuple[int, int]] = {"side": (0, 2), "top": (0, 1), "front": (1, 2)}
"""2D views: name -> (horizontal axis, vertical axis) indices of x, y, z."""

_ANGLE_TITLES = {
    "dorsi_plantar": "Dorsi (+) / plantar (−) flexion",
    "inversion_eversion": "Inversion (+) / eversion (−)",
    "medial_lateral": "Lateral (+) / medial (−) rotation",
}
_DPI = 100


def import_matplotlib() -> None:
    """Import the parts of matplotlib the plots use (about 0.5 s), and nothing else.

    Lets a caller pay for the import ahead of the plots; they work without it.
    """
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import matplotlib.patches  # noqa: F401
    import mpl_toolkits.mplot3d  # noqa: F401


def _figure(width_in: float, height_in: float, **margins: float):
    """A matplotlib Figure on its own Agg canvas (no pyplot, no global state).

    ``margins`` are :class:`matplotlib.figure.SubplotParams` fractions
    (``left``, ``right``, ``bottom``, ``top``, ``wspace``, ``hspace``), fixed
    per plot. The layout engines ("constrained", "tight") fit them to the
    labels instead but measure every text artist while drawing: about 40 % of
    the plots' time, and the plots were a tenth of a whole run.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure, SubplotParams

    figure = Figure(figsize=(width_in, height_in), dpi=_DPI, subplotpars=SubplotParams(**margins))
    FigureCanvasAgg(figure)
    return figure


_TITLE_Y = 1.0
"""2D axes' titles sit just above their axes (axes fraction). Given, not fitted: matplotlib
otherwise measures every tick label of the axes to keep the title clear of them, about a tenth
of a plot's drawing, and no 2D axes here has tick labels on top. (The 3D view's title is
fitted: its axes shrink to the box aspect.)"""

_TICKS = 6
"""At most this many major ticks per axis (gridlines, labels): a tick is the costliest part of
a plot to draw, and the automatic locator puts up to nine on the longer axes."""


def _ticks(*axes) -> None:
    """At most :data:`_TICKS` major ticks on each of ``axes`` (matplotlib ``Axis``), at round steps."""
    from matplotlib.ticker import MaxNLocator

    for axis in axes:
        axis.set_major_locator(MaxNLocator(nbins=_TICKS, steps=[1, 2, 2.5, 5, 10]))


def _png(figure) -> bytes:
    """The figure as PNG. zlib level 1: a third of level 6's time for 3 % more bytes on these plots."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=_DPI, pil_kwargs={"compress_level": 1})
    return buffer.getvalue()


def _box_corners(structure_points) -> np.ndarray | None:
    """(2, 3) min and max corners of the control volume, or None."""
    if structure_points is None:
        return None
    points = np.asarray(structure_points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
        raise InputError(f"structure points must have shape (M, 3), got {points.shape}")
    return np.stack([points.min(axis=0), points.max(axis=0)])


def _box_edges(box: np.ndarray) -> np.ndarray:
    """(12, 2, 3) the edges of the box ``box`` (2, 3)."""
    corners = np.array([[box[i, 0], box[j, 1], box[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    index = np.arange(8)
    pairs = [(a, b) for a in index for b in index if a < b and bin(a ^ b).count("1") == 1]
    return np.array([[corners[a], corners[b]] for a, b in pairs])


def _check_trajectories(times, names, points) -> tuple[np.ndarray, list[str], np.ndarray]:
    times = np.asarray(times, dtype=float).reshape(-1)
    names = [str(n) for n in names]
    points = np.asarray(points, dtype=float)
    if points.shape != (times.shape[0], len(names), 3):
        raise InputError(
            f"trajectory points have shape {points.shape}, expected {(times.shape[0], len(names), 3)} (T, P, 3)"
        )
    return times, names, points


def render_trajectories(
    times,
    names: Sequence[str],
    points,
    *,
    structure_points=None,
    unit: str = "cm",
    title: str = "Target trajectories",
) -> dict[str, bytes]:
    """Draw the trajectories in 3D and in side, top and front views.

    Parameters
    ----------
    times : array_like of shape (T,)
        Seconds (the time span is printed on the 3D view).
    names : sequence of str, length P
        Target names (legend).
    points : array_like of shape (T, P, 3)
        Coordinates in ``unit``; NaN gaps break the lines.
    structure_points : array_like of shape (M, 3), optional
        The calibration structure; its bounding box is drawn as the
        control volume.
    unit : str
        Axis-label unit.
    title : str
        Figure title.

    Returns
    -------
    dict of str to bytes
        ``{"3d": png, "views": png}``: the 3D view (Figure 14) and the
        side, top and front views in one image (Figures 15–16).
    """
    times, names, points = _check_trajectories(times, names, points)
    box = _box_corners(structure_points)
    edges = None if box is None else _box_edges(box)
    axis_names = ("x", "y", "z")
    colours = [f"C{i % 10}" for i in range(len(names))]

    figure3d = _figure(7.0, 6.0, left=0.0, right=1.0, bottom=0.02, top=0.95)
    ax = figure3d.add_subplot(projection="3d")
    if edges is not None:  # one line, the edges apart by NaN: a line each costs as much as the box's drawing
        gaps = np.concatenate([edges, np.full((len(edges), 1, 3), np.nan)], axis=1).reshape(-1, 3)
        ax.plot(gaps[:, 0], gaps[:, 1], gaps[:, 2], color="0.6", lw=0.8, ls="--")
    for i, name in enumerate(names):
        ax.plot(points[:, i, 0], points[:, i, 1], points[:, i, 2], color=colours[i], lw=1.2, label=name)
    ax.set_box_aspect(_extent(points, box))  # equal scale on the three axes
    _ticks(ax.xaxis, ax.yaxis, ax.zaxis)
    ax.set_xlabel(f"x ({unit})")
    ax.set_ylabel(f"y ({unit})")
    ax.set_zlabel(f"z ({unit})")
    ax.set_title(f"{title}: 3D view" + ("" if edges is None else " (dashed: control volume)"))
    if names:
        ax.legend(loc="upper left", fontsize="small")
    finite = np.isfinite(points).all(axis=2)
    if times.size and finite.any():
        figure3d.text(0.99, 0.01, f"{times[0]:.3f} s to {times[-1]:.3f} s",
                      ha="right", va="bottom", fontsize="small")

    figure2d = _figure(13.0, 4.6, left=0.06, right=0.99, bottom=0.12, top=0.86, wspace=0.22)
    axes = figure2d.subplots(1, 3)
    for ax2, (view, (h, v)) in zip(axes, VIEWS.items()):
        if box is not None:
            ax2.add_patch(_rectangle(box, h, v))
        for i, name in enumerate(names):
            ax2.plot(points[:, i, h], points[:, i, v], color=colours[i], lw=1.2, label=name)
        ax2.set_xlabel(f"{axis_names[h]} ({unit})")
        ax2.set_ylabel(f"{axis_names[v]} ({unit})")
        ax2.set_title(f"{view} view", y=_TITLE_Y)
        ax2.set_aspect("equal", adjustable="datalim")
        ax2.grid(True, lw=0.3)
        _ticks(ax2.xaxis, ax2.yaxis)
    if names:
        axes[0].legend(loc="best", fontsize="small")
    figure2d.suptitle(title + ("" if box is None else " (dashed: control volume)"))
    return {"3d": _png(figure3d), "views": _png(figure2d)}


def _extent(points: np.ndarray, box: np.ndarray | None) -> tuple[float, float, float]:
    """Side lengths (3,) of the region shown: the box and the finite points."""
    corners = [] if box is None else [box]
    finite = points.reshape(-1, 3)
    finite = finite[np.isfinite(finite).all(axis=1)]
    if finite.size:
        corners.append(np.stack([finite.min(axis=0), finite.max(axis=0)]))
    if not corners:
        return (1.0, 1.0, 1.0)
    stacked = np.concatenate(corners)
    sides = np.ptp(stacked, axis=0)
    sides = np.where(sides > 0, sides, max(float(sides.max()), 1.0) * 0.05)
    return tuple(float(s) for s in sides)


def _rectangle(box: np.ndarray, h: int, v: int):
    from matplotlib.patches import Rectangle

    return Rectangle(
        (box[0, h], box[0, v]), box[1, h] - box[0, h], box[1, v] - box[0, v],
        fill=False, edgecolor="0.6", lw=0.8, ls="--",
    )


def _angles_rows(times: np.ndarray, angles, what: str) -> np.ndarray:
    """Angles as (3, T); (T, 3) is accepted when it cannot be confused."""
    angles = np.asarray(angles, dtype=float)
    t = times.shape[0]
    if angles.shape == (3, t):
        return angles
    if angles.shape == (t, 3):
        return angles.T
    raise InputError(f"{what} angles have shape {angles.shape}, expected {(3, t)} (3, T) in degrees")


def render_angles(times, unfiltered, filtered=None, *, title: str = "Ankle angles") -> bytes:
    """Draw the three ankle angles against time, unfiltered and filtered.

    Parameters
    ----------
    times : array_like of shape (T,)
        Seconds.
    unfiltered : array_like of shape (3, T)
        Dorsi/plantar, inversion/eversion, medial/lateral, degrees (dots).
    filtered : array_like of shape (3, T), optional
        The same filtered, degrees (line).
    title : str
        Figure title.

    Returns
    -------
    bytes
        PNG with three panels, one per angle (Figures 17–19).
    """
    times = np.asarray(times, dtype=float).reshape(-1)
    unfiltered = _angles_rows(times, unfiltered, "unfiltered")
    filtered = None if filtered is None else _angles_rows(times, filtered, "filtered")
    figure = _figure(8.0, 9.0, left=0.1, right=0.98, bottom=0.06, top=0.93, hspace=0.25)
    axes = figure.subplots(3, 1, sharex=True)
    for k, (ax, name) in enumerate(zip(axes, ANGLE_NAMES)):
        ax.plot(times, unfiltered[k], ".", ms=3, color="0.45", label="unfiltered")
        if filtered is not None:
            ax.plot(times, filtered[k], "-", lw=1.5, color="C3", label="filtered")
        ax.set_ylabel("degrees")
        ax.set_title(_ANGLE_TITLES[name], y=_TITLE_Y)
        ax.grid(True, lw=0.3)
        _ticks(ax.xaxis, ax.yaxis)
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    figure.suptitle(title)
    return _png(figure)


def plot_trajectories(
    path_prefix: str | os.PathLike[str],
    times,
    names: Sequence[str],
    points,
    *,
    structure_points=None,
    unit: str = "cm",
    title: str = "Target trajectories",
) -> list[Path]:
    """Write ``<prefix>_3d.png`` and ``<prefix>_views.png`` atomically.

    Parameters are those of :func:`render_trajectories`; ``path_prefix`` is
    e.g. ``DIR/trajectories``.

    Returns
    -------
    list of Path
        The files written.
    """
    images = render_trajectories(times, names, points, structure_points=structure_points, unit=unit, title=title)
    prefix = Path(path_prefix)
    written = []
    for view, png in images.items():
        path = prefix.with_name(f"{prefix.name}_{view}.png")
        atomic_write_bytes(path, png)
        written.append(path)
    return written


def plot_angles(path: str | os.PathLike[str], times, unfiltered, filtered=None, *, title: str = "Ankle angles") -> Path:
    """Write the angles plot of :func:`render_angles` to ``path`` atomically."""
    atomic_write_bytes(path, render_angles(times, unfiltered, filtered, title=title))
    return Path(path)
