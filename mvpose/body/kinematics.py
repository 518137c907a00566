"""Forward kinematics of the 13-DOF upper body (§3.2, eqs. 2–3) and analytic Jacobians.

Frames (world: metres, +Z up).  The torso frame has x forward (the way the
person faces), y to the person's left, z up along the spine.  Joint angles,
in radians, in the order of eq. 3:

* torso ``R_t = Rz(ψt) · Ry(θt − 90°) · Rx(φt − 90°)``: ψt turns about the
  world vertical, θt − 90° bends forward (+) / back, φt − 90° leans to the
  person's right (+) / left; upright is (φt, θt) = (90°, 90°), as Table 5's
  ranges imply.
* head ``R_h = R_t · Rz(ψh) · Ry(−φh)`` about the head pivot: ψh turns to the
  left (+), φh < 0 looks down.
* left shoulder ``R_s = R_t · Rz(−φs) · Rx(θs) · Rz(ψs)``: the arm hangs along
  −z at θs = 0; θs raises it (elevation), φs swings the raised arm from the
  side (0°) to the front (90°) and across the body (> 90°); ψs twists the upper
  arm about its own axis.  Right shoulder: the mirror image,
  ``R_t · Rz(φs) · Rx(−θs) · Rz(−ψs)``, so equal angles give mirror poses.
* elbow ``R_e = R_s · Ry(−θe)``: flexion, θe = 0 straight; at ψs = 0 the
  forearm bends forward.

Each elementary rotation is a revolute joint about a world axis through a
pivot, so the Jacobian of any point rigidly attached to a part is
``axis × (p − pivot)`` per angle, plus the identity for the root x
(:func:`point_jacobians`).  Columns are ordered (π, x): 16 in all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpose.body import _kinematics_kernels as _k
from mvpose.body.body_model import KEYPOINT_PART, N_ANGLES, BodyModel

#: Batches at least this large use the multi-threaded kernel.
PARALLEL_MIN_POSES = 256


@dataclass(frozen=True, eq=False)
class ForwardKinematics:
    """Result of :func:`forward_kinematics` for N poses.

    part_transforms : (N, P, 4, 4) superquadric-local -> world.
    keypoints : (N, 8, 3) the set B of eq. 7, world metres.
    dof_axes, dof_pivots : (N, 13, 3) world axis and pivot of each joint angle.
    """

    part_transforms: np.ndarray
    keypoints: np.ndarray
    dof_axes: np.ndarray
    dof_pivots: np.ndarray


def as_pose_batch(poses, roots) -> tuple[np.ndarray, np.ndarray]:
    """Validate and convert poses (N,13)/(13,) rad and roots (N,3)/(3,) m to contiguous float64."""
    p = np.ascontiguousarray(np.atleast_2d(np.asarray(poses, dtype=np.float64)))
    r = np.ascontiguousarray(np.atleast_2d(np.asarray(roots, dtype=np.float64)))
    if p.ndim != 2 or p.shape[1] != N_ANGLES:
        raise ValueError(f"poses must have shape (N, 13) (eq. 3 order, radians); got {np.shape(poses)}")
    if r.shape != (p.shape[0], 3):
        raise ValueError(f"roots must have shape (N, 3) matching {p.shape[0]} poses; got {np.shape(roots)}")
    if not (np.isfinite(p).all() and np.isfinite(r).all()):
        raise ValueError("poses and roots must be finite (no NaN or inf)")
    return p, r


def forward_kinematics(model: BodyModel, poses, roots) -> ForwardKinematics:
    """Part transforms, keypoints and joint axes for a batch of poses (eq. 2 along the chains)."""
    p, r = as_pose_batch(poses, roots)
    n, n_parts = p.shape[0], model.n_parts
    transforms = np.empty((n, n_parts, 4, 4))
    keypoints = np.empty((n, 8, 3))
    axes = np.empty((n, N_ANGLES, 3))
    pivots = np.empty((n, N_ANGLES, 3))
    kernel = _k.forward_kinematics_batch if n >= PARALLEL_MIN_POSES else _k.forward_kinematics_serial
    kernel(
        p,
        r,
        model.part_centres,
        model.joint_offsets,
        model.limb_lengths,
        transforms,
        keypoints,
        axes,
        pivots,
    )
    return ForwardKinematics(transforms, keypoints, axes, pivots)


def keypoints(model: BodyModel, poses, roots) -> np.ndarray:
    """(N, 8, 3) keypoints B (torso centre, head centre, shoulders, elbows, wrists), metres."""
    p, r = as_pose_batch(poses, roots)
    if p.shape[0] < PARALLEL_MIN_POSES:
        return forward_kinematics(model, p, r).keypoints
    out = np.empty((p.shape[0], 8, 3))
    # The same values as forward_kinematics, from only the rotation columns the keypoints need.
    _k.keypoints_batch(p, r, model.part_centres, model.joint_offsets, model.limb_lengths, out)
    return out


def transform_points(part_transforms: np.ndarray, parts, local_points) -> np.ndarray:
    """World positions (M,3) of superquadric-local points (M,3) on ``parts`` (M,) of one pose."""
    parts = np.asarray(parts, dtype=np.int64)
    local = np.asarray(local_points, dtype=np.float64)
    t = part_transforms[parts]
    return np.einsum("mij,mj->mi", t[:, :3, :3], local) + t[:, :3, 3]


def point_jacobians(model: BodyModel, fk: ForwardKinematics, index: int, parts, world_points) -> np.ndarray:
    """(M, 3, 16) d p / d(π, x) of world points rigidly attached to ``parts`` of pose ``index``."""
    pts = np.ascontiguousarray(world_points, dtype=np.float64).reshape(-1, 3)
    prt = np.ascontiguousarray(parts, dtype=np.int64).reshape(-1)
    if prt.shape[0] != pts.shape[0]:
        raise ValueError("parts and world_points must have the same length")
    if prt.size and (prt.min() < 0 or prt.max() >= model.n_parts):
        raise ValueError(f"part indices must lie in [0, {model.n_parts})")
    return _k.point_jacobians(
        pts,
        prt,
        np.ascontiguousarray(fk.dof_axes[index]),
        np.ascontiguousarray(fk.dof_pivots[index]),
        model.dof_part_mask,
    )


def keypoint_jacobians(model: BodyModel, poses, roots) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints (N,8,3) and their Jacobians (N,8,3,16) w.r.t. (π, x)."""
    fk = forward_kinematics(model, poses, roots)
    jac = np.empty((*fk.keypoints.shape[:2], 3, 16))
    for n in range(fk.keypoints.shape[0]):
        jac[n] = point_jacobians(model, fk, n, KEYPOINT_PART, fk.keypoints[n])
    return fk.keypoints, jac
