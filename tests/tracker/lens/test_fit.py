"""cine3d lens on a rendered board video: the fit recovers the rendered lens; bad input is one line."""

import json

import numpy as np
import pytest

from tracker.cli import main
from tracker.errors import CalibrationError, ConfigError
from tracker.lens import LensOptions, calibrate_lens, parse_board
from tracker.lens.fit import fit_views
from tracker.render.board import BoardFilm, render_board_video
from tracker.render.cameras import PinholeCamera
from tracker.video import VideoWriter

WIDTH, HEIGHT = 320, 256


def _action_camera():
    """An action camera's lens at 320 × 256: a 90° field (f = 160 px), k1 -0.25, k2 0.08."""
    return PinholeCamera(principal_distance_px=160.0, principal_point=np.array([161.5, 126.0]),
                         rotation=np.eye(3), centre=np.zeros(3), k1=-0.25, k2=0.08)


@pytest.fixture(scope="module")
def board_video(tmp_path_factory):
    film = BoardFilm(_action_camera(), WIDTH, HEIGHT, frames=24, seed=2)
    truth = render_board_video(film, tmp_path_factory.mktemp("lens") / "board.mkv")
    return film, truth


def test_rendered_corners_are_found_where_the_truth_says(board_video):
    film, truth = board_video
    from tracker.video import read_all_frames

    frames = read_all_frames(truth.video)
    board = parse_board(film.board_spec)
    found = [board.detect(frame) for frame in frames[:6]]
    errors = [np.linalg.norm(seen[1] - truth.corners[i], axis=1) for i, seen in enumerate(found) if seen]
    assert len(errors) >= 5
    assert np.median(np.concatenate(errors)) < 0.15 and max(e.max() for e in errors) < 0.5


def test_fit_recovers_the_rendered_lens(board_video, tmp_path):
    film, truth = board_video
    out = tmp_path / "LENS.json"
    assert main(["lens", str(truth.video), "--board", film.board_spec, "--out", str(out), "-q"]) == 0
    written = json.loads(out.read_text())
    terms, size = written["distortion"], written["image_size"]
    assert written["model"] == "pinhole" and size == [WIDTH, HEIGHT]
    assert written["rms_px"] < 0.3 and len(written["frames_used"]) >= 15
    # k1, k2 within 0.01: about 10× their error over seeds (≤ 0.002 for k1, k2, with k3 free to trade
    # off against k2), and 4 % / 12 % of the terms; a k1 off by 0.01 moves the image's corner by 3 px.
    assert terms["k1"] == pytest.approx(-0.25, abs=0.01)
    assert terms["k2"] == pytest.approx(0.08, abs=0.01)
    assert written["camera_matrix"][0][0] == pytest.approx(160.0, abs=1.0)
    # What matters is the mapping: over the field the board covered, within 0.2 px of the rendered
    # lens's (the image's far corners, never reached, extrapolate to about 0.5 px).
    from tracker.formats.lens_json import read_lens_json

    fitted = read_lens_json(out).lens
    covered = truth.corners.reshape(-1, 2)
    ideal = truth.lens.undistort(covered)
    assert np.max(np.linalg.norm(fitted.distort(ideal) - covered, axis=-1)) < 0.2


def _one_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cine3d: error: ")
    return err[0]


def test_board_not_found_says_how_many_frames_were_looked_at(tmp_path, capsys):
    video = tmp_path / "empty.mkv"
    rng = np.random.default_rng(0)
    with VideoWriter(video, 160, 128, 25.0) as writer:
        for _ in range(7):
            writer.write(rng.integers(60, 80, (128, 160), dtype=np.uint8))
    out = tmp_path / "LENS.json"
    assert main(["lens", str(video), "--board", "checker:9x7:25", "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert "not found in any of the 7 frames looked at" in line and "checker:9x7:25" in line
    assert not out.exists()


def test_too_few_views_is_refused(board_video, tmp_path, capsys):
    film, truth = board_video
    short = tmp_path / "short.mkv"
    from tracker.video import read_all_frames

    with VideoWriter(short, WIDTH, HEIGHT, 25.0) as writer:
        for frame in read_all_frames(truth.video)[:5]:
            writer.write(frame)
    out = tmp_path / "LENS.json"
    assert main(["lens", str(short), "--board", film.board_spec, "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert "found in 5 of the 5 frames looked at" in line and "a fit needs 8" in line
    assert not out.exists()


def test_a_fit_that_misses_the_board_is_refused(board_video):
    film, truth = board_video
    board = parse_board(film.board_spec)
    rng = np.random.default_rng(1)
    views = [(i, board.corner_points().astype(np.float32),
              (truth.corners[i] + rng.normal(0, 4.0, truth.corners[i].shape)).astype(np.float32))
             for i in range(12)]
    with pytest.raises(CalibrationError, match="misses the board by|diverged"):
        fit_views(views, (WIDTH, HEIGHT), "pinhole")


@pytest.mark.parametrize("spec, message", [
    ("checker:9x7", "the syntax is"),
    ("checker:9by7:25", "must be COLSxROWS"),
    ("checker:2x7:25", "each at least 3"),
    ("checker:9x7:-1", "not a length in mm"),
    ("charuco:8x6:30:40:DICT_5X5_100", "must be smaller than the square"),
    ("charuco:8x6:30:22:DICT_NOPE", "not an OpenCV ArUco dictionary"),
])
def test_bad_board_text_is_named(spec, message):
    with pytest.raises(ConfigError, match=message):
        parse_board(spec)


def test_charuco_board_is_found_with_its_corner_ids():
    board = parse_board("charuco:7x5:30:22:DICT_5X5_100")
    image = board._charuco()[0].generateImage((700, 500), marginSize=20)
    points, pixels = board.detect(image)
    assert len(points) == 6 * 4
    # the generated image is the board at (700 - 40) / 210 px/mm... its corners a regular grid
    spacing = np.diff(np.sort(np.unique(np.round(pixels[:, 0]))))
    assert np.allclose(spacing[spacing > 5], spacing[spacing > 5][0], atol=1.0)


def test_lens_options_refuse_an_unknown_model():
    with pytest.raises(ConfigError, match="give pinhole or fisheye"):
        LensOptions(board=parse_board("checker:9x7:25"), model="brown")


def test_fisheye_model_follows_the_same_lens(board_video):
    """``--model fisheye`` on the 90° action lens: another polynomial, the same mapping over the views."""
    film, truth = board_video
    found = calibrate_lens(truth.video, LensOptions(board=parse_board(film.board_spec), model="fisheye"))
    assert found.lens.model == "fisheye" and found.rms_px < 0.3
    covered = truth.corners.reshape(-1, 2)
    assert np.max(np.linalg.norm(found.lens.distort(truth.lens.undistort(covered)) - covered, axis=-1)) < 0.3
