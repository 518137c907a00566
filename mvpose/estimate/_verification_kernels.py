"""Numba kernels of exemplar-based pose verification (§3.6.1): local chamfer search around projected roots."""

from __future__ import annotations

import numpy as np
from numba import njit

from mvpose.estimate._matching_kernels import inside_padded, sum_checked, sum_eight


@njit(cache=True, nogil=True)
def _location_sum(dt, padded, pad, stride, rows, lin, box, pts, n, a, b, x, y, penalty, bound):
    """Chamfer sum of node n (contour points a … b - 1) anchored at (x, y), in contour order.

    The padded fast path where node n fits the padded buffer (the bound tested every 8 terms), else the
    bounds-checked one; either stops once the sum exceeds ``bound`` (a partial sum above it).
    """
    if inside_padded(x, y, n, pad, box, stride, rows):
        base = (y + pad) * stride + x + pad
        acc = 0.0
        j = a
        while j < b:
            stop = min(b, j + 8)
            for jj in range(j, stop):
                acc += padded[base + lin[jj]]
            if acc > bound:
                break
            j = stop
        return acc
    return sum_checked(dt, pts, a, b, x, y, penalty, bound)


@njit(cache=True, nogil=True)
def best_chamfer_locations(
    dt, mask, padded, pad, stride, lin, box, pts, offsets, node, ax, ay, radius, penalty, order,
    out_chamfer, out_x, out_y,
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
    ``penalty``).  Candidates ``order`` (indices into node/ax/ay) are searched, in
    that order; for each, writes the minimum into ``out_chamfer[k]`` (inf when no
    sample had foreground support) and its anchor into ``out_x[k]``/``out_y[k]``.

    Each candidate's locations are decided in order under the best mean so far,
    as a sequential search would (the same minimum and location, ties to the
    first).  Two reuses make that cheaper: a location already scored for this
    candidate is skipped, and the sum at a location is kept for the next
    candidates of the same exemplar (a full sum, or a partial sum that is a lower
    bound), so ``order`` should hold a node's candidates together.
    """
    h, w = dt.shape
    rows = h + 2 * pad
    # Sampled roots of one candidate often project to the same or neighbouring pixels (all of them in the
    # proposing camera): a location already scored for this candidate is skipped (same minimum).
    seen = np.full((h, w), -1, np.int64)
    # The sum at each in-image location for the node last scored there: complete, or a partial sum above the
    # bound it was computed under (then a lower bound of the full sum).
    c_node = np.full((h, w), -1, np.int64)
    c_sum = np.empty((h, w))
    c_full = np.zeros((h, w), np.bool_)
    side = 2 * radius + 1
    loc_x = np.empty(side * side, np.int64)
    loc_y = np.empty(side * side, np.int64)
    val = np.empty(side * side)
    todo = np.empty(side * side, np.int64)
    tx = np.empty(8, np.int64)
    ty = np.empty(8, np.int64)
    acc8 = np.empty(8)
    for t in range(order.size):
        k = order[t]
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
            # This sample's fresh locations in search order; those whose sum is known (or known to lie above
            # the bound, which only tightens) need no scoring.
            n_loc = 0
            n_todo = 0
            bound = best * n_pts
            for dy in range(-radius, radius + 1):
                for dx in range(-radius, radius + 1):
                    x = x0 + dx
                    y = y0 + dy
                    known = False
                    if 0 <= x < w and 0 <= y < h:
                        if seen[y, x] == t:
                            continue
                        seen[y, x] = t
                        if c_node[y, x] == n and (c_full[y, x] or c_sum[y, x] > bound):
                            val[n_loc] = c_sum[y, x]
                            known = True
                    loc_x[n_loc] = x
                    loc_y[n_loc] = y
                    if not known:
                        todo[n_todo] = n_loc
                        n_todo += 1
                    n_loc += 1
            # Score the rest eight (or one) at a time under the bound of the moment, then decide every location
            # up to the last one scored, in order, under the bound as it tightens: a sum above an older, looser
            # bound is above the current one too, and a sum that completes is the sequential one.
            i_dec = 0
            ti = 0
            while i_dec < n_loc:
                if ti < n_todo:
                    bound = best * n_pts
                    cnt = min(8, n_todo - ti)
                    batch = cnt == 8
                    if batch:
                        for j in range(8):
                            tx[j] = loc_x[todo[ti + j]]
                            ty[j] = loc_y[todo[ti + j]]
                            if not inside_padded(tx[j], ty[j], n, pad, box, stride, rows):
                                batch = False
                    if batch:
                        sum_eight(padded, lin, a, b, tx, ty, 0, pad, stride, bound, acc8)
                    else:
                        cnt = 1
                        acc8[0] = _location_sum(
                            dt, padded, pad, stride, rows, lin, box, pts, n, a, b, loc_x[todo[ti]],
                            loc_y[todo[ti]], penalty, bound,
                        )  # fmt: skip
                    for j in range(cnt):
                        i = todo[ti + j]
                        val[i] = acc8[j]
                        x = loc_x[i]
                        y = loc_y[i]
                        if 0 <= x < w and 0 <= y < h:
                            c_node[y, x] = n
                            c_sum[y, x] = acc8[j]
                            c_full[y, x] = acc8[j] <= bound  # a sum at or below its bound ran to the end
                    last = todo[ti + cnt - 1]
                    ti += cnt
                else:
                    last = n_loc - 1
                while i_dec <= last:
                    acc = val[i_dec]
                    if acc <= best * n_pts:
                        m = acc / n_pts
                        if m < best:
                            best = m
                            bx = loc_x[i_dec]
                            by = loc_y[i_dec]
                    i_dec += 1
        out_chamfer[k] = best
        out_x[k] = bx
        out_y[k] = by
