"""BVH export: read back with our reader (and bvhio) the joints sit on the forward-kinematics keypoints."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mvpose.body.kinematics import keypoints
from mvpose.export.bvh_export import KEYPOINT_JOINTS, WORLD_TO_BVH, bvh_keypoints, euler_zxy, write_bvh_export
from mvpose.motion.bvh import read_bvh
from mvpose.sequence.pose_table import PoseTable
from tests.export.conftest import FRAME_RATE, make_table


def full_range_table(body, rng, n):
    poses = rng.uniform(-np.pi, np.pi, (n, 13))
    roots = rng.uniform(-3.0, 3.0, (n, 3))
    return PoseTable(np.arange(n), np.arange(n) / 60.0, np.zeros(n, int), poses, roots, keypoints(body, poses, roots))


@pytest.mark.parametrize("units", ["cm", "m"])
def test_joints_match_forward_kinematics(tmp_path, body, units):
    rng = np.random.default_rng(77)
    for t in (make_table(body, rng, n=40, missing=()), full_range_table(body, rng, 40)):
        clip = read_bvh(write_bvh_export(tmp_path / "poses.bvh", body, t, FRAME_RATE, units=units))
        assert clip.n_frames == 40 and clip.frame_time == pytest.approx(1 / 60)
        err = np.abs(bvh_keypoints(clip, units) - t.keypoints).max()
        assert err < 1e-9  # metres; the brief asks < 1 mm


def test_y_up_axes_and_rest_pose(tmp_path, body):
    """Upright, arms down, facing +x in the world: BVH Y is up, the person faces BVH +Z."""
    pose = np.zeros(13)
    pose[:2] = np.pi / 2
    root = np.array([0.5, -0.2, 1.1])
    kp = keypoints(body, pose[None], root[None])
    t = PoseTable([0], [0.0], [0], pose[None], root[None], kp)
    clip = read_bvh(write_bvh_export(tmp_path / "rest.bvh", body, t, FRAME_RATE))
    np.testing.assert_allclose(clip.motion[0, 3:], 0.0, atol=1e-12)  # every rotation channel is 0
    pos = clip.world_positions()[0] / 100.0
    names = clip.joint_names
    head, torso = pos[names.index("Head_End")], pos[names.index("Torso")]
    assert head[1] > torso[1] + 0.3  # head above: Y up
    np.testing.assert_allclose(torso, [root[1], root[2], root[0]])
    l_sh, r_sh = pos[names.index("LeftShoulder")], pos[names.index("RightShoulder")]
    assert l_sh[0] > r_sh[0]  # the person's left is BVH +X
    np.testing.assert_allclose(WORLD_TO_BVH @ [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])  # facing +x -> BVH +Z


def test_missing_frames_hold_the_last_pose(tmp_path, body):
    t = make_table(body, np.random.default_rng(5), n=8, missing=(0, 3, 4))
    kp = bvh_keypoints(read_bvh(write_bvh_export(tmp_path / "p.bvh", body, t, FRAME_RATE)))
    np.testing.assert_allclose(kp[0], t.keypoints[1], atol=1e-9)  # leading gap takes the first estimate
    np.testing.assert_allclose(kp[3], t.keypoints[2], atol=1e-9)
    np.testing.assert_allclose(kp[4], t.keypoints[2], atol=1e-9)
    np.testing.assert_allclose(kp[5], t.keypoints[5], atol=1e-9)


def test_euler_zxy_against_scipy_and_at_gimbal_lock():
    rng = np.random.default_rng(3)
    R = Rotation.random(200, random_state=rng).as_matrix()
    ang = euler_zxy(R)
    back = Rotation.from_euler("ZXY", ang).as_matrix()  # upper case: intrinsic, R = Rz Rx Ry
    np.testing.assert_allclose(back, R, atol=1e-12)
    lock = Rotation.from_euler("ZXY", [[0.3, np.pi / 2, -0.4], [1.0, -np.pi / 2, 0.2]]).as_matrix()
    np.testing.assert_allclose(Rotation.from_euler("ZXY", euler_zxy(lock)).as_matrix(), lock, atol=1e-9)


def test_third_party_reader_bvhio(tmp_path, body):
    bvhio = pytest.importorskip("bvhio", reason="bvhio (PyPI) not installed")
    t = make_table(body, np.random.default_rng(6), n=5, missing=())
    path = write_bvh_export(tmp_path / "p.bvh", body, t, FRAME_RATE)
    root = bvhio.readAsHierarchy(str(path))
    for f in range(5):
        root.loadPose(f)
        joints = {j.Name: j for j, _, _ in root.layout()}
        for k, name in enumerate(KEYPOINT_JOINTS):
            if name in joints:  # bvhio drops End Sites (the head centre)
                p = np.array(list(joints[name].PositionWorld)) / 100.0 @ WORLD_TO_BVH
                np.testing.assert_allclose(p, t.keypoints[f, k], atol=1e-6)  # bvhio works in float32


def test_errors(tmp_path, body):
    t = make_table(body, np.random.default_rng(7), n=3, missing=(0, 1, 2))
    with pytest.raises(ValueError, match="no frame with a complete pose"):
        write_bvh_export(tmp_path / "p.bvh", body, t, FRAME_RATE)
    t = make_table(body, np.random.default_rng(7), n=3, missing=())
    with pytest.raises(ValueError, match="units must be one of"):
        write_bvh_export(tmp_path / "p.bvh", body, t, FRAME_RATE, units="mm")
    with pytest.raises(ValueError, match="frame_rate"):
        write_bvh_export(tmp_path / "p.bvh", body, t, -1.0)
