"""Cast shadows: only floor pixels near the projected person darken, as the formula says."""

from __future__ import annotations

import numpy as np
import pytest

from mvpose.simulate.environment import EnvironmentConfig, build_environment, render_environment
from mvpose.simulate.shadows import ShadowCaster
from tests.simulate._scene_cameras import look_at


@pytest.fixture(scope="module")
def scene():
    env = build_environment(EnvironmentConfig())
    cam = look_at((-1.5, -2.5, 2.5), (-3.3, 1.8, 0.5), w=120, h=90)
    colour, _, ids = render_environment(env, cam)
    return cam, colour, ids, env


def _person(x, y, rng):
    pts = np.column_stack([rng.normal(x, 0.1, 20), rng.normal(y, 0.1, 20), rng.uniform(0, 1.7, 20)])
    return pts


def test_only_floor_pixels_near_the_projected_person_darken(scene):
    cam, colour, ids, env = scene
    rng = np.random.default_rng(0)
    person = _person(-3.0, 1.2, rng)
    caster = ShadowCaster(cam, ids, env.config.light_direction)
    img = colour.copy()
    caster.apply(img, [person], strength=0.5)
    changed = np.any(img != colour, axis=-1)
    assert changed.sum() > 30
    assert np.all(caster.floor_mask[changed])  # never on the pillar or the walls
    assert ids[~caster.floor_mask].size > 0  # there are non-floor pixels to spare
    assert np.all(img <= colour) and np.all(img >= 0.5 * colour - 1e-6)  # at most 50 %
    blobs = caster.blobs(person)
    q = caster.floor_xy[changed]
    dist = np.min(np.linalg.norm(q[:, None, :] - blobs[None, :, :2], axis=-1) / blobs[:, 2], axis=1)
    assert dist.max() < np.sqrt(18.0) + 1e-9  # within the splat radius of a blob


def test_shadow_matches_a_numpy_reference(scene):
    cam, colour, ids, _ = scene
    rng = np.random.default_rng(1)
    people = [_person(-2.6, 0.9, rng), _person(-3.6, 1.1, rng)]
    caster = ShadowCaster(cam, ids, (0.3, -0.2, 1.0))
    img = colour.copy()
    caster.apply(img, people, strength=0.4, radius=0.1)
    factor = np.ones(ids.shape)
    fx, fy = caster.floor_xy[..., 0], caster.floor_xy[..., 1]
    for p in people:
        keep = np.ones(ids.shape)
        for x, y, s, w in caster.blobs(p, 0.1):
            r2 = ((fx - x) ** 2 + (fy - y) ** 2) / s**2
            keep *= np.where(r2 < 18.0, 1.0 - w * np.exp(-0.5 * r2), 1.0)
        factor *= np.where(caster.floor_mask, 1.0 - 0.4 * (1.0 - keep), 1.0)
    np.testing.assert_allclose(img, colour * factor[..., None].astype(np.float32), rtol=1e-5, atol=1e-7)


def test_floor_points_and_projection_along_the_light(scene):
    cam, _, ids, _ = scene
    caster = ShadowCaster(cam, ids, (0.0, 0.0, 1.0))
    i, j = np.argwhere(caster.floor_mask)[0]
    xy = caster.floor_xy[i, j]
    np.testing.assert_allclose(cam.project([[xy[0], xy[1], 0.0]]), [[j, i]], atol=1e-5)
    # straight-down light: the shadow of a point is right below it
    assert np.allclose(caster.blobs([[1.0, 2.0, 1.5]])[0, :2], [1.0, 2.0])
    slanted = ShadowCaster(cam, ids, (1.0, 0.0, 1.0))
    assert np.allclose(slanted.blobs([[1.0, 2.0, 1.5]])[0, :2], [-0.5, 2.0])


def test_no_people_or_zero_strength_changes_nothing(scene):
    cam, colour, ids, _ = scene
    caster = ShadowCaster(cam, ids)
    img = colour.copy()
    caster.apply(img, [])
    caster.apply(img, [np.array([[-3.0, 1.2, 0.5]])], strength=0.0)
    assert np.array_equal(img, colour)
    with pytest.raises(ValueError, match="float32"):
        caster.apply(colour.astype(np.float64), [])
