"""Numba kernels of volume carving (Laurentini 1994) and voxel re-projection (§3.3).

Masks of all cameras are passed as one flat ``uint8`` array (camera images
concatenated row-major); a look-up table ``(C, N) int64`` holds, per camera
and voxel, the flat index of the pixel the voxel centre projects to, or -1
when it does not land in that camera's image.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def pixel_lookup(uv, in_front, width, height, offset, out):
    """Fill ``out`` (N,) with ``offset + row * width + col`` of the pixel containing ``uv[i]``, else -1.

    ``uv`` (N, 2) pixel coordinates (centre of the top-left pixel at (0, 0));
    ``in_front`` (N,) uint8, 0 for points behind the camera.
    """
    for i in range(uv.shape[0]):
        u = uv[i, 0]
        v = uv[i, 1]
        if in_front[i] == 0 or not (u >= -0.5 and u < width - 0.5 and v >= -0.5 and v < height - 0.5):
            out[i] = -1
            continue
        col = int(np.floor(u + 0.5))
        row = int(np.floor(v + 0.5))
        out[i] = offset + row * width + col


#: Mask value of a *disputed* pixel: foreground by one cue, background by another (see :func:`carve`).
DISPUTED = 128


@njit(cache=True, nogil=True)
def carve(lookup, active, masks, usable, min_hits, max_misses, occupancy):
    """Set ``occupancy[v] = 1`` for active voxels that are foreground in enough cameras.

    A voxel seen by ``s`` usable cameras (its look-up is not -1 and ``usable[c]``)
    with ``h`` foreground hits is occupied when ``h >= min_hits`` and
    ``s - h <= max_misses``, and fewer than half of those ``s`` cameras see it
    in a pixel of value :data:`DISPUTED` (such a pixel is a hit, a doubtful one:
    one camera's doubt does not carve a voxel that the others confirm, a
    majority's does).  ``active`` (M,) lists the voxels to test; the others are
    left untouched.
    """
    n_cams = lookup.shape[0]
    for k in range(active.shape[0]):
        v = active[k]
        misses = 0
        hits = 0
        disputed = 0
        for c in range(n_cams):
            idx = lookup[c, v]
            if idx < 0 or usable[c] == 0:
                continue
            m = masks[idx]
            if m != 0:
                hits += 1
                if m == DISPUTED:
                    disputed += 1
            else:
                misses += 1
                if misses > max_misses:
                    break
        ok = misses <= max_misses and hits >= min_hits and 2 * disputed < hits + misses
        occupancy[v] = 1 if ok else 0


@njit(cache=True, nogil=True)
def splat_discs(uv, radius, x0, y0, mask):
    """Draw a filled disc of ``radius[i]`` px at ``uv[i]`` into ``mask`` (value 255).

    ``mask`` covers pixels ``x0 .. x0 + W - 1`` and ``y0 .. y0 + H - 1`` of the
    image; pixels whose centre lies within the radius are set.
    """
    h = mask.shape[0]
    w = mask.shape[1]
    for i in range(uv.shape[0]):
        r = radius[i]
        if not r > 0.0:
            continue
        u = uv[i, 0] - x0
        v = uv[i, 1] - y0
        r2 = r * r
        c0 = max(0, int(np.ceil(u - r)))
        c1 = min(w - 1, int(np.floor(u + r)))
        r0 = max(0, int(np.ceil(v - r)))
        r1 = min(h - 1, int(np.floor(v + r)))
        for row in range(r0, r1 + 1):
            dv = row - v
            for col in range(c0, c1 + 1):
                du = col - u
                if du * du + dv * dv <= r2:
                    mask[row, col] = 255


@njit(cache=True, nogil=True)
def disc_reach_image(uv, radius, margin, reach):
    """Per pixel the widest disc centred there: ``reach`` (H, W) int64 (0 = none) gets, at the pixel nearest
    to each ``uv[i]`` (clipped into the image), the largest ``ceil(radius[i]) + margin`` of the points there.

    Points farther outside the image than their ``radius + margin`` are skipped (their discs miss it).
    """
    h = reach.shape[0]
    w = reach.shape[1]
    for i in range(uv.shape[0]):
        r = radius[i] + margin
        u = uv[i, 0]
        v = uv[i, 1]
        if not (u > -r and u < w + r and v > -r and v < h + r):
            continue
        col = min(max(int(np.floor(u + 0.5)), 0), w - 1)
        row = min(max(int(np.floor(v + 0.5)), 0), h - 1)
        k = int(np.ceil(radius[i])) + margin
        if k > reach[row, col]:
            reach[row, col] = k


@njit(cache=True, nogil=True)
def occupied_bounds(occupancy, out):
    """Write the inclusive index bounds (i0, i1, j0, j1, k0, k1) of the nonzero voxels of ``occupancy``
    (nx, ny, nz) into ``out`` (6,) int64; returns False (``out`` untouched) when every voxel is zero."""
    nx, ny, nz = occupancy.shape
    i0, j0, k0 = nx, ny, nz
    i1 = j1 = k1 = -1
    for i in range(nx):
        for j in range(ny):
            row = occupancy[i, j]
            first = -1
            last = -1
            for k in range(nz):
                if row[k] != 0:
                    if first < 0:
                        first = k
                    last = k
            if first >= 0:
                i0 = min(i0, i)
                i1 = max(i1, i)
                j0 = min(j0, j)
                j1 = max(j1, j)
                k0 = min(k0, first)
                k1 = max(k1, last)
    if i1 < 0:
        return False
    out[0] = i0
    out[1] = i1
    out[2] = j0
    out[3] = j1
    out[4] = k0
    out[5] = k1
    return True


@njit(cache=True, nogil=True)
def dilate_6(volume, iterations):
    """``volume`` (nx, ny, nz) uint8 dilated in place ``iterations`` times by the 6-connected cross (a voxel
    becomes 1 when it or a face neighbour is nonzero; outside the array counts as 0), as
    ``scipy.ndimage.binary_dilation(volume, iterations=iterations)`` with its default structure."""
    nx, ny, nz = volume.shape
    src = np.empty((nx, ny, nz), np.uint8)
    for _ in range(iterations):
        for i in range(nx):
            for j in range(ny):
                for k in range(nz):
                    src[i, j, k] = 1 if volume[i, j, k] != 0 else 0
        for i in range(nx):
            for j in range(ny):
                for k in range(nz):
                    v = src[i, j, k]
                    if v == 0:
                        if k > 0 and src[i, j, k - 1] != 0:
                            v = 1
                        elif k + 1 < nz and src[i, j, k + 1] != 0:
                            v = 1
                        elif j > 0 and src[i, j - 1, k] != 0:
                            v = 1
                        elif j + 1 < ny and src[i, j + 1, k] != 0:
                            v = 1
                        elif i > 0 and src[i - 1, j, k] != 0:
                            v = 1
                        elif i + 1 < nx and src[i + 1, j, k] != 0:
                            v = 1
                    volume[i, j, k] = v
