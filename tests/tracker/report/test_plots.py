"""The plots: valid PNGs of the size asked, written atomically, no global state."""

from __future__ import annotations

import struct
import subprocess
import sys

import numpy as np
import pytest

from solver.structure import THESIS_STRUCTURE
from tracker.errors import InputError, OutputError
from tracker.report.plots import plot_angles, plot_trajectories, render_angles, render_trajectories

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def _trajectories(t=60, p=3):
    times = np.linspace(0.0, 0.6, t)
    points = np.stack([np.column_stack([5 + 25 * times + i, 10 + 3 * np.sin(8 * times), -20 + 15 * times ** 2])
                       for i in range(p)], axis=1)
    points[20:30, 1] = np.nan
    return times, [f"T{i}" for i in range(p)], points


def _pixels(data: bytes) -> np.ndarray:
    from matplotlib.image import imread
    import io

    return imread(io.BytesIO(data))


def test_trajectory_plots_are_pngs(tmp_path):
    times, names, points = _trajectories()
    written = plot_trajectories(tmp_path / "trajectories", times, names, points,
                                structure_points=THESIS_STRUCTURE.points)
    assert [p.name for p in written] == ["trajectories_3d.png", "trajectories_views.png"]
    assert _png_size(written[0].read_bytes()) == (700, 600)
    assert _png_size(written[1].read_bytes()) == (1300, 460)
    for path in written:
        assert path.stat().st_size > 20_000
        image = _pixels(path.read_bytes())
        assert image[..., :3].std() > 0.05  # not a blank canvas


@pytest.fixture
def drawn(monkeypatch):
    """The matplotlib figures saved during the test, in order (each saved as drawn)."""
    from matplotlib.figure import Figure

    figures, save = [], Figure.savefig

    def record(figure, *args, **kwargs):
        figures.append(figure)
        return save(figure, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    return figures


def _grey_along_edges(image: np.ndarray, ax, corners: np.ndarray) -> list[float]:
    """Per edge of the rectangle ``corners`` (2, 2) in ``ax``'s data units: the fraction of its pixels drawn 0.6 grey.

    A pixel counts when, within one pixel across the edge, there is one of
    grey level 0.6 ± 0.05 (the dashed control-volume line); the dashes'
    gaps and the ends are not counted against it.
    """
    (x0, y0), (x1, y1) = ax.transData.transform(corners)
    rows = image.shape[0]
    rgb = image[..., :3]
    grey = (np.abs(rgb - 0.6) < 0.05).all(axis=-1)
    fractions = []
    for horizontal, at, start, stop in ((True, y0, x0, x1), (True, y1, x0, x1), (False, x0, y0, y1),
                                        (False, x1, y0, y1)):
        along = np.arange(int(min(start, stop)) + 3, int(max(start, stop)) - 2)
        if horizontal:
            row = int(round(rows - at))
            hit = grey[row - 1:row + 2, along].any(axis=0)
        else:
            column = int(round(at))
            hit = grey[(rows - along)[:, None], np.arange(column - 1, column + 2)].any(axis=1)
        fractions.append(float(hit.mean()))
    return fractions


def test_control_volume_is_drawn(drawn):
    """The structure's bounding box: 12 dashed edges in 3D, its rectangle drawn in each 2D view where it lies."""
    times, names, points = _trajectories()
    structure = THESIS_STRUCTURE.points
    box = np.stack([structure.min(axis=0), structure.max(axis=0)])  # (2, 3) min and max corners, cm
    images = render_trajectories(times, names, points, structure_points=structure)
    figure3d, views = drawn
    (dashed,) = [line for line in figure3d.axes[0].lines if line.get_linestyle() == "--"]
    xyz = np.asarray(dashed.get_data_3d()).T  # (N, 3): the edges' ends, each edge ended by a NaN row, cm
    pieces = np.split(xyz, np.flatnonzero(np.isnan(xyz).any(axis=1)))
    edges = [finite for piece in pieces if len(finite := piece[np.isfinite(piece).all(axis=1)])]
    assert len(edges) == 12 and all(len(edge) == 2 for edge in edges)
    corners = {tuple(edge[end]) for edge in edges for end in (0, 1)}
    assert corners == {(box[i, 0], box[j, 1], box[k, 2]) for i in (0, 1) for j in (0, 1) for k in (0, 1)}
    for edge in edges:  # each edge runs along one axis
        assert (np.ptp(edge, axis=0) > 0).sum() == 1

    image = _pixels(images["views"])
    plain = _pixels(render_trajectories(times, names, points)["views"])  # the same views without the box
    assert not any(ax.patches for ax in drawn[-1].axes)
    for ax in views.axes:
        h, v = "xyz".index(ax.get_xlabel()[0]), "xyz".index(ax.get_ylabel()[0])
        (rectangle,) = ax.patches
        np.testing.assert_allclose(rectangle.get_bbox().get_points(), box[:, [h, v]])
        assert min(_grey_along_edges(image, ax, box[:, [h, v]])) > 0.4, ax.get_title()
        # the grey there is the box's: the same pixels of the plain views are not grey
        assert max(_grey_along_edges(plain, ax, box[:, [h, v]])) < 0.1, ax.get_title()


def test_angle_plot(tmp_path):
    rng = np.random.default_rng(11)
    times = np.linspace(0, 1, 101)
    truth = np.stack([10 * np.sin(6 * times), 3 * np.cos(4 * times), 2 * times])
    path = plot_angles(tmp_path / "angles.png", times, truth + rng.normal(0, 0.5, truth.shape), truth)
    data = path.read_bytes()
    assert _png_size(data) == (800, 900) and len(data) > 20_000
    # (T, 3) is accepted as well as (3, T)
    assert render_angles(times, truth.T) == render_angles(times, truth)


def test_plot_input_errors(tmp_path):
    times, names, points = _trajectories()
    with pytest.raises(InputError, match=r"\(T, P, 3\)"):
        render_trajectories(times, names[:2], points)
    with pytest.raises(InputError, match=r"\(3, T\)"):
        render_angles(times, np.zeros((2, times.size)))
    with pytest.raises(OutputError):
        plot_angles(tmp_path / "missing" / "a.png", times, np.zeros((3, times.size)))


def test_import_does_no_work():
    code = ("import sys, tracker.report.plots; "
            "print('matplotlib' in sys.modules, 'matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
