"""The file formats other than the CSV outputs: atomic writes, calibration
JSON, C3D, structure CSV and JCA TOML — round trips and every rejection."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from solver.dlt import DLTCamera, project
from solver.structure import THESIS_STRUCTURE, Structure
from tracker.errors import ConfigError, InputError, OutputError
from tracker.formats.atomic import atomic_open, atomic_path, atomic_write_text
from tracker.formats.c3d import write_points_c3d
from tracker.formats.calibration_json import (
    Calibration,
    CameraCalibration,
    calibration_from_json,
    calibration_to_json,
    read_calibration_json,
    write_calibration_json,
)
from tracker.formats.jca_toml import parse_jca_toml, read_jca_toml
from tracker.formats.structure_csv import read_structure_csv, write_structure_csv

from .arrays import assert_close


# ------------------------------------------------------------------ atomic

def test_atomic_write_replaces_whole_file(tmp_path):
    target = tmp_path / "a.txt"
    atomic_write_text(target, "old\n")
    atomic_write_text(target, "new\n")
    assert target.read_text() == "new\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]  # no temporary left behind


def test_atomic_failure_leaves_previous_content(tmp_path):
    target = tmp_path / "a.txt"
    atomic_write_text(target, "old\n")
    with pytest.raises(RuntimeError):
        with atomic_open(target) as handle:
            handle.write("half a fi")
            raise RuntimeError("crash while writing")
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_atomic_new_file_gets_ordinary_permissions(tmp_path):
    target = tmp_path / "b.txt"
    atomic_write_text(target, "x")
    assert target.stat().st_mode & 0o777 == 0o666 & ~_umask()


def _umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_atomic_path_keeps_suffix(tmp_path):
    with atomic_path(tmp_path / "points3d.c3d") as tmp:
        assert tmp.suffix == ".c3d" and tmp.parent == tmp_path
        tmp.write_bytes(b"abc")
    assert (tmp_path / "points3d.c3d").read_bytes() == b"abc"


@pytest.mark.parametrize("folder", ["missing/deeper", "a_file"])
def test_atomic_unwritable_folder_is_output_error(tmp_path, folder):
    (tmp_path / "a_file").write_text("I am a file, not a folder")
    with pytest.raises(OutputError, match="cannot write x.csv in folder .*choose an output folder"):
        atomic_write_text(tmp_path / folder / "x.csv", "data")


# ------------------------------------------------------------------ calibration.json

def _camera(seed: int) -> tuple[DLTCamera, np.ndarray]:
    rng = np.random.default_rng(seed)
    matrix = np.array([[800.0, 5.0, 300.0, 1000.0], [10.0, -790.0, 250.0, 900.0], [0.2, 0.1, 1.0, 100.0]])
    camera = DLTCamera.from_matrix(matrix + rng.normal(0, 0.01, (3, 4)))
    uv = project(camera, THESIS_STRUCTURE.points) + rng.normal(0, 0.05, (12, 2))
    uv[3] = np.nan
    residuals = np.linalg.norm(uv - project(camera, THESIS_STRUCTURE.points), axis=1)
    return DLTCamera.from_coefficients(camera.coefficients, residuals), uv


def _calibration() -> Calibration:
    sections = []
    for i, name in enumerate(("cam1", "cam2")):
        camera, uv = _camera(i)
        sections.append(CameraCalibration(
            name=name, camera=camera, image_points=uv, calibration_frames=12, runner_up_rms=37.5 + i,
            validation={"radius_of_error_cm": np.array([0.01, np.nan, 0.03]), "mean_cm": 0.02,
                        "max_cm": 0.03, "method": "leave-one-out", "per_axis": {"x": [0.1, 0.2]}},
        ))
    return Calibration(structure=THESIS_STRUCTURE, cameras=tuple(sections))


def test_calibration_json_round_trip_is_exact(tmp_path):
    calibration = _calibration()
    write_calibration_json(tmp_path / "calibration.json", calibration)
    back = read_calibration_json(tmp_path / "calibration.json")
    assert back.names == ("cam1", "cam2")
    assert back.structure.names == THESIS_STRUCTURE.names and back.structure.unit == "cm"
    assert np.array_equal(back.structure.points, THESIS_STRUCTURE.points)
    for a, b in zip(calibration.cameras, back.cameras):
        assert np.array_equal(a.camera.coefficients, b.camera.coefficients)
        assert np.array_equal(a.camera.residuals, b.camera.residuals, equal_nan=True)
        assert np.array_equal(a.image_points, b.image_points, equal_nan=True)
        assert b.calibration_frames == 12 and b.runner_up_rms == a.runner_up_rms
        assert b.rms == pytest.approx(a.rms)
        assert np.array_equal(b.validation["radius_of_error_cm"], [0.01, np.nan, 0.03], equal_nan=True)
        assert b.validation["method"] == "leave-one-out" and b.validation["max_cm"] == 0.03
        assert np.array_equal(b.validation["per_axis"]["x"], [0.1, 0.2])
    # the rebuilt cameras project like the originals
    assert np.allclose(project(back.dlt[0], THESIS_STRUCTURE.points), project(calibration.dlt[0], THESIS_STRUCTURE.points))


def test_calibration_json_keeps_a_cameras_shutter_and_leaves_a_default_one_out(tmp_path):
    import dataclasses

    calibration = _calibration()
    rolling = {"model": "rolling", "readout_ms": 8.0, "source": "estimated", "estimated_ms": 7.9987}
    cameras = (dataclasses.replace(calibration.cameras[0], shutter=rolling), calibration.cameras[1])
    text = calibration_to_json(dataclasses.replace(calibration, cameras=cameras))
    assert text.count('"shutter"') == 1 and '"shutter"' not in calibration_to_json(calibration)
    write_calibration_json(tmp_path / "calibration.json", dataclasses.replace(calibration, cameras=cameras))
    back = read_calibration_json(tmp_path / "calibration.json")
    assert back.cameras[0].shutter == rolling and back.cameras[1].shutter == {}


def test_calibration_json_is_readable(tmp_path):
    text = calibration_to_json(_calibration())
    assert "NaN" not in text
    assert '"A":' in text and '"L":' in text and '"I":' not in text
    assert '"CP4": {\n          "u": null,\n          "v": null,\n          "residual_px": null' in text


@pytest.mark.parametrize("edit, message", [
    (lambda t: t[:40], "not valid JSON"),
    (lambda t: t.replace('"cine3d-calibration"', '"other"'), "not a cine3d calibration"),
    (lambda t: t.replace('"K":', '"Q":', 1), "cam1 coefficients lacks 'K'"),
    (lambda t: t.replace('"D": ', '"D": "abc", "D_": ', 1), "cam1 D is 'abc', not a number"),
])
def test_calibration_json_rejections(edit, message):
    with pytest.raises(ConfigError, match=message):
        calibration_from_json(edit(calibration_to_json(_calibration())))


# ------------------------------------------------------------------ C3D

def _read_with_c3d_package(path):
    import c3d

    with open(path, "rb") as handle, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no analog data" is expected
        reader = c3d.Reader(handle)
        frames = np.array([points for _, points, _ in reader.read_frames()])
        return reader, frames


def test_c3d_readable_by_ezc3d_and_c3d(tmp_path):
    import ezc3d

    rng = np.random.default_rng(3)
    t, names = 40, ["A", "B", "C"]
    times = 12.5 + np.arange(t) / 120.0
    points = rng.uniform(-50, 50, (t, 3, 3))
    points[5:9, 1] = np.nan
    residual = rng.uniform(0.05, 1.0, (t, 3))
    residual[0, 2] = 40.0  # above the cap
    path = tmp_path / "points3d.c3d"
    write_points_c3d(path, times, names, points, residual, unit="cm")

    ez = ezc3d.c3d(str(path))
    assert ez["parameters"]["POINT"]["LABELS"]["value"] == names
    assert ez["parameters"]["POINT"]["UNITS"]["value"] == ["mm"]
    assert ez["parameters"]["POINT"]["RATE"]["value"][0] == pytest.approx(120.0)
    assert ez["parameters"]["CINE3D"]["TIME_START"]["value"][0] == pytest.approx(12.5)
    xyz = ez["data"]["points"][:3].transpose(2, 1, 0)
    assert_close(xyz, points * 10.0, 1e-3)  # cm -> mm, float32
    assert np.all(ez["data"]["meta_points"]["residuals"][0, 1, 5:9] == -1)

    reader, frames = _read_with_c3d_package(path)
    assert reader.point_rate == pytest.approx(120.0)
    assert [label.strip() for label in reader.point_labels] == names
    assert reader.header.scale_factor == pytest.approx(-0.02)
    assert frames.shape == (t, 3, 5)
    invalid = frames[:, :, 3] == -1
    assert np.array_equal(invalid, ~np.isfinite(points).all(axis=2))
    valid = ~invalid
    assert np.allclose(frames[:, :, :3][valid], (points * 10.0)[valid], atol=1e-3)
    assert np.all(frames[:, :, :3][invalid] == 0.0)
    expected = np.clip(np.rint(residual / 0.02), 1, 255) * 0.02
    assert np.allclose(frames[:, :, 3][valid], expected[valid], atol=1e-6)
    assert frames[0, 2, 3] == pytest.approx(5.1)


def test_c3d_rejections(tmp_path):
    points = np.zeros((3, 1, 3))
    with pytest.raises(InputError, match="not uniformly spaced"):
        write_points_c3d(tmp_path / "x.c3d", [0.0, 0.01, 0.03], ["A"], points)
    with pytest.raises(InputError, match="unique"):
        write_points_c3d(tmp_path / "x.c3d", [0.0, 0.01, 0.02], ["A", "A"], np.zeros((3, 2, 3)))
    with pytest.raises(InputError, match=r"expected \(3, 2, 3\)"):
        write_points_c3d(tmp_path / "x.c3d", [0.0, 0.01, 0.02], ["A", "B"], points)
    with pytest.raises(OutputError, match="cannot write x.c3d"):
        write_points_c3d(tmp_path / "nowhere" / "x.c3d", [0.0, 0.01, 0.02], ["A"], points)
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------ structure CSV

def test_structure_csv_round_trip(tmp_path):
    write_structure_csv(tmp_path / "s.csv", THESIS_STRUCTURE)
    back = read_structure_csv(tmp_path / "s.csv")
    assert back.names == THESIS_STRUCTURE.names and back.unit == "cm"
    assert np.array_equal(back.points, THESIS_STRUCTURE.points)
    mm = Structure(THESIS_STRUCTURE.names, THESIS_STRUCTURE.points * 10, unit="mm")
    write_structure_csv(tmp_path / "mm.csv", mm)
    assert (tmp_path / "mm.csv").read_text().startswith("name,x_mm,y_mm,z_mm\n")
    assert read_structure_csv(tmp_path / "mm.csv").unit == "mm"


CUBE = "\n".join(f"P{i},{x},{y},{z}" for i, (x, y, z) in enumerate(
    [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, 0, 1), (0, 1, 1)]))


@pytest.mark.parametrize("text, message", [
    ("", "no header"),
    ("label,x,y,z\n" + CUBE, r":1: header is 'label,x,y,z'"),
    ("name,x_ft,y_ft,z_ft\n" + CUBE, r":1: header .* one unit U of mm, cm, m, in"),
    ("name,x,y,z\n" + CUBE + "\nP9,1,2", r":9: 3 cells"),
    ("name,x,y,z\n" + CUBE + "\nP1,1,2,3", r":9: point name 'P1' already used on line 3"),
    ("name,x,y,z\n" + CUBE + "\n,1,2,3", r":9: empty point name"),
    ("name,x,y,z\n" + CUBE + "\nP9,1,two,3", r":9: y of P9 is 'two', not a number"),
    ("name,x,y,z\n" + CUBE + "\nP9,1,2,nan", r":9: z of P9 is nan; coordinates must be finite"),
    ("name,x,y,z\nA,0,0,0\nB,1,0,0\nC,0,1,0\nD,0,0,1\nE,1,1,1", "5 control points; the DLT needs at least 6"),
    ("name,x,y,z\n" + "\n".join(f"P{i},{i % 3},{i // 3},0.00001" for i in range(9)), "lie in one plane"),
])
def test_structure_csv_rejections(tmp_path, text, message):
    (tmp_path / "s.csv").write_text(text)
    with pytest.raises(ConfigError, match=message):
        read_structure_csv(tmp_path / "s.csv")


def test_structure_csv_comments_and_missing_file(tmp_path):
    (tmp_path / "s.csv").write_text("# my structure\nname,x,y,z\n# beads\n" + CUBE + "\n")
    assert len(read_structure_csv(tmp_path / "s.csv").names) == 7
    with pytest.raises(ConfigError, match="cannot read structure file .*--structure"):
        read_structure_csv(tmp_path / "absent.csv")


# ------------------------------------------------------------------ JCA TOML

JCA = """
side = "left"
[foot]
A = "heel"
B = "toe"
C = "lateral_foot"
width_cm = 7.33
[shank]
D = "shank_low"
E = "shank_high"
F = "lateral_shank"
width_mm = 56.2
offset_cm = 3.0
[filter]
cutoff_hz = 10
"""


def test_jca_toml_reads_schema(tmp_path):
    (tmp_path / "jca.toml").write_text(JCA)
    config = read_jca_toml(tmp_path / "jca.toml")
    assert config.roles == {"A": "heel", "B": "toe", "C": "lateral_foot",
                            "D": "shank_low", "E": "shank_high", "F": "lateral_shank"}
    assert config.params.foot_width == pytest.approx(7.33)
    assert config.params.shank_width == pytest.approx(5.62)
    assert config.params.foot_offset is None and config.params.foot_d == pytest.approx(3.665)
    assert config.params.shank_offset == pytest.approx(3.0)
    assert config.params.side == "left" and config.cutoff_hz == 10.0
    assert config.foot_targets == ("heel", "toe", "lateral_foot")
    assert config.source.endswith("jca.toml")
    in_mm = parse_jca_toml(JCA, length_unit="mm")
    assert in_mm.params.foot_width == pytest.approx(73.3) and in_mm.unit == "mm"


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace('side = "left"', 'side = "up"'), "side = 'up'"),
    (lambda t: t.replace('side = "left"', ""), "lacks side"),
    (lambda t: "colour = 1\n" + t, "unknown key 'colour'; allowed: side"),
    (lambda t: t.replace("width_cm = 7.33", "width_cm = 7.33\nlength_cm = 20"), "unknown key 'length_cm' in \\[foot\\]"),
    (lambda t: t.replace('B = "toe"\n', ""), r"\[foot\] lacks B"),
    (lambda t: t.replace("width_cm = 7.33", ""), r"\[foot\] lacks width_cm"),
    (lambda t: t.replace("width_cm = 7.33", 'width_cm = "wide"'), r"width_cm = 'wide' is not a number"),
    (lambda t: t.replace("width_cm = 7.33", "width_cm = 7.33\nwidth_mm = 73.3"), "give the width once"),
    (lambda t: t.replace('E = "shank_high"', 'E = "heel"'), "target 'heel' is in roles A and E"),
    (lambda t: t.replace('C = "lateral_foot"', "C = 3"), r"C = 3; write the target's name"),
    (lambda t: t.replace("cutoff_hz = 10", "cutoff_hz = -1"), "cut-off must be positive"),
    (lambda t: t.replace("cutoff_hz = 10", "order = 2"), r"unknown key 'order' in \[filter\]"),
    (lambda t: t.replace("[shank]", "[shank"), "not valid TOML"),
    (lambda t: t.replace("width_cm = 7.33", "width_cm = -7.33"), "width must be positive"),
])
def test_jca_toml_rejections(edit, message):
    with pytest.raises(ConfigError, match=message):
        parse_jca_toml(edit(JCA), source="jca.toml")
