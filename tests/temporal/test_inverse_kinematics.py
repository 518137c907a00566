"""Keypoint inverse kinematics of §3.7 (bounded Levenberg–Marquardt) against forward kinematics and its Jacobians."""

import numpy as np
import pytest

from mvpose.body.body_model import KEYPOINT_PART, load_body_model
from mvpose.body.kinematics import keypoint_jacobians, keypoints
from mvpose.errors import MvposeError
from mvpose.motion.retarget import ANGLE_BOUNDS
from mvpose.temporal import _inverse_kinematics_kernels as _k
from mvpose.temporal.inverse_kinematics import PARALLEL_MIN_POSES, inverse_kinematics

LO, HI = ANGLE_BOUNDS[:, 0], ANGLE_BOUNDS[:, 1]
L_ELBOW, L_WRIST, L_SHOULDER = 3, 4, 2
THETA_E_L, PSI_S_L = 8, 7


@pytest.fixture(scope="module")
def body():
    return load_body_model()


def random_poses(rng, n):
    """Poses uniform within ANGLE_BOUNDS (ψt in [−π, π]) and roots in a 2 m box."""
    lo, hi = LO.copy(), HI.copy()
    lo[2], hi[2] = -np.pi, np.pi
    return rng.uniform(lo, hi, (n, 13)), rng.uniform([-1, -1, 1.0], [1, 1, 1.5], (n, 3))


def rms(body, pose, root, targets):
    return np.sqrt(((keypoints(body, pose, root) - targets) ** 2).sum(-1).mean(-1))


def test_kernel_jacobian_is_keypoint_jacobians(body):
    rng = np.random.default_rng(1)
    pose, root = random_poses(rng, 6)
    targets = rng.normal(0, 1, (6, 8, 3))
    w = rng.uniform(0.5, 2.0, (6, 8))
    kp, jac = keypoint_jacobians(body, pose, root)
    res_k, jac_k = _k.residuals_and_jacobian_batch(
        np.concatenate([pose, root], 1),
        targets,
        np.sqrt(w),
        body.part_centres,
        body.joint_offsets,
        body.limb_lengths,
        body.dof_part_mask,
        np.asarray(KEYPOINT_PART, dtype=np.int64),
    )
    sw = np.sqrt(w)[:, :, None]
    np.testing.assert_allclose(res_k, (sw * (kp - targets)).reshape(6, 24), atol=1e-12)
    np.testing.assert_allclose(jac_k, (sw[..., None] * jac).reshape(6, 24, 16), atol=1e-12)


def test_recovers_keypoints_from_perturbed_starts(body):
    rng = np.random.default_rng(2)
    n = 200
    pose, root = random_poses(rng, n)
    targets = keypoints(body, pose, root)
    size = np.radians(rng.uniform(10, 20, (n, 13))) * rng.choice([-1, 1], (n, 13))
    init_pose = np.clip(pose + size, LO, HI)
    init_root = root + rng.normal(0, 0.05, (n, 3))
    res = inverse_kinematics(body, targets, init_pose, init_root)
    err = rms(body, res.pose, res.root, targets)
    np.testing.assert_allclose(res.rms_m, err, rtol=1e-9, atol=1e-12)
    assert np.mean(err < 1e-3) >= 0.95
    assert np.median(err) < 1e-4
    assert np.all(res.pose >= LO) and np.all(res.pose <= HI)
    assert np.all(res.iterations <= 30) and np.all(res.iterations >= 1)


def test_exact_start_takes_no_iteration(body):
    rng = np.random.default_rng(3)
    pose, root = random_poses(rng, 5)
    res = inverse_kinematics(body, keypoints(body, pose, root), pose, root)
    np.testing.assert_array_equal(res.iterations, 0)
    np.testing.assert_array_equal(res.pose, pose)
    np.testing.assert_array_equal(res.root, root)
    assert np.all(res.rms_m < 1e-12)


def test_out_of_reach_arm_ends_straight_on_the_ray(body):
    rng = np.random.default_rng(4)
    pose, root = random_poses(rng, 20)
    pose[:, THETA_E_L] = 0.0
    # Keep the elevation off its bounds, where φs and ψs turn about the same axis (a singular start can end in
    # another, worse local minimum).
    pose[:, THETA_E_L - 2] = rng.uniform(np.radians(20), np.radians(160), 20)
    truth = keypoints(body, pose, root)
    shoulder, elbow = truth[:, L_SHOULDER], truth[:, L_ELBOW]
    ray = (elbow - shoulder) / np.linalg.norm(elbow - shoulder, axis=1, keepdims=True)
    targets = truth.copy()
    targets[:, L_WRIST] = shoulder + 1.0 * ray  # the arm is 0.56 m long
    init = pose.copy()
    init[:, THETA_E_L] = np.radians(30.0)
    # Pin the body (large weights) so that only the left arm moves.
    w = np.array([100.0, 100.0, 100.0, 1.0, 1.0, 100.0, 100.0, 100.0])
    res = inverse_kinematics(body, targets, init, root, weights=w, max_iterations=60)
    # θe = 0 is also a stationary point of the unconstrained cost, approached linearly: within a few mrad.
    assert np.all(res.pose[:, THETA_E_L] >= 0.0)
    assert np.all(res.pose[:, THETA_E_L] < 3e-3)
    kp = keypoints(body, res.pose, res.root)
    arm = kp[:, L_WRIST] - kp[:, L_SHOULDER]
    to_target = targets[:, L_WRIST] - kp[:, L_SHOULDER]
    cos = (arm * to_target).sum(1) / np.linalg.norm(arm, axis=1) / np.linalg.norm(to_target, axis=1)
    assert np.all(np.arccos(np.clip(cos, -1, 1)) < 1e-3)
    np.testing.assert_allclose(np.linalg.norm(arm, axis=1), body.limb_lengths.sum(), rtol=1e-5)


def test_hyperextended_elbow_target_stops_on_the_bound(body):
    rng = np.random.default_rng(9)
    pose, root = random_poses(rng, 20)
    pose[:, THETA_E_L - 2] = rng.uniform(np.radians(20), np.radians(160), 20)
    bent_back = pose.copy()
    bent_back[:, THETA_E_L] = np.radians(-25.0)  # outside the bounds; forward kinematics does not clip
    targets = keypoints(body, bent_back, root)
    init = pose.copy()
    init[:, THETA_E_L] = np.radians(20.0)
    res = inverse_kinematics(body, targets, init, root)
    assert np.all(res.pose[:, THETA_E_L] == 0.0)  # held exactly on the bound by the active set
    assert np.all(res.pose >= LO) and np.all(res.pose <= HI)
    # The rest of the body still nearly matches (least squares spreads the 10 cm wrist error a little).
    err = np.linalg.norm(keypoints(body, res.pose, res.root) - targets, axis=-1)
    assert np.median(err[:, [0, 1, 5, 6, 7]]) < 1e-2


def test_bounds_hold_for_unreachable_targets(body):
    rng = np.random.default_rng(5)
    pose, root = random_poses(rng, 80)
    targets = keypoints(body, pose, root) + rng.normal(0, 0.2, (80, 8, 3))
    res = inverse_kinematics(body, targets, pose, root)
    assert np.all(res.pose >= LO) and np.all(res.pose <= HI)
    # LM only accepts descent steps: never worse than the start.
    assert np.all(res.rms_m <= rms(body, pose, root, targets) + 1e-12)


def test_unobservable_twist_stays_at_the_start(body):
    rng = np.random.default_rng(6)
    pose, root = random_poses(rng, 10)
    pose[:, THETA_E_L] = 0.0  # straight left arm: its twist ψs_l does not move any keypoint
    targets = keypoints(body, pose, root)
    init = pose.copy()
    init[:, PSI_S_L] = np.clip(pose[:, PSI_S_L] + np.radians(40.0), LO[PSI_S_L], HI[PSI_S_L])
    init[:, 0] += np.radians(3.0)  # an observable angle off, so the solver has work to do
    res = inverse_kinematics(body, targets, np.clip(init, LO, HI), root)
    assert np.all(res.rms_m < 1e-4)
    np.testing.assert_allclose(res.pose[:, PSI_S_L], init[:, PSI_S_L], atol=1e-3)
    np.testing.assert_allclose(res.pose[:, 0], pose[:, 0], atol=1e-3)


def test_zero_weight_keypoint_is_ignored(body):
    rng = np.random.default_rng(7)
    pose, root = random_poses(rng, 10)
    targets = keypoints(body, pose, root)
    targets[:, 1] += 0.5  # head target far off, but weight 0
    w = np.ones(8)
    w[1] = 0.0
    init = np.clip(pose + np.radians(5.0), LO, HI)
    res = inverse_kinematics(body, targets, init, root + 0.02, weights=w)
    err = np.linalg.norm(keypoints(body, res.pose, res.root) - targets, axis=-1)
    assert np.all(np.delete(err, 1, axis=1) < 1e-3)
    assert np.all(res.rms_m < 1e-3)


def test_serial_and_parallel_kernels_agree(body):
    rng = np.random.default_rng(8)
    n = PARALLEL_MIN_POSES + 6
    pose, root = random_poses(rng, n)
    targets = keypoints(body, pose, root) + rng.normal(0, 0.01, (n, 8, 3))
    init = np.clip(pose + np.radians(10.0), LO, HI)
    whole = inverse_kinematics(body, targets, init, root)
    parts = [inverse_kinematics(body, targets[i : i + 10], init[i : i + 10], root[i : i + 10]) for i in range(0, n, 10)]
    np.testing.assert_array_equal(whole.pose, np.concatenate([p.pose for p in parts]))
    np.testing.assert_array_equal(whole.iterations, np.concatenate([p.iterations for p in parts]))


def test_empty_batch(body):
    res = inverse_kinematics(body, np.zeros((0, 8, 3)), np.zeros((0, 13)), np.zeros((0, 3)))
    assert res.pose.shape == (0, 13) and res.root.shape == (0, 3) and res.rms_m.shape == (0,)


def test_bad_arguments(body):
    t, p, r = np.zeros((2, 8, 3)), np.full((2, 13), 1.0), np.zeros((2, 3))
    with pytest.raises(MvposeError, match=r"targets must have shape \(N, 8, 3\)"):
        inverse_kinematics(body, np.zeros((2, 7, 3)), p, r)
    with pytest.raises(MvposeError, match=r"init_pose must have shape \(N, 13\) = \(2, 13\)"):
        inverse_kinematics(body, t, p[:1], r)
    with pytest.raises(MvposeError, match=r"init_root must have shape \(N, 3\)"):
        inverse_kinematics(body, t, p, r[:, :2])
    with pytest.raises(MvposeError, match="targets must be finite"):
        inverse_kinematics(body, np.full((2, 8, 3), np.nan), p, r)
    with pytest.raises(MvposeError, match="weights"):
        inverse_kinematics(body, t, p, r, weights=-np.ones(8))
    with pytest.raises(MvposeError, match="weights"):
        inverse_kinematics(body, t, p, r, weights=np.zeros(8))
    with pytest.raises(MvposeError, match="max_iterations"):
        inverse_kinematics(body, t, p, r, max_iterations=-1)
    with pytest.raises(MvposeError, match="BodyModel"):
        inverse_kinematics(None, t, p, r)
