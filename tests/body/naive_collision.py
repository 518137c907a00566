"""Slow, obviously correct references for superquadric tests (plain numpy)."""

from __future__ import annotations

import numpy as np


def inside_outside_naive(params, pts: np.ndarray) -> np.ndarray:
    """F of COMMON.md written directly in numpy (vectorised), local points (M, 3)."""
    a1, a2, a3, e1, e2, tx, ty = (float(x) for x in params)
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    xp = x / (tx * z / a3 + 1.0)
    yp = y / (ty * z / a3 + 1.0)
    return ((np.abs(xp) / a1) ** (2 / e2) + (np.abs(yp) / a2) ** (2 / e2)) ** (e2 / e1) + (np.abs(z) / a3) ** (2 / e1)


def min_max_f_on_grid(pa, ta: np.ndarray, pb, tb: np.ndarray, step: float = 0.004) -> float:
    """min over a world grid of max(F_A, F_B): < 1 iff the two solids share a grid point.

    The grid (spacing ``step`` m) spans the intersection of the two parts'
    world bounding boxes (from their local boxes of half-extents a (1 + |t|)).
    Returns inf when the boxes do not overlap.
    """
    lo, hi = [], []
    for p, t in ((pa, ta), (pb, tb)):
        half = np.array([p[0] * (1 + abs(p[5])), p[1] * (1 + abs(p[6])), p[2]])
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        world = corners @ t[:3, :3].T + t[:3, 3]
        lo.append(world.min(0))
        hi.append(world.max(0))
    low, high = np.maximum(lo[0], lo[1]), np.minimum(hi[0], hi[1])
    if np.any(low >= high):
        return float("inf")
    axes = [np.arange(low[i], high[i] + step, step) for i in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    fa = inside_outside_naive(pa, (g - ta[:3, 3]) @ ta[:3, :3])
    fb = inside_outside_naive(pb, (g - tb[:3, 3]) @ tb[:3, :3])
    return float(np.min(np.maximum(fa, fb)))


def winding_number(vertices: np.ndarray, triangles: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Generalised winding number of a closed mesh at points (Van Oosterom-Strackee solid angles).

    About 1 inside, 0 outside an outward-wound closed mesh.
    """
    out = np.zeros(pts.shape[0])
    for i, p in enumerate(pts):
        a = vertices[triangles[:, 0]] - p
        b = vertices[triangles[:, 1]] - p
        c = vertices[triangles[:, 2]] - p
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
        den += np.einsum("ij,ij->i", c, a) * lb
        out[i] = np.sum(2.0 * np.arctan2(num, den)) / (4.0 * np.pi)
    return out


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniform random rotation matrix (QR of a Gaussian matrix, sign-fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q
