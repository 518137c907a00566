"""Moving people and train: intersections, motion, train window, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from mvpose.errors import ConfigError
from mvpose.simulate import _environment_kernels as K
from mvpose.simulate.distractors import DistractorConfig, Distractors
from mvpose.simulate.environment import EnvironmentConfig, build_environment, render_environment
from tests.simulate._scene_cameras import PLATFORM_CAMERA, look_at


@pytest.fixture(scope="module")
def scene():
    cam = look_at(**PLATFORM_CAMERA)
    colour, depth, _ = render_environment(build_environment(), cam)
    return cam, colour, depth


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_ray_ellipsoid_hits_the_surface_with_the_gradient_normal():
    rng = np.random.default_rng(1)
    c = np.array([0.3, -0.2, 1.0])
    radii = np.array([0.4, 0.2, 0.6])
    axes = _rotation(rng)
    n_hit = 0
    for _ in range(300):
        o = c + rng.normal(size=3) * 2.0
        d = c + rng.normal(size=3) * 0.4 - o
        d /= np.linalg.norm(d)
        t, *n = K.ray_ellipsoid(*o, *d, c, axes, radii)

        def q(p):
            return np.sum((((p - c) @ axes.T) / radii) ** 2, axis=-1)

        s = np.linspace(0, 8, 8001)
        vals = q(o + s[:, None] * d)
        if q(o) <= 1.0:
            continue
        if not np.any(vals < 1.0):
            assert t == np.inf
            continue
        n_hit += 1
        assert abs(t - s[np.argmax(vals < 1.0)]) < 2e-3
        p = o + t * d
        assert q(p) == pytest.approx(1.0, abs=1e-9)
        grad = axes.T @ (2 * (axes @ (p - c)) / radii**2)
        np.testing.assert_allclose(n, grad / np.linalg.norm(grad), atol=1e-9)
    assert n_hit > 30


def _segment_distance(p, a, b):
    ab = b - a
    s = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[..., None] * ab), axis=-1)


def test_ray_capsule_matches_brute_force_distance_to_segment():
    rng = np.random.default_rng(2)
    a, b, r = np.array([0.0, 0.0, 0.5]), np.array([0.2, 0.1, 1.0]), 0.1
    n_hit = 0
    for _ in range(300):
        o = rng.uniform(-1.5, 1.5, 3) + np.array([0.0, 0.0, 0.75])
        target = rng.uniform([-0.2, -0.2, 0.3], [0.4, 0.3, 1.2])
        d = (target - o) / np.linalg.norm(target - o)
        if _segment_distance(o[None], a, b)[0] <= r:
            continue
        t, *n = K.ray_capsule(*o, *d, *a, *b, r)
        s = np.linspace(0, 4, 40001)
        dist = _segment_distance(o + s[:, None] * d, a, b)
        if not np.any(dist < r):
            assert t == np.inf
            continue
        n_hit += 1
        assert abs(t - s[np.argmax(dist < r)]) < 2e-4
        p = o + t * d
        assert _segment_distance(p[None], a, b)[0] == pytest.approx(r, abs=1e-9)
        assert np.linalg.norm(n) == pytest.approx(1.0)
    assert n_hit > 50


def test_people_move_and_change_the_image_only_where_they_are(scene):
    cam, colour, depth = scene
    dis = Distractors(DistractorConfig(seed=1, n_people=6, train=False), 20.0)
    t = next(t for t in np.arange(0.0, 20.0, 0.5) if dis.render(cam, t, depth)[2].sum() > 20)
    c0, d0, m0 = dis.render(cam, t, depth)
    c1, _, m1 = dis.render(cam, t + 0.5, depth)
    assert m0.any() and m1.any()
    img0 = np.where(m0[..., None], c0, colour)
    img1 = np.where(m1[..., None], c1, colour)
    changed = np.any(img0 != img1, axis=-1)
    assert changed.any()
    assert np.all((m0 | m1)[changed])  # nothing changes outside the people
    assert np.all(d0[m0] < depth[m0]) and np.all(np.isinf(d0[~m0]))
    # everyone walks at 1-1.5 m/s on the platform
    p0, p1 = dis.people_points(t), dis.people_points(t + 0.5)
    for w in dis.walks:
        assert 1.0 <= w.speed <= 1.5
    assert len(p0) > 0 and all(p.shape[1] == 3 for p in p0)
    heights = np.concatenate([p[:, 2] for p in p0 + p1])
    assert heights.min() >= -0.05 and heights.max() < 2.0


def test_people_points_follow_straight_lanes():
    dis = Distractors(DistractorConfig(seed=2, n_people=3, train=False), 30.0)
    w = dis.walks[1]
    t = w.t_start + 0.3 * w.length / w.speed
    centre = [p for p in dis.people_points(t) if abs(p[1, 1] - w.start[1]) < 1e-9]
    assert centre, "the walk should be active"
    x = w.start[0] + w.heading[0] * w.speed * (t - w.t_start)
    assert centre[0][1, 0] == pytest.approx(x)  # torso centre above the walked line


def test_train_appears_only_during_its_window(scene):
    cam, _, depth = scene
    cfg = DistractorConfig(n_people=0, train=True, train_time_s=2.0, train_speed_m_s=12.0)
    dis = Distractors(cfg, 15.0)
    t0, t1 = dis.train_window()
    assert t0 == 2.0 and t1 == pytest.approx(2.0 + (4 * 9.0 + 45.0) / 12.0)
    for t in (0.0, 1.99, t1 + 0.01, 14.0):
        assert not dis.render(cam, t, depth)[2].any()
        assert dis.train_box(t) is None
    seen = [dis.render(cam, t, depth)[2].mean() for t in np.linspace(t0, t1, 9)[1:-1]]
    assert max(seen) > 0.05
    box, _ = dis.train_box(0.5 * (t0 + t1))
    assert box[1] > EnvironmentConfig().platform_edge_y_m  # on the track, off the platform
    assert Distractors(DistractorConfig(n_people=0, train=False), 15.0).train_window() is None


def test_distractors_are_deterministic_and_depth_tested(scene):
    cam, colour, depth = scene
    cfg = DistractorConfig(seed=7, n_people=5, train_time_s=0.0)
    a = Distractors(cfg, 10.0).render(cam, 3.0, depth)
    b = Distractors(cfg, 10.0).render(cam, 3.0, depth)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    assert a[2].any()
    near = np.full_like(depth, 0.5)
    assert not Distractors(cfg, 10.0).render(cam, 3.0, near)[2].any()
    img, dep = colour.copy(), depth.copy()
    m = Distractors(cfg, 10.0).composite(cam, 3.0, img, dep)
    assert np.array_equal(m, a[2]) and np.array_equal(img[m], a[0][m])
    assert np.array_equal(img[~m], colour[~m]) and np.all(dep <= depth)


def test_bad_duration_is_a_config_error():
    with pytest.raises(ConfigError, match="duration_s"):
        Distractors(DistractorConfig(), 0.0)
