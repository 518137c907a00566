"""Slow, obviously correct references for the rasteriser tests.

* :func:`painter_mask` - every triangle filled with ``cv2.fillConvexPoly`` in
  painter's order (far to near by mean depth), projected with the camera's
  own ``project``.
* :func:`ray_cast` - per pixel, the nearest ray-triangle intersection
  (Moller-Trumbore, all triangles) of an undistorted pinhole or orthographic
  camera: camera depth and part of the hit.
"""

from __future__ import annotations

import cv2
import numpy as np


def world_vertices(mesh, part_transforms) -> np.ndarray:
    T = part_transforms[mesh.vertex_part]
    return np.einsum("vij,vj->vi", T[:, :3, :3], mesh.vertices) + T[:, :3, 3]


def painter_mask(mesh, part_transforms, camera) -> tuple[np.ndarray, np.ndarray]:
    """(mask uint8 0/255, labels int8) by painter's algorithm with cv2.fillConvexPoly."""
    w, h = camera.size
    pw = world_vertices(mesh, part_transforms)
    uv = camera.project(pw)
    depth = camera.depth(pw)
    tri = mesh.triangles
    order = np.argsort(-depth[tri].mean(axis=1), kind="stable")
    labels = np.full((h, w), -1, dtype=np.int16)
    shift = 8
    for t in order:
        pts = np.round(uv[tri[t]] * (1 << shift)).astype(np.int32)
        cv2.fillConvexPoly(labels, pts, int(mesh.triangle_part[t]), lineType=cv2.LINE_8, shift=shift)
    mask = np.where(labels >= 0, 255, 0).astype(np.uint8)
    return mask, labels.astype(np.int8)


def ray_cast(mesh, part_transforms, camera, pixels) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of each pixel centre (M, 2) (x, y): depth (M,) (inf: miss) and part (M,) (-1)."""
    pw = world_vertices(mesh, part_transforms)
    R = camera.R
    if hasattr(camera, "K"):
        pc = pw @ R.T + camera.t
        Kinv = np.linalg.inv(camera.K)
        d = np.c_[pixels, np.ones(len(pixels))] @ Kinv.T  # ray directions with d_z = 1
        o = np.zeros_like(d)
    else:
        pc = pw @ R.T
        d = np.tile([0.0, 0.0, 1.0], (len(pixels), 1))
        o = np.c_[(pixels - np.asarray(camera.centre)) / camera.scale, np.full(len(pixels), -1e3)]
    tri = pc[mesh.triangles]  # (T, 3, 3)
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    depth = np.full(len(pixels), np.inf)
    part = np.full(len(pixels), -1)
    for m in range(len(pixels)):
        pvec = np.cross(d[m], e2)
        det = np.einsum("ij,ij->i", e1, pvec)
        good = np.abs(det) > 1e-15
        inv = np.where(good, 1.0 / np.where(good, det, 1.0), 0.0)
        tvec = o[m] - v0
        u = np.einsum("ij,ij->i", tvec, pvec) * inv
        qvec = np.cross(tvec, e1)
        v = (qvec @ d[m]) * inv
        s = np.einsum("ij,ij->i", e2, qvec) * inv
        hit = good & (u >= 0) & (v >= 0) & (u + v <= 1) & (s > 0)
        if hit.any():
            z = o[m, 2] + s[hit] * d[m, 2]
            k = np.argmin(z)
            depth[m] = z[k]
            part[m] = mesh.triangle_part[np.flatnonzero(hit)[k]]
    return depth, part
