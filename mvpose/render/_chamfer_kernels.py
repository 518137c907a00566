"""Numba kernels of the bilinear chamfer look-up (eq. 11) and its gradient (eq. 12).

See :mod:`mvpose.render.chamfer`.  No kernel compiles at import time.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mvpose.body._kinematics_kernels import point_jacobian_into
from mvpose.cameras._projection_kernels import project_point_jacobian


@njit(cache=True, nogil=True)
def bilinear(dt, x, y, penalty):
    """(d, dd/dx, dd/dy) of the bilinear DT look-up at image point (x, y) px (eq. 11).

    ``dt[i, j]`` is the value at pixel centre (x, y) = (j, i).  Inside the
    image [0, W-1] x [0, H-1] it is eq. 11 (on the last row/column the cell to
    the left/above is used).  Outside: with ``penalty >= 0`` the value is
    ``penalty`` with zero gradient; with ``penalty < 0`` it is the value at the
    nearest image point plus the Euclidean distance (px) to it, which is
    continuous and grows like a distance.  A non-finite point (a vertex at
    camera depth 0) gets ``penalty`` (or 1e6 when ``penalty < 0``), zero gradient.
    """
    h = dt.shape[0]
    w = dt.shape[1]
    if not (np.isfinite(x) and np.isfinite(y)):
        return (penalty if penalty >= 0.0 else 1.0e6), 0.0, 0.0
    xc = min(max(x, 0.0), w - 1.0)
    yc = min(max(y, 0.0), h - 1.0)
    outside = xc != x or yc != y
    if outside and penalty >= 0.0:
        return penalty, 0.0, 0.0
    ix = min(int(np.floor(xc)), w - 2)
    iy = min(int(np.floor(yc)), h - 2)
    fx = xc - ix
    fy = yc - iy
    t00 = np.float64(dt[iy, ix])
    t01 = np.float64(dt[iy, ix + 1])
    t10 = np.float64(dt[iy + 1, ix])
    t11 = np.float64(dt[iy + 1, ix + 1])
    d = (1.0 - fx) * (1.0 - fy) * t00 + fx * (1.0 - fy) * t01 + (1.0 - fx) * fy * t10 + fx * fy * t11
    gx = (1.0 - fy) * (t01 - t00) + fy * (t11 - t10)
    gy = (1.0 - fx) * (t10 - t00) + fx * (t11 - t01)
    if outside:
        ox = x - xc
        oy = y - yc
        r = np.sqrt(ox * ox + oy * oy)
        d += r
        if ox != 0.0:
            gx = 0.0
        if oy != 0.0:
            gy = 0.0
        gx += ox / r
        gy += oy / r
    return d, gx, gy


@njit(cache=True, nogil=True)
def bilinear_batch(dt, points, penalty, values_out, grad_out):
    """Eq. 11 at points (M, 2) px; fills values (M,) and gradients (M, 2)."""
    for m in range(points.shape[0]):
        d, gx, gy = bilinear(dt, points[m, 0], points[m, 1], penalty)
        values_out[m] = d
        grad_out[m, 0] = gx
        grad_out[m, 1] = gy


@njit(cache=True, nogil=True)
def chamfer_camera(
    local,
    part,
    part_transforms,
    orthographic,
    R,
    t,
    fx,
    fy,
    cx,
    cy,
    dist,
    scale,
    dt,
    penalty,
    weight,
    with_gradient,
    S_out,
    G_out,
):
    """Sum over vertices of d_ch (eq. 11) in one camera; accumulates gradient moments.

    Vertex world positions are p = T[part] @ local.  Pinhole projection uses
    (R, t, fx, fy, cx, cy, dist); orthographic uses u = scale (R p)[:2] + (cx, cy).
    With ``with_gradient``, for g = J_d J_P (1x3 per vertex, eqs. 11-12) it adds
    ``weight * g`` to G_out[part] (P, 3) and ``weight * g p^T`` to
    S_out[part] (P, 3, 3); :func:`reduce_gradient` turns these moments into
    d/d(pi, x) exactly, because dp/d(pi, x) is affine in p for a rigid part.
    Returns the (unweighted) sum of d_ch.
    """
    J = np.empty((2, 3))
    p = np.empty(3)
    total = 0.0
    for m in range(local.shape[0]):
        q = part[m]
        for i in range(3):
            p[i] = (
                part_transforms[q, i, 0] * local[m, 0]
                + part_transforms[q, i, 1] * local[m, 1]
                + part_transforms[q, i, 2] * local[m, 2]
                + part_transforms[q, i, 3]
            )
        if orthographic:
            u = cx
            v = cy
            for j in range(3):
                J[0, j] = scale * R[0, j]
                J[1, j] = scale * R[1, j]
                u += J[0, j] * p[j]
                v += J[1, j] * p[j]
        else:
            u, v = project_point_jacobian(p, R, t, fx, fy, cx, cy, dist, J)
        d, gx, gy = bilinear(dt, u, v, penalty)
        total += d
        if with_gradient:
            for k in range(3):
                g = weight * (gx * J[0, k] + gy * J[1, k])
                G_out[q, k] += g
                for j in range(3):
                    S_out[q, k, j] += g * p[j]
    return total


@njit(cache=True, nogil=True)
def reduce_gradient(S, G, axes, pivots, dof_part_mask, grad_out):
    """grad (16,) = sum over parts of G^T J(0) + sum_kl S[k,l] (J(e_l) - J(0))[k, :].

    J(p) (3, 16) is the point Jacobian d p / d(pi, x) of a point on the part
    (:func:`mvpose.body._kinematics_kernels.point_jacobian_into`), affine in p.
    """
    J0 = np.empty((3, 16))
    Jl = np.empty((3, 16))
    e = np.zeros(3)
    for c in range(16):
        grad_out[c] = 0.0
    for q in range(G.shape[0]):
        empty = True
        for k in range(3):
            if G[q, k] != 0.0:
                empty = False
            for j in range(3):
                if S[q, k, j] != 0.0:
                    empty = False
        if empty:
            continue
        e[0] = 0.0
        e[1] = 0.0
        e[2] = 0.0
        point_jacobian_into(e, q, axes, pivots, dof_part_mask, J0)
        for c in range(16):
            grad_out[c] += G[q, 0] * J0[0, c] + G[q, 1] * J0[1, c] + G[q, 2] * J0[2, c]
        for j in range(3):
            e[0] = 0.0
            e[1] = 0.0
            e[2] = 0.0
            e[j] = 1.0
            point_jacobian_into(e, q, axes, pivots, dof_part_mask, Jl)
            for c in range(16):
                for k in range(3):
                    grad_out[c] += S[q, k, j] * (Jl[k, c] - J0[k, c])
