"""File formats of cine3d, one module per format family.

* :mod:`~tracker.formats.atomic` — write whole or not at all.
* :mod:`~tracker.formats.csv_rows` — the rows, decimals and checks the CSV
  outputs share; :mod:`~tracker.formats.timestamps_csv`,
  :mod:`~tracker.formats.tracks2d_csv`, :mod:`~tracker.formats.points3d_csv`,
  :mod:`~tracker.formats.angles_csv` — ``timestamps.csv``, ``tracks2d.csv``,
  ``points3d.csv``, ``angles.csv``, read and written as the
  :mod:`tracker.artefacts` types.
* :mod:`~tracker.formats.trc` — ``points3d.trc`` (OpenSim).
* :mod:`~tracker.formats.scan_npz` — the scan cache ``stages/<camera>.scan.npz``;
  :mod:`~tracker.formats.stage_npz` — the caches of the stages after it
  (``stages/<camera>.tracks.npz``, ``stages/calibration.npz``).
* :mod:`~tracker.formats.output_set` — a run's outputs switched in as one set.
* :mod:`~tracker.formats.calibration_json` — ``calibration.json``.
* :mod:`~tracker.formats.c3d` — ``points3d.c3d`` (through ezc3d).
* :mod:`~tracker.formats.structure_csv` — a structure's ``name,x,y,z``.
* :mod:`~tracker.formats.jca_toml` — the JCA file.
* :mod:`~tracker.formats.lens_json` — a lens file ``LENS.json`` (``cine3d lens``).

The user-facing description of every file is ``docs/files.md``. Importing
this package imports only the light modules; the C3D writer loads ezc3d
when it is called.
"""

from tracker.formats.atomic import atomic_open, atomic_path, atomic_write_bytes, atomic_write_text
from tracker.formats.c3d import write_points_c3d
from tracker.formats.calibration_json import (
    Calibration,
    CameraCalibration,
    calibration_from_json,
    calibration_to_json,
    read_calibration_json,
    write_calibration_json,
)
from tracker.formats.jca_toml import JCAConfig, parse_jca_toml, read_jca_toml
from tracker.formats.lens_json import LensFile, read_lens_json, write_lens_json
from tracker.formats.structure_csv import read_structure_csv, write_structure_csv
from tracker.formats.angles_csv import ANGLE_NAMES, read_angles_csv, write_angles_csv
from tracker.formats.points3d_csv import read_points3d_csv, write_points3d_csv
from tracker.formats.scan_npz import CacheMiss, ScanCache
from tracker.formats.timestamps_csv import read_timestamps_csv, write_timestamps_csv
from tracker.formats.tracks2d_csv import read_tracks2d_csv, write_tracks2d_csv
from tracker.formats.trc import write_points_trc

__all__ = [
    "atomic_open",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "write_points_c3d",
    "write_points_trc",
    "CacheMiss",
    "ScanCache",
    "Calibration",
    "CameraCalibration",
    "calibration_from_json",
    "calibration_to_json",
    "read_calibration_json",
    "write_calibration_json",
    "JCAConfig",
    "parse_jca_toml",
    "read_jca_toml",
    "LensFile",
    "read_lens_json",
    "write_lens_json",
    "read_structure_csv",
    "write_structure_csv",
    "ANGLE_NAMES",
    "read_angles_csv",
    "read_points3d_csv",
    "read_timestamps_csv",
    "read_tracks2d_csv",
    "write_angles_csv",
    "write_points3d_csv",
    "write_timestamps_csv",
    "write_tracks2d_csv",
]
