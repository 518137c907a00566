"""Per-vertex reference of eqs. 10-12 in plain numpy/scipy (slow, obviously correct)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from mvpose.body.kinematics import point_jacobians


def lookup(dt, uv) -> np.ndarray:
    """Eq. 11 by scipy.ndimage.map_coordinates (order 1) at points inside the image."""
    return ndimage.map_coordinates(dt.astype(np.float64), [uv[:, 1], uv[:, 0]], order=1)


def lookup_gradient(dt, uv) -> np.ndarray:
    """(M, 2) derivative of the bilinear interpolant, written out cell by cell."""
    t = dt.astype(np.float64)
    ix = np.minimum(np.floor(uv[:, 0]).astype(int), t.shape[1] - 2)
    iy = np.minimum(np.floor(uv[:, 1]).astype(int), t.shape[0] - 2)
    fx = uv[:, 0] - ix
    fy = uv[:, 1] - iy
    t00, t01 = t[iy, ix], t[iy, ix + 1]
    t10, t11 = t[iy + 1, ix], t[iy + 1, ix + 1]
    gx = (1 - fy) * (t01 - t00) + fy * (t11 - t10)
    gy = (1 - fx) * (t10 - t00) + fx * (t11 - t01)
    return np.c_[gx, gy]


def project_with_jacobian(camera, points):
    if hasattr(camera, "K"):
        return camera.project_with_jacobian(points)
    J = camera.scale * camera.R[:2]
    return camera.project(points), np.broadcast_to(J, (len(points), 2, 3))


def chamfer_and_gradient(model, fk, rims, dts, cameras, index=0):
    """D_C (eq. 10) and its gradient (eq. 12) vertex by vertex."""
    T = fk.part_transforms[index]
    values, grads = [], []
    for rim, dt, cam in zip(rims, dts, cameras, strict=True):
        t = T[rim.part]
        world = np.einsum("mij,mj->mi", t[:, :3, :3], rim.local) + t[:, :3, 3]
        uv, JP = project_with_jacobian(cam, world)
        Jd = lookup_gradient(dt, uv)
        Jpose = point_jacobians(model, fk, index, rim.part, world)  # (M, 3, 16)
        per_vertex = np.einsum("mi,mij,mjk->mk", Jd, JP, Jpose)
        values.append(lookup(dt, uv).mean())
        grads.append(per_vertex.mean(axis=0))
    return float(np.mean(values)), np.mean(grads, axis=0)
