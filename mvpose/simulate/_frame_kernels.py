"""Numba kernel that finishes a rendered frame: lighting gain, sensor noise, display gamma, uint8 BGR."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def finish_frame_kernel(colour, gain, noise, dy, dx, sigma2, shot, lut, out_bgr):
    """out_bgr[i, j, 2 - k] = lut[q(clip(colour * gain + n * sqrt(sigma2 + shot * lit)))].

    ``colour`` (H, W, 3) float32 linear RGB, ``gain`` (3,), ``noise`` (Hn, Wn, 3)
    float32 standard normals read at ((i + dy) % Hn, (j + dx) % Wn) (an empty
    array for no noise), ``lut`` (L,) uint8 mapping linear intensity quantised
    to L levels to display values.
    """
    h, w = colour.shape[0], colour.shape[1]
    levels = lut.shape[0] - 1
    hn, wn = noise.shape[0], noise.shape[1]
    use_noise = hn > 0
    for i in range(h):
        ni = (i + dy) % hn if use_noise else 0
        for j in range(w):
            nj = (j + dx) % wn if use_noise else 0
            for k in range(3):
                v = colour[i, j, k] * gain[k]
                if v > 1.0:
                    v = 1.0
                if use_noise:
                    v += noise[ni, nj, k] * np.sqrt(sigma2 + shot * max(v, 0.0))
                if v < 0.0:
                    v = 0.0
                elif v > 1.0:
                    v = 1.0
                out_bgr[i, j, 2 - k] = lut[int(v * levels + 0.5)]
