"""Numba kernel of the local pose optimisation (§3.6.3, eqs. 10–15): the whole descent of one hypothesis.

One call runs every iteration of :func:`mvpose.estimate.local_optimisation.optimise_pose`: forward
kinematics, rim extraction every ``rim_every`` iterations, D_C and its gradient (eqs. 10–12), the
step-size update (eqs. 13–15) with the trust limit and the angle bounds, and the final re-scoring of
the kept best with its own rims.  Doing it in one kernel removes about 0.1 ms of Python per iteration
and lets hypotheses run on threads without the GIL.  The building blocks are the kernels the
pure-Python layer calls (:mod:`mvpose.body._kinematics_kernels`, :mod:`mvpose.render._rim_kernels`,
:mod:`mvpose.render._chamfer_kernels`).  No kernel compiles at import time.

Cameras come stacked: ``ortho`` (C,) bool, ``R`` (C, 3, 3), ``t`` (C, 3), ``intr`` (C, 5) =
(fx, fy, cx, cy, scale), ``dist`` (C, 5), ``eye`` (C, 3) the camera centre (pinhole) or the viewing
direction (orthographic); ``dts`` a tuple of C float32 (H, W) distance transforms (one per camera).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mvpose.body._kinematics_kernels import forward_kinematics_into
from mvpose.render._chamfer_kernels import chamfer_camera, reduce_gradient
from mvpose.render._rim_kernels import rim_vertices_kernel


@njit(cache=True, nogil=True)
def _rims(
    transforms, c, ortho, eye, s_points, s_normals, s_ndp, s_offsets, s_shapes, s_poles, s_params, s_lo, s_hi,
    s_part, n_samples, n_refine, world, keep, kept, local_out, part_out, world_out,
):  # fmt: skip
    """Rim vertices of camera c at ``transforms``: fills local_out/part_out/world_out[c, :count], returns count."""
    zero = np.zeros(3)
    if ortho[c]:
        count = rim_vertices_kernel(
            s_points, s_normals, s_ndp, s_offsets, s_shapes, s_poles, s_params, s_lo, s_hi, transforms,
            zero, eye[c], False, True, n_samples, n_refine, world, keep, kept,
        )  # fmt: skip
    else:
        count = rim_vertices_kernel(
            s_points, s_normals, s_ndp, s_offsets, s_shapes, s_poles, s_params, s_lo, s_hi, transforms,
            eye[c], zero, True, True, n_samples, n_refine, world, keep, kept,
        )  # fmt: skip
    for m in range(count):
        k = kept[m]
        part_out[c, m] = s_part[k]
        for j in range(3):
            local_out[c, m, j] = s_points[k, j]
            world_out[c, m, j] = world[k, j]
    return count


@njit(cache=True, nogil=True)
def _chamfer_views(transforms, counts, local, part, ortho, R, t, intr, dist, dts, penalty, with_gradient, S, G):
    """D_C of eq. 10 over the views with rim vertices (inf without any); gradient moments into S, G."""
    n_views = 0
    for c in range(counts.size):
        if counts[c] > 0:
            n_views += 1
    if n_views == 0:
        return np.inf
    total = 0.0
    for c in range(counts.size):
        m = counts[c]
        if m == 0:
            continue
        weight = 1.0 / (m * n_views)
        s = chamfer_camera(
            local[c, :m], part[c, :m], transforms, ortho[c], R[c], t[c], intr[c, 0], intr[c, 1], intr[c, 2],
            intr[c, 3], dist[c], intr[c, 4], dts[c], penalty, weight, with_gradient, S, G,
        )  # fmt: skip
        total += s / m
    return total / n_views


@njit(cache=True, nogil=True)
def keypoint_term(keypoints, kp_part, ortho, R, t, intr, kp_target, kp_weight, kp_scale, with_gradient, S, G):
    """The 2D keypoint cue's cost E = Σ_c Σ_j w_cj ρ(|π_c(B_j) − d_cj|² / s_c²), ρ(r²) = r² / (1 + r²).

    keypoints (8, 3) world m (B of eq. 7) on parts ``kp_part`` (8,); π_c the undistorted pinhole of camera
    c (pinhole cameras only; ``kp_target`` (C, 8, 2) in that camera's undistorted pixels); ``kp_weight``
    (C, 8) (0: unused); ``kp_scale`` (C,) px.  With ``with_gradient`` the moments of dE/dB_j join S, G as
    :func:`mvpose.render._chamfer_kernels.chamfer_camera` adds them (G[part] += γ, S[part] += γ pᵀ).
    """
    total = 0.0
    for c in range(kp_target.shape[0]):
        if ortho[c]:
            continue
        fx = intr[c, 0]
        fy = intr[c, 1]
        cx = intr[c, 2]
        cy = intr[c, 3]
        inv_s2 = 1.0 / (kp_scale[c] * kp_scale[c])
        for j in range(8):
            w = kp_weight[c, j]
            if w == 0.0:
                continue
            px = keypoints[j, 0]
            py = keypoints[j, 1]
            pz = keypoints[j, 2]
            X = R[c, 0, 0] * px + R[c, 0, 1] * py + R[c, 0, 2] * pz + t[c, 0]
            Y = R[c, 1, 0] * px + R[c, 1, 1] * py + R[c, 1, 2] * pz + t[c, 1]
            Z = R[c, 2, 0] * px + R[c, 2, 1] * py + R[c, 2, 2] * pz + t[c, 2]
            if Z < 1e-3:
                continue
            du = fx * X / Z + cx - kp_target[c, j, 0]
            dv = fy * Y / Z + cy - kp_target[c, j, 1]
            r2 = (du * du + dv * dv) * inv_s2
            total += w * r2 / (1.0 + r2)
            if with_gradient:
                k = w * 2.0 * inv_s2 / ((1.0 + r2) * (1.0 + r2))
                # d(u, v)/d(X, Y, Z), then through R to world: γ = k (du, dv) J_π R.
                gx = k * du * fx / Z
                gy = k * dv * fy / Z
                gz = -k * (du * fx * X + dv * fy * Y) / (Z * Z)
                q = kp_part[j]
                for m in range(3):
                    gm = gx * R[c, 0, m] + gy * R[c, 1, m] + gz * R[c, 2, m]
                    G[q, m] += gm
                    S[q, m, 0] += gm * px
                    S[q, m, 1] += gm * py
                    S[q, m, 2] += gm * pz
    return total


@njit(cache=True, nogil=True)
def optimise_pose_kernel(
    q0, a0, lo, hi, max_step, mu, lam, eps, max_iter, rim_every,
    centres, joint_offsets, limb_lengths, dof_part_mask, n_parts,
    s_points, s_normals, s_ndp, s_offsets, s_shapes, s_poles, s_params, s_lo, s_hi, s_part, n_samples, n_refine,
    ortho, R, t, intr, dist, eye, dts, penalty,
    kp_part, kp_target, kp_weight, kp_scale,
    q_best, history, norms,
):  # fmt: skip
    """Gradient descent of eqs. 13–15 from q0 (16,) (angles already clamped); see the module docstring.

    Writes the returned pose into ``q_best`` (16,), D_C per iteration into ``history`` and ‖g‖ into
    ``norms`` (both (max_iter,)).  With keypoint weights (:func:`keypoint_term`; all 0 for the paper's
    objective) the descended objective is D_C + E, and ``history`` holds that sum.  Returns (iterations,
    converged, D_C at the start, D_C at q_best).
    """
    n_cam = ortho.size
    n_pts = s_points.shape[0]
    transforms = np.empty((n_parts, 4, 4))
    keypoints = np.empty((8, 3))
    axes = np.empty((13, 3))
    pivots = np.empty((13, 3))
    m3 = np.empty((5, 3, 3))
    v3 = np.empty((3, 3))
    world = np.empty((n_pts, 3))
    keep = np.empty(n_pts, np.bool_)
    kept = np.empty(n_pts, np.int64)
    local = np.empty((n_cam, n_pts, 3))
    part = np.empty((n_cam, n_pts), np.int32)
    rim_world = np.empty((n_cam, n_pts, 3))
    counts = np.zeros(n_cam, np.int64)
    S = np.empty((n_parts, 3, 3))
    G = np.empty((n_parts, 3))
    g = np.empty(16)
    q = q0.copy()
    a = a0.copy()
    v = np.zeros(16)
    best_d = np.inf
    for j in range(16):
        q_best[j] = q[j]
    converged = False
    n_it = 0
    for i in range(max_iter):
        forward_kinematics_into(
            q[:13], q[13:], centres, joint_offsets, limb_lengths, transforms, keypoints, axes, pivots, m3, v3
        )
        if i % rim_every == 0:
            for c in range(n_cam):
                counts[c] = _rims(
                    transforms, c, ortho, eye, s_points, s_normals, s_ndp, s_offsets, s_shapes, s_poles,
                    s_params, s_lo, s_hi, s_part, n_samples, n_refine, world, keep, kept, local, part, rim_world,
                )  # fmt: skip
        S[:] = 0.0
        G[:] = 0.0
        d = _chamfer_views(transforms, counts, local, part, ortho, R, t, intr, dist, dts, penalty, True, S, G)
        if np.isfinite(d):
            d += keypoint_term(
                keypoints, kp_part, ortho, R, t, intr, kp_target, kp_weight, kp_scale, True, S, G
            )  # fmt: skip
        if np.isfinite(d):
            reduce_gradient(S, G, axes, pivots, dof_part_mask, g)
        else:
            g[:] = 0.0
        gn = 0.0
        for j in range(16):
            gn += g[j] * g[j]
        gn = np.sqrt(gn)
        history[i] = d
        norms[i] = gn
        n_it = i + 1
        if d < best_d:
            best_d = d
            for j in range(16):
                q_best[j] = q[j]
        if not np.isfinite(d):
            break
        if gn < eps:
            converged = True
            break
        # Eqs. 14–15, then eq. 13 with the trust limit and the bounds.
        finite = True
        for j in range(16):
            a[j] = a[j] * np.exp(mu * g[j] * v[j])
            v_next = lam * v[j] + a[j] * (g[j] - lam * v[j])
            step = min(max(a[j] * g[j], -max_step[j]), max_step[j])
            q[j] = min(max(q[j] - step, lo[j]), hi[j])
            v[j] = v_next
            if not (np.isfinite(q[j]) and np.isfinite(a[j]) and np.isfinite(v[j])):
                finite = False
        if not finite:
            # The step sizes of eq. 14 overflowed (a steep, noisy D_C): keep the best pose so far.
            break
    d_start = history[0]
    if rim_every > 1 and np.isfinite(best_d):
        # The kept best may have been scored with the rims of an earlier pose: score it with its own (eq. 10).
        forward_kinematics_into(
            q_best[:13], q_best[13:], centres, joint_offsets, limb_lengths, transforms, keypoints, axes, pivots,
            m3, v3,
        )  # fmt: skip
        for c in range(n_cam):
            counts[c] = _rims(
                transforms, c, ortho, eye, s_points, s_normals, s_ndp, s_offsets, s_shapes, s_poles,
                s_params, s_lo, s_hi, s_part, n_samples, n_refine, world, keep, kept, local, part, rim_world,
            )  # fmt: skip
            for m in range(counts[c]):
                part[c, m] = 0
        identity = np.zeros((1, 4, 4))
        for j in range(4):
            identity[0, j, j] = 1.0
        best_d = _chamfer_views(identity, counts, rim_world, part, ortho, R, t, intr, dist, dts, penalty, False, S, G)
        if np.isfinite(best_d):
            best_d += keypoint_term(
                keypoints, kp_part, ortho, R, t, intr, kp_target, kp_weight, kp_scale, False, S, G
            )  # fmt: skip
        if best_d > d_start:
            best_d = d_start
            for j in range(16):
                q_best[j] = q0[j]
    return n_it, converged, d_start, best_d
