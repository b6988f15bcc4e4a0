"""Joint coordinate analysis of the ankle (thesis section V, after Grood & Suntay 1983).

Two bodies carry three targets each (thesis Figure 8): the foot/shoe (Body 1:
A, B, C) and the shank (Body 2: D, E, F). For every time sample each triple
gives a body frame, and the relative orientation of the two frames is reported
as three angles about a joint coordinate system: one axis fixed in each body
and a floating axis perpendicular to both.

Body frame (thesis, "Considering Body 1 ..."), for targets P0, P1, P2 = A, B, C
(or D, E, F)::

    z = P0P1 / |P0P1|                        (AB: perpendicular to the sole, upward;
                                              DE: the tibial axis, proximal)
    n = (z x P0P2) / |z x P0P2|              (perpendicular to z and AC)
    t = n x z                                (AC projected on the plane normal to z)
    theta = arcsin(d / |z x P0P2|)           (|z x AC| = |AC| sin(phi))
    x =  cos(theta) t - sin(theta) n         (anterior)
    y =  sin(theta) t + cos(theta) n         (lateral)

The scan lost the thesis's equation for theta ("Then, theta = ... where (d) is
a measured parameter at the time of testing"). The reconstruction used here:
``t`` points from P0 to the projection of P2 on the plane normal to ``z``, that
projection is ``|P0P2| sin(phi) = |z x P0P2|`` long, and the thesis says the
medial-lateral widths of shoe and calf at C and F "are needed to orient the
coordinate systems". With P0 on the anterior-posterior midline (A at the back
of the heel, D at the back of the shank) and P2 on the lateral side, P2 lies
``d`` to the side of the anterior-posterior line through P0, so the angle from
that line to ``t`` is ``theta = arcsin(d / (|P0P2| sin(phi)))``. ``d`` is a
signed lateral offset (positive: P2 lateral of the line), by default half the
measured width (:class:`JCAParams`).

Joint axes and angles, left limb (thesis, "Choosing i_z and 1_y ...")::

    e2 = 1_y (shank, lateral)      e3 = i_z (foot, normal to the sole)
    e1 = (e2 x e3) / |e2 x e3|     (floating axis, anterior)
    dorsi-plantar     alpha:  e1 . 1_z = sin(alpha), e1 . 1_x = cos(alpha)  (dorsiflexion +)
    inversion-eversion beta:  e2 . e3  = sin(beta)                         (inversion +)
    medial-lateral   gamma:   e1 . i_y = -sin(gamma), e1 . i_x = cos(gamma) (lateral rotation +)

The angles are computed as ``atan2`` of the sine and cosine forms above
(``beta = atan2(e2.e3, |e2 x e3|)``): identical to the thesis's arcsines for
orthonormal frames, but well conditioned near +/-90 degrees and with the full
range for alpha and gamma. The three angles are the Euler sequence of the
joint coordinate system: the foot frame, seen in the shank frame, is
``Ry(-alpha) Rx(-beta) Rz(gamma)`` (:func:`foot_frame_from_angles`).

Right limb: a right foot is the mirror image of a left one, and "lateral"
points the other way. The whole construction is done on the mirror image:
every lab x coordinate is negated, the left-limb formulas are applied, and the
frames are mirrored back. Consequences: a right-limb body frame is (anterior,
lateral, proximal) with lateral to the subject's right, a left-handed triple;
the floating axis becomes ``e1 = (e3 x e2) / |e3 x e2|`` (still anterior); and
dorsiflexion, inversion and lateral rotation are positive on both sides. Angles
do not depend on which lab axis is negated, since any mirror differs from the
subject's sagittal-plane mirror by a rotation.

Missing and degenerate data: a time sample with any NaN target gives NaN
frames and angles and the reason ``"missing target"``. Coincident targets
(``"P0 and P1 coincide"``), P2 on the line P0P1 (``"P0, P1, P2 collinear"``), an
offset larger than the projected length (``"offset exceeds projected
length"``) or parallel joint axes (``"e2 parallel to e3"``, beta = +/-90) give
NaN and that reason (body reasons are prefixed ``foot:`` or ``shank:``). If no
sample at all can be computed although some have all six targets, a
:class:`~solver.errors.GeometryError` names the first bad sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from solver.errors import GeometryError, InputError

__all__ = [
    "JCAParams",
    "AnkleAngles",
    "ankle_angles",
    "body_frame",
    "joint_angles_from_frames",
    "foot_frame_from_angles",
    "SIDES",
]

SIDES = ("left", "right")

_MIRROR = np.array([-1.0, 1.0, 1.0])
_RELATIVE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class JCAParams:
    """Measured parameters of the joint coordinate analysis.

    Attributes
    ----------
    foot_width : float
        Medial-lateral width of the shoe at target C, in the 3D length unit
        (cm for the default structure). The thesis's Table 10 subject: 7.33 cm.
    shank_width : float
        Medial-lateral width of the calf at target F, same unit (Table 10: 5.62 cm).
    foot_offset : float or None
        Signed lateral offset ``d`` of C from the anterior-posterior line through
        A, same unit; positive when C is lateral. None: ``foot_width / 2``.
    shank_offset : float or None
        Same for F and the line through D. None: ``shank_width / 2``.
    side : {"left", "right"}
        Which limb; the thesis's signs are for the left limb, the right is
        mirrored so that dorsiflexion, inversion and lateral rotation stay positive.
    """

    foot_width: float
    shank_width: float
    foot_offset: float | None = None
    shank_offset: float | None = None
    side: str = "left"

    def __post_init__(self) -> None:
        for name in ("foot_width", "shank_width"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.floating, np.integer)) and np.isfinite(value) and value > 0):
                raise InputError(f"JCAParams: {name} must be a positive length (cm), got {value!r}; measure it")
        for name in ("foot_offset", "shank_offset"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float, np.floating, np.integer)) and np.isfinite(value)):
                raise InputError(f"JCAParams: {name} must be a finite signed length (cm) or None, got {value!r}")
        if self.side not in SIDES:
            raise InputError(f"JCAParams: side must be 'left' or 'right', got {self.side!r}")

    @property
    def foot_d(self) -> float:
        """Lateral offset of C used for theta, length unit."""
        return float(self.foot_width / 2.0 if self.foot_offset is None else self.foot_offset)

    @property
    def shank_d(self) -> float:
        """Lateral offset of F used for theta, length unit."""
        return float(self.shank_width / 2.0 if self.shank_offset is None else self.shank_offset)


@dataclass(frozen=True)
class AnkleAngles:
    """The three ankle angles over time.

    Attributes
    ----------
    dorsi_plantar : ndarray of shape (T,)
        alpha, degrees, dorsiflexion positive.
    inversion_eversion : ndarray of shape (T,)
        beta, degrees, inversion positive (both limbs).
    medial_lateral : ndarray of shape (T,)
        gamma, degrees, lateral rotation positive (both limbs).
    reason : ndarray of str, shape (T,)
        Why a sample is NaN (``""`` where the angles are valid).
    """

    dorsi_plantar: np.ndarray
    inversion_eversion: np.ndarray
    medial_lateral: np.ndarray
    reason: np.ndarray = field(default_factory=lambda: np.array([], dtype=str))


def body_frame(
    points: np.ndarray, offset: float, side: str = "left", *, return_reasons: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Body frames from three targets per time sample (thesis section V, Figures 8-9).

    Parameters
    ----------
    points : ndarray of shape (T, 3, 3) or (3, 3)
        Rows P0, P1, P2 (A, B, C for the foot; D, E, F for the shank), each an
        (x, y, z) lab position in the 3D length unit; NaN where not seen.
    offset : float
        Signed lateral offset ``d`` of P2 from the anterior-posterior line
        through P0, same unit (positive: lateral).
    side : {"left", "right"}
        Limb; a right-limb frame is built on the mirror image (module notes).
    return_reasons : bool, optional
        Also return why samples are NaN.

    Returns
    -------
    frames : ndarray of shape (T, 3, 3) or (3, 3)
        Rows x (anterior), y (lateral), z (P0 -> P1) unit vectors in lab
        coordinates; NaN where missing or degenerate.
    reasons : ndarray of str, shape (T,) or ()
        Only with `return_reasons`: ``""`` or why the sample is NaN.

    Raises
    ------
    InputError
        On a wrong shape, a non-finite offset or an unknown side.
    """
    pts, single = _as_series(points, "body_frame", "points")
    _check_side(side, "body_frame")
    if not np.isfinite(offset):
        raise InputError(f"body_frame: offset must be a finite length, got {offset!r}")
    mirror = _MIRROR if side == "right" else np.ones(3)
    frames, reasons = _left_frame(pts * mirror, float(offset))
    frames = frames * mirror
    if single:
        frames, reasons = frames[0], reasons[0]
    return (frames, reasons) if return_reasons else frames


def joint_angles_from_frames(
    foot_frame: np.ndarray,
    shank_frame: np.ndarray,
    side: str = "left",
    *,
    floating_axis: np.ndarray | None = None,
) -> AnkleAngles:
    """Ankle angles from the two body frames.

    Parameters
    ----------
    foot_frame : ndarray of shape (T, 3, 3) or (3, 3)
        Rows i_x, i_y, i_z of the foot (Body 1) in lab coordinates.
    shank_frame : ndarray of shape (T, 3, 3) or (3, 3)
        Rows 1_x, 1_y, 1_z of the shank (Body 2) in lab coordinates.
    side : {"left", "right"}
        Limb the frames were built for (by :func:`body_frame` with that side).
    floating_axis : ndarray of shape (T, 3) or (3,), optional
        Use this e1 instead of computing it from e2 and e3 (to check printed
        output such as the thesis's Table 10); it must be given for the same
        side convention as the frames.

    Returns
    -------
    AnkleAngles
        Degrees, shape (T,) (or () for single frames); NaN with reason
        ``"e2 parallel to e3"`` where the floating axis is undefined, or
        ``"missing target"`` where a frame is NaN.

    Raises
    ------
    InputError
        On wrong shapes or an unknown side.
    """
    foot, single = _as_series(foot_frame, "joint_angles_from_frames", "foot_frame")
    shank, single_shank = _as_series(shank_frame, "joint_angles_from_frames", "shank_frame")
    if single != single_shank or foot.shape != shank.shape:
        raise InputError(
            f"joint_angles_from_frames: foot_frame {np.shape(foot_frame)} and shank_frame "
            f"{np.shape(shank_frame)} must have the same shape"
        )
    _check_side(side, "joint_angles_from_frames")
    mirror = _MIRROR if side == "right" else np.ones(3)
    foot, shank = foot * mirror, shank * mirror
    e1 = None
    if floating_axis is not None:
        e1 = np.asarray(floating_axis, dtype=float).reshape(-1, 3)
        if e1.shape[0] != foot.shape[0]:
            raise InputError(
                f"joint_angles_from_frames: floating_axis must have shape ({foot.shape[0]}, 3), "
                f"got {np.shape(floating_axis)}"
            )
        e1 = e1 * mirror
    alpha, beta, gamma, reasons = _left_angles(foot, shank, e1)
    result = [np.degrees(alpha), np.degrees(beta), np.degrees(gamma), reasons]
    if single:
        result = [value[0] for value in result]
    return AnkleAngles(*result)


def ankle_angles(foot: np.ndarray, shank: np.ndarray, params: JCAParams) -> AnkleAngles:
    """Dorsi-plantar, inversion-eversion and medial-lateral angles of the ankle over time.

    Parameters
    ----------
    foot : ndarray of shape (T, 3, 3)
        Targets A, B, C (rows) of the foot/shoe, lab coordinates, length unit of
        the 3D points (cm); NaN where not seen. A and B lie on a line normal to
        the sole (B above A) on the heel's midline, C on the lateral side.
    shank : ndarray of shape (T, 3, 3)
        Targets D, E, F of the shank, likewise: D distal and E proximal on the
        shank's posterior midline, F on the lateral side.
    params : JCAParams
        Widths/offsets and the side.

    Returns
    -------
    AnkleAngles
        Degrees, shape (T,) each, NaN where a target is missing or the geometry
        is degenerate (``reason`` says which).

    Raises
    ------
    InputError
        On wrong shapes or mismatched lengths.
    GeometryError
        If no sample can be computed although some have all six targets.
    """
    foot_pts, _ = _as_series(foot, "ankle_angles", "foot")
    shank_pts, _ = _as_series(shank, "ankle_angles", "shank")
    if foot_pts.shape[0] != shank_pts.shape[0]:
        raise InputError(
            f"ankle_angles: foot has {foot_pts.shape[0]} samples but shank has {shank_pts.shape[0]}; "
            "time-match both onto one base first"
        )
    foot_frame, foot_reason = body_frame(foot_pts, params.foot_d, params.side, return_reasons=True)
    shank_frame, shank_reason = body_frame(shank_pts, params.shank_d, params.side, return_reasons=True)
    angles = joint_angles_from_frames(foot_frame, shank_frame, params.side)
    reasons = angles.reason.astype(object)
    shank_bad = shank_reason != ""
    reasons[shank_bad] = np.char.add("shank: ", shank_reason[shank_bad])
    foot_bad = foot_reason != ""
    reasons[foot_bad] = np.char.add("foot: ", foot_reason[foot_bad])
    missing = (foot_reason == "missing target") | (shank_reason == "missing target")
    reasons[missing] = "missing target"
    reasons = reasons.astype(str)
    seen = ~missing
    if seen.any() and not np.any(reasons[seen] == ""):
        first = int(np.flatnonzero(seen)[0])
        raise GeometryError(
            f"ankle_angles: no sample gives angles; sample {first}: {reasons[first]}; "
            "check the target roles (A, B, C / D, E, F) and the JCA offsets"
        )
    return AnkleAngles(angles.dorsi_plantar, angles.inversion_eversion, angles.medial_lateral, reasons)


def foot_frame_from_angles(
    shank_frame: np.ndarray, alpha: np.ndarray, beta: np.ndarray, gamma: np.ndarray, side: str = "left"
) -> np.ndarray:
    """Foot frame whose joint angles relative to `shank_frame` are alpha, beta, gamma.

    The inverse of :func:`joint_angles_from_frames`: the foot frame seen in the
    shank frame is ``Ry(-alpha) Rx(-beta) Rz(gamma)`` (dorsiflexion about e2,
    inversion about the floating axis e1, lateral rotation about e3), built in
    the left-limb convention and mirrored for a right limb.

    Parameters
    ----------
    shank_frame : ndarray of shape (T, 3, 3) or (3, 3)
        Rows 1_x, 1_y, 1_z of the shank in lab coordinates, for `side`.
    alpha, beta, gamma : ndarray of shape (T,) or float
        Dorsi-plantar, inversion-eversion and medial-lateral angles, radians;
        |beta| < pi/2.
    side : {"left", "right"}

    Returns
    -------
    ndarray of shape (T, 3, 3) or (3, 3)
        Rows i_x, i_y, i_z of the foot in lab coordinates.
    """
    shank, single = _as_series(shank_frame, "foot_frame_from_angles", "shank_frame")
    _check_side(side, "foot_frame_from_angles")
    mirror = _MIRROR if side == "right" else np.ones(3)
    count = shank.shape[0]
    a, b, g = (np.broadcast_to(np.asarray(v, dtype=float), (count,)) for v in (alpha, beta, gamma))
    relative = _rot_y(-a) @ _rot_x(-b) @ _rot_z(g)
    foot = np.swapaxes(relative, 1, 2) @ (shank * mirror)
    foot = foot * mirror
    return foot[0] if single else foot


def _left_frame(pts: np.ndarray, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Left-limb body frames, rows x, y, z; (T, 3, 3) and reasons (T,)."""
    count = pts.shape[0]
    reasons = np.full(count, "", dtype=object)
    p0, p1, p2 = pts[:, 0], pts[:, 1], pts[:, 2]
    missing = ~np.isfinite(pts).all(axis=(1, 2))
    scale = np.nanmax(np.abs(pts), axis=(1, 2), initial=0.0) + 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        ab = p1 - p0
        ac = p2 - p0
        ab_len = np.linalg.norm(ab, axis=1)
        coincide = ~missing & (ab_len <= _RELATIVE_TOLERANCE * scale)
        z = ab / ab_len[:, None]
        normal = np.cross(z, ac)
        projected = np.linalg.norm(normal, axis=1)
        collinear = ~missing & ~coincide & (projected <= _RELATIVE_TOLERANCE * scale)
        n = normal / projected[:, None]
        t = np.cross(n, z)
        sin_theta = offset / projected
        too_far = ~missing & ~coincide & ~collinear & (np.abs(sin_theta) > 1.0)
        cos_theta = np.sqrt(1.0 - sin_theta**2)
        x = cos_theta[:, None] * t - sin_theta[:, None] * n
        y = sin_theta[:, None] * t + cos_theta[:, None] * n
    frames = np.stack((x, y, z), axis=1)
    bad = missing | coincide | collinear | too_far
    frames[bad] = np.nan
    reasons[missing] = "missing target"
    reasons[coincide] = "P0 and P1 coincide"
    reasons[collinear] = "P0, P1, P2 collinear"
    reasons[too_far] = "offset exceeds projected length"
    return frames, reasons.astype(str)


def _left_angles(
    foot: np.ndarray, shank: np.ndarray, e1: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Angles (radians) and reasons from left-limb-convention frames, (T, 3, 3) each."""
    reasons = np.full(foot.shape[0], "", dtype=object)
    missing = ~(np.isfinite(foot).all(axis=(1, 2)) & np.isfinite(shank).all(axis=(1, 2)))
    e2 = shank[:, 1]
    e3 = foot[:, 2]
    cross = np.cross(e2, e3)
    cross_len = np.linalg.norm(cross, axis=1)
    parallel = ~missing & (cross_len <= _RELATIVE_TOLERANCE)
    with np.errstate(invalid="ignore", divide="ignore"):
        floating = cross / cross_len[:, None] if e1 is None else e1
        alpha = np.arctan2(np.einsum("ij,ij->i", floating, shank[:, 2]), np.einsum("ij,ij->i", floating, shank[:, 0]))
        beta = np.arctan2(np.einsum("ij,ij->i", e2, e3), cross_len)
        gamma = np.arctan2(-np.einsum("ij,ij->i", floating, foot[:, 1]), np.einsum("ij,ij->i", floating, foot[:, 0]))
    if e1 is None:
        alpha[parallel] = np.nan
        gamma[parallel] = np.nan
        beta[parallel] = np.nan
    for angle in (alpha, beta, gamma):
        angle[missing] = np.nan
    reasons[missing] = "missing target"
    if e1 is None:
        reasons[parallel] = "e2 parallel to e3"
    return alpha, beta, gamma, reasons.astype(str)


def _as_series(array: np.ndarray, where: str, name: str) -> tuple[np.ndarray, bool]:
    """(3, 3) or (T, 3, 3) as (T, 3, 3) float, and whether it was a single sample."""
    values = np.asarray(array, dtype=float)
    if values.shape == (3, 3):
        return values[None], True
    if values.ndim != 3 or values.shape[1:] != (3, 3):
        raise InputError(f"{where}: {name} must have shape (T, 3, 3) or (3, 3), got {values.shape}")
    return values, False


def _check_side(side: str, where: str) -> None:
    """Raise InputError unless `side` is 'left' or 'right'."""
    if side not in SIDES:
        raise InputError(f"{where}: side must be 'left' or 'right', got {side!r}")


def _rot_x(angle: np.ndarray) -> np.ndarray:
    """Rotations about x, (T, 3, 3), right-handed, angle in radians."""
    c, s = np.cos(angle), np.sin(angle)
    zero, one = np.zeros_like(angle), np.ones_like(angle)
    return np.stack((np.stack((one, zero, zero), -1), np.stack((zero, c, -s), -1), np.stack((zero, s, c), -1)), -2)


def _rot_y(angle: np.ndarray) -> np.ndarray:
    """Rotations about y, (T, 3, 3), right-handed, angle in radians."""
    c, s = np.cos(angle), np.sin(angle)
    zero, one = np.zeros_like(angle), np.ones_like(angle)
    return np.stack((np.stack((c, zero, s), -1), np.stack((zero, one, zero), -1), np.stack((-s, zero, c), -1)), -2)


def _rot_z(angle: np.ndarray) -> np.ndarray:
    """Rotations about z, (T, 3, 3), right-handed, angle in radians."""
    c, s = np.cos(angle), np.sin(angle)
    zero, one = np.zeros_like(angle), np.ones_like(angle)
    return np.stack((np.stack((c, -s, zero), -1), np.stack((s, c, zero), -1), np.stack((zero, zero, one), -1)), -2)
