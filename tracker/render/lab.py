"""Frames of the realistic preset: room, structure, subject, then the lens and the sensor.

Each frame, in float32 grey levels:

1. the camera's static image, made once: the room (:mod:`tracker.render.room`)
   blurred by its depth (thin-lens defocus), clutter spots (drawing pins,
   screws, glints: static, some near the detection threshold), and the
   structure on its rods and legs — in place in the calibration frames,
   parked (elsewhere in the room or out of view) in the motion frames;
2. motion frames: limbs, shoes and pom-poms ray-cast at samples across the
   exposure and averaged (real motion blur; :mod:`tracker.render.subject`);
3. the room light's level over the exposure: slow drift × mains flicker at
   twice the mains frequency (e.g. 100.02 Hz), averaged over the exposure
   in closed form — against 100 frames/s it beats slowly, against
   119.88 frames/s it swings with a period of about six frames;
4. emitters, not flickering: blinking indicator LEDs, the timing-light panel;
5. bloom around whatever is over the sensor's full well (lit lamps, the
   brightest pom-pom fibres), lens blur (the LEDs' spread), vignetting;
6. shot noise (variance ∝ signal) plus read noise, rounding, clipping to 8 bits.

The video writer then compresses (MJPEG quality 65 by default).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from tracker.errors import InputError
from tracker.render.panel import draw_panel
from tracker.render.rig import draw_beads, draw_segments
from tracker.render.room import defocus, floor_points, render_room
from tracker.render.spots import draw_spots
from tracker.render.subject import floor_shadows, render_dynamic, target_visibility
from tracker.render.raycast import pixel_rays
from tracker.render.motion import body_poses, target_positions
from tracker.render.trial import RenderedFrame, _on_board, gaussian_noise

__all__ = ["LabCamera", "Optics", "clutter_rows", "flicker_level", "render_lab_camera", "static_images"]

log = logging.getLogger(__name__)

_BLUR_STEP_PX = 0.5
_MAX_SAMPLES = 24
_MAX_LIMB_SAMPLES = 2
_FULL_WELL = 245.0


@dataclass(frozen=True)
class Optics:
    """Lens, light and sensor of one camera of the realistic preset.

    Parameters
    ----------
    mains_hz : float
        Mains frequency (the room light flickers at twice it), Hz.
    flicker_depth : float
        Peak-to-trough fraction of the light's flicker (0.1–0.3 for fluorescent / cheap LED).
    flicker_phase : float
        rad.
    drift : float
        Amplitude of the slow brightness drift, fraction.
    drift_period_s : float
    aperture_cm, focus_cm : float
        Aperture diameter and focus distance of the thin lens, cm.
    lens_sigma_px : float
        Lens blur (what spreads an LED), px.
    vignetting : float
        Light lost at the image corners, fraction.
    read_noise : float
        Read noise, grey levels.
    shot_gain : float
        Shot noise variance per grey level of signal.
    bloom : float
        Fraction of the light over the full well that spreads as bloom.
    """

    mains_hz: float = 50.0
    flicker_depth: float = 0.2
    flicker_phase: float = 0.0
    drift: float = 0.03
    drift_period_s: float = 7.0
    aperture_cm: float = 0.5
    focus_cm: float = 280.0
    lens_sigma_px: float = 0.55
    vignetting: float = 0.3
    read_noise: float = 1.6
    shot_gain: float = 0.12
    bloom: float = 0.35


def flicker_level(optics: Optics, t_start, t_end) -> np.ndarray:
    """Mean room-light level over exposures ``[t_start, t_end]`` s: drift × flicker (1 = nominal).

    The light is ``1 − m/2 + (m/2) cos(ω t + φ)`` with ``ω = 2π · 2 · mains_hz``
    and depth ``m``; its mean over the exposure is exact.

    Returns
    -------
    ndarray of the broadcast shape of the inputs
    """
    t0, t1 = np.asarray(t_start, dtype=float), np.asarray(t_end, dtype=float)
    omega = 2.0 * np.pi * 2.0 * optics.mains_hz
    m = optics.flicker_depth
    mean_cos = (np.sin(omega * t1 + optics.flicker_phase) - np.sin(omega * t0 + optics.flicker_phase)) / (omega * (t1 - t0))
    mid = (t0 + t1) / 2.0
    drift = 1.0 + optics.drift * np.sin(2.0 * np.pi * mid / optics.drift_period_s + optics.flicker_phase)
    return drift * (1.0 - m / 2.0 + (m / 2.0) * mean_cos)


def _vignette(width: int, height: int, strength: float) -> np.ndarray:
    """Relative illumination (H, W): 1 at the centre, ``1 − strength`` at the corners (cos⁴-like)."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    r2 = ((u - (width - 1) / 2) ** 2 + (v - (height - 1) / 2) ** 2) / (((width - 1) / 2) ** 2 + ((height - 1) / 2) ** 2)
    k = (1.0 / np.sqrt(1.0 - strength) - 1.0)
    return (1.0 / (1.0 + k * r2) ** 2).astype(np.float32)


def clutter_rows(model, spots: np.ndarray, width: int, height: int) -> np.ndarray:
    """Image rows (K, 4) — u, v px, diameter px, peak — of the clutter spots (x, y, z cm, diameter cm, peak) in view."""
    if len(spots) == 0:
        return np.empty((0, 4))
    depth = model.depth(spots[:, :3])
    uv = model.project(spots[:, :3])
    shown = (depth > 0) & np.all(np.isfinite(uv), axis=1)
    shown &= (uv[:, 0] > -5) & (uv[:, 0] < width + 5) & (uv[:, 1] > -5) & (uv[:, 1] < height + 5)
    diameter = np.maximum(model.principal_distance_px * spots[shown, 3] / depth[shown], 0.8)
    return np.column_stack([uv[shown], diameter, spots[shown, 4]])


def _draw_clutter(image: np.ndarray, rows: np.ndarray) -> None:
    """Add clutter spots (rows of :func:`clutter_rows`) to ``image``."""
    if len(rows):
        draw_spots(image, rows[:, :2], rows[:, 2], rows[:, 3], edge_sigma_px=0.7)


def static_images(lab, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera's calibration and motion background, and its clutter rows (K, 4) u, v px, diameter px, peak."""
    camera = lab.scene.cameras[index]
    model, optics = camera.model, lab.optics[index]
    image, depth = render_room(lab.room, model, camera.width, camera.height)
    image = defocus(image, depth, f_px=model.principal_distance_px, aperture_cm=optics.aperture_cm, focus_cm=optics.focus_cm)
    clutter = clutter_rows(model, lab.clutter, camera.width, camera.height)
    _draw_clutter(image, clutter)
    calibration, motion = image, image.copy()
    light = lab.light["ambient"] + lab.light["key"]
    points = lab.scene.structure.points
    draw_segments(calibration, model, lab.structure_segments(None), light)
    draw_beads(calibration, model, points, lab.scene.bead_diameter_cm, lab.bead_level)
    if lab.parked is not None:
        draw_segments(motion, model, lab.structure_segments(lab.parked), light)
        draw_beads(motion, model, lab.parked_points(), lab.scene.bead_diameter_cm, lab.bead_level)
    return calibration, motion, clutter


def _exposure_samples(scene, camera, t_mid: float) -> np.ndarray:
    """Instants across the exposure: about one per 0.5 px of the fastest target's image travel."""
    exposure = camera.exposure_s
    ends = camera.model.project(target_positions(scene.bodies, scene.targets, [t_mid - exposure / 2, t_mid + exposure / 2]))
    travel = np.nanmax(np.linalg.norm(ends[1] - ends[0], axis=-1), initial=0.0)
    samples = int(np.clip(np.ceil(travel / _BLUR_STEP_PX) + 1, 1, _MAX_SAMPLES))
    return t_mid + exposure * ((np.arange(samples) + 0.5) / samples - 0.5)


def _inside(camera, path: np.ndarray, radius_px: np.ndarray) -> np.ndarray:
    """(n,) True where every sample (n, S, 2) of a spot of radius (n,) px lies wholly in the image."""
    r = radius_px[:, None] + 1.0
    with np.errstate(invalid="ignore"):
        return np.all((path[..., 0] - r >= -0.5) & (path[..., 0] + r <= camera.width - 0.5)
                      & (path[..., 1] - r >= -0.5) & (path[..., 1] + r <= camera.height - 0.5), axis=1)


def _motion_frame(lab, index, image, rays, floor_xy, t_mid) -> tuple[np.ndarray, np.ndarray]:
    """Draw the subject and its shadows into ``image``; return truth uv (n, 2) px and visibility (n,)."""
    scene = lab.scene
    camera = scene.cameras[index]
    instants = _exposure_samples(scene, camera, t_mid)
    centres = target_positions(scene.bodies, scene.targets, instants)  # (S, n, 3)
    radii = np.array([t.diameter_cm / 2.0 for t in scene.targets])
    bodies = scene.bodies + lab.extra_bodies
    # The limbs are cast at two instants only when the targets' images travel more than 2 px.
    travel_px = len(instants) * _BLUR_STEP_PX
    limb_samples = min(len(instants), _MAX_LIMB_SAMPLES if travel_px > 2.0 else 1)
    limb_times = instants[np.round(np.linspace(0, len(instants) - 1, limb_samples)).astype(int)]
    poses = body_poses(bodies, limb_times)
    def pose_at(k):
        return {name: (rot[k], trans[k]) for name, (rot, trans) in poses.items()}
    floor_shadows(image, floor_xy, camera.model, lab.solids, pose_at(0), lab.floor_z)
    render_dynamic(image, camera.model, rays, lab.solids, pose_at, centres, radii, lab.pompoms, lab.light, limb_samples)
    path = camera.model.project(centres).transpose(1, 0, 2)  # (n, S, 2)
    uv = path.mean(axis=1)
    mid_poses = {name: (rot[0], trans[0]) for name, (rot, trans) in body_poses(bodies, [t_mid]).items()}
    centre_mid = target_positions(scene.bodies, scene.targets, [t_mid])[0]
    seen = target_visibility(lab.solids, mid_poses, camera.model, centre_mid, radii)
    radius_px = camera.model.principal_distance_px * radii / np.maximum(camera.model.depth(centre_mid), 1.0)
    visible = seen & _inside(camera, path, radius_px) & ~_on_board(camera, np.nan_to_num(uv, nan=-1e9))
    return uv, visible


def _sensor(image, optics, vignette, rng) -> np.ndarray:
    """Bloom, lens blur, vignetting, shot and read noise, 8 bits."""
    over = np.maximum(image - _FULL_WELL, 0.0)
    if over.any():
        sigma = 2.0 + image.shape[1] / 640.0
        image += optics.bloom * cv2.GaussianBlur(over, (0, 0), sigma) * np.float32(2 * np.pi * sigma**2 / 4)
    image = cv2.GaussianBlur(image, (0, 0), optics.lens_sigma_px)
    image *= vignette
    np.maximum(image, 0.0, out=image)
    sigma = np.sqrt(np.float32(optics.read_noise**2) + np.float32(optics.shot_gain) * image)
    image += gaussian_noise(rng, image.shape, 1.0) * sigma
    np.rint(image, out=image)
    np.clip(image, 0, 255, out=image)
    return image.astype(np.uint8)


class LabCamera:
    """One camera of a :class:`~tracker.render.realistic.RealisticScene`, ready to render any frame.

    Making it renders the static images (room, clutter, structure) once;
    :meth:`frame` then renders one nominal frame. Noise comes from a
    generator seeded by ``(scene seed, camera index, frame)``, so a frame
    does not depend on which frames were rendered before it.
    """

    def __init__(self, lab, index: int) -> None:
        self.lab, self.index = lab, index
        self.camera = lab.scene.cameras[index]
        self.optics = lab.optics[index]
        camera = self.camera
        if camera.readout_s:
            raise InputError(f"camera {camera.name}: the realistic renderer has a global shutter only; "
                             "render a rolling shutter with standard_trial(readout_frames=...)")
        self.calibration_base, self.motion_base, self.clutter = static_images(lab, index)
        self.lamp_gain = np.random.default_rng([lab.scene.seed, index, 8]).uniform(0.9, 1.1, size=(10, 4))
        self.leds = clutter_rows(camera.model, lab.leds, camera.width, camera.height)
        self.vignette = _vignette(camera.width, camera.height, self.optics.vignetting)
        v, u = np.mgrid[0:camera.height, 0:camera.width].astype(np.float32)
        self.rays = pixel_rays(camera.model, u, v)
        self.floor_xy = floor_points(lab.room, camera.model, camera.width, camera.height)
        self.times = camera.nominal_times()

    def frame(self, nominal: int) -> RenderedFrame:
        """Render nominal frame ``nominal`` (calibration frames first)."""
        lab, camera, optics = self.lab, self.camera, self.optics
        t_mid = float(self.times[nominal])
        exposure = camera.exposure_s
        calibration = nominal < camera.calibration_frames
        image = (self.calibration_base if calibration else self.motion_base).copy()
        n = len(lab.scene.targets)
        uv, visible = np.full((n, 2), np.nan), np.zeros(n, dtype=bool)
        if not calibration:
            uv, visible = _motion_frame(lab, self.index, image, self.rays, self.floor_xy, t_mid)
        image *= np.float32(flicker_level(optics, t_mid - exposure / 2, t_mid + exposure / 2))
        if (np.floor((t_mid + lab.blink_phase) / lab.blink_period_s * 2.0) % 2) == 0:
            _draw_clutter(image, self.leds)
        draw_panel(image, camera.panel_corners, t_mid - exposure / 2, t_mid + exposure / 2, gain=self.lamp_gain)
        rng = np.random.default_rng([lab.scene.seed, self.index, 9, int(nominal)])
        return RenderedFrame(int(nominal), t_mid, bool(calibration), _sensor(image, optics, self.vignette, rng), uv, visible)


def render_lab_camera(lab, index: int):
    """Render one camera of a :class:`~tracker.render.realistic.RealisticScene` in file order.

    Yields
    ------
    RenderedFrame
        Dropped frames are skipped, duplicated ones yielded twice.
    """
    camera = LabCamera(lab, index)
    previous = None
    for nominal in camera.camera.file_order():
        if previous is None or previous.nominal_index != nominal:
            previous = camera.frame(int(nominal))
        yield previous
