"""Numba kernels of the appearance clustering and the exemplar trees.

Distances are the bi-directional chamfer distance of
:mod:`mvpose.library._exemplar_kernels` between exemplars of one set
(``off``/``pts`` contours, ``dts`` distance transforms times ``scale`` px).
Exemplars are addressed by their index in that set.  No kernel compiles at import.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mvpose.library._exemplar_kernels import _mean_under


@njit(cache=True, nogil=True)
def _sym(off, pts, dts, scale, empty, a, b):
    if a == b:
        return 0.0
    return 0.5 * (_mean_under(off, pts, a, dts[b], scale, empty) + _mean_under(off, pts, b, dts[a], scale, empty))


@njit(cache=True, nogil=True)
def kpp_init(off, pts, dts, scale, empty, members, n_clusters, uniforms, medoids_out, labels_out, dist_out):
    """k-means++ seeding with chamfer distances (D^2 sampling), O(n K) distances.

    ``members`` (n,) exemplar indices; ``uniforms`` (K,) in [0, 1) drive the
    draws.  Writes medoid positions (into ``members``), each member's nearest
    medoid so far (label) and its distance.
    """
    n = members.shape[0]
    first = min(int(uniforms[0] * n), n - 1)
    medoids_out[0] = first
    for i in range(n):
        dist_out[i] = _sym(off, pts, dts, scale, empty, members[i], members[first])
        labels_out[i] = 0
    cum = np.empty(n)
    for k in range(1, n_clusters):
        total = 0.0
        for i in range(n):
            total += dist_out[i] * dist_out[i]
            cum[i] = total
        if total <= 0.0:  # all remaining members coincide with a medoid: take any non-medoid
            pick = -1
            for i in range(n):
                taken = False
                for j in range(k):
                    if medoids_out[j] == i:
                        taken = True
                        break
                if not taken:
                    pick = i
                    break
        else:
            target = uniforms[k] * total
            pick = np.searchsorted(cum, target, side="right")
            pick = min(pick, n - 1)
            while dist_out[pick] <= 0.0 and pick > 0:  # never re-pick a medoid
                pick -= 1
        medoids_out[k] = pick
        mp = members[pick]
        for i in range(n):
            d = _sym(off, pts, dts, scale, empty, members[i], mp)
            if d < dist_out[i] or i == pick:
                dist_out[i] = d
                labels_out[i] = k


@njit(cache=True, nogil=True)
def reassign(off, pts, dts, scale, empty, members, medoids, labels, candidates, labels_out, dist_out):
    """Move each member to the nearest medoid among its cluster's candidate clusters.

    ``medoids`` (K,) positions into ``members``; ``candidates`` (K, C)
    cluster ids (the C medoids nearest to each medoid, itself included, -1
    padded).  A medoid always keeps its own cluster.  Returns the number of moves.
    """
    moved = 0
    for i in range(members.shape[0]):
        cur = labels[i]
        best = cur
        bd = _sym(off, pts, dts, scale, empty, members[i], members[medoids[cur]])
        for j in range(candidates.shape[1]):
            c = candidates[cur, j]
            if c < 0 or c == cur:
                continue
            d = _sym(off, pts, dts, scale, empty, members[i], members[medoids[c]])
            if d < bd:
                bd = d
                best = c
        labels_out[i] = best
        dist_out[i] = bd
        if best != cur:
            moved += 1
    for k in range(medoids.shape[0]):
        labels_out[medoids[k]] = k
        dist_out[medoids[k]] = 0.0
    return moved


@njit(cache=True, nogil=True)
def update_medoids(off, pts, dts, scale, empty, members, order, starts, sample, minimax, medoids_out, radius_out):
    """Per cluster c (members ``order[starts[c]:starts[c+1]]``, positions into ``members``):
    the member minimising the maximum (``minimax``) or the mean distance to the cluster.

    Clusters larger than ``sample`` try ``sample`` evenly spaced candidates
    (O(sample n_c) distances) instead of all members (O(n_c^2)).
    ``radius_out`` gets the winner's max (minimax) or mean distance.
    """
    for c in range(starts.shape[0] - 1):
        lo = starts[c]
        hi = starts[c + 1]
        m = hi - lo
        if m <= 0:
            continue
        n_try = m if m <= sample else sample
        best = -1
        best_cost = np.inf
        for t in range(n_try):
            cand = order[lo + (t * m) // n_try]
            cost = 0.0
            for j in range(lo, hi):
                d = _sym(off, pts, dts, scale, empty, members[cand], members[order[j]])
                if minimax:
                    if d > cost:
                        cost = d
                        if cost >= best_cost:
                            break
                else:
                    cost += d
            if not minimax:
                cost /= m
            if cost < best_cost:
                best_cost = cost
                best = cand
        medoids_out[c] = best
        radius_out[c] = best_cost


@njit(cache=True, nogil=True)
def beam_assign(
    q_off, q_pts, q_dts, q_scale,
    p_off, p_pts, p_dts, p_scale,
    empty, node_proto, first_child, n_children, n_first, n_levels, beam, hints, out_node, out_dist,
):  # fmt: skip
    """Nearest deepest-level node of a tree for each query exemplar, by beam search.

    Nodes 0 .. n_first-1 are the first level; node k has prototype exemplar
    ``node_proto[k]`` of set P and children ``first_child[k] ...`` (+ n_children).
    At each of the ``n_levels`` levels the ``beam`` best candidates are kept
    and their children compared; ``hints`` (Q, h) adds deepest-level nodes
    (-1 = none) to the last comparison.  Distances: bi-directional chamfer.
    """
    nq = q_off.shape[0] - 1
    max_children = 0
    for k in range(n_children.shape[0]):
        max_children = max(max_children, n_children[k])
    cap = max(n_first, beam * max_children) + hints.shape[1]
    cand = np.empty(cap, dtype=np.int64)
    dist = np.empty(cap)
    keep = np.empty(beam, dtype=np.int64)
    best_k = np.empty(beam)
    for q in range(nq):
        nc = n_first
        for k in range(n_first):
            cand[k] = k
        for level in range(n_levels):
            if level == n_levels - 1:
                for h in range(hints.shape[1]):
                    node = hints[q, h]
                    if node < 0:
                        continue
                    dup = False
                    for j in range(nc):
                        if cand[j] == node:
                            dup = True
                            break
                    if not dup:
                        cand[nc] = node
                        nc += 1
            # the k-th smallest distance so far bounds what can still enter the beam (k = 1 at
            # the last level): a candidate whose first half already exceeds it is not finished
            # (dist = inf), which keeps exactly the same beam and nearest node.
            k_need = 1 if level == n_levels - 1 else beam
            nb = 0
            for j in range(nc):
                b = node_proto[cand[j]]
                d1 = 0.5 * _mean_under(q_off, q_pts, q, p_dts[b], p_scale, empty)
                if nb == k_need and d1 > best_k[nb - 1]:
                    dist[j] = np.inf
                    continue
                dj = d1 + 0.5 * _mean_under(p_off, p_pts, b, q_dts[q], q_scale, empty)
                dist[j] = dj
                if nb < k_need or dj < best_k[nb - 1]:  # insert into the sorted k best
                    t = nb if nb < k_need else nb - 1
                    while t > 0 and best_k[t - 1] > dj:
                        best_k[t] = best_k[t - 1]
                        t -= 1
                    best_k[t] = dj
                    if nb < k_need:
                        nb += 1
            if level == n_levels - 1:
                best = 0
                for j in range(1, nc):
                    if dist[j] < dist[best]:
                        best = j
                out_node[q] = cand[best]
                out_dist[q] = dist[best]
                break
            idx = np.argsort(dist[:nc], kind="mergesort")
            nk = min(beam, nc)
            for j in range(nk):
                keep[j] = cand[idx[j]]
            nc = 0
            for j in range(nk):
                node = keep[j]
                for c in range(first_child[node], first_child[node] + n_children[node]):
                    cand[nc] = c
                    nc += 1


@njit(cache=True, nogil=True)
def kmeans_assign(x, centroids, labels_out, dist_out):
    """Nearest centroid (squared Euclidean) of each row of x (n, d)."""
    for i in range(x.shape[0]):
        best = 0
        bd = np.inf
        for k in range(centroids.shape[0]):
            s = 0.0
            for j in range(x.shape[1]):
                t = x[i, j] - centroids[k, j]
                s += t * t
            if s < bd:
                bd = s
                best = k
        labels_out[i] = best
        dist_out[i] = bd
