"""Which trials a batch holds: trial folders by convention, or a ``trials.toml`` manifest.

By convention every subfolder of ``TRIALS_DIR`` holding two or more videos
(``.avi .mp4 .mkv .mov``, any case) is a trial named after the folder; its
videos, sorted by name, are its cameras, and a ``corrections.csv``,
``jca.toml`` or ``structure.csv`` in it is used for that trial. Other
subfolders are passed over (named in the log), and so is the output folder
when it lies inside ``TRIALS_DIR``.

A ``TRIALS_DIR/trials.toml`` lists the trials instead, for layouts that do not
follow the convention; then exactly the listed trials are processed::

    [[trial]]
    name = "walk01"                       # the output folder's name
    videos = ["raw/w01_a.avi", "raw/w01_b.avi"]
    calibration_videos = ["cal/a.avi", "cal/b.avi"]   # optional
    corrections = "raw/w01_corrections.csv"           # optional, also jca, structure
    cutoff = 6.0                          # optional: any option of process

Paths are relative to ``TRIALS_DIR``. A trial's own file or option wins over
the command line's option of the same name.
"""

from __future__ import annotations

import argparse
import logging
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from tracker.errors import ConfigError

__all__ = ["VIDEO_SUFFIXES", "OWN_FILES", "MANIFEST", "TrialSpec", "find_trials", "trial_arguments"]

log = logging.getLogger(__name__)

VIDEO_SUFFIXES = frozenset({".avi", ".mp4", ".mkv", ".mov"})
"""What counts as a video in a trial folder (compared in lower case)."""

OWN_FILES = {"corrections": "corrections.csv", "jca": "jca.toml", "structure": "structure.csv"}
"""A trial folder's own input files, by the process option they stand for."""

MANIFEST = "trials.toml"

_PATH_KEYS = ("videos", "calibration_videos", *OWN_FILES)


@dataclass(frozen=True)
class TrialSpec:
    """One trial of a batch.

    Attributes
    ----------
    name : str
        The trial's name: its output folder ``OUT_DIR/<name>/``.
    videos : tuple of Path
        One video per camera, in camera order.
    settings : dict
        Process options of this trial alone (``corrections``, ``jca``,
        ``structure`` and ``calibration_videos`` as paths; others as given),
        winning over the command line's.
    """

    name: str
    videos: tuple[Path, ...]
    settings: dict = field(default_factory=dict)


def find_trials(trials_dir: Path, out_dir: Path, option_names) -> list[TrialSpec]:
    """The trials under ``trials_dir``: from its ``trials.toml``, else by convention.

    Parameters
    ----------
    trials_dir : Path
    out_dir : Path
        Not a trial even when it lies inside ``trials_dir``.
    option_names : collection of str
        The process options a manifest may set (argparse ``dest`` names).

    Returns
    -------
    list of TrialSpec
        Sorted by name; at least one.

    Raises
    ------
    ConfigError
        No such folder, a malformed manifest, no trial at all.
    """
    if not trials_dir.is_dir():
        raise ConfigError(f"{trials_dir}: no such folder; give the folder that holds the trial folders")
    manifest = trials_dir / MANIFEST
    trials = _read_manifest(manifest, option_names) if manifest.is_file() else _by_convention(trials_dir, out_dir)
    if not trials:
        here = " (this folder holds videos itself: give the folder above it, or use cine3d process)"
        raise ConfigError(
            f"{trials_dir}: no trial found; a trial is a subfolder with two or more videos "
            f"({', '.join(sorted(VIDEO_SUFFIXES))}), or list the trials in {trials_dir / MANIFEST}"
            + (here if len(_videos_in(trials_dir)) >= 2 else "")
        )
    return sorted(trials, key=lambda t: t.name)


def _videos_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)


def _by_convention(trials_dir: Path, out_dir: Path) -> list[TrialSpec]:
    out = out_dir.resolve()
    trials = []
    for folder in sorted(trials_dir.iterdir()):
        if not folder.is_dir() or folder.name.startswith(".") or folder.resolve() == out:
            continue
        videos = _videos_in(folder)
        if len(videos) < 2:
            log.info("%s: %d video(s), not a trial", folder, len(videos))
            continue
        own = {option: folder / name for option, name in OWN_FILES.items() if (folder / name).is_file()}
        trials.append(TrialSpec(folder.name, tuple(videos), own))
    return trials


def _read_manifest(path: Path, option_names) -> list[TrialSpec]:
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise ConfigError(f"{path}: cannot be read as TOML ({error}); fix the file") from None
    extra = sorted(set(document) - {"trial"})
    if extra:
        raise ConfigError(f"{path}: unknown table or key {extra[0]!r}; list trials as [[trial]] tables")
    entries = document.get("trial", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise ConfigError(f"{path}: 'trial' must be [[trial]] tables, one per trial")
    allowed = set(option_names) | {"name", "videos", "calibration_videos"}
    trials, seen = [], set()
    for number, entry in enumerate(entries, start=1):
        where = f"{path}: trial {number}"
        name = entry.get("name")
        if not isinstance(name, str) or not name or name in {".", ".."} or "/" in name or "\\" in name:
            raise ConfigError(f"{where}: 'name' must be a folder name (no slashes), got {name!r}")
        if name in seen:
            raise ConfigError(f"{where}: the name {name!r} is used twice; give every trial its own name")
        seen.add(name)
        unknown = sorted(set(entry) - allowed)
        if unknown:
            raise ConfigError(f"{where} ({name}): unknown key {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
        settings = {key: _resolve(path.parent, key, value, where) for key, value in entry.items()
                    if key not in {"name", "videos"}}
        videos = _resolve(path.parent, "videos", entry.get("videos"), where)
        trials.append(TrialSpec(name, tuple(videos), settings))
    return trials


def _resolve(root: Path, key: str, value, where: str):
    """A manifest value with its paths made relative to the manifest's folder."""
    if key not in _PATH_KEYS:
        return value
    if key in {"videos", "calibration_videos"}:
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{where}: {key!r} must be a list of file paths")
        return tuple(root / v for v in value)
    if not isinstance(value, str):
        raise ConfigError(f"{where}: {key!r} must be a file path")
    return root / value


def trial_arguments(spec: TrialSpec, args: argparse.Namespace, out_dir: Path) -> argparse.Namespace:
    """The ``process`` arguments of one trial: the batch's options, the trial's own over them.

    Parameters
    ----------
    spec : TrialSpec
    args : argparse.Namespace
        The batch command's arguments (they carry every process option).
    out_dir : Path
        The batch's output folder; the trial writes into ``out_dir / spec.name``.

    Returns
    -------
    argparse.Namespace
        What :func:`tracker.pipeline.options.load_options` takes; it runs the
        trial wholly in its own process (``workers = 0``) without progress bars.
    """
    values = dict(vars(args))
    values.update(spec.settings)
    values.update(videos=list(spec.videos), out=out_dir / spec.name, workers=0, quiet=True)
    values.setdefault("calibration_videos", None)
    if values["calibration_videos"] is not None:
        values["calibration_videos"] = list(values["calibration_videos"])
    return argparse.Namespace(**values)
