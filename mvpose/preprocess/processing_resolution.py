"""The processing resolution of §3.3: images and cameras reduced to a longest side of about ``max_side`` pixels.

Frames are reduced with ``cv2.resize`` (``INTER_AREA``) and the matching camera
is ``PinholeCamera.scaled(factor)``, which follows the same pixel-centre rule,
so a pixel of the reduced image stays addressable in full-resolution pixels
through the factor.  The background models, the plates learned from the clip
and the foreground features all work at this resolution.
"""

from __future__ import annotations

import cv2
import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import ConfigError


def processing_factor(size: tuple[int, int], max_side: int = 640) -> float:
    """Scale factor (<= 1) that brings an image of ``size`` (w, h) to a longest side of about ``max_side`` px."""
    if max_side < 16:
        raise ConfigError(f"segmentation max_side must be >= 16 pixels, got {max_side}")
    return min(1.0, float(max_side) / float(max(size)))


def processing_camera(camera: PinholeCamera, factor: float) -> PinholeCamera:
    """The camera of the image reduced by ``factor`` (the camera itself for factor 1)."""
    return camera if factor == 1.0 else camera.scaled(factor)


def reduce_image(image: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """``image`` resized to ``camera.size`` (INTER_AREA), unchanged when it already has that size."""
    w, h = camera.size
    if image.shape[:2] == (h, w):
        return image
    return cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)


__all__ = ["processing_camera", "processing_factor", "reduce_image"]
