"""Slow, obviously correct references and small pose sets for the exemplar / tree tests."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

#: Upright pose, arms hanging slightly out (degrees, eq. 3 order).
BASE_DEG = np.array([90, 90, 0, 0, 0, 0, 10, 0, 10, 0, 10, 0, 10], dtype=np.float64)


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 13) rad: upright torso, any ψt, arms over most of Table 5's ranges."""
    p = np.tile(BASE_DEG, (n, 1))
    p[:, 0] = rng.uniform(80, 90, n)
    p[:, 1] = rng.uniform(85, 95, n)
    p[:, 2] = rng.uniform(-180, 180, n)
    p[:, 4] = rng.uniform(-30, 30, n)
    for s in (5, 9):  # phi_s, theta_s, psi_s, theta_e
        p[:, s] = rng.uniform(-45, 140, n)
        p[:, s + 1] = rng.uniform(15, 140, n)
        p[:, s + 2] = rng.uniform(-80, 100, n)
        p[:, s + 3] = rng.uniform(0, 140, n)
    return np.radians(p)


def refine(rng: np.random.Generator, coarse: np.ndarray, per: int, step_deg: float) -> np.ndarray:
    """A finer library: each coarse pose followed by ``per`` neighbours a few degrees away."""
    out = [coarse[:, None]]
    jitter = rng.uniform(-step_deg, step_deg, (coarse.shape[0], per, 13))
    jitter[..., :2] = 0.0
    out.append(coarse[:, None] + np.radians(jitter))
    return np.concatenate(out, axis=1).reshape(-1, 13)


def edt(edges: np.ndarray) -> np.ndarray:
    """Euclidean distance (px) to the nearest nonzero pixel (scipy)."""
    return distance_transform_edt(edges == 0)


def directed(points: np.ndarray, dt: np.ndarray) -> float:
    """Mean of dt under integer points (x, y)."""
    return float(dt[points[:, 1], points[:, 0]].mean())


def exact_chamfer(a, b) -> np.ndarray:
    """(len(a), len(b)) float64 bi-directional chamfer of two uint8-DT ExemplarSets, in the kernels'
    arithmetic: integer DT sums (exact in any order), then sum * scale / n, then the mean of both."""
    assert a.dts.dtype == np.uint8 and b.dts.dtype == np.uint8

    def directed_sums(x, y):  # S[i, j] = sum of DT_y[j] under x's contour i
        out = np.zeros((len(x), len(y)))
        for i in range(len(x)):
            p = x.contours.of(i).astype(np.int64)
            out[i] = y.dts[:, p[:, 1], p[:, 0]].astype(np.int64).sum(1)
        return out

    na = a.contours.counts.astype(np.float64)[:, None]
    nb = b.contours.counts.astype(np.float64)[:, None]
    d_ab = directed_sums(a, b) * b.dt_scale / na
    d_ba = (directed_sums(b, a) * a.dt_scale / nb).T
    return 0.5 * (d_ab + d_ba)


def reference_beam(D, top, beam: int):
    """Plain beam search (no bounds) over a TopTree with the full query x coarse matrix D:
    per level the ``beam`` nearest candidates (stable order), their children next; the nearest at the last level."""
    nodes, dists = [], []
    for q in range(D.shape[0]):
        cand = np.arange(top.n_first)
        for level in range(top.n_levels):
            d = D[q, top.proto[cand]]
            if level == top.n_levels - 1:
                j = int(np.argmin(d))
                nodes.append(top.proto[cand[j]])
                dists.append(d[j])
                break
            keep = cand[np.argsort(d, kind="mergesort")[:beam]]
            cand = np.concatenate([np.arange(top.first_child[k], top.first_child[k] + top.n_children[k]) for k in keep])
    return np.array(nodes), np.array(dists)


def reference_kmedoids(D, k: int, uniforms, candidates_of, *, max_iter: int = 10, sample: int = 256):
    """Plain k-medoids of :func:`mvpose.library.appearance_clustering.cluster_exemplars` (minimax
    prototypes) on a full distance matrix D (n, n): k-means++ seeding driven by ``uniforms``, then
    rounds of medoid update and reassignment among ``candidates_of(medoids)`` (K, C)."""
    n = D.shape[0]
    first = min(int(uniforms[0] * n), n - 1)
    med = [first]
    dist = D[:, first].copy()
    lab = np.zeros(n, dtype=np.int64)
    for c in range(1, k):
        cum = np.cumsum(dist * dist)
        if cum[-1] <= 0.0:
            pick = next(i for i in range(n) if i not in med)
        else:
            pick = min(int(np.searchsorted(cum, uniforms[c] * cum[-1], side="right")), n - 1)
            while dist[pick] <= 0.0 and pick > 0:
                pick -= 1
        med.append(pick)
        closer = (D[:, pick] < dist) | (np.arange(n) == pick)
        dist[closer] = D[closer, pick]
        lab[closer] = c
    med = np.array(med)
    for _ in range(max_iter):
        for c in range(k):
            seg = np.flatnonzero(lab == c)
            m = seg.size
            n_try = min(m, sample)
            cands = seg[(np.arange(n_try) * m) // n_try]
            costs = np.array([D[x, seg].max() for x in cands])
            med[c] = cands[int(np.argmin(costs))]  # first of the least cost
        cand = candidates_of(med)
        new = lab.copy()
        for i in range(n):
            cur = lab[i]
            best, bd = cur, D[i, med[cur]]
            for c in cand[cur]:
                if c >= 0 and c != cur and D[i, med[c]] < bd:
                    best, bd = c, D[i, med[c]]
            new[i], dist[i] = best, bd
        new[med] = np.arange(k)
        dist[med] = 0.0
        moved = int(np.sum(new != lab))
        lab = new
        if moved == 0:
            break
    return lab, med, dist
