"""What the identification returns: candidates and the identified control points."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.dlt import DLTCamera


# --------------------------------------------------------------------------
# Identification: results
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Candidate:
    """One refined assignment of image points to structure points.

    Attributes
    ----------
    assignment : tuple of int, length M
        Index into the image points for each structure point, -1 unmatched.
    rms : float
        RMS residual in px on the winner's footing: ``sqrt((cost - g^2 u_w) /
        n_w)`` with ``u_w``, ``n_w`` the winner's unmatched and matched counts,
        so a structure point this assignment leaves unmatched counts as off
        by the gate ``g``. For the winner it is its plain DLT RMS.
    fit_rms : float
        Plain DLT RMS over this assignment's own matched points, px.
    n_matched : int
        Number of structure points matched.
    differences : str
        How it differs from the winner, e.g. ``"CP1<->CP3, CP2->CP4->CP2"``
        (empty for the winner).
    """

    assignment: tuple[int, ...]
    rms: float
    fit_rms: float
    n_matched: int
    differences: str


@dataclass(frozen=True, eq=False)
class Identification:
    """Which image point is which control point, and the camera it implies.

    Attributes
    ----------
    names : tuple of str, length M
        The structure's point names (``CP1`` ... ``CP12`` for the default).
    uv : ndarray of shape (M, 2)
        Image position of each structure point, px; NaN where not found.
    camera : DLTCamera
        Fitted by :func:`solver.dlt.calibrate_dlt` to the matched points; its
        ``residuals`` (M,) are per control point, px, NaN where unmatched.
    rms : float
        RMS of the matched points' residuals, px.
    runner_up_rms : float
        The best conflicting assignment's RMS on the winner's footing (see
        :attr:`Candidate.rms`), px; at most the final gate, and the gate when
        the search found no conflicting assignment.
    matched : ndarray of shape (M,), bool
        True where the structure point was found.
    manual : ndarray of shape (M,), bool
        True where the position came from ``fixed`` (the corrections file).
    image_index : ndarray of shape (M,), int
        Index into the ``image_points`` given, -1 where unmatched or manual.
    candidates : tuple of Candidate
        The winner first, then the best distinct alternatives (for the report).
    """

    names: tuple[str, ...]
    uv: np.ndarray
    camera: DLTCamera
    rms: float
    runner_up_rms: float
    matched: np.ndarray
    manual: np.ndarray
    image_index: np.ndarray
    candidates: tuple[Candidate, ...]

    @property
    def residuals(self) -> np.ndarray:
        """ndarray of shape (M,): per control point DLT residual, px (NaN unmatched)."""
        return self.camera.residuals
