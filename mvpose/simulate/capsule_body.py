"""A second body family for the simulated subject: capsules instead of the estimator's superquadrics.

The estimator models the body with superquadrics (§3.2), and a subject rendered from the same family
flatters it.  Here every part of the actor's body becomes an elliptical capsule of the same sizes: in the
part's local frame (the superquadric's), a cylinder of elliptical cross-section with semi-axes ``a1``,
``a2`` between z = -h and z = +h, closed by half-ellipsoids of semi-axes (a1, a2, c), with c = min(a1, a2)
and h = max(a3 - c, 0), so the part has the superquadric's extent a3 along its axis but no squareness and
no tapering.  The implicit function, whose gradient gives the normals, is
(x / a1)^2 + (y / a2)^2 + (z_c / c)^2 = 1 with z_c = z - clip(z, -h, h).
"""

from __future__ import annotations

import numpy as np

from mvpose.body.surface_sampling import ring_triangles
from mvpose.render.body_mesh import BodyMesh


def capsule_dimensions(params: np.ndarray) -> tuple[float, float, float, float]:
    """(a1, a2, c, h) of the capsule that replaces superquadric ``params`` (a1, a2, a3, ...)."""
    a1, a2, a3 = (float(v) for v in np.asarray(params, np.float64)[:3])
    c = min(a1, a2)
    return a1, a2, c, max(a3 - c, 0.0)


def capsule_tessellation(params: np.ndarray, n_u: int, n_v: int) -> tuple[np.ndarray, np.ndarray]:
    """Closed mesh (vertices (V, 3), triangles (T, 3) int32) of the capsule of ``params``.

    Like :func:`mvpose.body.surface_sampling.tessellate`: vertex 0 the south pole, rings of ``n_v``
    vertices, the north pole last, triangles counter-clockwise seen from outside.  Each cap has
    ``max(1, n_u // 2)`` rings; the two rings at the equator (z = -h and z = +h) bound the cylinder.
    """
    a1, a2, c, h = capsule_dimensions(params)
    n_cap = max(1, int(n_u) // 2)
    n_v = int(n_v)
    if n_v < 3:
        raise ValueError(f"need n_v >= 3 longitudes, got {n_v}")
    lat_s = -np.pi / 2 + (np.pi / 2) * np.arange(1, n_cap + 1) / n_cap  # south rings, up to the equator
    lat_n = (np.pi / 2) * np.arange(0, n_cap) / n_cap  # north rings, from the equator
    lats = np.concatenate([lat_s, lat_n])
    shift = np.concatenate([np.full(n_cap, -h), np.full(n_cap, h)])
    v = np.linspace(-np.pi, np.pi, n_v + 1)[:-1]
    uu, vv = np.meshgrid(lats, v, indexing="ij")
    ring = np.stack(
        [a1 * np.cos(uu) * np.cos(vv), a2 * np.cos(uu) * np.sin(vv), c * np.sin(uu) + shift[:, None]], axis=-1
    ).reshape(-1, 3)
    poles = np.array([[0.0, 0.0, -h - c], [0.0, 0.0, h + c]])
    vertices = np.concatenate([poles[:1], ring, poles[1:]])
    return vertices, ring_triangles(len(lats), n_v)


def capsule_mesh(sq_params: np.ndarray, n_u: int = 14, n_v: int = 20) -> BodyMesh:
    """One :class:`BodyMesh` of a capsule per row of ``sq_params`` (P, 7), in the parts' local frames."""
    params = np.asarray(sq_params, np.float64)
    verts, tris, vparts, tparts = [], [], [], []
    offset = 0
    for p in range(params.shape[0]):
        v, t = capsule_tessellation(params[p], n_u, n_v)
        verts.append(v)
        tris.append(t.astype(np.int64) + offset)
        vparts.append(np.full(len(v), p, np.int32))
        tparts.append(np.full(len(t), p, np.int32))
        offset += len(v)
    return BodyMesh(
        np.concatenate(verts), np.concatenate(vparts), np.concatenate(tris), np.concatenate(tparts), params.shape[0]
    )


def capsule_normals(params: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Outward (unnormalised) normals (N, 3) at part-local surface points ``local`` (N, 3) of the capsule."""
    a1, a2, c, h = capsule_dimensions(params)
    p = np.asarray(local, np.float64)
    zc = p[:, 2] - np.clip(p[:, 2], -h, h)
    return np.stack([p[:, 0] / a1**2, p[:, 1] / a2**2, zc / c**2], axis=1)
