"""Numba kernels of the forward kinematics (§3.2, eq. 2) and its Jacobians.

Arrays in, arrays out; conventions are documented in
:mod:`mvpose.body.kinematics` and ``docs/body_model.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

HALF_PI = 0.5 * np.pi


@njit(cache=True, nogil=True)
def _rx(a):
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((3, 3))
    r[0, 0] = 1.0
    r[1, 1] = c
    r[1, 2] = -s
    r[2, 1] = s
    r[2, 2] = c
    return r


@njit(cache=True, nogil=True)
def _ry(a):
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((3, 3))
    r[1, 1] = 1.0
    r[0, 0] = c
    r[0, 2] = s
    r[2, 0] = -s
    r[2, 2] = c
    return r


@njit(cache=True, nogil=True)
def _rz(a):
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((3, 3))
    r[2, 2] = 1.0
    r[0, 0] = c
    r[0, 1] = -s
    r[1, 0] = s
    r[1, 1] = c
    return r


@njit(cache=True, nogil=True)
def _set_transform(out, rot, origin, centre):
    """out (4,4) = [rot | origin + rot @ centre]."""
    for i in range(3):
        acc = origin[i]
        for k in range(3):
            out[i, k] = rot[i, k]
            acc += rot[i, k] * centre[k]
        out[i, 3] = acc
        out[3, i] = 0.0
    out[3, 3] = 1.0


@njit(cache=True, nogil=True)
def _arm(pose, side, rt, origin, centres, limb_lengths, part0, dof0, transforms, keypoints, kp0, axes, pivots):
    """One arm. side = +1 (left) or -1 (right, the mirror image y -> -y)."""
    phi = pose[dof0]
    theta = pose[dof0 + 1]
    psi = pose[dof0 + 2]
    elbow = pose[dof0 + 3]
    # Left: R_s = Rz(-phi) Rx(theta) Rz(psi); right: mirrored, Rz(phi) Rx(-theta) Rz(-psi).
    a = rt @ _rz(-side * phi)
    b = a @ _rx(side * theta)
    rs = b @ _rz(side * psi)
    ez = np.array([0.0, 0.0, 1.0])
    ex = np.array([1.0, 0.0, 0.0])
    ey = np.array([0.0, 1.0, 0.0])
    axes[dof0] = -side * (rt @ ez)
    axes[dof0 + 1] = side * (a @ ex)
    axes[dof0 + 2] = side * (b @ ez)
    for j in range(3):
        pivots[dof0 + j] = origin
    keypoints[kp0] = origin
    _set_transform(transforms[part0], rs, origin, centres[part0])
    # Elbow: flexion about the upper arm's -y axis bends the forearm towards +x.
    down_upper = np.array([0.0, 0.0, -limb_lengths[0]])
    elbow_pos = origin + rs @ down_upper
    re = rs @ _ry(-elbow)
    axes[dof0 + 3] = -(rs @ ey)
    pivots[dof0 + 3] = elbow_pos
    keypoints[kp0 + 1] = elbow_pos
    _set_transform(transforms[part0 + 1], re, elbow_pos, centres[part0 + 1])
    down_lower = np.array([0.0, 0.0, -limb_lengths[1]])
    wrist = elbow_pos + re @ down_lower
    keypoints[kp0 + 2] = wrist
    _set_transform(transforms[part0 + 2], re, wrist, centres[part0 + 2])


@njit(cache=True, nogil=True)
def forward_kinematics_one(pose, root, centres, joint_offsets, limb_lengths, transforms, keypoints, axes, pivots):
    """Forward kinematics of one pose (13,) rad, root (3,) m, into preallocated outputs.

    transforms (P,4,4): superquadric-local -> world; keypoints (8,3); axes/pivots (13,3).
    """
    # Torso: R_t = Rz(psi_t) Ry(theta_t - 90deg) Rx(phi_t - 90deg); upright at (90, 90).
    a = _rz(pose[2])
    b = a @ _ry(pose[1] - HALF_PI)
    rt = b @ _rx(pose[0] - HALF_PI)
    ez = np.array([0.0, 0.0, 1.0])
    ex = np.array([1.0, 0.0, 0.0])
    ey = np.array([0.0, 1.0, 0.0])
    axes[2] = ez
    axes[1] = a @ ey
    axes[0] = b @ ex
    for j in range(3):
        pivots[j] = root
    _set_transform(transforms[0], rt, root, centres[0])
    keypoints[0] = root
    # Neck: rigid on the torso.
    neck_base = root + rt @ joint_offsets[0]
    _set_transform(transforms[1], rt, neck_base, centres[1])
    # Head: R_h = R_t Rz(psi_h) Ry(-phi_h) about the head pivot (phi_h < 0 looks down).
    head_pivot = root + rt @ joint_offsets[1]
    ha = rt @ _rz(pose[4])
    rh = ha @ _ry(-pose[3])
    axes[4] = rt @ ez
    axes[3] = -(ha @ ey)
    pivots[3] = head_pivot
    pivots[4] = head_pivot
    _set_transform(transforms[2], rh, head_pivot, centres[2])
    for i in range(3):
        keypoints[1, i] = transforms[2, i, 3]
    # Arms.
    l_sh = root + rt @ joint_offsets[2]
    r_sh = root + rt @ joint_offsets[3]
    _arm(pose, 1.0, rt, l_sh, centres, limb_lengths, 3, 5, transforms, keypoints, 2, axes, pivots)
    _arm(pose, -1.0, rt, r_sh, centres, limb_lengths, 6, 9, transforms, keypoints, 5, axes, pivots)


@njit(cache=True, nogil=True, parallel=True)
def forward_kinematics_batch(poses, roots, centres, joint_offsets, limb_lengths, transforms, keypoints, axes, pivots):
    """Batch of N poses; each iteration writes only its own slice."""
    for n in prange(poses.shape[0]):
        forward_kinematics_one(
            poses[n],
            roots[n],
            centres,
            joint_offsets,
            limb_lengths,
            transforms[n],
            keypoints[n],
            axes[n],
            pivots[n],
        )


@njit(cache=True, nogil=True)
def forward_kinematics_serial(poses, roots, centres, joint_offsets, limb_lengths, transforms, keypoints, axes, pivots):
    """As :func:`forward_kinematics_batch` on one thread (no thread-pool start-up for small N)."""
    for n in range(poses.shape[0]):
        forward_kinematics_one(
            poses[n],
            roots[n],
            centres,
            joint_offsets,
            limb_lengths,
            transforms[n],
            keypoints[n],
            axes[n],
            pivots[n],
        )


@njit(cache=True, nogil=True)
def point_jacobian_into(p, part, axes, pivots, dof_part_mask, J_out):
    """Fill J_out (3,16) = d p / d(pi, x) for a world point p rigidly attached to ``part``.

    Each Euler angle is a revolute joint about a world axis through a pivot,
    so column j is axis_j x (p - pivot_j) when angle j moves the part (eq. 12's
    J_H zeta); the last three columns are the identity (root translation).
    """
    for j in range(16):
        for i in range(3):
            J_out[i, j] = 0.0
    for j in range(13):
        if dof_part_mask[j, part]:
            dx = p[0] - pivots[j, 0]
            dy = p[1] - pivots[j, 1]
            dz = p[2] - pivots[j, 2]
            ax, ay, az = axes[j, 0], axes[j, 1], axes[j, 2]
            J_out[0, j] = ay * dz - az * dy
            J_out[1, j] = az * dx - ax * dz
            J_out[2, j] = ax * dy - ay * dx
    J_out[0, 13] = 1.0
    J_out[1, 14] = 1.0
    J_out[2, 15] = 1.0


@njit(cache=True, nogil=True)
def point_jacobians(points, parts, axes, pivots, dof_part_mask):
    """(M,3,16) Jacobians of M world points attached to ``parts`` (M,)."""
    out = np.zeros((points.shape[0], 3, 16))
    for m in range(points.shape[0]):
        point_jacobian_into(points[m], parts[m], axes, pivots, dof_part_mask, out[m])
    return out
