"""Training observations of the pose-selection PDFs of eq. 6 (§3.5) from labelled images.

For each labelled image (a camera's edge image and distance transform at the
library scale, the correct leaf and the true anchor location) the
bi-directional chamfer distance O between the image and an exemplar placed
at an anchor location (x, y) is

    O = (D(exemplar -> image) + D(image -> exemplar)) / 2                 (px)

with D(a -> b) the mean of b's distance transform under a's points
(:func:`mvpose.library.exemplars.chamfer_pairs`, the measure the exemplar
tree is built with).  The image side is the window of the exemplar's size
whose anchor pixel lies at (x, y): its edge pixels and the distance
transform of the whole edge image (padded, so distances to edges just
outside the window count).  The exemplar side is the leaf's prototype pose
rendered by :class:`mvpose.library.exemplars.ExemplarRenderer` (contour
points and distance transform).

* s⁺: the correct leaf at the true anchor; the minimum over the 3 x 3 pixel
  neighbourhood of the rounded anchor (a detection at the finest grid
  γ_L = 1 px lands within half a pixel of it).
* s⁻: the best ``max_negatives`` other leaves detected by the hierarchical
  matcher (§3.4.3) on the image, at their detected locations, each labelled
  with its first-level ancestor (0 … |S_1| − 1) for the per-ancestor
  saliency PDFs of :class:`mvpose.models.selection_pdfs.SelectionPdfs`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mvpose.library.exemplars import ContourSet, ExemplarSet, chamfer_pairs
from mvpose.render.edges import distance_transform


@dataclass(frozen=True, eq=False)
class SelectionObservations:
    """Bi-directional chamfer observations (px): ``positive`` (P,), ``negative`` (N,) with
    ``negative_ancestor`` (N,) int64 first-level ancestor index of each incorrect exemplar."""

    positive: np.ndarray
    negative: np.ndarray
    negative_ancestor: np.ndarray

    @staticmethod
    def concatenate(parts) -> SelectionObservations:
        parts = list(parts)
        cat = lambda name, dt: (  # noqa: E731
            np.concatenate([getattr(p, name) for p in parts]).astype(dt) if parts else np.zeros(0, dt)
        )
        return SelectionObservations(
            cat("positive", np.float64), cat("negative", np.float64), cat("negative_ancestor", np.int64)
        )


class LeafExemplars:
    """Rendered exemplars (contours + DTs at library scale) of tree nodes' prototype poses, cached by node."""

    def __init__(self, tree, grid, renderer) -> None:
        self.tree = tree
        self.grid = grid
        self.renderer = renderer
        self._index: dict[int, int] = {}
        self._sets: list[ExemplarSet] = []
        self._set: ExemplarSet | None = None

    @property
    def image_size(self) -> tuple[int, int]:
        return self.renderer.image_size

    def first_level_ancestor(self, nodes) -> np.ndarray:
        """(K,) index (0 … |S_1| − 1) of the level-1 ancestor of each node (parent links)."""
        n = np.asarray(nodes, dtype=np.int64).copy()
        parent = np.asarray(self.tree.parent)
        for _ in range(self.tree.n_levels):
            up = parent[n]
            n = np.where(up >= 0, up, n)
        return n - int(self.tree.level_offsets[0])

    def lookup(self, nodes) -> tuple[ExemplarSet, np.ndarray]:
        """The cache's :class:`ExemplarSet` and the index of each node in it (missing ones rendered)."""
        nodes = np.asarray(nodes, dtype=np.int64).reshape(-1)
        missing = [int(v) for v in np.unique(nodes) if int(v) not in self._index]
        if missing:
            ids = np.asarray(self.tree.prototype)[np.array(missing)]
            new = self.renderer.exemplars(self.grid.poses(np.asarray(ids, dtype=np.int64)))
            base = sum(len(s) for s in self._sets)
            for k, v in enumerate(missing):
                self._index[v] = base + k
            self._sets.append(new)
            self._set = None
        if self._set is None:
            self._set = ExemplarSet.concatenate(self._sets) if len(self._sets) > 1 else self._sets[0]
            self._sets = [self._set]
        return self._set, np.array([self._index[int(v)] for v in nodes], dtype=np.int64)


def image_windows(edges: np.ndarray, xs, ys, size: tuple[int, int]) -> ExemplarSet:
    """Exemplar-sized windows of an edge image as an :class:`ExemplarSet` (edge pixels + distance transform).

    ``edges`` (H, W) nonzero = edge; window k has its anchor pixel
    (floor((w − 1)/2), floor((h − 1)/2)) at (xs[k], ys[k]) of ``edges``, as the
    matcher places exemplars.  Distances are to the nearest edge of the whole image.
    """
    w, h = size
    ax, ay = (w - 1) // 2, (h - 1) // 2
    e = np.asarray(edges) != 0
    pad = max(w, h)
    padded = np.zeros((e.shape[0] + 2 * pad, e.shape[1] + 2 * pad), dtype=np.uint8)
    padded[pad:-pad, pad:-pad] = e * np.uint8(255)
    dt_full = distance_transform(padded, empty_value=math.hypot(w, h))
    xs = np.asarray(xs, dtype=np.int64).reshape(-1)
    ys = np.asarray(ys, dtype=np.int64).reshape(-1)
    n = xs.size
    dts = np.empty((n, h, w), dtype=np.float32)
    counts = np.zeros(n, dtype=np.int64)
    pts = []
    for k in range(n):
        x0 = int(np.clip(xs[k] - ax + pad, 0, padded.shape[1] - w))
        y0 = int(np.clip(ys[k] - ay + pad, 0, padded.shape[0] - h))
        dts[k] = dt_full[y0 : y0 + h, x0 : x0 + w]
        r, c = np.nonzero(padded[y0 : y0 + h, x0 : x0 + w])
        pts.append(np.stack([c, r], axis=1).astype(np.int16))
        counts[k] = r.size
    off = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=off[1:])
    points = np.concatenate(pts) if pts else np.zeros((0, 2), np.int16)
    return ExemplarSet(ContourSet(off, points.reshape(-1, 2)), dts, 1.0)


def bidirectional_chamfer(edges, leaves: LeafExemplars, nodes, xs, ys) -> np.ndarray:
    """(K,) bi-directional chamfer distance (px) of tree nodes at anchor locations (xs, ys) of ``edges``."""
    nodes = np.asarray(nodes, dtype=np.int64).reshape(-1)
    if nodes.size == 0:
        return np.zeros(0)
    ex, idx = leaves.lookup(nodes)
    win = image_windows(edges, xs, ys, leaves.image_size)
    return chamfer_pairs(ex, idx, win, np.arange(nodes.size)).astype(np.float64)


def selection_observations(
    edges, leaves: LeafExemplars, leaf: int, anchor_xy, detections, max_negatives: int = 50
) -> SelectionObservations:
    """s⁺ and s⁻ observations of one labelled image (see the module docstring).

    ``anchor_xy`` : (2,) true anchor location (root pixel − root_frac); ``detections`` :
    a :class:`mvpose.estimate.hierarchical_matching.MatchResult` of the image (best first).
    """
    cx, cy = (round(float(v)) for v in anchor_xy)
    dx, dy = np.meshgrid(np.arange(-1, 2), np.arange(-1, 2))
    pos = bidirectional_chamfer(edges, leaves, np.full(9, int(leaf)), cx + dx.ravel(), cy + dy.ravel()).min()
    other = np.flatnonzero(np.asarray(detections.node) != int(leaf))[: int(max_negatives)]
    nodes = np.asarray(detections.node)[other]
    neg = bidirectional_chamfer(edges, leaves, nodes, np.asarray(detections.x)[other], np.asarray(detections.y)[other])
    return SelectionObservations(np.array([pos]), neg, leaves.first_level_ancestor(nodes))


__all__ = [
    "LeafExemplars",
    "SelectionObservations",
    "bidirectional_chamfer",
    "image_windows",
    "selection_observations",
]
