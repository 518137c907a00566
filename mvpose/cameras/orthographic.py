"""Orthographic camera, used to render the 2D pose exemplar library.

Hofmann & Gavrila (2012), Sect. 3.3/3.6.1: the exemplars are generated with
orthographic projection, which removes the camera distance from the library
and lets a view direction be changed by a torso rotation.  Projection:
``uv = scale * (R @ p)[:2] + (cx, cy)`` with ``R`` world->camera (OpenCV
axes: x right, y down, z = viewing direction), ``scale`` in pixels per metre
and (cx, cy) the pixel where the world origin lands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mvpose.cameras import _projection_kernels as _k
from mvpose.errors import CalibrationError


def _readonly(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64, order="C", copy=True)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class OrthographicCamera:
    """R (3,3) world->camera, scale (px/m), centre (cx, cy) px, size (w, h) px."""

    R: np.ndarray
    scale: float
    centre: tuple[float, float]
    size: tuple[int, int]

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=np.float64)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise CalibrationError(f"orthographic camera: R must be a finite (3,3) matrix, got {R}")
        if np.max(np.abs(R @ R.T - np.eye(3))) > 1e-6 or np.linalg.det(R) <= 0.0:
            raise CalibrationError("orthographic camera: R must be orthonormal with det +1")
        scale = float(self.scale)
        if not (math.isfinite(scale) and scale > 0.0):
            raise CalibrationError(f"orthographic camera: scale must be > 0 px/m, got {self.scale}")
        cx, cy = (float(c) for c in self.centre)
        if not (math.isfinite(cx) and math.isfinite(cy)):
            raise CalibrationError(f"orthographic camera: centre must be finite, got {self.centre}")
        w, h = (float(s) for s in self.size)
        if not (w.is_integer() and h.is_integer() and w > 0 and h > 0):
            raise CalibrationError(f"orthographic camera: size must be positive whole numbers (w, h), got {self.size}")
        object.__setattr__(self, "R", _readonly(R))
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "centre", (cx, cy))
        object.__setattr__(self, "size", (int(w), int(h)))

    @classmethod
    def looking_at(
        cls,
        view_direction,
        up=(0.0, 0.0, 1.0),
        scale: float = 1.0,
        size: tuple[int, int] = (1, 1),
    ) -> OrthographicCamera:
        """Camera viewing along ``view_direction`` (world), image up = ``up``.

        Camera z = view direction, x = z cross up (image right), y = z cross x
        (image down).  The world origin lands at the image centre
        ((w - 1) / 2, (h - 1) / 2).
        """
        z = np.asarray(view_direction, dtype=np.float64).reshape(3)
        u = np.asarray(up, dtype=np.float64).reshape(3)
        nz = np.linalg.norm(z)
        if not np.isfinite(nz) or nz == 0.0:
            raise CalibrationError(f"view_direction must be a non-zero vector, got {z}")
        z = z / nz
        x = np.cross(z, u)
        nx = np.linalg.norm(x)
        if not np.isfinite(nx) or nx < 1e-9 * max(np.linalg.norm(u), 1e-300):
            raise CalibrationError(f"view_direction {z} is parallel to up {u}; choose another up vector")
        x /= nx
        y = np.cross(z, x)
        w, h = size
        return cls(np.vstack([x, y, z]), scale, ((w - 1) / 2.0, (h - 1) / 2.0), size)

    @classmethod
    def for_azimuth(
        cls,
        azimuth_rad: float,
        elevation_rad: float = 0.0,
        scale: float = 1.0,
        size: tuple[int, int] = (1, 1),
    ) -> OrthographicCamera:
        """Camera on a circle around the world origin, looking at the origin.

        The camera sits in direction (cos el cos az, cos el sin az, sin el)
        from the origin (azimuth from world +X towards +Y, elevation above the
        horizontal plane; radians) and looks back at the origin with world +Z
        as image up.  Elevation must be inside (-pi/2, pi/2).
        """
        az = float(azimuth_rad)
        el = float(elevation_rad)
        if not (math.isfinite(az) and math.isfinite(el) and abs(el) < math.pi / 2):
            raise CalibrationError(
                f"azimuth must be finite and |elevation| < pi/2 rad, got {azimuth_rad}, {elevation_rad}"
            )
        position = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        return cls.looking_at(-position, (0.0, 0.0, 1.0), scale, size)

    @property
    def view_direction(self) -> np.ndarray:
        """Unit viewing direction (world) = camera z axis."""
        return self.R[2].copy()

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (...,3) in metres -> pixels (...,2)."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim < 1 or p.shape[-1] != 3:
            raise ValueError(f"points must have shape (..., 3), got {p.shape}")
        flat = np.ascontiguousarray(p.reshape(-1, 3))
        uv = _k.project_orthographic(flat, self.R, self.scale, self.centre[0], self.centre[1])
        return uv.reshape(*p.shape[:-1], 2)

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (metres) along the view direction from the origin's plane."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim < 1 or p.shape[-1] != 3:
            raise ValueError(f"points must have shape (..., 3), got {p.shape}")
        return p @ self.R[2]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, OrthographicCamera):
            return NotImplemented
        return (
            np.array_equal(self.R, other.R)
            and self.scale == other.scale
            and self.centre == other.centre
            and self.size == other.size
        )

    def __hash__(self) -> int:
        return hash((self.R.tobytes(), self.scale, self.centre, self.size))
