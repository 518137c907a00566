"""Calibrated cameras over the simulated platform (the paper's setting, §4).

Cameras stand around the acting area at head-to-ceiling height and look
down at it, like the paper's three CCD cameras over a train-station
platform.  Poses are drawn from the configuration ranges with the sequence
seed, so a preset always gives the same calibration.

With ``[cameras] calibration = "FILE"`` the cameras are instead those of a
calibration file (:func:`mvpose.cameras.read_any_calibration`: Pose2Sim /
OpenCV TOML, Qualisys ``.qca.txt``, EasyMocap YAML): their names, image
sizes, intrinsics, distortion and poses, in the file's world frame (which
must be +Z up with the floor at z = 0, like the simulated scene).  Such a rig
is not checked against the acting area around the origin but against the
subject at its start position (:func:`check_subject_in_view`), and the
subject walks within :data:`CALIBRATION_ACTING_RADIUS_M` of that start.
"""

from __future__ import annotations

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import ConfigError, MvposeError
from mvpose.simulate.sim_config import CameraRigConfig

#: Radius (m) of the acting area that every camera must see entirely, feet to head.
ACTING_RADIUS_M = 1.2
ACTING_HEIGHT_M = 2.0
#: With the cameras of a calibration file: the subject walks within this radius (m) of its start, and each
#: camera must see a standing person there (a cylinder of :data:`PERSON_RADIUS_M`, floor to ACTING_HEIGHT_M).
CALIBRATION_ACTING_RADIUS_M = 0.5
PERSON_RADIUS_M = 0.3


def look_at_rotation(centre, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """World->camera rotation (OpenCV axes: x right, y down, z forward) looking from centre to target."""
    forward = np.asarray(target, float) - np.asarray(centre, float)
    norm = np.linalg.norm(forward)
    if norm == 0.0:
        raise ValueError("camera centre and target coincide")
    forward /= norm
    right = np.cross(forward, np.asarray(up, float))
    if np.linalg.norm(right) < 1e-9:
        raise ValueError("camera looks straight along the up axis; choose another target")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


def _azimuths(config: CameraRigConfig) -> np.ndarray:
    if config.azimuths_deg:
        if len(config.azimuths_deg) != config.count:
            raise ConfigError(
                f"cameras.azimuths_deg lists {len(config.azimuths_deg)} azimuths for "
                f"cameras.count = {config.count}; give one per camera or leave it empty"
            )
        return np.radians(config.azimuths_deg)
    if config.count == 1:
        return np.radians([config.azimuth_start_deg])
    full = config.azimuth_span_deg >= 360.0
    steps = config.count if full else config.count - 1
    return np.radians(config.azimuth_start_deg + config.azimuth_span_deg * np.arange(config.count) / steps)


def calibration_cameras(path) -> list[PinholeCamera]:
    """The cameras of the calibration file ``path``, for the simulator; ConfigError when it is unusable."""
    from mvpose.cameras.calibration_formats import read_any_calibration

    try:
        cameras = read_any_calibration(path)
    except MvposeError as exc:
        raise ConfigError(f"cameras.calibration = {str(path)!r}: {exc}") from None
    if not cameras:
        raise ConfigError(f"cameras.calibration = {str(path)!r}: the file holds no camera")
    return list(cameras)


def build_camera_rig(config: CameraRigConfig, seed: int) -> list[PinholeCamera]:
    """Cameras ``cam_1 … cam_C`` placed by ``config``; raises ConfigError if one misses the acting area.

    With ``config.calibration`` the cameras of that file, unchanged (``seed`` is not used).
    """
    if config.calibration:
        return calibration_cameras(config.calibration)
    rng = np.random.default_rng([seed, 7001])
    w, h = config.width, config.height
    fx = 0.5 * w / np.tan(0.5 * np.radians(config.horizontal_fov_deg))
    K = np.array([[fx, 0.0, 0.5 * (w - 1)], [0.0, fx, 0.5 * (h - 1)], [0.0, 0.0, 1.0]])
    k1, k2 = config.radial_distortion
    cameras = []
    for i, az in enumerate(_azimuths(config)):
        dist = rng.uniform(*sorted(config.distance_m))
        height = rng.uniform(*sorted(config.height_m))
        centre = np.array([dist * np.cos(az), dist * np.sin(az), height])
        target = np.array([0.0, 0.0, config.look_at_height_m]) + rng.normal(scale=0.1, size=3) * [1, 1, 0]
        R = look_at_rotation(centre, target)
        Ki = K.copy()
        Ki[:2, 2] += rng.normal(scale=2.0, size=2)  # principal points are never exactly central
        d = np.array([k1, k2, 0.0, 0.0, 0.0]) * rng.uniform(0.8, 1.2)
        cameras.append(PinholeCamera(f"cam_{i + 1}", (w, h), Ki, d, R, -R @ centre))
    check_acting_area_visible(cameras)
    return cameras


def acting_area_points() -> np.ndarray:
    """Points on the boundary of the acting cylinder (radius ACTING_RADIUS_M, floor to ACTING_HEIGHT_M)."""
    a = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    ring = np.stack([ACTING_RADIUS_M * np.cos(a), ACTING_RADIUS_M * np.sin(a)], axis=1)
    return np.concatenate([np.c_[ring, np.full(16, z)] for z in (0.0, ACTING_HEIGHT_M)])


def _in_image(cam: PinholeCamera, pts: np.ndarray, margin_px: float) -> np.ndarray:
    """(N,) bool: each point is in front of ``cam`` and projects at least ``margin_px`` inside its image."""
    depth = cam.depth(pts)
    px = cam.project(pts)
    return (
        (depth > 0.1)
        & (px[:, 0] >= margin_px)
        & (px[:, 0] <= cam.width - 1 - margin_px)
        & (px[:, 1] >= margin_px)
        & (px[:, 1] <= cam.height - 1 - margin_px)
    )


def check_acting_area_visible(cameras: list[PinholeCamera], margin_px: float = 2.0) -> None:
    """Raise ConfigError naming each camera that does not see the whole acting area."""
    pts = acting_area_points()
    bad = []
    for cam in cameras:
        inside = _in_image(cam, pts, margin_px)
        if not inside.all():
            bad.append(f"{cam.name} sees {int(inside.sum())}/{len(pts)} boundary points")
    if bad:
        raise ConfigError(
            "impossible camera layout: the subject's acting area (radius "
            f"{ACTING_RADIUS_M} m, 0–{ACTING_HEIGHT_M} m high around the origin) is not fully in view: "
            + "; ".join(bad)
            + ". Move the cameras further away (cameras.distance_m), widen cameras.horizontal_fov_deg, "
            "or lower cameras.height_m."
        )


def person_points(xy) -> np.ndarray:
    """Points on the cylinder of a person standing at floor position ``xy`` (PERSON_RADIUS_M, 0–ACTING_HEIGHT_M)."""
    a = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    ring = np.asarray(xy, dtype=np.float64)[None, :] + PERSON_RADIUS_M * np.stack([np.cos(a), np.sin(a)], axis=1)
    return np.concatenate([np.c_[ring, np.full(12, z)] for z in (0.0, 0.5 * ACTING_HEIGHT_M, ACTING_HEIGHT_M)])


def check_subject_in_view(
    cameras: list[PinholeCamera], start_xy, static_depths: list[np.ndarray] | None = None, margin_px: float = 2.0
) -> None:
    """Raise ConfigError naming each camera that does not see a person standing at ``start_xy`` (x, y) m.

    A camera fails when a point of the person's cylinder (:func:`person_points`) is behind it or outside its
    image, or, given each camera's static scene depth (camera z, m, per pixel), when the scene hides the
    person's centre (a wall or prop between them, or the camera inside one).
    """
    pts = person_points(start_xy)
    xy = np.asarray(start_xy, dtype=np.float64)
    centre = np.array([[xy[0], xy[1], 0.5 * ACTING_HEIGHT_M]])
    bad = []
    for c, cam in enumerate(cameras):
        inside = _in_image(cam, pts, margin_px)
        if not inside.all():
            bad.append(f"{cam.name} sees {int(inside.sum())}/{len(pts)} points of a person there")
            continue
        if static_depths is not None:
            u, v = np.round(cam.project(centre)[0]).astype(int)
            scene = float(static_depths[c][v, u])
            if scene < float(cam.depth(centre)[0]) - PERSON_RADIUS_M:
                bad.append(f"the scene hides the person from {cam.name} ({scene:.2f} m from it)")
    if bad:
        raise ConfigError(
            f"the cameras of the calibration do not all see the subject at its start ({xy[0]:g}, {xy[1]:g}) m: "
            + "; ".join(bad)
            + ". Move the subject (start_xy of the sequence) to where every camera looks, or switch off "
            "[effects] props when a pillar or bench stands in the way."
        )
