"""A BVH take generated from known poses of the body model (test input for the retargeting)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from mvpose.body.kinematics import forward_kinematics
from mvpose.motion.bvh import BvhClip
from mvpose.motion.retarget import BVH_TO_WORLD_AXES, model_hip_height

SIX = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
# (name, parent) in depth-first order.
JOINTS = [
    ("joint_Root", -1), ("Hips", 0), ("Chest", 1), ("Head", 2),
    ("UpperArm_L", 2), ("LowerArm_L", 4), ("Hand_L", 5),
    ("UpperArm_R", 2), ("LowerArm_R", 7), ("Hand_R", 8),
    ("UpperLeg_L", 1), ("LowerLeg_L", 10), ("Foot_L", 11), ("Toes_L", 12),
    ("UpperLeg_R", 1), ("LowerLeg_R", 14), ("Foot_R", 15), ("Toes_R", 16),
]  # fmt: skip


def roots_on_floor(model, poses, xy):
    """Roots (N,3) that put the hip centre (torso bottom) at the model's hip height over xy."""
    rt = Rotation.from_euler(
        "ZYX", np.stack([poses[:, 2], poses[:, 1] - np.pi / 2, poses[:, 0] - np.pi / 2], 1)
    ).as_matrix()
    hip_local = np.array([0.0, 0.0, -model.sq_params[0, 2]])
    hips = np.column_stack([xy, np.full(len(poses), model_hip_height(model))])
    return hips - rt @ hip_local


def bvh_from_model(model, poses, roots, frame_time=1 / 30) -> BvhClip:
    """BVH (cm, Y up) whose joints sit on the model's keypoints, with the model's part rotations."""
    fk = forward_kinematics(model, poses, roots)
    n = len(poses)
    tr = fk.part_transforms
    rt = tr[:, 0, :3, :3]
    hips = roots + rt @ np.array([0.0, 0.0, -model.sq_params[0, 2]])
    pos = np.zeros((n, len(JOINTS), 3))
    rot = np.broadcast_to(np.eye(3), (n, len(JOINTS), 3, 3)).copy()
    pos[:, 1], rot[:, 1] = hips, rt
    pos[:, 2], rot[:, 2] = roots + rt @ np.array([0.0, 0.0, 0.1]), rt
    pos[:, 3], rot[:, 3] = roots + rt @ model.joint_offsets[1], tr[:, 2, :3, :3]
    for side, (j0, part0, k0) in enumerate(((4, 3, 2), (7, 6, 5))):
        for i in range(3):
            pos[:, j0 + i] = fk.keypoints[:, k0 + i]
            rot[:, j0 + i] = tr[:, part0 + min(i, 1), :3, :3]
        lat = (1 - 2 * side) * 0.09
        for i, p in enumerate([(0.0, lat, -0.03), (0.02, lat, 0.0), (0.0, lat, 0.0), (0.13, lat, 0.0)]):
            j = 10 + 4 * side + i
            pos[:, j] = hips + np.array(p)
        hip_h = model_hip_height(model)
        pos[:, 11 + 4 * side, 2] = 0.5 * (hip_h + 0.08)
        pos[:, 12 + 4 * side, 2] = 0.08
        pos[:, 13 + 4 * side, 2] = 0.04
    m = BVH_TO_WORLD_AXES
    p_b = 100.0 * pos @ m  # m.T^-1 = m for this permutation's transpose: p_bvh = M^T p
    r_b = np.einsum("ji,fkjl->fkil", m, rot)
    motion = np.zeros((n, 6 * len(JOINTS)))
    offsets = np.zeros((len(JOINTS), 3))
    for j, (_, parent) in enumerate(JOINTS):
        if parent < 0:
            r_loc, t_loc = r_b[:, j], p_b[:, j]
        else:
            r_loc = np.einsum("fji,fjk->fik", r_b[:, parent], r_b[:, j])
            t_loc = np.einsum("fji,fj->fi", r_b[:, parent], p_b[:, j] - p_b[:, parent])
        offsets[j] = t_loc[0]
        motion[:, 6 * j : 6 * j + 3] = t_loc
        motion[:, 6 * j + 3 : 6 * j + 6] = Rotation.from_matrix(r_loc).as_euler("ZXY", degrees=True)
    return BvhClip(
        joint_names=tuple(name for name, _ in JOINTS),
        parents=np.array([p for _, p in JOINTS], dtype=np.int64),
        offsets=offsets,
        channels=tuple(SIX for _ in JOINTS),
        channel_start=np.arange(len(JOINTS), dtype=np.int64) * 6,
        end_site=np.zeros(len(JOINTS), dtype=bool),
        frame_time=frame_time,
        motion=motion,
        source="<synthetic>",
    )
