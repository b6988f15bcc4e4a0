"""Control-point identification for a camera whose lens is known.

The identification search (:func:`tracker.identify.identify.identify_control_points`)
tests assignments by how well a linear DLT fits them, which a strong lens
defeats: on an action camera the right assignment leaves 0.5 px and a
mirrored one 0.65 px, and the search rightly refuses to choose.
:func:`identify_through_lens` runs it on the candidates undistorted to ideal
pixels (where the DLT holds) and hands back the result in observed pixels:
``uv`` distorted back (exact to 1e-9 px), the person's placed points kept as
given, and the camera carrying the lens, so that projecting with it lands on
the observed pixels as every consumer expects. Residuals and RMS figures
stay those of the ideal pixels.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping

import numpy as np

from solver.dlt import DLTCamera
from tracker.identify.identify import identify_control_points

__all__ = ["identify_through_lens"]


def identify_through_lens(image_points, structure, *, lens, fixed: Mapping[str, tuple[float, float]] | None = None,
                          **options):
    """:func:`identify_control_points` on ideal pixels, the result in observed pixels (module notes).

    Parameters
    ----------
    image_points : array_like of shape (N, 2)
        Candidate bead positions, observed px.
    structure : Structure
    lens : BoardLens or LensDistortion
        Anything with ``distort`` / ``undistort`` of pixel arrays.
    fixed : mapping of str to (u, v), optional
        A person's placements, observed px (``(nan, nan)``: not visible).
    **options
        Passed to :func:`identify_control_points`.

    Returns
    -------
    Identification
        ``image_index`` into ``image_points`` as given.
    """
    observed = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    ideal = lens.undistort(observed)
    usable = np.flatnonzero(np.isfinite(ideal).all(axis=1))  # a candidate beyond the lens's field is no bead
    placed = None if fixed is None else {name: tuple(lens.undistort(np.asarray(uv, dtype=np.float64)))
                                         for name, uv in fixed.items()}
    found = identify_control_points(ideal[usable], structure, fixed=placed, **options)
    uv = lens.distort(found.uv)
    if fixed is not None:
        for i, name in enumerate(found.names):
            if found.manual[i] and name in fixed:
                uv[i] = fixed[name]
    index = np.where(found.image_index >= 0, usable[np.maximum(found.image_index, 0)], -1)
    camera = DLTCamera(coefficients=found.camera.coefficients, residuals=found.camera.residuals,
                       conditioning=found.camera.conditioning, distortion=lens)
    return dataclasses.replace(found, uv=uv, camera=camera, image_index=index)
