"""Numba kernels of the appearance clustering and the exemplar trees.

Distances are the bi-directional chamfer distance of
:mod:`mvpose.library._exemplar_kernels` between exemplars of one set:
``off`` CSR offsets of the contours, ``lin`` their points as linear offsets
y * W + x (:meth:`ExemplarSet.linear_points`), ``dts`` the distance transforms
flattened to (N, H*W), times ``scale`` px.  Exemplars are addressed by their
index in that set.

Every kernel only needs to know whether a distance beats the best one so far,
so distances are computed by :func:`symmetric_bounded`: its sums stop once the
result cannot come under the bound, and a finished distance is bit-identical
to the plain one.  The results (labels, medoids, beams, distances) are
exactly those of the unbounded computation.  No kernel compiles at import.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mvpose.library._exemplar_kernels import symmetric_bounded


@njit(cache=True, nogil=True)
def _sym(off, lin, dts, scale, empty, a, b, bound):
    """Bi-directional distance of exemplars a, b; exact when <= bound, else some value > bound."""
    if a == b:
        return 0.0
    return symmetric_bounded(off, lin, dts, scale, a, off, lin, dts, scale, b, empty, bound)


@njit(cache=True, nogil=True)
def kpp_init(off, lin, dts, scale, empty, members, n_clusters, uniforms, medoids_out, labels_out, dist_out):
    """k-means++ seeding with chamfer distances (D^2 sampling), O(n K) distances.

    ``members`` (n,) exemplar indices; ``uniforms`` (K,) in [0, 1) drive the
    draws.  Writes medoid positions (into ``members``), each member's nearest
    medoid so far (label) and its distance.
    """
    n = members.shape[0]
    first = min(int(uniforms[0] * n), n - 1)
    medoids_out[0] = first
    for i in range(n):
        dist_out[i] = _sym(off, lin, dts, scale, empty, members[i], members[first], np.inf)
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
            # only a distance below the current one matters (bound: it)
            d = _sym(off, lin, dts, scale, empty, members[i], mp, dist_out[i])
            if d < dist_out[i] or i == pick:
                dist_out[i] = d
                labels_out[i] = k


@njit(cache=True, nogil=True)
def reassign(off, lin, dts, scale, empty, members, medoids, labels, candidates, labels_out, dist_out):
    """Move each member to the nearest medoid among its cluster's candidate clusters.

    ``medoids`` (K,) positions into ``members``; ``candidates`` (K, C)
    cluster ids (the C medoids nearest to each medoid, itself included, -1
    padded).  A medoid always keeps its own cluster.  Returns the number of moves.
    """
    moved = 0
    for i in range(members.shape[0]):
        cur = labels[i]
        best = cur
        bd = _sym(off, lin, dts, scale, empty, members[i], members[medoids[cur]], np.inf)
        for j in range(candidates.shape[1]):
            c = candidates[cur, j]
            if c < 0 or c == cur:
                continue
            d = _sym(off, lin, dts, scale, empty, members[i], members[medoids[c]], bd)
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
def _minimax_cost(off, lin, dts, scale, empty, members, cluster, cand, stop_at, stop_above):
    """max over the ``cluster`` members (positions into members) of the distance to ``cand``, abandoned
    (returns a value >= the limit) once it reaches ``stop_at`` or exceeds ``stop_above``."""
    cost = 0.0
    bound = min(stop_at, stop_above)
    for j in range(cluster.shape[0]):
        # member's points in the candidate's DT first (read once for all members)
        d = _sym(off, lin, dts, scale, empty, members[cluster[j]], members[cand], bound)
        if d > cost:
            cost = d
            if cost >= stop_at or cost > stop_above:
                return cost
    return cost


@njit(cache=True, nogil=True)
def _minimax_search(off, lin, dts, scale, empty, members, cluster, candidates, n_try, limit):
    """First of the n_try evenly spaced ``candidates`` with the least minimax cost over ``cluster``
    not above ``limit`` (-1, inf when none): (position into members, cost)."""
    m = candidates.shape[0]
    best = -1
    best_cost = np.inf
    for t in range(n_try):
        cand = candidates[(t * m) // n_try]
        cost = _minimax_cost(off, lin, dts, scale, empty, members, cluster, cand, best_cost, limit)
        if cost < best_cost and cost <= limit:
            best_cost = cost
            best = cand
    return best, best_cost


@njit(cache=True, nogil=True)
def update_medoids(
    off, lin, dts, scale, empty, members, order, starts, dist, sample, minimax, medoids_out, radius_out
):  # fmt: skip
    """Per cluster c (members ``order[starts[c]:starts[c+1]]``, positions into ``members``):
    the member minimising the maximum (``minimax``) or the mean distance to the cluster.

    Clusters larger than ``sample`` try ``sample`` evenly spaced candidates
    (O(sample n_c) distances) instead of all members (O(n_c^2)); the first
    candidate (in that order) with the least cost wins.  ``radius_out`` gets the
    winner's max (minimax) or mean distance.  ``medoids_out`` holds the current
    medoids on entry and ``dist`` each member's distance to its current medoid.

    Minimax is computed with bounds that leave the winner unchanged: the
    current medoid's cost bounds every candidate worth finishing, each
    candidate stops once it reaches the best cost so far, and members are
    visited farthest-from-the-current-medoid first (they end losing candidates soonest).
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
        if minimax:
            seg = order[lo:hi]
            far = seg[np.argsort(-dist[seg], kind="mergesort")]  # the members, farthest first
            cur = medoids_out[c]
            # the current medoid's own cost: no candidate above it can win (when it is not among the
            # candidates, none may reach it: then the plain search below runs)
            limit = _minimax_cost(off, lin, dts, scale, empty, members, far, cur, np.inf, np.inf)
            best, best_cost = _minimax_search(off, lin, dts, scale, empty, members, far, seg, n_try, limit)
            if best < 0:
                best, best_cost = _minimax_search(off, lin, dts, scale, empty, members, far, seg, n_try, np.inf)
        else:
            for t in range(n_try):
                cand = order[lo + (t * m) // n_try]
                cost = 0.0
                for j in range(lo, hi):
                    cost += _sym(off, lin, dts, scale, empty, members[cand], members[order[j]], np.inf)
                cost /= m
                if cost < best_cost:
                    best_cost = cost
                    best = cand
        medoids_out[c] = best
        radius_out[c] = best_cost


@njit(cache=True, nogil=True)
def beam_assign(
    q_off, q_lin, q_dts, q_scale,
    p_off, p_lin, p_dts, p_scale,
    empty, node_proto, first_child, n_children, n_first, n_levels, beam, hints, out_node, out_dist,
):  # fmt: skip
    """Nearest deepest-level node of a tree for each query exemplar, by beam search.

    Nodes 0 .. n_first-1 are the first level; node k has prototype exemplar
    ``node_proto[k]`` of set P and children ``first_child[k] ...`` (+ n_children).
    At each of the ``n_levels`` levels the ``beam`` best candidates are kept
    and their children compared; ``hints`` (Q, h) adds deepest-level nodes
    (-1 = none) to the last comparison.  Distances: bi-directional chamfer.

    Only the k-th best distance of a level matters (k = beam, 1 at the last
    level), so each distance is bounded by the k-th best so far; the first
    level visits the previous query's beam first (consecutive queries are
    usually pose-space neighbours), which makes that bound tight at once.
    The visiting order changes no result: ranks use the candidates' own order.
    """
    nq = q_off.shape[0] - 1
    max_children = 0
    for k in range(n_children.shape[0]):
        max_children = max(max_children, n_children[k])
    cap = max(n_first, beam * max_children) + hints.shape[1]
    cand = np.empty(cap, dtype=np.int64)
    dist = np.empty(cap)
    visit = np.empty(cap, dtype=np.int64)
    seen = np.zeros(n_first, dtype=np.int64)  # stamp q + 1: first-level node already visited
    keep = np.empty(beam, dtype=np.int64)
    prev_first = np.empty(beam, dtype=np.int64)
    n_prev = 0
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
            if level == 0:  # the previous query's beam first, then the rest in order
                nv = 0
                for j in range(n_prev):
                    visit[nv] = prev_first[j]
                    seen[prev_first[j]] = q + 1
                    nv += 1
                for j in range(nc):
                    if j >= n_first or seen[j] != q + 1:
                        visit[nv] = j
                        nv += 1
            else:
                for j in range(nc):
                    visit[j] = j
            k_need = 1 if level == n_levels - 1 else beam
            nb = 0
            for v in range(nc):
                j = visit[v]
                b = node_proto[cand[j]]
                bound = best_k[nb - 1] if nb == k_need else np.inf
                # the prototype's points in the query's (cached) DT first: most candidates stop
                # there, before their own DT is read (the sum of both halves is the same either way)
                dj = symmetric_bounded(p_off, p_lin, p_dts, p_scale, b, q_off, q_lin, q_dts, q_scale, q, empty, bound)
                dist[j] = dj  # > bound: never among the k best, whatever its exact value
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
            if level == 0:
                n_prev = nk
                for j in range(nk):
                    prev_first[j] = keep[j]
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
