"""Numba kernels for part-part collision tests over a batch of poses (§3.4.1).

Private: the validating wrappers are in :mod:`mvpose.body.collision`.

Data layout (all contiguous):
  sq (P, 7) float64           superquadric parameters per part
  radius (P,) float64          bounding-sphere radius about each part's origin
  box (P, 3) float64           half-extents of a local box containing each part
  pts (S, 3) float64           surface samples of all parts, grouped by patch
  patch_centre (Q, 3), patch_radius (Q,)   bounding sphere of each patch
  patch_start (Q + 1,) int64   samples of patch q are pts[patch_start[q]:patch_start[q+1]]
  part_patch (P + 1,) int64    patches of part p are part_patch[p]:part_patch[p+1]
  transforms (N, P, 4, 4)      local -> world, rigid
  pairs (K, 2) int64
"""

from __future__ import annotations

from numba import njit, prange

from mvpose.body._superquadric_kernels import inside_outside_scalar


@njit(cache=True, nogil=True)
def _a_into_b(sq, radius, box, pts, patch_centre, patch_radius, patch_start, part_patch, tr, a, b, limit):
    """True if a surface sample of part a lies inside part b (F_b < limit); tr is (P, 4, 4)."""
    # relative transform: p_b = M p_a + d, M = R_b^T R_a, d = R_b^T (t_a - t_b)
    tx_ = tr[a, 0, 3] - tr[b, 0, 3]
    ty_ = tr[a, 1, 3] - tr[b, 1, 3]
    tz_ = tr[a, 2, 3] - tr[b, 2, 3]
    d0 = tr[b, 0, 0] * tx_ + tr[b, 1, 0] * ty_ + tr[b, 2, 0] * tz_
    d1 = tr[b, 0, 1] * tx_ + tr[b, 1, 1] * ty_ + tr[b, 2, 1] * tz_
    d2 = tr[b, 0, 2] * tx_ + tr[b, 1, 2] * ty_ + tr[b, 2, 2] * tz_
    m00 = tr[b, 0, 0] * tr[a, 0, 0] + tr[b, 1, 0] * tr[a, 1, 0] + tr[b, 2, 0] * tr[a, 2, 0]
    m01 = tr[b, 0, 0] * tr[a, 0, 1] + tr[b, 1, 0] * tr[a, 1, 1] + tr[b, 2, 0] * tr[a, 2, 1]
    m02 = tr[b, 0, 0] * tr[a, 0, 2] + tr[b, 1, 0] * tr[a, 1, 2] + tr[b, 2, 0] * tr[a, 2, 2]
    m10 = tr[b, 0, 1] * tr[a, 0, 0] + tr[b, 1, 1] * tr[a, 1, 0] + tr[b, 2, 1] * tr[a, 2, 0]
    m11 = tr[b, 0, 1] * tr[a, 0, 1] + tr[b, 1, 1] * tr[a, 1, 1] + tr[b, 2, 1] * tr[a, 2, 1]
    m12 = tr[b, 0, 1] * tr[a, 0, 2] + tr[b, 1, 1] * tr[a, 1, 2] + tr[b, 2, 1] * tr[a, 2, 2]
    m20 = tr[b, 0, 2] * tr[a, 0, 0] + tr[b, 1, 2] * tr[a, 1, 0] + tr[b, 2, 2] * tr[a, 2, 0]
    m21 = tr[b, 0, 2] * tr[a, 0, 1] + tr[b, 1, 2] * tr[a, 1, 1] + tr[b, 2, 2] * tr[a, 2, 1]
    m22 = tr[b, 0, 2] * tr[a, 0, 2] + tr[b, 1, 2] * tr[a, 1, 2] + tr[b, 2, 2] * tr[a, 2, 2]
    a1 = sq[b, 0]
    a2 = sq[b, 1]
    a3 = sq[b, 2]
    e1 = sq[b, 3]
    e2 = sq[b, 4]
    tx = sq[b, 5]
    ty = sq[b, 6]
    rb = radius[b]
    bx = box[b, 0]
    by = box[b, 1]
    bz = box[b, 2]
    for q in range(part_patch[a], part_patch[a + 1]):
        cx = m00 * patch_centre[q, 0] + m01 * patch_centre[q, 1] + m02 * patch_centre[q, 2] + d0
        cy = m10 * patch_centre[q, 0] + m11 * patch_centre[q, 1] + m12 * patch_centre[q, 2] + d1
        cz = m20 * patch_centre[q, 0] + m21 * patch_centre[q, 1] + m22 * patch_centre[q, 2] + d2
        pr = patch_radius[q]
        if abs(cx) - pr > bx or abs(cy) - pr > by or abs(cz) - pr > bz:
            continue
        rr = rb + pr
        if cx * cx + cy * cy + cz * cz > rr * rr:
            continue
        for s in range(patch_start[q], patch_start[q + 1]):
            x = m00 * pts[s, 0] + m01 * pts[s, 1] + m02 * pts[s, 2] + d0
            if abs(x) > bx:
                continue
            y = m10 * pts[s, 0] + m11 * pts[s, 1] + m12 * pts[s, 2] + d1
            if abs(y) > by:
                continue
            z = m20 * pts[s, 0] + m21 * pts[s, 1] + m22 * pts[s, 2] + d2
            if abs(z) > bz:
                continue
            if inside_outside_scalar(a1, a2, a3, e1, e2, tx, ty, x, y, z) < limit:
                return True
    return False


@njit(cache=True, nogil=True)
def _pair_collides(sq, radius, box, pts, patch_centre, patch_radius, patch_start, part_patch, tr, a, b, limit):
    """Bounding-sphere rejection, then samples of a in b and of b in a."""
    dx = tr[a, 0, 3] - tr[b, 0, 3]
    dy = tr[a, 1, 3] - tr[b, 1, 3]
    dz = tr[a, 2, 3] - tr[b, 2, 3]
    rr = radius[a] + radius[b]
    if dx * dx + dy * dy + dz * dz > rr * rr:
        return False
    if _a_into_b(sq, radius, box, pts, patch_centre, patch_radius, patch_start, part_patch, tr, a, b, limit):
        return True
    return _a_into_b(sq, radius, box, pts, patch_centre, patch_radius, patch_start, part_patch, tr, b, a, limit)


@njit(cache=True, nogil=True, parallel=True)
def pairs_collide_kernel(
    sq,
    radius,
    box,
    pts,
    patch_centre,
    patch_radius,
    patch_start,
    part_patch,
    transforms,
    pairs,
    limit,
    out,
):
    """out[n, k] = parts pairs[k] collide in pose n; out is (N, K) bool."""
    for n in prange(transforms.shape[0]):
        tr = transforms[n]
        for k in range(pairs.shape[0]):
            out[n, k] = _pair_collides(
                sq, radius, box, pts, patch_centre, patch_radius, patch_start, part_patch, tr,
                pairs[k, 0], pairs[k, 1], limit,
            )  # fmt: skip


@njit(cache=True, nogil=True, parallel=True)
def any_collide_kernel(
    sq,
    radius,
    box,
    pts,
    patch_centre,
    patch_radius,
    patch_start,
    part_patch,
    transforms,
    pairs,
    limit,
    out,
):
    """out[n] = any pair collides in pose n (stops at the first); out is (N,) bool."""
    for n in prange(transforms.shape[0]):
        tr = transforms[n]
        hit = False
        for k in range(pairs.shape[0]):
            if _pair_collides(
                sq, radius, box, pts, patch_centre, patch_radius, patch_start, part_patch, tr,
                pairs[k, 0], pairs[k, 1], limit,
            ):  # fmt: skip
                hit = True
                break
        out[n] = hit
