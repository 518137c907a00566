"""Slow, obviously correct references and small pose sets for the exemplar / tree tests."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

#: Upright pose, arms hanging slightly out (degrees, eq. 3 order).
BASE_DEG = np.array([90, 90, 0, 0, 0, 0, 10, 0, 10, 0, 10, 0, 10], dtype=np.float64)


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 13) rad: upright torso, any ψt, arms over most of Table 5's ranges."""
    p = np.tile(BASE_DEG, (n, 1))
    p[:, 0] = rng.uniform(80, 90, n)
    p[:, 1] = rng.uniform(85, 95, n)
    p[:, 2] = rng.uniform(-180, 180, n)
    p[:, 4] = rng.uniform(-30, 30, n)
    for s in (5, 9):  # phi_s, theta_s, psi_s, theta_e
        p[:, s] = rng.uniform(-45, 140, n)
        p[:, s + 1] = rng.uniform(15, 140, n)
        p[:, s + 2] = rng.uniform(-80, 100, n)
        p[:, s + 3] = rng.uniform(0, 140, n)
    return np.radians(p)


def refine(rng: np.random.Generator, coarse: np.ndarray, per: int, step_deg: float) -> np.ndarray:
    """A finer library: each coarse pose followed by ``per`` neighbours a few degrees away."""
    out = [coarse[:, None]]
    jitter = rng.uniform(-step_deg, step_deg, (coarse.shape[0], per, 13))
    jitter[..., :2] = 0.0
    out.append(coarse[:, None] + np.radians(jitter))
    return np.concatenate(out, axis=1).reshape(-1, 13)


def edt(edges: np.ndarray) -> np.ndarray:
    """Euclidean distance (px) to the nearest nonzero pixel (scipy)."""
    return distance_transform_edt(edges == 0)


def directed(points: np.ndarray, dt: np.ndarray) -> float:
    """Mean of dt under integer points (x, y)."""
    return float(dt[points[:, 1], points[:, 0]].mean())
