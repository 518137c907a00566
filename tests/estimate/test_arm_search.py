"""The arm search (mvpose.estimate.arm_search): its kernels against brute force, its grid, and arms found off the
library's grid from silhouettes of a known pose."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import forward_kinematics
from mvpose.body.kinematics import keypoints as body_keypoints
from mvpose.estimate import _arm_search_kernels as _k
from mvpose.estimate.arm_search import ARM_BOUNDS, ArmSearch, coarse_arm_grid, core_mesh
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.rasterize import render_silhouette
from mvpose.train.matching_likelihoods import look_at_camera

ROOT = np.array([0.0, 0.0, 1.1])


def _pose(left, right) -> np.ndarray:
    """Upright torso facing +x, head straight; arm angles (φs, θs, ψs, θe) in degrees."""
    return np.radians(np.array([90.0, 90.0, 0.0, 0.0, 0.0, *left, *right]))


ARMS_DOWN = _pose((0.0, 5.0, 0.0, 10.0), (0.0, 5.0, 0.0, 10.0))


@pytest.fixture(scope="module")
def scene():
    """Four cameras 3 m around the subject at about the library's 60 px/m, and the body's silhouettes in them."""
    model = load_body_model()
    mesh = BodyMesh.from_model(model, 8, 12)
    cams = [
        look_at_camera(f"c{i}", (3.0 * np.cos(a), 3.0 * np.sin(a), 1.6), ROOT, size=(140, 170), focal_px=180.0)
        for i, a in enumerate(np.radians([20.0, 110.0, 200.0, 290.0]))
    ]
    return model, mesh, cams


def _features(model, mesh, cams, pose):
    t = forward_kinematics(model, pose[None], ROOT[None]).part_transforms[0]
    return [
        SimpleNamespace(mask=render_silhouette(mesh, t, c, mask_only=True).mask.copy(), roi=(0, 0, *c.size), camera=c)
        for c in cams
    ]


def test_point_segment_distance_matches_dense_sampling():
    rng = np.random.default_rng(0)
    for _ in range(200):
        p, a, b = rng.uniform(-10, 10, (3, 2))
        u = np.linspace(0.0, 1.0, 20001)[:, None]
        brute = np.min(np.linalg.norm(a + u * (b - a) - p, axis=1))
        assert _k.point_segment_distance(p[0], p[1], a[0], a[1], b[0], b[1]) == pytest.approx(brute, abs=1e-3)
    # A degenerate segment is a point.
    assert _k.point_segment_distance(3.0, 4.0, 0.0, 0.0, 0.0, 0.0) == pytest.approx(5.0)


def _brute_cost(joints, radii, residual, starts, d_other, dt, sizes, cap, n_samples):
    out = np.zeros(joints.shape[0])
    for n in range(joints.shape[0]):
        for c in range(joints.shape[1]):
            px = residual[starts[c] : starts[c + 1]]
            if len(px):
                d = np.full(len(px), np.inf)
                for s in range(3):
                    a, b = joints[n, c, s], joints[n, c, s + 1]
                    u = np.clip(((px - a) @ (b - a)) / max((b - a) @ (b - a), 1e-300), 0.0, 1.0)
                    d = np.minimum(d, np.linalg.norm(a + u[:, None] * (b - a) - px, axis=1) - radii[n, c, s])
                d = np.minimum(np.maximum(d, 0.0), d_other[starts[c] : starts[c + 1]])
                out[n] += np.mean(np.minimum(d, cap))
            vals = []
            for s in range(3):
                for k in range(n_samples):
                    q = joints[n, c, s] + (k + 0.5) / n_samples * (joints[n, c, s + 1] - joints[n, c, s])
                    ix, iy = int(np.floor(q[0] + 0.5)), int(np.floor(q[1] + 0.5))
                    inside = 0 <= ix < sizes[c, 0] and 0 <= iy < sizes[c, 1]
                    vals.append(min(dt[c, iy, ix], cap) if inside else cap)
            out[n] += np.mean(vals)
    return out


def test_score_kernel_matches_a_direct_computation():
    rng = np.random.default_rng(1)
    n, n_cam = 40, 3
    joints = rng.uniform(0, 40, (n, n_cam, 4, 2))
    radii = rng.uniform(0.5, 3.0, (n, n_cam, 3))
    counts = [25, 0, 30]
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    residual = rng.uniform(0, 40, (starts[-1], 2))
    d_other = rng.uniform(0, 8, starts[-1])
    d_other[::4] = 0.0
    dt = rng.uniform(0, 9, (n_cam, 36, 38)).astype(np.float32)
    sizes = np.array([[38, 36], [30, 36], [38, 20]], np.int64)
    out = np.empty(n)
    _k.score_arm_candidates(joints, radii, residual, starts, d_other, dt, sizes, 5.0, 4, 0, n, out)
    expected = _brute_cost(joints, radii, residual, starts, d_other, dt, sizes, 5.0, 4)
    np.testing.assert_allclose(out, expected, rtol=1e-6, atol=1e-6)  # the DT is float32


def test_coarse_grid_lies_in_the_bounds_without_duplicate_arms(scene):
    model, mesh, _ = scene
    full = coarse_arm_grid()
    assert np.all(full >= ARM_BOUNDS[:, 0] - 1e-12) and np.all(full <= ARM_BOUNDS[:, 1] + 1e-12)
    grid = ArmSearch(model, mesh).grid
    assert 0.5 * len(full) < len(grid) <= len(full)
    poses = np.repeat(ARMS_DOWN[None], len(grid), axis=0)
    poses[:, 5:9] = grid
    kp = body_keypoints(model, poses, np.repeat(ROOT[None], len(grid), axis=0))
    places = np.round(kp[:, 3:5].reshape(len(grid), -1), 3)
    assert len(np.unique(places, axis=0)) == len(grid)
    # The grid reaches the arm straight up and the arm spread level.
    assert np.isclose(grid[:, 1].max(), np.pi)
    assert np.any(np.isclose(grid[:, 1], np.pi / 2))


def test_core_mesh_is_the_torso_neck_and_head(scene):
    _, mesh, _ = scene
    core = core_mesh(mesh)
    assert core.n_parts == 3
    assert np.all(core.vertex_part < 3) and core.n_vertices == np.count_nonzero(mesh.vertex_part < 3)


@pytest.mark.parametrize(
    "left, right",
    [
        ((100.0, 150.0, 0.0, 40.0), (80.0, 120.0, 20.0, 60.0)),  # both raised over the head
        ((90.0, 90.0, 0.0, 0.0), (90.0, 90.0, 0.0, 0.0)),  # spread level
        ((30.0, 60.0, 40.0, 90.0), (0.0, 5.0, 0.0, 10.0)),  # one reaching forward, one down
    ],
)
def test_arms_off_the_grid_are_found_from_a_hypothesis_with_arms_down(scene, left, right):
    model, mesh, cams = scene
    truth = _pose(left, right)
    features = _features(model, mesh, cams, truth)
    search = ArmSearch(model, mesh, cap_px=5.0, keep=3)
    prop = search.propose(features, ARMS_DOWN[None], ROOT[None])
    assert prop.pose.shape == (len(prop.root), 13) and np.all(prop.parent == 0)
    # Torso, head and root are held.
    np.testing.assert_allclose(prop.pose[:, :5], np.repeat(ARMS_DOWN[None, :5], len(prop.pose), axis=0))
    true_kp = body_keypoints(model, truth[None], ROOT[None])[0]
    best_kp = body_keypoints(model, prop.pose[:1], prop.root[:1])[0]
    err_cm = 100.0 * np.linalg.norm(best_kp[2:] - true_kp[2:], axis=1)
    assert err_cm.mean() < 5.0, err_cm
    down_kp = body_keypoints(model, ARMS_DOWN[None], ROOT[None])[0]
    assert 100.0 * np.linalg.norm(down_kp[2:] - true_kp[2:], axis=1).mean() > 15.0  # the start was far off
