"""Write the estimated poses as a BVH animation of the upper-body skeleton.

Skeleton (:data:`BVH_JOINTS`; parents before children, End Sites last in
each chain)::

    Torso (ROOT, torso centre = root x of eq. 3; position + rotation channels)
      Chest (on the spine at shoulder height, rigid on the torso)
        Neck (the model's neck base, rigid)
          Head (the head pivot) -> End Site at the head centre
        LeftShoulder -> LeftElbow -> LeftWrist -> End Site at the hand tip
        RightShoulder -> RightElbow -> RightWrist -> End Site at the hand tip

Offsets come from the :class:`~mvpose.body.body_model.BodyModel` (joint
offsets, limb lengths, head and hand superquadrics), so the rest pose (all
channels 0) is the model's upright pose at (φt, θt) = (90°, 90°), everything
else 0: facing BVH +Z, arms hanging.

Axes: Y up, as most BVH files and animation tools expect.  BVH ``(X, Y, Z)``
= world ``(y, z, x)`` (:data:`WORLD_TO_BVH`, a proper rotation; the same
mapping as the TRC export), so the person faces BVH +Z at ψt = 0 and their
left is BVH +X.  Units: centimetres by default (``units="cm"``), or metres.

Channels: the root has ``Xposition Yposition Zposition``; every joint has
``Zrotation Xrotation Yrotation`` (degrees, intrinsic: ``R = Rz Rx Ry``, the
usual BVH order).  Each joint's rotation relative to its parent is the one
of the model (``docs/body_model.md``): torso ``R_t``, head
``R_t^T R_head = Rz(ψh) Ry(-φh)``, shoulder ``R_t^T R_shoulder``, elbow
``Ry(-θe)``, all expressed in BVH axes (``M R M^T``) and decomposed into Z-X-Y
Euler angles; Chest, Neck and the wrists have zero rotation (no DOF in
eq. 3).  Reading the file back gives the model's keypoints exactly (up to
float rounding): Torso = torso centre, Head End Site = head centre, the
shoulder, elbow and wrist joints.

A BVH has no missing frames: a frame without an estimate repeats the last
estimated pose (frames before the first estimate take the first one).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mvpose.atomic_files import write_text_atomic
from mvpose.body.body_model import BodyModel
from mvpose.export._rows import person_rows
from mvpose.motion.bvh import BvhClip, format_bvh
from mvpose.sequence.pose_table import PoseTable

#: BVH (X, Y, Z) = WORLD_TO_BVH @ world (x, y, z): X = y, Y = z, Z = x.
WORLD_TO_BVH = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
UNIT_SCALE = {"cm": 100.0, "m": 1.0}
ROTATION_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")

#: (name, parent index, has channels); End Sites have no channels.
BVH_JOINTS: tuple[tuple[str, int, bool], ...] = (
    ("Torso", -1, True),
    ("Chest", 0, True),
    ("Neck", 1, True),
    ("Head", 2, True),
    ("Head_End", 3, False),
    ("LeftShoulder", 1, True),
    ("LeftElbow", 5, True),
    ("LeftWrist", 6, True),
    ("LeftWrist_End", 7, False),
    ("RightShoulder", 1, True),
    ("RightElbow", 9, True),
    ("RightWrist", 10, True),
    ("RightWrist_End", 11, False),
)
#: BVH joint (or End Site) that sits on each keypoint of B (docs/contracts.md order).
KEYPOINT_JOINTS: tuple[str, ...] = (
    "Torso",
    "Head_End",
    "LeftShoulder",
    "LeftElbow",
    "LeftWrist",
    "RightShoulder",
    "RightElbow",
    "RightWrist",
)


def _rx(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(*a.shape, 3, 3)


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape(*a.shape, 3, 3)


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(*a.shape, 3, 3)


def euler_zxy(R: np.ndarray) -> np.ndarray:
    """(N, 3) angles (z, x, y) in radians with ``R = Rz(z) Rx(x) Ry(y)`` for rotations R (N, 3, 3).

    At gimbal lock (x = ±90°) y is set to 0 and z takes the whole turn.
    """
    R = np.asarray(R, dtype=np.float64)
    cx = np.hypot(R[:, 2, 0], R[:, 2, 2])  # |cos x|, accurate near the lock unlike cos(arcsin(.))
    x = np.arctan2(R[:, 2, 1], cx)
    lock = cx < 1e-7
    z = np.where(lock, np.arctan2(R[:, 1, 0], R[:, 0, 0]), np.arctan2(-R[:, 0, 1], R[:, 1, 1]))
    y = np.where(lock, 0.0, np.arctan2(-R[:, 2, 0], R[:, 2, 2]))
    return np.stack([z, x, y], axis=1)


def local_rotations(poses: np.ndarray) -> dict[str, np.ndarray]:
    """Per joint, (N, 3, 3) rotation relative to the parent joint, in the world axes of the model."""
    p = np.asarray(poses, dtype=np.float64)
    half = 0.5 * math.pi
    out = {"Torso": _rz(p[:, 2]) @ _ry(p[:, 1] - half) @ _rx(p[:, 0] - half)}
    out["Head"] = _rz(p[:, 4]) @ _ry(-p[:, 3])
    for side, name, d0 in ((1.0, "Left", 5), (-1.0, "Right", 9)):
        out[f"{name}Shoulder"] = _rz(-side * p[:, d0]) @ _rx(side * p[:, d0 + 1]) @ _rz(side * p[:, d0 + 2])
        out[f"{name}Elbow"] = _ry(-p[:, d0 + 3])
    return out


def skeleton_offsets(model: BodyModel) -> np.ndarray:
    """(J, 3) OFFSET of each :data:`BVH_JOINTS` entry in the model's torso axes, metres."""
    neck, head, l_sh, r_sh = (np.asarray(v, dtype=np.float64) for v in model.joint_offsets)
    chest = np.array([0.0, 0.0, 0.5 * (l_sh[2] + r_sh[2])])
    upper, lower = (float(v) for v in model.limb_lengths)
    hand = model.part_centres[5] - np.array([0.0, 0.0, model.sq_params[5][2]])
    hand_r = model.part_centres[8] - np.array([0.0, 0.0, model.sq_params[8][2]])
    return np.array(
        [
            [0.0, 0.0, 0.0],
            chest,
            neck - chest,
            head - neck,
            model.part_centres[2],
            l_sh - chest,
            [0.0, 0.0, -upper],
            [0.0, 0.0, -lower],
            hand,
            r_sh - chest,
            [0.0, 0.0, -upper],
            [0.0, 0.0, -lower],
            hand_r,
        ]
    )


def bvh_clip(
    model: BodyModel,
    table: PoseTable,
    frame_rate: float,
    *,
    person: int | None = None,
    units: str = "cm",
) -> BvhClip:
    """The :class:`~mvpose.motion.bvh.BvhClip` of one person's poses (layout in the module docstring)."""
    rate = float(frame_rate)
    if not (math.isfinite(rate) and rate > 0.0):
        raise ValueError(f"frame_rate must be > 0 frames per second, got {frame_rate!r}")
    if units not in UNIT_SCALE:
        raise ValueError(f"units must be one of {sorted(UNIT_SCALE)}, got {units!r}")
    scale = UNIT_SCALE[units]
    valid = np.isfinite(table.pose).all(axis=1) & np.isfinite(table.root).all(axis=1)
    _, rows = person_rows(table, valid, person)
    if (rows < 0).all():
        raise ValueError("the pose table has no frame with a complete pose and root: nothing to write to a BVH file")
    # Hold the last estimate over frames without one; leading gaps take the first.
    idx = np.where(rows >= 0, np.arange(rows.size), -1)
    idx = np.maximum.accumulate(idx)
    idx[idx < 0] = int(np.flatnonzero(rows >= 0)[0])
    rows = rows[idx]
    poses, roots = table.pose[rows], table.root[rows]

    M = WORLD_TO_BVH
    local = local_rotations(poses)
    n = poses.shape[0]
    names = [j[0] for j in BVH_JOINTS]
    channels, starts, cols = [], [], []
    col = 0
    for name, parent, has_channels in BVH_JOINTS:
        if not has_channels:
            channels.append(())
            starts.append(col)
            continue
        ch = (POSITION_CHANNELS if parent < 0 else ()) + ROTATION_CHANNELS
        channels.append(ch)
        starts.append(col)
        if parent < 0:
            cols.append(scale * roots @ M.T)
        rot = local.get(name)
        if rot is None:
            cols.append(np.zeros((n, 3)))
        else:
            cols.append(np.degrees(euler_zxy(M @ rot @ M.T)))
        col += len(ch)
    return BvhClip(
        joint_names=tuple(names),
        parents=np.array([j[1] for j in BVH_JOINTS], dtype=np.int64),
        offsets=scale * skeleton_offsets(model) @ M.T,
        channels=tuple(channels),
        channel_start=np.array(starts, dtype=np.int64),
        end_site=np.array([not j[2] for j in BVH_JOINTS], dtype=np.bool_),
        frame_time=1.0 / rate,
        motion=np.ascontiguousarray(np.concatenate(cols, axis=1)),
        source="<mvpose export>",
    )


def bvh_keypoints(clip: BvhClip, units: str = "cm") -> np.ndarray:
    """(F, 8, 3) keypoints B (world metres) of a clip written by :func:`write_bvh_export`."""
    if units not in UNIT_SCALE:
        raise ValueError(f"units must be one of {sorted(UNIT_SCALE)}, got {units!r}")
    pos = clip.world_positions()
    idx = [clip.joint_index(j) for j in KEYPOINT_JOINTS]
    return pos[:, idx] @ WORLD_TO_BVH / UNIT_SCALE[units]


def write_bvh_export(
    path: str | Path,
    model: BodyModel,
    table: PoseTable,
    frame_rate: float,
    *,
    person: int | None = None,
    units: str = "cm",
) -> Path:
    """Write one person's poses as a BVH file (see the module docstring); returns the path."""
    path = Path(path)
    return write_text_atomic(path, format_bvh(bvh_clip(model, table, frame_rate, person=person, units=units)))
