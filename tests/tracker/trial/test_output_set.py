"""The output set: switched in whole, with its manifest; locked; whole after any interruption."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tracker.errors import OutputError
from tracker.formats import atomic, output_set
from tracker.trial import MemoryTrial, TrialFolder

ROOT = Path(__file__).resolve().parents[3]


def _run(trial, texts: dict[str, str], videos=(), **kwargs) -> None:
    """One run that saves a report and plots named in ``texts`` ({name: content})."""
    with trial.open_run("process", videos, cameras=[Path(v).stem for v in videos], **kwargs):
        for name, text in texts.items():
            if name == "report.txt":
                trial.save_report(text)
            else:
                trial.save_plot(name, text.encode())


def _set(folder: Path) -> dict[str, bytes]:
    """Every file of ``folder`` outside ``stages/``, by relative name."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.relative_to(folder).parts[0] != "stages"}


def _check_whole(folder: Path) -> dict:
    """Assert ``folder`` is exactly one run's set: its manifest lists every other file with its hash."""
    manifest = json.loads((folder / "manifest.json").read_text())
    files = _set(folder)
    files.pop("manifest.json")
    foreign = {name for name in files if name.startswith("mine")}
    assert {k: hashlib.sha256(v).hexdigest() for k, v in files.items() if k not in foreign} == manifest["files"]
    return manifest


def _no_leftovers(folder: Path) -> None:
    beside = sorted(p.name for p in folder.parent.iterdir() if p.name.startswith(f".{folder.name}."))
    assert beside == [f".{folder.name}.cine3d-lock"]
    assert not [p for p in folder.rglob("*") if ".tmp" in p.name]


def test_a_run_replaces_the_whole_set_and_keeps_the_cache_and_a_persons_files(tmp_path):
    video = tmp_path / "cam1.avi"
    video.write_bytes(b"frames")
    trial = TrialFolder(tmp_path / "out")
    _run(trial, {"report.txt": "first\n", "angles": "old angles"}, [video])
    (trial.stages / "cam1.scan.npz").write_bytes(b"cache")
    (trial.path / "mine.txt").write_text("a person's note")
    _run(trial, {"report.txt": "second\n"}, [video], options={"cutoff_hz": 6.0})
    manifest = _check_whole(trial.path)
    assert sorted(_set(trial.path)) == ["manifest.json", "mine.txt", "report.txt"]  # angles.png went with its run
    assert (trial.stages / "cam1.scan.npz").read_bytes() == b"cache"
    assert manifest["command"] == "process" and manifest["options"] == {"cutoff_hz": 6.0}
    camera = manifest["cameras"][0]
    assert camera["video"] == str(video.resolve()) and camera["calibration_video"] is None
    assert camera["fingerprint"] == "blake2b:" + hashlib.blake2b(b"frames", digest_size=32).hexdigest()
    assert trial.load_manifest() == manifest
    _no_leftovers(trial.path)


def test_memory_trial_keeps_only_the_runs_set():
    trial = MemoryTrial()
    _run(trial, {"report.txt": "first\n", "angles": "a"})
    cache = trial.scan_cache("cam1", "cam1.avi", "options", content="blake2b:0").path
    cache.write_bytes(b"cache")
    _run(trial, {"report.txt": "second\n"})
    assert sorted(trial.files) == ["manifest.json", "report.txt"] and cache.read_bytes() == b"cache"
    assert trial.load_manifest()["files"] == {"report.txt": hashlib.sha256(b"second\n").hexdigest()}
    with pytest.raises(RuntimeError), trial.open_run("process", [], cameras=[]):
        trial.save_report("never\n")
        raise RuntimeError("stage failed")
    assert trial.load_report() == "second\n"


def test_a_failed_run_leaves_the_earlier_set(tmp_path):
    trial = TrialFolder(tmp_path / "out")
    _run(trial, {"report.txt": "first\n", "angles": "a"})
    before = _set(trial.path)
    with pytest.raises(KeyboardInterrupt), trial.open_run("process", [], cameras=[]):
        trial.save_report("half\n")
        raise KeyboardInterrupt
    assert _set(trial.path) == before
    _no_leftovers(trial.path)


def test_a_full_disk_leaves_the_earlier_set(tmp_path, monkeypatch):
    trial = TrialFolder(tmp_path / "out")
    _run(trial, {"report.txt": "first\n", "angles": "a"})
    before = _set(trial.path)
    real_replace = os.replace

    def full(source, target):
        if Path(target).name == "angles.png":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_replace(source, target)

    monkeypatch.setattr(atomic.os, "replace", full)
    with pytest.raises(OutputError, match="No space left on device"):
        _run(trial, {"report.txt": "second\n", "angles": "b"})
    assert _set(trial.path) == before
    _no_leftovers(trial.path)


def test_a_second_run_into_the_folder_is_refused(tmp_path):
    first, second = TrialFolder(tmp_path / "out"), TrialFolder(tmp_path / "out")
    with first.open_run("process", [], cameras=[]):
        with pytest.raises(OutputError, match=rf"another cine3d run \(process {os.getpid()}\) is writing into"):
            _run(second, {"report.txt": "second\n"})
        first.save_report("first\n")
    assert first.load_report() == "first\n"
    _run(second, {"report.txt": "second\n"})  # free again


def test_without_folder_exchange_the_two_renames_do(tmp_path, monkeypatch):
    monkeypatch.setattr(output_set, "exchange_folders", lambda a, b: False)
    trial = TrialFolder(tmp_path / "out")
    _run(trial, {"report.txt": "first\n"})
    (trial.path / "mine.txt").write_text("kept")
    _run(trial, {"report.txt": "second\n"})
    assert trial.load_report() == "second\n" and (trial.path / "mine.txt").read_text() == "kept"
    _no_leftovers(trial.path)


# A run in another process, paused at one point of the switch so that the test can signal it.
_PAUSED_RUN = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from tracker.formats import output_set
    from tracker.trial import TrialFolder

    folder, where, seconds = Path(sys.argv[1]), sys.argv[2], float(sys.argv[3])

    def pause(name):
        real = getattr(output_set, name)
        def paused(*args, **kwargs):
            if where == "after-" + name:
                real(*args, **kwargs)
            print("paused", flush=True)
            time.sleep(seconds)
            return real(*args, **kwargs)
        setattr(output_set, name, paused)

    trial = TrialFolder(folder)
    if where == "writing":
        trial.save_plot = lambda *a: (print("paused", flush=True), time.sleep(30))
    else:
        pause(where.removeprefix("after-"))
    with trial.open_run("process", [], cameras=[]):
        trial.save_report("new\\n")
        trial.save_plot("angles", b"new angles")
""")


def _killed_run(folder: Path, where: str, sig: int, seconds: float) -> None:
    child = subprocess.Popen([sys.executable, "-c", _PAUSED_RUN, str(folder), where, str(seconds)], cwd=ROOT,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline() == "paused\n"
        os.kill(child.pid, sig)
        child.wait(timeout=10)
    finally:
        child.kill()
        child.stdout.close()


@pytest.mark.parametrize("where, sig, new", [
    ("writing", signal.SIGKILL, False),
    ("writing", signal.SIGINT, False),
    ("_carry", signal.SIGKILL, False),
    ("after-_carry", signal.SIGKILL, False),
    ("after-_carry", signal.SIGTERM, True),  # held until the switch is done: the new set, whole
    ("after-exchange_folders", signal.SIGKILL, True),
])
def test_a_killed_run_leaves_one_whole_set(tmp_path, where, sig, new):
    """SIGKILL leaves the work to the next start; SIGINT/SIGTERM are handled before the switch, held during it."""
    trial = TrialFolder(tmp_path / "out")
    _run(trial, {"report.txt": "old\n", "trajectories_3d": "old plot"})
    (trial.stages / "cam1.scan.npz").write_bytes(b"cache")
    (trial.path / "mine.txt").write_text("kept")
    old = _set(trial.path)
    _killed_run(trial.path, where, sig, 0.3 if sig == signal.SIGTERM else 30)
    if (trial.path / "manifest.json").exists():  # before recovery: never a mix
        _check_whole(trial.path)
    reopened = TrialFolder(tmp_path / "out")  # recovers
    _check_whole(reopened.path)
    if new:
        assert reopened.load_report() == "new\n" and not (reopened.path / "trajectories_3d.png").exists()
    else:
        assert _set(reopened.path) == old
    assert (reopened.stages / "cam1.scan.npz").read_bytes() == b"cache"
    assert (reopened.path / "mine.txt").read_text() == "kept"
    _no_leftovers(reopened.path)


_WORKERS = textwrap.dedent("""
    import time
    from tracker.parallel import worker_pool
    if __name__ == "__main__":
        with worker_pool(1) as pool:  # the worker is spawned now and starts importing
            time.sleep(0.3)
            print("started", flush=True)
            time.sleep(30)
""")


def children(pid: int) -> list[int]:
    """Processes whose parent is ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


def alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_workers_exit_when_their_parent_is_killed(tmp_path):
    """Killed while the worker starts or works: either way it sees its parent gone."""
    script = tmp_path / "run_workers.py"
    script.write_text(_WORKERS)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # this checkout's code, as the workers' too
    child = subprocess.Popen([sys.executable, str(script)], cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline() == "started\n"
        workers = children(child.pid)
        assert workers  # the worker and multiprocessing's resource tracker
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=5)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and any(alive(w) for w in workers):
            time.sleep(0.05)
        assert not any(alive(w) for w in workers)
    finally:
        child.kill()
        child.stdout.close()
