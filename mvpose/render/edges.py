"""Silhouette edges and their distance transform (the chamfer images of §3.4.3 and §3.6.3).

``silhouette_edges`` marks the mask pixels that have a 4-neighbour outside
the mask (the inner boundary of the silhouette); ``distance_transform``
gives, per pixel, the Euclidean distance in pixels to the nearest edge pixel
(exact: Felzenszwalb & Huttenlocher's transform on integer squared distances,
:mod:`mvpose.render._distance_kernels`, so that a run gives the same result
every time; ``cv2.distanceTransform`` with ``DIST_MASK_PRECISE`` differs between
calls in the last float32 bit).  The chamfer distance of a point is then a
look-up into that image (eq. 11, :mod:`mvpose.render.chamfer`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from mvpose.render import _distance_kernels as _dk

_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
#: The kernel's look-up table of quantised distances, unused for float output.
_NO_TABLE = np.zeros(1, np.uint8)


def _mask_u8(mask, what: str = "mask") -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 2 or m.shape[0] < 1 or m.shape[1] < 1:
        raise ValueError(f"{what} must be a 2-D (H, W) image, got shape {m.shape}")
    if m.dtype == np.uint8:
        return np.ascontiguousarray(m)
    if m.dtype == np.bool_ or np.issubdtype(m.dtype, np.integer):
        return np.ascontiguousarray((m != 0).astype(np.uint8))
    raise ValueError(f"{what} must be a bool or integer image (nonzero = foreground), got {m.dtype}")


def silhouette_edges(mask, border_is_edge: bool = False) -> np.ndarray:
    """uint8 edge image (255 on edges, else 0) of a silhouette ``mask`` (nonzero = inside).

    An edge pixel is a mask pixel with at least one of its 4 neighbours
    outside the mask.  Pixels beyond the image border count as inside unless
    ``border_is_edge`` (a silhouette cut by the image border has no contour
    there by default).
    """
    m = _mask_u8(mask)
    inside = np.where(m != 0, np.uint8(255), np.uint8(0))
    border_value = 0 if border_is_edge else 255
    eroded = cv2.erode(inside, _CROSS, borderType=cv2.BORDER_CONSTANT, borderValue=border_value)
    return cv2.subtract(inside, eroded)


def distance_transform(edges, empty_value: float | None = None) -> np.ndarray:
    """float32 (H, W): Euclidean distance (px) from each pixel to the nearest edge pixel.

    ``edges`` : nonzero = edge pixel (as from :func:`silhouette_edges`).
    Without any edge pixel the image is filled with ``empty_value``
    (default: the image diagonal, a finite "far away" distance).
    """
    e = _mask_u8(edges, "edges")
    h, w = e.shape
    if not e.any():
        fill = math.hypot(w, h) if empty_value is None else float(empty_value)
        return np.full((h, w), fill, dtype=np.float32)
    out = np.empty((h, w), dtype=np.float32)
    _dk.edge_distance_transform(e, np.empty((h, w), np.int64), out, 0.0, 0.0, _NO_TABLE)
    return out
