"""Numba kernels of the bilinear chamfer look-up (eq. 11) and its gradient (eq. 12).

See :mod:`mvpose.render.chamfer`.  No kernel compiles at import time.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mvpose.body._kinematics_kernels import point_jacobian_into
from mvpose.cameras._projection_kernels import project_point_jacobian_scalars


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
    # Scalars instead of (2, 3) / (3,) scratch arrays, and the moments of the current part in locals (loaded
    # from S_out / G_out when the part changes, stored back when it changes again): the same additions in
    # the same order as accumulating into the arrays, so the same bits, with no loads and stores per vertex.
    total = 0.0
    q_run = -1
    g0 = g1 = g2 = 0.0
    s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
    for m in range(local.shape[0]):
        q = part[m]
        l0 = local[m, 0]
        l1 = local[m, 1]
        l2 = local[m, 2]
        T = part_transforms
        p0 = T[q, 0, 0] * l0 + T[q, 0, 1] * l1 + T[q, 0, 2] * l2 + T[q, 0, 3]
        p1 = T[q, 1, 0] * l0 + T[q, 1, 1] * l1 + T[q, 1, 2] * l2 + T[q, 1, 3]
        p2 = T[q, 2, 0] * l0 + T[q, 2, 1] * l1 + T[q, 2, 2] * l2 + T[q, 2, 3]
        if orthographic:
            j00 = scale * R[0, 0]
            j01 = scale * R[0, 1]
            j02 = scale * R[0, 2]
            j10 = scale * R[1, 0]
            j11 = scale * R[1, 1]
            j12 = scale * R[1, 2]
            u = cx + j00 * p0
            v = cy + j10 * p0
            u += j01 * p1
            v += j11 * p1
            u += j02 * p2
            v += j12 * p2
        else:
            u, v, j00, j01, j02, j10, j11, j12 = project_point_jacobian_scalars(p0, p1, p2, R, t, fx, fy, cx, cy, dist)
        d, gx, gy = bilinear(dt, u, v, penalty)
        total += d
        if with_gradient:
            if q != q_run:
                if q_run >= 0:
                    _store_moments(S_out, G_out, q_run, g0, g1, g2, s00, s01, s02, s10, s11, s12, s20, s21, s22)
                q_run = q
                g0, g1, g2 = G_out[q, 0], G_out[q, 1], G_out[q, 2]
                s00, s01, s02 = S_out[q, 0, 0], S_out[q, 0, 1], S_out[q, 0, 2]
                s10, s11, s12 = S_out[q, 1, 0], S_out[q, 1, 1], S_out[q, 1, 2]
                s20, s21, s22 = S_out[q, 2, 0], S_out[q, 2, 1], S_out[q, 2, 2]
            g = weight * (gx * j00 + gy * j10)
            g0 += g
            s00 += g * p0
            s01 += g * p1
            s02 += g * p2
            g = weight * (gx * j01 + gy * j11)
            g1 += g
            s10 += g * p0
            s11 += g * p1
            s12 += g * p2
            g = weight * (gx * j02 + gy * j12)
            g2 += g
            s20 += g * p0
            s21 += g * p1
            s22 += g * p2
    if with_gradient and q_run >= 0:
        _store_moments(S_out, G_out, q_run, g0, g1, g2, s00, s01, s02, s10, s11, s12, s20, s21, s22)
    return total


@njit(cache=True, nogil=True, inline="always")
def _store_moments(S, G, q, g0, g1, g2, s00, s01, s02, s10, s11, s12, s20, s21, s22):
    """G[q] = (g0, g1, g2), S[q] = the 3 x 3 moments row by row."""
    G[q, 0] = g0
    G[q, 1] = g1
    G[q, 2] = g2
    S[q, 0, 0] = s00
    S[q, 0, 1] = s01
    S[q, 0, 2] = s02
    S[q, 1, 0] = s10
    S[q, 1, 1] = s11
    S[q, 1, 2] = s12
    S[q, 2, 0] = s20
    S[q, 2, 1] = s21
    S[q, 2, 2] = s22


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
