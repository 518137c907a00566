"""Numba kernels of the 2D pose exemplars (see :mod:`mvpose.library.exemplars`).

* :func:`render_exemplars` - per pose: orthographic z-buffer silhouette, its
  4-neighbour edge pixels, the exact Euclidean distance transform of the edges
  (Felzenszwalb & Huttenlocher 2012, two 1-D passes on squared distances) and
  the evenly subsampled contour points.
* chamfer kernels - mean distance-transform value under a contour (the
  uni-directional chamfer distance D(a -> b) of §3.4.2/§3.4.3) for blocks and
  lists of exemplar pairs, and the bi-directional mean of both directions.

Contour points are (x, y) = (column, row) int16 pixel coordinates; a
distance transform is indexed [row, column].  No kernel compiles at import.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mvpose.render._distance_kernels import edge_distance_transform, quantised_sqrt_table
from mvpose.render._raster_kernels import render_orthographic, render_orthographic_mask


@njit(cache=True, nogil=True)
def silhouette_edge_pixels(mask, bbox, edges, xs, ys):
    """Mark mask pixels with a 4-neighbour outside the mask (image border counts as inside).

    Fills ``edges`` (H, W) with 255/0 and the raster-order edge pixels into
    ``xs``, ``ys``; returns their number.  Only ``bbox`` (x0, y0, x1, y1) can
    hold foreground; ``edges`` must be zero outside it on entry.
    """
    h, w = mask.shape
    n = 0
    for r in range(bbox[1], bbox[3]):
        for c in range(bbox[0], bbox[2]):
            if mask[r, c] == 0:
                continue
            out = (
                (r > 0 and mask[r - 1, c] == 0)
                or (r < h - 1 and mask[r + 1, c] == 0)
                or (c > 0 and mask[r, c - 1] == 0)
                or (c < w - 1 and mask[r, c + 1] == 0)
            )
            if out:
                edges[r, c] = 255
                xs[n] = c
                ys[n] = r
                n += 1
    return n


@njit(cache=True, nogil=True)
def subsample_contour(xs, ys, n, max_points, stamp, pts_out):
    """Keep at most ``max_points`` of the n edge pixels, spread evenly over the contour.

    All pixels when n <= max_points; otherwise, for cell sizes s = 2, 3, ...,
    the first edge pixel (raster order) of every occupied s x s cell, with
    the smallest s that keeps at most ``max_points`` (a contour crossing a
    cell covers about s pixels, so the spacing is about s px everywhere).
    ``stamp`` is an int64 scratch of at least ceil(H/2)*ceil(W/2) cells.
    Returns the number of points written to ``pts_out`` (max_points, 2).
    """
    if n <= max_points:
        for i in range(n):
            pts_out[i, 0] = xs[i]
            pts_out[i, 1] = ys[i]
        return n
    xmax = 0
    for i in range(n):
        xmax = max(xmax, xs[i])
    s = 2
    while True:
        ncx = xmax // s + 1
        stamp[:] = 0
        k = 0
        for i in range(n):
            cell = (ys[i] // s) * ncx + xs[i] // s
            if stamp[cell] == 0:
                stamp[cell] = 1
                k += 1
        if k <= max_points:
            stamp[:] = 0
            k = 0
            for i in range(n):
                cell = (ys[i] // s) * ncx + xs[i] // s
                if stamp[cell] == 0:
                    stamp[cell] = 1
                    pts_out[k, 0] = xs[i]
                    pts_out[k, 1] = ys[i]
                    k += 1
            return k
        s += 1


@njit(cache=True, nogil=True)
def render_exemplars(
    local,
    vertex_part,
    triangles,
    triangle_part,
    edge_table,
    use_polygons,
    transforms,
    R,
    scale,
    cx,
    cy,
    max_points,
    q_per_px,
    empty_value,
    want_masks,
    want_dts,
    masks_out,
    dts_out,
    pts_out,
    counts_out,
):
    """Render N exemplars (transforms (N, P, 4, 4)) into masks/DTs (N, H, W) and contours.

    ``pts_out`` (N, max_points, 2) int16 and ``counts_out`` (N,) receive the
    subsampled contour of each pose.  ``masks_out``/``dts_out`` are written
    only when ``want_masks``/``want_dts`` (pass (1, H, W) dummies otherwise).
    ``use_polygons``: the silhouette from :func:`~mvpose.render._raster_kernels.render_orthographic_mask` (one
    polygon per convex part, ``edge_table`` = ``BodyMesh.edge_table``; the same pixels, no z-buffer).
    """
    h = masks_out.shape[1]
    w = masks_out.shape[2]
    mask = np.zeros((h, w), dtype=np.uint8)
    labels = np.full((h, w), -1, dtype=np.int8)
    depth = np.full((h, w), np.inf, dtype=np.float32)
    edges = np.zeros((h, w), dtype=np.uint8)
    g = np.empty((h, w), dtype=np.int64)
    old = np.zeros(4, dtype=np.int64)
    bbox = np.zeros(4, dtype=np.int64)
    xs = np.empty(h * w, dtype=np.int64)
    ys = np.empty(h * w, dtype=np.int64)
    stamp = np.zeros(((h + 1) // 2) * ((w + 1) // 2), dtype=np.int64)
    lut = quantised_sqrt_table((h - 1) * (h - 1) + (w - 1) * (w - 1) + 1 if q_per_px > 0.0 else 0, q_per_px)
    for i in range(transforms.shape[0]):
        if use_polygons:
            render_orthographic_mask(
                local, vertex_part, triangles, edge_table, transforms[i], R, scale, cx, cy, old, mask, bbox
            )
        else:
            render_orthographic(
                local, vertex_part, triangles, triangle_part, transforms[i], R, scale, cx, cy, old, mask, labels,
                depth, bbox,
            )  # fmt: skip
        for r in range(old[1], old[3]):  # clear last edges
            for c in range(old[0], old[2]):
                edges[r, c] = 0
        n = silhouette_edge_pixels(mask, bbox, edges, xs, ys)
        counts_out[i] = subsample_contour(xs, ys, n, max_points, stamp, pts_out[i])
        if want_masks:
            masks_out[i] = mask
        if want_dts:
            edge_distance_transform(edges, g, dts_out[i], q_per_px, empty_value, lut)
        old[:] = bbox


@njit(cache=True, nogil=True)
def _mean_under(offsets, points, a, dt, scale, empty_value):
    """Mean of dt[y, x] * scale over the contour points of exemplar a (empty contour: empty_value)."""
    s = 0.0
    lo = offsets[a]
    hi = offsets[a + 1]
    if hi <= lo:
        return empty_value
    h, w = dt.shape
    for k in range(lo, hi):
        x = min(max(np.int64(points[k, 0]), 0), w - 1)
        y = min(max(np.int64(points[k, 1]), 0), h - 1)
        s += dt[y, x]
    return s * scale / (hi - lo)


@njit(cache=True, nogil=True)
def linear_points(points, width, height, out):
    """out[k] = y * width + x of contour point k, clamped into the image (the element _mean_under reads)."""
    for k in range(points.shape[0]):
        x = min(max(np.int64(points[k, 0]), 0), width - 1)
        y = min(max(np.int64(points[k, 1]), 0), height - 1)
        out[k] = y * width + x


_CHECK_EVERY = 16  # contour points summed between two bound checks


@njit(cache=True, nogil=True)
def _half_bounded(offsets, lin, a, dt_flat, scale, empty_value, base, bound):
    """D(a -> b) of :func:`_mean_under` from linear points, with an early stop.

    ``dt_flat`` is DT_b flattened; ``base`` the other direction's distance
    already known (0 for the first).  Returns (D, stopped): when
    ``0.5 * (base + partial mean) > bound`` for a partial sum the sum stops
    and D is that partial mean.  Partial sums of non-negative values and
    correctly rounded products are monotone, so a stop implies that the
    finished bi-directional distance 0.5 * (base + D) would exceed ``bound``
    too; without a stop D is bit-identical to :func:`_mean_under`.
    """
    lo = offsets[a]
    hi = offsets[a + 1]
    if hi <= lo:
        return empty_value, False
    n = hi - lo
    s = 0.0
    k = lo
    while k < hi:
        e = min(k + _CHECK_EVERY, hi)
        for t in range(k, e):
            s += dt_flat[lin[t]]
        k = e
        if k < hi:
            part = s * scale / n
            if 0.5 * (base + part) > bound:
                return part, True
    return s * scale / n, False


@njit(cache=True, nogil=True)
def symmetric_bounded(off_a, lin_a, dts_a, scale_a, a, off_b, lin_b, dts_b, scale_b, b, empty_value, bound):
    """(D(a -> b) + D(b -> a)) / 2 from linear points and flattened DTs (N, H*W).

    Bit-identical to the bi-directional distance of :func:`symmetric_pairs`
    whenever that is <= ``bound``; otherwise some value > ``bound`` (the sums
    stop as soon as the result cannot come back under it).  ``bound = inf``
    always finishes.
    """
    d1, stop = _half_bounded(off_a, lin_a, a, dts_b[b], scale_b, empty_value, 0.0, bound)
    if stop or 0.5 * d1 > bound:
        return 0.5 * d1
    d2, stop = _half_bounded(off_b, lin_b, b, dts_a[a], scale_a, empty_value, d1, bound)
    return 0.5 * (d1 + d2)


@njit(cache=True, nogil=True)
def directed_block(offsets_a, points_a, ia, dts_b, ib, scale_b, empty_value, out):
    """out[r, c] = D(ia[r] -> ib[c]): mean of DT_b under the contour of a (uni-directional chamfer)."""
    for r in range(ia.shape[0]):
        for c in range(ib.shape[0]):
            out[r, c] = _mean_under(offsets_a, points_a, ia[r], dts_b[ib[c]], scale_b, empty_value)


@njit(cache=True, nogil=True)
def symmetric_block(offsets_a, points_a, dts_a, scale_a, ia, offsets_b, points_b, dts_b, scale_b, ib, empty, out):
    """out[r, c] = (D(a -> b) + D(b -> a)) / 2 for a = ia[r] of set A, b = ib[c] of set B."""
    for r in range(ia.shape[0]):
        a = ia[r]
        for c in range(ib.shape[0]):
            b = ib[c]
            d1 = _mean_under(offsets_a, points_a, a, dts_b[b], scale_b, empty)
            d2 = _mean_under(offsets_b, points_b, b, dts_a[a], scale_a, empty)
            out[r, c] = 0.5 * (d1 + d2)


@njit(cache=True, nogil=True)
def symmetric_pairs(offsets_a, points_a, dts_a, scale_a, ia, offsets_b, points_b, dts_b, scale_b, ib, empty, out):
    """out[k] = (D(ia[k] -> ib[k]) + D(ib[k] -> ia[k])) / 2 (a of set A, b of set B)."""
    for k in range(ia.shape[0]):
        a = ia[k]
        b = ib[k]
        d1 = _mean_under(offsets_a, points_a, a, dts_b[b], scale_b, empty)
        d2 = _mean_under(offsets_b, points_b, b, dts_a[a], scale_a, empty)
        out[k] = 0.5 * (d1 + d2)
