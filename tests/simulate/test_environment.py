"""Static platform scene: intersections against closed forms, layout, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from mvpose.errors import ConfigError
from mvpose.simulate import _environment_kernels as K
from mvpose.simulate.environment import (
    ID_FLOOR,
    ID_PILLAR_FIRST,
    PROP_FREE_RADIUS_M,
    EnvironmentConfig,
    build_environment,
    camera_rays,
    image_rect,
    render_environment,
)
from tests.simulate._scene_cameras import PLATFORM_CAMERA, look_at, looking_down

BARE = EnvironmentConfig(pillars=False, benches=False, kiosk=False)


def test_camera_looking_straight_down_sees_the_floor_at_its_height():
    env = build_environment(BARE)
    cam = looking_down(2.7)
    colour, depth, ids = render_environment(env, cam)
    assert colour.dtype == np.float32 and colour.shape == (60, 80, 3)
    assert depth.dtype == np.float32 and ids.dtype == np.int16
    assert np.all(ids == ID_FLOOR)
    np.testing.assert_allclose(depth, 2.7, rtol=1e-6)  # camera z of a floor point
    _, dirs = camera_rays(cam)
    cos = -dirs[..., 2]  # angle to the vertical = angle to the optical axis
    ray_length = depth / cos
    np.testing.assert_allclose(ray_length, 2.7 / cos, rtol=1e-6)  # the floor depth = h / cos
    assert np.all((colour >= 0.0) & (colour <= 1.0))


def test_tilted_camera_floor_depth_matches_closed_form():
    env = build_environment(BARE)
    cam = look_at((3.0, -2.0, 2.5), (0.0, 0.0, 0.0), dist=(-0.1, 0.02, 0.0, 0.0, 0.0))
    _, depth, ids = render_environment(env, cam)
    origin, dirs = camera_rays(cam)
    floor = ids == ID_FLOOR
    assert floor.mean() > 0.5
    t = (0.0 - origin[2]) / dirs[..., 2]
    expected = t * (dirs @ cam.R[2])
    np.testing.assert_allclose(depth[floor], expected[floor], rtol=1e-5)
    # the depth is camera z: project the hit points back to their pixels
    pts = origin + t[floor][:, None] * dirs[floor]
    np.testing.assert_allclose(cam.depth(pts), depth[floor], rtol=1e-5)
    ii, jj = np.nonzero(floor)
    np.testing.assert_allclose(cam.project(pts), np.column_stack([jj, ii]), atol=1e-4)


def test_pillar_occludes_exactly_the_analytic_pixels():
    env = build_environment(EnvironmentConfig(benches=False, kiosk=False))
    k = 0
    cx, cy, r = env.cylinders[k, :3]
    cam = look_at((cx + 3.0, cy - 2.0, 1.6), (cx, cy, 1.2), w=120, h=90)
    _, depth, ids = render_environment(env, cam)
    origin, dirs = camera_rays(cam)
    # horizontal distance of the pillar axis from each ray (2-D closed form)
    dxy = dirs[..., :2] / np.linalg.norm(dirs[..., :2], axis=-1, keepdims=True)
    rel = np.array([cx, cy]) - origin[:2]
    dist = np.abs(dxy[..., 0] * rel[1] - dxy[..., 1] * rel[0])
    along = dxy @ rel
    # nearest root of the ray-circle quadratic, and the height of that hit
    t_xy = along - np.sqrt(np.maximum(r * r - dist**2, 0.0))
    t = t_xy / np.linalg.norm(dirs[..., :2], axis=-1)
    z = origin[2] + t * dirs[..., 2]
    expected = (along > 0) & (dist < r) & (z > 0.0) & (z < env.config.ceiling_height_m)
    got = ids == ID_PILLAR_FIRST + k
    boundary = (np.abs(dist - r) < 1e-9) | (np.abs(z) < 1e-9)
    assert expected.sum() > 500
    assert np.array_equal(got[~boundary], expected[~boundary])
    np.testing.assert_allclose(depth[got], (t * (dirs @ cam.R[2]))[got], rtol=1e-5)
    # and the pillar hides what is behind it: the same view without pillars sees farther
    _, depth_bare, _ = render_environment(build_environment(BARE), cam)
    assert np.all(depth_bare[got] > depth[got])


@pytest.mark.parametrize("seed", [0, 1])
def test_ray_box_matches_brute_force_marching(seed):
    rng = np.random.default_rng(seed)
    lo = np.array([-0.5, -1.0, 0.0])
    hi = np.array([0.7, 0.4, 1.2])
    hits = 0
    for _ in range(200):
        o = rng.uniform(-3, 3, 3)
        if np.all((o >= lo) & (o <= hi)):
            continue
        target = rng.uniform(lo - 0.3, hi + 0.3)
        d = (target - o) / np.linalg.norm(target - o)
        t, nx, ny, nz = K.ray_box(*o, *d, *lo, *hi)
        s = np.linspace(0.0, 10.0, 20001)
        inside = np.all((o + s[:, None] * d >= lo) & (o + s[:, None] * d <= hi), axis=1)
        if not inside.any():
            assert t == np.inf
            continue
        hits += 1
        assert abs(t - s[np.argmax(inside)]) < 1e-3
        p = o + t * d
        n = np.array([nx, ny, nz])
        face = np.where(n > 0, hi, lo)[np.argmax(np.abs(n))]
        assert abs(p[np.argmax(np.abs(n))] - face) < 1e-9
        assert n @ d < 0
    assert hits > 50


def test_vertical_cylinder_caps_and_side():
    # straight down onto the top cap, and horizontally onto the side
    t, *n = K.ray_vertical_cylinder(0.1, 0.0, 5.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.3, 0.0, 2.0)
    assert t == pytest.approx(3.0) and n == [0.0, 0.0, 1.0]
    t, *n = K.ray_vertical_cylinder(-4.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 2.0)
    assert t == pytest.approx(3.7) and np.allclose(n, [-1.0, 0.0, 0.0])
    t, *_ = K.ray_vertical_cylinder(-4.0, 0.0, 2.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 2.0)
    assert t == np.inf


def test_props_stay_out_of_the_acting_area():
    env = build_environment()
    for b in env.prop_boxes:
        nearest = np.clip([0.0, 0.0], b[[0, 1]], b[[3, 4]])
        assert np.hypot(*nearest) >= PROP_FREE_RADIUS_M
    for c in env.cylinders:
        assert np.hypot(c[0], c[1]) - c[2] >= PROP_FREE_RADIUS_M
    assert len(env.cylinders) >= 4 and len(env.prop_boxes) >= 3


def test_render_is_deterministic_and_seed_changes_textures():
    cam = look_at(**PLATFORM_CAMERA)
    a = render_environment(build_environment(EnvironmentConfig(seed=3)), cam)
    b = render_environment(build_environment(EnvironmentConfig(seed=3)), cam)
    c = render_environment(build_environment(EnvironmentConfig(seed=4)), cam)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[0], c[0])
    assert np.array_equal(a[1], c[1]) and np.array_equal(a[2], c[2])  # same geometry


def test_textures_off_gives_flat_materials():
    cam = look_at(**PLATFORM_CAMERA)
    colour, _, ids = render_environment(build_environment(EnvironmentConfig(textures=False, track=False)), cam)
    floor = colour[ids == ID_FLOOR]
    # flat albedo: lit or in a prop's shadow, plus the safety line
    assert len(np.unique(floor, axis=0)) <= 4
    textured, _, ids_t = render_environment(build_environment(EnvironmentConfig()), cam)
    assert len(np.unique(textured[ids_t == ID_FLOOR], axis=0)) > 100


def test_image_rect_covers_every_projection_of_the_box():
    rng = np.random.default_rng(5)
    cam = look_at(**PLATFORM_CAMERA, dist=(-0.2, 0.05, 0.001, -0.001, 0.0))
    lo, hi = np.array([-1.0, 0.5, 0.0]), np.array([-0.2, 1.5, 1.8])
    rect = image_rect(cam, lo, hi)
    pts = rng.uniform(lo, hi, size=(2000, 3))
    px = cam.project(pts)
    inside = cam.in_image(px)
    j, i = np.round(px[inside]).astype(int).T
    assert np.all((i >= rect[0]) & (i < rect[1]) & (j >= rect[2]) & (j < rect[3]))
    assert image_rect(cam, (20.0, -20.0, 0.0), (21.0, -19.0, 1.0)) is None  # behind the camera


def test_bad_light_direction_is_a_config_error():
    with pytest.raises(ConfigError, match="light_direction"):
        EnvironmentConfig(light_direction=(0.0, 0.0, -1.0))
