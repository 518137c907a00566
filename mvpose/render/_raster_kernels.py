"""Numba kernels of the z-buffer triangle rasteriser (see :mod:`mvpose.render.rasterize`).

Conventions (OpenCV): pixel (row i, column j) has its centre at image
coordinates (x, y) = (j, i); a triangle covers a pixel when the pixel centre
lies inside it.  Vertex positions are snapped to 1/256 px (``SUBPIXEL``)
so that the edge functions are exact 64-bit integers and the top-left fill
rule holds exactly: a pixel centre on an edge shared by two triangles is
drawn by exactly one of them.  Only front-facing triangles are drawn (the
body meshes are closed and outward-wound, so the silhouette is unchanged);
a triangle is front-facing when its projected signed area
``(x1-x0)(y2-y0) - (x2-x0)(y1-y0)`` is negative (y down).

No kernel compiles at import time.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mvpose.cameras._projection_kernels import project_point

SUBPIXEL_BITS = 8
SUBPIXEL = 1 << SUBPIXEL_BITS
#: Vertices projected farther than this from the origin (px) invalidate their
#: triangles; keeps the fixed-point edge functions inside int64.
GUARD_BAND_PX = float(1 << 20)
#: Triangles narrower than this (px) are filled by testing every pixel of their box.
SMALL_TRIANGLE_PX = 16


@njit(cache=True, nogil=True)
def _compose(part_transforms, R, t, M_out, m_out):
    """Per part: camera-from-local rotation M = R @ T[:3,:3], offset m = R @ T[:3,3] + t."""
    for p in range(part_transforms.shape[0]):
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(3):
                    s += R[i, k] * part_transforms[p, k, j]
                M_out[p, i, j] = s
            s = t[i]
            for k in range(3):
                s += R[i, k] * part_transforms[p, k, 3]
            m_out[p, i] = s


@njit(cache=True, nogil=True)
def project_vertices_perspective(
    local, vertex_part, part_transforms, R, t, fx, fy, cx, cy, dist, near, xy_out, z_out, ok_out
):
    """Pinhole projection (with distortion) of mesh vertices; ``ok_out`` False behind ``near``."""
    n_parts = part_transforms.shape[0]
    M = np.empty((n_parts, 3, 3))
    m = np.empty((n_parts, 3))
    _compose(part_transforms, R, t, M, m)
    for v in range(local.shape[0]):
        p = vertex_part[v]
        X = local[v]
        z = M[p, 2, 0] * X[0] + M[p, 2, 1] * X[1] + M[p, 2, 2] * X[2] + m[p, 2]
        z_out[v] = z
        if not z > near:
            ok_out[v] = False
            continue
        u, w = project_point(X, M[p], m[p], fx, fy, cx, cy, dist)
        ok_out[v] = abs(u) < GUARD_BAND_PX and abs(w) < GUARD_BAND_PX
        xy_out[v, 0] = u
        xy_out[v, 1] = w


@njit(cache=True, nogil=True)
def project_vertices_orthographic(local, vertex_part, part_transforms, R, scale, cx, cy, xy_out, z_out, ok_out):
    """Orthographic projection uv = scale (R X)[:2] + (cx, cy); depth z = (R X)[2]."""
    n_parts = part_transforms.shape[0]
    M = np.empty((n_parts, 3, 3))
    m = np.empty((n_parts, 3))
    _compose(part_transforms, R, np.zeros(3), M, m)
    for v in range(local.shape[0]):
        p = vertex_part[v]
        X = local[v]
        xc = M[p, 0, 0] * X[0] + M[p, 0, 1] * X[1] + M[p, 0, 2] * X[2] + m[p, 0]
        yc = M[p, 1, 0] * X[0] + M[p, 1, 1] * X[1] + M[p, 1, 2] * X[2] + m[p, 1]
        z_out[v] = M[p, 2, 0] * X[0] + M[p, 2, 1] * X[1] + M[p, 2, 2] * X[2] + m[p, 2]
        u = scale * xc + cx
        w = scale * yc + cy
        xy_out[v, 0] = u
        xy_out[v, 1] = w
        ok_out[v] = abs(u) < GUARD_BAND_PX and abs(w) < GUARD_BAND_PX


@njit(cache=True, nogil=True)
def clear_region(mask, labels, depth, x0, y0, x1, y1, mask_only=False):
    """Reset the half-open box [x0, x1) x [y0, y1) to background (only the mask with ``mask_only``)."""
    if x0 >= x1:
        return
    for i in range(y0, y1):
        mask[i, x0:x1] = 0
    if mask_only:
        return
    for i in range(y0, y1):
        labels[i, x0:x1] = -1
    for i in range(y0, y1):
        depth[i, x0:x1] = np.inf


@njit(cache=True, nogil=True)
def clear_boxes(mask, labels, depth, old, new, mask_only=False):
    """Clear the boxes ``old`` and ``new`` (x0, y0, x1, y1): their union box when they overlap."""
    if old[0] >= old[2] or old[1] >= old[3]:
        clear_region(mask, labels, depth, new[0], new[1], new[2], new[3], mask_only)
    elif new[0] >= new[2] or new[1] >= new[3]:
        clear_region(mask, labels, depth, old[0], old[1], old[2], old[3], mask_only)
    elif old[0] < new[2] and new[0] < old[2] and old[1] < new[3] and new[1] < old[3]:
        clear_region(
            mask,
            labels,
            depth,
            min(old[0], new[0]),
            min(old[1], new[1]),
            max(old[2], new[2]),
            max(old[3], new[3]),
            mask_only,
        )
    else:
        clear_region(mask, labels, depth, old[0], old[1], old[2], old[3], mask_only)
        clear_region(mask, labels, depth, new[0], new[1], new[2], new[3], mask_only)


@njit(cache=True, nogil=True)
def _ceil_div(a, b):
    """ceil(a / b) for integers, b > 0."""
    return -((-a) // b)


@njit(cache=True, nogil=True)
def vertex_bbox(xy, ok, width, height, bbox_out):
    """Half-open pixel box (x0, y0, x1, y1) of all valid vertices, clipped to the image."""
    xmin = np.inf
    ymin = np.inf
    xmax = -np.inf
    ymax = -np.inf
    for v in range(xy.shape[0]):
        if ok[v]:
            xmin = min(xmin, xy[v, 0])
            xmax = max(xmax, xy[v, 0])
            ymin = min(ymin, xy[v, 1])
            ymax = max(ymax, xy[v, 1])
    if xmin > xmax:
        bbox_out[:] = 0
        return
    x0 = max(0, int(np.floor(xmin)))
    y0 = max(0, int(np.floor(ymin)))
    x1 = min(width, int(np.ceil(xmax)) + 1)
    y1 = min(height, int(np.ceil(ymax)) + 1)
    if x0 >= x1 or y0 >= y1:
        bbox_out[:] = 0
        return
    bbox_out[0] = x0
    bbox_out[1] = y0
    bbox_out[2] = x1
    bbox_out[3] = y1


@njit(cache=True, nogil=True)
def _span(e0, step, thr, kmin, kmax):
    """Narrow [kmin, kmax] to the k with e0 + k * step >= thr (integers)."""
    if step > 0:
        kmin = max(kmin, _ceil_div(thr - e0, step))
    elif step < 0:
        kmax = min(kmax, (e0 - thr) // (-step))
    elif e0 < thr:
        kmax = kmin - 1
    return kmin, kmax


@njit(cache=True, nogil=True)
def rasterize_triangles(xy, z, ok, triangles, triangle_part, perspective, bbox, mask, labels, depth, mask_only=False):
    """Z-buffer fill of front-facing triangles inside ``bbox`` (x0, y0, x1, y1).

    ``depth`` holds camera z (perspective: 1/z is interpolated linearly in
    the image, which is exact for an undistorted pinhole; orthographic: z is
    interpolated linearly).  Nearer fragments overwrite ``labels`` with the
    triangle's part and ``mask`` with 255.  With ``mask_only`` every covered
    pixel gets 255 and ``labels``/``depth`` are not touched: the same mask,
    since every covered pixel passes the depth test of its first fragment.
    Returns the number of triangles drawn.
    """
    bx0 = bbox[0]
    by0 = bbox[1]
    bx1 = bbox[2] - 1
    by1 = bbox[3] - 1
    if bx1 < bx0 or by1 < by0:
        return 0
    S = SUBPIXEL
    drawn = 0
    # per vertex: fixed-point position and the interpolated depth quantity q
    # (perspective: 1/z, linear in the image; orthographic: z)
    fxy = np.empty((xy.shape[0], 2), dtype=np.int64)
    qv = np.empty(xy.shape[0])
    for v in range(xy.shape[0]):
        if ok[v]:
            fxy[v, 0] = np.int64(np.rint(xy[v, 0] * S))
            fxy[v, 1] = np.int64(np.rint(xy[v, 1] * S))
            qv[v] = 1.0 / z[v] if perspective else z[v]
    for tri in range(triangles.shape[0]):
        a = triangles[tri, 0]
        b = triangles[tri, 1]
        c = triangles[tri, 2]
        if not (ok[a] and ok[b] and ok[c]):
            continue
        ax = fxy[a, 0]
        ay = fxy[a, 1]
        bx = fxy[b, 0]
        by = fxy[b, 1]
        cx = fxy[c, 0]
        cy = fxy[c, 1]
        area = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
        if area >= 0:  # back-facing or degenerate
            continue
        # swap b and c: positive orientation, interior where all edge functions >= 0
        bx, cx = cx, bx
        by, cy = cy, by
        qa = qv[a]
        qb = qv[c]
        qc = qv[b]
        area = -area
        # pixel box of the triangle (pixel centres at integer coordinates)
        x0 = max(bx0, _ceil_div(min(ax, bx, cx), S))
        x1 = min(bx1, max(ax, bx, cx) // S)
        y0 = max(by0, _ceil_div(min(ay, by, cy), S))
        y1 = min(by1, max(ay, by, cy) // S)
        if x0 > x1 or y0 > y1:
            continue
        drawn += 1
        # edge e_k opposite vertex k: E(p) = (q1x-q0x)(py-q0y) - (q1y-q0y)(px-q0x)
        # e0: b->c (weight of a), e1: c->a (weight of b), e2: a->b (weight of c)
        d0x = cx - bx
        d0y = cy - by
        d1x = ax - cx
        d1y = ay - cy
        d2x = bx - ax
        d2y = by - ay
        # top-left rule: edge owns its pixels when dy < 0 or (dy == 0 and dx > 0)
        t0 = 0 if (d0y < 0 or (d0y == 0 and d0x > 0)) else 1
        t1 = 0 if (d1y < 0 or (d1y == 0 and d1x > 0)) else 1
        t2 = 0 if (d2y < 0 or (d2y == 0 and d2x > 0)) else 1
        px0 = x0 * S
        step0 = -d0y * S
        step1 = -d1y * S
        step2 = -d2y * S
        inv_area = 1.0 / area
        dq = (step0 * qa + step1 * qb + step2 * qc) * inv_area
        part = triangle_part[tri]
        if x1 - x0 < SMALL_TRIANGLE_PX:
            # small triangle: test every pixel centre of its box incrementally
            py0 = y0 * S
            r0 = d0x * (py0 - by) - d0y * (px0 - bx)
            r1 = d1x * (py0 - cy) - d1y * (px0 - cx)
            r2 = d2x * (py0 - ay) - d2y * (px0 - ax)
            rq = (r0 * qa + r1 * qb + r2 * qc) * inv_area
            dqy = (d0x * qa + d1x * qb + d2x * qc) * S * inv_area
            for i in range(y0, y1 + 1):
                e0 = r0
                e1 = r1
                e2 = r2
                q = rq
                j = x0
                while j <= x1:  # (a while loop: LLVM leaves these short loops alone)
                    if e0 >= t0 and e1 >= t1 and e2 >= t2:
                        if mask_only:
                            mask[i, j] = 255
                            e0 += step0
                            e1 += step1
                            e2 += step2
                            j += 1
                            continue
                        zz = 1.0 / q if perspective else q
                        if zz < depth[i, j]:
                            depth[i, j] = zz
                            labels[i, j] = part
                            mask[i, j] = 255
                    e0 += step0
                    e1 += step1
                    e2 += step2
                    q += dq
                    j += 1
                r0 += d0x * S
                r1 += d1x * S
                r2 += d2x * S
                rq += dqy
            continue
        for i in range(y0, y1 + 1):
            py = i * S
            e0 = d0x * (py - by) - d0y * (px0 - bx)
            e1 = d1x * (py - cy) - d1y * (px0 - cx)
            e2 = d2x * (py - ay) - d2y * (px0 - ax)
            kmin = 0
            kmax = x1 - x0
            kmin, kmax = _span(e0, step0, t0, kmin, kmax)
            kmin, kmax = _span(e1, step1, t1, kmin, kmax)
            kmin, kmax = _span(e2, step2, t2, kmin, kmax)
            if kmin > kmax:
                continue
            if mask_only:
                mask[i, x0 + kmin : x0 + kmax + 1] = 255
                continue
            q = (e0 * qa + e1 * qb + e2 * qc) * inv_area + kmin * dq
            for k in range(kmin, kmax + 1):
                j = x0 + k
                zz = 1.0 / q if perspective else q
                if zz < depth[i, j]:
                    depth[i, j] = zz
                    labels[i, j] = part
                    mask[i, j] = 255
                q += dq
    return drawn


@njit(cache=True, nogil=True)
def render_perspective(
    local,
    vertex_part,
    triangles,
    triangle_part,
    part_transforms,
    R,
    t,
    fx,
    fy,
    cx,
    cy,
    dist,
    near,
    old_bbox,
    mask,
    labels,
    depth,
    bbox_out,
    mask_only=False,
):
    """Project (pinhole) and rasterise; clears ``old_bbox`` and the new box first (bbox_out).

    ``mask_only``: draw only the mask (``labels`` and ``depth`` are neither cleared nor written).
    """
    nv = local.shape[0]
    xy = np.empty((nv, 2))
    z = np.empty(nv)
    ok = np.empty(nv, dtype=np.bool_)
    project_vertices_perspective(local, vertex_part, part_transforms, R, t, fx, fy, cx, cy, dist, near, xy, z, ok)
    vertex_bbox(xy, ok, mask.shape[1], mask.shape[0], bbox_out)
    clear_boxes(mask, labels, depth, old_bbox, bbox_out, mask_only)
    return rasterize_triangles(xy, z, ok, triangles, triangle_part, True, bbox_out, mask, labels, depth, mask_only)


@njit(cache=True, nogil=True)
def render_orthographic(
    local,
    vertex_part,
    triangles,
    triangle_part,
    part_transforms,
    R,
    scale,
    cx,
    cy,
    old_bbox,
    mask,
    labels,
    depth,
    bbox_out,
):
    """Project (orthographic) and rasterise; clears ``old_bbox`` and the new box first."""
    nv = local.shape[0]
    xy = np.empty((nv, 2))
    z = np.empty(nv)
    ok = np.empty(nv, dtype=np.bool_)
    project_vertices_orthographic(local, vertex_part, part_transforms, R, scale, cx, cy, xy, z, ok)
    vertex_bbox(xy, ok, mask.shape[1], mask.shape[0], bbox_out)
    clear_boxes(mask, labels, depth, old_bbox, bbox_out)
    return rasterize_triangles(xy, z, ok, triangles, triangle_part, False, bbox_out, mask, labels, depth)


@njit(cache=True, nogil=True)
def fill_convex_mask(qx0, qy0, qx1, qy1, m, bbox, mask):
    """Set ``mask`` to 255 on the pixel centres inside a convex polygon, by the rasteriser's fill rule.

    The polygon's m directed edges q0 -> q1 (fixed-point, ``SUBPIXEL``) are positively oriented: inside is
    where every edge function E = dx (py - q0y) - dy (px - q0x) is >= 0, an edge owning its pixels (E = 0
    drawn) when dy < 0 or (dy == 0 and dx > 0), as in :func:`rasterize_triangles`.  The same fill rule as the
    triangles' (it decides E = 0 as the point nudged right and a little further down would be), so a convex
    polygon tiled by triangles covers exactly their pixels.  Clipped to ``bbox``.  Returns the number of rows
    with pixels.  (:func:`fill_convex_spans` with its own row buffers.)
    """
    n_rows = max(bbox[3] - bbox[1], 0)
    return fill_convex_spans(qx0, qy0, qx1, qy1, m, bbox, mask, np.empty(n_rows, np.int64), np.empty(n_rows, np.int64))


@njit(cache=True, nogil=True)
def fill_convex_spans(qx0, qy0, qx1, qy1, m, bbox, mask, span_lo, span_hi):
    """:func:`fill_convex_mask` with caller-owned row buffers ``span_lo``/``span_hi`` (>= bbox height, int64).

    Each row's span is the intersection of the half-planes of the edges whose closed y-range holds the row
    (the others hold the polygon, so they cannot cut its span).  The edges are visited one by one, each
    narrowing the spans of only the rows it crosses, so the work is the rows plus the rows each edge
    crosses, not rows × edges; intersecting integer intervals does not depend on their order.
    """
    S = SUBPIXEL
    if m == 0:
        return 0
    xmin = qx0[0]
    xmax = qx0[0]
    ymin = qy0[0]
    ymax = qy0[0]
    for e in range(m):
        xmin = min(xmin, qx0[e], qx1[e])
        xmax = max(xmax, qx0[e], qx1[e])
        ymin = min(ymin, qy0[e], qy1[e])
        ymax = max(ymax, qy0[e], qy1[e])
    x0 = max(bbox[0], _ceil_div(xmin, S))
    x1 = min(bbox[2] - 1, xmax // S)
    y0 = max(bbox[1], _ceil_div(ymin, S))
    y1 = min(bbox[3] - 1, ymax // S)
    if x0 > x1 or y0 > y1:
        return 0
    px0 = x0 * S
    for i in range(y1 - y0 + 1):
        span_lo[i] = 0
        span_hi[i] = x1 - x0
    for e in range(m):
        ay = qy0[e]
        by = qy1[e]
        # the rows i with min(ay, by) <= i S <= max(ay, by)
        r0 = max(y0, _ceil_div(min(ay, by), S))
        r1 = min(y1, max(ay, by) // S)
        if r0 > r1:
            continue
        dx = qx1[e] - qx0[e]
        dy = by - ay
        t = 0 if (dy < 0 or (dy == 0 and dx > 0)) else 1
        ex = dy * (px0 - qx0[e])
        for i in range(r0, r1 + 1):
            r = i - y0
            if span_lo[r] > span_hi[r]:
                continue
            span_lo[r], span_hi[r] = _span(dx * (i * S - ay) - ex, -dy * S, t, span_lo[r], span_hi[r])
    rows = 0
    for i in range(y0, y1 + 1):
        r = i - y0
        if span_lo[r] <= span_hi[r]:
            mask[i, x0 + span_lo[r] : x0 + span_hi[r] + 1] = 255
            rows += 1
    return rows


@njit(cache=True, nogil=True)
def fill_parts_mask(xy, ok, triangles, edge_table, bbox, mask):
    """Mask-only fill of the front-facing triangles of closed convex parts: one convex polygon per part.

    The same pixels as :func:`rasterize_triangles` with ``mask_only`` (same fixed point, culling and fill
    rule).  ``edge_table`` = (vertex_offsets, triangle_offsets, edge_offsets, edge_v0, edge_v1, edge_ta,
    edge_tb) (:attr:`mvpose.render.body_mesh.BodyMesh.edge_table`): part p owns vertices
    ``vertex_offsets[p]:…[p + 1]``, triangles and undirected edges likewise; edge k joins ``edge_v0[k]`` ->
    ``edge_v1[k]`` in triangle ``edge_ta[k]``'s winding and the reverse in ``edge_tb[k]``'s.

    The front-facing triangles, oriented positively, cover each point as often as the winding number of
    their boundary chain, the edges between a front-facing and another triangle.  When that chain is one
    closed cycle that turns one way and goes down and up once, it is a convex polygon and the triangles
    tile it: filling it is filling them.  Otherwise (a vertex behind the camera, a fold near the outline,
    a part that is not convex in the image) the part's triangles are filled one by one.
    Returns the number of parts filled as polygons.
    """
    vertex_offsets, triangle_offsets, edge_offsets, edge_v0, edge_v1, edge_ta, edge_tb = edge_table
    S = SUBPIXEL
    nv = xy.shape[0]
    fxy = np.empty((nv, 2), dtype=np.int64)
    for v in range(nv):
        if ok[v]:
            fxy[v, 0] = np.int64(np.rint(xy[v, 0] * S))
            fxy[v, 1] = np.int64(np.rint(xy[v, 1] * S))
    n_tri = triangles.shape[0]
    front = np.zeros(n_tri, dtype=np.bool_)
    for tri in range(n_tri):
        a = triangles[tri, 0]
        b = triangles[tri, 1]
        c = triangles[tri, 2]
        if ok[a] and ok[b] and ok[c]:
            area = (fxy[b, 0] - fxy[a, 0]) * (fxy[c, 1] - fxy[a, 1]) - (fxy[c, 0] - fxy[a, 0]) * (fxy[b, 1] - fxy[a, 1])
            front[tri] = area < 0
    nxt = np.full(nv, -1, dtype=np.int64)
    n_edges_max = 0
    for p in range(edge_offsets.size - 1):
        n_edges_max = max(n_edges_max, edge_offsets[p + 1] - edge_offsets[p])
    qx0 = np.empty(n_edges_max + 3, dtype=np.int64)
    qy0 = np.empty(n_edges_max + 3, dtype=np.int64)
    qx1 = np.empty(n_edges_max + 3, dtype=np.int64)
    qy1 = np.empty(n_edges_max + 3, dtype=np.int64)
    sources = np.empty(n_edges_max + 1, dtype=np.int64)
    n_rows = max(bbox[3] - bbox[1], 0)
    span_lo = np.empty(n_rows, np.int64)
    span_hi = np.empty(n_rows, np.int64)
    n_poly = 0
    for p in range(vertex_offsets.size - 1):
        simple = True
        for v in range(vertex_offsets[p], vertex_offsets[p + 1]):
            if not ok[v]:
                simple = False
                break
        n_chain = 0
        start = -1
        n_front = 0
        if simple:
            for tri in range(triangle_offsets[p], triangle_offsets[p + 1]):
                if front[tri]:
                    n_front += 1
            for k in range(edge_offsets[p], edge_offsets[p + 1]):
                fa = front[edge_ta[k]]
                if fa == front[edge_tb[k]]:
                    continue
                # positive orientation is the reverse of the front triangle's winding
                s = edge_v1[k] if fa else edge_v0[k]
                t = edge_v0[k] if fa else edge_v1[k]
                if nxt[s] >= 0:
                    simple = False  # two chain edges leave one vertex: not a simple cycle
                    break
                nxt[s] = t
                sources[n_chain] = s
                n_chain += 1
                start = s
            if simple and n_front > 0 and n_chain < 3:
                simple = False
        if simple and n_chain > 0:
            v = start
            for k in range(n_chain):
                w = nxt[v]
                if w < 0 or (w == start and k < n_chain - 1):
                    simple = False
                    break
                qx0[k] = fxy[v, 0]
                qy0[k] = fxy[v, 1]
                qx1[k] = fxy[w, 0]
                qy1[k] = fxy[w, 1]
                v = w
            if simple and v != start:
                simple = False
        if simple and n_chain > 0:
            # one turning direction (E >= 0 inside: every turn to the left in image coordinates) ...
            changes = 0
            last = 0
            for k in range(n_chain):
                j = k + 1 if k + 1 < n_chain else 0
                dx = qx1[k] - qx0[k]
                dy = qy1[k] - qy0[k]
                turn = dx * (qy1[j] - qy0[j]) - dy * (qx1[j] - qx0[j])
                # (a zero-length edge, or one that turns straight back, would be a spike of no area)
                if (
                    turn < 0
                    or (dx == 0 and dy == 0)
                    or (turn == 0 and dx * (qx1[j] - qx0[j]) + dy * (qy1[j] - qy0[j]) < 0)
                ):
                    simple = False
                    break
                sgn = 1 if dy > 0 else (-1 if dy < 0 else 0)
                if sgn != 0:
                    if last != 0 and sgn != last:
                        changes += 1
                    last = sgn
            if simple:
                # ... and once down and once up around the cycle: winding number one
                first = 0
                for k in range(n_chain):
                    dy = qy1[k] - qy0[k]
                    if dy != 0:
                        first = 1 if dy > 0 else -1
                        break
                if first != 0 and last != first:
                    changes += 1
                simple = changes == 2
        for k in range(n_chain):  # the only entries set
            nxt[sources[k]] = -1
        if simple:
            if n_chain > 0:
                fill_convex_spans(qx0, qy0, qx1, qy1, n_chain, bbox, mask, span_lo, span_hi)
            n_poly += 1
            continue
        # the part's triangles one by one (positively oriented: the reverse of the mesh winding)
        for tri in range(triangle_offsets[p], triangle_offsets[p + 1]):
            if not front[tri]:
                continue
            a = triangles[tri, 0]
            b = triangles[tri, 1]
            c = triangles[tri, 2]
            qx0[0] = fxy[b, 0]
            qy0[0] = fxy[b, 1]
            qx1[0] = fxy[a, 0]
            qy1[0] = fxy[a, 1]
            qx0[1] = fxy[c, 0]
            qy0[1] = fxy[c, 1]
            qx1[1] = fxy[b, 0]
            qy1[1] = fxy[b, 1]
            qx0[2] = fxy[a, 0]
            qy0[2] = fxy[a, 1]
            qx1[2] = fxy[c, 0]
            qy1[2] = fxy[c, 1]
            fill_convex_spans(qx0, qy0, qx1, qy1, 3, bbox, mask, span_lo, span_hi)
    return n_poly


@njit(cache=True, nogil=True)
def _fill_projected_mask(xy, ok, triangles, edge_table, old_bbox, mask, bbox_out):
    """The mask renders' common part after projection: the box, clearing the old and new boxes, the fill."""
    vertex_bbox(xy, ok, mask.shape[1], mask.shape[0], bbox_out)
    clear_boxes(mask, np.empty((1, 1), np.int8), np.empty((1, 1), np.float32), old_bbox, bbox_out, True)
    if bbox_out[2] <= bbox_out[0] or bbox_out[3] <= bbox_out[1]:
        return 0
    return fill_parts_mask(xy, ok, triangles, edge_table, bbox_out, mask)


@njit(cache=True, nogil=True)
def render_perspective_mask(
    local, vertex_part, triangles, edge_table, part_transforms, R, t, fx, fy, cx, cy, dist, near, old_bbox, mask,
    bbox_out,
):  # fmt: skip
    """The mask of :func:`render_perspective` with ``mask_only`` (the same pixels), one polygon per convex part
    (:func:`fill_parts_mask`; ``edge_table`` = ``BodyMesh.edge_table``).  Returns the number of parts filled
    as polygons."""
    nv = local.shape[0]
    xy = np.empty((nv, 2))
    z = np.empty(nv)
    ok = np.empty(nv, dtype=np.bool_)
    project_vertices_perspective(local, vertex_part, part_transforms, R, t, fx, fy, cx, cy, dist, near, xy, z, ok)
    return _fill_projected_mask(xy, ok, triangles, edge_table, old_bbox, mask, bbox_out)


@njit(cache=True, nogil=True)
def render_orthographic_mask(
    local, vertex_part, triangles, edge_table, part_transforms, R, scale, cx, cy, old_bbox, mask, bbox_out
):
    """The mask of :func:`render_orthographic` (the same pixels, no z-buffer), one polygon per convex part
    (:func:`fill_parts_mask`; ``edge_table`` = ``BodyMesh.edge_table``).  Returns the number of parts filled
    as polygons."""
    nv = local.shape[0]
    xy = np.empty((nv, 2))
    z = np.empty(nv)
    ok = np.empty(nv, dtype=np.bool_)
    project_vertices_orthographic(local, vertex_part, part_transforms, R, scale, cx, cy, xy, z, ok)
    return _fill_projected_mask(xy, ok, triangles, edge_table, old_bbox, mask, bbox_out)
