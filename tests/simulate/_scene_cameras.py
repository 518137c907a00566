"""Small cameras for the scene tests (kept small so the tests stay fast)."""

from __future__ import annotations

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera


def look_at(centre, target, w=160, h=120, fov_deg=60.0, dist=(0.0, 0.0, 0.0, 0.0, 0.0), name="cam"):
    c = np.asarray(centre, float)
    f = np.asarray(target, float) - c
    f /= np.linalg.norm(f)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(f, right)
    R = np.stack([right, down, f])
    fx = 0.5 * w / np.tan(0.5 * np.radians(fov_deg))
    K = np.array([[fx, 0.0, 0.5 * (w - 1)], [0.0, fx, 0.5 * (h - 1)], [0.0, 0.0, 1.0]])
    return PinholeCamera(name, (w, h), K, dist, R, -R @ c)


def looking_down(height, x=0.0, y=0.0, w=80, h=60):
    R = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    c = np.array([x, y, height])
    K = np.array([[60.0, 0.0, 0.5 * (w - 1)], [0.0, 60.0, 0.5 * (h - 1)], [0.0, 0.0, 1.0]])
    return PinholeCamera("down", (w, h), K, np.zeros(5), R, -R @ c)


PLATFORM_CAMERA = dict(centre=(4.0, -3.0, 2.5), target=(0.0, 0.0, 1.0))
