"""``cine3d batch`` against the same trials processed one by one.

    python -m benchmarks.bench_batch [--trials 8] [--seconds 0.4] [--keep DIR]

Renders ``--trials`` small standard trials (320×256, MJPEG, each with its
own corrections and JCA files, seeds 0, 1, …), then in one run, every
command from the shell as a user types it (Python's start and imports
included):

1. each trial through ``cine3d process`` alone, one after the other (each
   run uses its default worker processes);
2. all of them through ``cine3d batch`` on the local pool (one trial per
   usable core);
3. the same through ``cine3d batch --scheduler local --workers 2`` (a Dask
   LocalCluster started by the command);

and prints the batch's time over the sum of the single runs' divided by the
cores the batch used (goal ≤ 1.15), the Dask batch's over the local pool's
(goal ≤ 1.3), and whether every data file of every trial is byte-identical
to its single run's.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DATA_FILES = ("timestamps.csv", "tracks2d.csv", "calibration.json", "points3d.csv", "points3d.c3d",
              "points3d.trc", "angles.csv")


def render_trials(root: Path, n: int, seconds: float) -> list[Path]:
    """``n`` trial folders under ``root``, each: cam1.mkv, cam2.mkv, corrections.csv, jca.toml."""
    from tracker.render import render_trial, standard_trial
    from tracker.pipeline.demo import write_demo_inputs

    folders = []
    for seed in range(n):
        folder = root / f"trial{seed + 1:02d}"
        truth = render_trial(standard_trial("small", seed=seed, motion_seconds=seconds, codec="MJPG"), folder,
                             show_progress=False)
        write_demo_inputs(folder, truth)
        for extra in folder.glob("truth.*"):
            extra.unlink()
        folders.append(folder)
    return folders


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _cine3d(*args: str) -> tuple[float, float]:
    """Wall and CPU seconds one ``cine3d`` command takes from the shell (run from this source tree).

    The CPU time (of the command and every process it started) does not
    grow when other work shares the machine; the wall time does.
    """
    cpu, start = _children_cpu(), time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "tracker.cli", *args, "-q"], capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode not in (0, 1):
        raise SystemExit(f"cine3d {' '.join(args)} failed:\n{done.stderr}")
    return seconds, _children_cpu() - cpu


def single_runs(folders: list[Path], out: Path) -> list[tuple[float, float]]:
    return [_cine3d("process", str(f / "cam1.mkv"), str(f / "cam2.mkv"), "-o", str(out / f.name),
                    "--corrections", str(f / "corrections.csv"), "--jca", str(f / "jca.toml"))
            for f in folders]


def differing(folders: list[Path], single: Path, batch: Path) -> list[str]:
    """The data files of ``batch`` that are not byte-identical to ``single``'s."""
    bad = []
    for folder in folders:
        for name in DATA_FILES:
            a, b = single / folder.name / name, batch / folder.name / name
            if a.exists() != b.exists() or (a.exists() and a.read_bytes() != b.read_bytes()):
                bad.append(f"{folder.name}/{name}")
    return bad


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=8, help="how many small trials (default 8)")
    parser.add_argument("--seconds", type=float, default=0.4, help="seconds of motion per trial (default 0.4)")
    parser.add_argument("--keep", type=Path, help="keep the trials and outputs in this folder")
    args = parser.parse_args(argv)
    root = Path(tempfile.mkdtemp(prefix="cine3d-bench-batch-")) if args.keep is None else args.keep
    try:
        folders = render_trials(root / "trials", args.trials, args.seconds)
        cores = min(len(os.sched_getaffinity(0)), len(folders))
        singles = single_runs(folders, root / "single")
        pool = _cine3d("batch", str(root / "trials"), "-o", str(root / "batch"))
        dask = _cine3d("batch", str(root / "trials"), "-o", str(root / "dask"), "--scheduler", "local",
                       "--workers", str(cores))
        walls, cpus = [w for w, _ in singles], [c for _, c in singles]
        ideal = sum(walls) / cores
        print(f"{len(folders)} trials of {args.seconds:g} s (320x256, MJPEG), {cores} cores used by the batch; "
              f"load average {os.getloadavg()[0]:.1f} at the end")
        print(f"single runs one by one: {sum(walls):.1f} s in all ({min(walls):.1f}-{max(walls):.1f} s each), "
              f"CPU {sum(cpus):.1f} s; divided by {cores} cores: {ideal:.1f} s")
        print(f"batch, local pool:      {pool[0]:.1f} s = {pool[0] / ideal:.2f} x (sum of singles / cores)   "
              f"goal <= 1.15; CPU {pool[1]:.1f} s = {pool[1] / sum(cpus):.2f} x the singles'")
        print(f"batch, Dask LocalCluster ({cores} workers): {dask[0]:.1f} s = {dask[0] / pool[0]:.2f} x the local "
              f"pool   goal <= 1.3; CPU {dask[1]:.1f} s = {dask[1] / pool[1]:.2f} x the local pool's")
        for label, folder in (("local pool", root / "batch"), ("Dask", root / "dask")):
            bad = differing(folders, root / "single", folder)
            print(f"outputs of the {label} batch byte-identical to the single runs: "
                  + ("yes" if not bad else f"NO: {', '.join(bad)}"))
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
