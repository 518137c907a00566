"""Projection kernels against OpenCV, finite differences and closed forms."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.testing import assert_allclose

from mvpose.cameras import _projection_kernels as k
from mvpose.cameras.pinhole import PinholeCamera
from tests.cameras.camera_factory import random_camera, random_points


def _cv2_project(cam, points):
    uv, jac = cv2.projectPoints(points, cam.rvec, cam.t, cam.K, cam.dist)
    return uv.reshape(-1, 2), jac


def _args(cam):
    return cam.R, cam.t, cam.fx, cam.fy, cam.cx, cam.cy, cam.dist


def test_project_points_matches_cv2_project_points(rng):
    for _ in range(60):
        cam = random_camera(rng)
        pts = random_points(rng, 50)
        uv = k.project_points(pts, *_args(cam))
        expected, _ = _cv2_project(cam, pts)
        assert_allclose(uv, expected, rtol=0, atol=1e-6)


def test_project_point_single_equals_batch(rng):
    cam = random_camera(rng)
    pts = random_points(rng, 10)
    uv = k.project_points(pts, *_args(cam))
    for p, expected in zip(pts, uv, strict=True):
        assert k.project_point(p, *_args(cam)) == tuple(expected)


def test_zero_distortion_is_plain_pinhole(rng):
    cam = random_camera(rng, distortion=0.0)
    pts = random_points(rng, 20)
    pc = pts @ cam.R.T + cam.t
    expected = (pc @ cam.K.T)[:, :2] / pc[:, 2:]
    assert_allclose(k.project_points(pts, *_args(cam)), expected, rtol=1e-13)


def test_zero_depth_gives_nan(rng):
    cam = random_camera(rng)
    cam = PinholeCamera("c", cam.size, cam.K, cam.dist, np.eye(3), np.zeros(3))
    on_plane = np.array([1.0, 2.0, 0.0])  # camera z = 0
    J = np.zeros((2, 3))
    assert np.all(np.isnan(k.project_point(on_plane, *_args(cam))))
    assert np.all(np.isnan(k.project_point_jacobian(on_plane, *_args(cam), J)))
    assert np.all(np.isnan(J))


def test_jacobian_matches_central_differences(rng):
    h = 1e-6
    for _ in range(20):
        cam = random_camera(rng)
        pts = random_points(rng, 20)
        uv, J = k.project_points_jacobian(pts, *_args(cam))
        assert_allclose(uv, k.project_points(pts, *_args(cam)), rtol=0, atol=1e-12)
        numeric = np.empty_like(J)
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            numeric[:, :, j] = (k.project_points(pts + e, *_args(cam)) - k.project_points(pts - e, *_args(cam))) / (
                2 * h
            )
        scale = np.abs(J).max(axis=(1, 2), keepdims=True)
        assert np.all(np.abs(J - numeric) <= 1e-6 * scale)


def test_jacobian_matches_cv2_translation_jacobian(rng):
    # d(u,v)/dX_world = d(u,v)/dt . R, and cv2 gives d(u,v)/dt (columns 3:6).
    for _ in range(10):
        cam = random_camera(rng)
        pts = random_points(rng, 15)
        _, J = k.project_points_jacobian(pts, *_args(cam))
        _, jac = _cv2_project(cam, pts)
        dt = jac[:, 3:6].reshape(-1, 2, 3)
        assert_allclose(J, dt @ cam.R, rtol=1e-6, atol=1e-8)


def test_undistort_matches_cv2_undistort_points(rng):
    gap = 0.0
    for _ in range(20):
        cam = random_camera(rng)
        px = k.project_points(random_points(rng, 40), *_args(cam))
        ours5 = k.undistort_pixels(px, cam.fx, cam.fy, cam.cx, cam.cy, cam.dist, 5)
        theirs5 = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.dist).reshape(-1, 2)
        assert_allclose(ours5, theirs5, rtol=0, atol=1e-12)
        ours20 = k.undistort_pixels(px, cam.fx, cam.fy, cam.cx, cam.cy, cam.dist, 20)
        crit = (cv2.TERM_CRITERIA_COUNT, 20, 0.0)
        theirs20 = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.dist, None, None, None, crit).reshape(-1, 2)
        assert_allclose(ours20, theirs20, rtol=0, atol=1e-12)
        gap = max(gap, np.abs(ours5 - ours20).max())
    assert gap > 1e-11  # the two iteration counts are told apart at this tolerance


def test_undistort_stops_early_only_at_an_exact_fixed_point(rng):
    # The kernel leaves its loop once an iteration returns its input; the full iteration count in plain
    # Python must give the same values bit for bit, near the centre, at the borders and far outside.
    def reference(xd, yd, dist, iterations):
        k1, k2, p1, p2, k3 = dist
        x, y = xd, yd
        for _ in range(iterations):
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            if radial == 0.0:
                return np.nan, np.nan
            x = (xd - dx) / radial
            y = (yd - dy) / radial
        return x, y

    dist = np.array([-0.25, 0.08, 1e-3, -1.5e-3, -0.02])
    for scale in (0.05, 0.6, 3.0):
        for xd, yd in rng.uniform(-scale, scale, (300, 2)):
            for iterations in (1, 5, 20):
                got = k.undistort_normalized(xd, yd, dist, iterations)
                want = reference(xd, yd, dist, iterations)
                np.testing.assert_array_equal(got, want)


def test_undistort_distort_round_trip(rng):
    dist = np.array([-0.25, 0.08, 1e-3, -1.5e-3, -0.02])
    xy = rng.uniform(-0.5, 0.5, (200, 2))
    for x, y in xy:
        xd, yd = k.distort_normalized(x, y, dist)
        xu, yu = k.undistort_normalized(xd, yd, dist, 50)
        assert abs(xu - x) < 1e-12 and abs(yu - y) < 1e-12
        # and the other way: undistort then distort
        xu, yu = k.undistort_normalized(x, y, dist, 50)
        assert_allclose(k.distort_normalized(xu, yu, dist), (x, y), rtol=0, atol=1e-12)


def test_project_orthographic_matches_numpy(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.linalg.det(q))
    pts = rng.normal(size=(30, 3))
    out = k.project_orthographic(pts, R, 123.5, 40.0, -7.0)
    assert_allclose(out, 123.5 * (pts @ R.T)[:, :2] + [40.0, -7.0], rtol=1e-14, atol=1e-12)


def test_kernels_do_not_compile_at_import():
    import subprocess
    import sys

    code = (
        "import mvpose.cameras.triangulation, mvpose.cameras.orthographic\n"
        "from mvpose.cameras import _projection_kernels as k, _triangulation_kernels as t\n"
        "ds = [k.project_point, k.project_points, k.project_point_jacobian, k.undistort_pixels,\n"
        "      k.project_orthographic, t.triangulate_kernel]\n"
        "print(sum(len(getattr(d, 'signatures', [])) for d in ds))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "0"
