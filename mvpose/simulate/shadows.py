"""Soft cast shadows of people on the floor of the simulated platform.

Each person's points (joints, body centres; world, metres) are projected
onto the floor plane along the light direction, q = p - (p_z - z_f) / L_z L
(``L`` points towards the light), and splatted as Gaussian footprints whose
width grows with the point's height above the floor (a wider penumbra for
parts far from the floor).  Only pixels that see the floor are darkened, by
at most ``strength``.  This is the cast-shadow clutter that the paper's
background subtraction must cope with (Hofmann & Gavrila 2012, §3.3, §4).
"""

from __future__ import annotations

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.simulate import _shadow_kernels as _k
from mvpose.simulate.environment import ID_FLOOR, EnvironmentConfig, camera_rays, image_rect

_DEFAULT_LIGHT = EnvironmentConfig().light_direction


class ShadowCaster:
    """Floor shadows for one camera.

    ``ids`` (H, W) is the object-id image of
    :func:`~mvpose.simulate.environment.render_environment`; pixels whose id is in
    ``floor_ids`` see the floor plane z = ``floor_z`` (metres).  The floor point
    of each such pixel is computed once here.  ``light_direction`` points
    towards the light (world; it must point up).
    """

    def __init__(
        self,
        camera: PinholeCamera,
        ids: np.ndarray,
        light_direction=_DEFAULT_LIGHT,
        floor_z: float = 0.0,
        floor_ids: tuple[int, ...] = (ID_FLOOR,),
    ) -> None:
        w, h = camera.size
        ids = np.asarray(ids)
        if ids.shape != (h, w):
            raise ValueError(f"ids must have the shape {(h, w)} of camera {camera.name!r}, got {ids.shape}")
        L = np.asarray(light_direction, dtype=np.float64)
        if L.shape != (3,) or not np.all(np.isfinite(L)) or L[2] <= 0.0:
            raise ValueError(f"light_direction must be 3 numbers with z > 0, got {light_direction!r}")
        self.camera = camera
        self.light = L / np.linalg.norm(L)
        self.floor_z = float(floor_z)
        origin, dirs = camera_rays(camera)
        floor = np.isin(ids, np.asarray(floor_ids)) & (dirs[..., 2] < 0.0)
        t = np.where(floor, (self.floor_z - origin[2]) / np.where(floor, dirs[..., 2], -1.0), np.nan)
        xy = origin[:2] + t[..., None] * dirs[..., :2]
        self.floor_xy = np.ascontiguousarray(xy)
        self.floor_mask = floor

    def blobs(self, points: np.ndarray, radius: float = 0.12) -> np.ndarray:
        """Shadow blobs (M, 4) = (x, y, sigma, weight) of one person's points (M, 3)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        height = np.maximum(p[:, 2] - self.floor_z, 0.0)
        q = p[:, :2] - (height / self.light[2])[:, None] * self.light[:2]
        sigma = radius * (0.6 + 0.35 * height)
        weight = np.full(len(p), 0.7)
        return np.column_stack([q, sigma, weight])

    def apply(
        self,
        colour: np.ndarray,
        people_points: list[np.ndarray],
        strength: float = 0.5,
        radius: float = 0.12,
    ) -> None:
        """Darken the floor in ``colour`` (H, W, 3) float32, in place, under each
        person's points (list of (M, 3) arrays, world metres); ``strength`` in
        [0, 1] is the largest attenuation, ``radius`` (m) the footprint of a point
        at floor height."""
        w, h = self.camera.size
        if colour.shape != (h, w, 3) or colour.dtype != np.float32:
            raise ValueError(f"colour must be float32 of shape {(h, w, 3)}, got "
                             f"{colour.dtype} {colour.shape}")  # fmt: skip
        if not 0.0 <= strength <= 1.0:
            raise ValueError(f"strength must be in [0, 1], got {strength}")
        if radius <= 0.0:
            raise ValueError(f"radius must be > 0 m, got {radius}")
        rects, starts, all_blobs = [], [0], []
        for pts in people_points:
            b = self.blobs(pts, radius)
            if len(b) == 0:
                continue
            reach = 3.0 * b[:, 2:3]
            lo = (b[:, :2] - reach).min(axis=0)
            hi = (b[:, :2] + reach).max(axis=0)
            rect = image_rect(self.camera, (lo[0], lo[1], self.floor_z),
                              (hi[0], hi[1], self.floor_z))  # fmt: skip
            if rect is None:
                continue
            rects.append(rect)
            all_blobs.append(b)
            starts.append(starts[-1] + len(b))
        if not rects:
            return
        target = colour if colour.flags.c_contiguous else np.ascontiguousarray(colour)
        _k.splat_shadows_kernel(
            self.floor_xy, np.array(rects, dtype=np.int64), np.array(starts, dtype=np.int64),
            np.concatenate(all_blobs), float(strength), target,
        )  # fmt: skip
        if target is not colour:
            colour[...] = target
