"""cine3d solver: the thesis's photogrammetry as pure numpy/scipy math.

Coordinates in, coordinates out: no files, no printing, no pixels. Pixel
coordinates follow SPEC.md section 2 (``u`` right, ``v`` down, centre of the
top-left pixel at (0, 0)); object coordinates are in the calibration
structure's frame and unit (cm for the default structure).
"""

# DLT, eq. (1)-(2), one camera and a batch of candidate cameras
from solver.dlt import DLTCamera, calibrate_dlt, project
from solver.dlt_batch import DLTBatch, fit_dlt_batch, project_batch, right_handed
# lens distortion
from solver.lens import LensDistortion
from solver.distortion import LensFit, calibrate_distorted, fit_lens
from solver.board_lens import BoardLens, BoardLensFit, calibrate_through_lens
# epipolar geometry of two DLT cameras
from solver.epipolar import distance_to_line, epipolar_line, fundamental_matrix
# errors
from solver.errors import CalibrationError, Cine3dError, GeometryError, InputError
# intersection, eq. (5), and its uncertainty
from solver.intersection import Intersection, intersect, outlier_rays
from solver.uncertainty import propagate_pixel_noise
# rays: outliers and pixel noise
from solver.rays import calibration_noise, detection_noise
# calibration structure, Tables 1-3
from solver.structure import THESIS_STRUCTURE, Structure, structure_axes, structure_frame
# validation, section VI
from solver.validation import (
    LeaveOutResult,
    LeaveOutSummary,
    VectorMagnitudeResult,
    leave_out_combinations,
    leave_out_validation,
    radius_of_error,
    vector_magnitude_test,
)
# the time of an image row of a rolling-shutter frame
from solver.rolling_shutter import reference_row, row_time_offset_s
# time matching (TMAT01)
from solver.timematch import common_time_base, time_match
# filtering
from solver.filtering import butterworth_filter, residual_analysis, residual_analysis_cutoff
# joint coordinate analysis, section V
from solver.jca import AnkleAngles, JCAParams, ankle_angles

__all__ = [
    "AnkleAngles",
    "BoardLens",
    "BoardLensFit",
    "CalibrationError",
    "Cine3dError",
    "DLTBatch",
    "DLTCamera",
    "GeometryError",
    "InputError",
    "Intersection",
    "JCAParams",
    "LeaveOutResult",
    "LeaveOutSummary",
    "LensDistortion",
    "LensFit",
    "Structure",
    "THESIS_STRUCTURE",
    "VectorMagnitudeResult",
    "ankle_angles",
    "butterworth_filter",
    "calibrate_distorted",
    "calibrate_dlt",
    "calibrate_through_lens",
    "calibration_noise",
    "common_time_base",
    "detection_noise",
    "distance_to_line",
    "epipolar_line",
    "fit_dlt_batch",
    "fit_lens",
    "fundamental_matrix",
    "intersect",
    "leave_out_combinations",
    "leave_out_validation",
    "outlier_rays",
    "project",
    "project_batch",
    "propagate_pixel_noise",
    "radius_of_error",
    "reference_row",
    "residual_analysis",
    "residual_analysis_cutoff",
    "right_handed",
    "row_time_offset_s",
    "structure_axes",
    "structure_frame",
    "time_match",
    "vector_magnitude_test",
]
