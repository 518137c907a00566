"""EasyMocap intri.yml + extri.yml: round trip, a hand-written EasyMocap file, errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvpose.cameras.calibration_yaml import read_yaml_calibration, write_yaml_calibration
from mvpose.errors import CalibrationError
from tests.cameras.camera_factory import random_camera

# As EasyMocap writes them (OpenCV 4, %YAML:1.0, names as a sequence, no W/H, dist 1x5).
EASYMOCAP_INTRI = """%YAML:1.0
---
names:
   - "01"
   - "02"
K_01: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1000., 0., 639.5, 0., 1001., 359.5, 0., 0., 1. ]
dist_01: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.1, 0.01, 0.001, -0.002, 0. ]
K_02: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 900., 0., 320., 0., 900., 240., 0., 0., 1. ]
dist_02: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
"""
EASYMOCAP_EXTRI = """%YAML:1.0
---
names:
   - "01"
   - "02"
R_01: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.1, -0.2, 0.3 ]
T_01: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.5, -0.25, 4. ]
R_02: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 1.2, 0.4, -0.1 ]
T_02: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -1., 0.5, 3. ]
"""


def test_write_read_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(88)
    cams = [random_camera(rng, name) for name in ("cam_01", "side-left", "3")]
    write_yaml_calibration(tmp_path / "intri.yml", tmp_path / "extri.yml", cams)
    got = read_yaml_calibration(tmp_path / "intri.yml", tmp_path / "extri.yml")
    assert [c.name for c in got] == ["cam_01", "side-left", "3"]
    for a, b in zip(cams, got, strict=True):
        assert a == b  # name, size, K, dist, R, t bit for bit


def test_easymocap_file_matches_opencv(tmp_path):
    (tmp_path / "intri.yml").write_text(EASYMOCAP_INTRI)
    (tmp_path / "extri.yml").write_text(EASYMOCAP_EXTRI)
    cams = read_yaml_calibration(tmp_path / "intri.yml", tmp_path / "extri.yml")
    assert [c.name for c in cams] == ["01", "02"]
    assert cams[0].size == (1280, 720)  # principal point at the image centre
    assert cams[1].size == (641, 481)
    rng = np.random.default_rng(4)
    points = rng.uniform([-0.5, -0.5, -0.5], [0.5, 0.5, 0.5], (50, 3))
    rvec, tvec = np.array([0.1, -0.2, 0.3]), np.array([0.5, -0.25, 4.0])
    K = np.array([[1000.0, 0, 639.5], [0, 1001.0, 359.5], [0, 0, 1]])
    dist = np.array([-0.1, 0.01, 0.001, -0.002, 0.0])
    ref, _ = cv2.projectPoints(points, rvec, tvec, K, dist)
    np.testing.assert_allclose(cams[0].project(points), ref.reshape(-1, 2), atol=1e-8)
    sized = read_yaml_calibration(tmp_path / "intri.yml", tmp_path / "extri.yml", image_size=(1920, 1080))
    assert sized[0].size == (1920, 1080)


def test_rot_matrix_preferred_and_checked(tmp_path):
    (tmp_path / "intri.yml").write_text(EASYMOCAP_INTRI)
    R = cv2.Rodrigues(np.array([0.1, -0.2, 0.3]))[0]
    rot = "Rot_01: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ " + ", ".join(
        repr(float(v)) for v in R.reshape(-1)
    )
    (tmp_path / "extri.yml").write_text(EASYMOCAP_EXTRI + rot + " ]\n")
    cams = read_yaml_calibration(tmp_path / "intri.yml", tmp_path / "extri.yml")
    np.testing.assert_array_equal(cams[0].R, R)
    wrong = EASYMOCAP_EXTRI.replace("[ 0.1, -0.2, 0.3 ]", "[ 0.1, -0.2, 0.4 ]")
    (tmp_path / "extri.yml").write_text(wrong + rot + " ]\n")
    with pytest.raises(CalibrationError, match="Rot_01 and R_01 disagree"):
        read_yaml_calibration(tmp_path / "intri.yml", tmp_path / "extri.yml")


@pytest.mark.parametrize(
    ("which", "old", "new", "message"),
    [
        ("intri", "K_02: ", "Kx_02: ", "missing key 'K_02'"),
        ("intri", "names:", "cams:", "missing key 'names'"),
        ("extri", '   - "02"\nR_01', "R_01", "cameras ['02'] of intri.yml have no extrinsics"),
        ("extri", "T_02: ", "Tx_02: ", "missing key 'T_02'"),
        ("intri", "rows: 1\n   cols: 5", "rows: 1\n   cols: 3", "dist_01"),
    ],
)
def test_errors_name_file_and_key(tmp_path, which, old, new, message):
    texts = {"intri": EASYMOCAP_INTRI, "extri": EASYMOCAP_EXTRI}
    if which == "intri" and "cols: 3" in new:
        texts["intri"] = texts["intri"].replace("[ -0.1, 0.01, 0.001, -0.002, 0. ]", "[ -0.1, 0.01, 0.001 ]")
    texts[which] = texts[which].replace(old, new, 1)
    for name, text in texts.items():
        (tmp_path / f"{name}.yml").write_text(text)
    with pytest.raises(CalibrationError, match="yml") as info:
        read_yaml_calibration(tmp_path / "intri.yml", tmp_path / "extri.yml")
    assert message in str(info.value)


def test_missing_files_and_bad_names(tmp_path):
    with pytest.raises(CalibrationError, match="does not exist"):
        read_yaml_calibration(tmp_path / "intri.yml", tmp_path / "extri.yml")
    cam = random_camera(np.random.default_rng(0), "bad name")
    with pytest.raises(CalibrationError, match="cannot be FileStorage keys"):
        write_yaml_calibration(tmp_path / "i.yml", tmp_path / "e.yml", [cam])
    with pytest.raises(CalibrationError, match="no cameras"):
        write_yaml_calibration(tmp_path / "i.yml", tmp_path / "e.yml", [])
