"""The report stage: every stage's figures and warnings, as ``report.txt``.

Each stage fills a :class:`StageReport` (time taken, named figures, notes
and warnings); :func:`timed_stage` times it so no stage pastes its own
timing code. :func:`render_report` lays them out::

    cine3d report
    =============
    written 2026-12-13T19:40:00+00:00 by cine3d 0.1.0
    5 stages in 42.10 s; 2 warnings

    WARNING scan: cam2: timing lights unreadable in 12 frames (1.0 %)
    WARNING reconstruct: target C outside the control volume by up to 4.2 cm

    [scan] 12.34 s
      frames: 1200
      ...

Every doubtful thing is one line that starts with ``WARNING`` (easy to
``grep``), followed by the stage's name; the per-stage sections follow.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import logging
import math
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any

import numpy as np

from tracker.formats.atomic import atomic_write_text

__all__ = ["StageReport", "Report", "timed_stage", "render_report", "write_report", "format_figure"]

logger = logging.getLogger(__name__)

_MAX_LIST = 12  # list figures longer than this are summarised


@dataclass
class StageReport:
    """What one stage did.

    Attributes
    ----------
    name : str
        Stage name (``scan``, ``calibrate``, ``reconstruct``, ...).
    seconds : float
        Wall-clock time taken, seconds; NaN if not timed.
    figures : dict
        Named figures, names carrying their unit (``rms_px``,
        ``max_gap_s``); values are numbers, strings, sequences or mappings.
    warnings : list of str
        One sentence per doubtful thing (what, where, how much).
    notes : list of str
        Plain remarks (what was done, which option was used).
    """

    name: str
    seconds: float = float("nan")
    figures: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def figure(self, name: str, value: Any) -> None:
        """Set figure ``name`` to ``value``."""
        self.figures[name] = value

    def warn(self, text: str) -> None:
        """Add a warning (also logged at WARNING level)."""
        self.warnings.append(str(text))
        logger.warning("%s: %s", self.name, text)

    def note(self, text: str) -> None:
        """Add a note."""
        self.notes.append(str(text))


@dataclass
class Report:
    """The stages of one run, in the order they ran.

    Attributes
    ----------
    title : str
    stages : list of StageReport
    """

    title: str = "cine3d report"
    stages: list[StageReport] = field(default_factory=list)

    def add(self, stage: StageReport) -> StageReport:
        """Append ``stage`` (or merge it into the stage of the same name)."""
        existing = self.get(stage.name)
        if existing is None:
            self.stages.append(stage)
            return stage
        if existing is not stage:
            existing.figures.update(stage.figures)
            existing.warnings.extend(stage.warnings)
            existing.notes.extend(stage.notes)
            if math.isfinite(stage.seconds):
                existing.seconds = (0.0 if math.isnan(existing.seconds) else existing.seconds) + stage.seconds
        return existing

    def get(self, name: str) -> StageReport | None:
        """The stage called ``name``, or None."""
        return next((s for s in self.stages if s.name == name), None)

    def stage(self, name: str) -> StageReport:
        """The stage called ``name``, created (and appended) if new."""
        return self.get(name) or self.add(StageReport(name))

    @property
    def warnings(self) -> list[str]:
        """Every warning, prefixed with its stage's name."""
        return [f"{s.name}: {w}" for s in self.stages for w in s.warnings]

    @property
    def seconds(self) -> float:
        """Total time of the timed stages, seconds."""
        return float(sum(s.seconds for s in self.stages if math.isfinite(s.seconds)))

    def render(self, header: Mapping[str, Any] | None = None) -> str:
        """The text of ``report.txt`` (see :func:`render_report`)."""
        return render_report(self.stages, title=self.title, header=header)


@contextlib.contextmanager
def timed_stage(name: str, report: Report | None = None) -> Iterator[StageReport]:
    """Time a stage and hand it a :class:`StageReport` to fill.

    Parameters
    ----------
    name : str
        Stage name.
    report : Report, optional
        Where the stage report is added when the block ends (also when it
        raises, with a note saying so).

    Yields
    ------
    StageReport
        ``seconds`` is set when the block ends.

    Examples
    --------
    >>> report = Report()
    >>> with timed_stage("scan", report) as stage:
    ...     stage.figure("frames", 1200)
    >>> report.stages[0].figures["frames"]
    1200
    """
    stage = StageReport(name)
    start = time.perf_counter()
    try:
        yield stage
    except BaseException as err:
        stage.note(f"stopped by {type(err).__name__}: {err}")
        raise
    finally:
        stage.seconds = time.perf_counter() - start
        logger.info("stage %s took %.2f s", name, stage.seconds)
        if report is not None:
            report.add(stage)


def _version() -> str:
    try:
        return importlib.metadata.version("cine3d")
    except importlib.metadata.PackageNotFoundError:
        return "(version unknown)"


def _count(n: int, word: str) -> str:
    return f"{n} {word}{'s' * (n != 1)}"


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def format_figure(value: Any) -> str:
    """A figure as report text: 4 significant digits, NaN as ``n/a``.

    Sequences of up to 12 values are listed; longer ones are summarised by
    count, min, mean and max of their finite values.
    """
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return "n/a" if not math.isfinite(float(value)) else f"{float(value):.4g}"
    if isinstance(value, str):
        return _one_line(value)
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return format_figure(value.item())
    if isinstance(value, (Sequence, np.ndarray)):
        items = list(np.asarray(value).ravel()) if isinstance(value, np.ndarray) else list(value)
        if len(items) <= _MAX_LIST:
            return ", ".join(format_figure(v) for v in items)
        numbers = np.asarray([v for v in items if isinstance(v, (int, float, np.number))], dtype=float)
        finite = numbers[np.isfinite(numbers)]
        if finite.size == 0:
            return f"{len(items)} values"
        return (f"{len(items)} values, min {finite.min():.4g}, mean {finite.mean():.4g}, "
                f"max {finite.max():.4g}")
    return _one_line(repr(value))


def _figure_lines(figures: Mapping[str, Any], indent: str) -> list[str]:
    lines = []
    for key, value in figures.items():
        if isinstance(value, Mapping):
            lines.append(f"{indent}{key}:")
            lines.extend(_figure_lines(value, indent + "  "))
        else:
            lines.append(f"{indent}{key}: {format_figure(value)}")
    return lines


def render_report(
    stages: Sequence[StageReport],
    title: str = "cine3d report",
    header: Mapping[str, Any] | None = None,
) -> str:
    """Lay out stage reports as the text of ``report.txt``.

    Parameters
    ----------
    stages : sequence of StageReport
        In the order they ran.
    title : str
        First line.
    header : mapping, optional
        Extra ``key: value`` lines under the title (inputs, options).

    Returns
    -------
    str
        Title, summary, one ``WARNING <stage>: <text>`` line per warning,
        then one section per stage with its time, figures and notes.
    """
    total = sum(s.seconds for s in stages if math.isfinite(s.seconds))
    warnings = [(s.name, w) for s in stages for w in s.warnings]
    written = datetime.now(timezone.utc).isoformat(timespec="seconds")
    lines = [title, "=" * len(title), f"written {written} by cine3d {_version()}"]
    for key, value in (header or {}).items():
        lines.append(f"{key}: {format_figure(value)}")
    lines.append(f"{_count(len(stages), 'stage')} in {total:.2f} s; {_count(len(warnings), 'warning')}")
    lines.append("")
    for stage_name, text in warnings:
        lines.append(f"WARNING {stage_name}: {_one_line(text)}")
    if warnings:
        lines.append("")
    for stage in stages:
        seconds = f" {stage.seconds:.2f} s" if math.isfinite(stage.seconds) else ""
        lines.append(f"[{stage.name}]{seconds}")
        lines.extend(_figure_lines(stage.figures, "  "))
        lines.extend(f"  note: {_one_line(note)}" for note in stage.notes)
        if stage.warnings:
            lines.append(f"  {len(stage.warnings)} warning(s), listed above")
        lines.append("")
    return "\n".join(lines).rstrip("\n") + "\n"


def write_report(
    path: str | os.PathLike[str],
    stages: Sequence[StageReport] | Report,
    title: str = "cine3d report",
    header: Mapping[str, Any] | None = None,
) -> None:
    """Write ``report.txt`` whole or not at all (see :func:`render_report`)."""
    if isinstance(stages, Report):
        title, stages = stages.title, stages.stages
    atomic_write_text(path, render_report(stages, title=title, header=header))
