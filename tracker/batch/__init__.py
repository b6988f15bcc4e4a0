"""``cine3d batch``: every trial under a folder, each into its own output folder, with a summary.

:func:`run_batch` finds the trials (:mod:`tracker.batch.trials`), skips the
ones done before with the same inputs (:mod:`tracker.batch.record`), runs the
others on a local pool or a Dask cluster (:mod:`tracker.batch.execute`) and
writes ``OUT_DIR/summary.csv`` and ``OUT_DIR/summary.txt``.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from tracker.batch.execute import TrialJob, require_dask, run_here, run_local_pool, run_on_dask
from tracker.batch.record import BatchState, TrialOutcome, inputs_fingerprint, summary_csv, summary_text
from tracker.batch.trials import TrialSpec, find_trials, trial_arguments
from tracker.errors import ConfigError, OutputError
from tracker.formats.atomic import atomic_write_text
from tracker.provenance import cine3d_version
from tracker.parallel import usable_cores

__all__ = ["BatchResult", "run_batch", "TrialSpec", "TrialOutcome", "find_trials"]

log = logging.getLogger(__name__)

# The batch command's own arguments: not process options a manifest may set.
_BATCH_ONLY = {"command", "trials", "out", "scheduler", "workers", "force", "quiet", "verbose", "debug"}


@dataclass(frozen=True)
class BatchResult:
    """What a batch did.

    Attributes
    ----------
    outcomes : tuple of TrialOutcome
        Per trial, in trial order (the skipped ones as recorded).
    text : str
        A few lines for the terminal.
    """

    outcomes: tuple[TrialOutcome, ...]
    text: str

    @property
    def all_ok(self) -> bool:
        return all(o.ok for o in self.outcomes)


def _trial_log_level(args: argparse.Namespace) -> int:
    """The trials' own log lines: their warnings are in summary.txt, so only with -v / --debug."""
    return logging.DEBUG if args.debug or args.verbose else logging.ERROR


def _prepare_out(trials_dir: Path, out_dir: Path) -> None:
    if out_dir.resolve() == trials_dir.resolve():
        raise ConfigError(f"--out {out_dir} is TRIALS_DIR itself; give another folder for the outputs")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"cannot create output folder {out_dir}: {error.strerror}; choose an --out folder "
                          "you can write") from None


def _runner(jobs: list[TrialJob], args: argparse.Namespace):
    """The trials' outcomes as they finish, from the executor the arguments choose."""
    scheduler = getattr(args, "scheduler", None)
    workers = usable_cores() if args.workers is None else args.workers
    if scheduler is not None:
        if scheduler != "local" and args.workers is not None:
            log.warning("--workers is ignored with --scheduler %s: the cluster has its own workers", scheduler)
        return run_on_dask(jobs, scheduler, max(workers, 1))
    if workers == 0:
        return run_here(jobs)
    return run_local_pool(jobs, min(workers, len(jobs)))


def _size(job: TrialJob) -> int:
    return sum(Path(v).stat().st_size for v in job.args.videos if Path(v).is_file())


def run_batch(args: argparse.Namespace, *, show_progress: bool = False) -> BatchResult:
    """Run every trial under ``args.trials`` into ``args.out`` and write the summary.

    Parameters
    ----------
    args : argparse.Namespace
        The ``batch`` command's arguments: ``trials``, ``out``,
        ``scheduler``, ``workers``, ``force``, the log switches and every
        process option.
    show_progress : bool
        A progress bar over the trials (else a log line per trial).

    Returns
    -------
    BatchResult

    Raises
    ------
    Cine3dError
        A usage error: no trials, a malformed manifest, an output folder
        that cannot be written, Dask missing or unreachable. A trial's own
        failure is in its outcome.
    """
    trials_dir, out_dir = Path(args.trials), Path(args.out)
    options = [key for key in vars(args) if key not in _BATCH_ONLY]
    specs = find_trials(trials_dir, out_dir, options)
    if getattr(args, "scheduler", None) is not None:
        require_dask()
    _prepare_out(trials_dir, out_dir)
    state, version = BatchState(out_dir), cine3d_version()
    outcomes: dict[str, TrialOutcome] = {}
    jobs, prints = [], {}
    for spec in specs:
        trial_args = trial_arguments(spec, args, out_dir)
        prints[spec.name] = inputs_fingerprint(trial_args, version)
        done = None if args.force else state.done(spec.name, prints[spec.name], out_dir)
        if done is not None:
            outcomes[spec.name] = done
        else:
            jobs.append(TrialJob(spec.name, trial_args, _trial_log_level(args), show_progress and args.debug))
    if outcomes:
        log.info("%d of %d trials done before with the same inputs: skipped (--force runs them again)",
                 len(outcomes), len(specs))
    jobs.sort(key=_size, reverse=True)  # the longest first, so the workers finish close together
    try:
        if jobs:
            _run_jobs(jobs, args, state, prints, outcomes, show_progress)
    finally:
        ordered = [outcomes[s.name] for s in specs if s.name in outcomes]
        not_run = [s.name for s in specs if s.name not in outcomes]
        atomic_write_text(out_dir / "summary.csv", summary_csv(ordered))
        atomic_write_text(out_dir / "summary.txt", summary_text(ordered, trials_dir, out_dir, not_run))
    return BatchResult(tuple(ordered), _terminal_text(ordered, out_dir))


def _run_jobs(jobs, args, state: BatchState, prints, outcomes, show_progress: bool) -> None:
    """Run the jobs, recording each outcome as it comes (an interruption keeps what finished)."""
    bar = tqdm(total=len(jobs), unit="trial", desc="trials", disable=not show_progress)
    try:
        with logging_redirect_tqdm():
            for count, (job, outcome) in enumerate(_runner(jobs, args), start=1):
                outcomes[job.name] = outcome
                if outcome.final:
                    state.record(outcome, prints[job.name])
                detail = "ok" if outcome.ok else f"FAILED: {outcome.error}"
                log.info("trial %s: %s, %.1f s (%d/%d)", job.name, detail, outcome.seconds, count, len(jobs))
                bar.update(1)
    finally:
        bar.close()


def _terminal_text(outcomes, out_dir: Path) -> str:
    failed = [o.trial for o in outcomes if not o.ok]
    warned = sum(1 for o in outcomes if o.ok and o.warnings)
    skipped = sum(1 for o in outcomes if o.run == "skipped")
    text = (f"cine3d batch: {len(outcomes)} trials: {len(outcomes) - len(failed)} ok, {len(failed)} failed"
            + (f" ({', '.join(failed)})" if failed else "") + f", {warned} with warnings, {skipped} skipped")
    return text + f"\n  summary in {out_dir / 'summary.txt'} and {out_dir / 'summary.csv'}"
