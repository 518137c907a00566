"""Front/back twins (mvpose.estimate.facing_twins): the twin is the body reflected through its frontal plane."""

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.estimate.facing_twins import other_facing, penalise_other_facing, twin_poses

_SWAP = [0, 1, 5, 6, 7, 2, 3, 4]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_twin_keypoints_are_the_reflection_through_the_frontal_plane(seed):
    model = load_body_model()
    rng = np.random.default_rng(seed)
    lo = np.radians([70, 70, -180, -30, -45, -45, 10, -80, 0, -45, 10, -80, 0])
    hi = np.radians([110, 130, 180, 20, 45, 144, 160, 100, 140, 144, 160, 100, 140])
    poses = rng.uniform(lo, hi, (20, 13))
    roots = rng.uniform(-1.0, 1.0, (20, 3)) + np.array([0.0, 0.0, 1.2])
    kp = keypoints(model, poses, roots)
    kt = keypoints(model, twin_poses(poses), roots)
    facing = np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2]), np.zeros(20)], axis=1)
    d = np.einsum("nkj,nj->nk", kp - roots[:, None], facing)
    reflected = kp - 2.0 * d[..., None] * facing[:, None, :]
    # The twin's left arm lies where the original's right arm is reflected to, and the other way round.
    np.testing.assert_allclose(kt[:, _SWAP], reflected, atol=1e-12)
    np.testing.assert_allclose(twin_poses(twin_poses(poses))[:, [0, 1, 3, 4, *range(5, 13)]],
                               poses[:, [0, 1, 3, 4, *range(5, 13)]], atol=1e-12)  # fmt: skip
    assert other_facing(poses[0], twin_poses(poses[:1]))[0]
    assert not other_facing(poses[0], poses[:1])[0]


def test_penalise_other_facing_takes_the_penalty_from_the_turned_poses_and_reranks():
    rng = np.random.default_rng(5)
    poses = np.zeros((6, 13))
    poses[:, [0, 1]] = np.pi / 2
    poses[:, 2] = rng.uniform(-0.5, 0.5, 6)
    poses[[1, 4], 2] += np.pi  # turned round
    score = np.array([-1.0, -0.9, -1.2, -1.1, -0.5, -2.0])
    out, order = penalise_other_facing(poses[0], poses, score, 1.0)
    away = other_facing(poses[0], poses)
    assert list(np.flatnonzero(away)) == [1, 4]
    np.testing.assert_allclose(out, score - np.where(away, 1.0, 0.0))
    assert list(order) == list(np.argsort(-out, kind="stable")) and order[0] == 0
    same, order0 = penalise_other_facing(poses[0], poses, score, 0.0)
    np.testing.assert_array_equal(same, score)
    assert list(order0) == [4, 1, 0, 3, 2, 5]
