"""``cine3d batch``: tiny trials, one broken, on the local pool and on a Dask LocalCluster.

Truths: the broken trial is reported with its error and the other still
runs (walk2 on the local pool, walk1 on Dask); their outputs are byte for byte those of single ``cine3d process`` runs
with the same files (so the trial folder's own corrections and JCA files were
used); a second run skips every trial; a trial whose record is gone runs
again (resume); nothing of the cluster is left running.
"""

import csv
import json
import shutil

import numpy as np
import psutil
import pytest

from tracker.batch.execute import DASK_MISSING
from tracker.batch.trials import find_trials
from tracker.cli import main
from tracker.errors import ConfigError
from tracker.formats.points3d_csv import read_points3d_csv
from tracker.render import render_trial, standard_trial
from tracker.pipeline.demo import write_demo_inputs

from tests.tracker.formats.test_trc import read_trc_strictly

DATA_FILES = ("timestamps.csv", "tracks2d.csv", "calibration.json", "points3d.csv", "points3d.c3d", "points3d.trc")
PROCESS_OPTIONS = ("structure", "corrections", "jca", "time_step", "cutoff", "time_matching")


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    """TRIALS_DIR with walk1 and walk2 (0.1 s of motion each, their own corrections; walk1 a JCA file) and a broken one.

    walk2 has no JCA file, so no angles (and no angle plot, a third of a
    small run's drawing): a batch must give it none either.
    """
    root = tmp_path_factory.mktemp("trials")
    for seed, name in ((3, "walk1"), (4, "walk2")):
        truth = render_trial(standard_trial("small", seed=seed, motion_seconds=0.1), root / name, show_progress=False)
        write_demo_inputs(root / name, truth)
        for extra in ("truth.json", "truth.npz") + ("jca.toml",) * (name == "walk2"):
            (root / name / extra).unlink(missing_ok=True)
    (root / "broken").mkdir()
    shutil.copy(root / "walk1" / "cam1.mkv", root / "broken" / "cam1.mkv")
    (root / "broken" / "cam2.mkv").write_bytes(b"these bytes are not a video")
    (root / "notes").mkdir()  # one video or none: not a trial
    (root / "notes" / "only.avi").write_bytes(b"x")
    return root


def _single(trials, out, name):
    """``cine3d process`` of one trial with its folder's files, all in one process (as a batch worker runs it).

    That a run's worker processes do not change its bytes is
    test_process's ``test_one_lane_or_two_give_the_same_bytes``.
    """
    folder = trials / name
    jca = ["--jca", str(folder / "jca.toml")] if (folder / "jca.toml").exists() else []
    code = main(["process", str(folder / "cam1.mkv"), str(folder / "cam2.mkv"), "-o", str(out / name),
                 "--corrections", str(folder / "corrections.csv"), *jca, "-q", "--workers", "0"])
    assert code == 0
    return out


@pytest.fixture(scope="module")
def singles_folder(tmp_path_factory):
    return tmp_path_factory.mktemp("singles")


@pytest.fixture(scope="module")
def single_walk1(trials, singles_folder):
    return _single(trials, singles_folder, "walk1")


@pytest.fixture(scope="module")
def single_walk2(trials, singles_folder):
    return _single(trials, singles_folder, "walk2")


@pytest.fixture(scope="module")
def singles(single_walk1, single_walk2):
    """The folder of each good trial's single ``cine3d process`` output folder."""
    return single_walk1


def _summary(out):
    with open(out / "summary.csv", newline="") as handle:
        return {row["trial"]: row for row in csv.DictReader(handle)}


def _check_batch(out, singles, good=("walk1", "walk2")):
    rows = _summary(out)
    assert list(rows) == ["broken", *good]
    assert rows["broken"]["status"] == "failed" and "cam2.mkv" in rows["broken"]["error"]
    assert not (out / "broken").exists()  # refused before any work: nothing written
    for name in good:
        assert rows[name]["status"] == "ok" and rows[name]["error"] == "" and rows[name]["cameras"] == "2"
        assert int(rows[name]["samples"]) > 0 and 0 < float(rows[name]["completeness"]) <= 1
        for file in DATA_FILES:
            assert (out / name / file).read_bytes() == (singles / name / file).read_bytes(), (name, file)
        # the trial's own JCA file was used: angles for walk1, none for walk2 which has none
        has_jca = name == "walk1"
        assert (out / name / "angles.csv").exists() == (singles / name / "angles.csv").exists() == has_jca
        if has_jca:
            assert (out / name / "angles.csv").read_bytes() == (singles / name / "angles.csv").read_bytes()
    text = (out / "summary.txt").read_text()
    assert "FAILED (1):\n  broken: " in text and "cam2.mkv" in text
    return rows


def test_a_processed_trials_trc_holds_its_points3d_in_opensim_axes(single_walk1):
    points = read_points3d_csv(single_walk1 / "walk1" / "points3d.csv")
    _, meta, names, times, trc = read_trc_strictly((single_walk1 / "walk1" / "points3d.trc").read_text())
    assert names == list(points.names) and meta["Units"] == "mm"
    np.testing.assert_allclose(times, points.times, atol=1e-6)
    x, y, z = np.moveaxis(points.points, -1, 0)
    np.testing.assert_allclose(trc, 10.0 * np.stack([x, z, -y], axis=-1), atol=1e-3)  # the CSV's 4 decimals, in cm


def _mtimes(out):
    return {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.parent.name != "stages"}


def _rerun_skips_everything(trials, out, extra=()):
    before = {p: t for p, t in _mtimes(out).items() if p.name not in {"summary.csv", "summary.txt"}}
    assert main(["batch", str(trials), "-o", str(out), "-q", *extra]) == 1  # the broken one is still broken
    assert {row["run"] for row in _summary(out).values()} == {"skipped"}
    assert {p: t for p, t in _mtimes(out).items() if p in before} == before


def test_a_trial_without_a_jca_file_has_no_angles(single_walk2):
    out = single_walk2 / "walk2"
    assert (out / "points3d.csv").is_file() and not (out / "angles.csv").exists()
    assert not (out / "angles.png").exists() and (out / "trajectories_3d.png").is_file()


def _some_trials(trials, folder, names):
    """A TRIALS_DIR holding copies of the trials ``names``."""
    for name in names:
        shutil.copytree(trials / name, folder / name)
    return folder


@pytest.fixture(scope="module")
def pool_batch(trials, singles, tmp_path_factory):
    """walk2 and the broken trial batched on a local pool of two workers: ``(TRIALS_DIR, output folder)``.

    One good trial each here and on Dask (walk1, with its JCA file): a
    small trial's run costs about as much as starting the workers.
    """
    root = _some_trials(trials, tmp_path_factory.mktemp("pool-trials"), ("broken", "walk2"))
    out = tmp_path_factory.mktemp("pool") / "out"
    assert main(["batch", str(root), "-o", str(out), "-q", "--workers", "2"]) == 1
    return root, out


def test_local_pool_batch_reports_the_broken_trial_and_matches_single_runs(pool_batch, singles):
    rows = _check_batch(pool_batch[1], singles, good=("walk2",))
    assert {row["run"] for row in rows.values()} == {"processed"}


def test_a_second_batch_skips_what_is_done_and_runs_what_has_no_record(pool_batch, tmp_path):
    root, done = pool_batch
    out = shutil.copytree(done, tmp_path / "out")
    _rerun_skips_everything(root, out)
    # An interrupted batch lacks the records of the trials it did not finish: those run, the rest not.
    state = json.loads((out / "batch.json").read_text())
    del state["trials"]["broken"]
    (out / "batch.json").write_text(json.dumps(state))
    assert main(["batch", str(root), "-o", str(out), "-q", "--workers", "0"]) == 1
    assert {name: row["run"] for name, row in _summary(out).items()} == {"broken": "processed", "walk2": "skipped"}


def _started_since(children) -> list:
    """Processes started since ``children`` (pids) that are still running after 5 s of grace."""
    left = [p for p in psutil.Process().children(recursive=True) if p.pid not in children]
    psutil.wait_procs(left, timeout=5)
    return [p for p in left if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


@pytest.fixture(scope="module")
def dask_batch(trials, tmp_path_factory):
    """walk1 (its own JCA file) and the broken trial on a LocalCluster of one worker: (TRIALS_DIR, out, pids before).

    dask[distributed] is in the ``test`` extra: without it this fails rather than skips.
    """
    root = _some_trials(trials, tmp_path_factory.mktemp("dask-trials"), ("broken", "walk1"))
    children = {p.pid for p in psutil.Process().children(recursive=True)}
    out = tmp_path_factory.mktemp("dask") / "out"
    assert main(["batch", str(root), "-o", str(out), "-q", "--scheduler", "local", "--workers", "1"]) == 1
    return root, out, children


def test_dask_local_cluster_batch_matches_and_leaves_nothing_running(dask_batch, singles):
    root, out, children = dask_batch
    _check_batch(out, singles, good=("walk1",))
    assert not _started_since(children)


def test_a_second_dask_batch_skips_what_is_done_and_leaves_nothing_running(dask_batch, tmp_path):
    root, done, children = dask_batch
    out = shutil.copytree(done, tmp_path / "out")
    _rerun_skips_everything(root, out, ["--scheduler", "local"])
    assert not _started_since(children)


def test_force_runs_a_done_trial_again(trials, tmp_path):
    out = tmp_path / "out"
    only_broken = tmp_path / "trials"
    shutil.copytree(trials / "broken", only_broken / "broken")
    assert main(["batch", str(only_broken), "-o", str(out), "-q", "--workers", "0"]) == 1
    assert main(["batch", str(only_broken), "-o", str(out), "-q", "--workers", "0", "--force"]) == 1
    assert _summary(out)["broken"]["run"] == "processed"


def test_changed_inputs_run_again(trials, tmp_path):
    root = tmp_path / "trials"
    shutil.copytree(trials / "broken", root / "broken")
    out = tmp_path / "out"
    main(["batch", str(root), "-o", str(out), "-q", "--workers", "0"])
    (root / "broken" / "cam2.mkv").write_bytes(b"other bytes, still not a video")
    main(["batch", str(root), "-o", str(out), "-q", "--workers", "0"])
    assert _summary(out)["broken"]["run"] == "processed"
    main(["batch", str(root), "-o", str(out), "-q", "--workers", "0", "--cutoff", "6"])  # an option changed
    assert _summary(out)["broken"]["run"] == "processed"


def test_discovery_by_convention(trials, tmp_path):
    specs = find_trials(trials, trials / "walk1", PROCESS_OPTIONS)  # an output folder inside is not a trial
    assert [s.name for s in specs] == ["broken", "walk2"]
    broken, walk1, walk2 = find_trials(trials, tmp_path, PROCESS_OPTIONS)
    assert [v.name for v in walk1.videos] == ["cam1.mkv", "cam2.mkv"]
    assert walk1.settings == {"corrections": trials / "walk1" / "corrections.csv", "jca": trials / "walk1" / "jca.toml"}
    assert walk2.settings == {"corrections": trials / "walk2" / "corrections.csv"} and broken.settings == {}


def test_manifest_lists_trials_with_their_files_and_options(tmp_path):
    (tmp_path / "raw").mkdir()
    (tmp_path / "trials.toml").write_text(
        '[[trial]]\nname = "w1"\nvideos = ["raw/a.avi", "raw/b.avi"]\ncorrections = "raw/c.csv"\ncutoff = 6.0\n')
    (spec,) = find_trials(tmp_path, tmp_path / "out", PROCESS_OPTIONS)
    assert spec.name == "w1" and spec.videos == (tmp_path / "raw/a.avi", tmp_path / "raw/b.avi")
    assert spec.settings == {"corrections": tmp_path / "raw/c.csv", "cutoff": 6.0}


@pytest.mark.parametrize("text, message", [
    ('[[trial]]\nname = "w"\nvideos = ["a.avi", "b.avi"]\ncolour = 1\n', "unknown key 'colour'"),
    ('[[trial]]\nname = "w"\nvideos = ["a.avi"]\n[[trial]]\nname = "w"\nvideos = ["a.avi"]\n', "used twice"),
    ('[[trial]]\nname = "a/b"\nvideos = ["a.avi"]\n', "folder name"),
    ('[[trial]]\nname = "w"\nvideos = "a.avi"\n', "list of file paths"),
    ('[[trial]\n', "cannot be read as TOML"),
])
def test_malformed_manifest_names_the_file_and_the_problem(tmp_path, text, message):
    (tmp_path / "trials.toml").write_text(text)
    with pytest.raises(ConfigError, match=message) as caught:
        find_trials(tmp_path, tmp_path / "out", PROCESS_OPTIONS)
    assert "trials.toml" in str(caught.value)


def test_no_trials_is_a_usage_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["batch", str(tmp_path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no trial found" in err
    assert main(["batch", str(tmp_path / "missing"), "-o", str(tmp_path / "out")]) == 2


def test_scheduler_without_dask_says_how_to_install_it(trials, tmp_path, capsys, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_dask(name, *args, **kwargs):
        if name.split(".")[0] in {"dask", "distributed"}:
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    root = tmp_path / "trials"
    shutil.copytree(trials / "broken", root / "broken")
    assert main(["batch", str(root), "-o", str(tmp_path / "out"), "--scheduler", "local"]) == 2
    assert DASK_MISSING in capsys.readouterr().err


def test_an_interrupted_batch_records_what_finished_and_the_next_run_goes_on(trials, tmp_path, monkeypatch):
    import tracker.batch

    root = tmp_path / "trials"
    for name in ("broken", "broken2"):
        shutil.copytree(trials / "broken", root / name)
    real = tracker.batch.run_here

    def interrupted_after_one(jobs):
        for job, outcome in real(jobs):
            yield job, outcome
            raise KeyboardInterrupt

    monkeypatch.setattr(tracker.batch, "run_here", interrupted_after_one)
    out = tmp_path / "out"
    assert main(["batch", str(root), "-o", str(out), "-q", "--workers", "0"]) == 130
    first = list(_summary(out))
    assert len(first) == 1 and "NOT RUN: 1 trials" in (out / "summary.txt").read_text()
    monkeypatch.setattr(tracker.batch, "run_here", real)
    assert main(["batch", str(root), "-o", str(out), "-q", "--workers", "0"]) == 1
    runs = {name: row["run"] for name, row in _summary(out).items()}
    assert runs[first[0]] == "skipped" and list(runs.values()).count("processed") == 1
