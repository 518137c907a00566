"""Camera sensor noise of the simulated images.

Per pixel and channel, I' = clip(I + n, 0, 1) with n ~ N(0, sigma^2 +
shot * I): read noise of standard deviation ``sigma`` plus a mild
signal-dependent (shot) term, after an optional slight Gaussian blur of
the optics (``blur_sigma_px``).  The noise of (frame, camera) is drawn from
``np.random.default_rng([seed, frame, camera_index])`` so any frame can be
regenerated alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from mvpose.config.schema import meta


@dataclass(frozen=True)
class SensorNoiseConfig:
    """Noise on [0, 1] linear intensities; blur in pixels (0 = none)."""

    seed: int = field(default=0, metadata=meta(min=0))
    sigma: float = field(default=2.0 / 255.0, metadata=meta(doc="read noise std", min=0.0, max=0.5))
    shot: float = field(default=3e-4, metadata=meta(doc="variance per unit intensity", min=0.0, max=0.1))
    blur_sigma_px: float = field(default=0.0, metadata=meta(unit="px", min=0.0, max=5.0))


def add_sensor_noise(colour: np.ndarray, config: SensorNoiseConfig, frame: int, camera_index: int) -> np.ndarray:
    """A noisy copy (H, W, 3) float32 in [0, 1] of ``colour`` for (frame, camera_index)."""
    img = np.asarray(colour, dtype=np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"colour must have shape (H, W, 3), got {img.shape}")
    if frame < 0 or camera_index < 0:
        raise ValueError(f"frame and camera_index must be >= 0, got {frame}, {camera_index}")
    if config.blur_sigma_px > 0.0:
        img = cv2.GaussianBlur(img, (0, 0), config.blur_sigma_px, borderType=cv2.BORDER_REFLECT)
    rng = np.random.default_rng([config.seed, int(frame), int(camera_index)])
    n = rng.standard_normal(img.shape, dtype=np.float32)
    std = np.sqrt(np.float32(config.sigma**2) + np.float32(config.shot) * np.clip(img, 0.0, 1.0))
    out = img + n * std
    return np.clip(out, 0.0, 1.0, out=out)


#: Display gamma of the written images (linear intensity -> 8-bit sRGB-like values).
DISPLAY_GAMMA = 2.2
_LUT_LEVELS = 4096
_GAMMA_LUT = np.round(np.linspace(0.0, 1.0, _LUT_LEVELS + 1) ** (1.0 / DISPLAY_GAMMA) * 255.0).astype(np.uint8)


class NoisePool:
    """A few full-size fields of standard normals per camera, read with per-frame random offsets.

    Drawing 3·H·W normals per frame and camera dominates the simulator's frame
    time; reading a pooled field at a fresh random offset gives noise with the
    same per-pixel statistics, independent between neighbouring frames except
    for a rare repeat of a field at another offset.  Deterministic in
    (seed, camera_index, frame).
    """

    def __init__(self, config: SensorNoiseConfig, shape: tuple[int, int], camera_index: int, n_fields: int = 6):
        self.config = config
        self.camera_index = int(camera_index)
        rng = np.random.default_rng([config.seed, 977, self.camera_index])
        self.fields = rng.standard_normal((n_fields, *shape, 3), dtype=np.float32)

    def pick(self, frame: int) -> tuple[np.ndarray, int, int]:
        rng = np.random.default_rng([self.config.seed, int(frame), self.camera_index])
        k = int(rng.integers(len(self.fields)))
        h, w = self.fields.shape[1:3]
        return self.fields[k], int(rng.integers(h)), int(rng.integers(w))


def finish_frame(colour: np.ndarray, gain: np.ndarray, noise: NoisePool | None, frame: int) -> np.ndarray:
    """Lighting gain, sensor noise and display gamma -> uint8 BGR (H, W, 3), in one fused pass.

    The noise model is :func:`add_sensor_noise`'s (variance sigma² + shot·I on
    the lit image), drawn from ``noise`` (None: no noise).
    """
    from mvpose.simulate._frame_kernels import finish_frame_kernel

    img = np.ascontiguousarray(colour, dtype=np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"colour must have shape (H, W, 3), got {img.shape}")
    if noise is not None and (noise.config.sigma > 0.0 or noise.config.shot > 0.0):
        field, dy, dx = noise.pick(frame)
        sigma2, shot = float(noise.config.sigma) ** 2, float(noise.config.shot)
    else:
        field, dy, dx = np.empty((0, 0, 3), np.float32), 0, 0
        sigma2 = shot = 0.0
    out = np.empty(img.shape, np.uint8)
    finish_frame_kernel(img, np.asarray(gain, np.float64), field, dy, dx, sigma2, shot, _GAMMA_LUT, out)
    return out
