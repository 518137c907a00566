"""Numba kernel of the exact Euclidean distance transform of an edge image (integer arithmetic).

Used for the features' chamfer images (:func:`mvpose.render.edges.distance_transform`) and the
exemplars' (:mod:`mvpose.library.exemplars`).  Everything is integer up to the final square root, so
the result is the same on every call, thread count and machine (``cv2.distanceTransform`` with
``DIST_MASK_PRECISE`` is not: its float32 result differs between calls in the last bit).  No kernel
compiles at import.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def quantised_sqrt_table(n, q_per_px):
    """(n,) uint8 ``min(255, round(sqrt(k) * q_per_px))`` for k < n: the quantised DT of a squared distance k."""
    lut = np.empty(n, dtype=np.uint8)
    for k in range(n):
        lut[k] = min(255.0, np.floor(np.sqrt(k) * q_per_px + 0.5))
    return lut


@njit(cache=True, nogil=True)
def edge_distance_transform(edges, g, out, q_per_px, empty_value, lut):
    """Exact Euclidean distance (px) of every pixel to the nearest nonzero of ``edges`` (H, W).

    ``g`` is an (H, W) int64 scratch.  ``q_per_px > 0`` stores
    ``min(255, round(d * q_per_px))`` (a uint8 ``out``), otherwise d itself.
    Without any edge pixel ``out`` is ``empty_value`` (quantised likewise).
    Felzenszwalb & Huttenlocher's two 1-D passes: the column pass of a binary
    image is two row-major sweeps (distance to the nearest edge pixel of each
    column); the row pass is the lower envelope of the parabolas
    (q - p)^2 + g(p)^2.  Everything is integer: the envelope's breakpoints are
    kept as fractions and compared by cross-multiplication (no division), and
    with ``q_per_px > 0`` the quantised value of the integer squared distance is
    looked up in ``lut`` (:func:`quantised_sqrt_table`, at least
    (H-1)^2 + (W-1)^2 + 1 entries; identical to rounding sqrt).
    """
    h, w = edges.shape
    none = 2 * (h + w)  # a column distance beyond any real one: "no edge pixel in this column"
    last = np.empty(w, dtype=np.int64)
    v = np.empty(w, dtype=np.int64)
    fv = np.empty(w, dtype=np.int64)
    zn = np.empty(w + 1, dtype=np.int64)
    zd = np.empty(w + 1, dtype=np.int64)
    c_lo = w
    c_hi = -1
    last[:] = -none
    for r in range(h):  # downward sweep: distance to the nearest edge pixel above (or at) r
        for c in range(w):
            if edges[r, c] != 0:
                last[c] = r
            g[r, c] = r - last[c]
    for c in range(w):
        if last[c] >= 0:
            c_lo = min(c_lo, c)
            c_hi = max(c_hi, c)
    if c_hi < 0:
        e = min(255.0, np.floor(empty_value * q_per_px + 0.5)) if q_per_px > 0.0 else empty_value
        for r in range(h):
            for c in range(w):
                out[r, c] = e
        return
    last[:] = h + none
    for r in range(h - 1, -1, -1):  # upward sweep: or below
        for c in range(w):
            if edges[r, c] != 0:
                last[c] = r
            t = last[c] - r
            if t < g[r, c]:
                g[r, c] = t
    for r in range(h):
        # lower envelope over the columns that hold an edge pixel; breakpoint k is zn[k] / zd[k]
        k = -1
        for q in range(c_lo, c_hi + 1):
            gq = g[r, q]
            if gq >= none:
                continue
            fq = gq * gq + q * q
            if k < 0:
                k = 0
                v[0] = q
                fv[0] = fq
                continue
            while True:
                p = v[k]
                num = fq - fv[k]
                den = 2 * (q - p)
                if k > 0 and num * zd[k] <= zn[k] * den:  # the new parabola hides v[k]
                    k -= 1
                else:
                    break
            k += 1
            v[k] = q
            fv[k] = fq
            zn[k] = num
            zd[k] = den
        # parabola j is the lowest for z_j < q <= z_(j+1): one run of columns per parabola
        q0 = 0
        for j in range(k + 1):
            q1 = w - 1 if j == k else min(w - 1, zn[j + 1] // zd[j + 1])  # floor(z_(j+1))
            p = v[j]
            base = fv[j] - p * p
            if q_per_px > 0.0:
                for q in range(q0, q1 + 1):
                    out[r, q] = lut[base + (q - p) * (q - p)]
            else:
                for q in range(q0, q1 + 1):
                    out[r, q] = np.sqrt(base + (q - p) * (q - p))
            q0 = max(q0, q1 + 1)
