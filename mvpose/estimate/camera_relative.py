"""Poses as a library exemplar sees them (§3.4.1, §3.4.3, §3.6.1).

The exemplars are orthographic views of the generic body with its root
(torso centre) at the world origin, seen from azimuth 0 (the camera on
world +x, looking along -x) at the library's elevation
(:class:`mvpose.library.exemplars.ExemplarRenderer`).  A real camera at
centre C sees a person with root x from the ground-plane azimuth

    a = atan2(C_y - x_y, C_x - x_x)     (radians, from world +x towards +y).

Rotating the whole scene by -a about the vertical axis through x puts the
camera on +x of the root.  The torso rotation of eq. 3 is
R_t = Rz(ψt) Ry(θt - 90°) Rx(φt - 90°), so the rotation about z composes
on the left and only ψt changes:

    ψt_rel = wrap(ψt - a),     every other angle unchanged.

The elevation of the real camera is ignored (the library has one
elevation, ``exemplars.elevation_deg``; §3.6.1 corrects the remaining
perspective effect with ψ_corr).  Scale: near the root a perspective camera
maps metres to about f / depth(x) pixels (the image scale, px/m); the
library uses ``scale_px_per_m``, so an image resized by
``library_scale_factor = scale_px_per_m / (f / depth)`` is at library scale
(f = the mean of fx and fy).
"""

from __future__ import annotations

import numpy as np

from mvpose.errors import CalibrationError

_TWO_PI = 2.0 * np.pi


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angle(s) in radians wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % _TWO_PI - np.pi


def _batch(pose, root) -> tuple[np.ndarray, np.ndarray]:
    p = np.atleast_2d(np.asarray(pose, dtype=np.float64))
    r = np.atleast_2d(np.asarray(root, dtype=np.float64))
    if p.ndim != 2 or p.shape[1] != 13:
        raise ValueError(f"pose must be (N, 13) joint angles in radians (eq. 3 order), got shape {np.shape(pose)}")
    if r.ndim != 2 or r.shape[1] != 3:
        raise ValueError(f"root must be (N, 3) torso centres in metres (world), got shape {np.shape(root)}")
    if r.shape[0] != p.shape[0]:
        if r.shape[0] == 1:
            r = np.repeat(r, p.shape[0], axis=0)
        else:
            raise ValueError(f"pose ({p.shape[0]} rows) and root ({r.shape[0]} rows) must have the same length")
    if not (np.isfinite(p).all() and np.isfinite(r).all()):
        raise ValueError("pose and root must be finite")
    return p, r


def _roots(root) -> np.ndarray:
    r = np.atleast_2d(np.asarray(root, dtype=np.float64))
    if r.ndim != 2 or r.shape[1] != 3 or not np.isfinite(r).all():
        raise ValueError(f"root must be finite (N, 3) torso centres in metres (world), got shape {np.shape(root)}")
    return r


def camera_azimuth(camera, root) -> np.ndarray:
    """(N,) ground-plane azimuth (rad) of ``camera``'s centre seen from each root (N, 3) m."""
    r = _roots(root)
    c = np.asarray(camera.centre, dtype=np.float64)
    d = c[None, :2] - r[:, :2]
    if np.any(np.hypot(d[:, 0], d[:, 1]) < 1e-9):
        raise CalibrationError(
            f"camera {getattr(camera, 'name', '?')!r} stands directly above or below a root: its azimuth is undefined"
        )
    return np.arctan2(d[:, 1], d[:, 0])


def camera_relative_pose(pose, root, camera) -> np.ndarray:
    """(N, 13) poses as the library exemplars see them from ``camera``: ψt_rel = wrap(ψt - azimuth)."""
    p, r = _batch(pose, root)
    out = p.copy()
    out[:, 2] = _wrap(p[:, 2] - camera_azimuth(camera, r))
    return out


def camera_relative_psi_t(psi_t, root, camera) -> np.ndarray:
    """(N,) torso azimuths ψt (rad) as ``camera`` sees them for poses that share one root (3,) m: column 2 of
    :func:`camera_relative_pose`, without copying the other twelve angles."""
    psi = np.asarray(psi_t, dtype=np.float64).reshape(-1)
    return _wrap(psi - camera_azimuth(camera, np.asarray(root, dtype=np.float64).reshape(1, 3))[0])


def world_pose_from_relative(rel_pose, root, camera) -> np.ndarray:
    """(N, 13) world poses of camera-relative poses: ψt = wrap(ψt_rel + azimuth); inverse of
    :func:`camera_relative_pose`."""
    p, r = _batch(rel_pose, root)
    out = p.copy()
    out[:, 2] = _wrap(p[:, 2] + camera_azimuth(camera, r))
    return out


def image_scale(camera, root) -> np.ndarray:
    """(N,) px per metre of a perspective ``camera`` at each root: mean(fx, fy) / depth(root)."""
    r = _roots(root)
    z = np.asarray(camera.depth(r), dtype=np.float64).reshape(-1)
    if np.any(z <= 0.0):
        raise CalibrationError(
            f"camera {getattr(camera, 'name', '?')!r}: a root lies behind the camera (depth {z.min():.3g} m)"
        )
    return 0.5 * (camera.fx + camera.fy) / z


def library_scale_factor(camera, root, library_scale_px_per_m: float) -> np.ndarray:
    """(N,) resize factor that brings ``camera``'s image at each root to the library scale."""
    s = float(library_scale_px_per_m)
    if not (np.isfinite(s) and s > 0.0):
        raise ValueError(f"library_scale_px_per_m must be > 0, got {library_scale_px_per_m}")
    return s / image_scale(camera, root)


def root_pixel(camera, root) -> np.ndarray:
    """(N, 2) pixel (x, y) of each root (N, 3) m in ``camera``'s image (distortion included)."""
    return np.asarray(camera.project(_roots(root)), dtype=np.float64).reshape(-1, 2)
