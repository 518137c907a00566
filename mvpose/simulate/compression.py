"""Lossy video: frames quantised in 8 x 8 DCT blocks (JPEG) before the video encoder.

Real footage is compressed (MPEG-4 Part 2, H.264) while empty-scene plates are often saved lossless, so on
textured surfaces every frame differs a little from its plate, and differently from frame to frame.  The
simulator's encoder (OpenCV's ``mp4v``) runs at a high bit rate; passing each frame through JPEG at a
chosen quality first gives the block quantisation of a low bit rate, deterministically.
"""

from __future__ import annotations

import cv2
import numpy as np


def compress_frame(image: np.ndarray, quality: int) -> np.ndarray:
    """``image`` (H, W, 3) uint8 BGR after a JPEG round trip at ``quality`` (1-100); 0 returns it unchanged."""
    if quality <= 0:
        return image
    if not 1 <= quality <= 100:
        raise ValueError(f"JPEG quality must be 1-100 (0: off), got {quality}")
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV always has JPEG
        raise RuntimeError("OpenCV could not encode a JPEG")
    return np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR))
