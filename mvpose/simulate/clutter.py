"""Textured clutter over the static scene: fine high-contrast texture everywhere and flat-coloured patches.

Real scenes are busier than the platform's posters and tiles: fine high-contrast texture on every surface
(gravel, carpets, shelves full of things) and many flat-coloured objects.  Fine texture is what lossy video
codes worst, so a frame then differs from a lossless plate at nearly every textured pixel.  The clutter is
a solid texture in world coordinates (cubes of ``cell_m``; :func:`mvpose.simulate._clutter_kernels.clutter_kernel`),
so each camera sees the same surfaces covered the same way; cubes 15 times larger are, one in five, a
flat colour.  Applied once per camera to the static render, before shadows, lighting and noise.
"""

from __future__ import annotations

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.simulate.environment import camera_rays

#: Flat colours (linear RGB) of the patches.
PALETTE = np.array(
    [[0.60, 0.05, 0.04], [0.05, 0.20, 0.55], [0.75, 0.65, 0.05], [0.08, 0.35, 0.10], [0.55, 0.25, 0.05],
     [0.45, 0.10, 0.40], [0.70, 0.70, 0.68], [0.04, 0.04, 0.05], [0.10, 0.45, 0.50], [0.65, 0.35, 0.40]]
)  # fmt: skip


def apply_clutter(
    colour: np.ndarray, depth: np.ndarray, camera: PinholeCamera, strength: float, cell_m: float, seed: int
) -> np.ndarray:
    """``colour`` (H, W, 3) float32 of the static scene seen by ``camera`` (``depth`` its camera z, m), with
    the clutter painted in place; returned for convenience.  ``strength`` in [0, 1] is the fine texture's
    contrast; 0 leaves the image unchanged."""
    from mvpose.simulate._clutter_kernels import clutter_kernel

    w, h = camera.size
    if colour.shape != (h, w, 3) or colour.dtype != np.float32 or depth.shape != (h, w):
        raise ValueError(f"clutter needs a ({h}, {w}, 3) float32 colour image and ({h}, {w}) depth of the camera")
    if strength <= 0.0:
        return colour
    origin, dirs = camera_rays(camera)
    clutter_kernel(
        origin, dirs, np.ascontiguousarray(camera.R[2]), np.ascontiguousarray(depth, np.float32), float(cell_m),
        float(strength), int(seed) % 100_003, np.ascontiguousarray(PALETTE), colour,
    )  # fmt: skip
    return colour
