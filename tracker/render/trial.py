"""Render a :class:`~tracker.render.scene.Scene` into one video per camera plus ground truth.

Each frame is composed in float32 grey levels, in this order:

1. the camera's static base image, made once: a dark smooth random texture
   (:func:`background`), the static distractor spots and — in calibration
   frames — the structure's beads (soft discs, :func:`draw_spots`);
2. in motion frames, the visible targets, motion-blurred: the exposure is
   sampled at ``S`` evenly spaced instants (``S`` grows with the image
   displacement during the exposure, about one sample per 0.25 px), each
   target is projected at every instant and the spot is the mean of the
   ``S`` still spots;
3. the timing-light panel (:func:`tracker.render.panel.draw_panel`) for the
   exposure, drawn over whatever is behind the board;
4. Gaussian noise, then rounding and clipping to 8 bits. The noise is drawn
   by inverse-CDF lookup: 16 random bits per pixel index a table of 65536
   standard-normal quantiles (tails cut at 4.3 σ) — three times faster than
   ``Generator.standard_normal`` and as Gaussian as the test statistics see.

Frames are streamed to the writer — encoded on a second thread while the
next frame is composed, through a queue of at most a few frames — so memory
does not depend on the video's length; up to two cameras render at once.
Every random draw comes from generators seeded by ``(scene.seed, camera
index)``: the same scene renders the same frames (the container's own
metadata, e.g. Matroska's segment UID and date, still differs byte-wise).
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.special import ndtri
from tqdm import tqdm

from solver.rolling_shutter import row_time_offset_s
from tracker.lights.layout import BOARD_HEIGHT, BOARD_WIDTH, board_to_image
from tracker.render.panel import draw_panel
from tracker.render.scene import VIDEO_CODECS, CameraSetup, Scene
from tracker.render.spots import draw_spots
from tracker.render.motion import target_positions
from tracker.render.truth import CameraTruth, TrialTruth
from tracker.video import VideoWriter

__all__ = ["RenderedFrame", "background", "gaussian_noise", "render_camera", "render_trial"]

log = logging.getLogger(__name__)

#: Image displacement covered by one motion-blur sample, px.
_BLUR_STEP_PX = 0.25
_MAX_BLUR_SAMPLES = 64
#: Standard-normal quantiles at the centres of 65536 equal-probability bins.
_NORMAL_TABLE = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)
#: Frames waiting for the encoder thread at most.
_WRITE_QUEUE = 4


def gaussian_noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    """Gaussian noise by table lookup.

    Parameters
    ----------
    rng : numpy.random.Generator
    shape : tuple (H, W)
    sigma : float
        Standard deviation, grey levels.

    Returns
    -------
    ndarray of shape (H, W), float32
        Zero-mean noise with standard deviation ``sigma`` (tails cut at 4.3 σ).
    """
    count = int(shape[0]) * int(shape[1])
    index = np.frombuffer(rng.bytes(2 * count), dtype=np.uint16)
    noise = np.take(_NORMAL_TABLE, index).reshape(shape)
    noise *= np.float32(sigma)
    return noise


@dataclass(frozen=True)
class RenderedFrame:
    """One rendered frame and its truth row.

    Attributes
    ----------
    nominal_index : int
    time : float
        Mid-exposure clock time, s (of the middle image row for a rolling shutter).
    calibration : bool
    image : ndarray of shape (H, W), uint8
    target_uv : ndarray of shape (n, 2)
        Exposure-averaged target centroids, px (NaN when absent).
    visible : ndarray of shape (n,), bool
    target_times : ndarray of shape (n,), or None
        Time at which each ``target_uv`` holds, s: ``time`` for a global
        shutter, the time of the target's image row for a rolling one
        (None: ``time`` for all).
    """

    nominal_index: int
    time: float
    calibration: bool
    image: np.ndarray
    target_uv: np.ndarray
    visible: np.ndarray
    target_times: np.ndarray | None = None


def background(camera: CameraSetup, rng: np.random.Generator) -> np.ndarray:
    """The camera's static background: a dark, smooth random texture.

    Parameters
    ----------
    camera : CameraSetup
        Supplies the size, ``background_level``, ``background_texture`` (std,
        grey levels) and ``texture_scale_px`` (Gaussian correlation length).
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of shape (H, W), float32
        Grey levels; plus a left-to-right ramp of ± ``background_ramp`` levels.
    """
    h, w = camera.height, camera.width
    field = rng.standard_normal((h, w), dtype=np.float32)
    sigma = float(camera.texture_scale_px)
    field = cv2.GaussianBlur(field, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    std = float(field.std())
    if std > 0:
        field *= camera.background_texture / std
    ramp = np.linspace(-camera.background_ramp, camera.background_ramp, w, dtype=np.float32)[None, :]
    return (field + ramp + np.float32(camera.background_level)).astype(np.float32)


def _spot_diameters(camera: CameraSetup, points: np.ndarray, diameters_cm: np.ndarray) -> np.ndarray:
    """Image diameter of spheres at ``points`` (..., 3) cm: f d / depth, px."""
    depth = camera.model.depth(points)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(depth > 0, camera.model.principal_distance_px * diameters_cm / depth, np.nan)


def _on_board(camera: CameraSetup, uv: np.ndarray) -> np.ndarray:
    """(n,) True where image points ``uv`` (n, 2) px fall on the timing-light board."""
    inverse = np.linalg.inv(board_to_image(camera.panel_corners))
    hom = np.column_stack([uv, np.ones(len(uv))]) @ inverse.T
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = hom[:, 0] / hom[:, 2], hom[:, 1] / hom[:, 2]
    return (x >= 0) & (x <= BOARD_WIDTH) & (y >= 0) & (y <= BOARD_HEIGHT)


def _occluded(scene: Scene, camera: CameraSetup, time: float) -> np.ndarray:
    """(n,) True for the targets that ``camera`` cannot see at mid-exposure ``time`` s."""
    hidden = np.zeros(len(scene.targets), dtype=bool)
    names = scene.target_names
    for occlusion in camera.occlusions:
        if occlusion.start_s <= time <= occlusion.end_s:
            hidden[names.index(occlusion.target)] = True
    return hidden


def _draw_camera_panel(image: np.ndarray, camera: CameraSetup, t_mid: float, gain: np.ndarray) -> None:
    """Draw the panel as ``camera`` exposes it in the frame whose (middle row's) mid-exposure is ``t_mid``."""
    exposure = camera.exposure_s
    if not camera.readout_s:
        draw_panel(image, camera.panel_corners, t_mid - exposure / 2, t_mid + exposure / 2, gain=gain)
        return
    row0 = t_mid + row_time_offset_s(0.0, camera.readout_s, camera.height)  # row 0's mid-exposure
    draw_panel(image, camera.panel_corners, row0 - exposure / 2, row0 + exposure / 2, gain=gain,
               row_delay_s=camera.row_delay_s)


def render_camera(scene: Scene, index: int) -> Iterator[RenderedFrame]:
    """Render one camera's frames in file order (drops and duplicates applied).

    A rolling-shutter camera (``readout_s`` > 0) exposes each image row at
    its own time: the panel's lamps are drawn row by row, each row showing
    the lamps lit for the fraction of its own exposure, and each target's
    spot is drawn whole where the target is at the time of the spot's
    centre row (iterated: the row depends on the time). A spot is a few
    pixels tall and the rows of it span microseconds, so drawing it per row
    would only shear it, by the image speed times the row delay per row
    (~0.01 px for the standard trial at a 0.8-frame readout), leaving its
    centroid where the centre row's time puts it to first order; drawn
    whole, the truth is exact: the spot's centroid is the truth position
    at the truth time (``CameraTruth.target_times``).

    Parameters
    ----------
    scene : Scene
    index : int
        Camera index in ``scene.cameras``.

    Yields
    ------
    RenderedFrame
    """
    camera = scene.cameras[index]
    rng = np.random.default_rng([scene.seed, index])
    base = background(camera, rng)
    lamp_gain = rng.uniform(0.92, 1.08, size=(10, 4))
    if len(camera.distractors):
        draw_spots(base, camera.distractors[:, :2], camera.distractors[:, 2], camera.distractors[:, 3])
    cal_base = base.copy()
    beads_uv = camera.model.project(scene.structure.points)
    bead_d = _spot_diameters(camera, scene.structure.points, np.full(len(scene.structure), scene.bead_diameter_cm))
    shown = np.isfinite(bead_d)
    draw_spots(cal_base, beads_uv[shown], bead_d[shown], scene.bead_peak)

    n_targets = len(scene.targets)
    diameters_cm = np.array([t.diameter_cm for t in scene.targets])
    peaks = np.array([t.peak for t in scene.targets])
    times = camera.nominal_times()
    exposure = camera.exposure_s
    rendered: dict[int, RenderedFrame] = {}
    for nominal in camera.file_order():
        if nominal in rendered:  # a duplicated frame is the same image again
            yield rendered.pop(nominal)
            continue
        t_mid = float(times[nominal])
        calibration = nominal < camera.calibration_frames
        image = (cal_base if calibration else base).copy()
        uv = np.full((n_targets, 2), np.nan)
        visible = np.zeros(n_targets, dtype=bool)
        target_times = np.full(n_targets, t_mid)
        if not calibration and n_targets:
            uv, visible, target_times = _draw_targets(scene, camera, image, t_mid, exposure, diameters_cm, peaks)
        _draw_camera_panel(image, camera, t_mid, lamp_gain)
        if camera.noise_sigma > 0:
            image += gaussian_noise(rng, image.shape, camera.noise_sigma)
        np.rint(image, out=image)
        np.clip(image, 0, 255, out=image)
        frame = RenderedFrame(int(nominal), t_mid, bool(calibration), image.astype(np.uint8), uv, visible, target_times)
        if nominal in camera.duplicated_frames:
            rendered[nominal] = frame
        yield frame


def _positions_at(scene, times) -> np.ndarray:
    """Targets' 3D positions (S, n, 3) cm at instants (S,) s, or each target at its own instants (S, n)."""
    times = np.asarray(times, dtype=float)
    if times.ndim == 1:
        return target_positions(scene.bodies, scene.targets, times)
    every = target_positions(scene.bodies, scene.targets, times.ravel()).reshape(*times.shape, times.shape[1], 3)
    own = np.arange(times.shape[1])
    return every[:, own, own]  # (S, n, 3): target j at its own instants times[:, j]


def _row_times(scene, camera, t_mid: float) -> np.ndarray:
    """Per target (n,), the mid-exposure time of the image row its spot's centre is on, s.

    A rolling shutter exposes row ``v`` at ``t_mid + (v - (H - 1) / 2) * readout / H``
    (``t_mid`` the middle row's); the spot is drawn whole at its centre
    row's time (see :func:`render_camera`). The row depends on the time it
    is seen at, so the two are iterated; the shift per iteration shrinks by
    the image speed times the row delay (a few hundredths at most), so three
    iterations leave far under a nanosecond.
    """
    mids = np.full(len(scene.targets), t_mid)
    for _ in range(3):
        v = camera.model.project(_positions_at(scene, mids[None, :]))[0, :, 1]
        mids = t_mid + np.nan_to_num(row_time_offset_s(v, camera.readout_s, camera.height))
    return mids


def _draw_targets(scene, camera, image, t_mid, exposure, diameters_cm, peaks):
    """Draw the motion-blurred targets of one frame.

    Returns truth (n, 2) px, visibility (n,) and the time (n,) s at which
    each target's truth position holds: the frame's time for a global
    shutter, its centre row's for a rolling one.
    """
    if camera.readout_s:
        mids = _row_times(scene, camera, t_mid)
        span = np.array([-0.5, 0.5])[:, None] * exposure + mids[None, :]
    else:
        mids = np.full(len(scene.targets), t_mid)
        span = [t_mid - exposure / 2, t_mid + exposure / 2]
    ends_uv = camera.model.project(_positions_at(scene, span))  # (2, n, 2)
    travel = np.nanmax(np.linalg.norm(ends_uv[1] - ends_uv[0], axis=-1), initial=0.0)
    samples = int(np.clip(np.ceil(travel / _BLUR_STEP_PX) + 1, 1, _MAX_BLUR_SAMPLES))
    steps = exposure * ((np.arange(samples) + 0.5) / samples - 0.5)
    instants = steps[:, None] + mids[None, :] if camera.readout_s else t_mid + steps
    positions = _positions_at(scene, instants)  # (S, n, 3)
    path = camera.model.project(positions).transpose(1, 0, 2)  # (n, S, 2)
    uv = path.mean(axis=1)
    decoyed = np.zeros(len(scene.targets), dtype=bool)
    for decoy in camera.decoys:  # the spot drawn elsewhere; the truth keeps where the target is
        if decoy.start_s <= t_mid <= decoy.end_s:
            index = scene.target_names.index(decoy.target)
            path[index] = path[index] + np.asarray(decoy.offset_px, dtype=float)
            decoyed[index] = True
    diameter = _spot_diameters(camera, target_positions(scene.bodies, scene.targets, [t_mid])[0], diameters_cm)
    radius = diameter / 2.0 + 1.0
    with np.errstate(invalid="ignore"):
        inside = (
            (np.nanmin(path[..., 0], axis=1) - radius >= -0.5)
            & (np.nanmax(path[..., 0], axis=1) + radius <= camera.width - 0.5)
            & (np.nanmin(path[..., 1], axis=1) - radius >= -0.5)
            & (np.nanmax(path[..., 1], axis=1) + radius <= camera.height - 0.5)
        )
    in_front = np.all(np.isfinite(path), axis=(1, 2)) & np.isfinite(diameter)
    drawn = in_front & ~_occluded(scene, camera, t_mid)
    if drawn.any():
        draw_spots(image, path[drawn], diameter[drawn], peaks[drawn])
    visible = drawn & inside & ~decoyed & ~_on_board(camera, np.nan_to_num(uv, nan=-1e9))
    return uv, visible, mids


class _EncoderThread:
    """Encode frames on a worker thread (OpenCV releases the GIL while encoding).

    ``put`` blocks when ``_WRITE_QUEUE`` frames are waiting, so memory stays
    bounded. Leaving the ``with`` block drains the queue, closes every writer
    and re-raises an error of the worker.
    """

    def __init__(self, writers: dict) -> None:
        self.writers = writers
        self.queue: queue.Queue = queue.Queue(maxsize=_WRITE_QUEUE)
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="render-encoder", daemon=True)

    def _run(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                return
            if self.error is None:
                try:
                    self.writers[item[0]].write(item[1])
                except Exception as err:  # handed to the main thread in __exit__
                    self.error = err

    def put(self, name: str, image: np.ndarray) -> None:
        if self.error is not None:
            raise self.error
        self.queue.put((name, image))

    def __enter__(self) -> "_EncoderThread":
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.queue.put(None)
        self.thread.join()
        for writer in self.writers.values():
            writer.close()
        if self.error is not None and exc[0] is None:
            raise self.error


def _truth_for(scene: Scene, index: int, video: str, frames: list) -> CameraTruth:
    camera = scene.cameras[index]
    n = len(scene.targets)
    return CameraTruth(
        name=camera.name,
        video=video,
        width=camera.width,
        height=camera.height,
        rate_hz=float(camera.rate_hz),
        exposure_s=float(camera.exposure_s),
        coefficients=camera.model.coefficients(),
        control_points_uv=camera.model.project(scene.structure.points),
        frame_times=np.array([f[0] for f in frames], dtype=float),
        calibration=np.array([f[1] for f in frames], dtype=bool),
        nominal_index=np.array([f[2] for f in frames], dtype=int),
        target_uv=np.array([f[3] for f in frames], dtype=float).reshape(len(frames), n, 2),
        visible=np.array([f[4] for f in frames], dtype=bool).reshape(len(frames), n),
        target_times=np.array([f[5] for f in frames], dtype=float).reshape(len(frames), n),
        readout_s=float(camera.readout_s),
        panel_corners=camera.panel_corners.copy(),
        distractors=camera.distractors.copy(),
    )


def _render_camera_files(scene: Scene, index: int, out: Path, separate: bool, bar, renderer, writer) -> tuple:
    """Render camera ``index`` into its file(s); return (main CameraTruth, calibration CameraTruth or None)."""
    camera = scene.cameras[index]
    ext = VIDEO_CODECS[scene.codec]
    main_name = camera.name + ext
    cal_name = camera.name + "_cal" + ext
    rows: dict[str, list] = {main_name: [], cal_name: []}
    writers = {main_name: writer(out / main_name, camera.width, camera.height, camera.rate_hz, scene.codec)}
    if separate:
        writers[cal_name] = writer(out / cal_name, camera.width, camera.height, camera.rate_hz, scene.codec)
    with _EncoderThread(writers) as encoder:
        for frame in renderer(scene, index):
            name = cal_name if (separate and frame.calibration) else main_name
            encoder.put(name, frame.image)
            times = np.full(len(frame.visible), frame.time) if frame.target_times is None else frame.target_times
            rows[name].append((frame.time, frame.calibration, frame.nominal_index, frame.target_uv, frame.visible, times))
            bar.update(1)
    log.info("rendered %s: %d frames at %g frames/s", camera.name, len(camera.file_order()), camera.rate_hz)
    main = _truth_for(scene, index, main_name, rows[main_name])
    return main, (_truth_for(scene, index, cal_name, rows[cal_name]) if separate else None)


def render_trial(
    scene: Scene,
    out_dir,
    *,
    calibration_videos: bool | None = None,
    show_progress: bool = False,
    workers: int | None = None,
    renderer=render_camera,
    writer=VideoWriter,
) -> TrialTruth:
    """Render every camera's video(s) into ``out_dir`` and save the truth beside them.

    Parameters
    ----------
    scene : Scene
    out_dir : str or Path
        Folder for ``<camera><ext>`` videos (``cam1.mkv`` …), optional
        ``<camera>_cal<ext>`` calibration videos, ``truth.npz`` and
        ``truth.json``; created if missing.
    calibration_videos : bool or None, optional
        Override ``scene.calibration_videos``.
    show_progress : bool, optional
        A tqdm progress bar on stderr.
    workers : int or None, optional
        Cameras rendered at the same time, each on its own thread (numpy and
        OpenCV release the GIL for the heavy work). Default: up to 2.
        The output does not depend on it.
    renderer : callable, optional
        ``renderer(scene, index)`` yields the camera's :class:`RenderedFrame`
        s in file order (default :func:`render_camera`; the realistic preset
        passes its own).
    writer : callable, optional
        ``writer(path, width, height, fps, codec)`` → an object with
        ``write(grey)`` and ``close()`` (default
        :class:`~tracker.video.VideoWriter`).

    Returns
    -------
    TrialTruth
        With ``folder`` set to ``out_dir``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    separate = scene.calibration_videos if calibration_videos is None else calibration_videos
    count = len(scene.cameras)
    workers = min(count, 2) if workers is None else max(1, min(int(workers), count))
    total = sum(len(c.file_order()) for c in scene.cameras)
    with tqdm(total=total, disable=not show_progress, unit="frame", desc="render") as bar:
        with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="render") as pool:
            results = list(pool.map(lambda i: _render_camera_files(scene, i, out, separate, bar, renderer, writer), range(count)))
    mains = [main for main, _ in results]
    cals = [cal for _, cal in results if cal is not None]
    truth = TrialTruth(
        cameras=tuple(mains),
        calibration_cameras=tuple(cals),
        target_names=scene.target_names,
        targets=scene.targets,
        bodies=scene.bodies,
        structure=scene.structure,
        jca=scene.jca,
        seed=scene.seed,
        codec=scene.codec,
        folder=out,
    )
    truth.save(out)
    return truth
