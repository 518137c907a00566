"""Equal-distance sampling and tessellation of tapered superquadrics (paper §3.2).

Linear sampling of (u, v) in eq. 1 crowds vertices where the surface is flat
and thins them at edges (small e) - the paper instead uses the first-order
differential model of Pilu & Fisher (1995) to space vertices evenly.  A
superquadric is the spherical product of two superellipses, so the sampling is
separable:

* u follows the meridian profile r(u) = (a1+a2)/2 spow(cos u, e1)
  (1 + t spow(sin u, e1)), z(u) = a3 spow(sin u, e1), t = (tx+ty)/2;
* v follows the cross-section superellipse (a1 wx spow(cos v, e2),
  a2 wy spow(sin v, e2)) at its widest (wx, wy = max over u of the
  cross-section scale, taper included).

Instead of Pilu & Fisher's stepwise update dtheta = spacing / |dC/dtheta|
(which needs clamping near the singular points cos, sin = 0 for e < 1) we
invert the arc length exactly: the curve is evaluated on a dense parameter
table (uniform, plus geometric refinement down to 1e-10 rad about every
singular point), its cumulative chord length is tabulated and the parameter is
interpolated at equally spaced arc lengths.  This is the limit Pilu & Fisher's
model approximates, and it has no clamping constant.

The resulting :class:`SurfaceGrid` is a (nu, nv) grid: neighbours along u are
rows i, i+1 and along v columns j, j+1 with j wrapping (v is periodic, -pi is
included, pi is not).  Rows 0 and nu-1 are the poles u = -pi/2, +pi/2 (all nv
points coincide there).  The renderer finds rim vertices by a sign change of
normal . ray between grid neighbours.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mvpose.body.superquadric import check_params, surface_normals, surface_points

_DENSE = 8193
_REFINE = np.logspace(-10.0, -1.5, 160)


@dataclass(frozen=True)
class SurfaceGrid:
    """A (nu, nv) sampling of one superquadric surface, in its local frame.

    u: (nu,) latitudes (rad), -pi/2 .. pi/2 inclusive, increasing.
    v: (nv,) longitudes (rad), from -pi, increasing, pi excluded (periodic).
    points: (nu, nv, 3) surface points zeta(u_i, v_j) (m).
    normals: (nu, nv, 3) unit outward normals.
    """

    u: np.ndarray
    v: np.ndarray
    points: np.ndarray
    normals: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """(nu, nv)."""
        return (self.u.shape[0], self.v.shape[0])


def _spow(c: np.ndarray, e: float) -> np.ndarray:
    c = np.where(np.abs(c) < 1e-15, 0.0, c)
    return np.sign(c) * np.abs(c) ** e


def _dense_table(t0: float, t1: float, singular: tuple[float, ...]) -> np.ndarray:
    """Sorted parameter table on [t0, t1], refined geometrically about singular points."""
    span = t1 - t0
    parts = [np.linspace(t0, t1, _DENSE)]
    for s in singular:
        parts.append(s - span * _REFINE)
        parts.append(s + span * _REFINE)
    t = np.concatenate(parts)
    return np.unique(t[(t >= t0) & (t <= t1)])


def _invert_arc_length(t: np.ndarray, xy: np.ndarray, n_intervals: int) -> tuple[np.ndarray, float]:
    """Parameters at n_intervals+1 equally spaced arc lengths of the polyline xy(t)."""
    seg = np.hypot(np.diff(xy[:, 0]), np.diff(xy[:, 1]))
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(cum[-1])
    targets = np.linspace(0.0, total, n_intervals + 1)
    out = np.interp(targets, cum, t)
    out[0], out[-1] = t[0], t[-1]
    return out, total


def _meridian(params) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Dense meridian table (u, (r, z)) and the widest cross-section scales wx, wy."""
    a1, a2, a3, e1, _e2, tx, ty = params
    u = _dense_table(-math.pi / 2, math.pi / 2, (-math.pi / 2, 0.0, math.pi / 2))
    cc = _spow(np.cos(u), e1)
    ss = _spow(np.sin(u), e1)
    r = 0.5 * (a1 + a2) * cc * (1.0 + 0.5 * (tx + ty) * ss)
    wx = float(np.max(cc * (1.0 + tx * ss)))
    wy = float(np.max(cc * (1.0 + ty * ss)))
    return u, np.stack([r, a3 * ss], axis=1), wx, wy


def _cross_section(params, wx: float, wy: float) -> tuple[np.ndarray, np.ndarray]:
    a1, a2, _a3, _e1, e2, _tx, _ty = params
    h = math.pi / 2
    v = _dense_table(-math.pi, math.pi, (-2 * h, -h, 0.0, h, 2 * h))
    return v, np.stack([a1 * wx * _spow(np.cos(v), e2), a2 * wy * _spow(np.sin(v), e2)], axis=1)


def meridian_length(params) -> float:
    """Arc length (m) of the mean meridian profile from pole to pole."""
    p = check_params(params)
    u, rz, _, _ = _meridian(p)
    return _invert_arc_length(u, rz, 1)[1]


def cross_section_length(params) -> float:
    """Perimeter (m) of the widest cross-section superellipse."""
    p = check_params(params)
    _, _, wx, wy = _meridian(p)
    v, xy = _cross_section(p, wx, wy)
    return _invert_arc_length(v, xy, 1)[1]


def equal_distance_angles(params, n_u: int, n_v: int) -> tuple[np.ndarray, np.ndarray]:
    """u (n_u+1,) pole to pole and v (n_v,) from -pi (pi excluded), at equal arc length.

    ``n_u`` is the number of intervals along the meridian, ``n_v`` the number
    of points around the cross-section.
    """
    p = check_params(params)
    if int(n_u) < 2 or int(n_v) < 3:
        raise ValueError(f"need n_u >= 2 and n_v >= 3, got n_u={n_u}, n_v={n_v}")
    u_tab, rz, wx, wy = _meridian(p)
    u, _ = _invert_arc_length(u_tab, rz, int(n_u))
    v_tab, xy = _cross_section(p, wx, wy)
    v, _ = _invert_arc_length(v_tab, xy, int(n_v))
    return u, v[:-1]


def _grid(params, u: np.ndarray, v: np.ndarray) -> SurfaceGrid:
    uu, vv = np.meshgrid(u, v, indexing="ij")
    shape = (u.shape[0], v.shape[0], 3)
    pts = surface_points(params, uu.ravel(), vv.ravel()).reshape(shape)
    nrm = surface_normals(params, uu.ravel(), vv.ravel()).reshape(shape)
    return SurfaceGrid(u=u, v=v, points=pts, normals=nrm)


def sample_surface(params, spacing: float) -> SurfaceGrid:
    """Equal-distance grid with neighbours about ``spacing`` metres apart (Pilu & Fisher 1995).

    Along u the spacing holds on the mean meridian; along v it holds on the
    widest cross-section (rings nearer the poles are denser, as in any
    spherical-product sampling).
    """
    p = check_params(params)
    if not (np.isfinite(spacing) and spacing > 0.0):
        raise ValueError(f"spacing (m) must be a positive number, got {spacing}")
    n_u = max(2, math.ceil(meridian_length(p) / spacing))
    n_v = max(3, math.ceil(cross_section_length(p) / spacing))
    u, v = equal_distance_angles(p, n_u, n_v)
    return _grid(p, u, v)


def sample_surface_linear(params, n_u: int, n_v: int) -> SurfaceGrid:
    """Linear (u, v) grid: n_u+1 latitudes pole to pole and n_v longitudes from -pi."""
    p = check_params(params)
    if int(n_u) < 2 or int(n_v) < 3:
        raise ValueError(f"need n_u >= 2 and n_v >= 3, got n_u={n_u}, n_v={n_v}")
    u = np.linspace(-math.pi / 2, math.pi / 2, int(n_u) + 1)
    v = np.linspace(-math.pi, math.pi, int(n_v) + 1)[:-1]
    return _grid(p, u, v)


def tessellate(params, n_u: int, n_v: int, sampling: str = "equal_distance") -> tuple[np.ndarray, np.ndarray]:
    """Closed triangle mesh of the superquadric: vertices (V, 3) local (m), triangles (T, 3) int32.

    ``n_u`` latitude bands (>= 2), ``n_v`` longitudes (>= 3).  Vertex 0 is the
    south pole (u = -pi/2), then n_u-1 rings of n_v vertices (v increasing),
    then the north pole: V = n_v (n_u - 1) + 2, T = 2 n_v (n_u - 1).  Every
    triangle is wound counter-clockwise seen from outside, so
    (b - a) x (c - a) points outward.  ``sampling`` is "equal_distance" (the
    angles of :func:`equal_distance_angles`) or "linear".
    """
    p = check_params(params)
    n_u, n_v = int(n_u), int(n_v)
    if sampling == "equal_distance":
        u, v = equal_distance_angles(p, n_u, n_v)
    elif sampling == "linear":
        if n_u < 2 or n_v < 3:
            raise ValueError(f"need n_u >= 2 and n_v >= 3, got n_u={n_u}, n_v={n_v}")
        u = np.linspace(-math.pi / 2, math.pi / 2, n_u + 1)
        v = np.linspace(-math.pi, math.pi, n_v + 1)[:-1]
    else:
        raise ValueError(f"sampling must be 'equal_distance' or 'linear', got {sampling!r}")
    uu, vv = np.meshgrid(u[1:-1], v, indexing="ij")
    ring_pts = surface_points(p, uu.ravel(), vv.ravel())
    poles = surface_points(p, np.array([-math.pi / 2, math.pi / 2]), np.zeros(2))
    vertices = np.concatenate([poles[:1], ring_pts, poles[1:]], axis=0)

    return vertices, ring_triangles(n_u - 1, n_v)


def ring_triangles(n_rings: int, n_v: int) -> np.ndarray:
    """(T, 3) int32 triangles of a closed mesh laid out as vertex 0 the south pole, ``n_rings`` rings of ``n_v``
    vertices from south to north, the north pole last; counter-clockwise seen from outside, T = 2 n_v n_rings."""
    north = 1 + n_rings * n_v
    j = np.arange(n_v)
    jn = (j + 1) % n_v
    tris = [np.stack([np.zeros(n_v, dtype=np.int64), 1 + jn, 1 + j], axis=1)]
    for i in range(n_rings - 1):
        lo, up = 1 + i * n_v, 1 + (i + 1) * n_v
        a, b, c, d = lo + j, lo + jn, up + jn, up + j
        tris.append(np.stack([a, b, c], axis=1))
        tris.append(np.stack([a, c, d], axis=1))
    top = 1 + (n_rings - 1) * n_v
    tris.append(np.stack([np.full(n_v, north), top + j, top + jn], axis=1))
    return np.concatenate(tris, axis=0).astype(np.int32)
