"""PinholeCamera: geometry, conversions and input validation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.cameras.rotation import rodrigues_to_matrix
from mvpose.errors import CalibrationError
from tests.cameras.camera_factory import random_camera, random_points


def test_centre_is_minus_rt_t(camera):
    c = camera.centre
    assert_allclose(camera.R @ c + camera.t, 0.0, atol=1e-12)
    assert_allclose(camera.world_to_camera(c), 0.0, atol=1e-12)


def test_from_rodrigues_matches_cv2(rng):
    rvec = rng.normal(size=3)
    cam = PinholeCamera.from_rodrigues(
        "c",
        (640, 480),
        [[500, 0, 320], [0, 500, 240], [0, 0, 1]],
        [0.1, -0.01, 0, 0],
        rvec,
        [0, 0, 4],
    )
    assert_allclose(cam.R, cv2.Rodrigues(rvec)[0], atol=1e-14)
    assert np.array_equal(cam.rvec, rvec)
    assert cam.dist.shape == (5,) and cam.dist[4] == 0.0
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (500.0, 500.0, 320.0, 240.0)


def test_rvec_from_matrix(camera):
    assert_allclose(rodrigues_to_matrix(camera.rvec), camera.R, atol=1e-14)


def test_project_shapes_and_cv2(camera, rng):
    pts = random_points(rng, 24).reshape(2, 3, 4, 3)
    uv = camera.project(pts)
    assert uv.shape == (2, 3, 4, 2)
    expected = cv2.projectPoints(pts.reshape(-1, 3), camera.rvec, camera.t, camera.K, camera.dist)
    assert_allclose(uv.reshape(-1, 2), expected[0].reshape(-1, 2), atol=1e-6)
    assert camera.project(pts[0, 0, 0]).shape == (2,)


def test_project_with_jacobian(camera, rng):
    pts = random_points(rng, 5)
    uv, J = camera.project_with_jacobian(pts)
    assert J.shape == (5, 2, 3)
    assert_allclose(uv, camera.project(pts), atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        camera.project_with_jacobian(pts[0])


def test_depth_and_world_to_camera(camera, rng):
    pts = random_points(rng, 10)
    pc = (camera.R @ pts.T).T + camera.t
    assert_allclose(camera.world_to_camera(pts), pc, atol=1e-12)
    assert_allclose(camera.depth(pts), pc[:, 2], atol=1e-12)
    assert np.all(camera.depth(pts) > 0)


def test_undistort_pixels_inverts_projection(camera, rng):
    pts = random_points(rng, 50)
    pc = camera.world_to_camera(pts)
    xy = camera.undistort_pixels(camera.project(pts))
    assert_allclose(xy, pc[:, :2] / pc[:, 2:], atol=1e-10)


def test_pixel_rays_project_back(camera, rng):
    px = np.column_stack([rng.uniform(0, camera.width - 1, 30), rng.uniform(0, camera.height - 1, 30)])
    origins, dirs = camera.pixel_rays(px)
    assert_allclose(origins, np.broadcast_to(camera.centre, origins.shape), atol=1e-12)
    assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-14)
    for s in (0.5, 3.0, 10.0):
        pts = origins + s * dirs
        assert np.all(camera.depth(pts) > 0)
        assert_allclose(camera.project(pts), px, atol=1e-6)


def test_in_image(camera):
    w, h = camera.size
    px = np.array([[0, 0], [-0.5, -0.5], [w - 0.51, h - 0.51], [w - 0.5, 0], [0, -0.6], [np.nan, 1]])
    assert camera.in_image(px).tolist() == [True, True, True, False, False, False]


def test_with_image_size_keeps_intrinsics(camera):
    other = camera.with_image_size(100, 50)
    assert other.size == (100, 50)
    assert np.array_equal(other.K, camera.K) and np.array_equal(other.rvec, camera.rvec)


@pytest.mark.parametrize("factor", [0.5, 0.25, 1.0 / 3.0, 2.0])
def test_scaled_matches_resized_pixel_grid(camera, rng, factor):
    pts = random_points(rng, 20)
    small = camera.scaled(factor)
    assert small.size == (round(camera.width * factor), round(camera.height * factor))
    # pixel centres: u_small = factor * (u + 0.5) - 0.5 (cv2.resize convention)
    assert_allclose(small.project(pts), factor * (camera.project(pts) + 0.5) - 0.5, atol=1e-9)
    with pytest.raises(CalibrationError, match="scale factor"):
        camera.scaled(0.0)


def test_arrays_read_only_and_equality(camera, rng):
    with pytest.raises(ValueError):
        camera.K[0, 0] = 1.0
    same = PinholeCamera(camera.name, camera.size, camera.K, camera.dist, camera.R, camera.t)
    assert same == camera and hash(same) == hash(camera)
    assert camera.with_image_size(10, 10) != camera
    assert camera != random_camera(rng, camera.name)
    assert camera != "cam"


def _kwargs(camera):
    return dict(name="cam_x", size=camera.size, K=camera.K, dist=camera.dist, R=camera.R, t=camera.t)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"K": np.eye(2)}, "matrix K must have shape"),
        ({"K": [[500, 1, 3], [0, 500, 2], [0, 0, 1]]}, "skew"),
        ({"K": [[500, 0, 3], [0, 500, 2], [0, 1, 1]]}, r"\[0, 0, 1\]"),
        ({"K": [[-5, 0, 3], [0, 500, 2], [0, 0, 1]]}, "focal"),
        ({"dist": [0.1, 0.2, 0.3]}, "distortions"),
        ({"dist": [0.1, np.nan, 0, 0]}, "NaN"),
        ({"R": np.diag([1.0, 1.0, -1.0])}, "det"),
        ({"R": 1.01 * np.eye(3)}, "orthonormal"),
        ({"t": [0.0, 1.0]}, "translation"),
        ({"t": [0.0, np.inf, 1.0]}, "NaN or inf"),
        ({"size": (640.5, 480)}, "size"),
        ({"size": (0, 480)}, "size"),
        ({"size": "big"}, "size"),
    ],
)
def test_validation_errors_name_camera(camera, change, message):
    kwargs = _kwargs(camera) | change
    with pytest.raises(CalibrationError, match=message) as info:
        PinholeCamera(**kwargs)
    assert "cam_x" in str(info.value)


def test_method_shape_errors(camera):
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        camera.project(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"\(M, 2\)"):
        camera.undistort_pixels(np.zeros((4, 3)))
