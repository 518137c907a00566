"""Hierarchical Bayesian 2D pose exemplar matching: hypothesis generation of §3.4.3 (Gavrila 2007).

Input: a distance transform ``dt`` (H, W) float32 of the foreground edges
at the library scale (px; see :mod:`mvpose.estimate.camera_relative`) and a
region of interest ``roi = (x0, y0, x1, y1)`` (px, inclusive) of the root
locations to search.  Geometry: the exemplar images are ``(w, h)`` px with
the root at ((w - 1)/2, (h - 1)/2); the matcher places an exemplar by its
*anchor* pixel (ax, ay) = (floor((w - 1)/2), floor((h - 1)/2)), so a match
at integer location (x, y) puts the root at (x + fx, y + fy), fx = (w - 1)/2 - ax
(:meth:`MatchResult.root_xy`).

Traversal (§3.4.3):

1. level 1: every node at every location of the uniform grid γ_1 over the ROI;
2. the observation O_l of a candidate (node, location) is the uni-directional
   chamfer distance: the mean of ``dt`` under the node's contour points
   (integer pixels, no interpolation; a point off the image counts
   ``outside_penalty_px``);
3. the posterior p(s_l+ | O_1:l) of eq. 5 with trained likelihoods
   (:class:`mvpose.models.matching_likelihoods.MatchingLikelihoods`); search
   continues below candidates with posterior >= τ_l;
4. the children of a surviving candidate are matched at the locations of the
   finer grid γ_{l+1} within ±γ_l/2 of the parent location (per axis:
   k γ_{l+1} with |k γ_{l+1}| <= γ_l/2); a (child, location) reached from two
   neighbouring parent locations is kept once, with the better parent;
5. the survivors at the leaf level are the detections; non-maximum
   suppression removes, per leaf, lower-ranked matches within u_PosHyp px in
   x and y.

Without a likelihood model (``likelihoods=None``) the fallback is a plain
threshold on the chamfer distance: a candidate survives level l when
O_l <= ``fallback_max_chamfer_px[l-1]``; posteriors are NaN and detections
are ranked by -O_L.  The default thresholds fall linearly from 5 px at the
top level to 2.5 px at the leaves (coarser grids and prototypes match less
closely).

Every step runs as one batched numba kernel over the candidate list
(:mod:`mvpose.estimate._matching_kernels`); ``max_candidates`` bounds the
candidates kept per level (the best by posterior, or by O in the fallback), one number for every
level or one per level.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from mvpose.estimate import _matching_kernels as _k
from mvpose.estimate.padded_contours import PaddedContours
from mvpose.thread_jobs import ChunkPool, map_in_threads

if TYPE_CHECKING:
    from mvpose.library.exemplar_tree import ExemplarTree
    from mvpose.models.matching_likelihoods import MatchingLikelihoods

DEFAULT_OUTSIDE_PENALTY_PX = 20.0


@dataclass(frozen=True, eq=False)
class MatchResult:
    """Detections of one image (K of them), best first.

    node : (K,) int64 leaf node ids of the exemplar tree.
    x, y : (K,) int32 anchor location (library-scale px of the distance transform).
    posterior : (K,) float64 p(s_L+ | O_1:L) of eq. 5 (NaN in the fallback).
    chamfer : (K,) float32 O_L, uni-directional chamfer distance (px).
    root_frac : (2,) root position relative to the anchor (px); see :meth:`root_xy`.
    n_candidates, n_survivors : (L,) candidates matched and kept at each level.
    seconds : wall time of the traversal (s).
    """

    node: np.ndarray
    x: np.ndarray
    y: np.ndarray
    posterior: np.ndarray
    chamfer: np.ndarray
    root_frac: np.ndarray
    n_candidates: np.ndarray
    n_survivors: np.ndarray
    seconds: float = 0.0

    def __len__(self) -> int:
        return int(self.node.size)

    def root_xy(self) -> np.ndarray:
        """(K, 2) float64 root pixel (x, y) of each detection, library scale."""
        return np.stack([self.x + self.root_frac[0], self.y + self.root_frac[1]], axis=1).astype(np.float64)

    @property
    def n_matches(self) -> int:
        """Chamfer evaluations made by the traversal."""
        return int(self.n_candidates.sum())


def level_shifts(coarse_px: int, fine_px: int) -> np.ndarray:
    """(n,) int32 offsets k * fine_px with |k * fine_px| <= coarse_px / 2 (the vicinity of a parent location)."""
    k = math.floor(coarse_px / 2.0 / fine_px)
    return (np.arange(-k, k + 1) * int(fine_px)).astype(np.int32)


def grid_locations(roi, step_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Anchor locations (x, y) int32 of the uniform grid ``step_px`` over ``roi`` (x0, y0, x1, y1) inclusive."""
    x0, y0, x1, y1 = (round(v) for v in roi)
    xs = np.arange(x0, x1 + 1, int(step_px), dtype=np.int32)
    ys = np.arange(y0, y1 + 1, int(step_px), dtype=np.int32)
    gx, gy = np.meshgrid(xs, ys)
    return gx.ravel(), gy.ravel()


@dataclass
class _Level:
    """Candidates of one level (arrays of equal length)."""

    node: np.ndarray
    x: np.ndarray
    y: np.ndarray
    obs: np.ndarray
    post: np.ndarray
    parent: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


class HierarchicalMatcher:
    """Tree traversal of §3.4.3 over an :class:`ExemplarTree` (see the module docstring).

    ``exemplar_size`` : (w, h) px of the library's exemplar images.
    ``grid_px``, ``tau`` : γ_l and τ_l for l = 1 ... L (at least L values; extra ones are ignored).
    ``u_pos_hyp_px`` : NMS radius (px).  ``likelihoods`` : trained model or None (fallback).
    """

    def __init__(
        self,
        tree: ExemplarTree,
        exemplar_size: tuple[int, int],
        grid_px,
        tau,
        u_pos_hyp_px: float = 2.0,
        likelihoods: MatchingLikelihoods | None = None,
        *,
        outside_penalty_px: float = DEFAULT_OUTSIDE_PENALTY_PX,
        fallback_max_chamfer_px=None,
        max_candidates: int | Sequence[int] = 2_000_000,
    ) -> None:
        n_levels = tree.n_levels
        grid = [int(g) for g in grid_px]
        taus = [float(t) for t in tau]
        if len(grid) < n_levels or len(taus) < n_levels:
            raise ValueError(
                f"the exemplar tree has {n_levels} levels but matching.grid_px has {len(grid)} and matching.tau "
                f"{len(taus)} values; give one value per tree level"
            )
        if any(g < 1 for g in grid):
            raise ValueError(f"matching.grid_px must be >= 1 px, got {grid}")
        self.tree = tree
        self.grid_px = tuple(grid[:n_levels])
        self.tau = tuple(taus[:n_levels])
        self.u_pos_hyp_px = float(u_pos_hyp_px)
        self.outside_penalty_px = float(outside_penalty_px)
        # One beam for every level, or one per level (``level_caps``, each also under ``max_candidates``).
        if isinstance(max_candidates, int | np.integer):
            self.level_caps: tuple[int, ...] | None = None
            self.max_candidates = int(max_candidates)
        else:
            caps = [int(c) for c in max_candidates]
            if len(caps) < n_levels or min(caps) < 1:
                raise ValueError(
                    f"the exemplar tree has {n_levels} levels: matching.max_survivors_per_level needs one number "
                    f"(>= 1) for every level or one per level, got {caps}"
                )
            self.level_caps = tuple(caps[:n_levels])
            self.max_candidates = max(self.level_caps)
        if likelihoods is not None and likelihoods.n_levels != n_levels:
            raise ValueError(
                f"the matching likelihoods were trained for {likelihoods.n_levels} tree levels, the tree has {n_levels}"
            )
        self.likelihoods = likelihoods
        if fallback_max_chamfer_px is None:
            fallback_max_chamfer_px = np.linspace(5.0, 2.5, n_levels) if n_levels > 1 else [2.5]
        fb = [float(v) for v in fallback_max_chamfer_px]
        if len(fb) < n_levels:
            raise ValueError(f"fallback_max_chamfer_px needs {n_levels} values (one per level), got {len(fb)}")
        self.fallback_max_chamfer_px = tuple(fb[:n_levels])
        w, h = (int(s) for s in exemplar_size)
        cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
        ax, ay = math.floor(cx), math.floor(cy)
        self.root_frac = np.array([cx - ax, cy - ay])
        self.contours = PaddedContours.from_tree(tree, (w, h))
        self._first_child = np.ascontiguousarray(tree.first_child, dtype=np.int64)
        self._n_children = np.ascontiguousarray(tree.n_children, dtype=np.int64)
        # Children laid out in parent order (first_child ascending with the node id): the fast de-duplication applies.
        fc = self._first_child[self._n_children > 0]
        self._children_ascending = bool(np.all(np.diff(fc) > 0))
        self._shifts = [level_shifts(self.grid_px[lev - 1], self.grid_px[lev]) for lev in range(1, n_levels)]

    def with_likelihoods(self, likelihoods: MatchingLikelihoods | None, tau=None) -> HierarchicalMatcher:
        """The same matcher with another likelihood model (and optionally other τ_l)."""
        if likelihoods is not None and likelihoods.n_levels != self.tree.n_levels:
            raise ValueError(
                f"the matching likelihoods were trained for {likelihoods.n_levels} tree levels, "
                f"the tree has {self.tree.n_levels}"
            )
        other = copy.copy(self)
        other.likelihoods = likelihoods
        if tau is not None:
            t = [float(v) for v in tau]
            if len(t) < self.tree.n_levels:
                raise ValueError(f"tau needs {self.tree.n_levels} values (one per level), got {len(t)}")
            other.tau = tuple(t[: self.tree.n_levels])
        return other

    # -- building blocks (also used by training) ---------------------------------
    def chamfer(self, dt: np.ndarray, nodes, xs, ys, padded=None, pool=None) -> np.ndarray:
        """(K,) float64 O of candidates (nodes, xs, ys) on ``dt`` (validated float32 (H, W)).

        Reads a copy of ``dt`` padded by the exemplar extent, with the outside penalty in the
        border, through precomputed linear contour offsets: no bounds test per point, the same sums.
        ``padded`` : that copy, ``self.contours.padded(dt, self.outside_penalty_px)``, when the caller
        scores several candidate lists on one ``dt`` (made here otherwise).  ``pool`` : a
        :class:`~mvpose.thread_jobs.ChunkPool` that scores long lists in chunks side by side (each
        candidate's sum is the same).
        """
        nodes = np.ascontiguousarray(nodes, dtype=np.int64)
        xs = np.ascontiguousarray(xs, dtype=np.int32)
        ys = np.ascontiguousarray(ys, dtype=np.int32)
        out = np.empty(nodes.size, dtype=np.float64)
        c = self.contours
        padded, stride, lin = c.padded(dt, self.outside_penalty_px) if padded is None else padded

        def part(a: int, b: int) -> None:
            _k.chamfer_candidates_padded(
                dt, padded, c.pad, stride, lin, c.box, c.offsets, c.points, nodes[a:b], xs[a:b], ys[a:b],
                self.outside_penalty_px, out[a:b],
            )  # fmt: skip

        if pool is None:
            part(0, nodes.size)
        else:
            pool.run(part, nodes.size)
        return out

    def level1_candidates(self, roi) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All (node, x, y) of level 1 on the grid γ_1 over ``roi``."""
        gx, gy = grid_locations(roi, self.grid_px[0])
        lo, hi = int(self.tree.level_offsets[0]), int(self.tree.level_offsets[1])
        nodes = np.repeat(np.arange(lo, hi, dtype=np.int64), gx.size)
        return nodes, np.tile(gx, hi - lo), np.tile(gy, hi - lo)

    def children_of(self, level: int, nodes, xs, ys) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Children (node, x, y, parent index) of candidates at ``level`` (1-based) on the grid γ_{level+1}."""
        nodes = np.ascontiguousarray(nodes, dtype=np.int64)
        shift = self._shifts[level - 1]
        m = _k.count_children(nodes, self._n_children, shift.size * shift.size)
        out_n = np.empty(m, np.int64)
        out_x = np.empty(m, np.int32)
        out_y = np.empty(m, np.int32)
        out_p = np.empty(m, np.int64)
        _k.expand_children(
            nodes, np.ascontiguousarray(xs, dtype=np.int32), np.ascontiguousarray(ys, dtype=np.int32),
            self._first_child, self._n_children, shift, out_n, out_x, out_y, out_p,
        )  # fmt: skip
        return out_n, out_x, out_y, out_p

    def unique_children(self, level: int, nodes, xs, ys, parent_score):
        """Children (node, x, y, parent index) of candidates at ``level``, each (child, x, y) once.

        A (child, location) reached from several parents (neighbouring locations of one parent node)
        keeps the parent with the best ``parent_score``; the candidates come ordered by (child, y, x).
        """
        nodes = np.ascontiguousarray(nodes, dtype=np.int64)
        if nodes.size == 0 or not self._children_ascending:
            cn, cx, cy, cp = self.children_of(level, nodes, xs, ys)
            return _unique_candidates(cn, cx, cy, cp, np.asarray(parent_score, np.float64))
        xs = np.ascontiguousarray(xs, dtype=np.int32)
        ys = np.ascontiguousarray(ys, dtype=np.int32)
        shift = self._shifts[level - 1]
        order = np.ascontiguousarray(np.argsort(nodes, kind="stable"), dtype=np.int64)
        sorted_nodes = nodes[order]
        group_start = np.flatnonzero(np.r_[True, sorted_nodes[1:] != sorted_nodes[:-1], True]).astype(np.int64)
        x0 = int(xs.min()) + int(shift.min())
        y0 = int(ys.min()) + int(shift.min())
        wx = int(xs.max()) + int(shift.max()) - x0 + 1
        wy = int(ys.max()) + int(shift.max()) - y0 + 1
        m = _k.count_children(nodes, self._n_children, shift.size * shift.size)
        out_n = np.empty(m, np.int64)
        out_x = np.empty(m, np.int32)
        out_y = np.empty(m, np.int32)
        out_p = np.empty(m, np.int64)
        n = _k.expand_unique_children(
            nodes, order, group_start, xs, ys, np.ascontiguousarray(parent_score, dtype=np.float64), self._first_child,
            self._n_children, shift, x0, y0, wx, wy, out_n, out_x, out_y, out_p,
        )  # fmt: skip
        return out_n[:n], out_x[:n], out_y[:n], out_p[:n]

    def posterior(self, level: int, obs, parent_obs=None, parent_post=None) -> np.ndarray:
        """Eq. 5 at ``level`` (1-based) for observations ``obs`` (needs a likelihood model)."""
        lk = self.likelihoods
        if lk is None:
            raise ValueError("posterior needs trained matching likelihoods")
        obs = np.ascontiguousarray(obs, dtype=np.float64)
        out = np.empty(obs.size, dtype=np.float64)
        if level == 1:
            _k.posterior_level1(obs, lk.prior_level1, lk.level1_pos, lk.level1_neg, lk.bin_width_px, out)
        else:
            _k.posterior_level(
                obs, np.ascontiguousarray(parent_obs, dtype=np.float64),
                np.ascontiguousarray(parent_post, dtype=np.float64), float(lk.p_plus_given_plus[level - 1]),
                lk.trans_pp[level - 2], lk.trans_mp[level - 2], lk.trans_mm[level - 2], lk.bin_width_px, out,
            )  # fmt: skip
        return out

    # -- traversal ------------------------------------------------------------
    def _survivors(self, level: int, cand: _Level) -> np.ndarray:
        if self.likelihoods is None:
            keep = cand.obs <= self.fallback_max_chamfer_px[level - 1]
            score = -cand.obs
        else:
            keep = cand.post >= self.tau[level - 1]
            score = cand.post
        idx = np.flatnonzero(keep)
        cap = int(self.max_candidates)
        if self.level_caps is not None:
            cap = min(cap, self.level_caps[level - 1])
        if idx.size > cap:
            idx = idx[top_k_indices(score[idx], cap)]
        return idx

    def match(self, dt, roi, pool=None) -> MatchResult:
        """Detections (leaf, location, posterior, O_L) of the exemplar tree in ``dt`` over ``roi``.

        ``pool`` : a thread pool for the chamfer sums of long candidate lists (see :meth:`chamfer`).
        """
        t0 = time.perf_counter()
        dt = _check_dt(dt)
        roi = _check_roi(roi)
        n_levels = self.tree.n_levels
        n_cand = np.zeros(n_levels, np.int64)
        n_surv = np.zeros(n_levels, np.int64)
        nodes, xs, ys = self.level1_candidates(roi)
        padded = self.contours.padded(dt, self.outside_penalty_px)  # once for all levels
        obs = self.chamfer(dt, nodes, xs, ys, padded, pool)
        post = self.posterior(1, obs) if self.likelihoods is not None else np.full(obs.size, np.nan)
        cand = _Level(nodes, xs, ys, obs, post)
        for level in range(1, n_levels + 1):
            n_cand[level - 1] = cand.node.size
            keep = self._survivors(level, cand)
            n_surv[level - 1] = keep.size
            cand = _Level(cand.node[keep], cand.x[keep], cand.y[keep], cand.obs[keep], cand.post[keep])
            if level == n_levels or keep.size == 0:
                break
            parent_score = cand.post if self.likelihoods is not None else -cand.obs
            cn, cx, cy, cp = self.unique_children(level, cand.node, cand.x, cand.y, parent_score)
            obs = self.chamfer(dt, cn, cx, cy, padded, pool)
            if self.likelihoods is not None:
                post = self.posterior(level + 1, obs, cand.obs[cp], cand.post[cp])
            else:
                post = np.full(obs.size, np.nan)
            cand = _Level(cn, cx, cy, obs, post, cp)
        if n_surv[-1] == 0 or cand.node.size == 0 or self.tree.level[cand.node[0]] != n_levels:
            cand = _Level(np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0), np.zeros(0))
        score = cand.post if self.likelihoods is not None else -cand.obs
        keep = non_maximum_suppression(cand.node, cand.x, cand.y, score, self.u_pos_hyp_px)
        keep = keep[np.argsort(-score[keep], kind="stable")]
        return MatchResult(
            cand.node[keep], cand.x[keep], cand.y[keep], cand.post[keep], cand.obs[keep].astype(np.float32),
            self.root_frac.copy(), n_cand, n_surv, time.perf_counter() - t0,
        )  # fmt: skip

    def match_cameras(self, dts, rois, n_jobs: int = 1) -> list[MatchResult]:
        """:meth:`match` per camera; ``n_jobs`` > 1 runs cameras in threads (the kernels release the GIL).

        The long chamfer lists are also cut into chunks on a second pool of ``n_jobs`` threads, so the
        cores stay busy when fewer cameras than threads are left (3 cameras on 2 threads).
        """
        pairs = list(zip(dts, rois, strict=True))
        if n_jobs <= 1:
            return [self.match(d, r) for d, r in pairs]
        with ChunkPool(n_jobs) as kernels:
            return map_in_threads(lambda p: self.match(*p, kernels), pairs, n_jobs)


def _check_dt(dt) -> np.ndarray:
    a = np.asarray(dt)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"dt must be a 2-D (H, W) distance transform in px at library scale, got shape {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    if not np.isfinite(a).all():
        raise ValueError("dt must be finite (fill pixels without edges with a large distance)")
    return a


def _check_roi(roi) -> tuple[int, int, int, int]:
    r = np.asarray(roi, dtype=np.float64).reshape(-1)
    if r.size != 4 or not np.isfinite(r).all() or r[2] < r[0] or r[3] < r[1]:
        raise ValueError(f"roi must be (x0, y0, x1, y1) px with x1 >= x0 and y1 >= y0, got {roi}")
    return tuple(round(v) for v in r)


def top_k_indices(score: np.ndarray, k: int) -> np.ndarray:
    """Ascending indices of the ``k`` highest scores, ties going to the lower index (a stable sort's choice).

    Linear time (a partition) instead of sorting every candidate; same set as
    ``np.sort(np.argsort(-score, kind="stable")[:k])``.
    """
    n = score.size
    if k <= 0:
        return np.zeros(0, np.int64)
    if k >= n:
        return np.arange(n)
    kth = np.partition(score, n - k)[n - k]  # the k-th highest score
    chosen = score > kth
    need = k - int(np.count_nonzero(chosen))
    if need > 0:
        chosen[np.flatnonzero(score == kth)[:need]] = True
    return np.flatnonzero(chosen)  # ascending without a sort


def _unique_candidates(nodes, xs, ys, parents, parent_score):
    """Drop repeated (node, x, y), keeping the one whose parent scores best."""
    if nodes.size == 0:
        return nodes, xs, ys, parents
    x0, y0 = int(xs.min()), int(ys.min())
    wx = int(xs.max()) - x0 + 1
    wy = int(ys.max()) - y0 + 1
    key = (nodes * wy + (ys - y0)) * wx + (xs - x0)
    order = np.lexsort((-parent_score[parents], key))
    ks = key[order]
    first = np.ones(ks.size, dtype=bool)
    first[1:] = ks[1:] != ks[:-1]
    sel = order[first]
    return nodes[sel], xs[sel], ys[sel], parents[sel]


def non_maximum_suppression(nodes, xs, ys, score, radius_px: float) -> np.ndarray:
    """Indices of candidates kept by per-node greedy NMS (within ``radius_px`` in x and y, higher score wins)."""
    nodes = np.ascontiguousarray(nodes, dtype=np.int64)
    if nodes.size == 0:
        return np.zeros(0, np.int64)
    score = np.ascontiguousarray(score, dtype=np.float64)
    order = np.empty(nodes.size, np.int64)
    # The traversal's candidates come grouped by node: sorting within groups is enough (same order).
    if not _k.order_within_nodes(nodes, score, order):
        order = np.ascontiguousarray(np.lexsort((-score, nodes)), dtype=np.int64)
    keep = np.zeros(nodes.size, dtype=np.bool_)
    # Pixel locations: stamping the suppressed squares is linear in the candidates (same decisions).
    _k.suppress_per_node_stamped(
        order, nodes, np.ascontiguousarray(xs, dtype=np.int64), np.ascontiguousarray(ys, dtype=np.int64),
        float(radius_px), keep,
    )  # fmt: skip
    return np.flatnonzero(keep)


def matcher_from_library(lib, config, *, likelihoods=None, **options) -> HierarchicalMatcher:
    """A matcher over an opened library file (``tree`` section, exemplar size from its configuration).

    ``config`` : :class:`mvpose.estimate.estimate_config.MatchingConfig`.  The
    trained likelihoods are read from the library's ``matching`` section when
    it has one and ``likelihoods`` is None.
    """
    tree = lib.exemplar_tree()
    ex = lib.config["exemplars"]
    if likelihoods is None:
        from mvpose.models.matching_likelihoods import MatchingLikelihoods

        if lib.has("matching"):
            likelihoods = MatchingLikelihoods.from_arrays(lib.arrays("matching"))
        elif lib.has("models"):  # written by `mvpose train`: flat names "matching.<key>"
            models = lib.arrays("models")
            sub = {k.split(".", 1)[1]: np.asarray(v) for k, v in models.items() if k.startswith("matching.")}
            if sub:
                likelihoods = MatchingLikelihoods.from_arrays(sub)
    tau = config.tau
    if likelihoods is not None and config.use_trained_tau:
        q = float(getattr(config, "survival_quantile", 0.0))
        trained = likelihoods.tau_for(q) if q > 0.0 else likelihoods.tau_trained
        tau = tuple(float(t) for t in trained)
    options.setdefault("max_candidates", config.max_survivors_per_level)
    return HierarchicalMatcher(
        tree, (int(ex["width_px"]), int(ex["height_px"])), config.grid_px, tau, config.u_pos_hyp_px,
        likelihoods, **options,
    )  # fmt: skip
