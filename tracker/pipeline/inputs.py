"""A run's user inputs, read and checked before any work starts.

The user's files (structure CSV, corrections, JCA TOML), the numeric options
and the videos (each container opened, no frame decoded) are read and
checked here, so that a mistake is reported in one line within a fraction of
a second of the command starting, before any worker process starts or any
output folder is made. The module imports nothing heavy for that reason:
numpy, the formats' readers and, for the videos, OpenCV.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from solver.structure import THESIS_STRUCTURE, Structure
from tracker.corrections import Corrections, read_corrections
from tracker.errors import ConfigError
from tracker.pipeline.camera_option import camera_index, split_camera_value
from tracker.formats.jca_toml import JCAConfig, read_jca_toml
from tracker.formats.structure_csv import read_structure_csv

__all__ = [
    "MAX_TIME_BASE_SAMPLES",
    "UserFiles",
    "read_user_files",
    "check_numbers",
    "check_time_step",
    "check_targets",
    "camera_names",
    "check_videos",
    "frame_size",
    "read_lens_files",
    "read_rolling_shutter",
    "show_progress",
]


MAX_TIME_BASE_SAMPLES = 1_000_000
"""Most samples of the common time base a ``--time-step`` may ask for.

A sample costs about a kilobyte per target through time matching and
intersection, so a million samples of a few targets already need
gigabytes; at 1000 samples/s it is a trial of 17 minutes.
"""


@dataclass(frozen=True)
class UserFiles:
    """The user's files of a run, read and checked.

    Attributes
    ----------
    structure : Structure
        Control points (the thesis's Table 3, cm, without a file).
    structure_path : Path or None
        The file ``structure`` was read from, for the run manifest.
    corrections : Corrections or None
    jca : JCAConfig or None
    lenses : tuple of LensFile or None
        Per camera, its ``--lens`` file (:func:`read_lens_files`; empty: none).
    rolling_shutter : tuple
        Per camera, its ``--rolling-shutter``: None, ``"auto"`` or the
        readout in seconds (:func:`read_rolling_shutter`; empty: none given).
    """

    structure: Structure = THESIS_STRUCTURE
    structure_path: Path | None = None
    corrections: Corrections | None = None
    jca: JCAConfig | None = None
    lenses: tuple = ()
    rolling_shutter: tuple = ()


def read_user_files(structure: Path | None, corrections: Path | None = None, jca: Path | None = None) -> UserFiles:
    """Read the structure, corrections and JCA files given (None: not given), in that order.

    Raises
    ------
    ConfigError, CorrectionsError
        A file is missing or malformed (the file, line and what to do named).
    """
    shape = THESIS_STRUCTURE if structure is None else read_structure_csv(structure)
    return UserFiles(
        structure=shape,
        structure_path=structure,
        corrections=None if corrections is None else read_corrections(corrections),
        jca=None if jca is None else read_jca_toml(jca, length_unit=shape.unit),
    )


def check_numbers(cutoff: float | None, time_step: float | None) -> None:
    """Refuse a ``--cutoff`` that is not a finite frequency ≥ 0, or a ``--time-step`` that is not a finite step > 0."""
    if cutoff is not None and not (math.isfinite(cutoff) and cutoff >= 0):
        raise ConfigError(f"--cutoff {cutoff}: give a finite frequency in Hz, > 0, or 0 for no filtering")
    if time_step is not None and not (math.isfinite(time_step) and time_step > 0):
        raise ConfigError(f"--time-step {time_step}: give a finite step in seconds, > 0 (e.g. 0.01)")


def _longest_video_s(videos: Sequence[Path]) -> float:
    """The longest video's duration by its container, s (0 when no container says)."""
    from tracker.video import VideoReader

    longest = 0.0
    for video in videos:
        with VideoReader(video) as reader:
            info = reader.info
        if info.fps_hint > 0 and info.frame_count_hint > 0:
            longest = max(longest, info.frame_count_hint / info.fps_hint)
    return longest


def check_time_step(step: float | None, videos: Sequence[Path]) -> None:
    """Refuse a ``--time-step`` (finite, > 0: :func:`check_numbers`) not shorter than the trial, or needing too much memory."""
    if step is None:
        return
    longest = _longest_video_s(videos)
    if longest > 0 and step >= longest:
        raise ConfigError(
            f"--time-step {step:g} s is as long as the trial or longer (the longest video lasts {longest:.3g} s); "
            "give a step shorter than the trial, such as the frame interval"
        )
    if longest / step > MAX_TIME_BASE_SAMPLES:
        raise ConfigError(
            f"--time-step {step:g} s would make a time base of {longest / step:,.0f} samples over "
            f"{longest:.3g} s, needing gigabytes of memory; give a step of at least "
            f"{longest / MAX_TIME_BASE_SAMPLES:.2g} s"
        )


def check_targets(targets: int | None) -> None:
    """Refuse a ``--targets`` below 1."""
    if targets is not None and targets < 1:
        raise ConfigError(f"--targets is {targets}; give the number of markers filmed (1 or more)")


def camera_names(videos: Sequence[Path]) -> tuple[str, ...]:
    """Camera names: the videos' file stems (SPEC §2), which must differ."""
    names = tuple(Path(v).stem for v in videos)
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in seen:
            raise ConfigError(
                f"videos {videos[seen[name]]} and {videos[i]} both give the camera name {name!r}; "
                "rename one file so every camera has its own name"
            )
        seen[name] = i
    return names


def check_videos(
    videos: Sequence[Path],
    calibration_videos: Sequence[Path] | None,
    corrections: Corrections | None,
    *,
    at_least: int = 2,
) -> tuple[str, ...]:
    """The checks of a run's videos before any work: the cameras' names, or the user's mistake.

    A caller runs them before it creates the output folder, so that a run
    refused here leaves nothing behind.

    Parameters
    ----------
    videos : sequence of Path
        One video per camera.
    calibration_videos : sequence of Path or None
        A separate calibration video per camera, in the same order.
    corrections : Corrections or None
        Its camera column is checked against the cameras' names.
    at_least : int
        Fewest videos (2 for ``process``, 1 for ``track``).

    Returns
    -------
    tuple of str
        The cameras' names (:func:`camera_names`).

    Raises
    ------
    ConfigError
        Too few videos, calibration videos that do not pair with them, two
        videos with one name.
    CorrectionsError
        Corrections naming a camera not in the trial.
    VideoError
        A video is missing, empty or not one OpenCV can open (its
        container is opened, no frame decoded).
    """
    from tracker.video import VideoReader

    if len(videos) < at_least:
        raise ConfigError("cine3d process needs videos of at least two cameras; for one camera use cine3d track")
    if calibration_videos is not None and len(calibration_videos) != len(videos):
        raise ConfigError(
            f"--calibration-videos got {len(calibration_videos)} files for {len(videos)} "
            "cameras; give one calibration video per camera, in the same order"
        )
    names = camera_names(videos)
    if corrections is not None:
        corrections.check_cameras(names)
    for video in tuple(videos) + tuple(calibration_videos or ()):
        VideoReader(video).close()
    return names


def frame_size(video: Path) -> tuple[int, int]:
    """(width, height) of a video's frames, px, as its container says."""
    from tracker.video import VideoReader

    with VideoReader(video) as reader:
        return reader.info.width, reader.info.height


def read_lens_files(values: Sequence[str] | None, videos: Sequence[Path]) -> tuple:
    """``--lens CAMERA=LENS.json`` values read and checked against the run (:func:`tracker.pipeline.lens.read_lenses`).

    Returns
    -------
    tuple of LensFile or None
        Per camera (empty without ``--lens``).
    """
    if not values:
        return ()
    from tracker.pipeline.lens import read_lenses

    return read_lenses(values, camera_names(videos), [frame_size(v) for v in videos])


_SHUTTER_FORM = "CAMERA=auto or CAMERA=SECONDS (a camera's name or position, then auto or its readout in seconds)"


def _readout(option_value: str, text: str) -> str | float:
    """``"auto"`` or a readout in seconds, finite and ≥ 0, from ``text``."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        seconds = float(text)
    except ValueError:
        raise ConfigError(f"--rolling-shutter {option_value}: {text!r} is neither auto nor a number of seconds; "
                          f"give {_SHUTTER_FORM}") from None
    if not (math.isfinite(seconds) and seconds >= 0):
        raise ConfigError(f"--rolling-shutter {option_value}: a readout of {text} s; give the time from the first "
                          "image row's exposure to the last's, in seconds, ≥ 0 (0: a global shutter)")
    return seconds


def _frame_interval_hint(video: Path) -> float:
    """A video's frame interval by its container, s (NaN when the container does not say)."""
    from tracker.video import VideoReader

    with VideoReader(video) as reader:
        fps = reader.info.fps_hint
    return 1.0 / fps if fps > 0 else math.nan


def read_rolling_shutter(values: Sequence[str] | None, videos: Sequence[Path]) -> tuple:
    """Every ``--rolling-shutter CAMERA=auto|SECONDS`` parsed and checked against the run.

    A readout must be shorter than the camera's frame interval (by its
    container here; by its lights again once scanned,
    :func:`tracker.stages.shutter.resolve_shutters`).

    Parameters
    ----------
    values : sequence of str or None
        The option's values.
    videos : sequence of Path
        One video per camera.

    Returns
    -------
    tuple
        Per camera, None (not given), ``"auto"`` or the readout in seconds;
        empty when the option was not given.

    Raises
    ------
    ConfigError
        A value not ``CAMERA=auto|SECONDS``, a camera not in the run or
        given twice, a negative or non-finite readout, a readout not shorter
        than the frame interval.
    """
    if not values:
        return ()
    names = camera_names(videos)
    chosen: list = [None] * len(names)
    for value in values:
        camera, text = split_camera_value("--rolling-shutter", value, _SHUTTER_FORM)
        index = camera_index("--rolling-shutter", value, camera, names)
        if chosen[index] is not None:
            raise ConfigError(f"--rolling-shutter {value}: camera {names[index]} has a shutter given already; "
                              "give one per camera")
        chosen[index] = _readout(value, text)
        interval = _frame_interval_hint(videos[index]) if chosen[index] != "auto" else math.nan
        if chosen[index] != "auto" and chosen[index] >= interval:
            raise ConfigError(
                f"--rolling-shutter {value}: a readout of {chosen[index] * 1e3:.3g} ms is not shorter than "
                f"{names[index]}'s frame interval, {interval * 1e3:.3g} ms ({1 / interval:.4g} frames/s); "
                "give the readout in seconds, below one frame interval")
    return tuple(chosen)


def show_progress(args: argparse.Namespace) -> bool:
    """Progress bars only on a terminal and without ``--quiet``: a log file gets plain log lines."""
    return not args.quiet and sys.stderr.isatty()
