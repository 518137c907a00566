"""Tapered superquadric geometry (paper §3.2, eq. 1).

A body part is a superquadric in its own local frame: centred at the origin,
long axis along local z (extent +-a3), with parameters
``params = (a1, a2, a3, e1, e2, tx, ty)`` (metres, metres, metres, unitless).
The surface is (COMMON.md convention, taper tx on x and ty on y)::

    x = a1 spow(cos u, e1) spow(cos v, e2) (tx spow(sin u, e1) + 1)
    y = a2 spow(cos u, e1) spow(sin v, e2) (ty spow(sin u, e1) + 1)
    z = a3 spow(sin u, e1),      u in [-pi/2, pi/2], v in [-pi, pi]

with spow(c, e) = sign(c) |c|^e.  The inside-outside function F undoes the
taper (x' = x / (tx z/a3 + 1), y' = y / (ty z/a3 + 1)) and is
``((|x'|/a1)^(2/e2) + (|y'|/a2)^(2/e2))^(e2/e1) + (|z|/a3)^(2/e1)``:
F < 1 inside, F = 1 on the surface, F > 1 outside.

Valid parameters: a1, a2, a3 > 0; 0 < e1, e2 <= 2; |tx|, |ty| < 1 (so that
the taper never turns a cross-section inside out).
"""

from __future__ import annotations

import numpy as np

from mvpose.body import _superquadric_kernels as _k

#: Index of each parameter in a (7,) row of ``sq_params``.
PARAM_NAMES: tuple[str, ...] = ("a1", "a2", "a3", "e1", "e2", "tx", "ty")


def check_params(params, name: str = "params") -> tuple[float, ...]:
    """Validate one superquadric parameter row and return it as 7 floats.

    Raises ValueError naming ``name`` and the offending entry.
    """
    p = np.asarray(params, dtype=np.float64)
    if p.shape != (7,):
        raise ValueError(f"{name} must have shape (7,) = (a1, a2, a3, e1, e2, tx, ty), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite, got {p.tolist()}")
    a1, a2, a3, e1, e2, tx, ty = (float(x) for x in p)
    for key, val in (("a1", a1), ("a2", a2), ("a3", a3)):
        if val <= 0.0:
            raise ValueError(f"{name}: {key} (half-extent, m) must be > 0, got {val}")
    for key, val in (("e1", e1), ("e2", e2)):
        if not 0.0 < val <= 2.0:
            raise ValueError(f"{name}: squareness {key} must be in (0, 2], got {val}")
    for key, val in (("tx", tx), ("ty", ty)):
        if not -1.0 < val < 1.0:
            raise ValueError(f"{name}: taper {key} must be in (-1, 1), got {val}")
    return a1, a2, a3, e1, e2, tx, ty


def check_params_table(sq_params, name: str = "sq_params") -> np.ndarray:
    """Validate a (P, 7) table of superquadric parameters; return it contiguous float64."""
    table = np.ascontiguousarray(sq_params, dtype=np.float64)
    if table.ndim != 2 or table.shape[1] != 7 or table.shape[0] == 0:
        raise ValueError(f"{name} must have shape (P, 7) with P >= 1, got shape {table.shape}")
    for i in range(table.shape[0]):
        check_params(table[i], f"{name}[{i}]")
    return table


def _angles(u, v) -> tuple[np.ndarray, np.ndarray]:
    uu = np.ascontiguousarray(u, dtype=np.float64)
    vv = np.ascontiguousarray(v, dtype=np.float64)
    if uu.ndim != 1 or uu.shape != vv.shape:
        raise ValueError(f"u and v must be 1-D of equal length, got shapes {uu.shape} and {vv.shape}")
    if not (np.all(np.isfinite(uu)) and np.all(np.isfinite(vv))):
        raise ValueError("u and v must be finite (radians)")
    return uu, vv


def _points(points) -> np.ndarray:
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (M, 3) (local frame, m), got shape {pts.shape}")
    return pts


def surface_points(params, u, v) -> np.ndarray:
    """Surface points zeta(u, v) of eq. 1 (with taper), shape (M, 3), local frame, metres.

    ``u`` (latitude, in [-pi/2, pi/2]) and ``v`` (longitude, in [-pi, pi]) are
    (M,) arrays in radians; values outside these ranges are evaluated as given.
    """
    p = check_params(params)
    uu, vv = _angles(u, v)
    out = np.empty((uu.shape[0], 3), dtype=np.float64)
    _k.surface_points_kernel(*p, uu, vv, out)
    return out


def surface_normals(params, u, v) -> np.ndarray:
    """Unit outward surface normals at zeta(u, v), shape (M, 3), local frame.

    Analytic: the direction of dzeta/du x dzeta/dv with the common scalar
    factor (which is 0 or infinite at the poles u = +-pi/2 and where
    cos or sin of u or v is 0) divided out in closed form; this equals the
    normalised gradient of the inside-outside function at the point, and is
    finite everywhere, poles included (there the normal is (0, 0, +-1)).
    """
    p = check_params(params)
    uu, vv = _angles(u, v)
    out = np.empty((uu.shape[0], 3), dtype=np.float64)
    _k.surface_normals_kernel(*p, uu, vv, out)
    return out


def inside_outside(params, points) -> np.ndarray:
    """Inside-outside function F at local points (M, 3) (m): (M,) values, < 1 inside."""
    p = check_params(params)
    pts = _points(points)
    out = np.empty(pts.shape[0], dtype=np.float64)
    _k.inside_outside_kernel(*p, pts, out)
    return out


def inside_outside_gradient(params, points) -> np.ndarray:
    """Gradient of F at local points (M, 3): (M, 3) in 1/m.

    On the local z axis the x and y components are set to 0 (their limit by
    symmetry); at the origin the gradient is 0.
    """
    p = check_params(params)
    pts = _points(points)
    out = np.empty_like(pts)
    _k.inside_outside_gradient_kernel(*p, pts, out)
    return out


def _radius_bound(a1, a2, a3, e1, e2, tx, ty, n_u: int, n_v: int) -> float:
    """Max |zeta| over a (n_u, n_v) grid of (u, v) in [0, pi/2] x [0, pi/2], plus taper sign.

    The shape is symmetric under x -> -x and y -> -y, and under z -> -z up to
    the sign of the taper, so one octant in v and both halves in u suffice.
    """
    u = np.linspace(-np.pi / 2, np.pi / 2, 2 * n_u - 1)
    v = np.linspace(0.0, np.pi / 2, n_v)
    cu, su = np.cos(u), np.sin(u)
    cu[np.abs(cu) < 1e-15] = 0.0
    cc = np.abs(cu) ** e1
    ss = np.sign(su) * np.abs(su) ** e1
    cv = np.abs(np.cos(v)) ** e2
    sv = np.abs(np.sin(v)) ** e2
    x = a1 * np.outer(cc * np.abs(tx * ss + 1.0), cv)
    y = a2 * np.outer(cc * np.abs(ty * ss + 1.0), sv)
    z = (a3 * ss)[:, None]
    return float(np.sqrt(np.max(x * x + y * y + z * z)))


def bounding_radius(params, rel_margin: float = 2e-3) -> float:
    """Radius (m) of a sphere about the local origin that contains the whole part.

    The maximum of |zeta(u, v)| over a dense (u, v) grid (taper included),
    enlarged by ``rel_margin`` (relative) to cover the grid's step; the
    result is never smaller than the true maximum for the default margin
    (the tests check this against much finer sampling) and never larger than
    the box bound sqrt((a1(1+|tx|))^2 + (a2(1+|ty|))^2 + a3^2).
    """
    a1, a2, a3, e1, e2, tx, ty = check_params(params)
    r = _radius_bound(a1, a2, a3, e1, e2, tx, ty, 401, 401) * (1.0 + rel_margin)
    box = float(np.sqrt((a1 * (1 + abs(tx))) ** 2 + (a2 * (1 + abs(ty))) ** 2 + a3**2))
    return min(r, box)


def closed_form_volume(params) -> float:
    """Volume (m^3) of the superquadric, taper included (Jaklic et al. 2000, eq. 2.60).

    Untapered: V = 2 a1 a2 a3 e1 e2 B(e1/2 + 1, e1) B(e2/2, e2/2).  The linear
    taper multiplies the cross-section at height z by (1 + tx z/a3)(1 + ty z/a3);
    the odd terms integrate to 0 and the even one adds
    tx ty a1 a2 a3 e2 B(e2/2, e2/2) * 2 * integral_0^1 s^2 (1 - s^(2/e1))^e1 ds,
    where that integral is (e1/2) B(3 e1/2, e1 + 1).
    """
    from scipy.special import beta

    a1, a2, a3, e1, e2, tx, ty = check_params(params)
    base = 2.0 * a1 * a2 * a3 * e1 * e2 * beta(e1 / 2.0 + 1.0, e1) * beta(e2 / 2.0, e2 / 2.0)
    taper = tx * ty * a1 * a2 * a3 * e2 * beta(e2 / 2.0, e2 / 2.0) * e1 * beta(1.5 * e1, e1 + 1.0)
    return float(base + taper)
