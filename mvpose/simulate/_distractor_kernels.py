"""Numba kernels that ray-cast the moving background clutter (people, train).

They reuse the intersections of :mod:`mvpose.simulate._environment_kernels`
and draw only into image rectangles given by the caller (the projected
bounding box of each object), depth-tested against the environment's depth
(camera-frame z, metres).  No kernel compiles at import time.
"""

from __future__ import annotations

from numba import njit

from mvpose.simulate._environment_kernels import (
    INF,
    _ifloor,
    hash3,
    ray_box,
    ray_capsule,
    ray_ellipsoid,
    value_noise,
)


@njit(cache=True, nogil=True)
def _shade_write(i, j, z, nx, ny, nz, cr, cg, cb, light, ambient, env_depth, colour_out, depth_out, mask_out):
    if z >= env_depth[i, j] or z >= depth_out[i, j]:
        return
    lam = max(nx * light[0] + ny * light[1] + nz * light[2], 0.0)
    shade = ambient + (1.0 - ambient) * lam
    colour_out[i, j, 0] = min(cr * shade, 1.0)
    colour_out[i, j, 1] = min(cg * shade, 1.0)
    colour_out[i, j, 2] = min(cb * shade, 1.0)
    depth_out[i, j] = z
    mask_out[i, j] = True


@njit(cache=True, nogil=True)
def render_people_kernel(
    origin,
    dirs,
    zaxis,
    ell_rects,
    ell_centre,
    ell_axes,
    ell_radii,
    ell_colour,
    cap_rects,
    caps,
    cap_colour,
    light,
    ambient,
    env_depth,
    colour_out,
    depth_out,
    mask_out,
):
    """Ray-cast ellipsoids (centre, axes (3,3) rows, radii) and capsules (a, b, radius).

    Each primitive is drawn only in its own pixel rectangle ``*_rects[k]`` =
    (row0, row1, col0, col1), where nearer than both ``env_depth`` and what is
    already in ``depth_out`` (camera z), so the cost is the primitives' image
    area rather than the person's bounding box times the primitive count.
    """
    ox, oy, oz = origin[0], origin[1], origin[2]
    for e in range(ell_rects.shape[0]):
        for i in range(ell_rects[e, 0], ell_rects[e, 1]):
            for j in range(ell_rects[e, 2], ell_rects[e, 3]):
                dx, dy, dz = dirs[i, j, 0], dirs[i, j, 1], dirs[i, j, 2]
                t, nx, ny, nz = ray_ellipsoid(ox, oy, oz, dx, dy, dz, ell_centre[e], ell_axes[e], ell_radii[e])
                if t < INF:
                    z = t * (dx * zaxis[0] + dy * zaxis[1] + dz * zaxis[2])
                    _shade_write(
                        i,
                        j,
                        z,
                        nx,
                        ny,
                        nz,
                        ell_colour[e, 0],
                        ell_colour[e, 1],
                        ell_colour[e, 2],
                        light,
                        ambient,
                        env_depth,
                        colour_out,
                        depth_out,
                        mask_out,
                    )
    for c in range(cap_rects.shape[0]):
        q = caps[c]
        for i in range(cap_rects[c, 0], cap_rects[c, 1]):
            for j in range(cap_rects[c, 2], cap_rects[c, 3]):
                dx, dy, dz = dirs[i, j, 0], dirs[i, j, 1], dirs[i, j, 2]
                t, nx, ny, nz = ray_capsule(ox, oy, oz, dx, dy, dz, q[0], q[1], q[2], q[3], q[4], q[5], q[6])
                if t < INF:
                    z = t * (dx * zaxis[0] + dy * zaxis[1] + dz * zaxis[2])
                    _shade_write(
                        i,
                        j,
                        z,
                        nx,
                        ny,
                        nz,
                        cap_colour[c, 0],
                        cap_colour[c, 1],
                        cap_colour[c, 2],
                        light,
                        ambient,
                        env_depth,
                        colour_out,
                        depth_out,
                        mask_out,
                    )


@njit(cache=True, nogil=True)
def _train_albedo(s, h, nx, nz, car_length, seed, textures):
    """Train colour at distance s (m) behind its front and height h (m) above its floor."""
    if not textures:
        return 0.75, 0.75, 0.78
    if nz > 0.5:  # roof
        return 0.35, 0.36, 0.38
    if abs(nx) > 0.5:  # front / back end: dark with a yellow warning panel
        if 0.3 < h < 1.2:
            return 0.9, 0.75, 0.05
        return 0.12, 0.12, 0.14
    car = _ifloor(s / car_length)
    u = s - car * car_length
    if u < 0.35:  # gap between cars
        return 0.05, 0.05, 0.05
    for door in (0.22 * car_length, 0.78 * car_length):
        if abs(u - door) < 0.65 and h < 2.4:
            if 1.2 < h < 2.1 and abs(u - door) < 0.45:
                return 0.1, 0.13, 0.17
            return 0.45, 0.46, 0.5
    if 1.25 < h < 2.2:
        w = (u % 2.1) / 2.1
        if 0.1 < w < 0.9:  # window, a hint of passengers behind
            g = 0.5 + 0.8 * value_noise(s * 1.7, h * 2.0, seed + 120)
            return 0.08 * g, 0.1 * g, 0.13 * g
    if 0.85 < h < 1.05:
        return 0.75, 0.1, 0.1
    if 2.5 < h < 2.6:
        return 0.1, 0.25, 0.6
    g = 0.92 + 0.08 * hash3(car, _ifloor(h * 3.0), seed + 121)
    return 0.82 * g, 0.82 * g, 0.84 * g


@njit(cache=True, nogil=True)
def render_train_kernel(
    origin,
    dirs,
    zaxis,
    rect,
    box,
    x_front,
    direction,
    car_length,
    seed,
    textures,
    light,
    ambient,
    env_depth,
    colour_out,
    depth_out,
    mask_out,
):
    """The train: axis-aligned ``box`` (x0, y0, z0, x1, y1, z1) whose front is at
    ``x_front`` and moves along ``direction`` (+1 or -1 in x), drawn in pixel
    rows ``rect[0]:rect[1]``, columns ``rect[2]:rect[3]``, depth-tested."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    for i in range(rect[0], rect[1]):
        for j in range(rect[2], rect[3]):
            dx, dy, dz = dirs[i, j, 0], dirs[i, j, 1], dirs[i, j, 2]
            t, nx, ny, nz = ray_box(ox, oy, oz, dx, dy, dz, box[0], box[1], box[2], box[3], box[4], box[5])
            if t == INF:
                continue
            z = t * (dx * zaxis[0] + dy * zaxis[1] + dz * zaxis[2])
            if z >= env_depth[i, j] or z >= depth_out[i, j]:
                continue
            s = direction * (x_front - (ox + t * dx))
            h = oz + t * dz - box[2]
            r, g, b = _train_albedo(s, h, nx, nz, car_length, seed, textures)
            lam = max(nx * light[0] + ny * light[1] + nz * light[2], 0.0)
            shade = ambient + (1.0 - ambient) * lam
            colour_out[i, j, 0] = min(r * shade, 1.0)
            colour_out[i, j, 1] = min(g * shade, 1.0)
            colour_out[i, j, 2] = min(b * shade, 1.0)
            depth_out[i, j] = z
            mask_out[i, j] = True
