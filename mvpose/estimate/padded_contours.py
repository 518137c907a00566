"""Exemplar contours laid out for fast chamfer sums on a padded distance transform (§3.4.3, §3.6.1).

The uni-directional chamfer of an exemplar at an anchor is the mean distance transform (DT) under
its contour points, a point off the image counting a fixed penalty.  Copying the DT into a buffer
with a border as wide as the largest exemplar, filled with the penalty, lets a kernel read every
point as ``buffer[base + dy * stride + dx]``: one precomputed linear offset per point and no
bounds test, the same sums.  :class:`PaddedContours` holds those offsets (per row stride), each
node's offset box (to send candidates that reach past the border to the bounds-checked path) and
pads DTs.  Used by the hierarchical matching and the exemplar-based verification.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from mvpose.estimate import _matching_kernels as _k


def offset_boxes(points: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(n_nodes, 4) int32 (min dx, max dx, min dy, max dy) of each node's contour offsets (0 for a node without)."""
    n = offsets.size - 1
    box = np.zeros((n, 4), np.int32)
    has = offsets[1:] > offsets[:-1]
    if points.size and has.any():
        start = offsets[:-1][has]
        for j, (col, fn) in enumerate(((0, np.minimum), (0, np.maximum), (1, np.minimum), (1, np.maximum))):
            box[has, j] = fn.reduceat(points[:, col], start)
    return np.ascontiguousarray(box)


class PaddedContours:
    """Contour offsets (px, int32, relative to the exemplar anchor) of every tree node, in CSR form.

    ``points`` (M, 2) (dx, dy), ``offsets`` (n_nodes + 1,): node n's points are
    ``points[offsets[n]:offsets[n+1]]``.  Thread-safe: the linear offsets are
    re-laid (under a lock) only when an image wider than the current stride comes.
    """

    def __init__(self, points: np.ndarray, offsets: np.ndarray):
        self.points = np.ascontiguousarray(points, dtype=np.int32)
        self.offsets = np.ascontiguousarray(offsets, dtype=np.int64)
        self.box = offset_boxes(self.points, self.offsets)
        self.pad = int(np.abs(self.points).max()) + 4 if self.points.size else 4
        self._lin = (0, np.zeros(0, np.int32))  # (stride, dy * stride + dx per point)
        self._lock = threading.Lock()

    @classmethod
    def from_tree(cls, tree, exemplar_size: tuple[int, int]) -> PaddedContours:
        """The contours of every node of ``tree`` relative to the anchor pixel (floor((w-1)/2), floor((h-1)/2))
        of its (w, h) px exemplars."""
        w, h = (int(s) for s in exemplar_size)
        anchor = np.array([math.floor((w - 1) / 2.0), math.floor((h - 1) / 2.0)], dtype=np.int32)
        return cls(np.asarray(tree.contour_points, dtype=np.int32) - anchor, tree.contour_offsets)

    @property
    def stride(self) -> int:
        """Row stride (px) of the current linear offsets (0 before the first image)."""
        return self._lin[0]

    def linear_offsets(self, width: int) -> tuple[int, np.ndarray]:
        """(stride >= width, contour offsets as dy * stride + dx)."""
        stride, lin = self._lin
        if stride < width:
            with self._lock:
                stride, lin = self._lin
                if stride < width:
                    stride = 64 * math.ceil(max(width, 256) / 64)
                    lin = np.ascontiguousarray(self.points[:, 1] * stride + self.points[:, 0], dtype=np.int32)
                    self._lin = (stride, lin)
        return stride, lin

    def padded(self, dt: np.ndarray, penalty: float) -> tuple[np.ndarray, int, np.ndarray]:
        """(flat float64 buffer, stride, linear offsets): ``dt`` (H, W) at (pad, pad), ``penalty`` around it."""
        h, w = dt.shape
        stride, lin = self.linear_offsets(w + 2 * self.pad)
        buf = np.empty((h + 2 * self.pad) * stride, dtype=np.float64)
        _k.pad_distance_transform(dt, self.pad, stride, float(penalty), buf)
        return buf, stride, lin
