"""Direct Linear Transformation: one camera's equations (1) and (2).

Equation (1) of the thesis (Walton 1981, Beavis 1986) maps an object point
``(x, y, z)`` to digitizer (here: pixel) coordinates ``(U, V)``::

    U = (A x + B y + C z + D) / (E x + F y + G z + 1)
    V = (H x + J y + K z + L) / (E x + F y + G z + 1)

The eleven coefficients ``A, B, C, D, E, F, G, H, J, K, L`` are stored in that
order; ``E, F, G`` belong to the common denominator. As a 3 x 4 projection
matrix (homogeneous coordinates, ``[U, V, 1] ~ P [x, y, z, 1]``)::

    P = [[A, B, C, D],
         [H, J, K, L],
         [E, F, G, 1]]

Pixel coordinates follow SPEC.md section 2: ``u`` to the right, ``v`` down,
the centre of the top-left pixel at ``(0, 0)``. Object coordinates are in the
calibration structure's frame and unit (cm for the default structure).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from solver.errors import CalibrationError, InputError
from solver.lens import LensDistortion

__all__ = ["DLTCamera", "calibrate_dlt", "project"]

logger = logging.getLogger(__name__)

#: Minimum number of control points for the 11 coefficients (2 equations each).
MIN_CONTROL_POINTS = 6

#: Relative singular-value threshold below which the centred control points are
#: taken as coplanar (third axis) or collinear (second axis).
_SPREAD_TOL = 1e-6

#: Relative threshold on the second-smallest singular value of the normalised
#: design matrix: below it the solution is not unique (near-singular system).
_SINGULAR_TOL = 1e-9

#: Relative threshold on the denominator constant: below it the object origin
#: lies (nearly) in the camera's principal plane and eq. (1) cannot be scaled.
_DENOMINATOR_TOL = 1e-12


def _is_lens(lens) -> bool:
    """A lens model: ``distort`` and ``undistort`` of pixel arrays (solver.lens, solver.board_lens)."""
    return callable(getattr(lens, "distort", None)) and callable(getattr(lens, "undistort", None))


def _readonly(array: np.ndarray) -> np.ndarray:
    """Return a read-only float64 copy of ``array``."""
    out = np.array(array, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class DLTCamera:
    """One calibrated camera: the 11 DLT coefficients of equation (1).

    Parameters
    ----------
    coefficients : ndarray of shape (11,)
        ``A, B, C, D, E, F, G, H, J, K, L`` in the order of equation (1);
        ``E, F, G`` are the denominator's. Units: pixels per object unit for
        ``A, B, C, H, J, K``, pixels for ``D, L``, inverse object units for
        ``E, F, G``.
    residuals : ndarray of shape (N,), optional
        Reprojection error (Euclidean distance, pixels) of every control point
        given to :func:`calibrate_dlt`, NaN for rows that were not used.
        Empty when the camera was built from coefficients alone.
    conditioning : float, optional
        Second-smallest over largest singular value of the normalised design
        matrix of :func:`calibrate_dlt` (dimensionless, NaN when built from
        coefficients). Small values mean weakly determined coefficients (few or
        badly spread control points): with the thesis structure and 0.5 px
        noise, the 6-point calibrations below 2.5e-3 extrapolated to unknown
        points with errors of 1-770 cm, those above 0.14 below 1 cm
        (docs/solver.md).
    distortion : LensDistortion, BoardLens or None, optional
        The lens between the DLT's ideal pixels and the observed ones
        (:mod:`solver.lens`, :mod:`solver.board_lens`); None (the thesis's camera): observed = ideal.
        :func:`project` applies it, :func:`solver.intersection.intersect`
        removes it from the measured pixels first.

    Notes
    -----
    Instances are immutable and their arrays are read-only. Equality is
    identity (arrays do not define a truth value); compare ``coefficients``
    with :func:`numpy.allclose` instead.
    """

    coefficients: np.ndarray
    residuals: np.ndarray = field(default_factory=lambda: np.empty(0))
    conditioning: float = float("nan")
    distortion: LensDistortion | None = None

    def __post_init__(self) -> None:
        coefficients = np.asarray(self.coefficients, dtype=np.float64)
        if coefficients.shape != (11,):
            raise InputError(
                f"DLTCamera: coefficients must have shape (11,) (A..L of eq. (1)), "
                f"got {coefficients.shape}; pass the 11 coefficients in thesis order."
            )
        if not np.all(np.isfinite(coefficients)):
            raise InputError(
                "DLTCamera: coefficients contain NaN or inf; recalibrate the camera."
            )
        residuals = np.asarray(self.residuals, dtype=np.float64)
        if residuals.ndim != 1:
            raise InputError(
                f"DLTCamera: residuals must be 1-D (one per control point), "
                f"got shape {residuals.shape}."
            )
        object.__setattr__(self, "coefficients", _readonly(coefficients))
        object.__setattr__(self, "residuals", _readonly(residuals))
        object.__setattr__(self, "conditioning", float(self.conditioning))
        if self.distortion is not None and not _is_lens(self.distortion):
            raise InputError(
                f"DLTCamera: distortion must be a LensDistortion, a BoardLens or None, got "
                f"{type(self.distortion).__name__}."
            )

    @classmethod
    def from_coefficients(cls, coefficients, residuals=None, distortion=None) -> "DLTCamera":
        """Build a camera from known coefficients (renderer, calibration file).

        Parameters
        ----------
        coefficients : array_like of shape (11,)
            ``A, B, C, D, E, F, G, H, J, K, L`` of equation (1).
        residuals : array_like of shape (N,), optional
            Control-point residuals in pixels, NaN where unused.
        distortion : LensDistortion, optional
            The camera's lens (None: none).

        Returns
        -------
        DLTCamera
        """
        if residuals is None:
            residuals = np.empty(0)
        return cls(coefficients=np.asarray(coefficients, dtype=np.float64),
                   residuals=np.asarray(residuals, dtype=np.float64), distortion=distortion)

    def ideal(self, image_points) -> np.ndarray:
        """Observed pixels with the lens removed (the DLT's pixels); a copy if no lens.

        Parameters
        ----------
        image_points : array_like of shape (..., 2)
            px, NaN stays NaN.

        Returns
        -------
        ndarray of shape (..., 2)
        """
        uv = np.array(image_points, dtype=np.float64)
        return uv if self.distortion is None else self.distortion.undistort(uv)

    @classmethod
    def from_matrix(cls, matrix, residuals=None) -> "DLTCamera":
        """Build a camera from a 3 x 4 projection matrix ``P`` (any scale).

        Parameters
        ----------
        matrix : array_like of shape (3, 4)
            ``[u, v, 1] ~ P [x, y, z, 1]``, e.g. ``K [R | t]``.
        residuals : array_like of shape (N,), optional
            Control-point residuals in pixels.

        Returns
        -------
        DLTCamera
            ``P`` scaled so that ``P[2, 3] == 1``.

        Raises
        ------
        CalibrationError
            If ``P[2, 3]`` is (nearly) zero: the object origin lies in the
            camera's principal plane, which equation (1) cannot express.
        """
        p = np.asarray(matrix, dtype=np.float64)
        if p.shape != (3, 4):
            raise InputError(
                f"DLTCamera.from_matrix: matrix must have shape (3, 4), got {p.shape}."
            )
        return cls.from_coefficients(_coefficients_from_matrix(p), residuals)

    @classmethod
    def from_pinhole(cls, intrinsics, rotation, translation) -> "DLTCamera":
        """Build a camera from a pinhole model: ``P = K [R | t]``.

        Parameters
        ----------
        intrinsics : array_like of shape (3, 3)
            ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]``: principal distances
            ``fx, fy`` and skew ``s`` in pixels, principal point ``(cx, cy)``
            in pixels (SPEC.md section 2 convention).
        rotation : array_like of shape (3, 3)
            ``R``, object frame to camera frame (rows: camera x right, y down,
            z forward, in object coordinates).
        translation : array_like of shape (3,)
            ``t = -R c`` with ``c`` the projection centre, object units.

        Returns
        -------
        DLTCamera
        """
        k = np.asarray(intrinsics, dtype=np.float64)
        r = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation, dtype=np.float64)
        if k.shape != (3, 3) or r.shape != (3, 3) or t.shape != (3,):
            raise InputError(
                f"DLTCamera.from_pinhole: need K (3, 3), R (3, 3), t (3,), got "
                f"{k.shape}, {r.shape}, {t.shape}."
            )
        return cls.from_matrix(k @ np.column_stack([r, t]))

    @property
    def matrix(self) -> np.ndarray:
        """ndarray of shape (3, 4): ``[[A,B,C,D],[H,J,K,L],[E,F,G,1]]``."""
        a, b, c, d, e, f, g, h, j, k, l = self.coefficients
        return np.array([[a, b, c, d], [h, j, k, l], [e, f, g, 1.0]])

    @property
    def centre(self) -> np.ndarray:
        """ndarray of shape (3,): the projection centre in object coordinates.

        The point where every ray of the camera meets, ``-M^-1 p4`` with
        ``P = [M | p4]``.
        """
        p = self.matrix
        return -np.linalg.solve(p[:, :3], p[:, 3])

    @property
    def rms(self) -> float:
        """Root-mean-square control-point residual in pixels (NaN if none)."""
        used = self.residuals[np.isfinite(self.residuals)]
        if used.size == 0:
            return float("nan")
        return float(np.sqrt(np.mean(used**2)))


def _coefficients_from_matrix(p: np.ndarray) -> np.ndarray:
    """Scale a 3 x 4 projection matrix to ``P[2,3] = 1`` and list A..L.

    Parameters
    ----------
    p : ndarray of shape (3, 4)

    Returns
    -------
    ndarray of shape (11,)
    """
    scale = np.abs(p[2]).max()
    if scale == 0.0 or abs(p[2, 3]) <= _DENOMINATOR_TOL * scale:
        raise CalibrationError(
            "DLT: the structure origin lies in the camera's principal plane "
            "(denominator constant ~ 0), so eq. (1) cannot be scaled to 1; "
            "move the origin of the object frame or the camera."
        )
    p = p / p[2, 3]
    return np.concatenate([p[0], p[2, :3], p[1]])


def _normalising_transform(points: np.ndarray) -> np.ndarray:
    """Hartley's similarity: centroid to 0, mean distance to sqrt(dim).

    Parameters
    ----------
    points : ndarray of shape (N, D)

    Returns
    -------
    ndarray of shape (D+1, D+1)
        Homogeneous transform ``T`` with ``T @ [p, 1]`` normalised.
    """
    dim = points.shape[1]
    centroid = points.mean(axis=0)
    mean_distance = np.linalg.norm(points - centroid, axis=1).mean()
    scale = np.sqrt(dim) / mean_distance
    transform = np.eye(dim + 1)
    transform[:dim, :dim] *= scale
    transform[:dim, dim] = -scale * centroid
    return transform


def _check_spread(points: np.ndarray, what: str, needed_rank: int) -> None:
    """Raise if ``points`` span fewer than ``needed_rank`` dimensions."""
    centred = points - points.mean(axis=0)
    singular = np.linalg.svd(centred, compute_uv=False)
    if singular[0] == 0.0:
        raise CalibrationError(
            f"calibrate_dlt: all usable {what} points coincide; "
            "give at least 6 distinct non-coplanar control points."
        )
    relative = singular / singular[0]
    if needed_rank >= 2 and relative[1] < _SPREAD_TOL:
        raise CalibrationError(
            f"calibrate_dlt: the usable {what} points are collinear; "
            "give at least 6 non-coplanar control points."
        )
    if needed_rank >= 3 and relative[2] < _SPREAD_TOL:
        raise CalibrationError(
            f"calibrate_dlt: the usable {what} points are coplanar; "
            "the DLT needs control points off a single plane."
        )


def calibrate_dlt(object_points, image_points) -> DLTCamera:
    """Calibrate one camera from control points: equation (2).

    Parameters
    ----------
    object_points : array_like of shape (N, 3)
        Known control-point coordinates in the structure frame (e.g. cm).
    image_points : array_like of shape (N, 2)
        Measured pixel coordinates ``(u, v)`` of the same points. Rows where
        either array has a NaN are ignored (point not seen).

    Returns
    -------
    DLTCamera
        Coefficients ``A..L`` of equation (1) with the denominator's constant
        scaled to 1, the per-point reprojection residual in pixels (NaN for
        ignored rows) and the design matrix's ``conditioning``.

    Raises
    ------
    InputError
        Wrong shapes, or infinite values.
    CalibrationError
        Fewer than 6 usable points; usable object points coplanar or
        collinear; image points collinear; a near-singular system (no unique
        solution); or the object origin in the camera's principal plane.

    Notes
    -----
    The thesis's equation (2) stacks two rows per control point ``i`` and
    solves for the 11 coefficients by least squares with the right-hand side
    ``(U_i, V_i)``::

        [x_i y_i z_i 1  -U_i x_i -U_i y_i -U_i z_i  0   0   0   0] [A..L] = U_i
        [0   0   0   0  -V_i x_i -V_i y_i -V_i z_i x_i y_i z_i 1]         = V_i

    Here the same equations are solved in their homogeneous 12-parameter form
    (the right-hand side moved into a twelfth column, coefficient ``p34``)::

        [X~_i  0     -u~_i X~_i] [p1]   [0]
        [0     X~_i  -v~_i X~_i] [p2] = [0],   X~_i = (x~_i, y~_i, z~_i, 1)
                                 [p3]

    on Hartley-normalised coordinates ``X~ = T3 X``, ``u~ = T2 u`` (centroid
    at the origin, mean distance sqrt(3) in object space and sqrt(2) in the
    image), taking the right singular vector of the smallest singular value,
    then ``P = T2^-1 P~ T3`` and scaling so ``P[2,3] = 1``.

    Why the homogeneous form and not the 11-parameter least squares:
    normalisation moves the object origin, so in normalised coordinates the
    denominator's constant is not 1 and may be near 0 (then fixing it at 1
    is ill-posed); the SVD solution has no such gauge choice, is the standard
    normalised DLT (Hartley & Zisserman, Alg. 7.1), and gives the same
    coefficients as equation (2) on exact data. The conditioning checks are
    made on the normalised system, where singular values are comparable.
    """
    obj = np.asarray(object_points, dtype=np.float64)
    img = np.asarray(image_points, dtype=np.float64)
    if obj.ndim != 2 or obj.shape[1] != 3:
        raise InputError(
            f"calibrate_dlt: object_points must have shape (N, 3), got {obj.shape}."
        )
    if img.shape != (obj.shape[0], 2):
        raise InputError(
            f"calibrate_dlt: image_points must have shape ({obj.shape[0]}, 2) "
            f"to match object_points, got {img.shape}."
        )
    if np.isinf(obj).any() or np.isinf(img).any():
        raise InputError(
            "calibrate_dlt: infinite coordinates; mark unseen points with NaN."
        )
    usable = np.isfinite(obj).all(axis=1) & np.isfinite(img).all(axis=1)
    count = int(usable.sum())
    if count < MIN_CONTROL_POINTS:
        raise CalibrationError(
            f"calibrate_dlt: only {count} usable control points (both object and "
            f"image coordinates finite), need at least {MIN_CONTROL_POINTS}."
        )
    xyz = obj[usable]
    uv = img[usable]
    _check_spread(xyz, "object", needed_rank=3)
    _check_spread(uv, "image", needed_rank=2)

    t3 = _normalising_transform(xyz)
    t2 = _normalising_transform(uv)
    xyz_n = xyz @ t3[:3, :3].T + t3[:3, 3]
    uv_n = uv @ t2[:2, :2].T + t2[:2, 2]
    homogeneous = np.column_stack([xyz_n, np.ones(count)])

    design = np.zeros((2 * count, 12))
    design[0::2, 0:4] = homogeneous
    design[0::2, 8:12] = -uv_n[:, :1] * homogeneous
    design[1::2, 4:8] = homogeneous
    design[1::2, 8:12] = -uv_n[:, 1:] * homogeneous

    _, singular, vt = np.linalg.svd(design, full_matrices=False)
    if singular[-2] < _SINGULAR_TOL * singular[0]:
        raise CalibrationError(
            f"calibrate_dlt: near-singular system (singular value ratio "
            f"{singular[-2] / singular[0]:.1e}); the {count} control points do not "
            "fix the 11 coefficients: add points spread through the volume."
        )
    p_normalised = vt[-1].reshape(3, 4)
    p = np.linalg.solve(t2, p_normalised @ t3)
    camera = DLTCamera.from_coefficients(_coefficients_from_matrix(p))

    residuals = np.full(obj.shape[0], np.nan)
    residuals[usable] = np.linalg.norm(project(camera, xyz) - uv, axis=1)
    logger.debug("calibrate_dlt: %d points, RMS %.4g px", count,
                 np.sqrt(np.mean(residuals[usable] ** 2)))
    return DLTCamera(coefficients=camera.coefficients, residuals=residuals,
                     conditioning=float(singular[-2] / singular[0]))


def project(camera: DLTCamera, points) -> np.ndarray:
    """Project object points to pixels: equation (1).

    Parameters
    ----------
    camera : DLTCamera
    points : array_like of shape (..., 3)
        Object coordinates in the structure frame and unit.

    Returns
    -------
    ndarray of shape (..., 2)
        Pixel coordinates ``(u, v)``, through the camera's lens distortion if
        it has one. NaN where the input has a NaN or the point lies in the
        camera's principal plane (denominator 0).
    """
    if not isinstance(camera, DLTCamera):
        raise InputError(
            f"project: camera must be a DLTCamera, got {type(camera).__name__}; "
            "build one with DLTCamera.from_coefficients."
        )
    xyz = np.asarray(points, dtype=np.float64)
    if xyz.ndim == 0 or xyz.shape[-1] != 3:
        raise InputError(
            f"project: points must have shape (..., 3), got {xyz.shape}."
        )
    a, b, c, d, e, f, g, h, j, k, l = camera.coefficients
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    denominator = e * x + f * y + g * z + 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (a * x + b * y + c * z + d) / denominator
        v = (h * x + j * y + k * z + l) / denominator
    out = np.stack([u, v], axis=-1)
    out[~np.isfinite(out)] = np.nan
    if camera.distortion is not None:
        out = camera.distortion.distort(out)
    return out
