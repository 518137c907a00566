import cv2
import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.errors import CalibrationError
from mvpose.estimate.camera_relative import (
    camera_azimuth,
    camera_relative_pose,
    camera_relative_psi_t,
    image_scale,
    library_scale_factor,
    root_pixel,
    world_pose_from_relative,
)
from mvpose.library.exemplars import ExemplarRenderer
from mvpose.library.library_config import ExemplarConfig
from mvpose.render.body_mesh import BodyMesh
from mvpose.train.matching_likelihoods import library_scale_view, look_at_camera


def _random_poses(rng, n):
    p = np.zeros((n, 13))
    p[:, 0] = np.radians(rng.uniform(80, 95, n))
    p[:, 1] = np.radians(rng.uniform(85, 95, n))
    p[:, 2] = rng.uniform(-np.pi, np.pi, n)
    p[:, 5:9] = np.radians(rng.uniform([-40, 20, -60, 0], [130, 140, 90, 130], (n, 4)))
    p[:, 9:13] = np.radians(rng.uniform([-40, 20, -60, 0], [130, 140, 90, 130], (n, 4)))
    return p


def test_round_trip_and_azimuth():
    rng = np.random.default_rng(0)
    poses = _random_poses(rng, 20)
    roots = np.c_[rng.uniform(-2, 2, (20, 2)), np.full(20, 1.2)]
    cam = look_at_camera("c", [4.0, -3.0, 2.5], [0.0, 0.0, 1.2])
    rel = camera_relative_pose(poses, roots, cam)
    same = [0, 1, *range(3, 13)]
    np.testing.assert_array_equal(rel[:, same], poses[:, same])
    back = world_pose_from_relative(rel, roots, cam)
    d = (back[:, 2] - poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    # closed form: the camera centre direction in the ground plane
    c = cam.centre
    expect = np.arctan2(c[1] - roots[:, 1], c[0] - roots[:, 0])
    np.testing.assert_allclose(camera_azimuth(cam, roots), expect, atol=1e-12)
    # a camera on +x of the root sees the world pose unchanged; on +y it sees psi_t - 90 deg
    on_x = look_at_camera("x", [5.0, 0.0, 2.0], [0.0, 0.0, 1.2])
    on_y = look_at_camera("y", [0.0, 5.0, 2.0], [0.0, 0.0, 1.2])
    p = poses[:1].copy()
    p[0, 2] = 0.3
    assert camera_relative_pose(p, [0, 0, 1.2], on_x)[0, 2] == pytest.approx(0.3)
    assert camera_relative_pose(p, [0, 0, 1.2], on_y)[0, 2] == pytest.approx(0.3 - np.pi / 2)
    # one root for every pose: the ψt column alone, bit for bit
    root = roots[3]
    np.testing.assert_array_equal(
        camera_relative_psi_t(poses[:, 2], root, cam), camera_relative_pose(poses, root, cam)[:, 2]
    )


def test_scale_and_root_pixel_against_opencv():
    cam = look_at_camera("c", [6.0, 1.0, 2.8], [0.0, 0.0, 1.2], focal_px=900.0)
    roots = np.array([[0.0, 0.0, 1.2], [0.5, -0.4, 1.1]])
    px, _ = cv2.projectPoints(roots, cam.rvec, cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(root_pixel(cam, roots), px.reshape(-1, 2), atol=1e-9)
    depth = (roots - cam.centre) @ cam.R[2]
    np.testing.assert_allclose(image_scale(cam, roots), 900.0 / depth)
    np.testing.assert_allclose(library_scale_factor(cam, roots, 60.0), 60.0 * depth / 900.0)
    with pytest.raises(CalibrationError, match="above or below"):
        camera_azimuth(look_at_camera("t", [0.0, 0.01, 5.0], [0, 0, 0]), [[0.0, 0.01, 1.0]])
    with pytest.raises(ValueError, match=r"\(N, 13\)"):
        camera_relative_pose(np.zeros((2, 12)), roots, cam)


def test_relative_exemplar_matches_perspective_silhouette():
    """Orthographic exemplar of the relative pose vs the rescaled perspective silhouette (distant camera)."""
    rng = np.random.default_rng(3)
    model = load_body_model()
    ex_cfg = ExemplarConfig(scale_px_per_m=60.0, width_px=96, height_px=96, elevation_deg=15.0)
    renderer = ExemplarRenderer(model, ex_cfg)
    mesh = BodyMesh.from_model(model, 8, 12)
    poses = _random_poses(rng, 4)
    for i, pose in enumerate(poses):
        root = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), 1.2])
        az, el = rng.uniform(-np.pi, np.pi), np.radians(15.0)
        centre = root + 25.0 * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        cam = look_at_camera(f"far{i}", centre, root, size=(1280, 960), focal_px=2500.0)
        _, root_xy, persp = library_scale_view(mesh, model, pose, root, cam, 60.0, 60)
        ortho = renderer.masks(camera_relative_pose(pose, root, cam))[0]
        # cut the 96 x 96 window that puts the root nearest to the exemplar's (47.5, 47.5)
        ox, oy = np.round(root_xy - 47.5).astype(int)
        assert np.all(np.abs(root_xy - [ox, oy] - 47.5) <= 0.5 + 1e-9)
        a, b = persp[oy : oy + 96, ox : ox + 96] > 0, ortho > 0
        iou = (a & b).sum() / (a | b).sum()
        assert iou > 0.8, (i, iou)
