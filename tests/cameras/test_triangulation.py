"""Triangulation: synthetic rigs, noise, outliers, degenerate input, scipy reference."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import least_squares

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.cameras.triangulation import (
    ray_closest_points,
    triangulate_point,
    triangulate_points,
)
from tests.cameras.camera_factory import random_points, random_rig


def _observe(rig, pts):
    return np.stack([cam.project(pts) for cam in rig], axis=1)  # (N, C, 2)


@pytest.mark.parametrize("n_cams", [3, 4])
def test_noisy_pixels_within_a_centimetre(rng, n_cams):
    rig = random_rig(rng, n_cams)
    pts = random_points(rng, 300)
    px = _observe(rig, pts) + rng.normal(0.0, 0.5, (300, n_cams, 2))
    res = triangulate_points(rig, px)
    assert np.all(res.ok) and np.all(res.consistent) and np.all(res.n_views == n_cams)
    err = np.linalg.norm(res.points - pts, axis=1)
    assert err.max() < 0.01
    assert np.all(res.mean_errors < 2.0)


def test_noise_free_is_exact(rng, rig):
    pts = random_points(rng, 50)
    res = triangulate_points(rig, _observe(rig, pts))
    assert_allclose(res.points, pts, atol=1e-9)
    assert np.nanmax(res.reprojection_errors) < 1e-6


def test_matches_scipy_least_squares_with_cv2(rng, rig):
    pts = random_points(rng, 5)
    px = _observe(rig, pts) + rng.normal(0.0, 2.0, (5, len(rig), 2))
    res = triangulate_points(rig, px)

    def residual(X, obs):
        return np.concatenate(
            [cv2.projectPoints(X[None], c.rvec, c.t, c.K, c.dist)[0].ravel() - o for c, o in zip(rig, obs, strict=True)]
        )

    for i in range(5):
        ref = least_squares(residual, pts[i] + 0.05, args=(px[i],), xtol=1e-14, ftol=1e-14)
        assert_allclose(res.points[i], ref.x, atol=1e-7)
        expected = np.linalg.norm(ref.fun.reshape(-1, 2), axis=1)
        assert_allclose(res.reprojection_errors[i], expected, atol=1e-5)


def test_gross_outlier_is_inconsistent(rng, rig):
    X = random_points(rng, 1)[0]
    px = _observe(rig, X[None])[0] + rng.normal(0, 0.5, (len(rig), 2))
    good = triangulate_point(rig, px)
    assert good.ok and good.consistent
    px[2] += [60.0, -45.0]
    bad = triangulate_point(rig, px)
    assert bad.ok and not bad.consistent
    assert np.nanmax(bad.reprojection_errors) > 10.0
    # leaving the outlier view out restores consistency
    fixed = triangulate_point(rig, px, np.array([True, True, False, True]))
    assert fixed.ok and fixed.consistent and fixed.n_views == 3
    assert np.isnan(fixed.reprojection_errors[2])
    assert np.linalg.norm(fixed.point - X) < 0.01
    # a looser threshold accepts it
    assert triangulate_point(rig, px, threshold_px=1e4).consistent


def test_too_few_views_is_not_ok(rng, rig):
    X = random_points(rng, 1)[0]
    px = _observe(rig, X[None])[0]
    for valid in ([True, False, False, False], [False] * 4):
        res = triangulate_point(rig, px, np.array(valid))
        assert not res.ok and not res.consistent
        assert res.n_views == sum(valid)
        assert np.all(np.isnan(res.point)) and np.isnan(res.mean_error)
    px[1:] = np.nan  # missing observations count as invalid
    res = triangulate_point(rig, px)
    assert not res.ok and res.n_views == 1


def test_same_centre_is_singular(rng, rig):
    a = rig[0]
    b = PinholeCamera("twin", a.size, a.K, a.dist, a.R, a.t)
    X = random_points(rng, 1)[0]
    px = np.stack([a.project(X), b.project(X)])
    res = triangulate_point([a, b], px)
    assert not res.ok and res.n_views == 2 and np.all(np.isnan(res.point))


def test_point_behind_cameras_is_inconsistent(rig):
    # cameras look at (0,0,1) from 3-6 m; mirror a point through camera 0 and 1's
    # common region: a point far behind every camera projects (mirrored) somewhere
    behind = np.array([0.0, 0.0, 1.0]) + 3.0 * (rig[0].centre - [0, 0, 1.0])
    two = rig[:2]
    px = np.stack([c.project(behind) for c in two])
    assert rig[0].depth(behind) < 0
    res = triangulate_point(two, px)
    assert res.ok and not res.consistent


def test_point_and_batch_agree(rng, rig):
    pts = random_points(rng, 4)
    px = _observe(rig, pts) + rng.normal(0, 1.0, (4, len(rig), 2))
    batch = triangulate_points(rig, px)
    assert len(batch) == 4
    for i in range(4):
        one = triangulate_point(rig, px[i])
        assert np.array_equal(one.point, batch.points[i])
        assert one.mean_error == batch.mean_errors[i]


def test_input_errors(rig):
    with pytest.raises(ValueError, match="shape"):
        triangulate_points(rig, np.zeros((3, 2, 2)))
    with pytest.raises(ValueError, match="valid"):
        triangulate_points(rig, np.zeros((3, 4, 2)), np.ones((3, 4), dtype=int))
    with pytest.raises(ValueError, match="PinholeCamera"):
        triangulate_points([], np.zeros((3, 0, 2)))


def test_ray_closest_points(rng):
    oa = rng.normal(size=(20, 3))
    da = rng.normal(size=(20, 3))
    ob = rng.normal(size=(20, 3))
    db = rng.normal(size=(20, 3))
    pa, pb, dist = ray_closest_points(oa, da, ob, db)
    # brute force: the connecting segment is perpendicular to both lines
    seg = pa - pb
    assert_allclose(np.sum(seg * da, axis=1), 0, atol=1e-10)
    assert_allclose(np.sum(seg * db, axis=1), 0, atol=1e-10)
    assert_allclose(np.linalg.norm(np.cross(pa - oa, da), axis=1), 0, atol=1e-10)
    assert_allclose(dist, np.linalg.norm(seg, axis=1))
    par = ray_closest_points(oa[0], da[0], ob[0], 2 * da[0])
    assert np.isnan(par[2])


def test_solve3_matches_numpy(rng):
    from mvpose.cameras._triangulation_kernels import _solve3

    out = np.empty(3)
    for _ in range(50):
        A = rng.normal(size=(5, 3)) * rng.uniform(0.01, 1e3, 3)
        H = A.T @ A
        g = rng.normal(size=3)
        assert _solve3(H, g, out)
        assert_allclose(out, np.linalg.solve(H, g), rtol=1e-8)
    assert not _solve3(np.ones((3, 3)), g, out)
    assert not _solve3(np.zeros((3, 3)), g, out)


def test_smallest_singular_vector_matches_numpy_svd(rng):
    """The allocation-free Jacobi SVD of the DLT gives LAPACK's null vector (up to sign) and singular values."""
    from mvpose.cameras._triangulation_kernels import smallest_singular_vector

    V = np.empty((4, 4))
    out = np.empty(4)
    for m in (4, 6, 8, 12):
        for trial in range(50):
            A = rng.normal(size=(m, 4)) * rng.uniform(0.1, 10.0, size=4)
            if trial % 5 == 0:  # nearly rank 3, as a noise-free triangulation
                A[:, 3] = A[:, :3] @ rng.normal(size=3) + 1e-9 * rng.normal(size=m)
            _, s, vt = np.linalg.svd(A)
            work = np.vstack([A, np.full((3, 4), np.nan)])  # rows past m are not read
            s_max, s_mid, s_min = smallest_singular_vector(work, m, V, out)
            np.testing.assert_allclose([s_max, s_mid, s_min], [s[0], s[2], s[3]], rtol=1e-10, atol=1e-12 * s[0])
            assert abs(abs(out @ vt[3]) - 1.0) < 1e-9
            np.testing.assert_allclose(np.linalg.norm(A @ out), s[3], rtol=1e-6, atol=1e-12 * s[0])
