"""Numba kernels of Zivkovic's adaptive Gaussian mixture (§3.3's background model), per pixel.

The update and the labels follow Zivkovic (ICPR 2004) and Zivkovic & van der Heijden (Pattern Recognition
Letters 27, 2006) in the form OpenCV's ``BackgroundSubtractorMOG2`` computes them: the same single-precision
operations in the same order, so labels and background images agree with OpenCV's bit for bit (tested).

State of one pixel: up to ``n_mix`` modes, sorted by weight, each a row ``[weight, variance, b, g, r]``
``state[mode, y, x]`` (float32; variance in squared grey levels, means in grey levels), and the number of
modes in use ``modes[y, x]``.  The modes are planes (mode-major) because most pixels use one to three of
them: a sweep then reads and writes only the planes in use, not all ``n_mix`` of a pixel's 100 bytes
(30 MB of state per 640 × 480 camera).  Labels: 0 background, ``shadow_value`` shadow, 255 foreground.
"""

from __future__ import annotations

import numpy as np
from numba import njit

W, V, B, G, R = 0, 1, 2, 3, 4
FLT_EPSILON = np.float32(1.1920929e-07)


@njit(cache=True, nogil=True, inline="always")
def _at(px, plane, mode, field):
    """Index in the flat state of ``field`` of ``mode`` of the pixel whose first mode's row starts at ``px``.

    Unsigned, so numba adds no negative-index wrap-around to each of the kernels' many loads and stores.
    """
    return px + np.uint64(mode) * plane + np.uint64(field)


@njit(cache=True, nogil=True, inline="always")
def _swap_modes(state, px, plane, i, j):
    for f in range(5):
        t = state[_at(px, plane, i, f)]
        state[_at(px, plane, i, f)] = state[_at(px, plane, j, f)]
        state[_at(px, plane, j, f)] = t


@njit(cache=True, nogil=True, inline="always")
def _is_shadow(state, px, plane, nmodes, d0, d1, d2, tb, big_tb, tau):
    """Prati et al.'s test: the pixel is a darker (by a factor in [tau, 1]) copy of a background mode."""
    zero = np.float32(0.0)
    t_weight = zero
    for mode in range(nmodes):
        m0 = state[_at(px, plane, mode, B)]
        m1 = state[_at(px, plane, mode, G)]
        m2 = state[_at(px, plane, mode, R)]
        numerator = zero + d0 * m0
        numerator = numerator + d1 * m1
        numerator = numerator + d2 * m2
        denominator = zero + m0 * m0
        denominator = denominator + m1 * m1
        denominator = denominator + m2 * m2
        if denominator == zero:
            return False
        if numerator <= denominator and numerator >= tau * denominator:
            a = numerator / denominator
            e0 = a * m0 - d0
            e1 = a * m1 - d1
            e2 = a * m2 - d2
            dist2a = zero + e0 * e0
            dist2a = dist2a + e1 * e1
            dist2a = dist2a + e2 * e2
            if dist2a < tb * state[_at(px, plane, mode, V)] * a * a:
                return True
        t_weight = t_weight + state[_at(px, plane, mode, W)]
        if t_weight > big_tb:
            return False
    return False


@njit(cache=True, nogil=True, inline="always")
def _update_pixel(
    state, n_mix, nmodes, px, plane, d0, d1, d2, alpha, prune,
    tb, big_tb, tg, var_init, var_min, var_max, tau, shadow_value, want_label,
):  # fmt: skip
    """Label the pixel (d0, d1, d2) and update its mixture at learning rate ``alpha``; returns the label.

    ``prune`` is -alpha·c_T (the Dirichlet prior's weight decrement, negative).  All scalars are float32.
    Without ``want_label`` the shadow test is skipped and the returned label is meaningless.
    """
    zero = np.float32(0.0)
    one = np.float32(1.0)
    alpha1 = one - alpha
    background = False
    fits = False
    total = zero
    mode = 0
    while mode < nmodes:
        weight = alpha1 * state[_at(px, plane, mode, W)] + prune
        swap_count = 0
        if not fits:
            var = state[_at(px, plane, mode, V)]
            e0 = state[_at(px, plane, mode, B)] - d0
            e1 = state[_at(px, plane, mode, G)] - d1
            e2 = state[_at(px, plane, mode, R)] - d2
            dist2 = e0 * e0 + e1 * e1 + e2 * e2
            if total < big_tb and dist2 < tb * var:
                background = True
            if dist2 < tg * var:
                fits = True
                weight = weight + alpha
                # At rate 0 the step k is 0 and the mode keeps its mean and variance exactly: skip them.
                if alpha != zero:
                    k = alpha / weight
                    state[_at(px, plane, mode, B)] = state[_at(px, plane, mode, B)] - k * e0
                    state[_at(px, plane, mode, G)] = state[_at(px, plane, mode, G)] - k * e1
                    state[_at(px, plane, mode, R)] = state[_at(px, plane, mode, R)] - k * e2
                    varnew = var + k * (dist2 - var)
                    if varnew < var_min:
                        varnew = var_min
                    if varnew > var_max:
                        varnew = var_max
                    state[_at(px, plane, mode, V)] = varnew
                # Only the matched mode's weight grew: move it up to its place.
                i = mode
                while i > 0:
                    if weight < state[_at(px, plane, i - 1, W)]:
                        break
                    swap_count += 1
                    _swap_modes(state, px, plane, i, i - 1)
                    i -= 1
        if weight < -prune:
            weight = zero
            nmodes -= 1
        state[_at(px, plane, mode - swap_count, W)] = weight
        total = total + weight
        mode += 1
    inv = zero
    if abs(total) > FLT_EPSILON:
        inv = one / total
    for m in range(nmodes):
        state[_at(px, plane, m, W)] = state[_at(px, plane, m, W)] * inv
    if not fits and alpha > zero:
        # No mode explains the pixel: a new one replaces the weakest (or is added).
        if nmodes == n_mix:
            new = n_mix - 1
        else:
            new = nmodes
            nmodes += 1
        if nmodes == 1:
            state[_at(px, plane, new, W)] = one
        else:
            state[_at(px, plane, new, W)] = alpha
            for i in range(nmodes - 1):
                state[_at(px, plane, i, W)] = state[_at(px, plane, i, W)] * alpha1
        state[_at(px, plane, new, B)] = d0
        state[_at(px, plane, new, G)] = d1
        state[_at(px, plane, new, R)] = d2
        state[_at(px, plane, new, V)] = var_init
        i = nmodes - 1
        while i > 0:
            if alpha < state[_at(px, plane, i - 1, W)]:
                break
            _swap_modes(state, px, plane, i, i - 1)
            i -= 1
    if background or not want_label:
        return nmodes, np.uint8(0)
    if shadow_value >= 0 and _is_shadow(state, px, plane, nmodes, d0, d1, d2, tb, big_tb, tau):
        return nmodes, np.uint8(shadow_value)
    return nmodes, np.uint8(255)


@njit(cache=True, nogil=True, inline="always")
def _to_grey_level(v):
    """OpenCV's saturate_cast<uchar> of a float: round half to even, clamp to 0…255."""
    r = np.rint(v)
    if r < 0:
        return np.uint8(0)
    if r > 255:
        return np.uint8(255)
    return np.uint8(r)


@njit(cache=True, nogil=True, inline="always")
def _background_value(state, px, plane, nmodes, big_tb):
    """(b, g, r) uint8 of the background image: the weighted mean of the modes up to a total weight above TB."""
    zero = np.float32(0.0)
    v0 = zero
    v1 = zero
    v2 = zero
    total = zero
    for mode in range(nmodes):
        weight = state[_at(px, plane, mode, W)]
        v0 = v0 + weight * state[_at(px, plane, mode, B)]
        v1 = v1 + weight * state[_at(px, plane, mode, G)]
        v2 = v2 + weight * state[_at(px, plane, mode, R)]
        total = total + weight
        if total > big_tb:
            break
    inv = zero
    if abs(total) > FLT_EPSILON:
        inv = np.float32(1.0) / total
    return _to_grey_level(v0 * inv), _to_grey_level(v1 * inv), _to_grey_level(v2 * inv)


@njit(cache=True, nogil=True)
def apply_mixture(
    frame, state, modes, protect, spans, alpha, prune, tb, big_tb, tg, var_init, var_min, var_max, tau, shadow_value
):
    """Labels (H, W) uint8 of a BGR uint8 frame (H, W, 3), updating the mixture at learning rate ``alpha``.

    ``state`` (n_mix, H, W, 5) float32 and ``modes`` (H, W) uint8 are updated in place; ``shadow_value``
    is the label of shadows (-1: no shadow test, shadows are foreground).
    ``protect`` (H, W) uint8 or an empty (0, 0) array: where it is non-zero the pixel is labelled from the
    frame without learning (rate 0), then learned from the model's own background value instead of the
    frame, so a subject who stands still is not absorbed: OpenCV's ``apply(frame, 0)``,
    ``getBackgroundImage()`` and ``apply(that image, alpha)`` at that pixel.  Every other pixel is labelled
    and learned in the one update of OpenCV's ``apply(frame, alpha)``, as in a frame without protection
    (one pass over its modes, not two).
    ``spans`` (H, 2) int64 or an empty (0, 2) array: per row y only the pixels ``spans[y, 0] <= x <
    spans[y, 1]`` are modelled; the others are labelled 0 and their mixture is left as it is.
    """
    n_mix, h, w = state.shape[0], state.shape[1], state.shape[2]
    flat = state.reshape(-1)
    pixels = frame.reshape(-1)
    used = modes.reshape(-1)
    whole = spans.shape[0] == 0
    labels = np.empty((h, w), np.uint8) if whole else np.zeros((h, w), np.uint8)
    out = labels.reshape(-1)
    guarded = protect.size > 0
    shield = protect.reshape(-1)
    plane = np.uint64(h * w * 5)
    zero = np.float32(0.0)
    for y in range(h):
        x0 = 0 if whole else max(0, spans[y, 0])
        x1 = w if whole else min(w, spans[y, 1])
        for x in range(x0, x1):
            q = np.uint64(y * w + x)
            px = q * np.uint64(5)
            c = q * np.uint64(3)
            d0 = np.float32(pixels[c])
            d1 = np.float32(pixels[c + np.uint64(1)])
            d2 = np.float32(pixels[c + np.uint64(2)])
            nmodes = np.int64(used[q])
            if not guarded or shield[q] == 0:
                nmodes, out[q] = _update_pixel(
                    flat, n_mix, nmodes, px, plane, d0, d1, d2, alpha, prune,
                    tb, big_tb, tg, var_init, var_min, var_max, tau, shadow_value, True,
                )  # fmt: skip
                used[q] = np.uint8(nmodes)
                continue
            nmodes, out[q] = _update_pixel(
                flat, n_mix, nmodes, px, plane, d0, d1, d2, zero, -zero,
                tb, big_tb, tg, var_init, var_min, var_max, tau, shadow_value, True,
            )  # fmt: skip
            b, g, r = _background_value(flat, px, plane, nmodes, big_tb)
            nmodes, _ = _update_pixel(
                flat, n_mix, nmodes, px, plane, np.float32(b), np.float32(g), np.float32(r), alpha, prune,
                tb, big_tb, tg, var_init, var_min, var_max, tau, shadow_value, False,
            )  # fmt: skip
            used[q] = np.uint8(nmodes)
    return labels


@njit(cache=True, nogil=True)
def background_image(state, modes, big_tb):
    """BGR uint8 image (H, W, 3) of the background: each pixel's weighted mean of its background modes."""
    h, w = state.shape[1], state.shape[2]
    flat = state.reshape(-1)
    used = modes.reshape(-1)
    out = np.empty((h, w, 3), np.uint8)
    pixels = out.reshape(-1)
    plane = np.uint64(h * w * 5)
    for p in range(h * w):
        q = np.uint64(p)
        b, g, r = _background_value(flat, q * np.uint64(5), plane, np.int64(used[q]), big_tb)
        c = q * np.uint64(3)
        pixels[c] = b
        pixels[c + np.uint64(1)] = g
        pixels[c + np.uint64(2)] = r
    return out
