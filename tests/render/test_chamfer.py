import cv2
import numpy as np
import pytest
from scipy import ndimage

from mvpose.body.kinematics import forward_kinematics
from mvpose.render.chamfer import (
    average_chamfer,
    average_chamfer_and_gradient,
    chamfer_lookup,
    chamfer_lookup_with_gradient,
)
from mvpose.render.edges import distance_transform, silhouette_edges
from mvpose.render.rasterize import render_silhouette
from mvpose.render.rim_vertices import RimVertices
from tests.render import naive_chamfer
from tests.render.conftest import POSES_DEG, ROOT


def _smooth_dt(rng, h=60, w=80) -> np.ndarray:
    return (ndimage.gaussian_filter(rng.standard_normal((h, w)), 3.0) * 40 + 10).astype(np.float32)


def _off_grid_points(rng, m, w, h, margin=0.0):
    pts = rng.uniform([margin, margin], [w - 1 - margin, h - 1 - margin], size=(m, 2))
    frac = pts - np.floor(pts)
    keep = ((frac > 1e-3) & (frac < 1 - 1e-3)).all(axis=1)
    return pts[keep]


def test_lookup_is_bilinear_interpolation():
    rng = np.random.default_rng(21)
    dt = _smooth_dt(rng)
    pts = rng.uniform([0, 0], [79, 59], size=(500, 2))
    pts[:5] = [[0, 0], [79, 59], [79, 10.5], [3.25, 59], [12, 7]]  # corners, last row/column
    np.testing.assert_allclose(chamfer_lookup(dt, pts), naive_chamfer.lookup(dt, pts), atol=1e-9)
    # float64 images give the same
    np.testing.assert_allclose(chamfer_lookup(dt.astype(np.float64), pts), chamfer_lookup(dt, pts))


def test_lookup_gradient_matches_finite_differences():
    rng = np.random.default_rng(22)
    dt = _smooth_dt(rng)
    pts = _off_grid_points(rng, 300, 80, 60)
    _, grad = chamfer_lookup_with_gradient(dt, pts)
    h = 1e-5
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        fd = (chamfer_lookup(dt, pts + e) - chamfer_lookup(dt, pts - e)) / (2 * h)
        np.testing.assert_allclose(grad[:, k], fd, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(grad, naive_chamfer.lookup_gradient(dt, pts), atol=1e-9)


def test_lookup_outside_the_image():
    rng = np.random.default_rng(23)
    dt = _smooth_dt(rng)
    h, w = dt.shape
    pts = np.array([[-3.0, 10.5], [w + 2.0, 20.25], [30.5, -4.0], [-3.0, -4.0], [w + 1.0, h + 2.0]])
    clamped = np.clip(pts, 0, [w - 1, h - 1])
    extra = np.linalg.norm(pts - clamped, axis=1)
    values, grad = chamfer_lookup_with_gradient(dt, pts)
    np.testing.assert_allclose(values, naive_chamfer.lookup(dt, clamped) + extra, atol=1e-9)
    # gradient: the distance term along the clamped axis; fd along both axes
    eps = 1e-6
    for k in range(2):
        e = np.zeros(2)
        e[k] = eps
        fd = (chamfer_lookup(dt, pts + e) - chamfer_lookup(dt, pts - e)) / (2 * eps)
        np.testing.assert_allclose(grad[:, k], fd, rtol=1e-5, atol=1e-5)
    v, g = chamfer_lookup_with_gradient(dt, pts, outside_penalty=25.0)
    assert (v == 25.0).all() and (g == 0).all()
    with pytest.raises(ValueError, match="outside_penalty"):
        chamfer_lookup(dt, pts, outside_penalty=-1.0)


@pytest.fixture(scope="module")
def views(mesh, fk, sampler, pinhole, pinhole_distorted, ortho):
    """3 views: rims of pose 1, smooth DTs of the blurred edges of pose 2 (a different pose)."""
    cams = [pinhole, pinhole_distorted, ortho]
    rims, dts = [], []
    for cam in cams:
        r = render_silhouette(mesh, fk.part_transforms[2], cam)
        dt = distance_transform(silhouette_edges(r.mask))
        dts.append(cv2.GaussianBlur(dt, (0, 0), 2.0))
        rims.append(sampler.rim(fk.part_transforms[1], cam))
    return rims, dts, cams


def test_average_chamfer_matches_direct_computation(views, fk):
    rims, dts, cams = views
    # (the ortho exemplar image is small: clip the rims to the image for this comparison)
    inside = [_in_image(r, c) for r, c in zip(rims, cams, strict=True)]
    expected = np.mean(
        [
            naive_chamfer.lookup(dt, cam.project(rim.world)).mean()
            for rim, dt, cam in zip(inside, dts, cams, strict=True)
        ]
    )
    assert average_chamfer(inside, dts, cams) == pytest.approx(expected, rel=1e-12)
    # carried by the pose they were found at: the same value
    assert average_chamfer(inside, dts, cams, fk.part_transforms[1]) == pytest.approx(expected, rel=1e-12)
    assert average_chamfer(rims, dts, cams) > 0


def test_gradient_matches_per_vertex_eq12(model, fk, views):
    rims, dts, cams = views
    D, _ = average_chamfer_and_gradient(model, fk, rims, dts, cams, pose_index=1)
    clipped = [_in_image(r, c) for r, c in zip(rims, cams, strict=True)]
    D_ref, grad_ref = naive_chamfer.chamfer_and_gradient(model, fk, clipped, dts, cams, index=1)
    D_c, grad_c = average_chamfer_and_gradient(model, fk, clipped, dts, cams, pose_index=1)
    assert D_c == pytest.approx(D_ref, rel=1e-12)
    np.testing.assert_allclose(grad_c, grad_ref, rtol=1e-9, atol=1e-12 * np.abs(grad_ref).max())
    assert D == pytest.approx(average_chamfer(rims, dts, cams), rel=1e-12)


def _in_image(rim, cam):
    uv = cam.project(rim.world)
    w, h = cam.size
    m = (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] <= h - 1)
    return RimVertices(rim.part[m], rim.local[m], rim.world[m])


def test_gradient_matches_central_finite_differences(model, fk, views):
    rims, dts, cams = views
    pose = np.radians(POSES_DEG[1])
    root = ROOT.copy()
    D, grad = average_chamfer_and_gradient(model, fk, rims, dts, cams, pose_index=1)
    assert grad.shape == (16,) and np.abs(grad).max() > 0.1

    def D_at(q):
        f = forward_kinematics(model, q[:13], q[13:])
        return average_chamfer(rims, dts, cams, f.part_transforms[0])

    q0 = np.r_[pose, root]
    assert D_at(q0) == pytest.approx(D, rel=1e-12)
    h = 1e-6
    fd = np.empty(16)
    for j in range(16):
        e = np.zeros(16)
        e[j] = h
        fd[j] = (D_at(q0 + e) - D_at(q0 - e)) / (2 * h)
    scale = np.abs(grad).max()
    rel = np.abs(grad - fd) / np.maximum(np.abs(fd), 1e-2 * scale)
    assert rel.max() < 1e-4, (rel.max(), grad, fd)


def test_chamfer_edge_cases(model, fk, views, pinhole):
    rims, dts, cams = views
    empty = RimVertices(np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)))
    D, g = average_chamfer_and_gradient(model, fk, [empty], [dts[0]], [pinhole])
    assert D == np.inf and (g == 0).all()
    assert average_chamfer([empty], [dts[0]], [pinhole]) == np.inf
    # an empty view is left out of the mean
    D2 = average_chamfer([rims[0], empty], [dts[0], dts[0]], [pinhole, pinhole])
    assert D2 == pytest.approx(average_chamfer(rims[:1], dts[:1], cams[:1]))
    with pytest.raises(ValueError, match="one rim set"):
        average_chamfer(rims, dts[:2], cams)
    with pytest.raises(ValueError, match="image size"):
        average_chamfer(rims, dts[::-1], cams)
