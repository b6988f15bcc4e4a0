"""Kalman tracking against exact truth: swaps, coasting, births, manual points."""

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.artefacts import Tracks2D
from tracker.blobs.detect import detect_blobs
from tracker.errors import ConfigError, InputError
from tracker.render.spots import draw_spots
from tracker.tracking import FrameDetections, ManualPoint, TrackingParams
from tracker.tracking.linker import link, link_iter

FPS = 100.0
STATIC = np.array([30.0, 30.0])


def trajectories(n_frames=160, drop=(57,), seed=0):
    """Truth (F, K, 2) px for K = 5 targets: 0 and 1 cross 6 px apart, others wander."""
    rng = np.random.default_rng(seed)
    frames = np.array([f for f in range(n_frames) if f not in drop])
    t = frames / FPS
    k = 5
    centre = rng.uniform([100, 150], [220, 200], (k, 2))
    amp = rng.uniform(15, 40, (k, 2))
    freq = rng.uniform(0.5, 1.2, (k, 2))
    phase = rng.uniform(0, 2 * np.pi, (k, 2))
    truth = centre[None] + amp[None] * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])
    truth[:, 0] = np.stack([60 + 150 * t, np.full_like(t, 80.0)], axis=1)
    truth[:, 1] = np.stack([260 - 150 * t, np.full_like(t, 86.0)], axis=1)
    return frames, t, truth


def detections(frames, t, truth, seed=1, sigma=0.1, occlude=(3, 80, 86), merge_px=0.0, gone=None):
    """FrameDetections from truth + noise, shuffled, with an occlusion and a static spot."""
    rng = np.random.default_rng(seed)
    out = []
    for i, (frame, time) in enumerate(zip(frames, t)):
        uv = truth[i] + rng.normal(0, sigma, truth[i].shape)
        visible = np.ones(len(uv), bool)
        k, a, b = occlude
        visible[k] &= not (a <= frame < b)
        if gone is not None:
            visible[gone[0]] &= not (frame >= gone[1])
        pts = [uv[j] for j in np.flatnonzero(visible)]
        if merge_px and np.hypot(*(truth[i, 0] - truth[i, 1])) < merge_px:
            pts = [(uv[0] + uv[1]) / 2] + [uv[j] for j in np.flatnonzero(visible) if j > 1]
        pts.append(STATIC + rng.normal(0, sigma, 2))
        pts = np.array(pts)
        out.append(FrameDetections(int(frame), float(time), pts[rng.permutation(len(pts))]))
    return out


def truth_index(tracks: Tracks2D, frames, truth, tol=1.0):
    """Truth target of each detected/manual row (-1 for predicted or unmatched)."""
    row_of = {f: i for i, f in enumerate(frames)}
    idx = np.full(len(tracks), -1)
    for r in range(len(tracks)):
        if tracks.source[r] == "predicted":
            continue
        d = np.hypot(*(truth[row_of[tracks.frame[r]]] - [tracks.u[r], tracks.v[r]]).T)
        if d.min() < tol:
            idx[r] = int(np.argmin(d))
    return idx


def swaps_and_fragments(tracks, frames, truth):
    idx = truth_index(tracks, frames, truth)
    swaps, names_of = 0, {}
    for name in tracks.targets:
        seq = idx[(tracks.target == name) & (idx >= 0)]
        swaps += int(np.count_nonzero(np.diff(seq)))
        for k in set(seq.tolist()):
            names_of.setdefault(k, set()).add(name)
    return swaps, sum(len(v) - 1 for v in names_of.values()), names_of


@pytest.mark.parametrize("model", ["velocity", "acceleration"])
def test_no_swaps_through_crossing_occlusion_and_dropped_frame(model):
    frames, t, truth = trajectories()
    fd = detections(frames, t, truth)
    tracks = link(fd, TrackingParams(model=model))
    swaps, fragments, names_of = swaps_and_fragments(tracks, frames, truth)
    assert swaps == 0
    assert fragments == 0
    assert len(tracks.targets) == 5
    assert set(tracks.targets) == {"T1", "T2", "T3", "T4", "T5"}
    # The static spot is not a target, and is reported.
    assert tracks.static_spots.shape == (1, 2)
    assert np.hypot(*(tracks.static_spots[0] - STATIC)) < 0.1
    # Occluded frames of target 3 are predicted, never detected, and close to truth.
    (name3,) = names_of[3]
    sel = (tracks.target == name3) & (tracks.frame >= 80) & (tracks.frame < 86)
    assert np.all(tracks.source[sel] == "predicted")
    assert sel.sum() == 6
    row_of = {f: i for i, f in enumerate(frames)}
    err = np.hypot(tracks.u[sel] - truth[[row_of[f] for f in tracks.frame[sel]], 3, 0],
                   tracks.v[sel] - truth[[row_of[f] for f in tracks.frame[sel]], 3, 1])
    assert err.max() < 5.0  # 6 frames of coasting through ~2000 px/s² of acceleration
    # The dropped frame has no rows; every other frame has one row per target.
    assert 57 not in tracks.frame
    assert set(tracks.source) <= {"detected", "predicted"}


def test_merged_blob_while_crossing_is_withheld_from_both():
    frames, t, truth = trajectories()
    fd = detections(frames, t, truth, merge_px=8.0)
    tracks = link(fd)
    swaps, fragments, names_of = swaps_and_fragments(tracks, frames, truth)
    assert swaps == 0
    assert fragments == 0
    merged = [f for i, f in enumerate(frames) if np.hypot(*(truth[i, 0] - truth[i, 1])) < 8.0]
    assert merged
    for k in (0, 1):
        (name,) = names_of[k]
        sel = (tracks.target == name) & np.isin(tracks.frame, merged)
        assert np.all(tracks.source[sel] == "predicted")


def test_track_ends_after_max_coast_and_a_return_is_a_new_target():
    frames, t, truth = trajectories()
    fd = detections(frames, t, truth, occlude=(3, 60, 80))  # 0.2 s > max_coast_s
    tracks = link(fd, TrackingParams(max_coast_s=0.05))
    swaps, fragments, names_of = swaps_and_fragments(tracks, frames, truth)
    assert swaps == 0
    assert len(names_of[3]) == 2
    first, second = sorted(names_of[3], key=lambda n: tracks.frame[tracks.target == n].min())
    last_first = tracks.frame[tracks.target == first].max()
    assert tracks.time[tracks.target == first].max() - t[list(frames).index(59)] <= 0.05 + 1e-9
    assert last_first < 80
    # Tentative hits are reported once confirmed: the new track starts at frame 80.
    assert tracks.frame[tracks.target == second].min() == 80


def test_manual_points_name_reseed_and_hide():
    frames, t, truth = trajectories()
    fd = detections(frames, t, truth)
    row_of = {f: i for i, f in enumerate(frames)}
    manual = [
        ManualPoint(0, "heel", truth[0, 2]),          # names target 2 from the first frame
        ManualPoint(82, "toe", truth[row_of[82], 3]),  # places target 3 while it is occluded
        ManualPoint(100, "heel", None),                # heel not visible in frame 100
    ]
    tracks = link(fd, manual=manual)
    swaps, fragments, names_of = swaps_and_fragments(tracks, frames, truth)
    assert swaps == 0
    assert names_of[2] == {"heel"}
    # The program track of target 3 takes the name "toe" for its whole life.
    assert names_of[3] == {"toe"}
    toe = tracks.for_target("toe")
    assert toe.frame.min() <= 3
    r82 = np.flatnonzero(toe.frame == 82)[0]
    assert toe.source[r82] == "manual"
    np.testing.assert_allclose(toe.uv[r82], truth[row_of[82], 3])
    heel = tracks.for_target("heel")
    assert heel.source[heel.frame == 0][0] == "manual"
    assert heel.source[heel.frame == 100][0] == "predicted"
    # The hidden detection did not start a new target.
    assert len(tracks.targets) == 5
    assert sorted(n for n in tracks.targets if n.startswith("T")) == ["T1", "T2", "T3"]


def test_manual_point_corrects_a_wrong_detection():
    frames, t, truth = trajectories()
    fd = detections(frames, t, truth)
    row_of = {f: i for i, f in enumerate(frames)}
    # Name target 4 at frame 10, then re-seed it at frame 40.
    manual = {10: [ManualPoint(10, "A", truth[row_of[10], 4])], 40: [ManualPoint(40, "A", truth[row_of[40], 4])]}
    tracks = link(fd, manual=manual)
    a = tracks.for_target("A")
    assert list(a.source[np.isin(a.frame, [10, 40])]) == ["manual", "manual"]
    assert len(a.frame) == len(np.unique(a.frame))
    swaps, fragments, names_of = swaps_and_fragments(tracks, frames, truth)
    assert swaps == 0
    assert names_of[4] == {"A"}


def test_link_does_not_mutate_input_and_matches_link_iter():
    frames, t, truth = trajectories(n_frames=60)
    fd = detections(frames, t, truth)
    before = copy.deepcopy(fd)
    tracks = link(fd)
    for a, b in zip(fd, before):
        assert a.frame == b.frame and a.time == b.time
        np.testing.assert_array_equal(a.uv, b.uv)
    per_frame = list(link_iter(fd))
    assert len(per_frame) == len(fd)
    n_rows = sum(len(rows) for rows in per_frame)
    assert n_rows == len(tracks) + len(fd)  # the static spot's rows (one per frame) are dropped
    assert isinstance(tracks, Tracks2D)
    assert np.all(np.diff(tracks.frame) >= 0)


def test_times_not_indices_drive_the_motion_model():
    frames, t, truth = trajectories(n_frames=100, drop=(30, 31, 32, 50))
    fd = detections(frames, t, truth)
    renumbered = [FrameDetections(i, d.time, d.uv) for i, d in enumerate(fd)]
    a, b = link(fd), link(renumbered)
    np.testing.assert_array_equal(a.target, b.target)
    np.testing.assert_allclose(a.u, b.u)
    swaps, fragments, _ = swaps_and_fragments(a, frames, truth)
    assert swaps == 0 and fragments == 0


def test_detections_with_nan_are_ignored():
    frames, t, truth = trajectories(n_frames=40)
    fd = detections(frames, t, truth)
    with_nan = [FrameDetections(d.frame, d.time, np.vstack([d.uv, [[np.nan, 50.0]]])) for d in fd]
    a, b = link(fd), link(with_nan)
    for name in ("frame", "target", "u", "v", "source"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 2**16))
def test_order_of_detections_within_a_frame_does_not_matter(seed):
    frames, t, truth = trajectories(n_frames=40)
    fd = detections(frames, t, truth)
    rng = np.random.default_rng(seed)
    shuffled = [FrameDetections(d.frame, d.time, d.uv[rng.permutation(len(d.uv))]) for d in fd]
    a, b = link(fd), link(shuffled)
    np.testing.assert_array_equal(a.target, b.target)
    np.testing.assert_allclose(a.u, b.u)
    np.testing.assert_allclose(a.v, b.v)


def test_end_to_end_render_detect_track_no_swaps():
    shape = (256, 320)
    rng = np.random.default_rng(21)
    n = 40
    t = np.arange(n) / FPS
    keep = np.arange(n) != 17  # a dropped frame
    truth = np.zeros((n, 3, 2))
    truth[:, 0] = np.stack([100 + 250 * t, np.full(n, 120.0)], axis=1)
    truth[:, 1] = np.stack([200 - 250 * t, np.full(n, 128.0)], axis=1)  # pass 8 px apart
    truth[:, 2] = np.stack([240 + 30 * np.sin(6 * t), 200 - 400 * t], axis=1)
    exposure = np.linspace(-0.25, 0.25, 5) / FPS  # shutter open half the frame interval
    fd, frames_kept = [], []
    for i in np.flatnonzero(keep):
        img = np.full(shape, 45.0, np.float32)
        ts = t[i] + exposure
        samples = np.stack([
            np.stack([100 + 250 * ts, np.full_like(ts, 120.0)], axis=1),
            np.stack([200 - 250 * ts, np.full_like(ts, 128.0)], axis=1),
            np.stack([240 + 30 * np.sin(6 * ts), 200 - 400 * ts], axis=1),
        ])
        draw_spots(img, samples, 7.0, 140.0)
        draw_spots(img, np.array([[40.0, 40.0]]), 6.0, 150.0)  # a reflection
        img += rng.normal(0, 3.0, shape)
        truth[i] = samples.mean(axis=1)
        blobs = detect_blobs(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        fd.append(FrameDetections(int(i), float(t[i]), blobs.uv))
        frames_kept.append(i)
    tracks = link(fd)
    swaps, fragments, names_of = swaps_and_fragments(tracks, np.array(frames_kept), truth[keep])
    assert swaps == 0
    assert fragments == 0
    assert set(names_of) == {0, 1, 2}
    assert len(tracks.targets) == 3
    assert tracks.static_spots.shape == (1, 2)


def test_decreasing_time_is_rejected():
    fd = [FrameDetections(0, 0.02, np.zeros((0, 2))), FrameDetections(1, 0.01, np.zeros((0, 2)))]
    with pytest.raises(InputError):
        list(link_iter(fd))


@pytest.mark.parametrize(
    "kwargs",
    [{"model": "jerk"}, {"process_noise": 0}, {"gate_probability": 1.0}, {"confirm_hits": 1.5},
     {"max_coast_s": -1.0}, {"drop_static": "yes"}],
)
def test_bad_params_are_rejected(kwargs):
    with pytest.raises(ConfigError):
        TrackingParams(**kwargs)


@pytest.mark.parametrize("camera", [0, 1])
def test_standard_render_no_swaps(camera):
    """The project's small standard render: render -> detect_blobs -> link, against the render's truth."""
    import cv2

    from tracker.render.standard import standard_trial
    from tracker.render.trial import render_camera

    scene = standard_trial("small")
    cam = scene.cameras[camera]
    mask = np.zeros((cam.height, cam.width), np.uint8)
    hull = cv2.convexHull(np.asarray(cam.panel_corners, np.float32).reshape(-1, 2)).astype(np.int32)
    cv2.fillConvexPoly(mask, hull, 1)
    mask = cv2.dilate(mask, np.ones((9, 9), np.uint8)).astype(bool)
    fd, truth = [], []
    for fr in render_camera(scene, camera):
        if fr.calibration:
            continue
        fd.append(FrameDetections(len(fd), fr.time, detect_blobs(fr.image, mask=mask).uv))
        truth.append(np.where(fr.visible[:, None], fr.target_uv, 1e6))
    tracks = link(fd)
    swaps, fragments, names_of = swaps_and_fragments(tracks, np.arange(len(fd)), np.array(truth))
    assert swaps == 0
    assert fragments == 0
    assert set(names_of) == set(range(len(scene.targets)))
    assert len(tracks.targets) == len(scene.targets)


def _detected_frame(i, samples, shape, diameter, rng) -> FrameDetections:
    """Frame ``i``: spots at ``samples`` (the exposure's sub-positions) on grey 45, noise σ 3, through detect_blobs."""
    img = np.full(shape, 45.0, np.float32)
    draw_spots(img, samples, diameter, 140.0)
    img += rng.normal(0, 3.0, shape).astype(np.float32)
    blobs = detect_blobs(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return FrameDetections(i, i / FPS, blobs.uv, diameter=blobs.diameter, peak=blobs.peak)


def _crossing_render(n=40, speed=150.0, gap=1.5, diameter=6.0, seed=5):
    """Two rendered targets crossing head-on (their blobs merge for a few frames) through detect_blobs."""
    rng = np.random.default_rng(seed)
    shape = (160, 240)
    exposure = np.linspace(-0.25, 0.25, 5) / FPS
    fd, truth = [], []
    for i in range(n):
        ts = i / FPS + exposure
        samples = np.stack([
            np.stack([90 + speed * ts, np.full_like(ts, 80.0)], axis=1),
            np.stack([150 - speed * ts, np.full_like(ts, 80.0 + gap)], axis=1),
        ])
        fd.append(_detected_frame(i, samples, shape, diameter, rng))
        truth.append(samples.mean(axis=1))
    return fd, np.array(truth)


def test_merged_blob_of_two_rendered_targets_is_withheld_from_both_and_reported():
    fd, truth = _crossing_render()
    one_blob = [d.frame for d in fd if len(d.uv) == 1]
    assert 3 <= len(one_blob) <= 8  # the two images are one blob for a few frames
    tracks = link(fd)
    swaps, fragments, names_of = swaps_and_fragments(tracks, np.arange(len(fd)), truth)
    assert swaps == 0 and fragments == 0
    withheld = tracks.merged_frames()
    for k in (0, 1):
        (name,) = names_of[k]
        rows = (tracks.target == name) & np.isin(tracks.frame, one_blob)
        assert rows.sum() == len(one_blob)
        assert np.all(tracks.source[rows] == "predicted") and np.all(tracks.merged[rows])
        assert set(one_blob) <= set(withheld[name].tolist())
        detected = (tracks.target == name) & (tracks.source == "detected")
        err = np.hypot(tracks.u[detected] - truth[tracks.frame[detected], k, 0],
                       tracks.v[detected] - truth[tracks.frame[detected], k, 1])
        assert err.max() < 0.3
    assert not tracks.merged[tracks.source != "predicted"].any()


def _lone_target(n=40, brighter=(), pull_px=1.0, sizes=True):
    """One target at 200 px/s with steady blobs; ``brighter`` frames: twice the light, pulled ``pull_px``."""
    fd, truth = [], []
    rng = np.random.default_rng(8)
    for i in range(n):
        uv = np.array([[50 + 2.0 * i, 60.0]])
        truth.append(uv[0])
        seen = uv + rng.normal(0, 0.05, uv.shape)
        peak, diameter = np.array([140.0 * rng.uniform(0.95, 1.05)]), np.array([6.0 * rng.uniform(0.97, 1.03)])
        if i in brighter:  # another, untracked image merged into it
            seen = seen + [0.0, pull_px]
            diameter = diameter * 1.45
        kw = {"peak": peak, "diameter": diameter} if sizes else {}
        fd.append(FrameDetections(i, i / FPS, seen, **kw))
    return fd, np.array(truth)


def test_a_blob_twice_as_bright_as_the_tracks_recent_ones_is_withheld():
    merged = (20, 21, 22)
    tracks = link(_lone_target(brighter=merged)[0])
    assert tracks.targets == ("T1",)
    assert np.all(tracks.source[np.isin(tracks.frame, merged)] == "predicted")
    assert tracks.merged_frames()["T1"].tolist() == list(merged)
    assert np.all(tracks.source[~np.isin(tracks.frame, merged)] == "detected")
    # Without blob sizes the tracker cannot tell: the pulled blob is taken.
    plain = link(_lone_target(brighter=merged, sizes=False)[0])
    assert np.all(plain.source == "detected") and not plain.merged.any()


def test_a_lone_target_whose_blob_grows_with_motion_blur_is_not_withheld():
    """Speed rising to a streak 4× the target's diameter: the diameter doubles, the light does not."""
    rng = np.random.default_rng(12)
    shape, diameter, n = (160, 480), 5.0, 40
    exposure = np.linspace(-0.5, 0.5, 21) / FPS
    fd, truth, sizes = [], [], []
    for i in range(n):
        ts = i / FPS + exposure
        x = 20 + 2500 * ts**2  # accelerating: streak 0.5 px at frame 0, ~20 px (4 diameters) at frame 39
        samples = np.stack([x, 80 + 10 * np.sin(8 * ts)], axis=1)[None]
        fd.append(_detected_frame(i, samples, shape, diameter, rng))
        truth.append(samples.mean(axis=1))
        sizes.append(fd[-1].diameter.max())
    assert sizes[-1] > 1.8 * sizes[0]
    tracks = link(fd)
    assert len(tracks.targets) == 1 and len(tracks) == n
    assert np.all(tracks.source == "detected") and not tracks.merged.any()


def test_a_track_born_on_a_merged_blob_is_followed_but_not_trusted():
    """Two targets stay one blob longer than the coast limit: a new track on it is not taken as a target."""
    fd, truth = [], []
    rng = np.random.default_rng(4)
    together = range(30, 50)
    for i in range(80):
        a = np.array([40 + 3.0 * i, 100.0])
        b = a + [0.0, 2.0 + 0.5 * max(together[0] - i, i - together[-1], 0)]
        truth.append(np.stack([a, b]))
        if i in together:
            uv, peak, diameter = ((a + b) / 2)[None], np.array([150.0]), np.array([8.5])
        else:
            uv, peak, diameter = np.stack([a, b]), np.full(2, 140.0), np.full(2, 6.0)
        uv = uv + rng.normal(0, 0.05, uv.shape)
        fd.append(FrameDetections(i, i / FPS, uv, peak=peak * rng.uniform(0.95, 1.05, len(peak)),
                                  diameter=diameter))
    truth = np.array(truth)
    tracks = link(fd)
    inside = np.isin(tracks.frame, together)
    assert inside.any() and np.all(tracks.source[inside] == "predicted") and np.all(tracks.merged[inside])
    detected = tracks.source == "detected"
    offsets = truth[tracks.frame[detected]] - tracks.uv[detected][:, None, :]  # (rows, 2 targets, 2)
    err = np.hypot(offsets[..., 0], offsets[..., 1]).min(axis=1)
    assert err.max() < 0.3


def test_blob_sizes_must_match_the_detections():
    fd = [FrameDetections(0, 0.0, np.zeros((2, 2)), diameter=np.ones(3), peak=np.ones(2))]
    with pytest.raises(InputError, match="diameters"):
        list(link_iter(fd))


def test_tracks2d_without_merged_column_reads_all_false():
    tracks = Tracks2D(np.arange(3), np.zeros(3), np.array(["A", "A", "B"]), np.zeros(3), np.zeros(3),
                      np.array(["detected"] * 3))
    assert tracks.merged.tolist() == [False, False, False]
    assert tracks.for_target("A").merged.shape == (2,) and tracks.merged_frames() == {}


def _pulled_blob(pull_px, separation_px=5.0, sizes=False):
    """Two tracks side by side; in frames 30-32 one blob, ``pull_px`` from the first towards the second."""
    rng = np.random.default_rng(6)
    fd = []
    for i in range(60):
        a, b = np.array([40 + 2.0 * i, 100.0]), np.array([40 + 2.0 * i, 100.0 + separation_px])
        one = i in (30, 31, 32)
        uv = (a + [0.0, pull_px])[None] if one else np.stack([a, b])
        kw = {"peak": np.full(len(uv), 150.0 if one else 140.0),
              "diameter": np.full(len(uv), 8.0 if one else 6.0)} if sizes else {}
        fd.append(FrameDetections(i, i / FPS, uv + rng.normal(0, 0.05, uv.shape), **kw))
    return link(fd)


def test_a_merged_blob_pulled_towards_an_unseen_neighbour_is_withheld():
    """1.5 px from one track (inside its gate), 3.5 px from the other (outside its gate): pulled 2.3 σ."""
    merged = [30, 31, 32]
    tracks = _pulled_blob(1.5)
    assert len(tracks.targets) == 2
    rows = np.isin(tracks.frame, merged)
    assert rows.sum() == 6 and np.all(tracks.source[rows] == "predicted") and np.all(tracks.merged[rows])
    assert {k: v.tolist() for k, v in tracks.merged_frames().items()} == {n: merged for n in tracks.targets}
    assert np.all(tracks.source[~rows] == "detected")
    # 0.85 px off, 3.15 px from the other: within the prediction's own
    # uncertainty (σ ≈ 0.65 px here), so only the blob's brightness tells.
    assert (_pulled_blob(0.85, 4.0).source[rows] == "detected").any()
    with_sizes = _pulled_blob(0.85, 4.0, sizes=True)
    assert np.all(with_sizes.source[rows] == "predicted") and np.all(with_sizes.merged[rows])


def _seeded_marker_behind_a_limb(max_return_px):
    """A seeded marker hidden 0.5 s while a room spot sits 14 px off its path: the seeded track's rows."""
    t = np.arange(120) / FPS
    truth = np.stack([100 + 300 * t, 200 + 40 * np.sin(2 * np.pi * t)], axis=1)
    spot = truth[40] + np.array([0.0, 14.0])  # inside the grown gate a few frames into the coast
    frames = []
    for f in range(len(t)):
        pts = [] if 30 <= f < 80 else [truth[f]]
        if f >= 33:
            pts.append(spot)
        frames.append(FrameDetections(f, float(t[f]), np.array(pts).reshape(-1, 2)))
    params = TrackingParams(max_return_px=max_return_px, drop_static=False)
    tracks = link(frames, params, manual=[ManualPoint(0, "heel", truth[0])])
    return tracks, truth, spot


def test_a_seeded_track_ends_when_its_marker_is_hidden_instead_of_taking_a_spot_nearby():
    tracks, truth, spot = _seeded_marker_behind_a_limb(TrackingParams().max_return_px)
    heel = tracks.for_target("heel")
    measured = heel.source != "predicted"
    # Every measured row of the seeded track is the marker's, none the spot's.
    assert np.allclose(heel.uv[measured], truth[heel.frame[measured]], atol=1e-9)
    assert heel.frame.max() < 80
    # The marker's return is a track of its own (naming joins it through the other cameras).
    returned = [n for n in tracks.targets if n != "heel" and tracks.for_target(n).frame.min() >= 80]
    assert len(returned) == 1
    # With an unbounded return the gate grows onto the spot and the seeded track follows it.
    latched = _seeded_marker_behind_a_limb(1e6)[0].for_target("heel")
    assert np.any(np.hypot(*(latched.uv[latched.source == "detected"] - spot).T) < 1e-9)
