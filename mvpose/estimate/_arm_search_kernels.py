"""Kernels of the arm search (:mod:`mvpose.estimate.arm_search`): arrays in, arrays out."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def point_segment_distance(px, py, ax, ay, bx, by):
    """Euclidean distance (px) from point p to the segment a–b."""
    dx = bx - ax
    dy = by - ay
    ll = dx * dx + dy * dy
    u = 0.0
    if ll > 0.0:
        u = ((px - ax) * dx + (py - ay) * dy) / ll
        if u < 0.0:
            u = 0.0
        elif u > 1.0:
            u = 1.0
    ex = ax + u * dx - px
    ey = ay + u * dy - py
    return math.sqrt(ex * ex + ey * ey)


@njit(cache=True, nogil=True)
def capsule_distance(px, py, joints, radii, n, c):
    """Distance (px, 0 inside) from p to the union of one candidate's 3 projected capsules in camera c.

    joints (N, C, 4, 2): shoulder, elbow, wrist, hand tip; radii (N, C, 3): each segment's radius."""
    best = np.inf
    for s in range(3):
        d = (
            point_segment_distance(
                px, py, joints[n, c, s, 0], joints[n, c, s, 1], joints[n, c, s + 1, 0], joints[n, c, s + 1, 1]
            )
            - radii[n, c, s]
        )
        if d < best:
            best = d
    return best if best > 0.0 else 0.0


@njit(cache=True, nogil=True)
def score_arm_candidates(joints, radii, residual, residual_start, d_other, outside_dt, dt_size, cap, n_samples,
                         start, stop, out):  # fmt: skip
    """Silhouette cost of arm candidates start..stop-1 (lower is better), written into ``out``.

    Per camera c the cost is the mean over the residual foreground pixels (those the torso and head do not
    cover) of their distance to the nearer of this arm and the other arm (``d_other``, px), plus the mean over
    ``n_samples`` points along each of the arm's three segments of their distance to the foreground
    (``outside_dt``); every distance is capped at ``cap`` px.  The costs are summed over the cameras.

    joints (N, C, 4, 2) ROI pixels; radii (N, C, 3) px; residual (R, 2) pixels (x, y) of all cameras,
    camera c's at ``residual_start[c]:residual_start[c + 1]``; d_other (R,) px; outside_dt (C, H, W) float32
    px to the nearest foreground pixel, camera c valid over ``dt_size[c] = (w, h)`` (outside: ``cap``).
    """
    n_cam = joints.shape[1]
    for n in range(start, stop):
        total = 0.0
        for c in range(n_cam):
            r0 = residual_start[c]
            r1 = residual_start[c + 1]
            # Pixels farther than cap + radius from the candidate's box cost min(d_other, cap) whatever it is.
            reach = cap + max(radii[n, c, 0], radii[n, c, 1], radii[n, c, 2])
            bx0 = min(joints[n, c, 0, 0], joints[n, c, 1, 0], joints[n, c, 2, 0], joints[n, c, 3, 0]) - reach
            bx1 = max(joints[n, c, 0, 0], joints[n, c, 1, 0], joints[n, c, 2, 0], joints[n, c, 3, 0]) + reach
            by0 = min(joints[n, c, 0, 1], joints[n, c, 1, 1], joints[n, c, 2, 1], joints[n, c, 3, 1]) - reach
            by1 = max(joints[n, c, 0, 1], joints[n, c, 1, 1], joints[n, c, 2, 1], joints[n, c, 3, 1]) + reach
            s_data = 0.0
            for r in range(r0, r1):
                d = d_other[r] if d_other[r] < cap else cap
                x = residual[r, 0]
                y = residual[r, 1]
                if d > 0.0 and bx0 <= x <= bx1 and by0 <= y <= by1:
                    da = capsule_distance(x, y, joints, radii, n, c)
                    if da < d:
                        d = da
                s_data += d
            if r1 > r0:
                total += s_data / (r1 - r0)
            w = dt_size[c, 0]
            h = dt_size[c, 1]
            s_model = 0.0
            for s in range(3):
                for k in range(n_samples):
                    u = (k + 0.5) / n_samples
                    x = joints[n, c, s, 0] + u * (joints[n, c, s + 1, 0] - joints[n, c, s, 0])
                    y = joints[n, c, s, 1] + u * (joints[n, c, s + 1, 1] - joints[n, c, s, 1])
                    ix = math.floor(x + 0.5)
                    iy = math.floor(y + 0.5)
                    if 0 <= ix < w and 0 <= iy < h:
                        d = outside_dt[c, iy, ix]
                        s_model += d if d < cap else cap
                    else:
                        s_model += cap
            total += s_model / (3 * n_samples)
        out[n] = total


@njit(cache=True, nogil=True)
def other_arm_distance(residual, residual_start, joints, radii, out):
    """(R,) distance (px, 0 inside) of every residual pixel to one fixed arm (joints (1, C, 4, 2))."""
    n_cam = joints.shape[1]
    for c in range(n_cam):
        for r in range(residual_start[c], residual_start[c + 1]):
            out[r] = capsule_distance(residual[r, 0], residual[r, 1], joints, radii, 0, c)
