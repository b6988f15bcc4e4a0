"""The ``CAMERA=VALUE`` options of ``process`` (``--lens``, ``--rolling-shutter``): which camera a value is for.

A camera is named by its video's file stem or by its 1-based position
among the videos. The module imports nothing heavy: the options are
checked before any worker starts.
"""

from __future__ import annotations

from typing import Sequence

from tracker.errors import ConfigError

__all__ = ["split_camera_value", "camera_index"]


def split_camera_value(option: str, value: str, form: str) -> tuple[str, str]:
    """``CAMERA=VALUE`` split at its first ``=``; a value without both parts is refused naming ``form``.

    Parameters
    ----------
    option : str
        The option, e.g. ``"--lens"``, for the message.
    value : str
        What the user gave.
    form : str
        The expected form and its meaning, e.g. ``"CAMERA=LENS.json (a camera's name or position, then its lens
        file)"``.

    Raises
    ------
    ConfigError
        No ``=``, or nothing before or after it.
    """
    camera, sep, rest = value.partition("=")
    if not sep or not camera or not rest:
        raise ConfigError(f"{option} {value}: give {form}")
    return camera, rest


def camera_index(option: str, value: str, camera: str, names: Sequence[str]) -> int:
    """The index in ``names`` of ``camera``, a name or a 1-based position.

    Raises
    ------
    ConfigError
        No such camera in the run (the cameras listed).
    """
    names = list(names)
    if camera in names:
        return names.index(camera)
    if camera.isdigit() and 1 <= int(camera) <= len(names):
        return int(camera) - 1
    raise ConfigError(f"{option} {value}: no camera {camera!r} in this run (cameras: {', '.join(names)}); "
                      "name a camera by its video's file stem or its position")
