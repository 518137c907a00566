"""Numba kernels of the simulated platform: ray–primitive intersections, procedural
textures and the per-pixel ray caster of the static scene.

All geometry is in the world frame (metres, +Z up, floor z = 0).  Rays are
``o + t d`` with unit ``d``; every intersection returns ``t`` (metres along
the ray, ``inf`` on a miss) and the outward unit normal.  The kernels are
reused by :mod:`mvpose.simulate._distractor_kernels`.  No kernel compiles at
import time.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

#: Rays start this far (m) from the surface they leave; hits nearer are ignored.
EPS = 1e-6
INF = np.inf

# Materials (texture programs) of the static scene.
MAT_FLOOR = 1
MAT_CEILING = 2
MAT_POSTER_WALL = 3
MAT_BRICK_WALL = 4
MAT_AD_WALL = 5
MAT_CONCRETE_WALL = 6
MAT_PILLAR = 7
MAT_BENCH = 8
MAT_KIOSK = 9


# -- ray / primitive intersections ---------------------------------------------


@njit(cache=True, nogil=True)
def ray_box(ox, oy, oz, dx, dy, dz, x0, y0, z0, x1, y1, z1):
    """Axis-aligned box [x0,x1]x[y0,y1]x[z0,z1] (slab method) -> (t, nx, ny, nz)."""
    tn = -INF
    tf = INF
    axis = -1
    o = (ox, oy, oz)
    d = (dx, dy, dz)
    lo = (x0, y0, z0)
    hi = (x1, y1, z1)
    for a in range(3):
        if d[a] == 0.0:
            if o[a] < lo[a] or o[a] > hi[a]:
                return INF, 0.0, 0.0, 0.0
            continue
        inv = 1.0 / d[a]
        ta = (lo[a] - o[a]) * inv
        tb = (hi[a] - o[a]) * inv
        if ta > tb:
            ta, tb = tb, ta
        if ta > tn:
            tn = ta
            axis = a
        if tb < tf:
            tf = tb
    if tn > tf or tf <= EPS or axis < 0 or tn <= EPS:
        return INF, 0.0, 0.0, 0.0
    s = -1.0 if d[axis] > 0.0 else 1.0
    if axis == 0:
        return tn, s, 0.0, 0.0
    if axis == 1:
        return tn, 0.0, s, 0.0
    return tn, 0.0, 0.0, s


@njit(cache=True, nogil=True)
def ray_vertical_cylinder(ox, oy, oz, dx, dy, dz, cx, cy, r, z0, z1):
    """Capped vertical cylinder (axis x=cx, y=cy, z in [z0, z1], radius r) -> (t, nx, ny, nz)."""
    best = INF
    nx = 0.0
    ny = 0.0
    nz = 0.0
    px = ox - cx
    py = oy - cy
    a = dx * dx + dy * dy
    if a > 0.0:
        b = px * dx + py * dy
        c = px * px + py * py - r * r
        disc = b * b - a * c
        if disc >= 0.0:
            t = (-b - math.sqrt(disc)) / a
            z = oz + t * dz
            if t > EPS and z0 <= z <= z1:
                best = t
                nx = (px + t * dx) / r
                ny = (py + t * dy) / r
    if dz != 0.0:
        for zc, s in ((z1, 1.0), (z0, -1.0)):
            t = (zc - oz) / dz
            if EPS < t < best:
                qx = px + t * dx
                qy = py + t * dy
                if qx * qx + qy * qy <= r * r:
                    best = t
                    nx = 0.0
                    ny = 0.0
                    nz = s
    return best, nx, ny, nz


@njit(cache=True, nogil=True)
def ray_ellipsoid(ox, oy, oz, dx, dy, dz, centre, axes, radii):
    """Ellipsoid: local q = axes @ (p - centre) (rows of ``axes`` = local unit axes in
    world), sum (q_i / radii_i)^2 = 1 -> (t, nx, ny, nz)."""
    px = ox - centre[0]
    py = oy - centre[1]
    pz = oz - centre[2]
    o0 = (axes[0, 0] * px + axes[0, 1] * py + axes[0, 2] * pz) / radii[0]
    o1 = (axes[1, 0] * px + axes[1, 1] * py + axes[1, 2] * pz) / radii[1]
    o2 = (axes[2, 0] * px + axes[2, 1] * py + axes[2, 2] * pz) / radii[2]
    d0 = (axes[0, 0] * dx + axes[0, 1] * dy + axes[0, 2] * dz) / radii[0]
    d1 = (axes[1, 0] * dx + axes[1, 1] * dy + axes[1, 2] * dz) / radii[1]
    d2 = (axes[2, 0] * dx + axes[2, 1] * dy + axes[2, 2] * dz) / radii[2]
    a = d0 * d0 + d1 * d1 + d2 * d2
    b = o0 * d0 + o1 * d1 + o2 * d2
    c = o0 * o0 + o1 * o1 + o2 * o2 - 1.0
    disc = b * b - a * c
    if disc < 0.0:
        return INF, 0.0, 0.0, 0.0
    t = (-b - math.sqrt(disc)) / a
    if t <= EPS:
        return INF, 0.0, 0.0, 0.0
    g0 = (o0 + t * d0) / radii[0]
    g1 = (o1 + t * d1) / radii[1]
    g2 = (o2 + t * d2) / radii[2]
    nx = axes[0, 0] * g0 + axes[1, 0] * g1 + axes[2, 0] * g2
    ny = axes[0, 1] * g0 + axes[1, 1] * g1 + axes[2, 1] * g2
    nz = axes[0, 2] * g0 + axes[1, 2] * g1 + axes[2, 2] * g2
    s = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    return t, nx * s, ny * s, nz * s


@njit(cache=True, nogil=True)
def ray_capsule(ox, oy, oz, dx, dy, dz, ax, ay, az, bx, by, bz, r):
    """Capsule (segment a-b swept by a sphere of radius r); unit d -> (t, nx, ny, nz)."""
    bax = bx - ax
    bay = by - ay
    baz = bz - az
    oax = ox - ax
    oay = oy - ay
    oaz = oz - az
    baba = bax * bax + bay * bay + baz * baz
    bard = bax * dx + bay * dy + baz * dz
    baoa = bax * oax + bay * oay + baz * oaz
    rdoa = dx * oax + dy * oay + dz * oaz
    oaoa = oax * oax + oay * oay + oaz * oaz
    A = baba - bard * bard
    t = INF
    if A > 1e-12 * baba:
        B = baba * rdoa - baoa * bard
        C = baba * oaoa - baoa * baoa - r * r * baba
        h = B * B - A * C
        if h < 0.0:
            return INF, 0.0, 0.0, 0.0
        tb = (-B - math.sqrt(h)) / A
        y = baoa + tb * bard
        if 0.0 < y < baba and tb > EPS:
            t = tb
    if t == INF:  # the caps: nearest sphere at either end
        for cx, cy, cz in ((ax, ay, az), (bx, by, bz)):
            qx = ox - cx
            qy = oy - cy
            qz = oz - cz
            b = dx * qx + dy * qy + dz * qz
            c = qx * qx + qy * qy + qz * qz - r * r
            h = b * b - c
            if h >= 0.0:
                ts = -b - math.sqrt(h)
                if EPS < ts < t:
                    t = ts
        if t == INF:
            return INF, 0.0, 0.0, 0.0
    px = ox + t * dx - ax
    py = oy + t * dy - ay
    pz = oz + t * dz - az
    s = (px * bax + py * bay + pz * baz) / baba if baba > 0.0 else 0.0
    s = min(max(s, 0.0), 1.0)
    nx = px - s * bax
    ny = py - s * bay
    nz = pz - s * baz
    inv = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    return t, nx * inv, ny * inv, nz * inv


# -- procedural texture helpers -----------------------------------------------


@njit(cache=True, nogil=True)
def _ifloor(x):
    """floor(x) as an integer (the same type with and without the JIT)."""
    return int(math.floor(x))  # noqa: RUF046


@njit(cache=True, nogil=True)
def hash3(i, j, k):
    """Integer hash of three integers -> float in [0, 1); same with or without the JIT."""
    h = ((i * 73856093) ^ (j * 19349663) ^ (k * 83492791)) & 0xFFFFFFFF
    h = ((h ^ (h >> 13)) * 1274126177) & 0xFFFFFFFF
    h = ((h ^ (h >> 16)) * 2246822519) & 0xFFFFFFFF
    h = h ^ (h >> 15)
    return (h & 0xFFFFFF) / 16777216.0


@njit(cache=True, nogil=True)
def value_noise(x, y, seed):
    """Smooth value noise in [0, 1) with unit cell size."""
    ix = _ifloor(x)
    iy = _ifloor(y)
    fx = float(ix)
    fy = float(iy)
    u = x - fx
    v = y - fy
    u = u * u * (3.0 - 2.0 * u)
    v = v * v * (3.0 - 2.0 * v)
    a = hash3(ix, iy, seed)
    b = hash3(ix + 1, iy, seed)
    c = hash3(ix, iy + 1, seed)
    d = hash3(ix + 1, iy + 1, seed)
    return a + (b - a) * u + (c - a) * v + (a - b - c + d) * u * v


@njit(cache=True, nogil=True)
def fbm(x, y, seed):
    """Three octaves of value noise, in [0, 1)."""
    return (
        0.57 * value_noise(x, y, seed)
        + 0.29 * value_noise(2.03 * x + 17.1, 2.03 * y + 5.3, seed + 1)
        + 0.14 * value_noise(4.1 * x - 3.7, 4.1 * y + 9.2, seed + 2)
    )


@njit(cache=True, nogil=True)
def _rect(u, v, u0, v0, u1, v1):
    return u0 <= u <= u1 and v0 <= v <= v1


# -- materials ----------------------------------------------------------------


@njit(cache=True, nogil=True)
def _floor_albedo(x, y, textures, seed, safety_y, edge_y, track):
    if track and y > edge_y:  # rail track: gravel, sleepers, two rails
        if not textures:
            return 0.30, 0.28, 0.25
        rail = edge_y + 1.0
        for ry in (rail, rail + 1.45):
            if abs(y - ry) < 0.04:
                return 0.55, 0.55, 0.58
        if edge_y + 0.55 < y < edge_y + 2.45 and (x % 0.65) < 0.24:
            g = 0.8 + 0.3 * value_noise(x * 8.0, y * 2.0, seed + 40)
            return 0.30 * g, 0.21 * g, 0.14 * g
        g = 0.55 + 0.7 * hash3(_ifloor(x * 45.0), _ifloor(y * 45.0), seed + 41)
        g *= 0.7 + 0.5 * fbm(x * 0.8, y * 0.8, seed + 42)
        return 0.25 * g, 0.23 * g, 0.20 * g
    if abs(y - safety_y) < 0.06:  # the yellow safety line
        if not textures:
            return 0.85, 0.70, 0.05
        g = 0.85 + 0.15 * fbm(x * 3.0, y * 3.0, seed + 43)
        return 0.85 * g, 0.70 * g, 0.05 * g
    if not textures:
        return 0.55, 0.53, 0.50
    if y > safety_y + 0.06:  # edge stones
        g = 0.8 + 0.2 * fbm(x * 5.0, y * 5.0, seed + 44)
        return 0.70 * g, 0.69 * g, 0.66 * g
    tile = 0.6
    tx = x / tile
    ty = y / tile
    ix = _ifloor(tx)
    iy = _ifloor(ty)
    gx = tx - ix
    gy = ty - iy
    if gx < 0.02 or gy < 0.02:  # grout
        return 0.28, 0.27, 0.26
    h = hash3(ix, iy, seed + 45)
    tone = 0.85 + 0.3 * h
    grime = 0.7 + 0.35 * fbm(x * 1.3, y * 1.3, seed + 46)
    speck = 0.9 + 0.2 * hash3(_ifloor(x * 60.0), _ifloor(y * 60.0), seed + 47)
    g = tone * grime * speck
    return 0.58 * g, 0.55 * g, 0.50 * g


@njit(cache=True, nogil=True)
def _poster_colour(k, seed):
    h = hash3(k, 3, seed + 50)
    if h < 0.2:
        return 0.8, 0.15, 0.12
    if h < 0.4:
        return 0.1, 0.35, 0.75
    if h < 0.6:
        return 0.95, 0.75, 0.1
    if h < 0.8:
        return 0.15, 0.6, 0.3
    return 0.85, 0.85, 0.85


@njit(cache=True, nogil=True)
def _poster_wall_albedo(u, z, textures, seed):
    """Cream metro tiles with a row of coloured posters (u along the wall, z up)."""
    if not textures:
        return 0.75, 0.72, 0.62
    k = _ifloor(u / 3.0)
    lu = u - 3.0 * k
    if 0.8 < lu < 2.2 and 1.1 < z < 2.3:
        r, g, b = _poster_colour(k, seed)
        pu = (lu - 0.8) / 1.4
        pz = (z - 1.1) / 1.2
        if pu < 0.05 or pu > 0.95 or pz < 0.04 or pz > 0.96:
            return 0.9, 0.9, 0.88
        if pz > 0.7 and int(pu * 12.0) % 2 == 0 and int(pz * 30.0) % 3 == 0:
            return 0.1, 0.1, 0.1  # a title
        if (pu - 0.5) ** 2 + (pz - 0.4) ** 2 < 0.06:
            r2, g2, b2 = _poster_colour(k + 7, seed)
            return r2, g2, b2
        return r, g, b
    if z > 3.2:
        return 0.2, 0.22, 0.25
    iu = _ifloor(u / 0.2)
    iz = _ifloor(z / 0.1)
    if u / 0.2 - iu < 0.04 or z / 0.1 - iz < 0.08:
        return 0.5, 0.5, 0.46
    g = 0.9 + 0.1 * hash3(iu, iz, seed + 51)
    g *= 0.85 + 0.2 * fbm(u * 0.7, z * 0.7, seed + 52)
    return 0.82 * g, 0.79 * g, 0.68 * g


@njit(cache=True, nogil=True)
def _brick_albedo(u, z, textures, seed):
    if not textures:
        return 0.55, 0.25, 0.18
    bw = 0.3
    bh = 0.1
    iz = _ifloor(z / bh)
    uu = u / bw + 0.5 * (iz % 2)
    iu = _ifloor(uu)
    if uu - iu < 0.04 or z / bh - iz < 0.1:
        return 0.5, 0.4, 0.35
    h = hash3(iu, iz, seed + 60)
    g = (0.75 + 0.35 * h) * (0.85 + 0.25 * fbm(u * 2.0, z * 2.0, seed + 61))
    return 0.58 * g, 0.26 * g, 0.17 * g


@njit(cache=True, nogil=True)
def _ad_wall_albedo(u, z, textures, seed):
    """Blue-grey panels with large light-box adverts."""
    if not textures:
        return 0.35, 0.42, 0.5
    k = _ifloor(u / 4.0)
    lu = u - 4.0 * k
    if 0.5 < lu < 3.5 and 0.9 < z < 2.6:
        pu = (lu - 0.5) / 3.0
        pz = (z - 0.9) / 1.7
        r, g, b = _poster_colour(k + 11, seed)
        if pu < 0.03 or pu > 0.97 or pz < 0.05 or pz > 0.95:
            return 0.15, 0.15, 0.15
        band = int(pz * 5.0 + 2.0 * pu) % 3
        if band == 0:
            return min(1.0, r * 1.1 + 0.1), min(1.0, g * 1.1 + 0.1), min(1.0, b * 1.1 + 0.1)
        if band == 1:
            return 0.95, 0.95, 0.92
        return r * 0.6, g * 0.6, b * 0.6
    panel = _ifloor(u / 1.0)
    if u - panel < 0.02:
        return 0.15, 0.17, 0.2
    g = 0.9 + 0.1 * hash3(panel, 0, seed + 62)
    return 0.33 * g, 0.4 * g, 0.48 * g


@njit(cache=True, nogil=True)
def _concrete_albedo(u, z, textures, seed):
    if not textures:
        return 0.6, 0.6, 0.58
    g = 0.75 + 0.35 * fbm(u * 1.5, z * 1.5, seed + 70)
    if z < 0.3:
        g *= 0.6
    return 0.6 * g, 0.6 * g, 0.58 * g


@njit(cache=True, nogil=True)
def _ceiling_albedo(x, y, textures, seed):
    """Dark ceiling with bright strip lights; returns (r, g, b, emissive)."""
    if not textures:
        return 0.3, 0.3, 0.32, False
    if (x % 3.0) < 0.35 and (y % 2.0) < 1.4:
        return 1.0, 0.97, 0.9, True
    g = 0.8 + 0.2 * fbm(x, y, seed + 80)
    return 0.28 * g, 0.28 * g, 0.3 * g, False


@njit(cache=True, nogil=True)
def _pillar_albedo(angle_u, z, textures, seed, k):
    if not textures:
        return 0.15, 0.45, 0.42
    if z < 0.15:
        return 0.12, 0.12, 0.12
    if 1.8 < z < 2.0:
        return 0.9, 0.9, 0.88
    if 1.35 < z < 1.75 and (angle_u % 1.2) < 0.5:  # a small sign
        return 0.95, 0.8, 0.1
    g = 0.85 + 0.2 * fbm(angle_u * 2.0, z * 2.0, seed + 90 + k)
    return 0.15 * g, 0.45 * g, 0.42 * g


@njit(cache=True, nogil=True)
def _bench_albedo(along, z, ztop, textures, seed):
    if not textures:
        return 0.45, 0.3, 0.18
    if z < ztop - 0.06:  # legs/frame
        return 0.2, 0.2, 0.22
    slat = _ifloor(along * 7.0)
    g = 0.8 + 0.3 * hash3(slat, 1, seed + 100) * (0.8 + 0.4 * value_noise(along * 20.0, 0.5, seed))
    return 0.45 * g, 0.3 * g, 0.18 * g


@njit(cache=True, nogil=True)
def _kiosk_albedo(u, z, textures, seed):
    if not textures:
        return 0.7, 0.15, 0.12
    if 1.0 < z < 1.9 and 0.2 < (u % 1.6) < 1.4:
        return 0.12, 0.16, 0.2  # shop window
    if 2.1 < z < 2.35:
        return 0.95, 0.95, 0.95
    g = 0.9 + 0.1 * fbm(u * 3.0, z * 3.0, seed + 110)
    return 0.7 * g, 0.15 * g, 0.12 * g


@njit(cache=True, nogil=True)
def _box_face_uv(px, py, nx, ny):
    """Horizontal texture coordinate on a vertical box face (along the face)."""
    if abs(nx) > 0.5:
        return py
    return px


@njit(cache=True, nogil=True)
def _occluded(px, py, pz, lx, ly, lz, boxes, cylinders):
    """Whether the ray from p towards the light hits a prop (box or cylinder)."""
    for b in range(boxes.shape[0]):
        bb = boxes[b]
        t = ray_box(px, py, pz, lx, ly, lz, bb[0], bb[1], bb[2], bb[3], bb[4], bb[5])[0]
        if t < INF:
            return True
    for c in range(cylinders.shape[0]):
        cy = cylinders[c]
        t = ray_vertical_cylinder(px, py, pz, lx, ly, lz, cy[0], cy[1], cy[2], cy[3], cy[4])[0]
        if t < INF:
            return True
    return False


@njit(cache=True, nogil=True, parallel=True)
def render_environment_kernel(
    origin,
    dirs,
    zaxis,
    floor_z,
    ceiling_z,
    boxes,
    box_material,
    box_id,
    cylinders,
    cylinder_id,
    shadow_boxes,
    shadow_cylinders,
    light,
    ambient,
    textures,
    seed,
    safety_y,
    edge_y,
    track,
    colour_out,
    depth_out,
    id_out,
):
    """Ray-cast the static scene: per pixel (row i, column j) with unit ray ``dirs[i, j]``
    from ``origin``, the nearest of floor plane, ceiling plane, boxes and vertical
    cylinders.  Lambert shading ``albedo * (ambient + (1 - ambient) max(0, n.L))``
    with props casting hard shadows; depth = t * (d . zaxis) (camera z, m)."""
    h, w = dirs.shape[0], dirs.shape[1]
    ox, oy, oz = origin[0], origin[1], origin[2]
    lx, ly, lz = light[0], light[1], light[2]
    for i in prange(h):
        for j in range(w):
            dx, dy, dz = dirs[i, j, 0], dirs[i, j, 1], dirs[i, j, 2]
            best = INF
            nx = 0.0
            ny = 0.0
            nz = 0.0
            kind = 0  # 1 floor, 2 ceiling, 3 box, 4 cylinder
            which = -1
            if dz < 0.0:
                t = (floor_z - oz) / dz
                if t > EPS:
                    best, nx, ny, nz, kind = t, 0.0, 0.0, 1.0, 1
            elif dz > 0.0:
                t = (ceiling_z - oz) / dz
                if t > EPS:
                    best, nx, ny, nz, kind = t, 0.0, 0.0, -1.0, 2
            for b in range(boxes.shape[0]):
                bb = boxes[b]
                t, ax, ay, az = ray_box(ox, oy, oz, dx, dy, dz, bb[0], bb[1], bb[2], bb[3], bb[4], bb[5])
                if t < best:
                    best, nx, ny, nz, kind, which = t, ax, ay, az, 3, b
            for c in range(cylinders.shape[0]):
                cy = cylinders[c]
                t, ax, ay, az = ray_vertical_cylinder(ox, oy, oz, dx, dy, dz, cy[0], cy[1], cy[2], cy[3], cy[4])
                if t < best:
                    best, nx, ny, nz, kind, which = t, ax, ay, az, 4, c
            if kind == 0:
                colour_out[i, j, 0] = 0.02
                colour_out[i, j, 1] = 0.02
                colour_out[i, j, 2] = 0.03
                depth_out[i, j] = np.inf
                id_out[i, j] = 0
                continue
            px = ox + best * dx
            py = oy + best * dy
            pz = oz + best * dz
            emissive = False
            if kind == 1:
                r, g, b = _floor_albedo(px, py, textures, seed, safety_y, edge_y, track)
                oid = 1
            elif kind == 2:
                r, g, b, emissive = _ceiling_albedo(px, py, textures, seed)
                oid = 2
            elif kind == 3:
                mat = box_material[which]
                oid = box_id[which]
                u = _box_face_uv(px, py, nx, ny)
                if mat == MAT_POSTER_WALL:
                    r, g, b = _poster_wall_albedo(u, pz - floor_z, textures, seed)
                elif mat == MAT_BRICK_WALL:
                    r, g, b = _brick_albedo(u, pz - floor_z, textures, seed)
                elif mat == MAT_AD_WALL:
                    r, g, b = _ad_wall_albedo(u, pz - floor_z, textures, seed)
                elif mat == MAT_BENCH:
                    r, g, b = _bench_albedo(u, pz - floor_z, boxes[which, 5], textures, seed)
                elif mat == MAT_KIOSK:
                    r, g, b = _kiosk_albedo(u, pz - floor_z, textures, seed)
                else:
                    r, g, b = _concrete_albedo(u, pz - floor_z, textures, seed)
            else:
                cy = cylinders[which]
                oid = cylinder_id[which]
                ang = math.atan2(py - cy[1], px - cy[0]) * cy[2]
                r, g, b = _pillar_albedo(ang, pz - floor_z, textures, seed, which)
            if emissive:
                shade = 1.0
            else:
                lam = nx * lx + ny * ly + nz * lz
                if lam > 0.0 and _occluded(
                    px + 1e-4 * nx,
                    py + 1e-4 * ny,
                    pz + 1e-4 * nz,
                    lx,
                    ly,
                    lz,
                    shadow_boxes,
                    shadow_cylinders,
                ):
                    lam = 0.0
                shade = ambient + (1.0 - ambient) * max(lam, 0.0)
            colour_out[i, j, 0] = min(r * shade, 1.0)
            colour_out[i, j, 1] = min(g * shade, 1.0)
            colour_out[i, j, 2] = min(b * shade, 1.0)
            depth_out[i, j] = best * (dx * zaxis[0] + dy * zaxis[1] + dz * zaxis[2])
            id_out[i, j] = oid
