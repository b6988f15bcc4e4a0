"""The DLT extended by lens distortion, fitted to the control points alone.

:func:`calibrate_distorted` fits the 11 coefficients of equation (1) together
with some of the distortion terms of :mod:`solver.lens` (``k1``, ``k2``,
``p1``, ``p2``) by nonlinear least squares on the observed pixels
(:func:`scipy.optimize.least_squares`, Levenberg-Marquardt), starting from the
linear DLT of :func:`solver.dlt.calibrate_dlt` and no distortion. The
distortion's centre and scale are the principal point and principal distance
of the DLT being fitted (its 3 x 3 part decomposed as ``K R``), as a pinhole
lens has them, so they move with the coefficients and are not extra unknowns.

Twelve control points give 24 equations for 11 + up to 4 unknowns, so whether
the extra terms help is decided by leave-one-out prediction
(:func:`fit_lens`): each control point is predicted by the camera fitted to the
others, for the 11-coefficient DLT and for each larger model in turn
(``k1``; ``k1, k2``; ``k1, k2, p1, p2``). A larger model is taken only if it
predicts better by a clear margin; one the points cannot determine (the fit
does not converge, its Jacobian is singular, too few points) is reported and
the smaller one kept. A camera without distortion therefore stays the
thesis's 11-coefficient DLT.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from solver.dlt import DLTCamera, calibrate_dlt, project
from solver.errors import CalibrationError, InputError
from solver.lens import TERMS, LensDistortion, displace

__all__ = ["MODELS", "LensFit", "calibrate_distorted", "fit_lens", "lens_residuals", "model_name"]

logger = logging.getLogger(__name__)

#: The models tried by :func:`fit_lens`, smallest first.
MODELS: tuple[tuple[str, ...], ...] = ((), ("k1",), ("k1", "k2"), ("k1", "k2", "p1", "p2"))

#: A larger model is taken when its leave-one-out RMS is below this fraction
#: of the smaller model's.
DEFAULT_MARGIN = 0.8

#: Singular-value ratio of the column-scaled Jacobian below which the fitted
#: terms are not determined by the points.
_DETERMINED_TOL = 1e-8

#: Equations beyond the unknowns a fit needs to be taken as determined.
_SPARE_EQUATIONS = 2


def model_name(terms) -> str:
    """``"DLT"`` for no terms, else ``"DLT+k1,k2"`` and so on."""
    return "DLT" + ("+" + ",".join(terms) if terms else "")


def _intrinsics(camera: DLTCamera) -> tuple[tuple[float, float], float]:
    """Principal point (px) and principal distance (px) of a DLT camera (:func:`_principal`)."""
    return _principal(camera.coefficients)


def _principal(coefficients) -> tuple[tuple[float, float], float]:
    """Principal point (px) and principal distance (px) of DLT coefficients ``A..L``.

    With ``M = K R`` the 3 x 3 part of ``P`` (rows ``m1, m2, m3``) and
    ``l = |m3|``: ``u0 = m1 . m3 / l^2``, ``v0 = m2 . m3 / l^2`` and the
    principal distances ``|m1 x m3| / l^2``, ``|m2 x m3| / l^2`` (the first
    includes the skew, ``sqrt(fx^2 + s^2)``); the scale is their mean.
    """
    a, b, c, _, e, f, g, h, j, k, _ = coefficients
    m1, m2, m3 = (a, b, c), (h, j, k), (e, f, g)
    norm = _dot(m3, m3)
    u0, v0 = _dot(m1, m3) / norm, _dot(m2, m3) / norm
    # |m x m3|^2 = |m|^2 |m3|^2 - (m . m3)^2
    fx = np.sqrt(max(_dot(m1, m1) * norm - _dot(m1, m3) ** 2, 0.0)) / norm
    fy = np.sqrt(max(_dot(m2, m2) * norm - _dot(m2, m3) ** 2, 0.0)) / norm
    return (u0, v0), float((fx + fy) / 2.0)


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _camera(params: np.ndarray, terms) -> DLTCamera:
    """The camera of coefficients ``params[:11]`` and ``terms`` ``params[11:]`` about its principal point."""
    linear = DLTCamera(coefficients=params[:11])
    centre, scale = _intrinsics(linear)
    lens = LensDistortion(centre, scale, **dict(zip(terms, params[11:])))
    return DLTCamera(coefficients=params[:11], distortion=lens)


def _residuals(params, terms, xyz, uv):
    """Predicted minus observed pixels, (2 N,): eq. (1), then the lens about the principal point.

    The same as ``project(_camera(params, terms), xyz) - uv``, without
    building the camera at every step of the fit.
    """
    a, b, c, d, e, f, g, h, j, k, l = params[:11]
    x, y, z = xyz.T
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        w = e * x + f * y + g * z + 1.0
        (u0, v0), scale = _principal(params[:11])
        xd, yd = displace(((a * x + b * y + c * z + d) / w - u0) / scale,
                          ((h * x + j * y + k * z + l) / w - v0) / scale,
                          **dict(zip(terms, params[11:])))
        out = np.column_stack([u0 + scale * xd, v0 + scale * yd]) - uv
    return np.where(np.isfinite(out), out, 1e6).ravel()  # a step into a degenerate camera


def _residuals_many(params, terms, xyz, uv):
    """:func:`_residuals` of P parameter vectors at once: (P, 2 N) from params (P, 11 + T)."""
    a, b, c, d, e, f, g, h, j, k, l = (params[:, i, None] for i in range(11))
    x, y, z = xyz.T
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        norm = e * e + f * f + g * g  # the principal point and distance of _principal
        u0 = (a * e + b * f + c * g) / norm
        v0 = (h * e + j * f + k * g) / norm
        fx = np.sqrt(np.maximum((a * a + b * b + c * c) * norm - (u0 * norm) ** 2, 0.0)) / norm
        fy = np.sqrt(np.maximum((h * h + j * j + k * k) * norm - (v0 * norm) ** 2, 0.0)) / norm
        scale = (fx + fy) / 2.0
        w = e * x + f * y + g * z + 1.0
        xd, yd = displace(((a * x + b * y + c * z + d) / w - u0) / scale,
                          ((h * x + j * y + k * z + l) / w - v0) / scale,
                          **{t: params[:, 11 + i, None] for i, t in enumerate(terms)})
        out = np.stack([u0 + scale * xd - uv[:, 0], v0 + scale * yd - uv[:, 1]], axis=2)
    return np.where(np.isfinite(out), out, 1e6).reshape(len(params), -1)


def _jacobian(params, terms, xyz, uv):
    """Forward-difference Jacobian of :func:`_residuals`, (2 N, 11 + T), in one vectorised call.

    The steps are scipy's (``sqrt(eps) max(1, |x|)``); every column is one
    row of :func:`_residuals_many`, so a fit costs a few array operations
    per iteration instead of 11 + T calls.
    """
    step = np.sqrt(np.finfo(np.float64).eps) * np.maximum(1.0, np.abs(params))
    both = _residuals_many(np.vstack([params, params + np.diag(step)]), terms, xyz, uv)
    return ((both[1:] - both[0]) / step[:, None]).T


def _fit(xyz, uv, terms, start: DLTCamera):
    """Least-squares camera with ``terms``, from ``start``; raises CalibrationError if undetermined."""
    from scipy.optimize import least_squares  # imported when fitting: import solver stays cheap

    params = np.concatenate([start.coefficients, np.zeros(len(terms))])
    result = least_squares(_residuals, params, method="lm", x_scale="jac", args=(terms, xyz, uv))
    if not (result.success and np.isfinite(result.x).all() and np.isfinite(result.fun).all()):
        raise CalibrationError(f"the {model_name(terms)} fit did not converge ({result.message})")
    jacobian = result.jac / np.maximum(np.linalg.norm(result.jac, axis=0), 1e-300)
    singular = np.linalg.svd(jacobian, compute_uv=False)
    if singular[-1] < _DETERMINED_TOL * singular[0]:
        raise CalibrationError(f"the {model_name(terms)} terms are not determined by these points")
    return result.x, result


def calibrate_distorted(object_points, image_points, terms=TERMS) -> DLTCamera:
    """Calibrate one camera with lens distortion ``terms``: the DLT and the terms together.

    Parameters
    ----------
    object_points : array_like of shape (N, 3)
        Control-point coordinates (structure frame and unit).
    image_points : array_like of shape (N, 2)
        Their observed pixels, NaN where unseen (such rows are ignored).
    terms : sequence of str, optional
        Which of ``k1, k2, p1, p2`` to fit (the others stay 0); empty: the
        linear DLT of :func:`solver.dlt.calibrate_dlt`.

    Returns
    -------
    DLTCamera
        With ``distortion`` (a :class:`~solver.lens.LensDistortion`) when
        ``terms`` is not empty; ``residuals`` are observed-pixel distances.

    Raises
    ------
    InputError
        An unknown term.
    CalibrationError
        What :func:`calibrate_dlt` raises; fewer equations than unknowns plus
        2; a fit that does not converge or whose terms the points do not
        determine.
    """
    terms = tuple(terms)
    unknown = [t for t in terms if t not in TERMS]
    if unknown:
        raise InputError(f"calibrate_distorted: unknown term(s) {unknown}; use some of {TERMS}.")
    linear = calibrate_dlt(object_points, image_points)
    if not terms:
        return linear
    obj = np.asarray(object_points, dtype=np.float64)
    img = np.asarray(image_points, dtype=np.float64)
    return _distorted_camera(obj, img, terms, linear)[0]


def lens_residuals(object_points, image_points, terms=("k1", "k2"), *,
                   max_evaluations: int | None = None) -> tuple[np.ndarray, bool]:
    """Per-point residuals (px) of the best camera with ``terms``, determined or not.

    For comparing assignments of image points to control points on one
    footing (the identification of a distorted camera): the least-squares
    fit of :func:`calibrate_distorted` from the linear DLT, without its test
    that the points determine the terms (a rival's smallest residual is what
    counts, not whether its terms are meaningful).

    Parameters
    ----------
    object_points : array_like of shape (N, 3)
    image_points : array_like of shape (N, 2)
        Observed pixels, NaN where unseen.
    terms : sequence of str, optional
    max_evaluations : int, optional
        Stop the fit after this many residual evaluations (a wrongly named
        set of points lets the terms wander for a thousand; a right one
        settles in about ten).

    Returns
    -------
    residuals : ndarray of shape (N,)
        Distance of each point's projection to its pixel, px, NaN where
        unseen. The linear DLT's when there are too few equations for the
        terms or the fit does not reach a finite result (its residuals bound
        the fit's from above: the fit starts there and only descends).
    settled : bool
        False when the fit was stopped by ``max_evaluations`` (the residuals
        are then an upper bound of the fit's).

    Raises
    ------
    CalibrationError
        What :func:`calibrate_dlt` raises.
    """
    from scipy.optimize import least_squares  # imported when fitting: import solver stays cheap

    obj = np.asarray(object_points, dtype=np.float64)
    img = np.asarray(image_points, dtype=np.float64)
    terms = tuple(terms)
    linear = calibrate_dlt(obj, img)
    usable = np.isfinite(obj).all(axis=1) & np.isfinite(img).all(axis=1)
    if 2 * int(usable.sum()) < 11 + len(terms) + 1:
        return linear.residuals, True
    start = np.concatenate([linear.coefficients, np.zeros(len(terms))])
    # ftol 1e-4: a step gaining less than 1e-4 of the cost ends it. A right set of
    # points is settled by then; a wrong one's residual stays within about 1 % of
    # where a thousand more evaluations would take it, which ranks it the same.
    result = least_squares(_residuals, start, jac=_jacobian, method="lm", x_scale="jac",
                           ftol=1e-4, max_nfev=max_evaluations,
                           args=(terms, obj[usable], img[usable]))
    fitted = np.linalg.norm(result.fun.reshape(-1, 2), axis=1)
    # Unsettled only when the caller's limit stopped it: a fit run to the solver's own
    # limit has gone as far as it goes.
    settled = max_evaluations is None or result.status != 0
    if not (np.isfinite(result.x).all() and np.all(fitted < 1e5)):
        return linear.residuals, settled
    residuals = np.full(len(obj), np.nan)
    residuals[usable] = fitted
    return residuals, settled


def _distorted_camera(obj, img, terms, linear):
    """The fitted camera (residuals filled in) and the least-squares result of the usable rows."""
    usable = np.isfinite(obj).all(axis=1) & np.isfinite(img).all(axis=1)
    equations = 2 * int(usable.sum())
    if equations < 11 + len(terms) + _SPARE_EQUATIONS:
        raise CalibrationError(
            f"{int(usable.sum())} control points give {equations} equations, too few for the "
            f"{11 + len(terms)} unknowns of {model_name(terms)}"
        )
    params, result = _fit(obj[usable], img[usable], terms, linear)
    camera = _camera(params, terms)
    residuals = np.full(obj.shape[0], np.nan)
    residuals[usable] = np.linalg.norm(project(camera, obj[usable]) - img[usable], axis=1)
    camera = DLTCamera(coefficients=camera.coefficients, residuals=residuals,
                       conditioning=linear.conditioning, distortion=camera.distortion)
    return camera, result


def _leave_one_out(obj, img, terms, linear) -> tuple[DLTCamera, float]:
    """The camera fitted to all points, and the RMS px of each point predicted without it.

    The 11-coefficient DLT is refitted without each point (exact). A model
    with distortion terms is fitted once and each point's left-out residual
    is the linearised one, ``(I - H_ii)^-1 r_i`` with ``H_ii`` the point's 2 x 2
    block of the hat matrix ``J (J^T J)^-1 J^T`` (exact for a linear fit; one
    Gauss-Newton step from the full fit otherwise): a dozen nonlinear fits
    per model would cost seconds.
    """
    usable = np.isfinite(obj).all(axis=1) & np.isfinite(img).all(axis=1)
    if not terms:
        errors = []
        for index in np.flatnonzero(usable):
            others = img.copy()
            others[index] = np.nan
            errors.append(np.linalg.norm(project(calibrate_dlt(obj, others), obj[index]) - img[index]))
        return linear, float(np.sqrt(np.mean(np.square(errors))))
    camera, result = _distorted_camera(obj, img, terms, linear)
    jacobian = result.jac
    hat = jacobian @ np.linalg.pinv(jacobian.T @ jacobian) @ jacobian.T
    errors = []
    for row, r in enumerate(result.fun.reshape(-1, 2)):
        block = np.eye(2) - hat[2 * row:2 * row + 2, 2 * row:2 * row + 2]
        if np.linalg.cond(block) > 1e8:  # the fit passes through this point whatever it is
            raise CalibrationError(f"one control point alone determines the {model_name(terms)} terms")
        errors.append(np.linalg.norm(np.linalg.solve(block, r)))
    return camera, float(np.sqrt(np.mean(np.square(errors))))


@dataclass(frozen=True)
class LensFit:
    """The camera :func:`fit_lens` chose and why.

    Parameters
    ----------
    camera : DLTCamera
        Fitted to all control points with the chosen terms.
    terms : tuple of str
        The chosen distortion terms (empty: the 11-coefficient DLT).
    leave_out_px : dict
        Model name (:func:`model_name`) -> leave-one-out RMS px, NaN for a
        model the points do not determine; models not tried are absent.
    rms_before_px, rms_after_px : float
        Control-point RMS of the 11-coefficient DLT and of the chosen camera.
    notes : tuple of str
        Sentences for the report: models not determined and why.
    """

    camera: DLTCamera
    terms: tuple[str, ...]
    leave_out_px: dict = field(default_factory=dict)
    rms_before_px: float = float("nan")
    rms_after_px: float = float("nan")
    notes: tuple[str, ...] = ()

    @property
    def model(self) -> str:
        """The chosen model's name, e.g. ``"DLT+k1,k2"``."""
        return model_name(self.terms)


def fit_lens(object_points, image_points, *, models=MODELS, margin: float = DEFAULT_MARGIN) -> LensFit:
    """Calibrate one camera, with the distortion terms its control points support (module notes).

    Parameters
    ----------
    object_points : array_like of shape (N, 3)
    image_points : array_like of shape (N, 2)
        Observed pixels, NaN where unseen.
    models : sequence of tuples of str, optional
        Models to try, smallest first; the first is the fallback.
    margin : float, optional
        A larger model is taken when its leave-one-out RMS is below
        ``margin`` times the best smaller model's.

    Returns
    -------
    LensFit

    Raises
    ------
    CalibrationError
        When the first model cannot be calibrated (as :func:`calibrate_dlt`).
    """
    obj = np.asarray(object_points, dtype=np.float64)
    img = np.asarray(image_points, dtype=np.float64)
    linear = calibrate_dlt(obj, img)
    chosen = tuple(models[0])
    camera, rms = _leave_one_out(obj, img, chosen, linear)
    leave_out = {model_name(chosen): rms}
    notes = []
    for terms in models[1:]:
        terms = tuple(terms)
        try:
            candidate, rms = _leave_one_out(obj, img, terms, linear)
        except CalibrationError as error:
            leave_out[model_name(terms)] = float("nan")
            notes.append(f"{model_name(terms)} not used: {error}; kept {model_name(chosen)}")
            break
        leave_out[model_name(terms)] = rms
        if rms < margin * leave_out[model_name(chosen)]:
            chosen, camera = terms, candidate
    logger.debug("fit_lens: %s, leave-one-out %s", model_name(chosen), leave_out)
    return LensFit(camera=camera, terms=chosen, leave_out_px=leave_out, rms_before_px=linear.rms,
                   rms_after_px=camera.rms, notes=tuple(notes))
