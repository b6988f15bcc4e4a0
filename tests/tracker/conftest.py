"""Fixtures shared by the tracker tests: a small processed trial for cine3d review."""

import json
import shutil

import pytest

from tracker.corrections import read_corrections
from tracker.formats.jca_toml import read_jca_toml
from tracker.render import render_trial, standard_trial
from tracker.stages.demo import write_demo_inputs
from tracker.stages.process import ProcessOptions, run_process
from tracker.trial import TrialFolder


@pytest.fixture(scope="session")
def processed_for_review(tmp_path_factory):
    """A small MJPG render processed once per test session (read-only: edit a :func:`review_copy`): ``(out folder, truth)``.

    The output folder holds ``corrections.csv`` (the targets named once) and
    ``jca.toml`` beside the outputs, as ``cine3d demo`` leaves them.
    """
    videos = tmp_path_factory.mktemp("review-videos")
    truth = render_trial(standard_trial("small", seed=3, codec="MJPG"), videos)
    out = tmp_path_factory.mktemp("review-out")
    corrections, jca = write_demo_inputs(out, truth)
    options = ProcessOptions(videos=tuple(truth.video_paths), out=out, corrections=read_corrections(corrections),
                             jca=read_jca_toml(jca), show_progress=False)
    run_process(options, TrialFolder(out))
    return out, truth


@pytest.fixture
def review_copy(processed_for_review, tmp_path):
    """A copy of the processed folder (same videos) that a test may edit and re-run.

    Its manifest names the copy's own corrections file, as if the run had
    been made there.
    """
    out, truth = processed_for_review
    copy = tmp_path / "trial"
    shutil.copytree(out, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["corrections"] = str(copy / "corrections.csv")
    (copy / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return copy, truth
