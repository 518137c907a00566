"""Calibrated perspective camera: OpenCV pinhole model with lens distortion.

Conventions: world frame in metres (+Z up); camera frame OpenCV (x right,
y down, z forward); ``R``/``t`` map world -> camera (``Xc = R @ X + t``), as
in the Pose2Sim/OpenCV calibration files.  Pixel coordinates have the centre
of the top-left pixel at (0, 0), so the image covers [-0.5, w - 0.5) x
[-0.5, h - 0.5).  The projection is the one of ``cv2.projectPoints`` (see
:mod:`mvpose.cameras._projection_kernels`); its Jacobian is the ``J_P`` of
eq. 12 of Hofmann & Gavrila (2012).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mvpose.cameras import _projection_kernels as _k
from mvpose.cameras.rotation import matrix_to_rodrigues, rodrigues_to_matrix
from mvpose.errors import CalibrationError

#: Fixed-point iterations used to undistort pixels (cv2 default is 5; 20
#: reaches float precision for the distortion of real lenses).
UNDISTORT_ITERATIONS = 20


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, order="C", copy=True)
    a.flags.writeable = False
    return a


def _checked_array(value, shape: tuple[int, ...], what: str, camera: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"camera {camera!r}: {what} must be numbers of shape {shape}, got {value!r}") from exc
    if a.shape != shape:
        raise CalibrationError(f"camera {camera!r}: {what} must have shape {shape}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f"camera {camera!r}: {what} contains NaN or inf: {a.tolist()}")
    return a


def _checked_size(size, camera: str) -> tuple[int, int]:
    try:
        w, h = (float(s) for s in size)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"camera {camera!r}: size must be [width, height] in pixels, got {size!r}") from exc
    if not (w.is_integer() and h.is_integer() and w > 0 and h > 0):
        raise CalibrationError(
            f"camera {camera!r}: size must be two positive whole numbers [width, height], got {list(size)!r}"
        )
    return int(w), int(h)


def _checked_dist(dist, camera: str) -> np.ndarray:
    d = np.asarray(dist, dtype=np.float64).reshape(-1)
    if d.shape not in ((4,), (5,)):
        raise CalibrationError(
            f"camera {camera!r}: distortions must be [k1, k2, p1, p2] or [k1, k2, p1, p2, k3], got {d.size} values"
        )
    if d.size == 4:
        d = np.append(d, 0.0)
    return _checked_array(d, (5,), "distortions", camera)


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """A calibrated camera: intrinsics K (3,3), distortion (k1, k2, p1, p2, k3),
    world->camera rotation R (3,3) and translation t (3,) in metres.

    ``size`` is (width, height) in pixels.  Arrays are stored as read-only
    contiguous float64.  Equality compares name, size and all arrays exactly.
    """

    name: str
    size: tuple[int, int]
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    _rvec: np.ndarray | None = field(default=None, repr=False, kw_only=True)

    def __post_init__(self) -> None:
        name = str(self.name)
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "size", _checked_size(self.size, name))
        K = _checked_array(self.K, (3, 3), "matrix K", name)
        if not np.array_equal(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0:
            raise CalibrationError(
                f"camera {name!r}: matrix K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}"
            )
        if K[0, 1] != 0.0:
            raise CalibrationError(
                f"camera {name!r}: matrix K has skew K[0][1] = {K[0, 1]}; skew is not supported, set it to 0"
            )
        if K[0, 0] <= 0.0 or K[1, 1] <= 0.0:
            raise CalibrationError(
                f"camera {name!r}: focal lengths fx, fy must be > 0 pixels, got fx={K[0, 0]}, fy={K[1, 1]}"
            )
        R = _checked_array(self.R, (3, 3), "rotation R", name)
        err = float(np.max(np.abs(R @ R.T - np.eye(3))))
        if err > 1e-6 or np.linalg.det(R) <= 0.0:
            raise CalibrationError(
                f"camera {name!r}: rotation R must be orthonormal with det +1 "
                f"(|R R^T - I| = {err:.3g}, det = {np.linalg.det(R):.6g})"
            )
        object.__setattr__(self, "K", _readonly(K))
        object.__setattr__(self, "dist", _readonly(_checked_dist(self.dist, name)))
        object.__setattr__(self, "R", _readonly(R))
        object.__setattr__(self, "t", _readonly(_checked_array(self.t, (3,), "translation", name)))
        if self._rvec is not None:
            object.__setattr__(self, "_rvec", _readonly(_checked_array(self._rvec, (3,), "rotation", name)))

    # -- construction -------------------------------------------------------

    @classmethod
    def from_rodrigues(cls, name, size, K, dist, rvec, tvec) -> PinholeCamera:
        """Camera from a Rodrigues rotation vector (radians, world->camera)."""
        r = _checked_array(np.asarray(rvec, dtype=np.float64).reshape(-1), (3,), "rotation", name)
        return cls(name, size, K, dist, rodrigues_to_matrix(r), tvec, _rvec=r)

    def with_image_size(self, width: int, height: int) -> PinholeCamera:
        """Same intrinsics and pose, a new image size (w, h) in pixels."""
        return PinholeCamera(self.name, (width, height), self.K, self.dist, self.R, self.t, _rvec=self._rvec)

    def scaled(self, factor: float) -> PinholeCamera:
        """The camera for the image resized by ``factor`` (e.g. 0.5 for half size).

        With pixel centres at integer coordinates (the convention of
        ``cv2.resize``), a pixel u maps to factor * (u + 0.5) - 0.5, so
        fx, fy scale by ``factor`` and cx' = factor * (cx + 0.5) - 0.5.  The
        new size is the rounded scaled size.  Distortion is unchanged (it acts
        on normalised coordinates).
        """
        s = float(factor)
        if not (math.isfinite(s) and s > 0.0):
            raise CalibrationError(f"camera {self.name!r}: scale factor must be > 0, got {factor}")
        K = self.K.copy()
        K[0, 0] *= s
        K[1, 1] *= s
        K[0, 2] = s * (K[0, 2] + 0.5) - 0.5
        K[1, 2] = s * (K[1, 2] + 0.5) - 0.5
        w = max(1, round(self.size[0] * s))
        h = max(1, round(self.size[1] * s))
        return PinholeCamera(self.name, (w, h), K, self.dist, self.R, self.t, _rvec=self._rvec)

    # -- properties ---------------------------------------------------------

    @property
    def rvec(self) -> np.ndarray:
        """Rodrigues vector (3,) of R (radians); the one given at construction if any."""
        if self._rvec is not None:
            return self._rvec.copy()
        return matrix_to_rodrigues(self.R)

    @property
    def centre(self) -> np.ndarray:
        """Camera centre in world coordinates (metres): -R^T t."""
        return -(self.R.T @ self.t)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    # -- geometry -----------------------------------------------------------

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (...,3) in metres -> camera-frame points (...,3)."""
        p = _points(points, "points")
        return p @ self.R.T + self.t

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame z (metres) of world points (...,3) -> (...)."""
        p = _points(points, "points")
        return p @ self.R[2] + self.t[2]

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (...,3) in metres -> pixels (...,2), with distortion."""
        p = _points(points, "points")
        flat = np.ascontiguousarray(p.reshape(-1, 3))
        uv = _k.project_points(flat, self.R, self.t, self.fx, self.fy, self.cx, self.cy, self.dist)
        return uv.reshape(*p.shape[:-1], 2)

    def project_with_jacobian(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (M,3) -> (pixels (M,2), J (M,2,3) = d(u,v)/dX_world in px/m)."""
        p = _points(points, "points")
        if p.ndim != 2:
            raise ValueError(f"points must have shape (M, 3), got {p.shape}")
        return _k.project_points_jacobian(
            np.ascontiguousarray(p), self.R, self.t, self.fx, self.fy, self.cx, self.cy, self.dist
        )

    def undistort_pixels(self, pixels: np.ndarray, iterations: int = UNDISTORT_ITERATIONS) -> np.ndarray:
        """Pixels (M,2) -> undistorted normalised coordinates (M,2) (x/z, y/z)."""
        px = _pixels(pixels)
        return _k.undistort_pixels(px, self.fx, self.fy, self.cx, self.cy, self.dist, int(iterations))

    def pixel_rays(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Viewing rays of pixels (M,2): (origins (M,3) = centre, unit directions (M,3)), world."""
        xy = self.undistort_pixels(pixels)
        d_cam = np.column_stack([xy, np.ones(len(xy))])
        d = d_cam @ self.R  # = (R^T d_cam^T)^T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        origins = np.broadcast_to(self.centre, d.shape).copy()
        return origins, d

    def in_image(self, pixels: np.ndarray) -> np.ndarray:
        """Bool mask (...) of pixels (...,2) inside [-0.5, w-0.5) x [-0.5, h-0.5)."""
        px = np.asarray(pixels, dtype=np.float64)
        if px.shape[-1:] != (2,):
            raise ValueError(f"pixels must have shape (..., 2), got {px.shape}")
        u = px[..., 0]
        v = px[..., 1]
        w, h = self.size
        return (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)

    # -- equality -----------------------------------------------------------

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PinholeCamera):
            return NotImplemented
        return (
            self.name == other.name
            and self.size == other.size
            and all(np.array_equal(getattr(self, a), getattr(other, a)) for a in ("K", "dist", "R", "t"))
        )

    def __hash__(self) -> int:
        return hash((self.name, self.size, self.K.tobytes(), self.R.tobytes(), self.t.tobytes()))


def _points(points: np.ndarray, what: str) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"{what} must have shape (..., 3) in metres, got {p.shape}")
    return p


def _pixels(pixels: np.ndarray) -> np.ndarray:
    px = np.asarray(pixels, dtype=np.float64)
    if px.ndim != 2 or px.shape[1] != 2:
        raise ValueError(f"pixels must have shape (M, 2), got {px.shape}")
    return np.ascontiguousarray(px)
