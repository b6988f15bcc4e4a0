"""The linker's step phases one at a time, on a few hand-made detections with known answers."""

import numpy as np

from tracker.tracking import FrameDetections, ManualPoint, TrackingParams
from tracker.tracking.linker import _Linker
from tracker.tracking.params import _normalise_manual

FPS = 100.0


def frame(k, *uv, brightness=None):
    """Frame ``k`` (time k / 100 s) with detections ``uv`` px; ``brightness`` sets peak (diameter 1)."""
    points = np.array(uv, float).reshape(-1, 2)
    if brightness is None:
        return FrameDetections(k, k / FPS, points)
    return FrameDetections(k, k / FPS, points, diameter=np.ones(len(points)), peak=np.asarray(brightness, float))


def linker(manual=(), **kwargs):
    return _Linker(TrackingParams(**kwargs), _normalise_manual(list(manual)))


def run(lk, frames):
    """Step ``lk`` through ``frames``; every row yielded."""
    return [row for fd in frames for row in lk.step(fd)]


def still(k0, k1, *uv, brightness=None):
    """Frames k0 … k1 - 1 with the same detections."""
    return [frame(k, *uv, brightness=brightness) for k in range(k0, k1)]


def test_manual_phase_starts_a_named_track_and_consumes_the_detection_it_replaces():
    lk = linker([ManualPoint(0, "heel", np.array([10.2, 10.0]))])
    f = lk._begin(frame(0, (10.0, 10.0), (50.0, 50.0)))
    lk._manual(f)
    assert f.free == [1]  # the detection 0.2 px away is the heel's; the far one is left
    (tr,) = lk.tracks
    assert (tr.name, tr.manual, tr.confirmed) == ("heel", True, True)
    assert f.fixed == {tr.number}
    assert [(r.target, r.u, r.v, r.source) for r in f.rows] == [("heel", 10.2, 10.0, "manual")]


def test_manual_phase_names_the_nearest_program_track_and_keeps_its_number():
    lk = linker([ManualPoint(3, "toe", np.array([30.5, 20.0]))], confirm_hits=1)
    run(lk, still(0, 3, (30.0, 20.0), (80.0, 20.0)))
    near = next(tr for tr in lk.tracks if tr.uv[0] < 50)
    f = lk._begin(frame(3, (30.0, 20.0), (80.0, 20.0)))
    lk._manual(f)
    assert near.name == "toe" and near.manual and f.fixed == {near.number}
    assert f.free == [1]
    assert len(lk.tracks) == 2  # no new track


def test_a_not_visible_point_hides_its_target_whose_detection_is_consumed():
    lk = linker([ManualPoint(2, "heel", np.array([10.0, 10.0])), ManualPoint(3, "heel", None)])
    run(lk, still(0, 3, (10.0, 10.0)))
    rows = lk.step(frame(3, (10.0, 10.0)))
    assert [(r.target, r.source, r.merged) for r in rows] == [("heel", "predicted", False)]
    assert len(lk.tracks) == 1  # the hidden target's detection started no track


def test_confirmed_phase_takes_the_detection_in_the_gate_and_leaves_the_other():
    lk = linker(confirm_hits=1)
    run(lk, still(0, 4, (100.0, 100.0)))
    (tr,) = lk.tracks
    f = lk._begin(frame(4, (300.0, 100.0), (100.1, 100.0)))
    lk._manual(f)
    lk._confirmed(f)
    assert f.hits == {tr.number: 1}
    assert f.free == [0]
    assert f.merged == set()


def test_confirmed_phase_withholds_one_blob_between_two_close_tracks_from_both():
    lk = linker(confirm_hits=1)
    run(lk, still(0, 6, (100.0, 100.0), (105.0, 100.0)))
    a, b = lk.tracks
    f = lk._begin(frame(6, (102.5, 100.0)))
    lk._manual(f)
    lk._confirmed(f)
    assert f.hits == {}
    assert f.merged == {a.number, b.number}
    assert f.free == []  # a withheld blob starts no track
    lk._tentative(f)
    lk._births(f)
    lk._update(f)
    assert [(r.source, r.merged) for r in f.rows] == [("predicted", True)] * 2


def test_confirmed_phase_withholds_a_blob_far_brighter_than_the_tracks_reference():
    lk = linker(confirm_hits=1)
    run(lk, still(0, 6, (100.0, 100.0), brightness=[100.0]))
    (tr,) = lk.tracks
    assert tr.reference_brightness() == 100.0
    f = lk._begin(frame(6, (100.0, 100.0), brightness=[200.0]))
    lk._manual(f)
    lk._confirmed(f)
    assert f.hits == {} and f.merged == {tr.number} and f.free == []


def test_tentative_phase_is_confirmed_on_the_third_hit_with_its_earlier_rows():
    lk = linker()  # confirm_hits=3
    assert lk.step(frame(0, (10.0, 10.0))) == []
    (tr,) = lk.tracks
    f = lk._begin(frame(1, (10.2, 10.0)))
    lk._manual(f)
    lk._confirmed(f)
    assert f.hits == {}  # no confirmed track yet
    lk._tentative(f)
    assert f.hits == {tr.number: 0} and f.free == []
    lk._births(f)
    lk._update(f)
    assert f.rows == [] and tr.hits == 2 and not tr.confirmed
    rows = lk.step(frame(2, (10.4, 10.0)))
    assert [(r.frame, r.target, r.u, r.source) for r in rows] == [
        (0, "T1", 10.0, "detected"), (1, "T1", 10.2, "detected"), (2, "T1", 10.4, "detected")]


def test_a_tentative_track_that_misses_is_dropped():
    lk = linker()
    lk.step(frame(0, (10.0, 10.0)))
    assert lk.step(frame(1)) == []
    assert lk.tracks == []


def test_births_start_one_tentative_track_per_detection_left():
    lk = linker()
    f = lk._begin(frame(0, (10.0, 10.0), (40.0, 10.0)))
    for phase in (lk._manual, lk._confirmed, lk._tentative, lk._births):
        phase(f)
    assert [tr.number for tr in f.born] == [0, 1]
    assert [(r.u, r.target, r.source) for tr in f.born for r in tr.backlog] == [
        (10.0, "", "detected"), (40.0, "", "detected")]
    lk._update(f)
    assert f.rows == [] and lk.tracks == f.born


def test_births_confirm_at_once_with_one_hit_and_take_names_in_order():
    lk = linker(confirm_hits=1)
    rows = lk.step(frame(0, (40.0, 10.0), (10.0, 10.0)))
    assert [(r.target, r.u) for r in rows] == [("T1", 40.0), ("T2", 10.0)]


def test_a_birth_twice_as_bright_as_a_close_tracks_reference_is_born_merged():
    lk = linker(confirm_hits=1)
    run(lk, still(0, 6, (100.0, 100.0), brightness=[100.0]))
    (tr,) = lk.tracks
    f = lk._begin(frame(6, (100.0, 100.0), (106.0, 100.0), (160.0, 100.0), brightness=[100.0, 200.0, 200.0]))
    for phase in (lk._manual, lk._confirmed, lk._tentative, lk._births):
        phase(f)
    assert f.hits == {tr.number: 0}
    assert f.singles == {1: 100.0}  # the far birth has no neighbour to compare with
    assert f.born_merged == {1}
    merged_birth, far_birth = f.born
    assert [(r.source, r.merged) for r in merged_birth.backlog] == [("predicted", True)]
    assert [(r.source, r.merged) for r in far_birth.backlog] == [("detected", False)]
    assert merged_birth.inherited == 100.0 and len(merged_birth.brightness) == 0


def test_update_coasts_an_unseen_confirmed_track_then_ends_it():
    lk = linker(confirm_hits=1, max_coast_s=0.025)
    run(lk, still(0, 4, (50.0, 50.0)))
    rows = lk.step(frame(4)) + lk.step(frame(5))
    assert [(r.frame, r.source) for r in rows] == [(4, "predicted"), (5, "predicted")]
    assert np.allclose([[r.u, r.v] for r in rows], 50.0)
    assert lk.step(frame(6)) == [] and lk.tracks == []
