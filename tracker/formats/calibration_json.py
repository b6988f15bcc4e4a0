"""``calibration.json``: every camera's DLT calibration, readable by a person.

Layout (one section per camera, keyed by camera name)::

    {
      "format": "cine3d-calibration", "version": 1,
      "structure": {"unit": "cm", "points": {"CP1": [17.56, 0.01, 16.97], ...}},
      "cameras": {
        "cam1": {
          "coefficients": {"A": ..., "B": ..., ..., "L": ...},
          "rms_px": 0.041,
          "calibration_frames": 12,
          "identification": {"rms_px": 0.041, "runner_up_rms_px": 38.2},
          "control_points": {"CP1": {"u": 412.51, "v": 233.08, "residual_px": 0.03}, ...},
          "validation": {...named figures...},
          "lens": {"model": "DLT+k1", "terms": {"k1": -0.19}, "centre_px": [640.1, 511.7],
                   "scale_px": 2301.5, "rms_px_before": 0.29, "rms_px_after": 0.05,
                   "leave_out_rms_px": {"DLT": 0.31, "DLT+k1": 0.06, ...}},
          "shutter": {"model": "rolling", "readout_ms": 8.0, "source": "estimated", "estimated_ms": 8.0}
        }, ...
      }
    }

``null`` marks a missing value (a control point not seen, a residual not
computed); non-finite numbers never appear (JSON has none). ``validation``
is whatever the validation stage returns, kept generic: a mapping of names
to numbers, strings, lists (of numbers, ``null`` for NaN), nested mappings
or dataclasses (written as mappings of their fields). Reading turns lists of numbers back into float arrays with NaN.
``lens`` is the camera's lens model (``"DLT"``: the 11 coefficients alone, the
thesis's camera; ``"DLT+k1,..."``: with those distortion terms of
:mod:`solver.lens` about ``centre_px`` with scale ``scale_px``), the
control-point RMS before (11-coefficient DLT) and after, and the
leave-one-out figures that chose it (``"board"``: a lens file's model and
terms under ``board``, see :mod:`tracker.formats.lens_json`, given with
``process --lens``); reading rebuilds the distortion, so
``project`` and ``intersect`` with a read camera use the same lens.
``shutter`` is the camera's shutter model as the run used it (``"rolling"``
with its readout, or ``"global"``), where the readout came from (``given``
with ``process --rolling-shutter CAMERA=SECONDS``, ``estimated`` with
``auto``, ``default`` without the option) and the timing panel's estimate
(:func:`tracker.stages.shutter.shutter_record`); a camera without it has a
global shutter by default.
Floats are written with Python's shortest round-trip repr, so coefficients
survive a write/read exactly.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from solver.dlt import DLTCamera
from solver.board_lens import BoardLens
from solver.lens import TERMS, LensDistortion
from solver.structure import Structure
from tracker.errors import ConfigError, InputError
from tracker.formats.atomic import atomic_write_text
from tracker.formats.lens_json import lens_from_record

__all__ = [
    "COEFFICIENT_NAMES",
    "CameraCalibration",
    "Calibration",
    "calibration_to_json",
    "calibration_from_json",
    "write_calibration_json",
    "read_calibration_json",
]

COEFFICIENT_NAMES = ("A", "B", "C", "D", "E", "F", "G", "H", "J", "K", "L")
"""Equation (1)'s coefficients in order (the thesis skips I)."""

FORMAT = "cine3d-calibration"
VERSION = 1


@dataclass(frozen=True)
class CameraCalibration:
    """One camera's section of ``calibration.json``.

    Attributes
    ----------
    name : str
        Camera name (video file stem).
    camera : DLTCamera
        Coefficients and per-control-point residuals (pixels, NaN unused).
    image_points : ndarray of shape (M, 2)
        Image position of every structure point used, pixels; NaN missing.
    calibration_frames : int
        Number of static calibration frames averaged.
    runner_up_rms : float
        Identification margin: RMS (px) of the best *other* labelling of
        the control points; NaN when unknown.
    validation : dict
        Named validation figures (leave-out radius of error per point,
        mean, max, ...); free-form, see the module notes.
    lens : dict
        The lens model's figures (module notes); empty: not recorded.
    shutter : dict
        The shutter model and readout (module notes); empty: a global
        shutter by default.
    """

    name: str
    camera: DLTCamera
    image_points: np.ndarray
    calibration_frames: int = 0
    runner_up_rms: float = float("nan")
    validation: dict[str, Any] = field(default_factory=dict)
    lens: dict[str, Any] = field(default_factory=dict)
    shutter: dict[str, Any] = field(default_factory=dict)

    @property
    def rms(self) -> float:
        """RMS control-point residual, pixels."""
        return self.camera.rms


@dataclass(frozen=True)
class Calibration:
    """Every camera's calibration and the structure they were made with.

    Attributes
    ----------
    structure : Structure
    cameras : tuple of CameraCalibration
        In command-line order.
    """

    structure: Structure
    cameras: tuple[CameraCalibration, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise InputError(f"calibration: camera names {names} repeat; every camera needs its own name")

    @property
    def names(self) -> tuple[str, ...]:
        """Camera names in order."""
        return tuple(c.name for c in self.cameras)

    @property
    def dlt(self) -> tuple[DLTCamera, ...]:
        """The cameras' :class:`DLTCamera` in order (for ``intersect``)."""
        return tuple(c.camera for c in self.cameras)

    def camera(self, name: str) -> CameraCalibration:
        """The section of camera ``name``.

        Raises
        ------
        InputError
            If no camera has that name.
        """
        for section in self.cameras:
            if section.name == name:
                return section
        raise InputError(f"calibration has no camera {name!r}; cameras are {', '.join(self.names)}")


# ----------------------------------------------------------------- to JSON

def _number(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _jsonable(value: Any) -> Any:
    """Numpy, dataclasses and NaN to plain JSON values (NaN/inf -> None), recursively."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return _number(value)
    if value is None or isinstance(value, str):
        return value
    raise InputError(
        f"calibration validation figure {value!r} of type {type(value).__name__} cannot go into JSON; "
        "give numbers, strings, lists, dicts or dataclasses"
    )


def _camera_to_dict(section: CameraCalibration, structure: Structure) -> dict[str, Any]:
    m = len(structure.names)
    uv = np.asarray(section.image_points, dtype=float)
    if uv.shape != (m, 2):
        raise InputError(
            f"calibration of {section.name}: image_points have shape {uv.shape}, expected {(m, 2)} "
            "(one row per structure point)"
        )
    residuals = np.asarray(section.camera.residuals, dtype=float)
    if residuals.shape[0] == 0:
        residuals = np.full(m, np.nan)
    if residuals.shape != (m,):
        raise InputError(
            f"calibration of {section.name}: {residuals.shape[0]} residuals for {m} structure points"
        )
    return {
        "coefficients": {k: float(c) for k, c in zip(COEFFICIENT_NAMES, section.camera.coefficients)},
        "rms_px": _number(section.camera.rms),
        "calibration_frames": int(section.calibration_frames),
        "identification": {
            "rms_px": _number(section.camera.rms),
            "runner_up_rms_px": _number(section.runner_up_rms),
        },
        "control_points": {
            name: {"u": _number(uv[i, 0]), "v": _number(uv[i, 1]), "residual_px": _number(residuals[i])}
            for i, name in enumerate(structure.names)
        },
        "validation": _jsonable(section.validation),
        **({"lens": _jsonable(section.lens)} if section.lens else {}),
        **({"shutter": _jsonable(section.shutter)} if section.shutter else {}),
    }


def calibration_to_json(calibration: Calibration) -> str:
    """The text of ``calibration.json`` (indented, UTF-8, ends with a newline)."""
    structure = calibration.structure
    document = {
        "format": FORMAT,
        "version": VERSION,
        "structure": {
            "unit": getattr(structure, "unit", "cm"),
            "points": {
                name: [float(c) for c in point]
                for name, point in zip(structure.names, np.asarray(structure.points, dtype=float))
            },
        },
        "cameras": {c.name: _camera_to_dict(c, structure) for c in calibration.cameras},
    }
    return json.dumps(document, indent=2, allow_nan=False) + "\n"


# ----------------------------------------------------------------- from JSON

def _restore(value: Any) -> Any:
    """Lists of numbers/None back to float arrays with NaN, recursively."""
    if isinstance(value, dict):
        return {k: _restore(v) for k, v in value.items()}
    if isinstance(value, list):
        if value and _all_numbers(value):
            try:
                return np.array(_none_to_nan(value), dtype=float)
            except ValueError:  # ragged nesting stays a list
                pass
        return [_restore(v) for v in value]
    return value


def _all_numbers(value: Any) -> bool:
    if isinstance(value, list):
        return all(_all_numbers(v) for v in value)
    return value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))


def _none_to_nan(value: Any) -> Any:
    if isinstance(value, list):
        return [_none_to_nan(v) for v in value]
    return float("nan") if value is None else value


def _float(value: Any, where: str) -> float:
    if value is None:
        return float("nan")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} is {value!r}, not a number; fix calibration.json or re-run calibration")
    return float(value)


def _get(mapping: Any, key: str, where: str) -> Any:
    if not isinstance(mapping, dict) or key not in mapping:
        raise ConfigError(f"{where} lacks {key!r}; fix calibration.json or re-run calibration")
    return mapping[key]


def calibration_from_json(text: str, source: str = "calibration.json") -> Calibration:
    """Rebuild a :class:`Calibration` (with its :class:`DLTCamera` s) from JSON text.

    Raises
    ------
    ConfigError
        Invalid JSON, another format, or a missing or mistyped entry (named).
    """
    try:
        document = json.loads(text)
    except json.JSONDecodeError as err:
        raise ConfigError(f"{source}:{err.lineno}: not valid JSON ({err.msg}); re-run calibration") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise ConfigError(f"{source}: not a cine3d calibration (no \"format\": \"{FORMAT}\")")
    if document.get("version") != VERSION:
        raise ConfigError(f"{source}: calibration version {document.get('version')!r}, this cine3d reads {VERSION}")
    struct = _get(document, "structure", source)
    points = _get(struct, "points", f"{source} structure")
    if not isinstance(points, dict):
        raise ConfigError(f"{source}: structure.points must map point names to [x, y, z]")
    names = tuple(points)
    coordinates = np.array([[_float(c, f"{source} structure point {n}") for c in points[n]] for n in names])
    try:
        structure = Structure(names=names, points=coordinates, unit=str(struct.get("unit", "cm")))
    except InputError as err:
        raise ConfigError(f"{source}: {err}") from None

    cameras_doc = _get(document, "cameras", source)
    if not isinstance(cameras_doc, dict):
        raise ConfigError(f"{source}: cameras must map camera names to sections")
    sections = []
    for name, doc in cameras_doc.items():
        where = f"{source} camera {name}"
        coefficients_doc = _get(doc, "coefficients", where)
        coefficients = [_float(_get(coefficients_doc, k, f"{where} coefficients"), f"{where} {k}")
                        for k in COEFFICIENT_NAMES]
        cps = _get(doc, "control_points", where)
        uv = np.full((len(names), 2), np.nan)
        residuals = np.full(len(names), np.nan)
        for i, point in enumerate(names):
            entry = cps.get(point) if isinstance(cps, dict) else None
            if entry is None:
                continue
            uv[i] = [_float(entry.get("u"), f"{where} {point} u"), _float(entry.get("v"), f"{where} {point} v")]
            residuals[i] = _float(entry.get("residual_px"), f"{where} {point} residual_px")
        lens = doc.get("lens") or {}
        try:
            camera = DLTCamera.from_coefficients(coefficients, residuals, _distortion(lens, where))
        except InputError as err:
            raise ConfigError(f"{where}: {err}") from None
        identification = doc.get("identification") or {}
        sections.append(CameraCalibration(
            name=str(name),
            camera=camera,
            image_points=uv,
            calibration_frames=int(doc.get("calibration_frames", 0)),
            runner_up_rms=_float(identification.get("runner_up_rms_px"), f"{where} runner_up_rms_px"),
            validation=_restore(doc.get("validation") or {}),
            lens=lens,
            shutter=doc.get("shutter") or {},
        ))
    return Calibration(structure=structure, cameras=tuple(sections))


def _distortion(lens: dict, where: str) -> LensDistortion | BoardLens | None:
    """The :class:`LensDistortion` of a camera's ``lens`` section; None for the DLT alone."""
    if lens.get("model") == "board":  # a lens file's terms (process --lens): tracker.formats.lens_json
        return lens_from_record(_get(lens, "board", f"{where} lens"), f"{where} lens board")
    terms = lens.get("terms") or {}
    if not terms:
        return None
    unknown = sorted(set(terms) - set(TERMS))
    if unknown:
        raise ConfigError(f"{where} lens: unknown term(s) {', '.join(unknown)}; terms are {', '.join(TERMS)}")
    centre = _get(lens, "centre_px", f"{where} lens")
    if not isinstance(centre, list) or len(centre) != 2:
        raise ConfigError(f"{where} lens: centre_px must be [u, v]; fix calibration.json or re-run calibration")
    try:
        return LensDistortion(
            centre=tuple(_float(c, f"{where} lens centre_px") for c in centre),
            scale=_float(_get(lens, "scale_px", f"{where} lens"), f"{where} lens scale_px"),
            **{t: _float(v, f"{where} lens {t}") for t, v in terms.items()})
    except InputError as err:
        raise ConfigError(f"{where} lens: {err}") from None


def write_calibration_json(path: str | os.PathLike[str], calibration: Calibration) -> None:
    """Write ``calibration.json`` whole or not at all."""
    atomic_write_text(path, calibration_to_json(calibration))


def read_calibration_json(path: str | os.PathLike[str]) -> Calibration:
    """Read ``calibration.json`` (see :func:`calibration_from_json`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"cannot read {path}: {err.strerror}; re-run calibration") from err
    return calibration_from_json(text, source=str(path))
