import numpy as np
from numpy.testing import assert_allclose

from mvpose.body.body_model import KEYPOINT_PART
from mvpose.body.kinematics import (
    forward_kinematics,
    keypoint_jacobians,
    keypoints,
    point_jacobians,
    transform_points,
)
from tests.body.naive_kinematics import naive_forward_kinematics


def test_forward_kinematics_matches_scipy_rotation_chains(body, random_poses):
    poses, roots = random_poses
    fk = forward_kinematics(body, poses, roots)
    for n in range(len(poses)):
        parts, kps = naive_forward_kinematics(body, poses[n], roots[n])
        assert_allclose(fk.part_transforms[n], parts, atol=1e-12)
        assert_allclose(fk.keypoints[n], kps, atol=1e-12)


def test_keypoints_of_large_batches_equal_the_full_forward_kinematics(body):
    """keypoints() of many poses runs a kernel that keeps the transforms in scratch: the same numbers,
    on the serial and the parallel path, and against the independent rotation chains."""
    rng = np.random.default_rng(3)
    poses = rng.uniform(-np.pi, np.pi, (1000, 13))
    roots = rng.uniform(-2, 2, (1000, 3))
    fk = forward_kinematics(body, poses, roots)
    np.testing.assert_array_equal(keypoints(body, poses, roots), fk.keypoints)
    np.testing.assert_array_equal(keypoints(body, poses[:7], roots[:7]), fk.keypoints[:7])
    for n in range(0, 1000, 97):
        assert_allclose(fk.keypoints[n], naive_forward_kinematics(body, poses[n], roots[n])[1], atol=1e-12)
    # Angles whose sines and cosines are exact zeros and ones (the upright torso, a straight arm): the
    # keypoint kernel leaves out products by a rotation's 0 and 1 and must not change a value by it.
    special = rng.choice([0.0, np.pi / 2, -np.pi / 2, np.pi, 1.0], (400, 13))
    fk = forward_kinematics(body, special, roots[:400])
    np.testing.assert_array_equal(keypoints(body, special, roots[:400]), fk.keypoints)


def test_rotations_are_proper(body, random_poses):
    fk = forward_kinematics(body, *random_poses)
    rot = fk.part_transforms[..., :3, :3]
    eye = np.broadcast_to(np.eye(3), rot.shape)
    assert_allclose(rot @ np.swapaxes(rot, -1, -2), eye, atol=1e-12)
    assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)


def test_upright_neutral_pose_geometry(body):
    # Upright, arms hanging: shoulders level and symmetric, wrists straight below them.
    pose = np.radians([90, 90, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    kp = forward_kinematics(body, pose, [0.0, 0.0, 1.2]).keypoints[0]
    l_sh, l_el, l_wr, r_sh = kp[2], kp[3], kp[4], kp[5]
    assert l_sh[1] > 0 > r_sh[1] and l_sh[2] == r_sh[2]
    assert_allclose(l_el, l_sh - [0, 0, body.limb_lengths[0]], atol=1e-12)
    assert_allclose(l_wr, l_el - [0, 0, body.limb_lengths[1]], atol=1e-12)
    assert kp[1][2] > l_sh[2]  # head above shoulders


def test_mirror_symmetry(body, random_poses):
    # With the right arm given the left arm's angles and no torso turn/lean, the pose is mirror-symmetric.
    pose = random_poses[0][0].copy()
    pose[:5] = np.radians([90, 90, 0, 0, 0])
    pose[9:13] = pose[5:9]
    kp = forward_kinematics(body, pose, [0, 0, 1]).keypoints[0]
    mirrored = kp[[2, 3, 4]] * [1, -1, 1]
    assert_allclose(kp[[5, 6, 7]], mirrored, atol=1e-12)


def _fd_jacobian(func, q, eps=1e-6):
    cols = []
    for j in range(q.size):
        dq = np.zeros_like(q)
        dq[j] = eps
        cols.append((func(q + dq) - func(q - dq)) / (2 * eps))
    return np.stack(cols, axis=-1)


def test_keypoint_jacobians_match_finite_differences(body, random_poses):
    poses, roots = random_poses
    _, jac = keypoint_jacobians(body, poses, roots)
    for n in range(4):
        q = np.concatenate([poses[n], roots[n]])

        def kp(qq):
            return forward_kinematics(body, qq[:13], qq[13:]).keypoints[0]

        assert_allclose(jac[n], _fd_jacobian(kp, q), atol=1e-8)


def test_surface_point_jacobians_match_finite_differences(body, random_poses):
    rng = np.random.default_rng(3)
    poses, roots = random_poses
    parts = np.arange(body.n_parts).repeat(3)
    local = rng.normal(scale=0.05, size=(parts.size, 3))
    for n in range(3):
        q = np.concatenate([poses[n], roots[n]])
        fk = forward_kinematics(body, poses[n], roots[n])
        world = transform_points(fk.part_transforms[0], parts, local)
        jac = point_jacobians(body, fk, 0, parts, world)

        def pts(qq):
            f = forward_kinematics(body, qq[:13], qq[13:])
            return transform_points(f.part_transforms[0], parts, local)

        assert_allclose(jac, _fd_jacobian(pts, q), atol=1e-8)


def test_keypoint_part_assignment_is_consistent(body, random_poses):
    # Keypoints are rigidly attached to KEYPOINT_PART: their local coordinates do not change with the pose.
    fk = forward_kinematics(body, *random_poses)
    t = fk.part_transforms[:, list(KEYPOINT_PART)]
    local = np.einsum("nkji,nkj->nki", t[..., :3, :3], fk.keypoints - t[..., :3, 3])
    assert_allclose(local, np.broadcast_to(local[0], local.shape), atol=1e-12)
