"""Calibration TOML: the shared Pose2Sim file, exact round trips, error messages."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from mvpose.cameras.calibration_toml import calibration_text, read_calibration, write_calibration
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import CalibrationError
from tests.cameras.camera_factory import random_rig

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
BALANCING = SHARED / "data" / "pose2sim-balancing" / "calibration.toml"

GOOD = """\
[cam_a]
name = "cam_a"
size = [ 640.0, 480.0]
matrix = [ [ 500.0, 0.0, 320.0], [ 0.0, 500.0, 240.0], [ 0.0, 0.0, 1.0]]
distortions = [ -0.1, 0.01, 0.0, 0.0]
rotation = [ 0.1, 0.2, 0.3]
translation = [ 0.0, 0.0, 4.0]
fisheye = false
"""


@pytest.mark.shared_data
@pytest.mark.skipif(not BALANCING.is_file(), reason=f"shared data absent: {BALANCING}")
def test_read_pose2sim_balancing():
    cams = read_calibration(BALANCING)
    assert [c.name for c in cams] == ["cam_01", "cam_02", "cam_03", "cam_04"]
    for cam in cams:
        assert cam.size == (1088, 1920)
        dist = np.linalg.norm(cam.centre)
        assert 1.0 < dist < 8.0
        assert cam.centre[2] > 0.3
        # the origin (on the floor, inside the scene) is seen by every camera
        assert cam.depth(np.zeros(3)) > 0
        assert cam.in_image(cam.project(np.zeros(3)))


def test_write_read_round_trip_exact(tmp_path, rng):
    cams = random_rig(rng, 3)
    cams[1] = PinholeCamera.from_rodrigues(
        "with space", (640, 480), cams[1].K, cams[1].dist[:4], rng.normal(size=3), cams[1].t
    )
    path = tmp_path / "calibration.toml"
    write_calibration(path, cams)
    back = read_calibration(path)
    assert [c.name for c in back] == [c.name for c in cams]
    # cameras built from R: R -> rvec -> R loses at most an ulp or two
    for a, b in zip(cams, back, strict=True):
        assert a.size == b.size
        for attr in ("K", "dist", "t"):
            assert np.array_equal(getattr(a, attr), getattr(b, attr))
        np.testing.assert_allclose(a.R, b.R, rtol=0, atol=1e-15)
    # a camera with a Rodrigues vector round-trips exactly
    assert back[1] == cams[1]
    # and everything read back is a fixed point of write -> read
    path2 = tmp_path / "again.toml"
    write_calibration(path2, back)
    assert path2.read_text() == path.read_text()
    assert read_calibration(path2) == back


def test_written_text_is_pose2sim_layout(rng):
    text = calibration_text(random_rig(rng, 2))
    doc = tomllib.loads(text)
    assert list(doc) == ["cam_01", "cam_02", "metadata"]
    assert set(doc["cam_01"]) == {
        "name", "size", "matrix", "distortions", "rotation", "translation", "fisheye"
    }  # fmt: skip
    assert doc["cam_01"]["fisheye"] is False


def test_name_falls_back_to_table_and_k3_is_read(tmp_path):
    text = GOOD.replace('name = "cam_a"\n', "").replace("0.0, 0.0]\nrot", "0.0, 0.0, 0.5]\nrot")
    path = tmp_path / "c.toml"
    path.write_text(text + "\n[metadata]\nadjusted = false\n")
    (cam,) = read_calibration(path)
    assert cam.name == "cam_a"
    assert cam.dist[4] == 0.5


def _error(tmp_path, text):
    path = tmp_path / "calib.toml"
    path.write_text(text)
    with pytest.raises(CalibrationError) as info:
        read_calibration(path)
    msg = str(info.value)
    assert "calib.toml" in msg
    return msg


def test_missing_file(tmp_path):
    with pytest.raises(CalibrationError, match="does not exist") as info:
        read_calibration(tmp_path / "nope.toml")
    assert "nope.toml" in str(info.value)


def test_syntax_error_gives_line(tmp_path):
    msg = _error(tmp_path, GOOD.replace("fisheye = false", "fisheye = = false"))
    assert "syntax" in msg and "line 8" in msg


@pytest.mark.parametrize("key", ["size", "matrix", "distortions", "rotation", "translation"])
def test_missing_key(tmp_path, key):
    lines = [ln for ln in GOOD.splitlines() if not ln.startswith(f"{key} =")]
    msg = _error(tmp_path, "\n".join(lines))
    assert f"missing key '{key}'" in msg and "[cam_a]" in msg


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("size = [ 640.0, 480.0]", "size = [ 640.0]", "size"),
        ("[ 0.0, 0.0, 1.0]]", "[ 0.0, 0.0]]", "matrix"),
        ("distortions = [ -0.1, 0.01, 0.0, 0.0]", "distortions = [ -0.1]", "distortions"),
        ("rotation = [ 0.1, 0.2, 0.3]", "rotation = [ 0.1, 0.2]", "rotation"),
        ("translation = [ 0.0, 0.0, 4.0]", 'translation = "far"', "translation"),
    ],
)
def test_wrong_shape(tmp_path, old, new, key):
    msg = _error(tmp_path, GOOD.replace(old, new))
    assert f"key '{key}'" in msg and "[cam_a]" in msg


def test_non_finite(tmp_path):
    msg = _error(tmp_path, GOOD.replace("[ 0.0, 0.0, 4.0]", "[ 0.0, nan, 4.0]"))
    assert "key 'translation'" in msg and "nan" in msg


def test_fisheye_rejected(tmp_path):
    msg = _error(tmp_path, GOOD.replace("fisheye = false", "fisheye = true"))
    assert "fisheye" in msg and "[cam_a]" in msg and "not supported" in msg


def test_bad_camera_values_name_the_table(tmp_path):
    msg = _error(tmp_path, GOOD.replace("[ 0.0, 500.0, 240.0]", "[ 0.0, -500.0, 240.0]"))
    assert "[cam_a]" in msg and "focal" in msg


def test_structure_errors(tmp_path):
    assert "no camera tables" in _error(tmp_path, "[metadata]\nerror = 0.0\n")
    assert "'version'" in _error(tmp_path, "version = 3\n" + GOOD)
    assert "duplicate" in _error(tmp_path, GOOD + "\n" + GOOD.replace("[cam_a]", "[cam_b]"))


def test_write_errors(tmp_path, rng):
    cams = random_rig(rng, 2)
    with pytest.raises(CalibrationError, match="duplicate"):
        write_calibration(tmp_path / "x.toml", [cams[0], cams[0]])
    with pytest.raises(CalibrationError, match="no cameras"):
        write_calibration(tmp_path / "x.toml", [])
