"""A lens video: a checkerboard waved in front of one camera, with its exact truth.

:func:`render_board_video` films a flat checkerboard (black and white
squares on a white margin, over a dim noisy room) moved across the field and
tilted, through a :class:`~tracker.render.cameras.PinholeCamera`'s lens
(focal length, principal point, aspect, radial ``k1``, ``k2``); the camera's
pose does not matter, the board's poses are in the camera's frame. Each pixel
is the board's brightness averaged over the pixel's footprint: the ray of the
pixel centre is found by undistorting it (:class:`solver.board_lens.BoardLens`,
the same model as the camera's), met with the board plane, and the square
pattern box-filtered over the footprint's extent on the board (a separable
filtered square wave, exact for an axis-aligned footprint), so edges and
corners are where the lens puts them, without aliasing.

Truth (:class:`BoardTruth`): the lens in OpenCV's terms (``k1``, ``k2`` and
zeros), the board's pose in every frame and its inner corners' pixels.

Motion (``frames`` frames over one cycle): the board's centre follows a 3:2
Lissajous figure over the field (into its corners, where distortion is
largest), its distance changes by ±15 %, and it tilts up to ±35° about its two
axes and rolls ±10°.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from solver.board_lens import BoardLens
from tracker.errors import InputError
from tracker.render.cameras import PinholeCamera
from tracker.video import VideoWriter

__all__ = ["BoardFilm", "BoardTruth", "board_lens_of", "board_poses", "render_board_video"]

_WHITE, _BLACK, _ROOM = 215.0, 25.0, 70.0


@dataclass(frozen=True)
class BoardFilm:
    """What to film.

    Parameters
    ----------
    camera : PinholeCamera
        Intrinsics and radial distortion (no skew); its pose is not used.
    width, height : int
        Frame size, px.
    columns, rows : int
        Squares of the board across and down (inner corners: one fewer each).
    square_mm : float
        Side of a square, mm.
    frames : int
        Frames of the video (one cycle of the motion).
    rate_hz : float
    fill : float
        The board's width over the field's width at the mean distance.
    noise_sigma : float
        Gaussian image noise, grey levels.
    seed : int
    codec : str
    """

    camera: PinholeCamera
    width: int
    height: int
    columns: int = 9
    rows: int = 7
    square_mm: float = 25.0
    frames: int = 40
    rate_hz: float = 25.0
    fill: float = 0.42
    noise_sigma: float = 2.0
    seed: int = 0
    codec: str = "FFV1"

    def __post_init__(self) -> None:
        if self.camera.skew != 0.0:
            raise InputError("BoardFilm: the lens model has no skew; give a camera with skew 0")
        if min(self.columns, self.rows) < 3 or self.frames < 1 or not 0 < self.fill < 1:
            raise InputError("BoardFilm: give at least 3 × 3 squares, 1 frame or more and a fill in (0, 1)")

    @property
    def board_spec(self) -> str:
        """The board as ``cine3d lens --board`` takes it."""
        return f"checker:{self.columns}x{self.rows}:{self.square_mm:g}"

    def corner_points(self) -> np.ndarray:
        """ndarray of shape (N, 3): the inner corners on the board, mm, row by row from the top left."""
        cols, rows = np.meshgrid(np.arange(1, self.columns), np.arange(1, self.rows))
        return np.column_stack([cols.ravel(), rows.ravel(), np.zeros(cols.size)]) * self.square_mm


@dataclass(frozen=True)
class BoardTruth:
    """What the lens video shows.

    Attributes
    ----------
    video : Path
    lens : BoardLens
        The camera's lens (pinhole model: ``k1``, ``k2``, then zeros).
    rotations : ndarray of shape (F, 3, 3)
        Board to camera, per frame.
    translations : ndarray of shape (F, 3)
        The board's top-left inner-corner origin in the camera frame, mm.
    corners : ndarray of shape (F, N, 2)
        The inner corners' observed pixels (:meth:`BoardFilm.corner_points` order).
    """

    video: Path
    lens: BoardLens
    rotations: np.ndarray
    translations: np.ndarray
    corners: np.ndarray


def board_lens_of(camera: PinholeCamera, width: int, height: int) -> BoardLens:
    """The renderer camera's lens in OpenCV's pinhole terms (``k1``, ``k2``, ``p1 = p2 = k3 = 0``)."""
    f = float(camera.principal_distance_px)
    return BoardLens("pinhole", (width, height), f, camera.aspect * f, camera.principal_point[0],
                     camera.principal_point[1], (camera.k1, camera.k2, 0.0, 0.0, 0.0))


def board_poses(film: BoardFilm) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the board's rotation (F, 3, 3) and origin (F, 3) mm in the camera frame (module notes)."""
    lens = board_lens_of(film.camera, film.width, film.height)
    board_w = film.columns * film.square_mm
    board_h = film.rows * film.square_mm
    half_w = film.width / (2.0 * lens.fx)  # half the field, normalised
    half_h = film.height / (2.0 * lens.fy)
    depth = board_w / (film.fill * 2.0 * half_w)
    phase = 2.0 * np.pi * np.arange(film.frames) / film.frames
    # How far the centre may go, normalised, keeping the tilted board inside the field.
    reach_x = max(half_w - 0.62 * board_w / depth, 0.0)
    reach_y = max(half_h - 0.62 * board_h / depth, 0.0)
    z = depth * (1.0 + 0.15 * np.sin(7.0 * phase))
    centre = np.column_stack([reach_x * np.sin(3.0 * phase) * z, reach_y * np.sin(2.0 * phase + 0.5) * z, z])
    angles = np.column_stack([35.0 * np.sin(5.0 * phase), 35.0 * np.cos(4.0 * phase), 10.0 * np.sin(phase)])
    rotations = Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
    offset = np.array([board_w / 2.0, board_h / 2.0, 0.0])
    translations = centre - np.einsum("fij,j->fi", rotations, offset)
    return rotations, translations


def _rays(lens: BoardLens, width: int, height: int) -> np.ndarray:
    """(H, W, 3) camera-frame rays ``(x, y, 1)`` of the pixel centres."""
    us, vs = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    ideal = lens.undistort(np.stack([us, vs], axis=-1))
    if not np.isfinite(ideal).all():
        raise InputError("render_board_video: the lens folds back inside the image; use a milder distortion")
    x = (ideal[..., 0] - lens.cx) / lens.fx
    y = (ideal[..., 1] - lens.cy) / lens.fy
    return np.stack([x, y, np.ones_like(x)], axis=-1)


def _triangle(s):
    """The integral of the square wave ``sign(sin(pi s))``: a triangle wave of period 2."""
    return 1.0 - np.abs(np.mod(s, 2.0) - 1.0)


def _filtered_wave(s, w, length: float):
    """``sign(sin(pi s))`` on ``[0, length]`` (0 outside) averaged over ``[s - w/2, s + w/2]``."""
    return (_triangle(np.clip(s + w / 2.0, 0.0, length)) - _triangle(np.clip(s - w / 2.0, 0.0, length))) / w


def _filtered_inside(s, w, low: float, high: float):
    """The fraction of ``[s - w/2, s + w/2]`` inside ``[low, high]``."""
    return np.clip((np.minimum(s + w / 2.0, high) - np.maximum(s - w / 2.0, low)) / w, 0.0, 1.0)


def _frame(film: BoardFilm, rays: np.ndarray, rotation: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """The board's brightness in one frame, float (H, W)."""
    normal = rotation[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        reach = (normal @ origin) / (rays @ normal)
    hit = rays * reach[..., None] - origin
    s = hit @ rotation[:, 0] / film.square_mm  # board coordinates in squares, from the top-left corner
    t = hit @ rotation[:, 1] / film.square_mm
    ws = np.abs(np.gradient(s, axis=1)) + np.abs(np.gradient(s, axis=0)) + 1e-6
    wt = np.abs(np.gradient(t, axis=1)) + np.abs(np.gradient(t, axis=0)) + 1e-6
    # The pattern c = +1 on black, -1 on white is -1 + I(s) I(t) (1 + S(s) S(t)) with I the
    # squares' extent and S the square wave: two separable products, so its box filter is exact.
    squares = _filtered_inside(s, ws, 0.0, film.columns) * _filtered_inside(t, wt, 0.0, film.rows)
    checker = -1.0 + squares + _filtered_wave(s, ws, film.columns) * _filtered_wave(t, wt, film.rows)
    board = _filtered_inside(s, ws, -1.0, film.columns + 1.0) * _filtered_inside(t, wt, -1.0, film.rows + 1.0)
    on_board = (_WHITE + _BLACK) / 2.0 + (_BLACK - _WHITE) / 2.0 * checker
    return np.where(reach > 0, _ROOM * (1.0 - board) + board * on_board, _ROOM)


def render_board_video(film: BoardFilm, path) -> BoardTruth:
    """Write the lens video (module notes) and return its truth.

    Parameters
    ----------
    film : BoardFilm
    path : str or Path
        The video to write (``.mkv`` for FFV1).

    Returns
    -------
    BoardTruth
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lens = board_lens_of(film.camera, film.width, film.height)
    rotations, translations = board_poses(film)
    rays = _rays(lens, film.width, film.height)
    rng = np.random.default_rng(film.seed)
    points = film.corner_points()
    corners = np.empty((film.frames, len(points), 2))
    with VideoWriter(path, film.width, film.height, film.rate_hz, film.codec) as writer:
        for i, (rotation, origin) in enumerate(zip(rotations, translations)):
            image = _frame(film, rays, rotation, origin) + rng.normal(0.0, film.noise_sigma, rays.shape[:2])
            writer.write(np.clip(np.rint(image), 0, 255).astype(np.uint8))
            camera_frame = points @ rotation.T + origin
            ideal = camera_frame[:, :2] / camera_frame[:, 2:]
            corners[i] = lens.distort(ideal * [lens.fx, lens.fy] + [lens.cx, lens.cy])
    return BoardTruth(video=path, lens=lens, rotations=rotations, translations=translations, corners=corners)
