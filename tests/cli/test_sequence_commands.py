"""``mvpose check-sequence`` refuses what ``estimate`` would: calibration, plates, ground truth, the library."""

import shutil

import cv2
import h5py
import pytest
from click.testing import CliRunner
from mvpose_cli.main import cli

from mvpose.cameras.calibration_toml import read_calibration, write_calibration
from mvpose.cameras.pinhole import PinholeCamera


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    root = tmp_path_factory.mktemp("check")
    cfg = root / "c.toml"
    cfg.write_text(
        "seed = 3\n[cameras]\nwidth = 320\nheight = 240\n[effects]\ndistractor_people = 0\ntrain = false\n"
        '[[sequences]]\nname = "s"\nduration_s = 0.1\nactivities = ["point"]\n'
    )
    assert CliRunner().invoke(cli, ["simulate", "--config", str(cfg), "--out", str(root / "o")]).exit_code == 0
    return root / "o" / "s"


@pytest.fixture
def seq(sequence, tmp_path):
    return shutil.copytree(sequence, tmp_path / "s")


def _check(*args):
    result = CliRunner().invoke(cli, ["check-sequence", *map(str, args)])
    assert "Traceback" not in result.output
    return result


def test_an_intact_sequence_and_library_pass(seq, tiny_library_path):
    result = _check(seq, "--library", tiny_library_path)
    assert result.exit_code == 0, result.output
    assert "ground truth: groundtruth.csv (2 rows, 2 frames)" in result.output
    assert "intact (content hash checked)" in result.output


def test_a_truncated_or_wrong_size_plate_is_refused(seq):
    plate = seq / "background" / "cam_1.png"
    data = plate.read_bytes()
    plate.write_bytes(data[: len(data) // 2])
    result = _check(seq)
    assert result.exit_code == 1 and "cannot read the background plate of camera cam_1" in result.output
    cv2.imwrite(str(plate), cv2.imread(str(seq / "background" / "cam_2.png"))[:100, :200])
    result = _check(seq)
    assert result.exit_code == 1 and "is 200x100 but the camera's frames are 320x240" in result.output


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda text: text.replace("frame,", "frmae,", 1), "bad header"),
        (lambda text: text.rsplit("\n", 2)[0] + "\n1,zero,0\n", "groundtruth.csv"),
    ],
)
def test_a_broken_ground_truth_is_refused(seq, edit, message):
    gt = seq / "groundtruth.csv"
    gt.write_text(edit(gt.read_text()))
    result = _check(seq)
    assert result.exit_code == 1 and message in result.output, result.output


def test_a_corrupt_library_is_refused(seq, tiny_library_path, tmp_path):
    lib = tmp_path / "lib.h5"
    shutil.copy(tiny_library_path, lib)
    with h5py.File(lib, "r") as f:
        offset = f["tree"]["contour_points"].id.get_offset()
    data = bytearray(lib.read_bytes())
    data[offset + 64 : offset + 72] = b"\x7f" * 8
    lib.write_bytes(bytes(data))
    result = _check(seq, "--library", lib)
    assert result.exit_code == 1 and "is corrupt: its arrays do not match their recorded hash" in result.output


def test_a_calibration_for_half_the_video_size_is_refused(seq):
    calib = seq / "calibration.toml"
    write_calibration(calib, [c.scaled(0.5) for c in read_calibration(calib)])
    result = _check(seq)
    assert result.exit_code == 1, result.output
    assert "decodes as 320x240 but the calibration is for 160x120 frames (the video is 2 times that size)" in (
        result.output
    )


def test_a_camera_rotated_to_zero_is_refused(seq):
    # The case: rotation [0, 0, 0] put the camera under the floor, looking up; the run then gave 21.5 cm
    # instead of 4.7 without a word.
    calib = seq / "calibration.toml"
    cams = read_calibration(calib)
    c = cams[1]
    cams[1] = PinholeCamera.from_rodrigues(c.name, c.size, c.K, c.dist, [0.0, 0.0, 0.0], c.t)
    write_calibration(calib, cams)
    result = _check(seq)
    assert result.exit_code == 1, result.output
    assert f"camera {c.name}" in result.output
    assert "below the floor" in result.output or "sees no floor" in result.output
