"""Calibration boards: the ``--board`` description and finding the board in a frame.

Syntax of ``cine3d lens --board`` (squares counted as printed, lengths in mm)::

    checker:COLSxROWS:SQUARE_MM                       e.g. checker:9x7:25
    charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT        e.g. charuco:8x6:30:22:DICT_5X5_100

``COLS`` × ``ROWS`` are the board's squares across and down (each ≥ 3); a
checkerboard's inner corners, which are what is measured, are one fewer each
way. ``DICT`` is one of OpenCV's predefined ArUco dictionaries
(``cv2.aruco.DICT_…``). A checkerboard must be seen whole; a ChArUco board
may be partly hidden (its corners are named by the markers).

:meth:`Board.detect` returns the board's points seen in one grey frame:
their board coordinates (mm, z = 0) and sub-pixel image positions.
Checkerboards: ``cv2.findChessboardCorners`` (the sector-based
``findChessboardCornersSB`` when it fails), then ``cv2.cornerSubPix`` with a
window of 0.45 × the smallest corner spacing seen, so the window never
reaches the next corner however tilted or small the squares are (a fixed
5 px window put corners 2–4 px off on squares 6 px wide).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np

from tracker.errors import ConfigError

__all__ = ["BOARD_SYNTAX", "Board", "parse_board"]

BOARD_SYNTAX = "checker:COLSxROWS:SQUARE_MM or charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT"

_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
_MIN_CHARUCO_CORNERS = 6


@dataclass(frozen=True)
class Board:
    """A calibration board (module notes).

    Attributes
    ----------
    kind : {"checker", "charuco"}
    columns, rows : int
        Squares across and down.
    square_mm : float
    marker_mm : float or None
        ChArUco only.
    dictionary : str or None
        ChArUco only: the ``cv2.aruco`` dictionary's name.
    """

    kind: str
    columns: int
    rows: int
    square_mm: float
    marker_mm: float | None = None
    dictionary: str | None = None

    @property
    def spec(self) -> str:
        """The ``--board`` text that describes this board."""
        text = f"{self.kind}:{self.columns}x{self.rows}:{self.square_mm:g}"
        return text if self.kind == "checker" else f"{text}:{self.marker_mm:g}:{self.dictionary}"

    @property
    def inner_corners(self) -> tuple[int, int]:
        """(across, down): the chessboard corners between squares."""
        return self.columns - 1, self.rows - 1

    def corner_points(self) -> np.ndarray:
        """ndarray of shape (N, 3): every inner corner on the board, mm, row by row from the top left."""
        across, down = self.inner_corners
        cols, rows = np.meshgrid(np.arange(1, across + 1), np.arange(1, down + 1))
        return np.column_stack([cols.ravel(), rows.ravel(), np.zeros(cols.size)]) * self.square_mm

    def detect(self, grey: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The board's points seen in one frame.

        Parameters
        ----------
        grey : ndarray of shape (H, W), uint8

        Returns
        -------
        (object_points, image_points) or None
            ``(N, 3)`` float32 board coordinates, mm, and ``(N, 2)`` float32
            pixels; None when the board is not found.
        """
        if self.kind == "charuco":
            return self._detect_charuco(grey)
        size = self.inner_corners
        found, corners = cv2.findChessboardCorners(
            grey, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK)
        if not found:
            found, corners = cv2.findChessboardCornersSB(grey, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not found:
                return None
        grid = corners.reshape(size[1], size[0], 2)
        spacing = min(np.linalg.norm(np.diff(grid, axis=0), axis=-1).min(),
                      np.linalg.norm(np.diff(grid, axis=1), axis=-1).min())
        half = max(2, int(0.45 * spacing))
        corners = cv2.cornerSubPix(grey, np.ascontiguousarray(corners, dtype=np.float32), (half, half), (-1, -1),
                                   _SUBPIX)
        return self.corner_points().astype(np.float32), corners.reshape(-1, 2)

    def _charuco(self):
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        board = cv2.aruco.CharucoBoard((self.columns, self.rows), self.square_mm, self.marker_mm, dictionary)
        return board, cv2.aruco.CharucoDetector(board)

    def _detect_charuco(self, grey: np.ndarray):
        board, detector = self._charuco()
        corners, ids, _, _ = detector.detectBoard(grey)
        if ids is None or len(ids) < _MIN_CHARUCO_CORNERS:
            return None
        points = np.asarray(board.getChessboardCorners(), dtype=np.float32)[ids.reshape(-1)]
        return points, np.asarray(corners, dtype=np.float32).reshape(-1, 2)


_SQUARES = re.compile(r"^(\d+)[xX](\d+)$")


def _length(text: str, what: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise ConfigError(f"--board {spec}: {what} {text!r} is not a length in mm > 0; the syntax is {BOARD_SYNTAX}")
    return value


def parse_board(spec: str) -> Board:
    """The :class:`Board` a ``--board`` text describes (module notes).

    Raises
    ------
    ConfigError
        Text that is not of the syntax, fewer than 3 squares a side, a
        length ≤ 0, a marker not smaller than its square, an unknown
        dictionary (each named, with the syntax).
    """
    parts = spec.split(":")
    kind = parts[0].lower()
    expected = {"checker": 3, "charuco": 5}.get(kind)
    if expected is None or len(parts) != expected:
        raise ConfigError(f"--board {spec}: the syntax is {BOARD_SYNTAX} (e.g. checker:9x7:25)")
    squares = _SQUARES.match(parts[1])
    if squares is None or min(int(squares[1]), int(squares[2])) < 3:
        raise ConfigError(f"--board {spec}: {parts[1]!r} must be COLSxROWS squares, each at least 3 (e.g. 9x7)")
    columns, rows = int(squares[1]), int(squares[2])
    square = _length(parts[2], "the square", spec)
    if kind == "checker":
        return Board("checker", columns, rows, square)
    marker = _length(parts[3], "the marker", spec)
    if marker >= square:
        raise ConfigError(f"--board {spec}: the marker ({marker:g} mm) must be smaller than the square ({square:g} mm)")
    name = parts[4].upper()
    if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        raise ConfigError(f"--board {spec}: {parts[4]!r} is not an OpenCV ArUco dictionary (e.g. DICT_5X5_100)")
    return Board("charuco", columns, rows, square, marker, name)
