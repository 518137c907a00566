"""Numba kernels for camera projection (pinhole with distortion, orthographic).

The single-point kernels (:func:`project_point`, :func:`project_point_jacobian` and its
:func:`project_point_jacobian_scalars`,
:func:`distort_normalized`, :func:`undistort_normalized`) take plain arrays and
scalars so that other ``njit`` kernels (the renderer, the triangulation) can
call them inside their own loops.

Model (OpenCV pinhole, no skew, as ``cv2.projectPoints``), for a world point X
(metres, world frame) and a camera with world->camera rotation R and
translation t (metres)::

    Xc = R @ X + t                                (camera frame, OpenCV axes)
    x, y = Xc[0] / Xc[2], Xc[1] / Xc[2]           (normalised coordinates)
    r2 = x^2 + y^2
    radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
    xd = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
    yd = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
    u, v = fx xd + cx, fy yd + cy                 (pixels)

``dist`` is always the 5-vector (k1, k2, p1, p2, k3).  Points with camera
depth exactly 0 give NaN; points behind the camera are projected like OpenCV
does (mirrored) -- callers check the depth.  The Jacobian d(u, v)/dX is the
``J_P`` of the paper's eq. 12 (Hofmann & Gavrila 2012, Sect. 3.6.3).

No kernel is compiled at import time.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def distort_normalized(x, y, dist):
    """Apply radial/tangential distortion to normalised coordinates (x, y)."""
    k1 = dist[0]
    k2 = dist[1]
    p1 = dist[2]
    p2 = dist[3]
    k3 = dist[4]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


@njit(cache=True, nogil=True)
def undistort_normalized(xd, yd, dist, iterations):
    """Invert :func:`distort_normalized` by fixed-point iteration.

    Same iteration as ``cv2.undistortPoints`` (which runs 5 iterations by
    default): x <- (xd - tangential(x, y)) / radial(x, y), starting at
    (xd, yd).  Converges for the moderate distortion of real lenses inside
    the image; returns the normalised undistorted (x, y).
    """
    k1 = dist[0]
    k2 = dist[1]
    p1 = dist[2]
    p2 = dist[3]
    k3 = dist[4]
    x = xd
    y = yd
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        if radial == 0.0:
            return np.nan, np.nan
        x_new = (xd - dx) / radial
        y_new = (yd - dy) / radial
        if x_new == x and y_new == y:
            # A fixed point: every further iteration would return these same values.
            return x, y
        x = x_new
        y = y_new
    return x, y


@njit(cache=True, nogil=True)
def project_point(X, R, t, fx, fy, cx, cy, dist):
    """Project ONE world point X (3,) to pixels (u, v); see module docstring."""
    xc = R[0, 0] * X[0] + R[0, 1] * X[1] + R[0, 2] * X[2] + t[0]
    yc = R[1, 0] * X[0] + R[1, 1] * X[1] + R[1, 2] * X[2] + t[1]
    zc = R[2, 0] * X[0] + R[2, 1] * X[1] + R[2, 2] * X[2] + t[2]
    if zc == 0.0:
        return np.nan, np.nan
    inv_z = 1.0 / zc
    xd, yd = distort_normalized(xc * inv_z, yc * inv_z, dist)
    return fx * xd + cx, fy * yd + cy


@njit(cache=True, nogil=True, inline="always")
def project_point_jacobian_scalars(x0, x1, x2, R, t, fx, fy, cx, cy, dist):
    """Project ONE world point (x0, x1, x2) and return (u, v, j00, j01, j02, j10, j11, j12), J = d(u, v)/dX_world.

    The arithmetic of :func:`project_point_jacobian` without the (2, 3) output array, so that a caller's loop
    keeps everything in registers (the local optimisation's chamfer calls it for every rim vertex and
    iteration).  With depth 0 every value is NaN.
    """
    k1 = dist[0]
    k2 = dist[1]
    p1 = dist[2]
    p2 = dist[3]
    k3 = dist[4]
    xc = R[0, 0] * x0 + R[0, 1] * x1 + R[0, 2] * x2 + t[0]
    yc = R[1, 0] * x0 + R[1, 1] * x1 + R[1, 2] * x2 + t[1]
    zc = R[2, 0] * x0 + R[2, 1] * x1 + R[2, 2] * x2 + t[2]
    if zc == 0.0:
        return np.nan, np.nan, np.nan, np.nan, np.nan, np.nan, np.nan, np.nan
    inv_z = 1.0 / zc
    x = xc * inv_z
    y = yc * inv_z
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    # d(xd, yd) / d(x, y)
    a00 = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
    a01 = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
    a10 = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
    a11 = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
    # d(u, v) / d(x, y)
    b00 = fx * a00
    b01 = fx * a01
    b10 = fy * a10
    b11 = fy * a11
    # d(x, y)/dXc = [[1/z, 0, -x/z], [0, 1/z, -y/z]] -> d(u, v)/dXc
    c00 = b00 * inv_z
    c01 = b01 * inv_z
    c02 = -(b00 * x + b01 * y) * inv_z
    c10 = b10 * inv_z
    c11 = b11 * inv_z
    c12 = -(b10 * x + b11 * y) * inv_z
    return (
        fx * xd + cx,
        fy * yd + cy,
        c00 * R[0, 0] + c01 * R[1, 0] + c02 * R[2, 0],
        c00 * R[0, 1] + c01 * R[1, 1] + c02 * R[2, 1],
        c00 * R[0, 2] + c01 * R[1, 2] + c02 * R[2, 2],
        c10 * R[0, 0] + c11 * R[1, 0] + c12 * R[2, 0],
        c10 * R[0, 1] + c11 * R[1, 1] + c12 * R[2, 1],
        c10 * R[0, 2] + c11 * R[1, 2] + c12 * R[2, 2],
    )


@njit(cache=True, nogil=True)
def project_point_jacobian(X, R, t, fx, fy, cx, cy, dist, J_out):
    """Project ONE world point and fill ``J_out`` (2,3) with d(u, v)/dX_world.

    Analytic chain rule: d(u,v)/dX = diag(fx, fy) . d(xd,yd)/d(x,y) .
    d(x,y)/dXc . R  (J_P of eq. 12).  Returns (u, v); with depth 0 returns
    NaN and fills J_out with NaN.
    """
    u, v, j00, j01, j02, j10, j11, j12 = project_point_jacobian_scalars(X[0], X[1], X[2], R, t, fx, fy, cx, cy, dist)
    J_out[0, 0] = j00
    J_out[0, 1] = j01
    J_out[0, 2] = j02
    J_out[1, 0] = j10
    J_out[1, 1] = j11
    J_out[1, 2] = j12
    return u, v


@njit(cache=True, nogil=True)
def project_points(points, R, t, fx, fy, cx, cy, dist):
    """Project world points (M,3) to pixels (M,2) with :func:`project_point`."""
    m = points.shape[0]
    out = np.empty((m, 2), dtype=np.float64)
    for i in range(m):
        u, v = project_point(points[i], R, t, fx, fy, cx, cy, dist)
        out[i, 0] = u
        out[i, 1] = v
    return out


@njit(cache=True, nogil=True)
def project_points_jacobian(points, R, t, fx, fy, cx, cy, dist):
    """Project points (M,3); return (uv (M,2), J (M,2,3) = d(u,v)/dX_world)."""
    m = points.shape[0]
    uv = np.empty((m, 2), dtype=np.float64)
    jac = np.empty((m, 2, 3), dtype=np.float64)
    for i in range(m):
        u, v = project_point_jacobian(points[i], R, t, fx, fy, cx, cy, dist, jac[i])
        uv[i, 0] = u
        uv[i, 1] = v
    return uv, jac


@njit(cache=True, nogil=True)
def undistort_pixels(pixels, fx, fy, cx, cy, dist, iterations):
    """Pixels (M,2) -> undistorted normalised coordinates (M,2)."""
    m = pixels.shape[0]
    out = np.empty((m, 2), dtype=np.float64)
    for i in range(m):
        xd = (pixels[i, 0] - cx) / fx
        yd = (pixels[i, 1] - cy) / fy
        x, y = undistort_normalized(xd, yd, dist, iterations)
        out[i, 0] = x
        out[i, 1] = y
    return out


@njit(cache=True, nogil=True)
def project_orthographic(points, R, scale, cx, cy):
    """Orthographic projection: scale * (R @ p)[:2] + (cx, cy), points (M,3) -> (M,2)."""
    m = points.shape[0]
    out = np.empty((m, 2), dtype=np.float64)
    for i in range(m):
        px = points[i, 0]
        py = points[i, 1]
        pz = points[i, 2]
        out[i, 0] = scale * (R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz) + cx
        out[i, 1] = scale * (R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz) + cy
    return out
