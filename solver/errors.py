"""The one exception family of cine3d.

Every error a user can cause is a :class:`Cine3dError`; its message is one
line saying what is wrong, where (file, line, frame, point) and what to do.
The command line prints that line and exits non-zero; anything else is a bug
and shows a traceback.
"""


class Cine3dError(Exception):
    """Base of every error cine3d raises on purpose."""


class InputError(Cine3dError, ValueError):
    """An argument has the wrong shape, type, or non-finite values."""


class CalibrationError(Cine3dError):
    """A DLT calibration cannot be made (too few, coplanar or ambiguous points)."""


class GeometryError(Cine3dError):
    """Degenerate geometry: collinear points, parallel rays, zero-length axes."""
