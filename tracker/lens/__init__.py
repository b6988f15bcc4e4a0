"""One camera's lens from a board video (``cine3d lens``) and its use by ``process --lens``.

- :mod:`tracker.lens.board` — the ``--board`` syntax and finding the board in a frame;
- :mod:`tracker.lens.fit` — picking views and fitting OpenCV's pinhole or fisheye model;
- :mod:`tracker.lens.apply` — ``process --lens CAMERA=LENS.json``: checking the files
  against the run and calibrating a camera through its lens.
"""

from tracker.lens.board import BOARD_SYNTAX, Board, parse_board
from tracker.lens.fit import LensCalibration, LensOptions, calibrate_lens

__all__ = ["BOARD_SYNTAX", "Board", "parse_board", "LensCalibration", "LensOptions", "calibrate_lens"]
