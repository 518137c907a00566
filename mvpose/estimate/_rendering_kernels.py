"""Numba kernels of rendering-based verification (§3.6.2): bi-directional chamfer of one rendered silhouette.

All coordinates are integer pixels; pixel (row i, column j) has its centre
at (x, y) = (j, i) (OpenCV).  A rendered silhouette lives in a *render
region* of the observing camera's image whose top-left pixel is (ox, oy);
the image features (edge points, distance transform) live in that camera's
pixels as well, the DT covering the box ``roi`` only.  No kernel compiles at
import time.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mvpose.render._raster_kernels import render_perspective, render_perspective_mask


@njit(cache=True, nogil=True)
def rendered_edge_points(mask, bx0, by0, bx1, by1, cut_left, cut_top, cut_right, cut_bottom, out):
    """Edge pixels (x, y) of ``mask`` (H, W uint8, nonzero inside) inside its box [bx0, bx1) x [by0, by1).

    A mask pixel is an edge pixel when one of its 4 neighbours is outside the
    mask (as :func:`mvpose.render.edges.silhouette_edges`).  A neighbour
    beyond the mask's border counts as outside when that border is a cut
    (``cut_*`` true: the region was cropped from a larger image there) and
    as inside when it is the image's own border.  Writes the points into
    ``out`` (M, 2) int32 (M >= box area suffices) and returns their number.
    """
    h, w = mask.shape
    n = 0
    for i in range(by0, by1):
        for j in range(bx0, bx1):
            if mask[i, j] == 0:
                continue
            edge = False
            if j == 0:
                edge = cut_left
            elif mask[i, j - 1] == 0:
                edge = True
            if not edge:
                if j == w - 1:
                    edge = cut_right
                elif mask[i, j + 1] == 0:
                    edge = True
            if not edge:
                if i == 0:
                    edge = cut_top
                elif mask[i - 1, j] == 0:
                    edge = True
            if not edge:
                if i == h - 1:
                    edge = cut_bottom
                elif mask[i + 1, j] == 0:
                    edge = True
            if edge:
                out[n, 0] = j
                out[n, 1] = i
                n += 1
    return n


@njit(cache=True, nogil=True)
def image_dt_lookup(dt, rx0, ry0, x, y):
    """Distance (px) from camera pixel (x, y) to the nearest image edge, from ``dt`` covering the box at (rx0, ry0).

    Inside the box this is the DT value; outside, the DT at the nearest box
    pixel plus the Euclidean distance to it (an upper bound of the exact
    distance within one box-distance of it, exact when the nearest edge lies
    along the same line).
    """
    h, w = dt.shape
    u = x - rx0
    v = y - ry0
    cu = min(max(u, 0), w - 1)
    cv = min(max(v, 0), h - 1)
    d = float(dt[cv, cu])
    if cu != u or cv != v:
        d += math.sqrt(float((u - cu) * (u - cu) + (v - cv) * (v - cv)))
    return d


@njit(cache=True, nogil=True)
def row_starts(points, n_points, by0, bh, out):
    """out (bh + 1,): start of each row by0 + r in ``points`` (sorted by row, then column), out[bh] = n_points."""
    k = 0
    for r in range(bh):
        while k < n_points and points[k, 1] < by0 + r:
            k += 1
        out[r] = k
    out[bh] = n_points


@njit(cache=True, nogil=True)
def nearest_point_distance(points, starts, by0, bh, qx, qy, cap=np.inf):
    """Exact Euclidean distance (px) from (qx, qy) to the nearest of ``points`` grouped by :func:`row_starts`,
    or ``cap`` when none lies nearer than ``cap``.

    Rows are visited outwards from the query's row and the search stops once
    the row offset alone exceeds the best distance (or ``cap``); within a row
    the nearest column is found by bisection.  Returns ``cap`` (inf by
    default) when there is no point.
    """
    best = cap * cap
    r0 = qy - by0
    dy = 0
    while True:
        if float(dy * dy) >= best:
            break
        lo_row = r0 - dy
        hi_row = r0 + dy
        if lo_row < 0 and hi_row >= bh:
            break
        for side in range(2):
            if side == 1 and dy == 0:
                break
            r = lo_row if side == 0 else hi_row
            if r < 0 or r >= bh:
                continue
            a = starts[r]
            b = starts[r + 1]
            if a == b:
                continue
            # first point of the row with x >= qx
            lo = a
            hi = b
            while lo < hi:
                mid = (lo + hi) // 2
                if points[mid, 0] < qx:
                    lo = mid + 1
                else:
                    hi = mid
            for k in (lo - 1, lo):
                if a <= k < b:
                    dx = points[k, 0] - qx
                    d = float(dx * dx + dy * dy)
                    if d < best:
                        best = d
        dy += 1
    return math.sqrt(best)


@njit(cache=True, nogil=True)
def rendered_chamfer(
    mask,
    bx0,
    by0,
    bx1,
    by1,
    ox,
    oy,
    cut_left,
    cut_top,
    cut_right,
    cut_bottom,
    dt,
    rx0,
    ry0,
    image_edges,
    margin,
    edge_buf,
    cap=np.inf,
):
    """Both directed chamfer means of one rendered silhouette against one camera's image edges.

    mask (H, W) uint8: the rendering of the render region whose pixel (0, 0)
    is camera pixel (ox, oy); [bx0, bx1) x [by0, by1) its bounding box
    (region pixels); cut_*: region borders that are cuts of the image;
    dt: image distance transform (px) covering the camera box at (rx0, ry0);
    image_edges (E, 2) int32: image edge pixels (x, y) in camera pixels;
    margin: px added around the box to collect image edge points;
    edge_buf (M, 2) int32 scratch of at least the box area; cap: px at
    which each pixel's distance is truncated, in both directions (inf: the
    plain chamfer).

    Returns (d_rendered_to_image, n_rendered, d_image_to_rendered, n_image):
    the mean image-DT value over the rendered edge pixels, and the mean
    exact distance from the image edge pixels inside box ± margin to the
    nearest rendered edge pixel (both px; 0 with a count of 0 when there is
    nothing).  No distance image of the rendering is built: the rendered
    edge pixels come out sorted by row, and each query searches rows
    outwards from its own (:func:`nearest_point_distance`).
    """
    n_r = rendered_edge_points(mask, bx0, by0, bx1, by1, cut_left, cut_top, cut_right, cut_bottom, edge_buf)
    if n_r == 0:
        return 0.0, 0, 0.0, 0
    s_ri = 0.0
    for k in range(n_r):
        s_ri += min(image_dt_lookup(dt, rx0, ry0, edge_buf[k, 0] + ox, edge_buf[k, 1] + oy), cap)
    # Image -> rendered: image edge pixels inside the box ± margin (region pixels), nearest rendered edge pixel.
    bh = by1 - by0
    starts = np.empty(bh + 1, np.int64)
    row_starts(edge_buf, n_r, by0, bh, starts)
    wx0 = bx0 - margin
    wy0 = by0 - margin
    wx1 = bx1 + margin
    wy1 = by1 + margin
    s_ir = 0.0
    n_i = 0
    for e in range(image_edges.shape[0]):
        u = image_edges[e, 0] - ox
        v = image_edges[e, 1] - oy
        if wx0 <= u < wx1 and wy0 <= v < wy1:
            s_ir += nearest_point_distance(edge_buf, starts, by0, bh, u, v, cap)
            n_i += 1
    d_ir = s_ir / n_i if n_i > 0 else 0.0
    return s_ri / n_r, n_r, d_ir, n_i


@njit(cache=True, nogil=True)
def render_and_match_poses(
    vertices, vertex_part, triangles, triangle_part, edge_table, use_polygons, transforms,
    R, t, fx, fy, cx, cy, dist, near, mask,
    ox, oy, cut_left, cut_top, cut_right, cut_bottom, dt, rx0, ry0, image_edges, margin, empty_penalty, cap,
    chamfer_out, n_edges_out,
):  # fmt: skip
    """Render every pose into one camera's render region and score each (eq. 9's O_c).

    transforms (N, P, 4, 4) local -> world of every pose; R, t, fx … dist the region camera (pinhole, the
    principal point shifted to the region); mask (H, W) uint8 the region's scratch silhouette (any content:
    it is cleared first); cap (px, inf: none) truncates each pixel's distance.  The other arguments are those
    of :func:`rendered_chamfer`.  Writes
    ``chamfer_out[i]`` = ½ (d_rendered_to_image + d_image_to_rendered) (d_rendered_to_image alone without
    image edge pixels near the rendering, ``empty_penalty`` without any rendered edge pixel) and
    ``n_edges_out[i]`` = the rendered edge pixels of pose i.  One call per (camera, chunk of
    poses) instead of two kernel calls and a Python wrapper per pose; the values are the same.
    ``use_polygons``: draw with :func:`~mvpose.render._raster_kernels.render_perspective_mask` (one polygon per
    convex part, the same pixels) from ``edge_table`` (``BodyMesh.edge_table``), else triangle by triangle.
    """
    h, w = mask.shape
    old = np.array([0, 0, w, h], np.int64)
    bbox = np.zeros(4, np.int64)
    labels = np.empty((1, 1), np.int8)
    depth = np.empty((1, 1), np.float32)
    edge_buf = np.empty((w * h, 2), np.int32)
    for i in range(transforms.shape[0]):
        if use_polygons:
            render_perspective_mask(
                vertices, vertex_part, triangles, edge_table, transforms[i], R, t, fx, fy, cx, cy, dist, near, old,
                mask, bbox,
            )  # fmt: skip
        else:
            render_perspective(
                vertices, vertex_part, triangles, triangle_part, transforms[i], R, t, fx, fy, cx, cy, dist, near,
                old, mask, labels, depth, bbox, True,
            )  # fmt: skip
        for j in range(4):
            old[j] = bbox[j]
        d_ri, n_r, d_ir, n_i = rendered_chamfer(
            mask, bbox[0], bbox[1], bbox[2], bbox[3], ox, oy, cut_left, cut_top, cut_right, cut_bottom, dt, rx0,
            ry0, image_edges, margin, edge_buf, cap,
        )  # fmt: skip
        n_edges_out[i] = n_r
        if n_r == 0:
            chamfer_out[i] = empty_penalty
        elif n_i == 0:
            chamfer_out[i] = d_ri
        else:
            chamfer_out[i] = 0.5 * (d_ri + d_ir)
