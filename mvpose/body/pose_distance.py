"""Pose distance d_x of eq. 7: mean Euclidean distance over the keypoints B, in centimetres."""

from __future__ import annotations

import numpy as np

from mvpose.body.body_model import BodyModel
from mvpose.body.kinematics import keypoints


def keypoint_distance_cm(kp_a, kp_b) -> np.ndarray:
    """Eq. 7 from keypoints: (..., 8, 3) metres -> (...) mean distance in cm."""
    a = np.asarray(kp_a, dtype=np.float64)
    b = np.asarray(kp_b, dtype=np.float64)
    if a.shape[-2:] != (8, 3) or b.shape[-2:] != (8, 3):
        raise ValueError(f"keypoints must have shape (..., 8, 3); got {a.shape} and {b.shape}")
    return 100.0 * np.linalg.norm(a - b, axis=-1).mean(axis=-1)


def pose_distance_cm(model: BodyModel, poses_a, roots_a, poses_b, roots_b) -> np.ndarray:
    """d_x(π1, π2) of eq. 7 for batches of (π, x) pairs, in cm (N,)."""
    return keypoint_distance_cm(keypoints(model, poses_a, roots_a), keypoints(model, poses_b, roots_b))


def pose_distance_matrix_cm(model: BodyModel, poses_a, poses_b) -> np.ndarray:
    """(Na, Nb) eq. 7 distances between root-aligned poses (root at the origin), cm.

    Used for non-maximum suppression of poses from one exemplar, where only the
    articulation matters.
    """
    pa = np.atleast_2d(poses_a)
    pb = np.atleast_2d(poses_b)
    ka = keypoints(model, pa, np.zeros((pa.shape[0], 3)))
    kb = keypoints(model, pb, np.zeros((pb.shape[0], 3)))
    return keypoint_distance_cm(ka[:, None], kb[None, :])
