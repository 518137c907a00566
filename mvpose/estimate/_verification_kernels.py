"""Numba kernels of exemplar-based pose verification (§3.6.1): local chamfer search around projected roots."""

from __future__ import annotations

import numpy as np
from numba import njit

from mvpose.estimate._matching_kernels import inside_padded, sum_checked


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
                acc += padded[np.uint64(base + lin[jj])]
            if acc > bound:
                break
            j = stop
        return acc
    return sum_checked(dt, pts, a, b, x, y, penalty, bound)


@njit(cache=True, nogil=True, inline="always")
def _row_sums(padded, lin, a, b, base, out):
    """Chamfer sums at eight neighbouring anchors of one row (base, base + 1, …, base + 7 of the padded buffer).

    Each sum adds contour points a … b - 1 in order, as a sequential sum does (the same float result); the
    eight reads of one contour point are adjacent, so they share a cache line and vectorise (the matching's
    ``sum_eight`` on the same eight anchors, which cannot know they are adjacent: 1.18 against 0.95 s for
    the search on four captured frames).
    """
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    s4 = 0.0
    s5 = 0.0
    s6 = 0.0
    s7 = 0.0
    for jj in range(a, b):
        # Unsigned: the caller keeps every read inside the buffer, and numba then skips the negative-index
        # wrap-around code that keeps LLVM from vectorising (2x faster alone).
        q = np.uint64(base + lin[jj])
        s0 += padded[q]
        s1 += padded[q + np.uint64(1)]
        s2 += padded[q + np.uint64(2)]
        s3 += padded[q + np.uint64(3)]
        s4 += padded[q + np.uint64(4)]
        s5 += padded[q + np.uint64(5)]
        s6 += padded[q + np.uint64(6)]
        s7 += padded[q + np.uint64(7)]
    out[0] = s0
    out[1] = s1
    out[2] = s2
    out[3] = s3
    out[4] = s4
    out[5] = s5
    out[6] = s6
    out[7] = s7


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
    samples and candidates of the same exemplar (a full sum, or a partial sum
    that is a lower bound; all eight full sums of a row, also those beyond the
    sample's window), so ``order`` should hold a node's candidates together.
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
        px0 = -1
        py0 = -1
        for s in range(ax.shape[1]):
            x0 = int(np.floor(ax[k, s] + 0.5))
            y0 = int(np.floor(ay[k, s] + 0.5))
            # The sample before at the same pixel (in the proposing camera every depth is): all of this one's
            # locations have been seen, so it would skip every one of them.
            if x0 == px0 and y0 == py0:
                continue
            px0 = x0
            py0 = y0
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
            # Score the rest a row at a time (the full sums of up to eight neighbours side by side) or one at a
            # time under the bound of the moment, then decide every location up to the last one scored, in
            # order, under the bound as it tightens: a sum above an older, looser bound is above the current one
            # too, and a sum that completes is the sequential one.
            i_dec = 0
            ti = 0
            while i_dec < n_loc:
                if ti < n_todo:
                    bound = best * n_pts
                    i0 = todo[ti]
                    y_row = loc_y[i0]
                    x_row = loc_x[i0]
                    tj = ti + 1
                    while tj < n_todo and loc_y[todo[tj]] == y_row and loc_x[todo[tj]] < x_row + 8:
                        tj += 1
                    if (
                        tj - ti >= 2
                        and inside_padded(x_row, y_row, n, pad, box, stride, rows)
                        and inside_padded(x_row + 7, y_row, n, pad, box, stride, rows)
                    ):
                        _row_sums(padded, lin, a, b, (y_row + pad) * stride + x_row + pad, acc8)
                        # All eight sums are full ones: all go into the cache, also those beyond this sample's
                        # locations, for the next samples and candidates of this exemplar (their windows
                        # overlap this one).
                        if 0 <= y_row < h:
                            for e in range(8):
                                x = x_row + e
                                if 0 <= x < w:
                                    c_node[y_row, x] = n
                                    c_sum[y_row, x] = acc8[e]
                                    c_full[y_row, x] = True
                    else:
                        tj = ti + 1
                        acc8[0] = _location_sum(
                            dt, padded, pad, stride, rows, lin, box, pts, n, a, b, x_row, y_row, penalty, bound
                        )
                        if 0 <= x_row < w and 0 <= y_row < h:
                            c_node[y_row, x_row] = n
                            c_sum[y_row, x_row] = acc8[0]
                            c_full[y_row, x_row] = acc8[0] <= bound  # at or below its bound it ran to the end
                    for tk in range(ti, tj):
                        i = todo[tk]
                        val[i] = acc8[loc_x[i] - x_row]
                    last = todo[tj - 1]
                    ti = tj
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
