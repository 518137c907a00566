"""Tests of mvpose.body.collision (paper §3.4.1: collision filtering of the pose grid)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from mvpose.body.collision import (
    collision_samples,
    non_adjacent_pairs,
    pairs_collide,
    parts_collide,
)
from tests.body.naive_collision import min_max_f_on_grid, random_rotation

SPACING = 0.01


def _pose(rots, trans):
    t = np.tile(np.eye(4), (len(rots), 1, 1))
    for i, (r, x) in enumerate(zip(rots, trans, strict=True)):
        t[i, :3, :3] = r
        t[i, :3, 3] = x
    return t


def test_two_spheres_collide_iff_closer_than_sum_of_radii():
    r1, r2 = 0.10, 0.06
    sq = np.array([[r1, r1, r1, 1, 1, 0, 0], [r2, r2, r2, 1, 1, 0, 0]])
    samples = collision_samples(sq, spacing=SPACING)
    rng = np.random.default_rng(10)
    dists = np.concatenate([np.linspace(0.0, 0.3, 61), r1 + r2 + np.array([-1e-3, 0.0, 1e-3])])
    poses = []
    for d in dists:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        c = rng.uniform(-1, 1, 3)
        poses.append(_pose([random_rotation(rng), random_rotation(rng)], [c, c + d * direction]))
    hit = pairs_collide(sq, np.array(poses), [[0, 1]], surface_samples=samples)[:, 0]
    tol = 0.005  # sampling tolerance: a lens thinner than this may be missed
    assert np.all(hit[dists < r1 + r2 - tol])
    assert not np.any(hit[dists >= r1 + r2])
    # one sphere wholly inside the other is a collision too
    assert hit[0]


def test_box_against_sphere():
    a, r = 0.1, 0.05
    sq = np.array([[a, a, a, 0.1, 0.1, 0, 0], [r, r, r, 1, 1, 0, 0]])
    samples = collision_samples(sq, spacing=SPACING)
    eye = np.eye(3)
    # face direction: collide iff d < a + r; the box of e = 0.1 is nearly a cube
    d_face = np.array([0.12, 0.14, 0.145, 0.152, 0.16])
    poses = _pose_batch([eye, eye], [[np.zeros(3), [d, 0, 0]] for d in d_face])
    assert_array_equal(parts_collide(sq, poses, [[0, 1]], samples), d_face < a + r)
    # corner direction (1,1,1): the rounded corner sits at about 0.17 m, so the sphere
    # touches near d = 0.22; compare with the brute-force grid, skipping near-touching d
    for d in (0.19, 0.2, 0.21, 0.23, 0.25):
        t = _pose([eye, eye], [np.zeros(3), d * np.ones(3) / np.sqrt(3)])
        ref = min_max_f_on_grid(sq[0], t[0], sq[1], t[1], step=0.002)
        got = parts_collide(sq, t, [[0, 1]], samples)
        if abs(ref - 1) > 0.1:
            assert got == (ref < 1), (d, ref)


def _pose_batch(rots, trans_list):
    return np.array([_pose(rots, tr) for tr in trans_list])


PARTS = np.array(
    [
        [0.11, 0.165, 0.27, 0.5, 0.7, 0.0, 0.12],  # torso
        [0.05, 0.05, 0.16, 0.8, 1.0, 0.15, 0.15],  # upper arm
        [0.04, 0.045, 0.14, 0.8, 1.0, 0.2, 0.1],  # lower arm
        [0.10, 0.08, 0.115, 0.9, 1.0, 0.0, 0.0],  # head
        [0.06, 0.03, 0.09, 0.3, 0.3, -0.1, 0.0],  # squarish hand
    ]
)


def test_random_rigid_configurations_match_brute_force():
    rng = np.random.default_rng(11)
    samples = collision_samples(PARTS, spacing=SPACING)
    radius = samples.radius
    n_checked = {True: 0, False: 0}
    poses, truth, pair_list = [], [], []
    while min(n_checked.values()) < 12 and len(poses) < 400:
        a, b = rng.choice(len(PARTS), 2, replace=False)
        ta = _pose([random_rotation(rng)], [rng.uniform(-0.5, 0.5, 3)])[0]
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        dist = rng.uniform(0.2, 1.0) * (radius[a] + radius[b])
        tb = _pose([random_rotation(rng)], [ta[:3, 3] + dist * direction])[0]
        ref = min_max_f_on_grid(PARTS[a], ta, PARTS[b], tb, step=0.004)
        if 0.85 < ref < 1.25:  # too close to touching to be decided by either method
            continue
        full = np.tile(np.eye(4), (len(PARTS), 1, 1))
        full[a], full[b] = ta, tb
        poses.append(full)
        truth.append(ref < 1.0)
        pair_list.append((a, b))
        n_checked[bool(ref < 1.0)] += 1
    assert min(n_checked.values()) >= 12
    poses = np.array(poses)
    pairs = np.array(sorted(set(pair_list)))
    per_pair = pairs_collide(PARTS, poses, pairs, surface_samples=samples)
    column = {tuple(p): k for k, p in enumerate(pairs.tolist())}
    got = np.array([per_pair[n, column[p]] for n, p in enumerate(pair_list)])
    assert_array_equal(got, np.array(truth))


def test_parts_collide_is_any_over_pairs_and_single_pose():
    rng = np.random.default_rng(12)
    samples = collision_samples(PARTS, spacing=0.02)
    n = 64
    poses = np.tile(np.eye(4), (n, len(PARTS), 1, 1))
    for i in range(n):
        for p in range(len(PARTS)):
            poses[i, p, :3, :3] = random_rotation(rng)
            poses[i, p, :3, 3] = rng.uniform(-0.35, 0.35, 3)
    pairs = non_adjacent_pairs([-1, 0, 1, 0, 2])
    per_pair = pairs_collide(PARTS, poses, pairs, samples)
    assert per_pair.shape == (n, pairs.shape[0])
    anyc = parts_collide(PARTS, poses, pairs, samples)
    assert_array_equal(anyc, per_pair.any(axis=1))
    assert 0 < anyc.sum() < n
    assert_array_equal(pairs_collide(PARTS, poses[3], pairs, samples), per_pair[3])
    assert parts_collide(PARTS, poses[3], pairs, samples) == anyc[3]
    # built on the fly when no samples are given
    assert_array_equal(parts_collide(PARTS, poses[:8], pairs, spacing=0.02), anyc[:8])


def test_margin_makes_the_test_lenient():
    r = 0.1
    sq = np.array([[r, r, r, 1, 1, 0, 0]] * 2)
    samples = collision_samples(sq, spacing=SPACING)
    t = _pose([np.eye(3)] * 2, [np.zeros(3), [0.18, 0, 0]])  # 2 cm overlap
    assert parts_collide(sq, t, [[0, 1]], samples)
    assert not parts_collide(sq, t, [[0, 1]], samples, margin=0.5)
    with pytest.raises(ValueError, match="margin"):
        parts_collide(sq, t, [[0, 1]], samples, margin=-0.2)


def test_samples_lie_on_the_parts():
    from mvpose.body.superquadric import inside_outside

    samples = collision_samples(PARTS, spacing=SPACING)
    for p in range(len(PARTS)):
        pts = samples.part_points(p)
        assert np.allclose(inside_outside(PARTS[p], pts), 1.0, atol=1e-9)
        # no duplicated pole points
        assert np.unique(np.round(pts, 12), axis=0).shape[0] == pts.shape[0]
    s = samples
    lo, hi = s.patch_start[:-1], s.patch_start[1:]
    for q in range(len(lo)):
        d = np.linalg.norm(s.points[lo[q] : hi[q]] - s.patch_centre[q], axis=1)
        assert d.max() <= s.patch_radius[q] + 1e-15


def test_non_adjacent_pairs():
    parent = (-1, 0, 0, 0, 3, 4, 0, 6, 7)
    pairs = non_adjacent_pairs(parent)
    assert pairs.shape == (36 - 8, 2)
    assert not any(parent[j] == i for i, j in pairs.tolist())
    assert non_adjacent_pairs(parent, exclude=[(2, 1)]).shape == (27, 2)


def test_invalid_inputs_raise():
    samples = collision_samples(PARTS[:2], spacing=0.03)
    good = np.tile(np.eye(4), (3, 2, 1, 1))
    with pytest.raises(ValueError, match="shape"):
        parts_collide(PARTS[:2], good[:, :1], [[0, 1]], samples)
    bad = good.copy()
    bad[0, 0, 0, 0] = 2.0
    with pytest.raises(ValueError, match="rigid"):
        parts_collide(PARTS[:2], bad, [[0, 1]], samples)
    with pytest.raises(ValueError, match="pairs"):
        parts_collide(PARTS[:2], good, [[0, 0]], samples)
    with pytest.raises(ValueError, match="pairs"):
        parts_collide(PARTS[:2], good, [[0, 2]], samples)
    with pytest.raises(ValueError, match="other sq_params"):
        parts_collide(PARTS[1:3], good, [[0, 1]], samples)
    with pytest.raises(ValueError, match=r"sq_params\[0\]"):
        collision_samples([[0.1, 0.1, 0.1, 1, 1, 1.5, 0]])
