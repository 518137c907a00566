"""Numba kernels of rim (contour) vertex extraction, see :mod:`mvpose.render.rim_vertices`.

No kernel compiles at import time.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mvpose.body._superquadric_kernels import inside_outside_fast

_INV_PHI = 0.6180339887498949


@njit(cache=True, nogil=True)
def _F(params, q, x, y, z):
    return inside_outside_fast(
        params[q, 0],
        params[q, 1],
        params[q, 2],
        params[q, 3],
        params[q, 4],
        params[q, 5],
        params[q, 6],
        x,
        y,
        z,
    )


@njit(cache=True, nogil=True)
def _slab(o, d, lo, hi):
    """Parameter interval [s0, s1] of the line o + s d inside the box [lo, hi] (s0 > s1: miss)."""
    s0 = -np.inf
    s1 = np.inf
    for k in range(3):
        if d[k] == 0.0:
            if o[k] < lo[k] or o[k] > hi[k]:
                return 1.0, 0.0
        else:
            a = (lo[k] - o[k]) / d[k]
            b = (hi[k] - o[k]) / d[k]
            if a > b:
                a, b = b, a
            s0 = max(s0, a)
            s1 = min(s1, b)
    return s0, s1


@njit(cache=True, nogil=True)
def superset_ellipsoids(params, out):
    """Per part, an axis-aligned ellipsoid that contains the part's interior F < 1: out (P, 3) = 1 / semi-axis².

    With u = x / (a1 k), v = y / (a2 k'), w = z / a3 (k, k' the taper factors, in
    [1 - |t|, 1 + |t|] where |w| < 1), F = ‖(r, w)‖_{2/e1}^{2/e1} with r = ‖(u, v)‖_{2/e2}.  A p-norm of a
    2-vector bounds its 2-norm: ‖z‖_2 <= 2^{max(0, 1/2 - 1/p)} ‖z‖_p.  So F < 1 implies
    (x² / (a1 (1 + |tx|))² + y² / (a2 (1 + |ty|))²) / 2^{max(0, 1 - e2)} + z² / a3² < 2^{max(0, 1 - e1)}.
    A part with |t| >= 1 (a taper factor that reaches 0) gets a row of zeros: no ellipsoid.
    The semi-axes are grown by 1e-6 (relative) against rounding.
    """
    for p in range(params.shape[0]):
        a1 = params[p, 0]
        a2 = params[p, 1]
        a3 = params[p, 2]
        tx = abs(params[p, 5])
        ty = abs(params[p, 6])
        if tx >= 1.0 or ty >= 1.0:
            out[p, 0] = 0.0
            out[p, 1] = 0.0
            out[p, 2] = 0.0
            continue
        fw = 2.0 ** max(0.0, 1.0 - params[p, 3])
        fuv = fw * 2.0 ** max(0.0, 1.0 - params[p, 4])
        grow = (1.0 + 1e-6) ** 2
        rx = a1 * (1.0 + tx)
        ry = a2 * (1.0 + ty)
        out[p, 0] = 1.0 / (rx * rx * fuv * grow)
        out[p, 1] = 1.0 / (ry * ry * fuv * grow)
        out[p, 2] = 1.0 / (a3 * a3 * fw * grow)


@njit(cache=True, nogil=True)
def superset_cones(params, out):
    """Per part, two half-cones whose union contains the part's interior F < 1: out (P, 5).

    out[p] = (1 / a1², 1 / a2², c, τ+ / a3, τ− / a3) with c = 2^{max(0, 1 - e2)} (grown by 1e-6, relative,
    against rounding), τ+ = max(tx, ty) and τ− = min(tx, ty).  With u = x / (a1 kx), v = y / (a2 ky) and
    r = ‖(u, v)‖_{2/e2}, F < 1 needs r < 1, and u² + v² <= 2^{max(0, 1 - e2)} r² (a p-norm bounds the
    2-norm, as in :func:`superset_ellipsoids`).  Inside the part's box (|z| <= a3) the taper factors
    kx = 1 + tx z / a3 and ky are positive and at most k(z) = 1 + τ+ z / a3 where z >= 0 and
    1 + τ− z / a3 where z <= 0, so x² / a1² + y² / a2² = kx² u² + ky² v² < c k(z)²: on either side of
    z = 0 an elliptic cone, on the body's limbs (e2 = 1, tx = ty) the part's own tapered cylinder.
    Tighter than the ellipsoid on long parts, whose ellipsoid ∩ box leaves the box's corners and the
    taper.  A part with |t| >= 1 gets a row of zeros: no cone.
    """
    for p in range(params.shape[0]):
        a1 = params[p, 0]
        a2 = params[p, 1]
        a3 = params[p, 2]
        tx = params[p, 5]
        ty = params[p, 6]
        if abs(tx) >= 1.0 or abs(ty) >= 1.0:
            for j in range(5):
                out[p, j] = 0.0
            continue
        out[p, 0] = 1.0 / (a1 * a1)
        out[p, 1] = 1.0 / (a2 * a2)
        out[p, 2] = 2.0 ** max(0.0, 1.0 - params[p, 4]) * (1.0 + 1e-6) ** 2
        out[p, 3] = max(tx, ty) / a3
        out[p, 4] = min(tx, ty) / a3


@njit(cache=True, nogil=True, inline="always")
def _cone_quadratic_min(ix, iy, c, tau, o0, o1, o2, d0, d1, d2, lo, hi):
    """Least value over s in [lo, hi] of Q(s) = x² ix + y² iy - c (1 + tau z)² at (o0, o1, o2) + s (d0, d1, d2)."""
    k0 = 1.0 + tau * o2
    kd = tau * d2
    qa = d0 * d0 * ix + d1 * d1 * iy - c * kd * kd
    qb = o0 * d0 * ix + o1 * d1 * iy - c * k0 * kd
    qc = o0 * o0 * ix + o1 * o1 * iy - c * k0 * k0
    least = min((qa * lo + 2.0 * qb) * lo + qc, (qa * hi + 2.0 * qb) * hi + qc)
    if qa > 0.0:
        s = -qb / qa
        if lo < s < hi:
            least = min(least, (qa * s + 2.0 * qb) * s + qc)
    return least


@njit(cache=True, nogil=True, inline="always")
def misses_cones(table, col, q, o0, o1, o2, d0, d1, d2, s0, s1):
    """True when the segment o + s d, s in [s0, s1] (part q's local frame), stays outside q's superset cones.

    ``table[q, col:col + 5]`` holds the part's row of :func:`superset_cones` (the rim test's own table has
    col 0, the texture's occlusion bounds keep it at col 9).  The segment is split where it crosses z = 0;
    on each piece the quadratic of that side's cone must stay >= 0.  A row with c = 0 (no cone) never
    certifies a miss.
    """
    c = table[q, col + 2]
    if c <= 0.0:
        return False
    sz = -o2 / d2 if d2 != 0.0 else 0.0
    for side in range(2):
        # side 0: the points with z >= 0, side 1: those with z <= 0
        if d2 == 0.0:
            if (o2 >= 0.0) != (side == 0):
                continue
            lo = s0
            hi = s1
        elif (d2 > 0.0) == (side == 0):
            lo = max(s0, sz)
            hi = s1
        else:
            lo = s0
            hi = min(s1, sz)
        if lo > hi:
            continue
        tau = table[q, col + 3 + side]
        if _cone_quadratic_min(table[q, col], table[q, col + 1], c, tau, o0, o1, o2, d0, d1, d2, lo, hi) < 0.0:
            return False
    return True


@njit(cache=True, nogil=True)
def _outside_ellipsoid(ell, q, o):
    """True when the point o lies outside part q's superset ellipsoid (so F_q(o) >= 1)."""
    if ell[q, 0] <= 0.0:
        return False
    return o[0] * o[0] * ell[q, 0] + o[1] * o[1] * ell[q, 1] + o[2] * o[2] * ell[q, 2] >= 1.0


@njit(cache=True, nogil=True)
def _misses_ellipsoid(ell, q, o, d, s0, s1):
    """True when the segment o + s d, s in [s0, s1], does not meet part q's superset ellipsoid."""
    ix = ell[q, 0]
    iy = ell[q, 1]
    iz = ell[q, 2]
    if ix <= 0.0:
        return False
    a = d[0] * d[0] * ix + d[1] * d[1] * iy + d[2] * d[2] * iz
    if not a > 0.0:
        return False
    b = o[0] * d[0] * ix + o[1] * d[1] * iy + o[2] * d[2] * iz
    c = o[0] * o[0] * ix + o[1] * o[1] * iy + o[2] * o[2] * iz - 1.0
    disc = b * b - a * c
    if disc < 0.0:
        return True
    root = np.sqrt(disc)
    return (-b + root) / a < s0 or (-b - root) / a > s1


@njit(cache=True, nogil=True)
def line_enters_part(params, q, o, d, lo, hi, n_samples, n_refine, ell, cone):
    """True when the line o + s d (part-local frame) passes where F_q < 1.

    The line is clipped to the part's local bounding box; F is evaluated at
    the point nearest the part centre and at ``n_samples`` evenly spaced
    points, and the minimum of F is refined by ``n_refine`` golden-section
    steps around the best one (F is quasi-convex along a line for the convex
    superquadrics of the body, e <= 2).  A clipped line that misses the part's
    superset ellipsoid (``ell``, :func:`superset_ellipsoids`) has F >= 1
    everywhere, so the search would find nothing: it is answered without one
    (two thirds of the searches that find nothing, on the body model).  So is
    a line that misses the superset cones (``cone``, :func:`superset_cones`)
    where its point nearest the centre is not inside: in the local
    optimisation's rims, 55 of the 123 searches per extraction (three views)
    that ran all 21 evaluations of F for nothing.  Either row of zeros turns
    its test off; the answers are the same with or without them.
    """
    s0, s1 = _slab(o, d, lo, hi)
    if s0 > s1:
        return False
    if _misses_ellipsoid(ell, q, o, d, s0, s1):
        return False
    # the point of the line nearest the part centre first (catches most hits at once)
    dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    sc = min(max(-(o[0] * d[0] + o[1] * d[1] + o[2] * d[2]) / dd, s0), s1)
    best = _F(params, q, o[0] + sc * d[0], o[1] + sc * d[1], o[2] + sc * d[2])
    if best < 1.0:
        return True
    if misses_cones(cone, 0, q, o[0], o[1], o[2], d[0], d[1], d[2], s0, s1):
        return False
    best_s = sc
    step = (s1 - s0) / n_samples
    for k in range(n_samples):
        s = s0 + (k + 0.5) * step
        f = _F(params, q, o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2])
        if f < 1.0:
            return True
        if f < best:
            best = f
            best_s = s
    a = max(s0, best_s - step)
    b = min(s1, best_s + step)
    c = b - _INV_PHI * (b - a)
    e = a + _INV_PHI * (b - a)
    fc = _F(params, q, o[0] + c * d[0], o[1] + c * d[1], o[2] + c * d[2])
    fe = _F(params, q, o[0] + e * d[0], o[1] + e * d[1], o[2] + e * d[2])
    for _ in range(n_refine):
        if fc < 1.0 or fe < 1.0:
            return True
        if fc < fe:
            b = e
            e = c
            fe = fc
            c = b - _INV_PHI * (b - a)
            fc = _F(params, q, o[0] + c * d[0], o[1] + c * d[1], o[2] + c * d[2])
        else:
            a = c
            c = e
            fc = fe
            e = a + _INV_PHI * (b - a)
            fe = _F(params, q, o[0] + e * d[0], o[1] + e * d[1], o[2] + e * d[2])
    return fc < 1.0 or fe < 1.0


@njit(cache=True, nogil=True)
def rim_vertices_kernel(
    points,
    normals,
    normal_dot_point,
    offsets,
    shapes,
    poles,
    params,
    box_lo,
    box_hi,
    part_transforms,
    centre,
    view_dir,
    perspective,
    silhouette_only,
    n_samples,
    n_refine,
    world_out,
    keep_out,
    kept_out,
):
    """Mark visible rim vertices of the per-part surface grids (§3.6.3).

    points, normals : (N, 3) local grid points / unit normals, part p occupying
        rows offsets[p]:offsets[p+1] as a (shapes[p,0], shapes[p,1]) grid in
        row-major (u, v) order, v periodic; ``poles[p]`` True when the first and
        last rows are the poles (all their points coincide: one copy is used).
    part_transforms : (P, 4, 4) local -> world.  ``centre`` the camera centre
        (perspective) or ``view_dir`` the unit world viewing direction.
    normal_dot_point : (N,) n . p of each grid point (local).
    Fills world_out (N, 3) (only the rows of rim candidates), keep_out (N,)
    bool and kept_out[:count] (the indices of the kept vertices, ascending);
    returns count.
    """
    n = points.shape[0]
    n_parts = shapes.shape[0]
    s = np.empty(n)
    # s = n_w . (p_w - c) = n . p + n . R^T (t - c) in the part frame (ortho: n . R^T d)
    for p in range(n_parts):
        if perspective:
            ex = part_transforms[p, 0, 3] - centre[0]
            ey = part_transforms[p, 1, 3] - centre[1]
            ez = part_transforms[p, 2, 3] - centre[2]
        else:
            ex = view_dir[0]
            ey = view_dir[1]
            ez = view_dir[2]
        lx = part_transforms[p, 0, 0] * ex + part_transforms[p, 1, 0] * ey + part_transforms[p, 2, 0] * ez
        ly = part_transforms[p, 0, 1] * ex + part_transforms[p, 1, 1] * ey + part_transforms[p, 2, 1] * ez
        lz = part_transforms[p, 0, 2] * ex + part_transforms[p, 1, 2] * ey + part_transforms[p, 2, 2] * ez
        if perspective:
            for k in range(offsets[p], offsets[p + 1]):
                s[k] = normal_dot_point[k] + normals[k, 0] * lx + normals[k, 1] * ly + normals[k, 2] * lz
        else:
            for k in range(offsets[p], offsets[p + 1]):
                s[k] = normals[k, 0] * lx + normals[k, 1] * ly + normals[k, 2] * lz
    # rims: front-facing vertex (s < 0) with a neighbour that is not front-facing
    for p in range(n_parts):
        nu = shapes[p, 0]
        nv = shapes[p, 1]
        off = offsets[p]
        for i in range(nu):
            pole = poles[p] and (i == 0 or i == nu - 1)
            row = off + i * nv
            for j in range(nv):
                k = row + j
                keep = False
                if pole:
                    # the nv copies of a pole: keep one, neighbours = the whole next ring
                    if j == 0 and s[k] < 0.0:
                        ring = off + (nv if i == 0 else (nu - 2) * nv)
                        for jj in range(nv):
                            if s[ring + jj] >= 0.0:
                                keep = True
                                break
                elif s[k] < 0.0:
                    jn = j + 1 if j + 1 < nv else 0
                    jp = j - 1 if j > 0 else nv - 1
                    if i > 0 and s[k - nv] >= 0.0:
                        keep = True
                    elif i < nu - 1 and s[k + nv] >= 0.0:
                        keep = True
                    elif s[row + jn] >= 0.0:
                        keep = True
                    elif s[row + jp] >= 0.0:
                        keep = True
                keep_out[k] = keep
                if keep:
                    for r in range(3):
                        world_out[k, r] = (
                            part_transforms[p, r, 0] * points[k, 0]
                            + part_transforms[p, r, 1] * points[k, 1]
                            + part_transforms[p, r, 2] * points[k, 2]
                            + part_transforms[p, r, 3]
                        )
    # occlusion by the other parts
    if n_parts > 63:
        raise ValueError("rim extraction handles at most 63 body parts (one bit each)")
    ell = np.empty((n_parts, 3))
    superset_ellipsoids(params, ell)
    cone = np.empty((n_parts, 5))
    superset_cones(params, cone)
    # The rim candidates' unit rays (perspective: camera -> vertex; orthographic: the view direction).
    n_rim = 0
    for k in range(n):
        if keep_out[k]:
            n_rim += 1
    rim = np.empty(n_rim, np.int64)
    ray = np.empty((3, n_rim))
    n_rim = 0
    for k in range(n):
        if keep_out[k]:
            rim[n_rim] = k
            if perspective:
                w0 = world_out[k, 0] - centre[0]
                w1 = world_out[k, 1] - centre[1]
                w2 = world_out[k, 2] - centre[2]
                norm = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
                ray[0, n_rim] = w0 / norm
                ray[1, n_rim] = w1 / norm
                ray[2, n_rim] = w2 / norm
            else:
                ray[0, n_rim] = view_dir[0]
                ray[1, n_rim] = view_dir[1]
                ray[2, n_rim] = view_dir[2]
            n_rim += 1
    # Bounding-sphere test of every (rim candidate, part) pair in one branch-free pass per part (the loop
    # vectorises): bit q of near[r] is set when candidate r's point or line comes within part q's bounding
    # sphere (radius of its box corner).  Only those pairs get the exact tests below.
    near = np.zeros(n_rim, np.int64)
    px = np.empty(n_rim)
    py = np.empty(n_rim)
    pz = np.empty(n_rim)
    for r in range(n_rim):
        px[r] = world_out[rim[r], 0]
        py[r] = world_out[rim[r], 1]
        pz[r] = world_out[rim[r], 2]
    for q in range(n_parts):
        cx = part_transforms[q, 0, 3]
        cy = part_transforms[q, 1, 3]
        cz = part_transforms[q, 2, 3]
        rad2 = box_hi[q, 0] * box_hi[q, 0] + box_hi[q, 1] * box_hi[q, 1] + box_hi[q, 2] * box_hi[q, 2]
        bit = np.int64(1) << q
        for r in range(n_rim):
            gx = px[r] - cx
            gy = py[r] - cy
            gz = pz[r] - cz
            g2 = gx * gx + gy * gy + gz * gz
            gw = gx * ray[0, r] + gy * ray[1, r] + gz * ray[2, r]
            far = (g2 - gw * gw > rad2) | ((not silhouette_only) & (g2 > rad2))
            near[r] |= bit * (not far)
    o = np.empty(3)
    d = np.empty(3)
    w = np.empty(3)
    count = 0
    # Neighbouring rim vertices are mostly hidden by the same part: test the last occluder first.
    # Whether a vertex is hidden does not depend on the order the parts are tested in.
    last = -1
    p = 0
    for r in range(n_rim):
        k = rim[r]
        while k >= offsets[p + 1]:
            p += 1
        for j in range(3):
            w[j] = ray[j, r]
        hidden = False
        for qi in range(-1, n_parts):
            if qi < 0:
                q = last
                if q < 0:
                    continue
            else:
                q = qi
                if q == last:
                    continue
            if q == p or (near[r] >> q) & 1 == 0:
                continue
            # point and ray direction in q's local frame: R^T (x - t), R^T w
            for rr in range(3):
                acc_o = 0.0
                acc_d = 0.0
                for j in range(3):
                    acc_o += part_transforms[q, j, rr] * (world_out[k, j] - part_transforms[q, j, 3])
                    acc_d += part_transforms[q, j, rr] * w[j]
                o[rr] = acc_o
                d[rr] = acc_d
            if (
                box_lo[q, 0] <= o[0] <= box_hi[q, 0]
                and box_lo[q, 1] <= o[1] <= box_hi[q, 1]
                and box_lo[q, 2] <= o[2] <= box_hi[q, 2]
                and not _outside_ellipsoid(ell, q, o)
                and _F(params, q, o[0], o[1], o[2]) < 1.0
            ):
                hidden = True
                last = q
                break
            if silhouette_only and line_enters_part(
                params, q, o, d, box_lo[q], box_hi[q], n_samples, n_refine, ell, cone
            ):
                hidden = True
                last = q
                break
        if hidden:
            keep_out[k] = False
        else:
            kept_out[count] = k
            count += 1
    return count
