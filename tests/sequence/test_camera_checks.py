"""Calibration sanity checks: what cannot work is refused when the sequence is opened, what is odd is warned."""

import warnings

import numpy as np
import pytest

from mvpose.cameras.calibration_toml import write_calibration
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import CalibrationError, SequenceError
from mvpose.sequence import SequenceWarning, open_sequence
from mvpose.sequence.camera_checks import check_intrinsics, check_rig
from tests.sequence.synthetic import HEIGHT, WIDTH, build_sequence, make_camera


def _rig(n=3):
    return [make_camera(f"cam_0{i + 1}", i) for i in range(n)]


def _look_at(name, centre, target=(0.0, 0.0, 1.0), fx=60.0):
    centre = np.asarray(centre, float)
    forward = np.asarray(target, float) - centre
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    R = np.stack([right, np.cross(forward, right), forward])
    K = [[fx, 0.0, (WIDTH - 1) / 2], [0.0, fx, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]]
    return PinholeCamera(name, (WIDTH, HEIGHT), K, np.zeros(5), R, -R @ centre)


def _no_warnings(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return fn(*args, **kw)


def test_a_plausible_rig_passes_silently(tmp_path):
    _no_warnings(check_rig, _rig(), "calibration.toml")
    for cam in _rig():
        _no_warnings(check_intrinsics, cam, "calibration.toml")
    root = build_sequence(tmp_path / "seq", n_frames=2)
    _no_warnings(open_sequence, root).close()


def test_a_calibration_for_half_the_video_size_is_refused(tmp_path):
    # The case: the subject was then found in 0 frames and the run exited 0, after a warning that called
    # the size difference harmless.
    half = (WIDTH // 2, HEIGHT // 2)
    root = build_sequence(tmp_path / "seq", calib_sizes=[half] * 3, n_frames=2)
    with pytest.raises(SequenceError, match=r"cam_01 decodes as 64x48 but the calibration is for 32x24 frames "
                                            r"\(the video is 2 times that size\).*Recalibrate at 64x48"):  # fmt: skip
        open_sequence(root)


def test_a_few_pixels_of_cropping_are_only_warned(tmp_path):
    root = build_sequence(tmp_path / "seq", calib_sizes=[(WIDTH + 1, HEIGHT)] * 3, n_frames=2)
    with pytest.warns(SequenceWarning, match="cropping or codec padding: harmless"):
        open_sequence(root).close()


def _with_camera(tmp_path, camera):
    root = build_sequence(tmp_path / "seq", n_frames=2)
    cams = _rig()
    cams[1] = camera
    write_calibration(root / "calibration.toml", cams)
    return root


def _camera(name, rvec, tvec, fx=60.0):
    K = [[fx, 0.0, (WIDTH - 1) / 2], [0.0, fx, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]]
    return PinholeCamera.from_rodrigues(name, (WIDTH, HEIGHT), K, [0.0] * 5, rvec, tvec)


def test_a_camera_under_the_floor_is_refused(tmp_path):
    # Rotation [0, 0, 0] (the case) with a translation that puts the camera 2 m under the floor.
    root = _with_camera(tmp_path, _camera("cam_02", [0.0, 0.0, 0.0], [0.0, 0.0, 2.0]))
    with pytest.raises(CalibrationError, match=r"camera cam_02 is at \(0\.00, 0\.00, -2\.00\) m, 2\.00 m below the "
                                               r"floor .*rotation or translation is wrong"):  # fmt: skip
        open_sequence(root)


def test_a_camera_that_sees_no_floor_is_refused(tmp_path):
    # Rotation [0, 0, 0]: the optical axis is world +z, straight up, from 2 m above the floor.
    root = _with_camera(tmp_path, _camera("cam_02", [0.0, 0.0, 0.0], [0.0, 0.0, -2.0]))
    with pytest.raises(CalibrationError, match=r"camera cam_02 .*\+90 degrees from the horizon\) sees no floor"):
        open_sequence(root)


def test_suspicious_cameras_are_warned():
    cams = _rig()
    with pytest.warns(SequenceWarning, match=r"camera high is 20\.00 m above the floor"):
        check_rig([_look_at("high", (8.0, 0.0, 20.0)), *cams[1:]], "c.toml")
    with pytest.warns(SequenceWarning, match=r"camera up's optical axis points 27 degrees above the horizon"):
        check_rig([_look_at("up", (3.0, 0.0, 0.5), (0.0, 0.0, 2.0), fx=20.0), *cams[1:]], "c.toml")
    # A focal length for another sensor: a 171-degree field of view.
    with pytest.warns(SequenceWarning, match=r"horizontal field of view of 171\.1 degrees"):
        check_intrinsics(_look_at("wide", (3.0, 0.0, 2.0), fx=2.5), "c.toml")
    c = cams[0]
    off = PinholeCamera("off", (WIDTH, HEIGHT), [[60, 0, 5.0], [0, 60, 23.5], [0, 0, 1]], np.zeros(5), c.R, c.t)
    with pytest.warns(SequenceWarning, match="principal point .* 41 % of the image away from the centre"):
        check_intrinsics(off, "c.toml")
    # A camera that looks at the floor far from where the others look.
    with pytest.warns(SequenceWarning, match="camera away sees none of the floor that another camera sees"):
        check_rig([_look_at("away", (0.0, 80.0, 10.0), (0.0, 80.5, 0.0)), *cams[1:]], "c.toml")
    # Millimetres for metres: refused, with the likely reason.
    with pytest.raises(
        CalibrationError, match=r"sees no floor within 50 m .*2000 m above the floor: is its translation"
    ):
        check_rig([_look_at("mm", (3000.0, 0.0, 2000.0)), *cams[1:]], "c.toml")


def test_the_up_axis_of_sequence_toml_is_used():
    with pytest.raises(CalibrationError, match=r"below the floor \(up axis -Z, floor at 0 m\)"):
        check_rig(_rig(), "c.toml", up_axis="-Z")
    with pytest.raises(CalibrationError, match=r"on the floor|below the floor"):
        check_rig(_rig(), "c.toml", floor_height=2.5)
