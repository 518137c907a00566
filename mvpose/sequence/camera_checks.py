"""Sanity checks of a sequence's calibration: what cannot work is refused, what is only suspicious is warned.

Against each camera's decoded frames (:func:`check_decoded_size`, :func:`check_intrinsics`):

- refused: a principal point outside the decoded image; a decoded size that differs from the calibrated one by
  more than a few pixels of cropping while the principal point lies far from the decoded image's centre (a
  calibration for another video size, e.g. half the resolution: every viewing ray would be wrong);
- warned: a size that differs by a few pixels (cropping, codec padding); a principal point far from the centre;
  a horizontal field of view outside [5°, 160°].

Against the scene (:func:`check_rig`), with the sequence's up axis and floor height (``sequence.toml``):

- refused: a camera at or below the floor; a camera whose image holds no floor within :data:`MAX_FLOOR_DISTANCE_M`
  (it looks up or away);
- warned: a camera lower than :data:`LOW_CAMERA_M` or higher than :data:`HIGH_CAMERA_M` above the floor (is
  the translation in metres?); an optical axis more than :data:`UP_TILT_DEG` above the horizon; a camera that
  sees none of the floor another camera sees (it cannot help carving the subject's volume).

Distortion is ignored here: the checks are coarse, and they need no compiled kernel.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from mvpose.errors import CalibrationError, SequenceError

#: Relative difference of decoded and calibrated size taken for cropping or codec padding (warned, kept).
SIZE_TOLERANCE = 0.02
#: Principal point this far from the image centre (fraction of the size) with a size mismatch: refused.
OFF_CENTRE_REFUSED = 0.1
#: Principal point this far from the image centre (fraction of the size), sizes agreeing: warned.
OFF_CENTRE_WARNED = 0.2
FOV_RANGE_DEG = (5.0, 160.0)
MAX_FLOOR_DISTANCE_M = 50.0
LOW_CAMERA_M = 0.3
HIGH_CAMERA_M = 15.0
UP_TILT_DEG = 20.0

_AXES = {"+X": (1, 0, 0), "-X": (-1, 0, 0), "+Y": (0, 1, 0), "-Y": (0, -1, 0), "+Z": (0, 0, 1), "-Z": (0, 0, -1)}


class SequenceWarning(UserWarning):
    """A sequence folder is usable but something in it is off (size, extra file, a camera very high, ...)."""


def _warn(message: str) -> None:
    warnings.warn(message, SequenceWarning, stacklevel=4)


def _off_centre(camera, width: int, height: int) -> float:
    """Distance of the principal point from the image centre, as a fraction of the image size (max over axes)."""
    return max(abs(camera.cx - (width - 1) / 2) / width, abs(camera.cy - (height - 1) / 2) / height)


def check_decoded_size(camera, decoded: tuple[int, int], where: str | Path) -> bool:
    """Whether ``camera`` (calibrated at ``camera.size``) may be used with frames of size ``decoded`` (w, h).

    Returns True (same size), or warns and returns True (a few pixels of cropping, or a principal point at the
    decoded image's centre: the recorded size is what is off); raises SequenceError otherwise.
    """
    w, h = (int(v) for v in decoded)
    cw, ch = (int(v) for v in camera.size)
    if (w, h) == (cw, ch):
        return True
    name = camera.name
    if not (-0.5 <= camera.cx < w - 0.5 and -0.5 <= camera.cy < h - 0.5):
        raise SequenceError(
            f"{where}: camera {name} decodes as {w}x{h} but the calibration says {cw}x{ch}, and its principal "
            f"point ({camera.cx:.1f}, {camera.cy:.1f}) lies outside the decoded image: the calibration does not "
            "fit this video; recalibrate, or supply the video at the calibrated size"
        )
    relative = max(abs(w - cw) / cw, abs(h - ch) / ch)
    off = _off_centre(camera, w, h)
    if relative <= SIZE_TOLERANCE:
        _warn(
            f"{where}: camera {name} decodes as {w}x{h} but the calibration says {cw}x{ch}; using the decoded size "
            f"with the calibrated intrinsics (a few pixels of cropping or codec padding: harmless)"
        )
        return True
    if off > OFF_CENTRE_REFUSED:
        factor = f"{w / cw:.3g}" if abs(w / cw - h / ch) < 0.01 * (w / cw) else f"{w / cw:.3g} x {h / ch:.3g}"
        raise SequenceError(
            f"{where}: camera {name} decodes as {w}x{h} but the calibration is for {cw}x{ch} frames (the video is "
            f"{factor} times that size), and its principal point ({camera.cx:.1f}, {camera.cy:.1f}) is "
            f"{100 * off:.0f} % of the image away from the decoded image's centre: the intrinsics are for the "
            f"other size, so every viewing ray would be wrong. Recalibrate at {w}x{h}, or scale the camera's "
            "matrix (fx, fy, cx, cy) and size in the calibration to the video"
        )
    _warn(
        f"{where}: camera {name} decodes as {w}x{h} but the calibration says {cw}x{ch}; its principal point "
        f"({camera.cx:.1f}, {camera.cy:.1f}) is near the decoded image's centre, so the decoded size is used with "
        "the calibrated intrinsics (check that the calibration was made at this size)"
    )
    return True


def check_intrinsics(camera, where: str | Path) -> None:
    """Warn about a principal point far from the centre or a field of view outside :data:`FOV_RANGE_DEG`."""
    w, h = (int(v) for v in camera.size)
    off = _off_centre(camera, w, h)
    if off > OFF_CENTRE_WARNED:
        _warn(
            f"{where}: camera {camera.name}'s principal point ({camera.cx:.1f}, {camera.cy:.1f}) is "
            f"{100 * off:.0f} % of the image away from the centre of its {w}x{h} frames; is the calibration for "
            "another image size?"
        )
    fov = math.degrees(2.0 * math.atan(w / (2.0 * camera.fx)))
    lo, hi = FOV_RANGE_DEG
    if not lo <= fov <= hi:
        _warn(
            f"{where}: camera {camera.name}'s focal length fx = {camera.fx:.1f} px gives a horizontal field of "
            f"view of {fov:.1f} degrees over {w} px, outside [{lo:g}, {hi:g}]; check the focal length and the "
            "image size"
        )


def _pixel_grid(camera, nx: int, ny: int) -> np.ndarray:
    w, h = camera.size
    u, v = np.meshgrid(np.linspace(-0.5, w - 0.5, nx), np.linspace(-0.5, h - 0.5, ny))
    return np.column_stack([u.ravel(), v.ravel()])


def _floor_points(camera, up: np.ndarray, floor: float, nx: int = 33, ny: int = 25) -> np.ndarray:
    """(M, 3) floor points seen through a grid of the camera's pixels, within :data:`MAX_FLOOR_DISTANCE_M`."""
    px = _pixel_grid(camera, nx, ny)
    xy = np.column_stack([(px[:, 0] - camera.cx) / camera.fx, (px[:, 1] - camera.cy) / camera.fy])
    d = np.column_stack([xy, np.ones(len(xy))]) @ camera.R  # camera -> world directions
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = camera.centre
    down = d @ up
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (floor - c @ up) / down
    keep = (down < -1e-9) & (t > 0) & (t <= MAX_FLOOR_DISTANCE_M)
    return c + t[keep, None] * d[keep]


def _sees(camera, points: np.ndarray) -> np.ndarray:
    """Which world points lie in front of ``camera`` (> 10 cm) and inside its image (no distortion)."""
    pc = points @ camera.R.T + camera.t
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.fx * pc[:, 0] / z + camera.cx
        v = camera.fy * pc[:, 1] / z + camera.cy
    w, h = camera.size
    return (z > 0.1) & (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)


def check_rig(cameras, where: str | Path, up_axis: str = "+Z", floor_height: float = 0.0) -> None:
    """Refuse cameras that cannot see the scene's floor; warn about implausible heights and viewing directions.

    ``where``: the calibration file (for messages); ``up_axis`` / ``floor_height``: the world's up direction
    and the floor's height along it (``sequence.toml``).
    """
    up = np.asarray(_AXES.get(up_axis, (0, 0, 1)), dtype=np.float64)
    floor = float(floor_height)
    frame = f"up axis {up_axis}, floor at {floor:g} m"
    seen: list[np.ndarray] = []
    for cam in cameras:
        c = cam.centre + 0.0  # no "-0.00" in messages
        height = float(c @ up) - floor
        at = f"({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) m"
        if height <= 0.0:
            raise CalibrationError(
                f"{where}: camera {cam.name} is at {at}, {abs(height):.2f} m {'below' if height < 0 else 'on'} the "
                f"floor ({frame}): its rotation or translation is wrong. The calibration holds world-to-camera "
                "poses (a Rodrigues rotation vector and a translation in metres); fix them, or set up_axis and "
                "floor_height in the sequence's sequence.toml"
            )
        axis = cam.R[2]  # the optical axis in world coordinates
        tilt = math.degrees(math.asin(float(np.clip(axis @ up, -1.0, 1.0))))
        points = _floor_points(cam, up, floor)
        if len(points) == 0:
            why = (
                f"it is {height:.0f} m above the floor: is its translation in metres?"
                if height > HIGH_CAMERA_M
                else "it looks up or away from the scene, so its rotation is wrong; fix the camera's rotation vector"
            )
            raise CalibrationError(
                f"{where}: camera {cam.name} (at {at}, its optical axis {tilt:+.0f} degrees from the horizon) sees no "
                f"floor within {MAX_FLOOR_DISTANCE_M:g} m ({frame}): {why}"
            )
        if height < LOW_CAMERA_M or height > HIGH_CAMERA_M:
            _warn(
                f"{where}: camera {cam.name} is {height:.2f} m above the floor ({frame}); that is unusual for a "
                "camera filming people: check its translation (metres) and the up axis"
            )
        if tilt > UP_TILT_DEG:
            _warn(
                f"{where}: camera {cam.name}'s optical axis points {tilt:.0f} degrees above the horizon ({frame}); "
                "check its rotation"
            )
        seen.append(points)
    if len(cameras) < 2:
        return
    for i, cam in enumerate(cameras):
        others = [o for j, o in enumerate(cameras) if j != i]
        shared = np.zeros(len(seen[i]), dtype=bool)
        for other in others:
            shared |= _sees(other, seen[i])
        if not shared.any():
            _warn(
                f"{where}: camera {cam.name} sees none of the floor that another camera sees: it cannot help "
                "carving the subject's volume; check its rotation and translation"
            )
