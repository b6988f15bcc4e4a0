"""Ankle angles from the 3D trajectories (the thesis's program JCA).

The JCA file names which targets play the roles A, B, C (foot) and D, E, F
(shank) of the thesis's Figure 8. Angles are computed twice: from the
unfiltered trajectories, and from the filtered ones (the thesis's Figures
17–19 show both) — or, when the JCA file's ``[filter]`` gives its own
``cutoff_hz``, by low-passing the unfiltered angles at that cutoff.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from solver.errors import GeometryError, InputError
from solver.filtering import butterworth_filter
from solver.jca import AnkleAngles, ankle_angles
from tracker.errors import ConfigError
from tracker.artefacts import AnglesResult, Points3D

__all__ = ["AnglesResult", "FOOT_ROLES", "SHANK_ROLES", "compute_angles"]

FOOT_ROLES = ("A", "B", "C")
SHANK_ROLES = ("D", "E", "F")


def _body(points: np.ndarray, names: tuple[str, ...], roles, mapping, where: str) -> np.ndarray:
    """(T, 3, 3) positions of one body's three targets, rows in role order."""
    index = []
    for role in roles:
        target = mapping[role]
        if target not in names:
            raise ConfigError(
                f"{where}: role {role} names target {target!r}, which was not tracked "
                f"(targets: {', '.join(names) or 'none'}); use one of those names"
            )
        index.append(names.index(target))
    return points[:, index, :]


def compute_angles(points: Points3D, jca) -> AnglesResult:
    """Ankle angles of the JCA configuration ``jca`` (``tracker.formats.jca_toml.JCAConfig``)."""
    where = str(getattr(jca, "source", "the JCA file"))
    results = []
    for trajectory in (points.points, points.filtered):
        foot = _body(trajectory, points.names, FOOT_ROLES, jca.roles, where)
        shank = _body(trajectory, points.names, SHANK_ROLES, jca.roles, where)
        try:
            results.append(ankle_angles(foot, shank, jca.params))
        except GeometryError as error:
            raise GeometryError(f"{where}: {error}") from None
    unfiltered, filtered = results
    if jca.cutoff_hz is not None and len(points.times) > 1:
        filtered = _filter_angles(unfiltered, points.rate_hz, jca.cutoff_hz, where)
    return AnglesResult(points.times, unfiltered, filtered)


def _filter_angles(angles: AnkleAngles, rate_hz: float, cutoff_hz: float, where: str) -> AnkleAngles:
    """The JCA file's own cutoff: low-pass the unfiltered angles themselves."""
    columns = np.column_stack([angles.dorsi_plantar, angles.inversion_eversion, angles.medial_lateral])
    try:
        smooth = butterworth_filter(columns, rate_hz, cutoff_hz)
    except InputError as error:
        raise ConfigError(f"{where}: [filter] cutoff_hz: {error}") from None
    return dataclasses.replace(angles, dorsi_plantar=smooth[:, 0], inversion_eversion=smooth[:, 1],
                               medial_lateral=smooth[:, 2])
