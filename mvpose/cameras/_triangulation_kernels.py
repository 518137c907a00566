"""Numba kernel for multi-view point triangulation (DLT + Levenberg-Marquardt).

See :mod:`mvpose.cameras.triangulation` for the public interface.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from mvpose.cameras._projection_kernels import (
    project_point_jacobian,
    undistort_normalized,
)

STATUS_OK = 0
STATUS_TOO_FEW_VIEWS = 1
STATUS_SINGULAR = 2

_UNDISTORT_ITERATIONS = 20
_SINGULAR_RATIO = 1e-9


@njit(cache=True, nogil=True)
def _solve3(H, g, out):
    """Solve H out = g for a symmetric positive semi-definite 3x3 H.

    Jacobi-scaled (unit diagonal) then Cramer's rule; returns False when the
    scaled system is singular or not finite.
    """
    d0 = H[0, 0]
    d1 = H[1, 1]
    d2 = H[2, 2]
    if not (d0 > 0.0 and d1 > 0.0 and d2 > 0.0):
        return False
    if not (np.isfinite(d0) and np.isfinite(d1) and np.isfinite(d2)):
        return False
    s0 = 1.0 / np.sqrt(d0)
    s1 = 1.0 / np.sqrt(d1)
    s2 = 1.0 / np.sqrt(d2)
    a01 = H[0, 1] * s0 * s1
    a02 = H[0, 2] * s0 * s2
    a12 = H[1, 2] * s1 * s2
    b0 = g[0] * s0
    b1 = g[1] * s1
    b2 = g[2] * s2
    # scaled matrix [[1, a01, a02], [a01, 1, a12], [a02, a12, 1]]
    c00 = 1.0 - a12 * a12
    c01 = a12 * a02 - a01
    c02 = a01 * a12 - a02
    det = c00 + a01 * c01 + a02 * c02
    if not det > 1e-14:
        return False
    c11 = 1.0 - a02 * a02
    c12 = a01 * a02 - a12
    c22 = 1.0 - a01 * a01
    inv = 1.0 / det
    out[0] = s0 * inv * (c00 * b0 + c01 * b1 + c02 * b2)
    out[1] = s1 * inv * (c01 * b0 + c11 * b1 + c12 * b2)
    out[2] = s2 * inv * (c02 * b0 + c12 * b1 + c22 * b2)
    return True


@njit(cache=True, nogil=True)
def smallest_singular_vector(A, m, V, out):
    """Right singular vector of the smallest singular value of A[:m] (m x 4), by one-sided Jacobi.

    ``A`` (M >= m, 4) is overwritten (its columns become U Σ); ``V`` (4, 4) scratch.  Writes the unit
    vector into ``out`` (4,) and returns (σ_max, σ_mid, σ_min) with σ_mid the second smallest (the
    rank test of the DLT).  Hestenes' rotations of column pairs until every pair is orthogonal to
    1e-15 relative (a few sweeps for the 4-6 rows of a triangulation): the accuracy of LAPACK's SVD
    without its allocations.
    """
    for i in range(4):
        for j in range(4):
            V[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(60):
        rotated = False
        for p in range(3):
            for q in range(p + 1, 4):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for r in range(m):
                    alpha += A[r, p] * A[r, p]
                    beta += A[r, q] * A[r, q]
                    gamma += A[r, p] * A[r, q]
                if gamma == 0.0 or abs(gamma) <= 1e-15 * np.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + np.sqrt(1.0 + zeta * zeta))
                c = 1.0 / np.sqrt(1.0 + t * t)
                sn = c * t
                for r in range(m):
                    ap = A[r, p]
                    aq = A[r, q]
                    A[r, p] = c * ap - sn * aq
                    A[r, q] = sn * ap + c * aq
                for r in range(4):
                    vp = V[r, p]
                    vq = V[r, q]
                    V[r, p] = c * vp - sn * vq
                    V[r, q] = sn * vp + c * vq
        if not rotated:
            break
    # Column norms = singular values; the smallest (first on ties), the second smallest and the largest.
    k = -1
    s_min = np.inf
    s_mid = np.inf
    s_max = 0.0
    for j in range(4):
        acc = 0.0
        for r in range(m):
            acc += A[r, j] * A[r, j]
        sv = np.sqrt(acc)
        s_max = max(s_max, sv)
        if sv < s_min:
            s_mid = s_min
            s_min = sv
            k = j
        elif sv < s_mid:
            s_mid = sv
    for r in range(4):
        out[r] = V[r, k]
    return s_max, s_mid, s_min


@njit(cache=True, nogil=True)
def _cost(X, Rs, ts, intr, dists, px, use, J):
    total = 0.0
    for c in range(Rs.shape[0]):
        if use[c]:
            u, v = project_point_jacobian(X, Rs[c], ts[c], intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3], dists[c], J)
            du = u - px[c, 0]
            dv = v - px[c, 1]
            total += du * du + dv * dv
    return total


#: Points per task of the parallel triangulation (each task allocates its scratch once).
_CHUNK = 64


@njit(cache=True, nogil=True, parallel=True)
def triangulate_kernel(
    Rs,
    ts,
    intr,
    dists,
    pixels,
    valid,
    threshold_px,
    max_iterations,
    points_out,
    errors_out,
    status_out,
    n_views_out,
    consistent_out,
):
    """Triangulate N points seen by C cameras.

    Rs (C,3,3), ts (C,3): world->camera; intr (C,4) = fx, fy, cx, cy;
    dists (C,5); pixels (N,C,2); valid (N,C) bool.  Writes points_out (N,3)
    (NaN on failure), errors_out (N,C) reprojection error in px of each used
    view (NaN otherwise), status_out (N,) (0 ok, 1 fewer than 2 views,
    2 singular), n_views_out (N,), consistent_out (N,) bool.  Points are
    independent: chunks of them run in parallel (the same results).
    """
    n = pixels.shape[0]
    for chunk in prange((n + _CHUNK - 1) // _CHUNK):
        _triangulate_range(
            chunk * _CHUNK, min(n, (chunk + 1) * _CHUNK), Rs, ts, intr, dists, pixels, valid, threshold_px,
            max_iterations, points_out, errors_out, status_out, n_views_out, consistent_out,
        )  # fmt: skip


@njit(cache=True, nogil=True)
def _triangulate_range(
    lo, hi, Rs, ts, intr, dists, pixels, valid, threshold_px, max_iterations,
    points_out, errors_out, status_out, n_views_out, consistent_out,
):  # fmt: skip
    """:func:`triangulate_kernel` for points lo … hi - 1."""
    n_cams = Rs.shape[0]
    J = np.empty((2, 3), dtype=np.float64)
    H = np.empty((3, 3), dtype=np.float64)
    Hd = np.empty((3, 3), dtype=np.float64)
    g = np.empty(3, dtype=np.float64)
    delta = np.empty(3, dtype=np.float64)
    X = np.empty(3, dtype=np.float64)
    Xn = np.empty(3, dtype=np.float64)
    use = np.empty(n_cams, dtype=np.bool_)
    A = np.empty((2 * n_cams, 4), dtype=np.float64)
    V = np.empty((4, 4), dtype=np.float64)
    h = np.empty(4, dtype=np.float64)
    for i in range(lo, hi):
        px = pixels[i]
        n = 0
        for c in range(n_cams):
            use[c] = valid[i, c] and np.isfinite(px[c, 0]) and np.isfinite(px[c, 1])
            if use[c]:
                n += 1
            errors_out[i, c] = np.nan
        n_views_out[i] = n
        consistent_out[i] = False
        points_out[i, 0] = np.nan
        points_out[i, 1] = np.nan
        points_out[i, 2] = np.nan
        if n < 2:
            status_out[i] = STATUS_TOO_FEW_VIEWS
            continue

        # Linear DLT on undistorted normalised coordinates, rows normalised.
        row = 0
        for c in range(n_cams):
            if not use[c]:
                continue
            fx = intr[c, 0]
            fy = intr[c, 1]
            x, y = undistort_normalized(
                (px[c, 0] - intr[c, 2]) / fx,
                (px[c, 1] - intr[c, 3]) / fy,
                dists[c],
                _UNDISTORT_ITERATIONS,
            )
            R = Rs[c]
            t = ts[c]
            for k in range(2):
                m = x if k == 0 else y
                norm = 0.0
                for j in range(4):
                    p3 = R[2, j] if j < 3 else t[2]
                    pk = R[k, j] if j < 3 else t[k]
                    A[row, j] = m * p3 - pk
                    norm += A[row, j] * A[row, j]
                if norm > 0.0:
                    norm = 1.0 / np.sqrt(norm)
                    for j in range(4):
                        A[row, j] *= norm
                row += 1
        if not np.all(np.isfinite(A[:row])):
            status_out[i] = STATUS_SINGULAR
            continue
        s_max, s_mid, _ = smallest_singular_vector(A, row, V, h)
        if s_mid <= _SINGULAR_RATIO * s_max:
            status_out[i] = STATUS_SINGULAR
            continue
        w = h[3]
        hn = np.sqrt(h[0] ** 2 + h[1] ** 2 + h[2] ** 2)
        if abs(w) <= 1e-12 * hn:
            status_out[i] = STATUS_SINGULAR
            continue
        for j in range(3):
            X[j] = h[j] / w

        # Levenberg-Marquardt on the pixel reprojection error.
        lam = 1e-3
        cost = _cost(X, Rs, ts, intr, dists, px, use, J)
        for _ in range(max_iterations):
            for a in range(3):
                g[a] = 0.0
                for b in range(3):
                    H[a, b] = 0.0
            for c in range(n_cams):
                if not use[c]:
                    continue
                u, v = project_point_jacobian(
                    X, Rs[c], ts[c], intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3], dists[c], J
                )
                du = u - px[c, 0]
                dv = v - px[c, 1]
                for a in range(3):
                    g[a] -= J[0, a] * du + J[1, a] * dv
                    for b in range(3):
                        H[a, b] += J[0, a] * J[0, b] + J[1, a] * J[1, b]
            improved = False
            while lam < 1e12:
                for a in range(3):
                    for b in range(3):
                        Hd[a, b] = H[a, b]
                    Hd[a, a] = H[a, a] * (1.0 + lam)
                if not _solve3(Hd, g, delta):
                    break
                for a in range(3):
                    Xn[a] = X[a] + delta[a]
                new_cost = _cost(Xn, Rs, ts, intr, dists, px, use, J)
                if new_cost <= cost:
                    improved = True
                    lam = max(lam * 0.1, 1e-12)
                    break
                lam *= 10.0
            if not improved:
                break
            step = np.sqrt(delta[0] ** 2 + delta[1] ** 2 + delta[2] ** 2)
            xnorm = np.sqrt(Xn[0] ** 2 + Xn[1] ** 2 + Xn[2] ** 2)
            done = step <= 1e-12 * (1.0 + xnorm) or cost - new_cost <= 1e-15 * cost
            for a in range(3):
                X[a] = Xn[a]
            cost = new_cost
            if done:
                break

        # Reprojection errors, cheirality and consistency.
        in_front = True
        max_err = 0.0
        for c in range(n_cams):
            if not use[c]:
                continue
            R = Rs[c]
            z = R[2, 0] * X[0] + R[2, 1] * X[1] + R[2, 2] * X[2] + ts[c, 2]
            if not z > 0.0:
                in_front = False
            u, v = project_point_jacobian(X, R, ts[c], intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3], dists[c], J)
            e = np.sqrt((u - px[c, 0]) ** 2 + (v - px[c, 1]) ** 2)
            errors_out[i, c] = e
            if not e <= max_err:
                max_err = e if np.isfinite(e) else np.inf
        points_out[i, 0] = X[0]
        points_out[i, 1] = X[1]
        points_out[i, 2] = X[2]
        status_out[i] = STATUS_OK
        consistent_out[i] = in_front and max_err <= threshold_px
