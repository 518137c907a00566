import numpy as np
import pytest
from numpy.testing import assert_allclose

from mvpose.body.kinematics import keypoints
from mvpose.motion.bvh import BvhError, read_bvh
from mvpose.motion.clip import MotionClip, resample
from mvpose.motion.retarget import RetargetedClip, retarget_bvh
from tests.motion.conftest import SHARED_BVH, needs_shared
from tests.motion.synthetic_bvh import bvh_from_model, roots_on_floor


def _smooth_poses(seed, n):
    rng = np.random.default_rng(seed)
    lo = np.radians([80, 80, -60, -20, -30, 10, 30, -30, 30, 10, 30, -30, 30])
    hi = np.radians([100, 110, 60, 10, 30, 100, 120, 60, 120, 100, 120, 60, 120])
    a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
    w = np.linspace(0, 1, n)[:, None]
    return (1 - w) * a + w * b


def test_recovers_known_poses(body):
    poses = _smooth_poses(3, 10)
    roots = roots_on_floor(body, poses, np.linspace([0.5, -0.3], [1.5, 0.2], 10))
    clip = bvh_from_model(body, poses, roots)
    out = retarget_bvh(clip, body, centre=(0.0, 0.0))
    assert isinstance(out, RetargetedClip) and out.frame_rate == pytest.approx(30.0)
    assert out.scale == pytest.approx(1.0, abs=1e-9)
    # Expected keypoints: the originals through the recorded BVH -> world similarity.
    kp_bvh = 100.0 * keypoints(body, poses, roots) @ np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    t = out.bvh_to_world
    want = kp_bvh @ t[:3, :3].T + t[:3, 3]
    got = keypoints(body, out.poses, out.roots)
    assert np.linalg.norm(got - want, axis=-1).max() < 1e-3
    assert_allclose(out.poses, poses, atol=1e-4)
    assert out.keypoint_residual.max() < 1e-4
    assert out.legs.shape == (10, 2, 4, 3)
    assert out.legs[:, :, 3, 2].min() == pytest.approx(0.04)


def test_heading_and_centre_place_the_take(body):
    poses = _smooth_poses(4, 4)
    clip = bvh_from_model(body, poses, roots_on_floor(body, poses, np.zeros((4, 2))))
    a = retarget_bvh(clip, body)
    b = retarget_bvh(clip, body, centre=(2.0, -1.0), heading=np.pi / 2)
    assert_allclose(b.poses[:, 2], a.poses[:, 2] + np.pi / 2, atol=1e-6)
    assert_allclose(b.poses[:, [0, 1, 3, 4, 5, 6, 7, 8]], a.poses[:, [0, 1, 3, 4, 5, 6, 7, 8]], atol=1e-6)
    assert_allclose(b.legs[:, :, 0, :2].mean((0, 1)), [2.0, -1.0], atol=1e-9)


def test_missing_joint_is_a_clear_error(body):
    poses = _smooth_poses(5, 2)
    clip = bvh_from_model(body, poses, roots_on_floor(body, poses, np.zeros((2, 2))))
    clip = type(clip)(**{**clip.__dict__, "joint_names": ("X",) + clip.joint_names[1:2] + ("Y",) * 16})
    with pytest.raises(BvhError, match="no joint named"):
        retarget_bvh(clip, body)


@needs_shared
@pytest.mark.shared_data
@pytest.mark.parametrize("name", ["dataset-2_wave-both-hands_normal_001", "dataset-1_bow_active_001"])
def test_shared_takes_fit(body, name):
    out = retarget_bvh(read_bvh(SHARED_BVH / f"{name}.bvh"), body)
    assert out.keypoint_residual.mean() < 0.02
    assert np.isfinite(out.poses).all()
    kp = keypoints(body, out.poses, out.roots)
    assert np.linalg.norm(np.diff(kp, axis=0), axis=-1).max() < 0.15  # no flips between frames
    assert out.legs[:, :, 3, 2].min() == pytest.approx(0.04)


def _ramp_clip(n, fps):
    t = np.arange(n) / fps
    poses = np.radians(90.0) + 0.1 * t[:, None] * np.arange(1, 14)
    roots = np.column_stack([t, 2 * t, 1.2 - 0.1 * t])
    legs = t[:, None, None, None] * np.ones((n, 2, 4, 3)) + np.arange(24).reshape(2, 4, 3)
    return MotionClip(fps, poses, roots, legs, "ramp"), t


def test_resample_preserves_linear_ramp():
    clip, _ = _ramp_clip(31, 30.0)
    out = resample(clip, 20.0)
    want, _ = _ramp_clip(21, 20.0)
    assert out.n_frames == 21 and out.frame_rate == 20.0
    assert_allclose(out.poses, want.poses, atol=1e-12)
    assert_allclose(out.roots, want.roots, atol=1e-12)
    assert_allclose(out.legs, want.legs, atol=1e-12)


def test_resample_unwraps_turns_and_keeps_extras():
    n = 31
    t = np.arange(n) / 30.0
    psi = np.angle(np.exp(1j * 4 * np.pi * t))  # two turns, wrapped to (-pi, pi]
    poses = np.full((n, 13), 0.5)
    poses[:, 2] = psi
    clip = RetargetedClip(
        30.0, poses, np.zeros((n, 3)), np.zeros((n, 2, 4, 3)), "x",
        keypoint_residual=t.copy(), scale=1.0, bvh_to_world=np.eye(4),
    )  # fmt: skip
    out = resample(clip, 20.0)
    assert_allclose(out.poses[:, 2], 4 * np.pi * np.arange(21) / 20.0, atol=1e-9)
    assert_allclose(out.keypoint_residual, np.arange(21) / 20.0, atol=1e-12)
    assert isinstance(out, RetargetedClip)


def test_motion_clip_validates_shapes():
    with pytest.raises(ValueError, match="roots"):
        MotionClip(20.0, np.zeros((3, 13)), np.zeros((2, 3)), np.zeros((3, 2, 4, 3)), "x")
