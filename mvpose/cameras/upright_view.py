"""Upright views: a virtual pinhole camera that looks straight at the subject with the world vertical upright.

The library's exemplars (§3.4.1) are orthographic views of an upright body
whose root lies on the optical axis.  A real camera sees the subject off its
axis and, when it is rolled or pitched (portrait rigs, cameras tilted down at
a person), with the world vertical tilted in the image: on the Pose2Sim rig the
vertical through the subject leans by up to 26° in one view.  An upright
exemplar then matches a leaning silhouette badly, and the pose that explains
the tilt best is often the mirrored one.

An *upright view* of a real camera is the virtual camera at the same centre C
whose optical axis points at a target point X (the subject's upper-body
centre) and whose image x axis is horizontal:

    z = (X − C) / |X − C|,   x = (z × e_z) / |z × e_z|,   y = z × x   (rows of R)

(OpenCV camera frame: x right, y down, z forward; e_z the world up axis).  It
has no distortion, focal length ``f = scale_px_per_m · |X − C|`` (so a metre at
the target's distance spans ``scale_px_per_m`` pixels, the library scale) and
its principal point placed so that a given box of its image plane is its
image.  Since it shares the real camera's centre, every ray of one is a ray of
the other: its image is the real image resampled through a homography (and the
real lens distortion), with no parallax.
"""

from __future__ import annotations

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import CalibrationError

_UP = np.array([0.0, 0.0, 1.0])


def upright_rotation(centre, target) -> np.ndarray:
    """(3, 3) world → camera rotation of the upright view from ``centre`` towards ``target`` (both (3,) m).

    Rows: x (horizontal, right in the image), y (down in the image, within the vertical plane through the
    optical axis), z (the optical axis).  Raises CalibrationError when the target lies straight above or
    below the centre (no horizontal direction is defined).
    """
    c = np.asarray(centre, dtype=np.float64).reshape(3)
    x_t = np.asarray(target, dtype=np.float64).reshape(3)
    d = x_t - c
    n = float(np.linalg.norm(d))
    if not n > 1e-9:
        raise CalibrationError("upright view: the target coincides with the camera centre")
    z = d / n
    x = np.cross(z, _UP)
    nx = float(np.linalg.norm(x))
    if nx < 1e-6:
        raise CalibrationError("upright view: the target lies straight above or below the camera")
    x /= nx
    y = np.cross(z, x)
    return np.stack([x, y, z])


def upright_view(
    camera: PinholeCamera, target, scale_px_per_m: float, box: tuple[float, float, float, float] | None = None
) -> PinholeCamera:
    """The upright view of ``camera`` towards ``target`` (3,) m at ``scale_px_per_m`` px/m (module docstring).

    ``box`` (x0, y0, x1, y1): integer pixel box of the view's image plane with the principal point at (0, 0)
    that becomes the image (size (x1 − x0, y1 − y0), principal point (−x0, −y0)); None: a 1 × 1 image with
    the principal point at (0, 0), for projecting points to choose the box.
    """
    s = float(scale_px_per_m)
    if not (np.isfinite(s) and s > 0.0):
        raise ValueError(f"scale_px_per_m must be > 0, got {scale_px_per_m}")
    centre = np.asarray(camera.centre, dtype=np.float64)
    R = upright_rotation(centre, target)
    f = s * float(np.linalg.norm(np.asarray(target, dtype=np.float64).reshape(3) - centre))
    if box is None:
        x0, y0, x1, y1 = 0, 0, 1, 1
    else:
        x0, y0, x1, y1 = (int(v) for v in box)
        if x1 <= x0 or y1 <= y0:
            raise ValueError(f"box must have x1 > x0 and y1 > y0, got {box}")
    K = np.array([[f, 0.0, -float(x0)], [0.0, f, -float(y0)], [0.0, 0.0, 1.0]])
    return PinholeCamera(camera.name, (x1 - x0, y1 - y0), K, np.zeros(5), R, -R @ centre)


def transfer_pixels(source: PinholeCamera, target: PinholeCamera, pixels) -> np.ndarray:
    """(M, 2) pixels of ``target`` seen along the same rays as ``pixels`` (M, 2) of ``source``.

    Both cameras must share their centre (an upright view and its real camera): the ray through a source
    pixel (undistorted) is projected into the target (distorted), so the result holds at every depth.
    """
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if np.linalg.norm(np.asarray(source.centre) - np.asarray(target.centre)) > 1e-6:
        raise ValueError(f"cameras {source.name!r} and {target.name!r} do not share their centre")
    origin, d = source.pixel_rays(px)
    return np.asarray(target.project(origin + d), dtype=np.float64).reshape(-1, 2)


__all__ = ["transfer_pixels", "upright_rotation", "upright_view"]
