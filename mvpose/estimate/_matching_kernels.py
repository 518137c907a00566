"""Numba kernels of the hierarchical exemplar matching (see :mod:`mvpose.estimate.hierarchical_matching`).

All kernels run over flat candidate lists: candidate k is exemplar-tree node
``nodes[k]`` with its anchor pixel at (xs[k], ys[k]) of the distance
transform.  Contour offsets (dx, dy) are int32 pixels relative to the
anchor.  No kernel compiles at import.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def sum_checked(dt, points, a, b, x0, y0, penalty, bound):
    """Sum of dt under contour points a..b-1 anchored at (x0, y0), off-image points adding ``penalty``.

    The bounds-checked path of the padded kernels; stops as soon as the sum exceeds ``bound``
    (terms are >= 0; inf for the full sum).
    """
    h, w = dt.shape
    s = 0.0
    for p in range(a, b):
        x = x0 + points[p, 0]
        y = y0 + points[p, 1]
        if 0 <= x < w and 0 <= y < h:
            s += dt[y, x]
        else:
            s += penalty
        if s > bound:
            break
    return s


@njit(cache=True, nogil=True)
def pad_distance_transform(dt, pad, stride, penalty, out):
    """Copy ``dt`` (H, W) into the flat buffer ``out`` ((H + 2 pad) * stride) at (pad, pad); ``penalty`` elsewhere."""
    h, w = dt.shape
    out[:] = penalty
    for y in range(h):
        row = (y + pad) * stride + pad
        for x in range(w):
            out[row + x] = dt[y, x]


@njit(cache=True, nogil=True, inline="always")
def inside_padded(x0, y0, n, pad, box, stride, rows):
    """True when node n anchored at (x0, y0) lies inside the padded buffer (no bounds test needed)."""
    return (
        x0 + pad + box[n, 0] >= 0
        and x0 + pad + box[n, 1] < stride
        and y0 + pad + box[n, 2] >= 0
        and y0 + pad + box[n, 3] < rows
    )


@njit(cache=True, nogil=True, inline="always")
def sum_eight(padded, lin, a, b, loc_x, loc_y, i, pad, stride, bound, out):
    """Chamfer sums over a padded DT (contour points a … b - 1, in order) at anchors i … i + 7, side by side.

    Each sum adds its terms in contour order, so a sum that completes is the sequential one; eight
    independent additions hide the latency of one chain.  Stops, checked every 8 terms, once all eight
    exceed ``bound`` (inf: never); out[j] is the sum or a partial sum above ``bound``.
    """
    b0 = (loc_y[i] + pad) * stride + loc_x[i] + pad
    b1 = (loc_y[i + 1] + pad) * stride + loc_x[i + 1] + pad
    b2 = (loc_y[i + 2] + pad) * stride + loc_x[i + 2] + pad
    b3 = (loc_y[i + 3] + pad) * stride + loc_x[i + 3] + pad
    b4 = (loc_y[i + 4] + pad) * stride + loc_x[i + 4] + pad
    b5 = (loc_y[i + 5] + pad) * stride + loc_x[i + 5] + pad
    b6 = (loc_y[i + 6] + pad) * stride + loc_x[i + 6] + pad
    b7 = (loc_y[i + 7] + pad) * stride + loc_x[i + 7] + pad
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    s4 = 0.0
    s5 = 0.0
    s6 = 0.0
    s7 = 0.0
    bounded = bound < np.inf
    j = a
    while j < b:
        stop = min(b, j + 8)
        for jj in range(j, stop):
            # Unsigned indices (the callers keep every read inside the buffer): numba then leaves out the
            # negative-index wrap-around of each read.
            q = lin[jj]
            s0 += padded[np.uint64(b0 + q)]
            s1 += padded[np.uint64(b1 + q)]
            s2 += padded[np.uint64(b2 + q)]
            s3 += padded[np.uint64(b3 + q)]
            s4 += padded[np.uint64(b4 + q)]
            s5 += padded[np.uint64(b5 + q)]
            s6 += padded[np.uint64(b6 + q)]
            s7 += padded[np.uint64(b7 + q)]
        j = stop
        if bounded and min(min(min(s0, s1), min(s2, s3)), min(min(s4, s5), min(s6, s7))) > bound:
            break
    out[0] = s0
    out[1] = s1
    out[2] = s2
    out[3] = s3
    out[4] = s4
    out[5] = s5
    out[6] = s6
    out[7] = s7


@njit(cache=True, nogil=True, inline="always")
def _run_inside(nodes, xs, ys, k, count, n, pad, box, stride, rows):
    """True when candidates k … k + count - 1 are all node n and inside the padded buffer."""
    for i in range(count):
        if nodes[k + i] != n or not inside_padded(xs[k + i], ys[k + i], n, pad, box, stride, rows):
            return False
    return True


@njit(cache=True, nogil=True)
def chamfer_candidates_padded(dt, padded, pad, stride, lin, box, offsets, points, nodes, xs, ys, penalty, out):
    """out[k] = mean over node k's contour offsets of dt[ys[k] + dy, xs[k] + dx] (px), via a padded DT.

    A point off the image adds ``penalty``; a node without contour points gets ``penalty``.  The DT is
    read from the buffer of :func:`pad_distance_transform`.

    ``lin`` (M,) holds each contour offset as dy * stride + dx and ``box`` (n_nodes, 4) each node's
    (min dx, max dx, min dy, max dy).  A candidate whose exemplar lies inside the buffer sums
    ``padded[base + lin[p]]`` (the border holds ``penalty``, so the sums are identical); one that
    reaches past it takes the bounds-checked :func:`sum_checked`.

    Runs of eight candidates of one node are summed side by side (:func:`sum_eight`): each sum still
    adds its points in contour order (the same float result), but independent additions hide the
    latency of one chain and the DT reads overlap (the candidates come grouped by node from the traversal).
    """
    rows = dt.shape[0] + 2 * pad
    n_cand = nodes.size
    acc8 = np.empty(8)
    k = 0
    while k < n_cand:
        n = nodes[k]
        a = offsets[n]
        b = offsets[n + 1]
        if b <= a:
            out[k] = penalty
            k += 1
            continue
        if k + 7 < n_cand and nodes[k + 7] == n and _run_inside(nodes, xs, ys, k, 8, n, pad, box, stride, rows):
            sum_eight(padded, lin, a, b, xs, ys, k, pad, stride, np.inf, acc8)
            for j in range(8):
                out[k + j] = acc8[j] / (b - a)
            k += 8
            continue
        x0 = xs[k]
        y0 = ys[k]
        s = 0.0
        if inside_padded(x0, y0, n, pad, box, stride, rows):
            base = (y0 + pad) * stride + x0 + pad
            for p in range(a, b):
                s += padded[np.uint64(base + lin[p])]
        else:
            s = sum_checked(dt, points, a, b, x0, y0, penalty, np.inf)
        out[k] = s / (b - a)
        k += 1


@njit(cache=True, nogil=True)
def count_children(parents, n_children, n_shifts):
    """Number of (child, location) candidates of the parent nodes."""
    total = 0
    for k in range(parents.size):
        total += n_children[parents[k]] * n_shifts
    return total


@njit(cache=True, nogil=True)
def expand_children(parents, px, py, first_child, n_children, shift, out_node, out_x, out_y, out_parent):
    """Children of each parent candidate at the parent location plus every (sx, sy) of ``shift``.

    Writes child node, x, y and the index of the parent candidate; the
    outputs hold :func:`count_children` entries.
    """
    m = 0
    ns = shift.size
    for k in range(parents.size):
        n = parents[k]
        c0 = first_child[n]
        for c in range(c0, c0 + n_children[n]):
            for i in range(ns):
                for j in range(ns):
                    out_node[m] = c
                    out_x[m] = px[k] + shift[j]
                    out_y[m] = py[k] + shift[i]
                    out_parent[m] = k
                    m += 1


@njit(cache=True, nogil=True)
def expand_unique_children(
    nodes, order, group_start, px, py, score, first_child, n_children, shift, x0, y0, wx, wy,
    out_node, out_x, out_y, out_parent,
):  # fmt: skip
    """Children of the parent candidates on the shifted grid, each (child, x, y) once, ordered by (child, y, x).

    Parent candidate k is tree node ``nodes[k]`` at (px[k], py[k]) with ``score[k]``.  Parents are
    visited by ``order`` (grouped by node, groups in ascending node order and with ascending first
    children), group g being ``order[group_start[g]:group_start[g+1]]``.  All children of a parent
    node see the same parent locations, so the locations are deduplicated once per group, keeping the
    best-scoring parent (the lowest parent index on ties), then written for every child.  Gives exactly
    the candidates, order and parents of expanding all children and dropping repeated (child, x, y) in
    favour of the best parent.  (x0, y0, wx, wy) bound every shifted location.  Returns the count.
    """
    ns = shift.size
    stamp = np.full(wy * wx, -1, np.int64)
    best = np.empty(wy * wx, np.int64)
    m = 0
    n_groups = group_start.size - 1
    for g in range(n_groups):
        a = group_start[g]
        b = group_start[g + 1]
        keys = np.empty((b - a) * ns * ns, np.int64)
        nk = 0
        for q in range(a, b):
            k = order[q]
            for i in range(ns):
                for j in range(ns):
                    cell = (py[k] + shift[i] - y0) * wx + (px[k] + shift[j] - x0)
                    if stamp[cell] != g:
                        stamp[cell] = g
                        best[cell] = k
                        keys[nk] = cell
                        nk += 1
                    else:
                        o = best[cell]
                        if score[k] > score[o] or (score[k] == score[o] and k < o):
                            best[cell] = k
        cells = np.sort(keys[:nk])
        n = nodes[order[a]]
        c0 = first_child[n]
        for c in range(c0, c0 + n_children[n]):
            for t in range(nk):
                cell = cells[t]
                out_node[m] = c
                out_x[m] = x0 + cell % wx
                out_y[m] = y0 + cell // wx
                out_parent[m] = best[cell]
                m += 1
    return m


@njit(cache=True, nogil=True)
def _bin(o, width, n_bins):
    b = int(o / width) if o > 0.0 else 0
    return min(b, n_bins - 1)


@njit(cache=True, nogil=True)
def posterior_level1(obs, prior, pos, neg, width, out):
    """Eq. 5 at level 1: 1 / (1 + p(s-)/p(s+) p(O|s-)/p(O|s+)), densities ``pos``/``neg`` binned by ``width``."""
    ratio = (1.0 - prior) / prior
    nb = pos.size
    for k in range(obs.size):
        b = _bin(obs[k], width, nb)
        out[k] = 1.0 / (1.0 + ratio * neg[b] / pos[b])


@njit(cache=True, nogil=True)
def posterior_level(obs, parent_obs, parent_post, q_pp, pp, mp, mm, width, out):
    """Eq. 5 at level l > 1 with conditional densities p(O_l | O_{l-1}, transition).

    ``pp``, ``mp``, ``mm`` (B, B) [bin of O_{l-1}, bin of O_l] for the
    transitions s+s+, s-s+ and s-s-; ``q_pp`` = p(s_l+ | s_{l-1}+).
    """
    nb = pp.shape[1]
    for k in range(obs.size):
        i = _bin(parent_obs[k], width, nb)
        j = _bin(obs[k], width, nb)
        p = parent_post[k]
        num = p * pp[i, j] * q_pp
        den = num + p * mp[i, j] * (1.0 - q_pp) + (1.0 - p) * mm[i, j]
        out[k] = num / den if den > 0.0 else 0.0


@njit(cache=True, nogil=True)
def order_within_nodes(nodes, score, out):
    """For candidates already grouped by ascending node: each group's indices by decreasing score.

    Stable (equal scores keep their index order), i.e. the order ``np.lexsort((-score, nodes))``
    gives, at the cost of sorting each group instead of all candidates.  Returns False (and leaves
    ``out`` partial) when ``nodes`` is not non-decreasing.
    """
    n = nodes.size
    start = 0
    while start < n:
        stop = start + 1
        while stop < n and nodes[stop] == nodes[start]:
            stop += 1
        if stop < n and nodes[stop] < nodes[start]:
            return False
        if stop - start <= 32:
            # Small group: stable insertion sort by decreasing score, in place (no allocation).
            for i in range(start, stop):
                j = i
                while j > start and score[out[j - 1]] < score[i]:
                    out[j] = out[j - 1]
                    j -= 1
                out[j] = i
        else:
            idx = np.argsort(-score[start:stop], kind="mergesort")
            for i in range(stop - start):
                out[start + i] = start + idx[i]
        start = stop
    return True


@njit(cache=True, nogil=True)
def suppress_per_node(order, nodes, xs, ys, radius, keep):
    """Greedy non-maximum suppression within each node.

    ``order`` lists candidates sorted by node, then by decreasing score;
    candidate k is dropped when an already kept candidate of the same node
    lies within ``radius`` px in both x and y.  ``keep`` (bool) is written.
    """
    n = order.size
    kept = np.empty(n, dtype=np.int64)
    start = 0
    while start < n:
        node = nodes[order[start]]
        stop = start
        while stop < n and nodes[order[stop]] == node:
            stop += 1
        n_kept = 0
        for a in range(start, stop):
            k = order[a]
            ok = True
            for b in range(n_kept):
                q = kept[b]
                if abs(xs[k] - xs[q]) <= radius and abs(ys[k] - ys[q]) <= radius:
                    ok = False
                    break
            keep[k] = ok
            if ok:
                kept[n_kept] = k
                n_kept += 1
        start = stop


@njit(cache=True, nogil=True)
def suppress_per_node_stamped(order, nodes, xs, ys, radius, keep):
    """:func:`suppress_per_node` for integer locations, in time linear in the candidates.

    Each kept candidate stamps the (2r + 1)² pixels around it (r = floor(radius)) with its node
    group's number in an image of the candidates' extent; a later candidate of the group is dropped
    when its own pixel carries the stamp.  For integer x, y, |dx| <= radius exactly when the pixel lies
    in that square, so the decisions are those of the pairwise test.
    """
    n = order.size
    if n == 0:
        return
    if radius < 0.0:
        for k in range(n):
            keep[k] = True
        return
    r = int(np.floor(radius))
    x_lo = xs[0]
    x_hi = xs[0]
    y_lo = ys[0]
    y_hi = ys[0]
    for k in range(n):
        x_lo = min(x_lo, xs[k])
        x_hi = max(x_hi, xs[k])
        y_lo = min(y_lo, ys[k])
        y_hi = max(y_hi, ys[k])
    # Squares are clipped to the extent: pixels outside it hold no candidate.
    w = x_hi - x_lo + 1
    h = y_hi - y_lo + 1
    stamp = np.zeros((h, w), np.int64)
    group = 0
    start = 0
    while start < n:
        node = nodes[order[start]]
        group += 1
        stop = start
        while stop < n and nodes[order[stop]] == node:
            stop += 1
        for a in range(start, stop):
            k = order[a]
            x = xs[k] - x_lo
            y = ys[k] - y_lo
            if stamp[y, x] == group:
                keep[k] = False
                continue
            keep[k] = True
            for yy in range(max(0, y - r), min(h, y + r + 1)):
                for xx in range(max(0, x - r), min(w, x + r + 1)):
                    stamp[yy, xx] = group
        start = stop
