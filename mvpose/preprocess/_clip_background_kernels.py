"""Numba kernel of the per-pixel temporal medians of :mod:`mvpose.preprocess.clip_background`.

No kernel compiles at import.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _insertion_sort(buf, n):
    for i in range(1, n):
        v = buf[i]
        j = i - 1
        while j >= 0 and buf[j] > v:
            buf[j + 1] = buf[j]
            j -= 1
        buf[j + 1] = v


@njit(cache=True, nogil=True)
def temporal_medians(samples, valid, out, count):
    """Per-pixel medians over axis 0 of ``samples`` (S, H, W, C) uint8, into ``out`` (H, W, C) uint8.

    The lower middle of the samples where ``valid`` (S, H, W) holds (index (n - 1) // 2 of the n sorted
    values), ``count`` (H, W) receiving n; a pixel without a valid sample gets the plain median of all S
    samples as ``np.median(...).astype(np.uint8)`` gives it (for even S the mean of the two middle values,
    truncated).  Integer values throughout, so the result equals the sort-based one exactly.  A few dozen
    samples per pixel: insertion sort (a quickselect measured no faster).
    """
    n_s, h, w, n_c = samples.shape
    buf = np.empty(n_s, np.int64)
    for r in range(h):
        for c in range(w):
            n = 0
            for s in range(n_s):
                if valid[s, r, c]:
                    n += 1
            count[r, c] = n
            for ch in range(n_c):
                if n > 0:
                    m = 0
                    for s in range(n_s):
                        if valid[s, r, c]:
                            buf[m] = samples[s, r, c, ch]
                            m += 1
                    _insertion_sort(buf, m)
                    out[r, c, ch] = buf[(m - 1) // 2]
                else:
                    for s in range(n_s):
                        buf[s] = samples[s, r, c, ch]
                    _insertion_sort(buf, n_s)
                    if n_s % 2 == 1:
                        out[r, c, ch] = buf[n_s // 2]
                    else:
                        out[r, c, ch] = (buf[n_s // 2 - 1] + buf[n_s // 2]) // 2


@njit(cache=True, nogil=True)
def moved_pixels(samples, plate, threshold, out):
    """``out`` (S, H, W) bool: whether sample pixel ``samples[s, r, c]`` (S, H, W, C) uint8 differs from ``plate``
    (H, W, C) uint8 by at least ``threshold`` grey levels in some channel.

    The same as ``np.abs(samples.astype(np.int16) - plate[None]).max(axis=-1) >= threshold``, without its
    three temporary copies of the stack.
    """
    n_s, h, w, n_c = samples.shape
    for s in range(n_s):
        for r in range(h):
            for c in range(w):
                big = 0
                for ch in range(n_c):
                    d = abs(np.int64(samples[s, r, c, ch]) - np.int64(plate[r, c, ch]))
                    if d > big:
                        big = d
                out[s, r, c] = float(big) >= threshold
