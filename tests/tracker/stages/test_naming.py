"""Cross-camera naming on exact synthetic detections with room clutter: no spurious target, no switch."""

import numpy as np
import pytest

from tests.tracker.marker_scene import lab_cameras, marker_scene
from tracker.stages import validate
from tracker.stages.naming import name_targets, rename_tracks
from tracker.stages.targets import NamingParams
from tracker.camera import TrackParams, track_detections


def track_scene(scene, manual=None):
    """Each camera's tracks as the pipeline makes them (:func:`track_detections`), with its detections."""
    return [(track_detections(dets, (manual or {}).get(c, []), TrackParams()), dets)
            for c, dets in enumerate(scene.detections)]


def row_labels(tracks, dets, labels):
    """The marker (or -1 for clutter) of each measured row; -2 on coasted rows."""
    lab = np.full(len(tracks), -2)
    by_frame = {d.frame: (d, labels[i]) for i, d in enumerate(dets)}
    for r in np.flatnonzero(tracks.source != "predicted"):
        d, lb = by_frame[int(tracks.frame[r])]
        same = np.flatnonzero((d.uv[:, 0] == tracks.u[r]) & (d.uv[:, 1] == tracks.v[r]))
        if len(same):
            lab[r] = lb[same[0]]
    return lab


def outcome(scene, per_camera, naming):
    """Spurious targets, identity switches, fragments and completeness against the truth."""
    rows = {}  # target -> list of labels
    seen = {}  # (frame, marker) -> cameras whose reported target has it there
    for c, (tracks, dets) in enumerate(per_camera):
        named = rename_tracks(tracks, naming.mapping[c])
        lab = row_labels(named, scene.detections[c], scene.labels[c])
        for name, label, frame in zip(named.target, lab, named.frame):
            if label >= -1:
                rows.setdefault(str(name), []).append(label)
            if label >= 0:
                seen.setdefault((int(frame), int(label)), []).append((c, str(name)))
    spurious = switches = 0
    owner = {}
    for name, labels in rows.items():
        values, counts = np.unique(labels, return_counts=True)
        main = values[np.argmax(counts)]
        if main < 0:
            spurious += 1
            continue
        switches += int(sum(n >= 3 for v, n in zip(values, counts) if v >= 0 and v != main))
        owner.setdefault(int(main), []).append(name)
    fragments = sum(len(v) - 1 for v in owner.values()) + sum(m not in owner for m in range(6))
    if fragments:
        print("fragmented:", {m: v for m, v in owner.items() if len(v) > 1}, "missing:",
              [m for m in range(6) if m not in owner])
    visible = 0
    complete = 0
    for f in range(len(scene.times)):
        for m in range(6):
            cams = sum(m in scene.labels[c][f] for c in range(len(scene.cameras)))
            if cams >= 2:
                visible += 1
                named_here = seen.get((f, m), [])
                complete += len(named_here) >= 2 and len({n for _, n in named_here}) == 1 and \
                    owner.get(m, [None])[0] == named_here[0][1]
    return spurious, switches, fragments, complete / visible


def scene_for(seed, n_cameras=2, **kwargs):
    cameras = lab_cameras(np.random.default_rng(seed), n_cameras)
    return marker_scene(cameras, seed=seed, **kwargs)


@pytest.mark.parametrize("seed", [0, 2])
def test_clutter_gives_no_spurious_target_and_no_switch_and_an_occluded_marker_keeps_its_name(seed):
    # Marker 2 hidden from camera 1 for 0.5 s (five times the coasting limit).
    scene = scene_for(seed, seconds=0.8, n_static=5, n_clusters=3, hidden=[(1, 2, 0.2, 0.7)])
    per_camera = track_scene(scene)
    naming = name_targets(scene.cameras, [t for t, _ in per_camera], ["a", "b"])
    spurious, switches, fragments, completeness = outcome(scene, per_camera, naming)
    print(seed, spurious, switches, fragments, completeness, naming.decision, naming.left_out)
    assert (spurious, switches, fragments) == (0, 0, 0)
    assert len(naming.cameras_per_target) == 6
    assert completeness >= 0.85


@pytest.mark.parametrize("seed", [0, 1])
def test_a_marker_hidden_from_every_camera_returns_under_its_name(seed):
    # Marker 4 hidden from both cameras for 0.3 s: no camera links its two pieces.
    scene = scene_for(seed, seconds=1.2, clutter=False, hidden=[(0, 4, 0.4, 0.7), (1, 4, 0.4, 0.7)])
    per_camera = track_scene(scene)
    naming = name_targets(scene.cameras, [t for t, _ in per_camera], ["a", "b"])
    assert outcome(scene, per_camera, naming)[:3] == (0, 0, 0)
    assert len(naming.cameras_per_target) == 6
    # Without the rejoin the return is a seventh target.
    apart = name_targets(scene.cameras, [t for t, _ in per_camera], ["a", "b"], NamingParams(max_rejoin_gap_s=0))
    assert len(apart.cameras_per_target) == 7


def test_a_stated_number_of_targets_keeps_the_best_supported_and_counts_the_rest():
    scene = scene_for(3, seconds=0.6, clutter=False)
    per_camera = track_scene(scene)
    tracks = [t for t, _ in per_camera]
    free = name_targets(scene.cameras, tracks, ["a", "b"])
    assert len(free.cameras_per_target) == 6 and "from the evidence" in free.decision
    four = name_targets(scene.cameras, tracks, ["a", "b"], NamingParams(targets=4))
    assert len(four.cameras_per_target) == 4
    assert four.left_out == {"beyond the stated number of targets": 4}  # two targets, a track in each camera
    assert not validate.target_count_warnings(four)
    eight = name_targets(scene.cameras, tracks, ["a", "b"], NamingParams(targets=8))
    assert len(eight.cameras_per_target) == 6
    assert "8 targets were stated but only 6" in validate.target_count_warnings(eight)[0]


def test_targets_option_reaches_naming_and_a_bad_count_is_one_line(tmp_path):
    from tracker.cli import build_parser
    from tracker.errors import ConfigError
    from tracker.pipeline.options import load_options

    videos = [str(tmp_path / "cam1.mkv"), str(tmp_path / "cam2.mkv")]
    args = build_parser().parse_args(["process", *videos, "--out", str(tmp_path / "out"), "--targets", "6"])
    assert load_options(args).naming.targets == 6
    args = build_parser().parse_args(["process", *videos, "--out", str(tmp_path / "out"), "--targets", "0"])
    with pytest.raises(ConfigError, match="--targets is 0"):
        load_options(args)


def test_rays_that_meet_only_in_a_few_frames_are_not_a_target():
    import dataclasses

    from tracker.stages.naming import _meet

    scene = scene_for(4, seconds=0.6, clutter=False)
    per_camera = track_scene(scene)
    tracks = [t for t, _ in per_camera]

    def name_of(c, marker):
        lab = row_labels(tracks[c], scene.detections[c], scene.labels[c])
        return str(tracks[c].target[np.flatnonzero(lab == marker)[0]])

    a0, b0, b1 = name_of(0, 0), name_of(1, 0), name_of(1, 1)
    assert np.isfinite(_meet(scene.cameras, tracks, 0, a0, {1: [b0]}, NamingParams()))
    # Camera 1's track of marker 0 followed marker 1 after its first 10 frames (a latch): the
    # rays meet in 10 of 60 samples, fewer than the consistent share asked for.
    b = tracks[1]
    spliced = ((b.target == b0) & (b.frame < 10)) | ((b.target == b1) & (b.frame >= 10))
    keep = spliced | ~np.isin(b.target, [b0, b1])
    target = np.where(spliced, "X", b.target)
    latched = dataclasses.replace(b, frame=b.frame[keep], time=b.time[keep], target=target[keep], u=b.u[keep],
                                  v=b.v[keep], source=b.source[keep], merged=b.merged[keep])
    assert not np.isfinite(_meet(scene.cameras, [tracks[0], latched], 0, a0, {1: ["X"]}, NamingParams()))
