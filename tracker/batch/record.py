"""What a batch knows and tells: each trial's outcome, the batch's state file, ``summary.csv`` and ``summary.txt``.

The state file ``OUT_DIR/batch.json`` remembers, per trial, the fingerprint
of its inputs (every video's and file's content, see
:func:`tracker.provenance.file_fingerprint`, the options and the cine3d version)
and its summary row. It is rewritten (whole) as each trial finishes, so an
interrupted batch resumes where it stopped: a trial whose recorded
fingerprint equals this run's is not run again unless ``--force`` — also one
that failed with a user's error, which would fail the same way. A trial that
stopped on an internal error or a lost worker is not recorded, and runs
again.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
from dataclasses import asdict, dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from tracker.formats.atomic import atomic_write_text
from tracker.provenance import file_fingerprint, fingerprint
from tracker.trial import FILE_NAMES

__all__ = [
    "COLUMNS",
    "STATE_FILE",
    "TrialOutcome",
    "BatchState",
    "inputs_fingerprint",
    "summary_csv",
    "summary_text",
]

log = logging.getLogger(__name__)

COLUMNS = ("trial", "status", "error", "cameras", "targets", "samples", "completeness", "median_residual_px",
           "warnings", "seconds", "run")
"""``summary.csv``'s columns; ``run`` says whether this batch ran the trial or found it done."""

STATE_FILE = "batch.json"

# Arguments that say how to run, not what goes in: not part of a trial's fingerprint.
_NOT_INPUTS = frozenset({"command", "trials", "out", "scheduler", "workers", "force", "quiet", "verbose", "debug"})


@dataclass(frozen=True)
class TrialOutcome:
    """What happened to one trial.

    Attributes
    ----------
    trial : str
    status : {"ok", "failed"}
    error : str
        The one-line error of a failed trial ("" otherwise).
    cameras : int
    targets, samples : int or None
        Targets in ``points3d.csv`` and samples on its time base.
    completeness : float
        Fraction of (sample, target) pairs with a 3D value, 0–1 (NaN unknown).
    median_residual_px : float
        Median reprojection residual of the 3D values, px (NaN unknown).
    warnings : tuple of str
        The report's WARNING lines, without the ``WARNING`` word.
    seconds : float
        Wall time of the trial's run.
    final : bool
        True when running it again with the same inputs would give the same
        outcome (success, or a user's error): recorded, then skipped.
    run : {"processed", "skipped"}
    """

    trial: str
    status: str
    error: str = ""
    cameras: int = 0
    targets: int | None = None
    samples: int | None = None
    completeness: float = math.nan
    median_residual_px: float = math.nan
    warnings: tuple[str, ...] = ()
    seconds: float = 0.0
    final: bool = True
    run: str = "processed"

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def row(self) -> dict[str, str]:
        """The trial's ``summary.csv`` row (empty cells for what is unknown)."""
        def number(value, digits):
            return "" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"

        return {
            "trial": self.trial, "status": self.status, "error": self.error, "cameras": str(self.cameras),
            "targets": "" if self.targets is None else str(self.targets),
            "samples": "" if self.samples is None else str(self.samples),
            "completeness": number(self.completeness, 4),
            "median_residual_px": number(self.median_residual_px, 4),
            "warnings": str(len(self.warnings)) if self.ok else "", "seconds": number(self.seconds, 2),
            "run": self.run,
        }


def _identity(value: Any) -> Any:
    """A JSON-able identity of an argument: files by :func:`file_fingerprint`, lists item by item."""
    if isinstance(value, Path):
        return file_fingerprint(value) if value.is_file() else str(value)
    if isinstance(value, (list, tuple)):
        return [_identity(v) for v in value]
    return value if value is None or isinstance(value, (str, int, float, bool)) else repr(value)


def inputs_fingerprint(args, version: str) -> str:
    """The fingerprint of a trial's inputs: its ``process`` arguments' files and values, and cine3d's version."""
    parts = {key: _identity(value) for key, value in sorted(vars(args).items()) if key not in _NOT_INPUTS}
    return fingerprint(parts, version)


class BatchState:
    """``OUT_DIR/batch.json``: the trials done, with the fingerprint of their inputs and their outcome."""

    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / STATE_FILE
        self.trials: dict[str, dict] = {}
        if self.path.is_file():
            try:
                document = json.loads(self.path.read_text(encoding="utf-8"))
                self.trials = dict(document["trials"])
            except (OSError, ValueError, KeyError, TypeError) as error:
                log.warning("ignoring unreadable %s (%s): every trial runs again", self.path, error)

    def done(self, name: str, fingerprint_: str, out_dir: Path) -> TrialOutcome | None:
        """The recorded outcome of ``name`` when it was made from the same inputs (and its outputs are there)."""
        entry = self.trials.get(name)
        if not isinstance(entry, dict) or entry.get("fingerprint") != fingerprint_:
            return None
        try:
            outcome = TrialOutcome(**{**entry["outcome"], "warnings": tuple(entry["outcome"]["warnings"])})
        except (KeyError, TypeError):
            return None
        if outcome.ok and not (out_dir / name / FILE_NAMES["points3d"]).is_file():
            return None  # its outputs were removed since
        return replace(outcome, run="skipped")

    def record(self, outcome: TrialOutcome, fingerprint_: str) -> None:
        """Remember a final outcome and rewrite the file at once (so an interruption loses no finished trial)."""
        self.trials[outcome.trial] = {
            "fingerprint": fingerprint_,
            "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "outcome": {**asdict(outcome), "warnings": list(outcome.warnings)},
        }
        document = {"format": "cine3d-batch", "version": 1, "trials": self.trials}
        atomic_write_text(self.path, json.dumps(document, indent=1, sort_keys=True, allow_nan=True) + "\n")


def summary_csv(outcomes) -> str:
    """``summary.csv``: one row per trial, in trial order."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for outcome in outcomes:
        writer.writerow(outcome.row())
    return buffer.getvalue()


def summary_text(outcomes, trials_dir: Path, out_dir: Path, not_run=()) -> str:
    """``summary.txt``: counts first, then the failed trials, then the ones with warnings (lines and all).

    Parameters
    ----------
    outcomes : sequence of TrialOutcome
    trials_dir, out_dir : Path
    not_run : sequence of str
        Trials the batch did not get to (interrupted, or stopped by an error).
    """
    failed = [o for o in outcomes if not o.ok]
    warned = [o for o in outcomes if o.ok and o.warnings]
    skipped = sum(o.run == "skipped" for o in outcomes)
    lines = [
        f"cine3d batch: {len(outcomes) + len(not_run)} trials in {trials_dir} -> {out_dir}",
        f"{len(outcomes) - len(failed)} ok, {len(failed)} failed, {len(warned)} with warnings; "
        f"{skipped} skipped (done before with the same inputs)",
    ]
    if not_run:
        lines.append(f"NOT RUN: {len(not_run)} trials ({', '.join(not_run)}): the batch stopped before them; "
                     "run the same command again to go on")
    lines.append("")
    lines.append(f"FAILED ({len(failed)})" + (":" if failed else ""))
    lines += [f"  {o.trial}: {o.error}" for o in failed]
    lines.append("")
    lines.append(f"WITH WARNINGS ({len(warned)})" + (":" if warned else ""))
    for o in warned:
        lines.append(f"  {o.trial}: {len(o.warnings)} warning(s), see {out_dir / o.trial / 'report.txt'}")
        lines += [f"    {w}" for w in o.warnings]
    clean = [o.trial for o in outcomes if o.ok and not o.warnings]
    lines += ["", f"OK WITHOUT WARNINGS ({len(clean)})" + (f": {', '.join(clean)}" if clean else "")]
    return "\n".join(lines) + "\n"

