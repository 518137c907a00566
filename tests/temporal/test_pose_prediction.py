"""Pose predictions of §3.7: trajectory sampling ∝ exp(score), Kalman prediction per joint, inverse kinematics."""

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.errors import MvposeError
from mvpose.temporal.inverse_kinematics import inverse_kinematics
from mvpose.temporal.kalman_prediction import ConstantAccelerationModel, filter_tracks, predict
from mvpose.temporal.pose_prediction import predict_poses, trajectory_probabilities

KALMAN = ConstantAccelerationModel(dt=1 / 25, jerk_sigma=20.0, measurement_sigma=0.01)
UPRIGHT = np.radians([90, 90, 0, 0, 0, 20, 40, 0, 60, 20, 40, 0, 60])


@pytest.fixture(scope="module")
def body():
    return load_body_model()


def moving_trajectories(body, m, length, rng, angle_rate=0.5, speed=0.5):
    """m trajectories of `length` frames plus the next frame (the truth to predict): linear in angles and root."""
    t = np.arange(length + 1) * KALMAN.dt
    base = UPRIGHT + np.radians(rng.uniform(-10, 10, (m, 13)))
    rate = rng.normal(0, angle_rate, (m, 13))
    vel = rng.normal(0, speed, (m, 3))
    poses = base[:, None] + rate[:, None] * t[None, :, None]
    roots = np.array([0.0, 0.0, 1.2]) + vel[:, None] * t[None, :, None]
    kp = keypoints(body, poses.reshape(-1, 13), roots.reshape(-1, 3)).reshape(m, length + 1, 8, 3)
    return kp, poses, roots


def test_probabilities_are_a_stable_softmax():
    p = trajectory_probabilities([1000.0, 1000.0 - np.log(3.0), -np.inf])
    np.testing.assert_allclose(p, [0.75, 0.25, 0.0])
    with pytest.raises(MvposeError, match="−inf everywhere"):
        trajectory_probabilities([-np.inf, -np.inf])
    with pytest.raises(MvposeError, match="NaN"):
        trajectory_probabilities([0.0, np.nan])


def test_deterministic_for_a_seed(body):
    rng = np.random.default_rng(1)
    kp, poses, roots = moving_trajectories(body, 6, 10, rng)
    scores = rng.normal(0, 1, 6)
    args = (body, kp[:, :10], poses[:, 9], roots[:, 9], scores, 30)
    a = predict_poses(*args, np.random.default_rng(42), KALMAN)
    b = predict_poses(*args, np.random.default_rng(42), KALMAN)
    c = predict_poses(*args, np.random.default_rng(43), KALMAN)
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.root, b.root)
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    assert not np.array_equal(a.root, c.root)
    assert a.pose.shape == (30, 13) and a.root.shape == (30, 3) and a.trajectory.shape == (30,)


def test_matches_the_steps_done_by_hand(body):
    """Same rng stream: draw, filter *all* trajectories, predict, sample, IK — equal to predict_poses."""
    rng = np.random.default_rng(2)
    m, length, n = 8, 12, 25
    kp, poses, roots = moving_trajectories(body, m, length, rng)
    scores = rng.normal(0, 1.5, m)
    got = predict_poses(body, kp[:, :length], poses[:, -2], roots[:, -2], scores, n, np.random.default_rng(7), KALMAN)
    r = np.random.default_rng(7)
    p = np.exp(scores - scores.max())
    drawn = r.choice(m, size=n, p=p / p.sum())
    pos, var = predict(KALMAN, *filter_tracks(KALMAN, kp[:, :length]))
    targets = pos[drawn] + np.sqrt(var[drawn])[:, None, None] * r.standard_normal((n, 8, 3))
    ik = inverse_kinematics(body, targets, poses[drawn, -2], roots[drawn, -2])
    np.testing.assert_array_equal(got.trajectory, drawn)
    np.testing.assert_allclose(got.pose, ik.pose, atol=1e-12)
    np.testing.assert_allclose(got.root, ik.root, atol=1e-12)


def test_sampling_follows_exp_score(body):
    rng = np.random.default_rng(3)
    kp, poses, roots = moving_trajectories(body, 3, 5, rng, angle_rate=0.0, speed=0.0)
    scores = np.array([np.log(3.0), 0.0, -np.inf]) - 700.0  # far below exp's range: needs the stable softmax
    n = 3000
    rng = np.random.default_rng(0)
    # No IK iterations: only the draws matter here (keeps the test quick with NUMBA_DISABLE_JIT=1 too).
    pred = predict_poses(body, kp[:, :5], poses[:, 4], roots[:, 4], scores, n, rng, KALMAN, max_iterations=0)
    np.testing.assert_array_equal(pred.pose, poses[pred.trajectory, 4])
    counts = np.bincount(pred.trajectory, minlength=3)
    assert counts[2] == 0
    share = counts[0] / n
    assert abs(share - 0.75) < 4 * np.sqrt(0.75 * 0.25 / n)


def test_constant_velocity_predictions_centre_on_the_extrapolated_pose(body):
    rng = np.random.default_rng(4)
    length, n = 30, 400
    kp, poses, roots = moving_trajectories(body, 1, length, rng, angle_rate=0.3, speed=0.6)
    truth = kp[0, length]  # the next frame
    pred = predict_poses(body, kp[:, :length], poses[:, -2], roots[:, -2], [0.0], n, np.random.default_rng(5), KALMAN)
    pkp = keypoints(body, pred.pose, pred.root)
    _, var = predict(KALMAN, *filter_tracks(KALMAN, kp[:, :length]))
    spread = np.sqrt(var[0])  # m, per coordinate
    centre_error = np.linalg.norm(pkp.mean(axis=0) - truth, axis=-1)
    assert centre_error.mean() < 0.25 * spread
    # The predictions moved: closer to the next frame than to the last one on average.
    last = kp[0, length - 1]
    assert np.linalg.norm(pkp.mean(0) - truth, axis=-1).mean() < 0.5 * np.linalg.norm(truth - last, axis=-1).mean()
    # ... and they spread roughly as the Kalman prediction says (IK removes the part that breaks the bone lengths).
    per_coordinate = pkp.std(axis=0).mean()
    assert 0.3 * spread < per_coordinate < 1.2 * spread


def test_zero_predictions(body):
    kp = np.zeros((2, 3, 8, 3))
    pred = predict_poses(body, kp, np.zeros((2, 13)), np.zeros((2, 3)), [0.0, 0.0], 0, np.random.default_rng(0), KALMAN)
    assert pred.pose.shape == (0, 13) and pred.root.shape == (0, 3) and pred.trajectory.shape == (0,)


def test_bad_arguments(body):
    rng = np.random.default_rng(0)
    kp, pose, root, s = np.zeros((2, 3, 8, 3)), np.tile(UPRIGHT, (2, 1)), np.zeros((2, 3)), np.zeros(2)
    with pytest.raises(MvposeError, match=r"n .* integer >= 0"):
        predict_poses(body, kp, pose, root, s, -1, rng, KALMAN)
    with pytest.raises(MvposeError, match=r"trajectory_keypoints must have shape \(M, L, 8, 3\) = \(2, L, 8, 3\)"):
        predict_poses(body, kp[:, :, :7], pose, root, s, 5, rng, KALMAN)
    with pytest.raises(MvposeError, match=r"trajectory_keypoints must have shape"):
        predict_poses(body, kp, pose, root, np.zeros(3), 5, rng, KALMAN)
    with pytest.raises(MvposeError, match=r"last_pose must have shape \(M, 13\)"):
        predict_poses(body, kp, pose[:, :12], root, s, 5, rng, KALMAN)
    with pytest.raises(MvposeError, match=r"last_root must have shape \(M, 3\)"):
        predict_poses(body, kp, pose, root[:1], s, 5, rng, KALMAN)
    bad = kp.copy()
    bad[0, 1, 2, 0] = np.inf
    with pytest.raises(MvposeError, match="finite"):
        predict_poses(body, bad, pose, root, [0.0, -np.inf], 5, rng, KALMAN)
    with pytest.raises(MvposeError, match="finite"):
        predict_poses(body, kp, np.full((2, 13), np.nan), root, s, 5, rng, KALMAN)
    with pytest.raises(MvposeError, match="Generator"):
        predict_poses(body, kp, pose, root, s, 5, 0, KALMAN)
    with pytest.raises(MvposeError, match="ConstantAccelerationModel"):
        predict_poses(body, kp, pose, root, s, 5, rng, None)
