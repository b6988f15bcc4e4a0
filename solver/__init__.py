"""cine3d solver: the thesis's photogrammetry as pure numpy/scipy math.

Coordinates in, coordinates out: no files, no printing, no pixels. Pixel
coordinates follow SPEC.md section 2 (``u`` right, ``v`` down, centre of the
top-left pixel at (0, 0)); object coordinates are in the calibration
structure's frame and unit (cm for the default structure).
"""

import importlib

#: Public name → the module that defines it. Imported on first use (PEP 562), so
#: a process that needs one module (a camera's worker) does not pay for all.
_EXPORTS = {
    # DLT, eq. (1)-(2)
    "DLTCamera": "solver.dlt",
    "calibrate_dlt": "solver.dlt",
    "project": "solver.dlt",
    # lens distortion
    "LensDistortion": "solver.lens",
    "LensFit": "solver.distortion",
    "calibrate_distorted": "solver.distortion",
    "fit_lens": "solver.distortion",
    # errors
    "CalibrationError": "solver.errors",
    "Cine3dError": "solver.errors",
    "GeometryError": "solver.errors",
    "InputError": "solver.errors",
    # intersection, eq. (5)
    "Intersection": "solver.intersection",
    "intersect": "solver.intersection",
    "propagate_pixel_noise": "solver.intersection",
    # rays: outliers and pixel noise
    "calibration_noise": "solver.rays",
    "detection_noise": "solver.rays",
    "outlier_rays": "solver.rays",
    # calibration structure, Tables 1-3
    "THESIS_STRUCTURE": "solver.structure",
    "Structure": "solver.structure",
    "structure_axes": "solver.structure",
    "structure_frame": "solver.structure",
    # validation, section VI
    "LeaveOutResult": "solver.validation",
    "LeaveOutSummary": "solver.validation",
    "VectorMagnitudeResult": "solver.validation",
    "leave_out_combinations": "solver.validation",
    "leave_out_validation": "solver.validation",
    "radius_of_error": "solver.validation",
    "vector_magnitude_test": "solver.validation",
    # time matching (TMAT01)
    "common_time_base": "solver.timematch",
    "time_match": "solver.timematch",
    # filtering
    "butterworth_filter": "solver.filtering",
    "residual_analysis": "solver.filtering",
    "residual_analysis_cutoff": "solver.filtering",
    # joint coordinate analysis, section V
    "AnkleAngles": "solver.jca",
    "JCAParams": "solver.jca",
    "ankle_angles": "solver.jca",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
