"""OrthographicCamera against direct numpy formulas and geometric facts."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mvpose.cameras.orthographic import OrthographicCamera
from mvpose.errors import CalibrationError


def _rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_project_and_depth_match_numpy(rng):
    R = _rotation(rng)
    cam = OrthographicCamera(R, 250.0, (60.0, 70.5), (128, 160))
    pts = rng.normal(size=(5, 4, 3))
    assert_allclose(cam.project(pts), 250.0 * (pts @ R.T)[..., :2] + [60.0, 70.5], atol=1e-10)
    assert_allclose(cam.depth(pts), (pts @ R.T)[..., 2], atol=1e-14)
    assert cam == OrthographicCamera(R, 250.0, (60.0, 70.5), (128, 160))
    assert hash(cam) == hash(OrthographicCamera(R, 250.0, (60.0, 70.5), (128, 160)))


def test_looking_at_axes():
    cam = OrthographicCamera.looking_at([0, 1, 0], [0, 0, 1], 100.0, (201, 101))
    assert_allclose(cam.R, [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)
    assert cam.centre == (100.0, 50.0)
    # world +X goes right, world +Z goes up in the image (smaller v)
    uv = cam.project(np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1]], dtype=float))
    assert_allclose(uv, [[100, 50], [200, 50], [100, -50]], atol=1e-12)


@pytest.mark.parametrize("az", [0.0, 0.7, -2.5, np.pi])
@pytest.mark.parametrize("el", [0.0, 0.3, -0.2])
def test_for_azimuth_looks_at_origin(az, el):
    cam = OrthographicCamera.for_azimuth(az, el, 50.0, (64, 96))
    position = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    assert_allclose(cam.view_direction, -position, atol=1e-15)
    assert_allclose(cam.project(np.zeros(3)), [31.5, 47.5], atol=1e-12)
    assert_allclose(cam.depth(position), -1.0, atol=1e-15)
    assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(cam.R) > 0
    # image x axis is horizontal; world up projects upwards
    assert abs(cam.R[0, 2]) < 1e-15
    assert cam.project(np.array([0.0, 0.0, 1.0]))[1] < 47.5


def test_errors():
    with pytest.raises(CalibrationError, match="parallel"):
        OrthographicCamera.looking_at([0, 0, -1], [0, 0, 1], 1.0, (10, 10))
    with pytest.raises(CalibrationError, match="non-zero"):
        OrthographicCamera.looking_at([0, 0, 0], [0, 0, 1], 1.0, (10, 10))
    with pytest.raises(CalibrationError, match="elevation"):
        OrthographicCamera.for_azimuth(0.0, np.pi / 2, 1.0, (10, 10))
    with pytest.raises(CalibrationError, match="scale"):
        OrthographicCamera(np.eye(3), -1.0, (0, 0), (10, 10))
    with pytest.raises(CalibrationError, match="orthonormal"):
        OrthographicCamera(2 * np.eye(3), 1.0, (0, 0), (10, 10))
    with pytest.raises(CalibrationError, match="size"):
        OrthographicCamera(np.eye(3), 1.0, (0, 0), (10.5, 10))
