"""Errors of the pixel side: videos, lights, files a person wrote."""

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
