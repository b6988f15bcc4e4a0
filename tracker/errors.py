"""Errors of the pixel side: videos, lights, files a person wrote."""

import math
from dataclasses import fields

from solver.errors import CalibrationError, Cine3dError, InputError

__all__ = [
    "Cine3dError",
    "InputError",
    "CalibrationError",
    "VideoError",
    "TimingError",
    "CorrectionsError",
    "ConfigError",
    "OutputError",
    "check_positive_fields",
]


class VideoError(Cine3dError):
    """A video is missing, empty, truncated or cannot be decoded."""


class TimingError(Cine3dError):
    """The timing lights cannot be found or read, or cameras share no time."""


class CorrectionsError(Cine3dError):
    """A corrections file row is malformed (file, line and reason in the message)."""


class ConfigError(Cine3dError):
    """A structure CSV, JCA TOML or option value is malformed."""


class OutputError(Cine3dError):
    """The output folder cannot be written."""


def check_positive_fields(params) -> None:
    """Raise :class:`ConfigError` unless every field of the dataclass ``params`` is a finite number > 0.

    For parameter classes whose every field is a count, length or fraction;
    the message names the class and the field.
    """
    for f in fields(params):
        value = getattr(params, f.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise ConfigError(f"{type(params).__name__}.{f.name} is {value!r}; give a positive number.")
