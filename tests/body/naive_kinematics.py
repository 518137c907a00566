"""Slow, obviously-correct forward kinematics with scipy rotations (reference for the kernels)."""

import numpy as np
from scipy.spatial.transform import Rotation


def _h(rot, origin):
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = origin
    return t


def naive_forward_kinematics(model, pose, root):
    """Returns (P,4,4) part transforms and (8,3) keypoints for one pose, via 4x4 chains (eq. 2)."""
    phi_t, theta_t, psi_t, phi_h, psi_h = pose[:5]
    rt = Rotation.from_euler("ZYX", [psi_t, theta_t - np.pi / 2, phi_t - np.pi / 2]).as_matrix()
    h_torso = _h(rt, root)
    c = model.part_centres
    j = model.joint_offsets
    l_ua, l_la = model.limb_lengths

    def trans(v):
        return _h(np.eye(3), v)

    parts = [h_torso @ trans(c[0]), h_torso @ trans(j[0]) @ trans(c[1])]
    h_head = h_torso @ trans(j[1]) @ _h(Rotation.from_euler("ZY", [psi_h, -phi_h]).as_matrix(), 0)
    parts.append(h_head @ trans(c[2]))
    kps = [h_torso[:3, 3], (h_head @ trans(c[2]))[:3, 3]]
    for side, off, dof, base in ((1, j[2], 5, 3), (-1, j[3], 9, 6)):
        phi, theta, psi, el = pose[dof : dof + 4]
        rs = Rotation.from_euler("ZXZ", [-side * phi, side * theta, side * psi]).as_matrix()
        h_sh = h_torso @ trans(off) @ _h(rs, 0)
        h_el = h_sh @ trans([0, 0, -l_ua]) @ _h(Rotation.from_euler("Y", -el).as_matrix(), 0)
        h_wr = h_el @ trans([0, 0, -l_la])
        parts += [h_sh @ trans(c[base]), h_el @ trans(c[base + 1]), h_wr @ trans(c[base + 2])]
        kps += [h_sh[:3, 3], h_el[:3, 3], h_wr[:3, 3]]
    return np.array(parts), np.array(kps)
