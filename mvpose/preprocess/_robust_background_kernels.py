"""Numba kernels of :mod:`mvpose.preprocess.robust_background`: per-pixel noise quantiles and frame
normalisation.  No kernel compiles at import."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def residual_quantiles(samples, gains, valid, background, q, min_samples, out, count):
    """Per pixel the ``q``-quantile of the residual norms of the valid samples against ``background``.

    ``samples`` (S, H, W, 3) uint8, ``gains`` (S, 3) float64 each sample's per-channel gain (a sample value v
    is compared as v / gain), ``valid`` (S, H, W) bool, ``background`` (H, W, 3) uint8.  The residual of a
    sample is the Euclidean norm over the channels of (v / gain - background), in grey levels.  ``out``
    (H, W) float32 receives the quantile (linear interpolation between order statistics), NaN where fewer
    than ``min_samples`` samples are valid; ``count`` (H, W) int64 the number of valid samples.
    """
    n_s, h, w, n_c = samples.shape
    buf = np.empty(n_s, np.float64)
    inv = 1.0 / gains
    for r in range(h):
        for c in range(w):
            m = 0
            for s in range(n_s):
                if not valid[s, r, c]:
                    continue
                e2 = 0.0
                for ch in range(n_c):
                    d = samples[s, r, c, ch] * inv[s, ch] - background[r, c, ch]
                    e2 += d * d
                v = math.sqrt(e2)
                j = m - 1
                while j >= 0 and buf[j] > v:  # insertion into the sorted prefix
                    buf[j + 1] = buf[j]
                    j -= 1
                buf[j + 1] = v
                m += 1
            count[r, c] = m
            if m < min_samples or m == 0:
                out[r, c] = np.nan
                continue
            pos = q * (m - 1)
            lo = int(math.floor(pos))  # noqa: RUF046 (an integer with and without the JIT)
            hi = min(lo + 1, m - 1)
            f = pos - lo
            out[r, c] = np.float32(buf[lo] * (1.0 - f) + buf[hi] * f)


@njit(cache=True, nogil=True)
def normalise_frame(frame, inv_gain, base, scale, out):
    """``out`` (H, W, 3) uint8 = round(base + scale * (frame * inv_gain - base)), clipped to 0…255.

    ``frame`` (H, W, 3) uint8; ``inv_gain`` (3,) the reciprocal per-channel gain; ``base`` (H, W, 3) uint8
    the background the deviations are measured from and ``scale`` (H, W) float32 in [0, 1] each pixel's
    factor on them; an empty (0, 0) ``scale`` applies the gain alone (base unused).
    """
    h, w, n_c = frame.shape
    gain_only = scale.shape[0] == 0
    for r in range(h):
        for c in range(w):
            for ch in range(n_c):
                v = frame[r, c, ch] * inv_gain[ch]
                if not gain_only:
                    b = np.float64(base[r, c, ch])
                    v = b + scale[r, c] * (v - b)
                v = math.floor(v + 0.5)
                if v < 0.0:
                    v = 0.0
                elif v > 255.0:
                    v = 255.0
                out[r, c, ch] = np.uint8(v)
