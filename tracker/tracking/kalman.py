"""One target's Kalman track: a filterpy ``KalmanFilter`` with a name, a life and its rows.

Per track, a constant-velocity (state ``u, u', v, v'``) or
constant-acceleration (``u, u', u'', v, v', v''``) model. The time step is
the difference of the frames' times in seconds (never of their indices, so
dropped frames are handled); the process noise is the discretised
continuous white-noise model (``Q_continuous_white_noise``) of the highest
derivative with spectral density ``TrackingParams.process_noise``.
:func:`_transition` caches the transition and process noise by step, so one
pair serves a whole segment of the timeline.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter
from scipy.linalg import lapack

from .params import Assignment, TrackingParams

# Brightness reference of a track: its last accepted detections, used once
# they are steady (:meth:`_Track.reference_brightness`).
_BRIGHTNESS_HISTORY = 5
_STEADY_BRIGHTNESS = 0.6

_IDENTITY_2 = np.eye(2)


def _inverse(S: np.ndarray) -> np.ndarray:
    """Inverse of a (2, 2) innovation covariance, for filterpy's ``KalmanFilter.inv``.

    LAPACK's gesv solve of ``S X = I``, the one ``np.linalg.inv`` runs, called
    through scipy's direct wrapper: ``np.linalg.inv``'s checks around it cost
    ~10 µs, paid by every track's update in every frame. With the same LAPACK
    (OpenBLAS in both the numpy and scipy wheels) the result is the same to
    the bit; it is returned in C order, as ``np.linalg.inv`` returns it, so
    filterpy's products with it are the same too.
    """
    _, _, inverse, info = lapack.dgesv(S, _IDENTITY_2)
    if info != 0:
        raise np.linalg.LinAlgError(f"innovation covariance {S.tolist()} is singular")
    return np.ascontiguousarray(inverse)


def _order(params: TrackingParams) -> int:
    """Entries per axis in the state: 3 (``u, u', u''``) or 2 (``u, u'``)."""
    return 3 if params.model == "acceleration" else 2


def _transition(dt: float, params: TrackingParams, cache: dict) -> tuple[np.ndarray, np.ndarray]:
    """Transition F and process noise Q of a step of ``dt`` s; ``cache`` holds them by step.

    One ``cache`` serves a whole run: building F and Q costs more than the
    predictions of a frame's tracks.
    """
    # Frame times come from a fitted line, so consecutive steps differ in
    # the last bits; rounding to 1 ns lets one (F, Q) serve a whole segment.
    dt = round(dt, 9)
    if dt not in cache:
        n = _order(params)
        f1 = np.eye(n)
        for k in range(1, n):
            f1 += np.diag(np.full(n - k, dt**k / np.prod(np.arange(1, k + 1))), k)
        cache[dt] = (
            np.kron(np.eye(2), f1),
            Q_continuous_white_noise(dim=n, dt=dt, spectral_density=params.process_noise, block_size=2),
        )
    return cache[dt]


class _Track:
    """A Kalman filter with a name, a life and its rows."""

    def __init__(self, number: int, name: str, manual: bool, uv: np.ndarray, time: float,
                 params: TrackingParams, sigma_px: float) -> None:
        self.number = number
        self.name = name
        self.manual = manual
        self.confirmed = manual
        self.hits = 1
        self.last_seen = time
        self.order = _order(params)
        self.kf = KalmanFilter(dim_x=2 * self.order, dim_z=2)
        self.kf.H = np.zeros((2, 2 * self.order))
        self.kf.H[0, 0] = self.kf.H[1, self.order] = 1.0
        self.kf.R = np.eye(2) * params.measurement_sigma_px**2
        self.kf.inv = _inverse
        self.backlog: list[Assignment] = []
        self.brightness: deque[float] = deque(maxlen=_BRIGHTNESS_HISTORY)
        # One target's brightness, from the neighbour a track was born beside.
        self.inherited: float | None = None
        self.born = time
        self.born_merged = False
        self.seed(uv, sigma_px, params, keep_motion=False)

    def seed(self, uv: np.ndarray, sigma_px: float, params: TrackingParams, keep_motion: bool) -> None:
        """Put the track at ``uv`` (hard measurement); keep or reset its motion."""
        n = self.order
        if not keep_motion:
            self.kf.x = np.zeros((2 * n, 1))
            var = [sigma_px**2, params.initial_speed_px_s**2, (10 * params.initial_speed_px_s) ** 2][:n]
            self.kf.P = np.diag(var + var)
        self.kf.update(np.asarray(uv, float).reshape(2, 1), R=np.eye(2) * sigma_px**2)
        self.kf.x[0, 0], self.kf.x[n, 0] = float(uv[0]), float(uv[1])

    def predict(self, F: np.ndarray, Q: np.ndarray) -> None:
        """Move the filter one step on, with transition ``F`` and process noise ``Q``."""
        # Set as the filter's own F and Q: a Q passed to predict() is checked
        # for being a scalar on every call.
        self.kf.F, self.kf.Q = F, Q
        self.kf.predict()

    def reference_brightness(self) -> float | None:
        """The brightest of the last detections (``peak × diameter²``), or None while they are unsteady."""
        if len(self.brightness) < _BRIGHTNESS_HISTORY:
            return None
        brightest = max(self.brightness)
        return brightest if min(self.brightness) >= _STEADY_BRIGHTNESS * brightest else None

    @property
    def uv(self) -> np.ndarray:
        """Current position estimate (2,), px."""
        return np.array([self.kf.x[0, 0], self.kf.x[self.order, 0]])

    def prediction(self) -> tuple[float, float, float, float, float, float]:
        """Position ``u, v`` (px) and innovation covariance ``S = H P Hᵀ + R`` (px²).

        Returns ``u, v, S_uu, S_uv, S_vu, S_vv``. H only picks ``u`` and ``v``
        out of the state, so H P Hᵀ is P's (u, v) block: read here rather than
        multiplied out per track each frame.
        """
        x, P, R, n = self.kf.x, self.kf.P, self.kf.R, self.order
        # item() gives Python floats, which numpy turns into an array faster.
        return (x.item(0), x.item(n),
                P.item(0, 0) + R.item(0, 0), P.item(0, n) + R.item(0, 1),
                P.item(n, 0) + R.item(1, 0), P.item(n, n) + R.item(1, 1))

