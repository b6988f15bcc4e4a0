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


def test_control_volume_is_drawn():
    times, names, points = _trajectories()
    with_box = render_trajectories(times, names, points, structure_points=THESIS_STRUCTURE.points)["views"]
    without = render_trajectories(times, names, points)["views"]
    assert with_box != without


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
