"""The calibration structure and its own frame (thesis section IV, Tables 1-3).

The thesis measures the 12 control points in a laboratory frame (Table 1),
takes control point #6 as origin, the x axis toward #5 and the z axis along
``r5/6 x r8/6`` (so #8 lies in the x-y plane, on the +y side), and expresses
every point in that frame (Table 3). :func:`structure_frame` does this for any
structure; :data:`THESIS_STRUCTURE` is Table 3 as printed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.errors import GeometryError, InputError

__all__ = ["Structure", "THESIS_STRUCTURE", "structure_frame", "structure_axes"]

#: Relative length below which an axis vector counts as zero.
_AXIS_TOL = 1e-9


def _vector_indices(count: int, **indices: int) -> None:
    for name, value in indices.items():
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
            raise InputError(
                f"structure_frame: {name} must be an integer point index, got {value!r}."
            )
        if not 0 <= value < count:
            raise InputError(
                f"structure_frame: {name}={value} is outside 0..{count - 1} "
                "(indices are 0-based: the thesis's #6, #5, #8 are 5, 4, 7)."
            )
    if len(set(int(v) for v in indices.values())) != len(indices):
        raise InputError(
            f"structure_frame: origin, x_axis and plane must be three different "
            f"points, got {tuple(indices.values())}."
        )


def structure_axes(lab_points, origin: int, x_axis: int, plane: int) -> np.ndarray:
    """Unit axes of the structure frame expressed in the lab frame.

    Parameters
    ----------
    lab_points : array_like of shape (N, 3)
        Control points in the laboratory frame (any length unit).
    origin, x_axis, plane : int
        0-based indices: the origin point, the point on the +x axis, and a
        point in the x-y plane on the +y side.

    Returns
    -------
    ndarray of shape (3, 3)
        Rows ``l, m, n``: unit x, y, z axes (lab coordinates), a right-handed
        orthonormal triad with ``n = (r_x x r_p) / |r_x x r_p|`` and
        ``m = n x l``.

    Raises
    ------
    InputError
        Wrong shape, non-finite coordinates of the three points, bad indices.
    GeometryError
        The x-axis point coincides with the origin, or the three points are
        collinear.
    """
    lab = np.asarray(lab_points, dtype=np.float64)
    if lab.ndim != 2 or lab.shape[1] != 3:
        raise InputError(
            f"structure_frame: lab_points must have shape (N, 3), got {lab.shape}."
        )
    _vector_indices(lab.shape[0], origin=origin, x_axis=x_axis, plane=plane)
    chosen = lab[[origin, x_axis, plane]]
    if not np.isfinite(chosen).all():
        raise InputError(
            f"structure_frame: points {origin}, {x_axis}, {plane} (origin, x axis, "
            "plane) must have finite coordinates."
        )
    to_x = chosen[1] - chosen[0]
    to_plane = chosen[2] - chosen[0]
    size = max(np.linalg.norm(to_x), np.linalg.norm(to_plane))
    length = np.linalg.norm(to_x)
    if size == 0.0 or length <= _AXIS_TOL * size:
        raise GeometryError(
            f"structure_frame: x-axis point {x_axis} coincides with origin "
            f"point {origin}; choose two distinct points."
        )
    normal = np.cross(to_x, to_plane)
    normal_length = np.linalg.norm(normal)
    if normal_length <= _AXIS_TOL * size * size:
        raise GeometryError(
            f"structure_frame: points {origin}, {x_axis}, {plane} are collinear, "
            "so they do not define a plane; choose a plane point off the x axis."
        )
    unit_x = to_x / length
    unit_z = normal / normal_length
    unit_y = np.cross(unit_z, unit_x)
    return np.stack([unit_x, unit_y, unit_z])


def structure_frame(lab_points, origin: int, x_axis: int, plane: int) -> np.ndarray:
    """Express lab-frame points in the calibration-structure frame (Table 1 -> 3).

    Parameters
    ----------
    lab_points : array_like of shape (N, 3)
        Points in the laboratory frame (cm for the thesis). NaN rows other than
        the three defining points stay NaN.
    origin : int
        0-based index of the origin point (thesis: #6, i.e. 5).
    x_axis : int
        0-based index of the point on the +x axis (thesis: #5, i.e. 4).
    plane : int
        0-based index of a point in the x-y plane, +y side (thesis: #8, i.e. 7).

    Returns
    -------
    ndarray of shape (N, 3)
        ``X = r . l``, ``Y = r . m``, ``Z = r . n`` with ``r`` the vector from
        the origin point, in the lab frame's length unit.

    Raises
    ------
    InputError, GeometryError
        See :func:`structure_axes`.
    """
    axes = structure_axes(lab_points, origin, x_axis, plane)
    lab = np.asarray(lab_points, dtype=np.float64)
    return (lab - lab[origin]) @ axes.T


@dataclass(frozen=True, eq=False)
class Structure:
    """A calibration structure: named control points in its own frame.

    Parameters
    ----------
    names : tuple of str, length M
        Unique point names (``"CP1"`` ... ``"CP12"`` for the default).
    points : ndarray of shape (M, 3)
        Coordinates in the structure frame, finite, in ``unit``.
    unit : str, optional
        Length unit of ``points`` (default ``"cm"``).

    Raises
    ------
    InputError
        Names not unique or not matching the number of points, points not
        finite, fewer than 6 points, or all points coplanar.
    """

    names: tuple[str, ...]
    points: np.ndarray
    unit: str = "cm"

    def __post_init__(self) -> None:
        names = tuple(str(name) for name in self.names)
        points = np.array(self.points, dtype=np.float64, copy=True)
        if points.ndim != 2 or points.shape[1] != 3:
            raise InputError(
                f"Structure: points must have shape (M, 3), got {points.shape}."
            )
        if len(names) != points.shape[0]:
            raise InputError(
                f"Structure: {len(names)} names for {points.shape[0]} points; "
                "give one name per point."
            )
        if len(set(names)) != len(names):
            duplicates = sorted({n for n in names if names.count(n) > 1})
            raise InputError(f"Structure: duplicate point names {duplicates}.")
        if not np.isfinite(points).all():
            raise InputError("Structure: every control point needs finite x, y, z.")
        if points.shape[0] < 6:
            raise InputError(
                f"Structure: {points.shape[0]} points, the DLT needs at least 6."
            )
        singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
        if singular[0] == 0.0 or singular[2] < 1e-6 * singular[0]:
            raise InputError(
                "Structure: the control points are coplanar; the DLT needs "
                "points off a single plane."
            )
        points.setflags(write=False)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "points", points)

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """0-based index of the point called ``name``.

        Raises
        ------
        InputError
            If no point has that name.
        """
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(
                f"Structure: no control point named {name!r}; names are "
                f"{', '.join(self.names)}."
            ) from None


#: Table 3 of the thesis as printed: control points relative to #6 in the
#: structure frame, cm. (Recomputing from Table 1 agrees within 0.0066 cm.)
THESIS_STRUCTURE = Structure(
    names=tuple(f"CP{i}" for i in range(1, 13)),
    points=np.array([
        [17.56, 0.01, 16.97],
        [35.10, 17.73, 16.79],
        [0.10, 17.70, 17.01],
        [17.11, 35.13, 17.02],
        [35.02, 0.00, 0.00],
        [0.00, 0.00, 0.00],
        [34.53, 35.31, -0.12],
        [-0.99, 34.98, 0.00],
        [17.91, 3.22, -46.54],
        [32.09, 17.66, -46.63],
        [3.46, 17.57, -46.70],
        [17.75, 32.00, -46.49],
    ]),
    unit="cm",
)
