"""Numba kernels of 3D candidate pose selection (§3.5): image→exemplar chamfer, and eq. 7 non-maximum suppression."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _lower_bound(a, lo, hi, x):
    """First index in [lo, hi) with a[i] >= x (a sorted ascending there), hi if none."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True, inline="always")
def _run_holds_all(order, slot, xs, ys, ax, ay, i, w, h, x_lo, x_hi, y_lo, y_hi):
    """True when matches order[i … i + 7] share one leaf slot and each window holds the whole edge box."""
    sl = slot[order[i]]
    for j in range(i, i + 8):
        k = order[j]
        ox = xs[k] - ax
        oy = ys[k] - ay
        if slot[k] != sl or not (ox <= x_lo and x_hi < ox + w and oy <= y_lo and y_hi < oy + h):
            return False
    return True


@njit(cache=True, nogil=True)
def image_to_exemplar_chamfer(edge_x, row_start, dts, dt_scale, slot, xs, ys, ax, ay, penalty, order, out):
    """out[k] = mean over image edge points inside exemplar k's window of its DT (px).

    The image edge pixels are given by rows (CSR): row y holds the columns
    ``edge_x[row_start[y]:row_start[y + 1]]``, ascending (``np.nonzero`` order);
    dts (U, h, w) uint8/float32 exemplar distance transforms in units of
    ``dt_scale`` px; slot (K,) the DT of match k; (xs[k], ys[k]) the image
    position of exemplar pixel (ax, ay).  Matches whose window holds no edge
    point get ``penalty``.  ``order`` (K,) is the visiting order (matches of one
    DT together keep that DT in cache; any permutation gives the same ``out``).

    A window that holds every edge point (the usual case: the window is the
    person's size, the edges are the person's) sums them through precomputed
    linear offsets; otherwise only the window's rows are visited and, in each,
    the run of columns found by binary search.  Either way the points are summed
    in row-major order, as a scan over all edge points would, so the sums are the same.
    """
    h, w = dts.shape[1], dts.shape[2]
    n_rows = row_start.size - 1
    n_e = edge_x.size
    lin = np.empty(n_e, dtype=np.int64)  # y * w + x of every edge point
    x_lo = 1 << 40
    x_hi = -(1 << 40)
    y_lo = n_rows
    y_hi = -1
    for y in range(n_rows):
        for e in range(row_start[y], row_start[y + 1]):
            lin[e] = y * w + edge_x[e]
            x_lo = min(x_lo, edge_x[e])
            x_hi = max(x_hi, edge_x[e])
            y_lo = min(y_lo, y)
            y_hi = max(y_hi, y)
    i = 0
    n_order = order.size
    while i < n_order:
        k = order[i]
        # Eight matches of one leaf whose windows hold every edge point: their sums side by side (each one
        # still adds its terms in edge order, the same float result; one chain's latency is hidden).
        if n_e > 0 and i + 7 < n_order and _run_holds_all(order, slot, xs, ys, ax, ay, i, w, h, x_lo, x_hi, y_lo, y_hi):
            flat = dts[slot[k]].ravel()
            b0 = (ys[order[i]] - ay) * w + xs[order[i]] - ax
            b1 = (ys[order[i + 1]] - ay) * w + xs[order[i + 1]] - ax
            b2 = (ys[order[i + 2]] - ay) * w + xs[order[i + 2]] - ax
            b3 = (ys[order[i + 3]] - ay) * w + xs[order[i + 3]] - ax
            b4 = (ys[order[i + 4]] - ay) * w + xs[order[i + 4]] - ax
            b5 = (ys[order[i + 5]] - ay) * w + xs[order[i + 5]] - ax
            b6 = (ys[order[i + 6]] - ay) * w + xs[order[i + 6]] - ax
            b7 = (ys[order[i + 7]] - ay) * w + xs[order[i + 7]] - ax
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            s4 = 0.0
            s5 = 0.0
            s6 = 0.0
            s7 = 0.0
            for e in range(n_e):
                q = lin[e]
                s0 += flat[q - b0] * dt_scale
                s1 += flat[q - b1] * dt_scale
                s2 += flat[q - b2] * dt_scale
                s3 += flat[q - b3] * dt_scale
                s4 += flat[q - b4] * dt_scale
                s5 += flat[q - b5] * dt_scale
                s6 += flat[q - b6] * dt_scale
                s7 += flat[q - b7] * dt_scale
            out[order[i]] = s0 / n_e
            out[order[i + 1]] = s1 / n_e
            out[order[i + 2]] = s2 / n_e
            out[order[i + 3]] = s3 / n_e
            out[order[i + 4]] = s4 / n_e
            out[order[i + 5]] = s5 / n_e
            out[order[i + 6]] = s6 / n_e
            out[order[i + 7]] = s7 / n_e
            i += 8
            continue
        i += 1
        s = 0.0
        n = 0
        dt = dts[slot[k]]
        ox = xs[k] - ax
        oy = ys[k] - ay
        if n_e > 0 and ox <= x_lo and x_hi < ox + w and oy <= y_lo and y_hi < oy + h:
            flat = dt.ravel()
            base = oy * w + ox
            for e in range(n_e):
                s += flat[lin[e] - base] * dt_scale
            n = n_e
        else:
            for y in range(max(oy, 0), min(oy + h, n_rows)):
                lo = row_start[y]
                hi = row_start[y + 1]
                if lo == hi:
                    continue
                a = _lower_bound(edge_x, lo, hi, ox)
                b = _lower_bound(edge_x, a, hi, ox + w)
                v = y - oy
                for e in range(a, b):
                    s += dt[v, edge_x[e] - ox] * dt_scale
                n += b - a
        out[k] = s / n if n > 0 else penalty


#: Largest number of bins per axis of the eq. 7 NMS grid (the bins grow beyond the threshold to keep to it).
NMS_MAX_BINS_PER_AXIS = 250


@njit(cache=True, nogil=True)
def nms_pose_distance(keypoints, threshold_m, max_keep, bin_weights, keep_out):
    """Greedy non-maximum suppression with the pose distance of eq. 7.

    keypoints (N, K, 3) in rank order (best first, metres); a candidate is kept
    when its mean keypoint distance d to every kept pose is >= threshold_m.
    Any weights w (K,) in [-1, 1] give a lower bound of d: with
    t = (1/K) Σ_j w_j k_j, |t1 - t2| <= (1/K) Σ_j |k1j - k2j| = d.  Kept poses are
    binned by t for ``bin_weights`` in a dense grid of cells at least
    ``threshold_m`` wide, so only kept poses in the 27 neighbouring cells can
    be closer than the threshold (cells are widened when the candidates spread
    over more than :data:`NMS_MAX_BINS_PER_AXIS` thresholds; the argument
    still holds); within them, the mean keypoint (w = 1) rules out most pairs
    before eq. 7 itself is evaluated.  A pair is ruled out only when its bound
    exceeds the threshold by a relative 1e-9, beyond any rounding, so the kept
    set is that of comparing every pair.  Returns the number kept;
    keep_out[:n] holds their indices.
    """
    n = keypoints.shape[0]
    nk = keypoints.shape[1]
    if n == 0:
        return 0
    g = np.empty((n, 3))  # the grid's feature
    s = np.empty((n, 3))  # the mean keypoint
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for i in range(n):
        for a in range(3):
            acc = 0.0
            acc_w = 0.0
            for j in range(nk):
                acc += keypoints[i, j, a]
                acc_w += bin_weights[j] * keypoints[i, j, a]
            s[i, a] = acc / nk
            g[i, a] = acc_w / nk
            lo[a] = min(lo[a], g[i, a])
            hi[a] = max(hi[a], g[i, a])
    extent = max(hi[0] - lo[0], max(hi[1] - lo[1], hi[2] - lo[2]))
    cell = max(threshold_m, 1e-9, extent / NMS_MAX_BINS_PER_AXIS)
    # One cell of margin on each side, so the 27 neighbours of every candidate are inside the array.
    dims = np.empty(3, np.int64)
    for a in range(3):
        dims[a] = int(np.floor((hi[a] - lo[a]) / cell)) + 3
    heads = np.full((dims[0], dims[1], dims[2]), -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    far2 = threshold_m * threshold_m * (1.0 + 1e-9)
    kept = 0
    for i in range(n):
        if kept >= max_keep:
            break
        c0 = int(np.floor((g[i, 0] - lo[0]) / cell)) + 1
        c1 = int(np.floor((g[i, 1] - lo[1]) / cell)) + 1
        c2 = int(np.floor((g[i, 2] - lo[2]) / cell)) + 1
        ok = True
        if threshold_m > 0.0:
            for e0 in range(c0 - 1, c0 + 2):
                for e1 in range(c1 - 1, c1 + 2):
                    for e2 in range(c2 - 1, c2 + 2):
                        m = heads[e0, e1, e2]
                        while m >= 0 and ok:
                            dx = s[i, 0] - s[m, 0]
                            dy = s[i, 1] - s[m, 1]
                            dz = s[i, 2] - s[m, 2]
                            if dx * dx + dy * dy + dz * dz < far2 and _mean_distance(keypoints, i, m) < threshold_m:
                                ok = False
                            m = nxt[m]
                        if not ok:
                            break
                    if not ok:
                        break
                if not ok:
                    break
        if ok:
            nxt[i] = heads[c0, c1, c2]
            heads[c0, c1, c2] = i
            keep_out[kept] = i
            kept += 1
    return kept


@njit(cache=True, nogil=True, inline="always")
def _mean_distance(keypoints, i, m):
    """Mean distance (m) between the keypoints of candidates i and m (eq. 7)."""
    nk = keypoints.shape[1]
    dist = 0.0
    for j in range(nk):
        dx = keypoints[i, j, 0] - keypoints[m, j, 0]
        dy = keypoints[i, j, 1] - keypoints[m, j, 1]
        dz = keypoints[i, j, 2] - keypoints[m, j, 2]
        dist += np.sqrt(dx * dx + dy * dy + dz * dz)
    return dist / nk


@njit(cache=True, nogil=True)
def first_unseen(keys, seen, out):
    """Indices (ascending) of the first occurrence of each key of ``keys`` (K,) int64 not yet marked in
    ``seen`` (bool, indexed by key); marks them.  Writes ``out[:n]``, returns n.  One pass instead of a sort
    (``np.unique(..., return_index=True)``) and a set test against the keys of earlier calls."""
    n = 0
    for i in range(keys.shape[0]):
        k = keys[i]
        if not seen[k]:
            seen[k] = True
            out[n] = i
            n += 1
    return n
