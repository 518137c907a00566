"""The comparison tree of §4.1: hierarchical k-means in joint-angle space (Stenger et al. 2006).

Poses are embedded as the 12 joint angles other than ψt (radians) plus
(cos ψt, sin ψt), so that the torso rotation wraps.  Top-down: level 1 is a
k-means of all poses into |S_1| clusters; each level-l cluster of n_c poses
is split by k-means into max(1, round(n_c |S_{l+1}| / N)) clusters, so the
level sizes follow the hybrid tree's (:func:`kmeans_level_sizes`); the
level-L clusters are the leaves and hold their poses Π_s, as in the hybrid
tree.  A node's prototype exemplar is the member pose nearest its centroid.
k-means: k-means++ seeding and Lloyd iterations on at most ``fit_sample``
members, then every member is assigned to the nearest centroid.
"""

from __future__ import annotations

import numpy as np

from mvpose.library import _tree_kernels as _k
from mvpose.library.exemplar_tree import ExemplarTree, _chunks, _layout, _Nodes, _run, level_sizes
from mvpose.library.exemplars import ExemplarSet, chamfer_pairs


def pose_features(poses) -> np.ndarray:
    """(N, 14) float64: the angles of eq. 3 without ψt, then cos ψt, sin ψt (radians)."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 13:
        raise ValueError(f"poses must have shape (N, 13) (eq. 3 order, radians), got {p.shape}")
    return np.ascontiguousarray(np.column_stack([np.delete(p, 2, axis=1), np.cos(p[:, 2]), np.sin(p[:, 2])]))


def kmeans_level_sizes(config, n_star: int | None = None) -> list[int]:
    """|S_l| of the hybrid tree: N*/B^(L*-l) up to L*, then N* B^(l-L*) (l = 1 ... L)."""
    n_star = int(config.n_star if n_star is None else n_star)
    top = level_sizes(n_star, config.branching, config.l_star)
    return top + [
        n_star * config.branching ** (lev - config.l_star) for lev in range(config.l_star + 1, config.levels + 1)
    ]


def kmeans(x: np.ndarray, k: int, rng: np.random.Generator, max_iter: int = 20, fit_sample: int = 20000):
    """Lloyd k-means of rows x (n, d): (labels (n,), centroids (k, d)); k <= n."""
    n = x.shape[0]
    k = int(min(k, n))
    fit = x if n <= fit_sample else x[rng.choice(n, fit_sample, replace=False)]
    m = fit.shape[0]
    centroids = np.empty((k, x.shape[1]))
    centroids[0] = fit[rng.integers(m)]
    d2 = ((fit - centroids[0]) ** 2).sum(1)
    for j in range(1, k):  # k-means++ seeding
        total = d2.sum()
        pick = rng.integers(m) if total <= 0 else min(int(np.searchsorted(np.cumsum(d2), rng.random() * total)), m - 1)
        centroids[j] = fit[pick]
        d2 = np.minimum(d2, ((fit - centroids[j]) ** 2).sum(1))
    labels = np.empty(m, dtype=np.int64)
    dist = np.empty(m)
    for _ in range(max_iter):
        _k.kmeans_assign(fit, centroids, labels, dist)
        counts = np.bincount(labels, minlength=k)
        sums = np.zeros_like(centroids)
        np.add.at(sums, labels, fit)
        nonempty = counts > 0
        new = centroids.copy()
        new[nonempty] = sums[nonempty] / counts[nonempty, None]
        if np.allclose(new, centroids):
            break
        centroids = new
    labels = np.empty(n, dtype=np.int64)
    dist = np.empty(n)
    _k.kmeans_assign(np.ascontiguousarray(x), centroids, labels, dist)
    return labels, centroids, dist


def build_kmeans_tree(
    source,
    sizes,
    *,
    seed: int = 0,
    max_iter: int = 20,
    fit_sample: int = 20000,
    chunk_size: int = 20000,
    n_jobs: int = 1,
) -> ExemplarTree:
    """Hierarchical joint-angle k-means tree over all poses of ``source`` (§4.1).

    ``source`` : object with ``n_poses``, ``poses(ids) -> (M, 13)`` rad and
    ``render(ids) -> ExemplarSet``.  ``sizes`` : target |S_l|, l = 1 ... L
    (e.g. :func:`kmeans_level_sizes` or a hybrid tree's ``level_sizes``).
    Same output as the hybrid tree (``pose_distance`` is the chamfer distance
    of each pose to its leaf prototype).
    """
    sizes = [int(s) for s in sizes]
    if len(sizes) < 1 or min(sizes) < 1:
        raise ValueError(f"sizes must be a non-empty list of level sizes >= 1, got {sizes}")
    n = int(source.n_poses)
    x = np.concatenate([pose_features(source.poses(c)) for c in _chunks(n, chunk_size)])
    rng = np.random.default_rng(seed)
    groups = [np.arange(n)]  # members of each node of the current level
    level_nodes = []  # per level: (parent index into previous level, prototype pose id)
    for lev, size in enumerate(sizes):
        new_groups, par, protos = [], [], []
        for g, members in enumerate(groups):
            k = size if lev == 0 else max(1, min(members.size, round(members.size * size / n)))
            xm = x[members]
            labels, _, _ = kmeans(xm, k, rng, max_iter, fit_sample)
            for c in range(int(labels.max()) + 1):
                sel = np.flatnonzero(labels == c)
                if sel.size == 0:
                    continue
                new_groups.append(members[sel])
                par.append(g)
                centroid = xm[sel].mean(0)  # of the final members
                protos.append(members[sel[np.argmin(((xm[sel] - centroid) ** 2).sum(1))]])
        level_nodes.append((np.asarray(par if lev else np.full(len(par), -1)), np.asarray(protos, dtype=np.int64)))
        groups = new_groups
    all_protos = np.concatenate([p for _, p in level_nodes])
    uniq, inv = np.unique(all_protos, return_inverse=True)
    proto_ex = ExemplarSet.concatenate(
        _run([lambda c=c: source.render(uniq[c]) for c in _chunks(uniq.size, chunk_size)], n_jobs)
    )
    nodes = _Nodes()
    start = 0
    prev_ids = None
    for par, protos in level_nodes:
        sel = inv[start : start + protos.size]
        start += protos.size
        parent = par if prev_ids is None else prev_ids[par]
        prev_ids = nodes.add(0, parent, protos, proto_ex.contours.subset(sel))
    for lev, lst in enumerate(nodes.level):
        lst[:] = lev + 1
    leaf_build = np.empty(n, dtype=np.int64)
    leaf_proto = np.empty(n, dtype=np.int64)
    leaf_sel = inv[start - level_nodes[-1][1].size :]
    for j, members in enumerate(groups):
        leaf_build[members] = prev_ids[j]
        leaf_proto[members] = leaf_sel[j]

    def distances(ids):
        return ids, chamfer_pairs(source.render(ids), np.arange(ids.size), proto_ex, leaf_proto[ids])

    pose_distance = np.empty(n, dtype=np.float32)
    for ids, d in _run([lambda c=c: distances(c) for c in _chunks(n, chunk_size)], n_jobs):
        pose_distance[ids] = d
    return _layout(nodes, leaf_build, pose_distance)
