"""Upright views (mvpose.cameras.upright_view): geometry against OpenCV's projection and closed forms."""

import cv2
import numpy as np
import pytest

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.cameras.upright_view import transfer_pixels, upright_rotation, upright_view
from mvpose.errors import CalibrationError

_UP = np.array([0.0, 0.0, 0.4])


def _rolled_camera():
    """A portrait camera 3 m from the subject, pitched down 20° and rolled 25°, with lens distortion."""
    centre = np.array([3.0, -1.0, 1.9])
    look = np.array([-1.0, 0.0, 1.1]) - centre
    z = look / np.linalg.norm(look)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R0 = np.stack([x, y, z])
    roll = np.radians(25.0)
    Rz = np.array([[np.cos(roll), -np.sin(roll), 0.0], [np.sin(roll), np.cos(roll), 0.0], [0.0, 0.0, 1.0]])
    R = Rz @ R0
    K = np.array([[1680.0, 0.0, 513.0], [0.0, 1681.0, 955.0], [0.0, 0.0, 1.0]])
    return PinholeCamera("cam", (1088, 1920), K, [-0.05, 0.02, 0.001, -0.0005, 0.0], R, -R @ centre)


def test_rotation_is_proper_with_a_horizontal_x_axis():
    R = upright_rotation([0.0, 0.0, 2.0], [3.0, 1.0, 1.0])
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert R[0, 2] == pytest.approx(0.0, abs=1e-12)  # image x is horizontal
    assert R[1, 2] < 0.0  # image y points down
    np.testing.assert_allclose(R[2], np.array([3.0, 1.0, -1.0]) / np.sqrt(11.0))


def test_target_on_the_axis_at_library_scale_and_world_vertical_upright():
    cam = _rolled_camera()
    target = np.array([-1.0, 0.0, 1.1])
    view = upright_view(cam, target, 60.0, (-50, -80, 50, 80))
    assert view.size == (100, 160)
    np.testing.assert_allclose(view.project(target[None])[0], [50.0, 80.0], atol=1e-9)
    # A vertical segment through the target projects onto the image's vertical through the principal point.
    up = view.project(np.array([target + _UP, target - _UP]))
    np.testing.assert_allclose(up[:, 0], 50.0, atol=1e-9)
    assert up[0, 1] < up[1, 1]
    # 60 px per metre across the optical axis at the target's distance.
    side = np.cross(view.R[2], [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    d = view.project((target + 0.5 * side)[None])[0] - view.project((target - 0.5 * side)[None])[0]
    assert np.linalg.norm(d) == pytest.approx(60.0, rel=1e-3)
    # ... while the real camera sees that vertical tilted by its roll.
    real = cam.project(np.array([target + _UP, target - _UP]))
    tilt = np.degrees(np.arctan2(real[0, 0] - real[1, 0], real[1, 1] - real[0, 1]))
    assert abs(tilt) > 15.0


def test_transfer_follows_the_rays_against_opencv():
    cam = _rolled_camera()
    target = np.array([-1.0, 0.0, 1.1])
    view = upright_view(cam, target, 60.0, (-50, -80, 50, 80))
    rng = np.random.default_rng(1)
    points = target + rng.uniform(-0.5, 0.5, (40, 3))
    in_view = view.project(points)
    rvec, _ = cv2.Rodrigues(cam.R)
    expected, _ = cv2.projectPoints(points, rvec, cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(transfer_pixels(view, cam, in_view), expected.reshape(-1, 2), atol=1e-6)
    np.testing.assert_allclose(transfer_pixels(cam, view, expected.reshape(-1, 2)), in_view, atol=1e-6)


def test_refuses_a_target_straight_below_or_another_centre():
    cam = _rolled_camera()
    with pytest.raises(CalibrationError, match="straight above or below"):
        upright_view(cam, cam.centre - [0.0, 0.0, 1.0], 60.0)
    other = upright_view(_rolled_camera(), [0.0, 0.0, 1.0], 60.0)
    moved = PinholeCamera("b", other.size, other.K, other.dist, other.R, other.t + 0.1)
    with pytest.raises(ValueError, match="do not share their centre"):
        transfer_pixels(other, moved, np.zeros((1, 2)))
