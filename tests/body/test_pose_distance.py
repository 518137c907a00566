import numpy as np
import pytest
from numpy.testing import assert_allclose

from mvpose.body.kinematics import keypoints
from mvpose.body.pose_distance import keypoint_distance_cm, pose_distance_cm, pose_distance_matrix_cm


def test_translation_gives_its_length_in_cm(body, random_poses):
    poses, roots = random_poses
    shift = np.array([0.03, -0.04, 0.0])  # 5 cm
    assert_allclose(pose_distance_cm(body, poses, roots, poses, roots + shift), 5.0, atol=1e-9)


def test_matches_explicit_mean_over_keypoints(body, random_poses):
    poses, roots = random_poses
    other = np.roll(poses, 1, axis=0)
    d = pose_distance_cm(body, poses, roots, other, roots)
    ka, kb = keypoints(body, poses, roots), keypoints(body, other, roots)
    explicit = [
        100 * np.mean([np.sqrt(((ka[n, i] - kb[n, i]) ** 2).sum()) for i in range(8)]) for n in range(len(poses))
    ]
    assert_allclose(d, explicit, rtol=1e-12)


def test_distance_matrix_is_root_aligned_and_symmetric(body, random_poses):
    poses, _ = random_poses
    m = pose_distance_matrix_cm(body, poses[:5], poses[:5])
    assert_allclose(m, m.T, atol=1e-12)
    assert_allclose(np.diag(m), 0.0, atol=1e-12)


def test_bad_shape_is_a_clear_error():
    with pytest.raises(ValueError, match=r"\(\.\.\., 8, 3\)"):
        keypoint_distance_cm(np.zeros((3, 3)), np.zeros((3, 3)))
