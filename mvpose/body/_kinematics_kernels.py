"""Numba kernels of the forward kinematics (§3.2, eq. 2) and its Jacobians.

Arrays in, arrays out; conventions are documented in
:mod:`mvpose.body.kinematics` and ``docs/body_model.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

HALF_PI = 0.5 * np.pi


# The 3×3 algebra is written out with scalar loops into caller-owned scratch: numba's ``@`` on tiny
# matrices calls BLAS and every helper used to allocate, which made one pose cost about 5 µs.


@njit(cache=True, nogil=True, inline="always")
def _rot(axis, a, out):
    """out (3,3) = rotation by ``a`` rad about the x (0), y (1) or z (2) axis."""
    c, s = np.cos(a), np.sin(a)
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.0
    if axis == 0:
        out[0, 0] = 1.0
        out[1, 1] = c
        out[1, 2] = -s
        out[2, 1] = s
        out[2, 2] = c
    elif axis == 1:
        out[1, 1] = 1.0
        out[0, 0] = c
        out[0, 2] = s
        out[2, 0] = -s
        out[2, 2] = c
    else:
        out[2, 2] = 1.0
        out[0, 0] = c
        out[0, 1] = -s
        out[1, 0] = s
        out[1, 1] = c


@njit(cache=True, nogil=True, inline="always")
def _matmul(a, b, out):
    """out (3,3) = a @ b (``out`` must not alias ``a`` or ``b``)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=True, nogil=True, inline="always")
def _rotate_into(a, axis, angle, tmp, out):
    """out = a @ R_axis(angle)."""
    _rot(axis, angle, tmp)
    _matmul(a, tmp, out)


@njit(cache=True, nogil=True, inline="always")
def _column(m, j, scale, out):
    """out (3,) = scale · m[:, j] (m @ e_j)."""
    for i in range(3):
        out[i] = scale * m[i, j]


@njit(cache=True, nogil=True, inline="always")
def _affine(origin, m, v, out):
    """out (3,) = origin + m @ v."""
    for i in range(3):
        out[i] = origin[i] + m[i, 0] * v[0] + m[i, 1] * v[1] + m[i, 2] * v[2]


@njit(cache=True, nogil=True, inline="always")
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
def _arm(pose, side, rt, origin, centres, limb_lengths, part0, dof0, transforms, keypoints, kp0, axes, pivots, m3):
    """One arm. side = +1 (left) or -1 (right, the mirror image y -> -y); ``m3`` (5,3,3) scratch."""
    tmp, a, b, rs, re = m3[0], m3[1], m3[2], m3[3], m3[4]
    # Left: R_s = Rz(-phi) Rx(theta) Rz(psi); right: mirrored, Rz(phi) Rx(-theta) Rz(-psi).
    _rotate_into(rt, 2, -side * pose[dof0], tmp, a)
    _rotate_into(a, 0, side * pose[dof0 + 1], tmp, b)
    _rotate_into(b, 2, side * pose[dof0 + 2], tmp, rs)
    _column(rt, 2, -side, axes[dof0])
    _column(a, 0, side, axes[dof0 + 1])
    _column(b, 2, side, axes[dof0 + 2])
    for j in range(3):
        pivots[dof0 + j] = origin
    keypoints[kp0] = origin
    _set_transform(transforms[part0], rs, origin, centres[part0])
    # Elbow: flexion about the upper arm's -y axis bends the forearm towards +x.
    elbow_pos = keypoints[kp0 + 1]
    for i in range(3):
        elbow_pos[i] = origin[i] - rs[i, 2] * limb_lengths[0]
    _rotate_into(rs, 1, -pose[dof0 + 3], tmp, re)
    _column(rs, 1, -1.0, axes[dof0 + 3])
    pivots[dof0 + 3] = elbow_pos
    _set_transform(transforms[part0 + 1], re, elbow_pos, centres[part0 + 1])
    wrist = keypoints[kp0 + 2]
    for i in range(3):
        wrist[i] = elbow_pos[i] - re[i, 2] * limb_lengths[1]
    _set_transform(transforms[part0 + 2], re, wrist, centres[part0 + 2])


@njit(cache=True, nogil=True)
def forward_kinematics_into(
    pose, root, centres, joint_offsets, limb_lengths, transforms, keypoints, axes, pivots, m3, v3
):
    """:func:`forward_kinematics_one` with caller-owned scratch ``m3`` (5,3,3) and ``v3`` (3,3): no allocation."""
    tmp, a, b, rt = m3[0], m3[1], m3[2], m3[3]
    # Torso: R_t = Rz(psi_t) Ry(theta_t - 90deg) Rx(phi_t - 90deg); upright at (90, 90).
    _rot(2, pose[2], a)
    _rotate_into(a, 1, pose[1] - HALF_PI, tmp, b)
    _rotate_into(b, 0, pose[0] - HALF_PI, tmp, rt)
    for i in range(3):
        axes[2, i] = 0.0
    axes[2, 2] = 1.0
    _column(a, 1, 1.0, axes[1])
    _column(b, 0, 1.0, axes[0])
    for j in range(3):
        pivots[j] = root
    _set_transform(transforms[0], rt, root, centres[0])
    keypoints[0] = root
    # Neck: rigid on the torso.
    neck_base = v3[0]
    _affine(root, rt, joint_offsets[0], neck_base)
    _set_transform(transforms[1], rt, neck_base, centres[1])
    # Head: R_h = R_t Rz(psi_h) Ry(-phi_h) about the head pivot (phi_h < 0 looks down).
    head_pivot = pivots[3]
    _affine(root, rt, joint_offsets[1], head_pivot)
    pivots[4] = head_pivot
    ha, rh = m3[1], m3[2]  # a and b are no longer needed
    _rotate_into(rt, 2, pose[4], tmp, ha)
    _rotate_into(ha, 1, -pose[3], tmp, rh)
    _column(rt, 2, 1.0, axes[4])
    _column(ha, 1, -1.0, axes[3])
    _set_transform(transforms[2], rh, head_pivot, centres[2])
    for i in range(3):
        keypoints[1, i] = transforms[2, i, 3]
    # Arms (the torso rotation moves out of the scratch the arms use).
    rt_keep = v3  # (3,3): v3 rows are free again once the neck is placed
    for i in range(3):
        for j in range(3):
            rt_keep[i, j] = rt[i, j]
    l_sh = keypoints[2]
    r_sh = keypoints[5]
    _affine(root, rt_keep, joint_offsets[2], l_sh)
    _affine(root, rt_keep, joint_offsets[3], r_sh)
    _arm(pose, 1.0, rt_keep, l_sh, centres, limb_lengths, 3, 5, transforms, keypoints, 2, axes, pivots, m3)
    _arm(pose, -1.0, rt_keep, r_sh, centres, limb_lengths, 6, 9, transforms, keypoints, 5, axes, pivots, m3)


@njit(cache=True, nogil=True)
def forward_kinematics_one(pose, root, centres, joint_offsets, limb_lengths, transforms, keypoints, axes, pivots):
    """Forward kinematics of one pose (13,) rad, root (3,) m, into preallocated outputs.

    transforms (P,4,4): superquadric-local -> world; keypoints (8,3); axes/pivots (13,3).
    """
    forward_kinematics_into(
        pose, root, centres, joint_offsets, limb_lengths, transforms, keypoints, axes, pivots,
        np.empty((5, 3, 3)), np.empty((3, 3)),
    )  # fmt: skip


#: Poses per task of the parallel batch kernels (the scratch is allocated once per task).
_CHUNK = 256


@njit(cache=True, nogil=True, parallel=True)
def forward_kinematics_batch(poses, roots, centres, joint_offsets, limb_lengths, transforms, keypoints, axes, pivots):
    """Batch of N poses; each iteration writes only its own slice."""
    n = poses.shape[0]
    for c in prange((n + _CHUNK - 1) // _CHUNK):
        m3 = np.empty((5, 3, 3))
        v3 = np.empty((3, 3))
        for k in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            forward_kinematics_into(
                poses[k], roots[k], centres, joint_offsets, limb_lengths,
                transforms[k], keypoints[k], axes[k], pivots[k], m3, v3,
            )  # fmt: skip


@njit(cache=True, nogil=True)
def forward_kinematics_serial(poses, roots, centres, joint_offsets, limb_lengths, transforms, keypoints, axes, pivots):
    """As :func:`forward_kinematics_batch` on one thread (no thread-pool start-up for small N)."""
    m3 = np.empty((5, 3, 3))
    v3 = np.empty((3, 3))
    for n in range(poses.shape[0]):
        forward_kinematics_into(
            poses[n], roots[n], centres, joint_offsets, limb_lengths,
            transforms[n], keypoints[n], axes[n], pivots[n], m3, v3,
        )  # fmt: skip


@njit(cache=True, nogil=True, inline="always")
def _arm_keypoints(pose, side, r00, r01, r02, r10, r11, r12, r20, r21, r22, sh, limb_lengths, dof0, out, kp0):
    """Elbow and wrist of one arm (:func:`_arm`'s arithmetic, only the columns the keypoints need)."""
    c0, s0 = np.cos(-side * pose[dof0]), np.sin(-side * pose[dof0])
    c1, s1 = np.cos(side * pose[dof0 + 1]), np.sin(side * pose[dof0 + 1])
    c2, s2 = np.cos(side * pose[dof0 + 2]), np.sin(side * pose[dof0 + 2])
    c3, s3 = np.cos(-pose[dof0 + 3]), np.sin(-pose[dof0 + 3])
    rows = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
    for i in range(3):
        rt0, rt1, rt2 = rows[i]
        # a = R_t Rz(-side phi): its columns 0, 1, 2.
        a0 = rt0 * c0 + rt1 * s0
        a1 = rt0 * (-s0) + rt1 * c0
        a2 = rt2
        # b = a Rx(side theta): columns 1, 2 (column 0 is a's).
        b1 = a1 * c1 + a2 * s1
        b2 = a1 * (-s1) + a2 * c1
        # R_s = b Rz(side psi): column 0 (column 2 is b's).
        rs0 = a0 * c2 + b1 * s2
        rs2 = b2
        elbow = sh[i] - rs2 * limb_lengths[0]
        # R_e = R_s Ry(-flexion): column 2.
        re2 = rs0 * s3 + rs2 * c3
        out[kp0, i] = sh[i]
        out[kp0 + 1, i] = elbow
        out[kp0 + 2, i] = elbow - re2 * limb_lengths[1]


@njit(cache=True, nogil=True)
def keypoints_into(pose, root, centres, joint_offsets, limb_lengths, out):
    """The keypoints (8, 3) of :func:`forward_kinematics_into`, from only the rotation columns they need.

    The same products in the same order; the terms the full chain multiplies by a rotation's exact 0 or 1
    are left out, which changes no value (at most the sign of a zero).  No scratch, no transforms.
    """
    # Torso: R_t = Rz(psi_t) Ry(theta_t - 90deg) Rx(phi_t - 90deg).
    cz, sz = np.cos(pose[2]), np.sin(pose[2])
    cy, sy = np.cos(pose[1] - HALF_PI), np.sin(pose[1] - HALF_PI)
    cx, sx = np.cos(pose[0] - HALF_PI), np.sin(pose[0] - HALF_PI)
    # b = Rz Ry, rows (Rz has rows (c, -s, 0), (s, c, 0), (0, 0, 1)).
    b00, b01, b02 = cz * cy, -sz, cz * sy
    b10, b11, b12 = sz * cy, cz, sz * sy
    b20, b21, b22 = -sy, 0.0, cy
    # R_t = b Rx.
    r00, r01, r02 = b00, b01 * cx + b02 * sx, b01 * (-sx) + b02 * cx
    r10, r11, r12 = b10, b11 * cx + b12 * sx, b11 * (-sx) + b12 * cx
    r20, r21, r22 = b20, b21 * cx + b22 * sx, b21 * (-sx) + b22 * cx
    rows = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
    # Head: R_h = R_t Rz(psi_h) Ry(-phi_h) about the head pivot; its keypoint is the head part's centre.
    ch, sh_ = np.cos(pose[4]), np.sin(pose[4])
    cn, sn = np.cos(-pose[3]), np.sin(-pose[3])
    hc = centres[2]
    for i in range(3):
        rt0, rt1, rt2 = rows[i]
        out[0, i] = root[i]
        pivot = root[i] + rt0 * joint_offsets[1, 0] + rt1 * joint_offsets[1, 1] + rt2 * joint_offsets[1, 2]
        ha0 = rt0 * ch + rt1 * sh_
        ha1 = rt0 * (-sh_) + rt1 * ch
        ha2 = rt2
        rh0 = ha0 * cn + ha2 * (-sn)
        rh2 = ha0 * sn + ha2 * cn
        acc = pivot
        acc += rh0 * hc[0]
        acc += ha1 * hc[1]
        acc += rh2 * hc[2]
        out[1, i] = acc
    left = np.empty(3)
    right = np.empty(3)
    for i in range(3):
        rt0, rt1, rt2 = rows[i]
        left[i] = root[i] + rt0 * joint_offsets[2, 0] + rt1 * joint_offsets[2, 1] + rt2 * joint_offsets[2, 2]
        right[i] = root[i] + rt0 * joint_offsets[3, 0] + rt1 * joint_offsets[3, 1] + rt2 * joint_offsets[3, 2]
    _arm_keypoints(pose, 1.0, r00, r01, r02, r10, r11, r12, r20, r21, r22, left, limb_lengths, 5, out, 2)
    _arm_keypoints(pose, -1.0, r00, r01, r02, r10, r11, r12, r20, r21, r22, right, limb_lengths, 9, out, 5)


@njit(cache=True, nogil=True, parallel=True)
def keypoints_batch(poses, roots, centres, joint_offsets, limb_lengths, keypoints):
    """Only the keypoints (N, 8, 3) of N poses (:func:`keypoints_into`: no transforms, no joint axes)."""
    n = poses.shape[0]
    for c in prange((n + _CHUNK - 1) // _CHUNK):
        for k in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            keypoints_into(poses[k], roots[k], centres, joint_offsets, limb_lengths, keypoints[k])


@njit(cache=True, nogil=True)
def keypoints_serial(poses, roots, centres, joint_offsets, limb_lengths, keypoints):
    """:func:`keypoints_batch` on the calling thread, for small batches, where a parallel kernel's start costs
    more than it saves (the arm search's)."""
    for k in range(poses.shape[0]):
        keypoints_into(poses[k], roots[k], centres, joint_offsets, limb_lengths, keypoints[k])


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
