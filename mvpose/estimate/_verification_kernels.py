"""Numba kernels of exemplar-based pose verification (§3.6.1): local chamfer search around projected roots."""

from __future__ import annotations

import numpy as np
from numba import njit

from mvpose.estimate._matching_kernels import inside_padded, sum_checked, sum_eight


@njit(cache=True, nogil=True, inline="always")
def _all_padded(loc_x, loc_y, i, count, n, pad, box, stride, rows):
    """True when node n at locations i … i + count - 1 lies inside the padded buffer."""
    for j in range(i, i + count):
        if not inside_padded(loc_x[j], loc_y[j], n, pad, box, stride, rows):
            return False
    return True


@njit(cache=True, nogil=True)
def best_chamfer_locations(
    dt, mask, padded, pad, stride, lin, box, pts, offsets, node, ax, ay, radius, penalty, out_chamfer, out_x, out_y
):  # fmt: skip
    """Best uni-directional chamfer location of each candidate's exemplar in one camera.

    dt (H, W) float32 distance transform (px) and mask (H, W) uint8 of the
    camera's ROI at library scale; pts (M, 2) int32 contour points of all tree
    nodes relative to the exemplar anchor, node ``n``'s being
    ``pts[offsets[n]:offsets[n+1]]``; ``padded``/``pad``/``stride``/``lin``/``box``
    the same DT and points laid out by
    :class:`~mvpose.estimate.padded_contours.PaddedContours` (border = ``penalty``);
    node (K,) the exemplar of each candidate; ax, ay (K, S) float64 anchor
    positions (ROI px) of the S sampled roots.  A sample is searched (anchor ±
    ``radius`` px) only when the mask is foreground at its rounded anchor.  The
    chamfer is the mean DT over the contour points (points outside the ROI count
    ``penalty``).  Writes the minimum (inf when no sample had foreground support)
    and its anchor.
    """
    h, w = dt.shape
    rows = h + 2 * pad
    # Sampled roots of one candidate often project to the same or neighbouring pixels (all of them in the
    # proposing camera): a location already scored for this candidate is skipped (same minimum).
    seen = np.full((h, w), -1, np.int64)
    side = 2 * radius + 1
    loc_x = np.empty(side * side, np.int64)
    loc_y = np.empty(side * side, np.int64)
    acc8 = np.empty(8)
    for k in range(node.size):
        n = node[k]
        a = offsets[n]
        b = offsets[n + 1]
        n_pts = max(b - a, 1)
        best = np.inf
        bx = -1
        by = -1
        for s in range(ax.shape[1]):
            x0 = int(np.floor(ax[k, s] + 0.5))
            y0 = int(np.floor(ay[k, s] + 0.5))
            if x0 < 0 or x0 >= w or y0 < 0 or y0 >= h or mask[y0, x0] == 0:
                continue
            # This sample's fresh locations, in the order they are scored.
            n_loc = 0
            for dy in range(-radius, radius + 1):
                for dx in range(-radius, radius + 1):
                    x = x0 + dx
                    y = y0 + dy
                    if 0 <= x < w and 0 <= y < h:
                        if seen[y, x] == k:
                            continue
                        seen[y, x] = k
                    loc_x[n_loc] = x
                    loc_y[n_loc] = y
                    n_loc += 1
            i = 0
            while i < n_loc:
                if i + 8 <= n_loc and _all_padded(loc_x, loc_y, i, 8, n, pad, box, stride, rows):
                    # Eight locations side by side under the bound of the best so far; each sum adds its
                    # terms in order, so one that completes is the sequential one.  Kept in order below
                    # under the bound as it tightens (a sum past an older, looser bound is past it too).
                    sum_eight(padded, lin, a, b, loc_x, loc_y, i, pad, stride, best * n_pts, acc8)
                    for j in range(8):
                        bound = best * n_pts
                        if acc8[j] > bound:
                            continue
                        m = acc8[j] / n_pts
                        if m < best:
                            best = m
                            bx = loc_x[i + j]
                            by = loc_y[i + j]
                    i += 8
                    continue
                x = loc_x[i]
                y = loc_y[i]
                i += 1
                # Terms are >= 0: stop once the sum cannot beat the best location (same minimum).
                bound = best * n_pts
                acc = 0.0
                # The padded fast path.  The bound is tested after every 8 terms: a sum that completes
                # is the same, one that stops is discarded.
                if inside_padded(x, y, n, pad, box, stride, rows):
                    base = (y + pad) * stride + x + pad
                    j = a
                    while j < b:
                        stop = min(b, j + 8)
                        for jj in range(j, stop):
                            acc += padded[base + lin[jj]]
                        if acc > bound:
                            break
                        j = stop
                else:
                    acc = sum_checked(dt, pts, a, b, x, y, penalty, bound)
                if acc > bound:
                    continue
                m = acc / n_pts
                if m < best:
                    best = m
                    bx = x
                    by = y
        out_chamfer[k] = best
        out_x[k] = bx
        out_y[k] = by
