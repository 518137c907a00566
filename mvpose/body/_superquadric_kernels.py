"""Numba kernels for tapered superquadrics (paper §3.2, eq. 1).

Private: the public, validating wrappers are in :mod:`mvpose.body.superquadric`.
Every kernel takes the seven shape parameters as scalars
``(a1, a2, a3, e1, e2, tx, ty)`` and contiguous float64 arrays.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: |cos|, |sin| below this are snapped to 0 so that cos(pi/2) = 6e-17 does not
#: become 6e-17**0.1 = 0.02 under a small exponent.
_TRIG_EPS = 1e-15


@njit(cache=True, nogil=True)
def spow(c, e):
    """Signed power sign(c) * |c|**e, with spow(0, e) = 0."""
    if c > 0.0:
        return c**e
    if c < 0.0:
        return -((-c) ** e)
    return 0.0


@njit(cache=True, nogil=True)
def snapped_cos_sin(t):
    """cos(t), sin(t) with values within _TRIG_EPS of 0 set to exactly 0."""
    c = np.cos(t)
    s = np.sin(t)
    if abs(c) < _TRIG_EPS:
        c = 0.0
    if abs(s) < _TRIG_EPS:
        s = 0.0
    return c, s


@njit(cache=True, nogil=True)
def surface_points_kernel(a1, a2, a3, e1, e2, tx, ty, u, v, out):
    """Eq. 1 with taper: out[i] = zeta(u[i], v[i]) in the local frame (m)."""
    for i in range(u.shape[0]):
        cu, su = snapped_cos_sin(u[i])
        cv, sv = snapped_cos_sin(v[i])
        cc = spow(cu, e1)
        ss = spow(su, e1)
        out[i, 0] = a1 * cc * spow(cv, e2) * (tx * ss + 1.0)
        out[i, 1] = a2 * cc * spow(sv, e2) * (ty * ss + 1.0)
        out[i, 2] = a3 * ss


@njit(cache=True, nogil=True)
def surface_normals_kernel(a1, a2, a3, e1, e2, tx, ty, u, v, out):
    """Unit outward normals at zeta(u, v).

    The cross product dzeta/du x dzeta/dv equals a non-negative scalar, which
    vanishes or diverges at the poles and where cos or sin is 0, times the
    gradient of the inside-outside function written in (u, v).  Here that
    scalar is divided out analytically, which leaves, for the untapered shape,
    the dual superquadric (cos^(2-e1)u cos^(2-e2)v / a1, ..., sin^(2-e1)u / a3),
    and for the tapered shape the chain rule through x' = x / (tx z/a3 + 1),
    y' = y / (ty z/a3 + 1).  Every term is finite for 0 < e <= 2, poles included.
    """
    for i in range(u.shape[0]):
        cu, su = snapped_cos_sin(u[i])
        cv, sv = snapped_cos_sin(v[i])
        ss = spow(su, e1)
        kx = tx * ss + 1.0
        ky = ty * ss + 1.0
        # gradient of the untapered function G in (x', y', z), up to 2/e1
        gu = spow(cu, 2.0 - e1)
        gx = gu * spow(cv, 2.0 - e2) / a1
        gy = gu * spow(sv, 2.0 - e2) / a2
        gz = spow(su, 2.0 - e1) / a3
        # untapered surface coordinates x', y'
        cc = spow(cu, e1)
        xp = a1 * cc * spow(cv, e2)
        yp = a2 * cc * spow(sv, e2)
        nx = gx / kx
        ny = gy / ky
        nz = gz - gx * xp * tx / (a3 * kx) - gy * yp * ty / (a3 * ky)
        norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        out[i, 0] = nx / norm
        out[i, 1] = ny / norm
        out[i, 2] = nz / norm


@njit(cache=True, nogil=True)
def inside_outside_scalar(a1, a2, a3, e1, e2, tx, ty, x, y, z):
    """F(x, y, z) of one local point (COMMON.md): <1 inside, 1 on, >1 outside.

    Where a taper factor is <= 0 (only for |z| >= a3/|t| > a3, i.e. outside)
    the xy-term is dropped: F = (|z|/a3)^(2/e1) > 1 is still "outside".
    """
    fz = (abs(z) / a3) ** (2.0 / e1)
    kx = tx * z / a3 + 1.0
    ky = ty * z / a3 + 1.0
    if kx <= 0.0 or ky <= 0.0:
        return fz
    fx = (abs(x / kx) / a1) ** (2.0 / e2)
    fy = (abs(y / ky) / a2) ** (2.0 / e2)
    return (fx + fy) ** (e2 / e1) + fz


@njit(cache=True, nogil=True, inline="always")
def _power(x, e):
    """x ** e, with the exponents the body's superquadrics hit most (2 and 1) as a product or a copy."""
    if e == 2.0:
        return x * x
    if e == 1.0:
        return x
    return x**e


@njit(cache=True, nogil=True)
def inside_outside_fast(a1, a2, a3, e1, e2, tx, ty, x, y, z):
    """:func:`inside_outside_scalar` with x ** 2 as x · x and x ** 1 as x (no libm ``pow`` call).

    The product is correctly rounded and libm's ``pow`` is not always, so the two functions can differ in
    the last bit (in about 1 of 1 200 squares); for the rim's occlusion test (which calls F millions of
    times per frame) that is 3× faster on the body's ellipsoidal parts.
    """
    fz = _power(abs(z) / a3, 2.0 / e1)
    kx = tx * z / a3 + 1.0
    ky = ty * z / a3 + 1.0
    if kx <= 0.0 or ky <= 0.0:
        return fz
    fx = _power(abs(x / kx) / a1, 2.0 / e2)
    fy = _power(abs(y / ky) / a2, 2.0 / e2)
    return _power(fx + fy, e2 / e1) + fz


@njit(cache=True, nogil=True)
def inside_outside_kernel(a1, a2, a3, e1, e2, tx, ty, pts, out):
    """out[i] = F(pts[i]) for local points (m)."""
    for i in range(pts.shape[0]):
        out[i] = inside_outside_scalar(a1, a2, a3, e1, e2, tx, ty, pts[i, 0], pts[i, 1], pts[i, 2])


@njit(cache=True, nogil=True)
def inside_outside_gradient_kernel(a1, a2, a3, e1, e2, tx, ty, pts, out):
    """out[i] = grad F at pts[i] (1/m); 0 in x, y on the local z axis.

    Points where a taper factor is <= 0 get the gradient of the z term only.
    """
    for i in range(pts.shape[0]):
        x = pts[i, 0]
        y = pts[i, 1]
        z = pts[i, 2]
        az = abs(z) / a3
        dz = 0.0
        if az > 0.0:
            dz = (2.0 / e1) * az ** (2.0 / e1 - 1.0) * np.sign(z) / a3
        kx = tx * z / a3 + 1.0
        ky = ty * z / a3 + 1.0
        if kx <= 0.0 or ky <= 0.0:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            out[i, 2] = dz
            continue
        xp = x / kx
        yp = y / ky
        ax = abs(xp) / a1
        ay = abs(yp) / a2
        s = ax ** (2.0 / e2) + ay ** (2.0 / e2)
        gx = 0.0
        gy = 0.0
        if s > 0.0:
            common = (2.0 / e1) * s ** (e2 / e1 - 1.0)
            if ax > 0.0:
                gx = common * ax ** (2.0 / e2 - 1.0) * np.sign(xp) / a1
            if ay > 0.0:
                gy = common * ay ** (2.0 / e2 - 1.0) * np.sign(yp) / a2
        out[i, 0] = gx / kx
        out[i, 1] = gy / ky
        out[i, 2] = dz - gx * xp * tx / (a3 * kx) - gy * yp * ty / (a3 * ky)
