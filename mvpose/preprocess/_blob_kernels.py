"""Numba kernel of the 26-connected components of a voxel occupancy (§3.3's 3D blobs).

One raster scan with union-find over the 13 neighbours already visited, then a second scan that numbers
the components 1, 2, … in the order their first voxel appears (the numbering of ``scipy.ndimage.label``)
and gathers each component's voxel count and bounding box on the way, so no further pass over the
(mostly empty) volume is needed.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _find(parent, a):
    root = a
    while parent[root] != root:
        root = parent[root]
    while parent[a] != root:  # path compression
        nxt = parent[a]
        parent[a] = root
        a = nxt
    return root


@njit(cache=True, nogil=True)
def label_components(occupancy):
    """Components of the non-zero voxels of ``occupancy`` (nx, ny, nz) under 26-connectivity.

    Returns (labels (nx, ny, nz) int32 with 0 for empty voxels, n, counts (n + 1,) int64 voxels per label
    (counts[0] = 0), lo (n + 1, 3) and hi (n + 1, 3) int64: each label's index bounding box, hi exclusive).
    """
    nx, ny, nz = occupancy.shape
    labels = np.zeros((nx, ny, nz), np.int32)
    parent = np.empty(64, np.int32)
    n_prov = 0
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if occupancy[i, j, k] == 0:
                    continue
                best = 0
                # The 13 neighbours that precede (i, j, k) in C order.
                for di in range(-1, 1):
                    ii = i + di
                    if ii < 0:
                        continue
                    for dj in range(-1, 2):
                        if di == 0 and dj > 0:
                            break
                        jj = j + dj
                        if jj < 0 or jj >= ny:
                            continue
                        for dk in range(-1, 2):
                            if di == 0 and dj == 0 and dk >= 0:
                                break
                            kk = k + dk
                            if kk < 0 or kk >= nz:
                                continue
                            other = labels[ii, jj, kk]
                            if other == 0:
                                continue
                            r = _find(parent, other)
                            if best == 0:
                                best = r
                            elif r != best:
                                if r < best:
                                    parent[best] = r
                                    best = r
                                else:
                                    parent[r] = best
                if best == 0:
                    n_prov += 1
                    if n_prov >= parent.shape[0]:
                        grown = np.empty(2 * parent.shape[0], np.int32)
                        grown[: parent.shape[0]] = parent
                        parent = grown
                    parent[n_prov] = n_prov
                    best = n_prov
                labels[i, j, k] = best
    # Final numbers in order of first appearance, with counts and boxes.
    final = np.zeros(n_prov + 1, np.int32)
    counts = np.zeros(n_prov + 1, np.int64)
    lo = np.empty((n_prov + 1, 3), np.int64)
    hi = np.empty((n_prov + 1, 3), np.int64)
    n = 0
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                p = labels[i, j, k]
                if p == 0:
                    continue
                r = _find(parent, p)
                f = final[r]
                if f == 0:
                    n += 1
                    f = n
                    final[r] = f
                    lo[f, 0] = i
                    lo[f, 1] = j
                    lo[f, 2] = k
                    hi[f, 0] = i + 1
                    hi[f, 1] = j + 1
                    hi[f, 2] = k + 1
                labels[i, j, k] = f
                counts[f] += 1
                # i never decreases in the scan: only j, k can extend the box below.
                if j < lo[f, 1]:
                    lo[f, 1] = j
                if k < lo[f, 2]:
                    lo[f, 2] = k
                if i + 1 > hi[f, 0]:
                    hi[f, 0] = i + 1
                if j + 1 > hi[f, 1]:
                    hi[f, 1] = j + 1
                if k + 1 > hi[f, 2]:
                    hi[f, 2] = k + 1
    lo[0] = 0
    hi[0] = 0
    return labels, n, counts[: n + 1].copy(), lo[: n + 1].copy(), hi[: n + 1].copy()
