"""Numba kernel of the soft cast shadows of people on the floor (see
:mod:`mvpose.simulate.shadows`).  No kernel compiles at import time."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, nogil=True)
def splat_shadows_kernel(floor_xy, rects, blob_start, blobs, strength, colour):
    """Darken floor pixels of ``colour`` (H, W, 3) under soft Gaussian blobs, in place.

    ``floor_xy`` (H, W, 2) is the floor point (x, y) seen by each pixel (NaN
    off the floor); ``blobs`` (B, 4) = (x, y, sigma, weight) on the floor,
    person p owning ``blobs[blob_start[p]:blob_start[p+1]]`` and pixel rows
    ``rects[p, 0]:rects[p, 1]``, columns ``rects[p, 2]:rects[p, 3]``.  A
    person's occupancy is o = 1 - prod_k (1 - w_k exp(-|q - b_k|^2 / (2 s_k^2)))
    and the colour is multiplied by 1 - strength * o (per person, so
    overlapping shadows darken further).
    """
    for p in range(rects.shape[0]):
        for i in range(rects[p, 0], rects[p, 1]):
            for j in range(rects[p, 2], rects[p, 3]):
                qx = floor_xy[i, j, 0]
                if math.isnan(qx):
                    continue
                qy = floor_xy[i, j, 1]
                keep = 1.0
                for k in range(blob_start[p], blob_start[p + 1]):
                    ddx = qx - blobs[k, 0]
                    ddy = qy - blobs[k, 1]
                    s = blobs[k, 2]
                    r2 = (ddx * ddx + ddy * ddy) / (s * s)
                    if r2 < 18.0:
                        keep *= 1.0 - blobs[k, 3] * math.exp(-0.5 * r2)
                if keep < 1.0:
                    f = 1.0 - strength * (1.0 - keep)
                    colour[i, j, 0] *= f
                    colour[i, j, 1] *= f
                    colour[i, j, 2] *= f
