"""Synthetic 2D detections: known 3D keypoints projected into the cameras (for tests and pipeline checks).

A pose table gives only the keypoints B (torso and head centres, shoulders,
elbows, wrists); :func:`joints_from_keypoints` completes them to the joints the
triangulation uses such that :mod:`mvpose.keypoints2d.triangulate` gives the
keypoints B back exactly: the hips are the shoulders mirrored through the
torso centre (left hip = 2 torso centre - right shoulder, and so on), so the
mean of shoulders and hips is the torso centre; the ears sit ``ear_offset_m``
either side of the head centre along the shoulder line, so their midpoint is
the head centre.  Nose and eyes are left out (not detected).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.keypoints2d.skeletons import JOINTS, KeypointError, Skeleton
from mvpose.sequence.pose_table import KEYPOINT_NAMES

_B = {name: i for i, name in enumerate(KEYPOINT_NAMES)}


def joints_from_keypoints(keypoints: np.ndarray, ear_offset_m: float = 0.08) -> np.ndarray:
    """(F, 8, 3) keypoints B (world m) -> (F, J, 3) joints in :data:`JOINTS` order (module docstring); NaN
    for the joints not made (nose, eyes) and where the keypoints are unknown."""
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim != 3 or kp.shape[1:] != (len(KEYPOINT_NAMES), 3):
        raise KeypointError(f"keypoints must have shape (F, {len(KEYPOINT_NAMES)}, 3), got {kp.shape}")
    out = np.full((kp.shape[0], len(JOINTS), 3), np.nan)
    j = {name: i for i, name in enumerate(JOINTS)}
    for name in KEYPOINT_NAMES[2:]:
        out[:, j[name]] = kp[:, _B[name]]
    torso, head = kp[:, _B["torso_center"]], kp[:, _B["head_center"]]
    l_sh, r_sh = kp[:, _B["l_shoulder"]], kp[:, _B["r_shoulder"]]
    out[:, j["l_hip"]] = 2.0 * torso - r_sh
    out[:, j["r_hip"]] = 2.0 * torso - l_sh
    across = l_sh - r_sh
    across /= np.linalg.norm(across, axis=1, keepdims=True)
    out[:, j["l_ear"]] = head + ear_offset_m * across
    out[:, j["r_ear"]] = head - ear_offset_m * across
    return out


def project_joints_to_detections(
    cameras: Sequence[PinholeCamera],
    joints: np.ndarray,
    skeleton: Skeleton,
    *,
    confidence: float = 0.9,
    noise_px: float = 0.0,
    rng: np.random.Generator | None = None,
) -> list[np.ndarray]:
    """Per camera, the detections (F, 1, K, 3) of world ``joints`` (F, J, 3) in the ``skeleton``'s layout.

    Each joint is projected (distortion included), plus Gaussian noise of ``noise_px`` per axis, with
    ``confidence``; keypoints the skeleton has but ``joints`` lacks (NaN), and joints behind the camera or
    outside its image, are missing (NaN, c = 0).
    """
    pts = np.asarray(joints, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[1:] != (len(JOINTS), 3):
        raise KeypointError(f"joints must have shape (F, {len(JOINTS)}, 3), got {pts.shape}")
    rng = rng or np.random.default_rng(0)
    idx = skeleton.joint_indices()
    out = []
    for cam in cameras:
        det = np.full((pts.shape[0], 1, skeleton.n_keypoints, 3), np.nan)
        det[..., 2] = 0.0
        known = np.isfinite(pts).all(axis=-1)
        front = np.zeros_like(known)
        front[known] = cam.depth(pts[known]) > 0.0
        px = np.full((*pts.shape[:2], 2), np.nan)
        px[front] = cam.project(pts[front])
        if noise_px > 0.0:
            px = px + rng.normal(0.0, noise_px, px.shape)
        seen = front & cam.in_image(np.nan_to_num(px, nan=-1e9))
        for jj, k in enumerate(idx):
            if k < 0:
                continue
            rows = seen[:, jj]
            det[rows, 0, k, :2] = px[rows, jj]
            det[rows, 0, k, 2] = confidence
        out.append(det)
    return out
