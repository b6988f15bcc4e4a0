"""cine3d solver: the thesis's photogrammetry as pure numpy/scipy math.

Coordinates in, coordinates out: no files, no printing, no pixels. Pixel
coordinates follow SPEC.md section 2 (``u`` right, ``v`` down, centre of the
top-left pixel at (0, 0)); object coordinates are in the calibration
structure's frame and unit (cm for the default structure).
"""

from solver.dlt import DLTCamera, calibrate_dlt, project
from solver.errors import CalibrationError, Cine3dError, GeometryError, InputError
from solver.intersection import Intersection, intersect, propagate_pixel_noise
from solver.structure import THESIS_STRUCTURE, Structure, structure_axes, structure_frame
from solver.validation import (
    LeaveOutResult,
    LeaveOutSummary,
    VectorMagnitudeResult,
    leave_out_combinations,
    leave_out_validation,
    radius_of_error,
    vector_magnitude_test,
)
from solver.timematch import common_time_base, time_match
from solver.filtering import butterworth_filter, residual_analysis, residual_analysis_cutoff
from solver.jca import AnkleAngles, JCAParams, ankle_angles

__all__ = [
    # errors (solver/errors.py)
    "CalibrationError",
    "Cine3dError",
    "GeometryError",
    "InputError",
    # DLT, eq. (1)-(2)
    "DLTCamera",
    "calibrate_dlt",
    "project",
    # intersection, eq. (5)
    "Intersection",
    "intersect",
    "propagate_pixel_noise",
    # calibration structure, Tables 1-3
    "Structure",
    "THESIS_STRUCTURE",
    "structure_axes",
    "structure_frame",
    # validation, section VI
    "LeaveOutResult",
    "LeaveOutSummary",
    "VectorMagnitudeResult",
    "leave_out_combinations",
    "leave_out_validation",
    "radius_of_error",
    "vector_magnitude_test",
    # time matching (TMAT01)
    "common_time_base",
    "time_match",
    # filtering
    "butterworth_filter",
    "residual_analysis",
    "residual_analysis_cutoff",
    # joint coordinate analysis, section V
    "AnkleAngles",
    "JCAParams",
    "ankle_angles",
]
