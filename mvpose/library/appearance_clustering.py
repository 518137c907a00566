"""Partitional clustering of 2D pose exemplars by chamfer distance (§3.4.2, after Gavrila 2007).

Gavrila (2007) groups exemplars so that each group is represented by a
prototype member, the one that minimises the maximum distance to the others,
and optimises the partition iteratively (simulated annealing over a full
pairwise distance matrix, quadratic in N).  For N* ≈ 20 000 exemplars the
N^2/2 = 2·10^8 pairs would not fit the paper preset's budget on 2 cores, so
we use k-medoids with the same prototype rule:

1. seeding: k-means++ (D^2 sampling) with the bi-directional chamfer
   distance - K passes over the n members, O(n K) distances, which also
   gives the initial assignment to the nearest seed;
2. prototype update per cluster: the member with the smallest maximum
   (``prototype="minimax"``, Gavrila) or mean distance to its cluster,
   O(sum n_c^2) ≈ O(n^2 / K) distances (clusters above ``medoid_sample``
   members try that many evenly spaced candidates);
3. reassignment of each member to the nearest prototype among the
   ``n_candidates`` prototypes nearest to its current one (a K x K matrix of
   prototype distances, then O(n C) distances instead of O(n K));

steps 2-3 repeat until no member moves or ``max_iter``.  The cost is
O(n K + iterations (n^2/K + K^2 + n C)) distances; figures in
docs/exemplar_tree.md.  The random draws come from one seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpose.library import _tree_kernels as _k
from mvpose.library.exemplars import ExemplarSet, chamfer_matrix


@dataclass(frozen=True, eq=False)
class Clustering:
    """A partition of n members into K clusters.

    labels : (n,) int64 cluster of each member.
    prototypes : (K,) int64 position (into the member list) of each cluster's prototype.
    distances : (n,) float32 bi-directional chamfer distance (px) of each member to its prototype.
    n_iter : reassignment rounds run.
    """

    labels: np.ndarray
    prototypes: np.ndarray
    distances: np.ndarray
    n_iter: int

    @property
    def n_clusters(self) -> int:
        return int(self.prototypes.size)

    @property
    def mean_distance(self) -> float:
        return float(self.distances.mean()) if self.distances.size else 0.0

    @property
    def max_distance(self) -> float:
        return float(self.distances.max()) if self.distances.size else 0.0


def _csr(labels: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(labels, kind="stable").astype(np.int64)
    starts = np.zeros(k + 1, dtype=np.int64)
    np.cumsum(np.bincount(labels, minlength=k), out=starts[1:])
    return order, starts


def _candidates(ex: ExemplarSet, proto_idx: np.ndarray, n_candidates: int) -> np.ndarray:
    k = proto_idx.size
    c = min(n_candidates, k)
    d = chamfer_matrix(ex, ex, proto_idx, proto_idx)
    np.fill_diagonal(d, -1.0)  # itself first
    if c < k:
        part = np.argpartition(d, c - 1, axis=1)[:, :c]
    else:
        part = np.broadcast_to(np.arange(k), (k, k)).copy()
    return np.ascontiguousarray(part, dtype=np.int64)


def cluster_exemplars(
    ex: ExemplarSet,
    n_clusters: int,
    members=None,
    *,
    seed: int = 0,
    max_iter: int = 10,
    n_candidates: int = 24,
    prototype: str = "minimax",
    medoid_sample: int = 256,
    progress=None,
) -> Clustering:
    """Partition the exemplars ``members`` (indices into ``ex``; default all) into ``n_clusters``.

    Distances are bi-directional chamfer distances in pixels.  With
    ``n_clusters >= len(members)`` every member is its own cluster.
    ``progress(rounds_done)`` is called after the seeding (0) and each round.
    """
    if prototype not in ("minimax", "mean"):
        raise ValueError(f"prototype must be 'minimax' (Gavrila 2007) or 'mean', got {prototype!r}")
    m = np.ascontiguousarray(np.arange(len(ex)) if members is None else np.asarray(members).reshape(-1), np.int64)
    n = m.size
    if n == 0:
        raise ValueError("cannot cluster an empty set of exemplars")
    if m.min() < 0 or m.max() >= len(ex):
        raise ValueError(f"members must index the {len(ex)} exemplars")
    k = int(n_clusters)
    if k < 1:
        raise ValueError(f"n_clusters must be >= 1, got {n_clusters}")
    if k >= n:
        return Clustering(np.arange(n, dtype=np.int64), np.arange(n, dtype=np.int64), np.zeros(n, np.float32), 0)
    c = ex.contours
    args = (c.offsets, ex.linear_points(), ex.flat_dts(), ex.dt_scale, ex.empty_distance, m)
    rng = np.random.default_rng(seed)
    medoids = np.empty(k, dtype=np.int64)
    labels = np.empty(n, dtype=np.int64)
    dist = np.empty(n, dtype=np.float64)
    _k.kpp_init(*args, k, rng.random(k), medoids, labels, dist)
    if progress is not None:
        progress(0)
    radius = np.empty(k)
    new_labels = np.empty_like(labels)
    n_iter = 0
    for _ in range(max_iter):
        n_iter += 1
        order, starts = _csr(labels, k)
        _k.update_medoids(*args, order, starts, dist, int(medoid_sample), prototype == "minimax", medoids, radius)
        cand = _candidates(ex, m[medoids], n_candidates)
        moved = _k.reassign(*args, medoids, labels, cand, new_labels, dist)
        labels, new_labels = new_labels, labels
        if progress is not None:
            progress(n_iter)
        if moved == 0:
            break
    return Clustering(labels.copy(), medoids.copy(), dist.astype(np.float32), n_iter)


def cluster_levels(
    ex: ExemplarSet, sizes, members=None, *, seed: int = 0, progress=None, **options
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Bottom-up appearance hierarchy over ``members`` (Gavrila 2007, §3.4.2).

    ``sizes`` are the target cluster counts from the level just above the
    members upwards (e.g. [N*/B, N*/B^2] for levels L*-1, L*-2).  Level 0 of
    the result clusters the members, level j + 1 clusters the prototypes of
    level j.  Returns per level (labels, prototypes): labels (n_j,) of the
    items of that level, prototypes (K_j,) as indices into ``ex``.
    ``progress(done, total)`` advances per clustering round (seeding + at
    most ``max_iter`` rounds per level; a level that converges early jumps ahead).
    """
    items = np.ascontiguousarray(np.arange(len(ex)) if members is None else np.asarray(members).reshape(-1), np.int64)
    out = []
    per = int(options.get("max_iter", 10)) + 1
    total = per * len(sizes)
    if progress is not None and total:
        progress(0, total)
    for j, size in enumerate(sizes):
        tick = None if progress is None else (lambda r, j=j: progress(j * per + r + 1, total))
        cl = cluster_exemplars(ex, max(1, int(size)), items, seed=seed + 7919 * j, progress=tick, **options)
        if progress is not None:
            progress((j + 1) * per, total)
        protos = items[cl.prototypes]
        out.append((cl.labels, protos))
        items = protos
    return out
