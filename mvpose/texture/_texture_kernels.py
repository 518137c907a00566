"""Numba kernels of the texture model (§3.8, eqs. 18–20), batched over pose hypotheses and texels.

Private: :mod:`mvpose.texture.texture_acquisition` and
:mod:`mvpose.texture.texture_model` validate the inputs and call these.

Conventions.  World frame in metres; part transforms (N, P, 4, 4) map a
part's superquadric-local frame to the world (as
:func:`mvpose.body.kinematics.forward_kinematics`).  Texels are given by
part-local surface points and unit normals (:class:`TextureLayout`), each
part's occlusion bounds by a (P, 14) table
(:func:`mvpose.texture.texture_layout.occlusion_bounds`).
Cameras are rows of a (C, :data:`CAM_FIELDS`) float64 table: world ->
camera rotation R (row-major, 9) and translation t (3) (OpenCV), centre (3,
world m), fx, fy, cx, cy (px), distortion k1, k2, p1, p2, k3, width, height
(px) and a usable flag (1 / 0).  ``images`` is a tuple of BGR uint8
(H, W, 3) arrays, one per row (a 1 x 1 dummy where the camera is not
usable); pixel (row i, column j) has its centre at (x, y) = (j, i).
Colours come out in normalised RGB order (r, g, b) = (R, G, B) / L with
``inv_lum`` = 1 / L per camera.

Fusion (§3.8): a texel is sampled from the camera whose ray makes the
smallest angle with the surface normal among the cameras in which the texel
faces the camera (cos > ``min_cos``), lies in front of it, projects inside
its image and is not occluded by another body part on the segment from the
camera centre to the texel.

Hot loops index the input arrays directly instead of taking row views (a
view costs a reference-count update, which threads contend for), and the
per-texel helpers are inlined into the two parallel kernels (``inline=
"always"``: about twice as fast with the ray test, at the price of a
longer first compilation, cached afterwards).  No kernel compiles at import
time.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from mvpose.body._superquadric_kernels import inside_outside_scalar
from mvpose.render._rim_kernels import misses_cones

#: Camera depth (m) in front of which a texel must lie to be sampled.
NEAR_M = 0.05
#: Length (m) to which the minimum of the inside-outside function along a ray is bracketed.
RAY_TOLERANCE_M = 1e-3
#: Columns of the camera table (see the module docstring).
CAM_FIELDS = 27
_GOLDEN = 0.6180339887498949


@njit(cache=True, nogil=True)
def scene_luminance(image, stride):
    """Mean of R + G + B over the pixels [::stride, ::stride] of a BGR uint8 image (the L of §3.8)."""
    h, w, _ = image.shape
    total = 0
    count = 0
    for i in range(0, h, stride):
        row = 0
        for j in range(0, w, stride):
            row += np.int64(image[i, j, 0]) + np.int64(image[i, j, 1]) + np.int64(image[i, j, 2])
            count += 1
        total += row
    return total / max(count, 1)


@njit(cache=True, nogil=True, inline="always")
def _ellipsoid_interval(c0, c1, c2, d0, d1, d2, a1, a2, a3, s):
    """Ray parameters (lo, hi) where c + λ d lies inside the ellipsoid of semi-axes s (a1, a2, a3); lo > hi if none."""
    i0 = 1.0 / (s * a1)
    i1 = 1.0 / (s * a2)
    i2 = 1.0 / (s * a3)
    A = (d0 * i0) ** 2 + (d1 * i1) ** 2 + (d2 * i2) ** 2
    B = 2.0 * (c0 * d0 * i0 * i0 + c1 * d1 * i1 * i1 + c2 * d2 * i2 * i2)
    C = (c0 * i0) ** 2 + (c1 * i1) ** 2 + (c2 * i2) ** 2 - 1.0
    if A <= 0.0:
        if C <= 0.0:
            return -np.inf, np.inf
        return 1.0, 0.0
    disc = B * B - 4.0 * A * C
    if disc < 0.0:
        return 1.0, 0.0
    sq = math.sqrt(disc)
    return (-B - sq) / (2.0 * A), (-B + sq) / (2.0 * A)


@njit(cache=True, nogil=True, inline="always")
def _slab(lo, hi, c, d, half):
    """Narrow (lo, hi) to the ray parameters where |c + λ d| <= half (one axis of a centred box)."""
    if d == 0.0:
        if abs(c) > half:
            return 1.0, 0.0
        return lo, hi
    t0 = (-half - c) / d
    t1 = (half - c) / d
    if t0 > t1:
        t0, t1 = t1, t0
    return max(lo, t0), min(hi, t1)


@njit(cache=True, nogil=True, inline="always")
def _box_interval(lo, hi, c0, c1, c2, d0, d1, d2, b0, b1, b2):
    """Narrow (lo, hi) to the ray parameters inside the centred box of half-extents (b0, b1, b2)."""
    lo, hi = _slab(lo, hi, c0, d0, b0)
    lo, hi = _slab(lo, hi, c1, d1, b1)
    return _slab(lo, hi, c2, d2, b2)


@njit(cache=True, nogil=True, inline="always")
def _f_at(sq, q, c0, c1, c2, d0, d1, d2, lam):
    return inside_outside_scalar(
        sq[q, 0],
        sq[q, 1],
        sq[q, 2],
        sq[q, 3],
        sq[q, 4],
        sq[q, 5],
        sq[q, 6],
        c0 + lam * d0,
        c1 + lam * d1,
        c2 + lam * d2,
    )


@njit(cache=True, nogil=True, inline="always")
def segment_hits_part(cx, cy, cz, px, py, pz, transforms, n, q, sq, bounds):
    """True when the segment from (cx, cy, cz) to (px, py, pz) (world m) passes through part ``q`` of pose ``n``.

    ``transforms`` (N, P, 4, 4) part-local -> world, ``sq`` (P, 7) the superquadrics, ``bounds`` (P, 14)
    their occlusion bounds (inner and outer ellipsoid scale, bounding-sphere radius (m), outer and inner
    box half-extents (m), superset cones; :func:`mvpose.texture.texture_layout.occlusion_bounds`).  Cheap
    rejections first (bounding sphere, outer ellipsoid ∩ outer box); a segment through the inner ellipsoid
    or the inner box hits; one that misses the superset cones (F >= 1 on all of it,
    :func:`mvpose.render._rim_kernels.superset_cones`) does not; one with F < 1 at its middle or an end
    hits; otherwise the minimum of the inside-outside function F along the part of the segment inside the
    outer bounds is bracketed by
    golden-section search to :data:`RAY_TOLERANCE_M` (F is quasi-convex along a line for a convex
    superquadric; the small tapers of the body parts keep that, which the tests check against a 1 mm march
    along the ray) and the segment hits when F < 1 at a probed point.
    """
    dx = px - cx
    dy = py - cy
    dz = pz - cz
    wx = transforms[n, q, 0, 3] - cx
    wy = transforms[n, q, 1, 3] - cy
    wz = transforms[n, q, 2, 3] - cz
    dd = dx * dx + dy * dy + dz * dz
    if dd <= 0.0:
        return False
    lam = (wx * dx + wy * dy + wz * dz) / dd
    lam = min(max(lam, 0.0), 1.0)
    ex = wx - lam * dx
    ey = wy - lam * dy
    ez = wz - lam * dz
    radius = bounds[q, 2]
    if ex * ex + ey * ey + ez * ez > radius * radius:
        return False
    # The segment in the part's local frame: c + λ d, λ in [0, 1] (R^T of the world offsets).
    r00 = transforms[n, q, 0, 0]
    r01 = transforms[n, q, 0, 1]
    r02 = transforms[n, q, 0, 2]
    r10 = transforms[n, q, 1, 0]
    r11 = transforms[n, q, 1, 1]
    r12 = transforms[n, q, 1, 2]
    r20 = transforms[n, q, 2, 0]
    r21 = transforms[n, q, 2, 1]
    r22 = transforms[n, q, 2, 2]
    c0 = -(r00 * wx + r10 * wy + r20 * wz)
    c1 = -(r01 * wx + r11 * wy + r21 * wz)
    c2 = -(r02 * wx + r12 * wy + r22 * wz)
    d0 = r00 * dx + r10 * dy + r20 * dz
    d1 = r01 * dx + r11 * dy + r21 * dz
    d2 = r02 * dx + r12 * dy + r22 * dz
    a1 = sq[q, 0]
    a2 = sq[q, 1]
    a3 = sq[q, 2]
    lo, hi = _ellipsoid_interval(c0, c1, c2, d0, d1, d2, a1, a2, a3, bounds[q, 1])
    lo, hi = _box_interval(max(lo, 0.0), min(hi, 1.0), c0, c1, c2, d0, d1, d2, bounds[q, 3], bounds[q, 4], bounds[q, 5])
    if lo > hi:
        return False
    ilo, ihi = _ellipsoid_interval(c0, c1, c2, d0, d1, d2, a1, a2, a3, bounds[q, 0])
    if max(ilo, 0.0) <= min(ihi, 1.0):
        return True
    ilo, ihi = _box_interval(0.0, 1.0, c0, c1, c2, d0, d1, d2, bounds[q, 6], bounds[q, 7], bounds[q, 8])
    if ilo <= ihi:
        return True
    # Nothing inside the cones, nothing for F to find: no point of the segment has F < 1, so neither the
    # probes below nor the search would (a quarter of the segments that get here, in eq. 20's hypotheses;
    # the cone test costs less than one evaluation of F).
    if misses_cones(bounds, 9, q, c0, c1, c2, d0, d1, d2, lo, hi):
        return False
    # Middle and ends first: most hits in the band between the bounds are found there.
    if _f_at(sq, q, c0, c1, c2, d0, d1, d2, 0.5 * (lo + hi)) < 1.0:
        return True
    if _f_at(sq, q, c0, c1, c2, d0, d1, d2, hi) < 1.0 or _f_at(sq, q, c0, c1, c2, d0, d1, d2, lo) < 1.0:
        return True
    tol = RAY_TOLERANCE_M / math.sqrt(dd)
    a = lo
    b = hi
    x1 = b - _GOLDEN * (b - a)
    x2 = a + _GOLDEN * (b - a)
    f1 = _f_at(sq, q, c0, c1, c2, d0, d1, d2, x1)
    f2 = _f_at(sq, q, c0, c1, c2, d0, d1, d2, x2)
    for _ in range(60):
        if f1 < 1.0 or f2 < 1.0:
            return True
        if b - a <= tol:
            break
        if f1 < f2:
            b = x2
            x2 = x1
            f2 = f1
            x1 = b - _GOLDEN * (b - a)
            f1 = _f_at(sq, q, c0, c1, c2, d0, d1, d2, x1)
        else:
            a = x1
            x1 = x2
            f1 = f2
            x2 = a + _GOLDEN * (b - a)
            f2 = _f_at(sq, q, c0, c1, c2, d0, d1, d2, x2)
    return False


@njit(cache=True, nogil=True, inline="always")
def occluded(cx, cy, cz, px, py, pz, transforms, n, own_part, sq, bounds):
    """True when a body part of pose ``n`` other than ``own_part`` lies on the segment camera centre -> texel."""
    for q in range(transforms.shape[1]):
        if q == own_part:
            continue
        if segment_hits_part(cx, cy, cz, px, py, pz, transforms, n, q, sq, bounds):
            return True
    return False


@njit(cache=True, nogil=True, inline="always")
def fused_texel(transforms, n, part, lx, ly, lz, nx, ny, nz, sq, bounds, cams, min_cos, check_occlusion):
    """Camera chosen for one texel of pose ``n`` and where the texel lands in its image.

    The texel is the part-local point (lx, ly, lz) with unit normal (nx, ny, nz) on ``part``; ``cams`` the
    camera table.  Returns (camera index or -1, x px, y px, cos of the normal-ray angle).  Cameras are
    tried by decreasing cos (ties: lower index first) until one passes every visibility test.
    """
    t00 = transforms[n, part, 0, 0]
    t01 = transforms[n, part, 0, 1]
    t02 = transforms[n, part, 0, 2]
    t10 = transforms[n, part, 1, 0]
    t11 = transforms[n, part, 1, 1]
    t12 = transforms[n, part, 1, 2]
    t20 = transforms[n, part, 2, 0]
    t21 = transforms[n, part, 2, 1]
    t22 = transforms[n, part, 2, 2]
    X0 = t00 * lx + t01 * ly + t02 * lz + transforms[n, part, 0, 3]
    X1 = t10 * lx + t11 * ly + t12 * lz + transforms[n, part, 1, 3]
    X2 = t20 * lx + t21 * ly + t22 * lz + transforms[n, part, 2, 3]
    N0 = t00 * nx + t01 * ny + t02 * nz
    N1 = t10 * nx + t11 * ny + t12 * nz
    N2 = t20 * nx + t21 * ny + t22 * nz
    n_cam = cams.shape[0]
    prev_cos = np.inf
    prev_c = -1
    for _attempt in range(n_cam):
        best = -1
        best_cos = -np.inf
        for c in range(n_cam):
            if cams[c, 26] == 0.0:
                continue
            vx = cams[c, 12] - X0
            vy = cams[c, 13] - X1
            vz = cams[c, 14] - X2
            dot = vx * N0 + vy * N1 + vz * N2
            if dot <= 0.0:
                continue
            cs = dot / math.sqrt(vx * vx + vy * vy + vz * vz)
            after_prev = cs < prev_cos or (cs == prev_cos and c > prev_c)
            if after_prev and cs > min_cos and cs > best_cos:
                best = c
                best_cos = cs
        if best < 0:
            break
        prev_cos = best_cos
        prev_c = best
        zc = cams[best, 6] * X0 + cams[best, 7] * X1 + cams[best, 8] * X2 + cams[best, 11]
        if zc <= NEAR_M:
            continue
        xn = (cams[best, 0] * X0 + cams[best, 1] * X1 + cams[best, 2] * X2 + cams[best, 9]) / zc
        yn = (cams[best, 3] * X0 + cams[best, 4] * X1 + cams[best, 5] * X2 + cams[best, 10]) / zc
        # Lens distortion as cv2.projectPoints (mvpose.cameras._projection_kernels.distort_normalized).
        k1 = cams[best, 19]
        k2 = cams[best, 20]
        p1 = cams[best, 21]
        p2 = cams[best, 22]
        k3 = cams[best, 23]
        r2 = xn * xn + yn * yn
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = xn * radial + 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
        yd = yn * radial + p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
        x = cams[best, 15] * xd + cams[best, 17]
        y = cams[best, 16] * yd + cams[best, 18]
        if not (0.0 <= x <= cams[best, 24] - 1.0 and 0.0 <= y <= cams[best, 25] - 1.0):
            continue
        if check_occlusion:
            if occluded(cams[best, 12], cams[best, 13], cams[best, 14], X0, X1, X2, transforms, n, part, sq, bounds):
                continue
        return best, x, y, best_cos
    return -1, 0.0, 0.0, 0.0


@njit(cache=True, nogil=True, inline="always")
def bilinear_rgb(image, x, y):
    """Bilinear (R, G, B) of a BGR uint8 image at pixel coordinates (x, y) in [0, w-1] x [0, h-1]."""
    h, w, _ = image.shape
    j0 = min(int(x), w - 1)  # x, y >= 0: truncation is the floor
    i0 = min(int(y), h - 1)
    j1 = min(j0 + 1, w - 1)
    i1 = min(i0 + 1, h - 1)
    fx = x - j0
    fy = y - i0
    w00 = (1.0 - fx) * (1.0 - fy)
    w01 = fx * (1.0 - fy)
    w10 = (1.0 - fx) * fy
    w11 = fx * fy
    r = w00 * image[i0, j0, 2] + w01 * image[i0, j1, 2] + w10 * image[i1, j0, 2] + w11 * image[i1, j1, 2]
    g = w00 * image[i0, j0, 1] + w01 * image[i0, j1, 1] + w10 * image[i1, j0, 1] + w11 * image[i1, j1, 1]
    b = w00 * image[i0, j0, 0] + w01 * image[i0, j1, 0] + w10 * image[i1, j0, 0] + w11 * image[i1, j1, 0]
    return r, g, b


@njit(cache=True, nogil=True, parallel=True)
def acquire_kernel(
    images,
    inv_lum,
    transforms,
    texels,
    tex_part,
    tex_points,
    tex_normals,
    sq,
    bounds,
    cams,
    min_cos,
    check_occlusion,
    colours_out,
    camera_out,
    cos_out,
):
    """Fused texture maps of N poses at the texels ``texels`` (M,): colours (N, M, 3) normalised RGB.

    Writes ``camera_out`` (N, M) int64 (the chosen camera, -1 where no camera sees the texel; its colour
    is then NaN) and ``cos_out`` (N, M) (cos of the normal-ray angle, 0 where unseen).  Parallel over
    (pose, texel) pairs; each pair writes only its own entries.
    """
    n = transforms.shape[0]
    m = texels.shape[0]
    for idx in prange(n * m):
        i = idx // m
        k = idx - i * m
        t = texels[k]
        cam, x, y, cs = fused_texel(
            transforms,
            i,
            tex_part[t],
            tex_points[t, 0],
            tex_points[t, 1],
            tex_points[t, 2],
            tex_normals[t, 0],
            tex_normals[t, 1],
            tex_normals[t, 2],
            sq,
            bounds,
            cams,
            min_cos,
            check_occlusion,
        )
        camera_out[i, k] = cam
        cos_out[i, k] = cs
        if cam < 0:
            colours_out[i, k, 0] = np.nan
            colours_out[i, k, 1] = np.nan
            colours_out[i, k, 2] = np.nan
        else:
            r, g, b = bilinear_rgb(images[cam], x, y)
            s = inv_lum[cam]
            colours_out[i, k, 0] = r * s
            colours_out[i, k, 1] = g * s
            colours_out[i, k, 2] = b * s


@njit(cache=True, nogil=True, parallel=True)
def hypothesis_distance_kernel(
    images,
    inv_lum,
    transforms,
    texels,
    tex_part,
    tex_points,
    tex_normals,
    sq,
    bounds,
    cams,
    min_cos,
    check_occlusion,
    mean,
    inv_var,
    cap,
    sum_out,
    count_out,
):
    """Per pose and part, the sum and count of the eq. 20 texel distances against the model (in place).

    ``texels`` (M,) are the model's textured texels to compare; ``mean`` (T, 3) and ``inv_var`` (T,)
    (1 / σ², floored by the caller) the model.  For each pose n and texel t seen by some camera (fused as in
    :func:`acquire_kernel`), d = min(sqrt(|X − μ|² / σ²), cap) is added to ``sum_out[n, part]`` and 1 to
    ``count_out[n, part]`` ((N, P) arrays, zeroed by the caller).  Parallel over poses: each pose writes its
    own row only.
    """
    n = transforms.shape[0]
    m = texels.shape[0]
    for i in prange(n):
        for k in range(m):
            t = texels[k]
            b = tex_part[t]
            cam, x, y, _cs = fused_texel(
                transforms,
                i,
                b,
                tex_points[t, 0],
                tex_points[t, 1],
                tex_points[t, 2],
                tex_normals[t, 0],
                tex_normals[t, 1],
                tex_normals[t, 2],
                sq,
                bounds,
                cams,
                min_cos,
                check_occlusion,
            )
            if cam < 0:
                continue
            r, g, bb = bilinear_rgb(images[cam], x, y)
            s = inv_lum[cam]
            e0 = r * s - mean[t, 0]
            e1 = g * s - mean[t, 1]
            e2 = bb * s - mean[t, 2]
            d = math.sqrt((e0 * e0 + e1 * e1 + e2 * e2) * inv_var[t])
            sum_out[i, b] += min(d, cap)
            count_out[i, b] += 1


@njit(cache=True, nogil=True)
def map_distance_kernel(colours, valid, mean, inv_var, textured, tex_part, cap, sum_out, count_out):
    """Eq. 20 sums for acquired maps: colours (N, T, 3), valid (N, T) against the model; (N, P) out, in place.

    Only texels textured in both the map (``valid``) and the model (``textured``) count.
    """
    n, t_count = valid.shape
    for i in range(n):
        for t in range(t_count):
            if not (valid[i, t] and textured[t]):
                continue
            e0 = colours[i, t, 0] - mean[t, 0]
            e1 = colours[i, t, 1] - mean[t, 1]
            e2 = colours[i, t, 2] - mean[t, 2]
            d = math.sqrt((e0 * e0 + e1 * e1 + e2 * e2) * inv_var[t])
            sum_out[i, tex_part[t]] += min(d, cap)
            count_out[i, tex_part[t]] += 1


@njit(cache=True, nogil=True)
def update_kernel(mean, variance, textured, n_updates, colours, valid, alpha, initial_variance):
    """Eqs. 18–19 for every texel seen in ``colours`` (T, 3) (``valid`` (T,)), in place.

    A texel seen for the first time is initialised with μ = X, σ² = ``initial_variance``; afterwards
    μ_t = (1 − α) μ_{t−1} + α X_t and σ²_t = (1 − α) σ²_{t−1} + α (X_t − μ_t)ᵀ(X_t − μ_t) (with the new μ_t,
    as eq. 19 is written).  Texels not seen keep their state.
    """
    for t in range(valid.shape[0]):
        if not valid[t]:
            continue
        if not textured[t]:
            mean[t, 0] = colours[t, 0]
            mean[t, 1] = colours[t, 1]
            mean[t, 2] = colours[t, 2]
            variance[t] = initial_variance
            textured[t] = True
        else:
            sq = 0.0
            for ch in range(3):
                mu = (1.0 - alpha) * mean[t, ch] + alpha * colours[t, ch]
                mean[t, ch] = mu
                sq += (colours[t, ch] - mu) ** 2
            variance[t] = (1.0 - alpha) * variance[t] + alpha * sq
        n_updates[t] += 1
