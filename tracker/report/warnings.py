"""Fill each stage's :class:`~tracker.report.report.StageReport`: figures and warnings.

One function per stage of :mod:`tracker.pipeline.process`; the sentences of the
warnings come from :mod:`tracker.stages.validate`.
"""

from __future__ import annotations

import numpy as np

from tracker.stages import validate

__all__ = ["scans", "calibration", "tracking", "naming", "points", "angles"]


def _timeline_figures(scan) -> dict:
    timeline = scan.timeline
    figures = {
        "frames": int(len(timeline.time)),
        "segments": int(len(np.unique(timeline.segment))),
        "flagged_frames": int((timeline.flag != "").sum()),
        "time_span_s": f"{np.nanmin(timeline.time):.4f}–{np.nanmax(timeline.time):.4f}",
        "blobs_per_frame": round(float(len(scan.uv) / max(scan.n_frames, 1)), 2),
    }
    shutter = _shutter(timeline)
    if shutter:
        figures["shutter"] = shutter
    return figures


def _shutter(timeline) -> str:
    """Which shutter the camera's times are for, and where its readout came from ('' when none was asked about)."""
    source = getattr(timeline, "readout_source", "")
    if not source:
        return ""
    if timeline.readout_s == 0.0:
        return "global (no rolling shutter seen on the panel)" if source == "estimated" else "global (given)"
    rates = [fit.rate for fit in timeline.segments or ()]
    frames = f", {timeline.readout_s * max(rates):.2f} frame intervals" if rates else ""
    origin = "estimated from the panel" if source == "estimated" else "given"
    return (f"rolling, readout {1000.0 * timeline.readout_s:.3f} ms{frames}, {origin}; "
            "times are the middle image row's")


def scans(stage, motion, calibration) -> None:
    """Per camera: frames, timeline segments and flags."""
    for scan in motion:
        stage.figure(scan.camera, _timeline_figures(scan))
    for scan in calibration or []:
        stage.figure(f"{scan.camera} (calibration video)", _timeline_figures(scan))

    for i, scan in enumerate(motion):
        own = [calibration[i], scan] if calibration else [scan]
        for text in validate.timing_warnings(scan.camera, own):
            stage.warn(text)


def calibration(stage, names, calibrated, dlt, lenses=()) -> None:
    """Per camera: control points found, RMS residual, identification margin, lens model."""
    for name, cal, camera in zip(names, calibrated, dlt):
        ident = cal.identification
        stage.figure(name, {
            "calibration_frames": int(len(cal.frames)),
            "control_points": int(np.isfinite(ident.uv).all(axis=1).sum()),
            "rms_px": round(float(camera.rms), 4),
            "max_residual_px": round(float(np.nanmax(camera.residuals)), 4),
            "runner_up_rms_px": round(float(ident.runner_up_rms), 3),
        })
    for name, fit in zip(names, lenses):
        stage.figures[name]["lens"] = validate.lens_figures(fit)
    for text in validate.calibration_warnings(names, calibrated, dlt):
        stage.warn(text)


def validation(stage, figures: dict) -> None:
    """The leave-out validation of the control points (:func:`validate.validate_calibration`)."""
    stage.figure("validation", figures)


def tracking(stage, results) -> None:
    """Per camera: targets tracked, where their samples came from, tracks dropped as not markers."""
    for r in results:
        sources, counts = np.unique(r.tracks.source, return_counts=True)
        stage.figure(r.camera, {
            "motion_frames": int(len(r.motion_frames)),
            "tracks": int(len(np.unique(r.tracks.target))),
            **{f"{s}_samples": int(c) for s, c in zip(sources, counts)},
            "static_spots_dropped": int(len(r.tracks.static_spots)),
            **({"not_markers_dropped": dict(r.tracks.dropped)}
               if r.tracks.dropped else {}),
        })


def naming(stage, result, cameras, named_tracks) -> None:
    """Cross-camera names, how well each camera's rays met, and targets whose images merged."""
    stage.figure("cameras_per_target", dict(result.cameras_per_target))
    if result.decision:
        stage.figure("number_of_targets", result.decision)
    if result.left_out:
        stage.figure("tracks_left_out", dict(result.left_out))
    for text in validate.target_count_warnings(result):
        stage.warn(text)
    if result.costs:
        stage.figure("median_join_residual_px", round(float(np.median(list(result.costs.values()))), 3))
    for text in result.warnings:
        stage.warn(text)
    for camera, tracks in zip(cameras, named_tracks):
        for text in validate.merged_warnings(camera, tracks):
            stage.warn(text)


def points(stage, result, structure, cutoff_hz: float | None = None, cameras=()) -> None:
    """Samples, coverage, residuals, noise, standard errors, dropped rays and cutoffs of the 3D trajectories."""
    seen2 = result.n_cameras >= 2
    with_3d = np.isfinite(result.points[..., 0])
    stage.figure("samples", int(len(result.times)))
    stage.figure("rate_hz", round(result.rate_hz, 3))
    stage.figure("targets", list(result.names))
    if seen2.any():
        stage.figure("coverage_pct", round(100.0 * float(with_3d[seen2].mean()), 2))
        stage.figure("median_residual_px", round(float(np.nanmedian(result.residual)), 4))
    _uncertainty(stage, result, structure, cameras)
    stage.figure("cutoff_hz", {n: round(float(c), 2) for n, c in zip(result.names, result.cutoff_hz)})
    unfiltered = [n for n, c, ok in zip(result.names, result.cutoff_hz, np.isfinite(result.points[..., 0]).any(axis=0))
                  if ok and not np.isfinite(c)]
    if unfiltered and cutoff_hz != 0:
        stage.warn(f"targets {', '.join(unfiltered)} left unfiltered (too few samples to choose a cutoff); "
                   "give --cutoff HZ to filter them")
    for text in validate.point_warnings(result, structure):
        stage.warn(text)
    for text in validate.dropped_warnings(result, cameras):
        stage.warn(text)


def _uncertainty(stage, result, structure, cameras) -> None:
    """Pixel noise per camera, the median standard error per axis, rays dropped as outliers."""
    if result.noise_px is not None and np.isfinite(result.noise_px).any():
        stage.figure("pixel_noise_px", {c: round(float(n), 4) for c, n in zip(cameras, result.noise_px)})
    if result.sigma is not None and np.isfinite(result.sigma).any():
        median = np.nanmedian(result.sigma.reshape(-1, 3), axis=0)
        stage.figure(f"median_sigma_{structure.unit}", dict(zip("xyz", np.round(median, 4).tolist())))
    if len(cameras) >= 3:
        stage.figure("dropped_rays", validate.dropped_rays(result, cameras) or "none")


def angles(stage, result) -> None:
    """Range of each ankle angle."""
    for name in ("dorsi_plantar", "inversion_eversion", "medial_lateral"):
        values = getattr(result.filtered, name)
        if np.isfinite(values).any():
            stage.figure(f"{name}_deg", f"{np.nanmin(values):.2f} to {np.nanmax(values):.2f}")
    if not np.isfinite(result.unfiltered.dorsi_plantar).any():
        stage.warn("no sample has all six JCA targets in 3D: no angles")
