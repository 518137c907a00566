"""Rodrigues rotation vectors <-> rotation matrices (numpy, no OpenCV import).

Same convention as ``cv2.Rodrigues``: the vector's direction is the rotation
axis and its norm the angle in radians (right-hand rule).  Kept in numpy so
that importing :mod:`mvpose.cameras` does not import OpenCV.
"""

from __future__ import annotations

import numpy as np


def rodrigues_to_matrix(rvec: np.ndarray) -> np.ndarray:
    """Rotation matrix (3,3) of a Rodrigues vector (3,) (radians)."""
    r = np.asarray(rvec, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(r))
    if theta < np.finfo(np.float64).eps:
        return np.eye(3)
    k = r / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    c = np.cos(theta)
    return c * np.eye(3) + (1.0 - c) * np.outer(k, k) + np.sin(theta) * kx


def matrix_to_rodrigues(R: np.ndarray) -> np.ndarray:
    """Rodrigues vector (3,) of a rotation matrix (3,3); angle in [0, pi].

    Uses theta = atan2(|v|, (tr R - 1)/2) with v the axial vector of the
    antisymmetric part, and for angles above pi/2 takes the axis from the
    symmetric part (accurate up to theta = pi, where v vanishes).
    """
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = float(np.linalg.norm(v))
    c = float(np.clip((np.trace(R) - 1.0) * 0.5, -1.0, 1.0))
    theta = float(np.arctan2(s, c))
    if c > 0.0:
        factor = theta / s if s > 1e-12 else 1.0 + s * s / 6.0
        return v * factor
    B = 0.5 * (R + R.T) - c * np.eye(3)  # = (1 - c) k k^T
    i = int(np.argmax(np.diag(B)))
    k = B[:, i] / np.linalg.norm(B[:, i])
    if float(k @ v) < 0.0:
        k = -k
    return theta * k
