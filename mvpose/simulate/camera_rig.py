"""Calibrated cameras over the simulated platform (the paper's setting, §4).

Cameras stand around the acting area at head-to-ceiling height and look
down at it, like the paper's three CCD cameras over a train-station
platform.  Poses are drawn from the configuration ranges with the sequence
seed, so a preset always gives the same calibration.
"""

from __future__ import annotations

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import ConfigError
from mvpose.simulate.sim_config import CameraRigConfig

#: Radius (m) of the acting area that every camera must see entirely, feet to head.
ACTING_RADIUS_M = 1.2
ACTING_HEIGHT_M = 2.0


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


def build_camera_rig(config: CameraRigConfig, seed: int) -> list[PinholeCamera]:
    """Cameras ``cam_1 … cam_C`` placed by ``config``; raises ConfigError if one misses the acting area."""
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


def check_acting_area_visible(cameras: list[PinholeCamera], margin_px: float = 2.0) -> None:
    """Raise ConfigError naming each camera that does not see the whole acting area."""
    pts = acting_area_points()
    bad = []
    for cam in cameras:
        depth = cam.depth(pts)
        px = cam.project(pts)
        inside = (
            (depth > 0.1)
            & (px[:, 0] >= margin_px)
            & (px[:, 0] <= cam.width - 1 - margin_px)
            & (px[:, 1] >= margin_px)
            & (px[:, 1] <= cam.height - 1 - margin_px)
        )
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
