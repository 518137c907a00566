"""Numba kernels of the transition model (eq. 17): table look-ups in log-displacement space.

Every density is tabulated on one uniform grid of nodes ``u_i = u0 + i du``
with ``u = log d`` (d in metres).  A marginal table ``m`` (G,) holds
``log p(d)`` at the nodes; a conditional table ``c`` (G, G) holds
``log p(d_child | d_parent)`` with the parent along axis 0.  Between nodes
the log density is interpolated linearly in u (bilinearly for conditionals).
Below the first node (d < exp(u0)) the first node's value is used; above
the last node the log density falls as ``-TAIL_POWER (u - u_last)``, i.e.
p(d) ~ d^-TAIL_POWER, so the tail carries finite mass.  A parent outside
the grid uses the nearest parent node.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

#: Power of the decay of a density beyond the last grid node (p ~ d^-TAIL_POWER).
TAIL_POWER = 2.0

#: Keypoints of B (eq. 7) entering eq. 17, in factor order: torso centre,
#: l shoulder, l elbow, l wrist, r shoulder, r elbow, r wrist.
FACTOR_KEYPOINTS = np.array([0, 2, 3, 4, 5, 6, 7], dtype=np.int64)


@njit(cache=True, nogil=True)
def _position(u, u0, du, g):
    """Fractional node position of u, clamped below at node 0; also the excess beyond the last node."""
    x = (u - u0) / du
    if x <= 0.0:
        return 0, 0.0, 0.0
    last = g - 1
    if x >= last:
        return last - 1, 1.0, (x - last) * du
    i = int(x)
    return i, x - i, 0.0


@njit(cache=True, nogil=True, inline="always")
def _linear(table, i, w, excess):
    """A (G,) node table at the fractional node position (i, w), less the tail beyond the last node."""
    return (1.0 - w) * table[i] + w * table[i + 1] - TAIL_POWER * excess


@njit(cache=True, nogil=True, inline="always")
def _bilinear(table, ip, wp, ic, wc, excess):
    """A (G, G) [parent, child] table at the parent's and the child's fractional node positions."""
    lo = (1.0 - wc) * table[ip, ic] + wc * table[ip, ic + 1]
    hi = (1.0 - wc) * table[ip + 1, ic] + wc * table[ip + 1, ic + 1]
    return (1.0 - wp) * lo + wp * hi - TAIL_POWER * excess


@njit(cache=True, nogil=True)
def marginal_lookup(table, u0, du, u):
    """log p(d) at u = log d from a (G,) node table."""
    i, w, excess = _position(u, u0, du, table.shape[0])
    return _linear(table, i, w, excess)


@njit(cache=True, nogil=True)
def conditional_lookup(table, u0, du, u_parent, u_child):
    """log p(d_child | d_parent) from a (G, G) table [parent, child], bilinear in (u_parent, u_child)."""
    g = table.shape[0]
    ip, wp, _ = _position(u_parent, u0, du, g)
    ic, wc, excess = _position(u_child, u0, du, g)
    return _bilinear(table, ip, wp, ic, wc, excess)


@njit(cache=True, nogil=True, inline="always")
def _log_displacement(a, b, k, u_floor):
    """u = log d of keypoint k's displacement a -> b (m), floored at u_floor (also for d = 0)."""
    dx = b[k, 0] - a[k, 0]
    dy = b[k, 1] - a[k, 1]
    dz = b[k, 2] - a[k, 2]
    d2 = dx * dx + dy * dy + dz * dz
    return max(0.5 * np.log(d2), u_floor) if d2 > 0.0 else u_floor


@njit(cache=True, nogil=True, inline="always")
def _pair(a, b, marginals, conditionals, u0, du, u_floor):
    """Sum of the seven log factors of eq. 17 for keypoints a (8,3) -> b (8,3).

    Each factor's node position is found once and serves as the child of one table and the parent of the
    next (the same arithmetic as :func:`marginal_lookup` and :func:`conditional_lookup`, a third less of it).
    """
    g = marginals.shape[1]
    i0, w0, e0 = _position(_log_displacement(a, b, FACTOR_KEYPOINTS[0], u_floor), u0, du, g)
    i1, w1, e1 = _position(_log_displacement(a, b, FACTOR_KEYPOINTS[1], u_floor), u0, du, g)
    i2, w2, e2 = _position(_log_displacement(a, b, FACTOR_KEYPOINTS[2], u_floor), u0, du, g)
    i3, w3, e3 = _position(_log_displacement(a, b, FACTOR_KEYPOINTS[3], u_floor), u0, du, g)
    i4, w4, e4 = _position(_log_displacement(a, b, FACTOR_KEYPOINTS[4], u_floor), u0, du, g)
    i5, w5, e5 = _position(_log_displacement(a, b, FACTOR_KEYPOINTS[5], u_floor), u0, du, g)
    i6, w6, e6 = _position(_log_displacement(a, b, FACTOR_KEYPOINTS[6], u_floor), u0, du, g)
    s = _linear(marginals[0], i0, w0, e0)  # torso
    s += _linear(marginals[1], i1, w1, e1)  # l shoulder
    s += _bilinear(conditionals[0], i1, w1, i2, w2, e2)  # l elbow | l shoulder
    s += _bilinear(conditionals[1], i2, w2, i3, w3, e3)  # l wrist | l elbow
    s += _linear(marginals[2], i4, w4, e4)  # r shoulder
    s += _bilinear(conditionals[2], i4, w4, i5, w5, e5)  # r elbow | r shoulder
    s += _bilinear(conditionals[3], i5, w5, i6, w6, e6)  # r wrist | r elbow
    return s


@njit(cache=True, nogil=True)
def log_likelihood_pairs_kernel(kp_prev, kp_next, marginals, conditionals, u0, du, out):
    """out[n] = log p(kp_next[n] | kp_prev[n]) (eq. 17) for (N, 8, 3) keypoint batches."""
    u_floor = u0 - 1.0
    for n in range(kp_prev.shape[0]):
        out[n] = _pair(kp_prev[n], kp_next[n], marginals, conditionals, u0, du, u_floor)


@njit(cache=True, nogil=True, parallel=True)
def log_likelihood_matrix_kernel(kp_a, kp_b, marginals, conditionals, u0, du, out):
    """out[i, j] = log p(kp_b[j] | kp_a[i]) (eq. 17); rows in parallel (each thread writes its own rows)."""
    u_floor = u0 - 1.0
    for i in prange(kp_a.shape[0]):
        a = kp_a[i]
        for j in range(kp_b.shape[0]):
            out[i, j] = _pair(a, kp_b[j], marginals, conditionals, u0, du, u_floor)


@njit(cache=True, nogil=True)
def marginal_eval_kernel(table, u0, du, u, out):
    """out[n] = log p(d_n) for u = log d (N,)."""
    for n in range(u.shape[0]):
        out[n] = marginal_lookup(table, u0, du, u[n])


@njit(cache=True, nogil=True)
def conditional_eval_kernel(table, u0, du, u_parent, u_child, out):
    """out[n] = log p(d_child_n | d_parent_n) for u = log d (N,)."""
    for n in range(u_child.shape[0]):
        out[n] = conditional_lookup(table, u0, du, u_parent[n], u_child[n])
