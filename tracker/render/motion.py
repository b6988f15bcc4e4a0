"""Rigid bodies moving along smooth trajectories, and the targets fixed on them.

A body's pose at clock time ``t`` maps body coordinates to object (structure)
coordinates: ``X = R(t) @ x_body + p(t)``. The trajectory is given by
keyframes — times, translations ``p`` (cm) and rotation vectors (rad, axis
times angle, object frame) — joined by clamped cubic splines (zero velocity at
both ends) per component; before the first and after the last keyframe the
body stands still. The keyframe arrays are all that is stored, so a trajectory
rebuilt from them (e.g. from ``truth.npz``) gives bit-identical positions.
Interpolating rotation vectors component-wise is smooth and exact at the
keyframes; with keyframes a few tens of milliseconds apart and angles under
about 30° it stays within a small fraction of a degree of any smooth
rotation through them.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from tracker.errors import InputError

__all__ = ["Trajectory", "RigidBody", "Target", "target_positions", "body_poses"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Keyframed pose of a rigid body.

    Parameters
    ----------
    times : array_like of shape (K,)
        Strictly increasing keyframe times, s on the clock (K >= 2).
    translations : array_like of shape (K, 3)
        Body origin in object coordinates at each keyframe, cm.
    rotvecs : array_like of shape (K, 3)
        Body orientation at each keyframe as a rotation vector (object frame), rad.
    """

    times: np.ndarray
    translations: np.ndarray
    rotvecs: np.ndarray
    _splines: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=float)
        trans = np.asarray(self.translations, dtype=float)
        rot = np.asarray(self.rotvecs, dtype=float)
        if times.ndim != 1 or len(times) < 2 or trans.shape != (len(times), 3) or rot.shape != (len(times), 3):
            raise InputError(f"Trajectory: need times (K,) with K >= 2, translations (K, 3), rotvecs (K, 3); got {times.shape}, {trans.shape}, {rot.shape}")
        if not np.all(np.diff(times) > 0):
            raise InputError("Trajectory: keyframe times must increase strictly; sort them and drop duplicates")
        if not (np.all(np.isfinite(trans)) and np.all(np.isfinite(rot)) and np.all(np.isfinite(times))):
            raise InputError("Trajectory: keyframes must be finite")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "translations", trans)
        object.__setattr__(self, "rotvecs", rot)
        splines = (CubicSpline(times, trans, bc_type="clamped"), CubicSpline(times, rot, bc_type="clamped"))
        object.__setattr__(self, "_splines", splines)

    @classmethod
    def still(cls, translation, rotvec=(0.0, 0.0, 0.0)) -> "Trajectory":
        """A body that never moves."""
        p = np.asarray(translation, dtype=float)
        r = np.asarray(rotvec, dtype=float)
        return cls(np.array([0.0, 1.0]), np.stack([p, p]), np.stack([r, r]))

    def pose(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Pose at clock times.

        Parameters
        ----------
        times : array_like of shape (T,)
            Clock times, s; clamped to the keyframe span.

        Returns
        -------
        rotations : ndarray of shape (T, 3, 3)
            Body -> object rotation matrices.
        translations : ndarray of shape (T, 3)
            Body origin in object coordinates, cm.
        """
        t = np.clip(np.atleast_1d(np.asarray(times, dtype=float)), self.times[0], self.times[-1])
        trans_spline, rot_spline = self._splines
        rotations = Rotation.from_rotvec(rot_spline(t)).as_matrix().reshape(len(t), 3, 3)
        return rotations, trans_spline(t)


@dataclass(frozen=True)
class RigidBody:
    """A named rigid body (e.g. "foot", "shank") and its trajectory."""

    name: str
    trajectory: Trajectory


@dataclass(frozen=True)
class Target:
    """A small bright target (pom-pom) fixed on a body.

    Parameters
    ----------
    name : str
        Target name (e.g. "A").
    body : str
        Name of the :class:`RigidBody` it sits on.
    local : tuple of 3 floats
        Position in the body frame, cm.
    diameter_cm : float, optional
        Physical diameter, cm (default 0.6: a 1/4 inch pom-pom).
    peak : float, optional
        Grey level it adds above the background when still (default 170).
    """

    name: str
    body: str
    local: tuple
    diameter_cm: float = 0.6
    peak: float = 170.0


def body_poses(bodies: Sequence[RigidBody], times) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every body's pose at ``times``: ``{name: (rotations (T,3,3), translations (T,3) cm)}``."""
    return {body.name: body.trajectory.pose(times) for body in bodies}


def target_positions(bodies: Sequence[RigidBody], targets: Sequence[Target], times) -> np.ndarray:
    """Object coordinates of every target at clock times.

    Parameters
    ----------
    bodies : sequence of RigidBody
    targets : sequence of Target, length n
    times : array_like of shape (T,)
        Clock times, s.

    Returns
    -------
    ndarray of shape (T, n, 3)
        Positions in the structure frame, cm.

    Raises
    ------
    InputError
        If a target names a body that is not given.
    """
    poses = body_poses(bodies, times)
    t = np.atleast_1d(np.asarray(times, dtype=float))
    out = np.empty((len(t), len(targets), 3))
    for index, target in enumerate(targets):
        if target.body not in poses:
            raise InputError(f"target {target.name!r} sits on body {target.body!r}, which the scene lacks; add the body or fix the name")
        rotations, translations = poses[target.body]
        out[:, index] = np.einsum("tij,j->ti", rotations, np.asarray(target.local, dtype=float)) + translations
    return out
