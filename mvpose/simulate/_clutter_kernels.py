"""Numba kernel of the textured clutter painted over the static scene (:mod:`mvpose.simulate.clutter`)."""

from __future__ import annotations

import math

from numba import njit

from mvpose.simulate._environment_kernels import _ifloor, hash3


@njit(cache=True, nogil=True)
def clutter_kernel(origin, dirs, zaxis, depth, cell, strength, seed, palette, colour):
    """Paint clutter over ``colour`` (H, W, 3) float32 linear RGB in place.

    Each pixel's surface point is ``origin + dirs[i, j] * depth[i, j] / (dirs[i, j] . zaxis)`` (``depth`` is
    camera z, inf where nothing is hit).  Space is cut into cubes of ``15 * cell`` metres: a fifth of them
    are flat-coloured patches (a ``palette`` (K, 3) colour at a level of 0.5-0.9); in the others the surface
    albedo is multiplied by ``1 - strength * v`` with v uniform per cube of ``cell`` metres (a solid texture,
    so it lies on every surface; offset lattices keep cube faces off the scene's planes).
    """
    h, w = depth.shape
    big = 15.0 * cell
    n_pal = palette.shape[0]
    ox, oy, oz = origin[0], origin[1], origin[2]
    for i in range(h):
        for j in range(w):
            d = depth[i, j]
            if not math.isfinite(d):
                continue
            dx, dy, dz = dirs[i, j, 0], dirs[i, j, 1], dirs[i, j, 2]
            zc = dx * zaxis[0] + dy * zaxis[1] + dz * zaxis[2]
            if zc <= 1e-9:
                continue
            t = d / zc
            px = ox + t * dx
            py = oy + t * dy
            pz = oz + t * dz
            ci = _ifloor(px / big + 0.293)
            cj = _ifloor(py / big + 0.617)
            ck = _ifloor(pz / big + 0.151)
            if hash3(ci + 7919 * seed, cj, ck) < 0.2:
                k = min(int(hash3(ci, cj + 31 * seed, ck) * n_pal), n_pal - 1)
                level = 0.5 + 0.4 * hash3(ci, cj, ck + 17 * seed)
                for c in range(3):
                    colour[i, j, c] = palette[k, c] * level
                continue
            fi = _ifloor(px / cell + 0.371)
            fj = _ifloor(py / cell + 0.829)
            fk = _ifloor(pz / cell + 0.533)
            f = 1.0 - strength * hash3(fi + 104729 * seed, fj, fk)
            for c in range(3):
                colour[i, j, c] = colour[i, j, c] * f
