"""Numba kernels of the pose grid (§3.4.1): left-right arm collisions, nearest allowable pose.

Private: the validating wrappers are in :mod:`mvpose.library.pose_grid`.
Kernels take contiguous arrays and scalars only; none compiles at import.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from mvpose.body._collision_kernels import _pair_collides


@njit(cache=True, nogil=True, parallel=True)
def arm_pairs_collide_kernel(
    sq,
    radius,
    box,
    pts,
    patch_centre,
    patch_radius,
    patch_start,
    part_patch,
    left_tr,
    right_tr,
    cand_l,
    cand_r,
    pairs,
    limit,
    out,
):
    """out[i, j] = left arm combo cand_l[i] collides with right arm combo cand_r[j].

    left_tr, right_tr (A, 3, 4, 4): part transforms (upper arm, lower arm,
    hand) of every arm combo in the torso frame; pairs (K, 2): part indices
    (3..5, 6..8) of the left-right pairs tested.  Each row i writes only
    out[i] (prange over rows).
    """
    for i in prange(cand_l.shape[0]):
        tr = np.zeros((9, 4, 4))
        a = cand_l[i]
        for q in range(3):
            tr[3 + q] = left_tr[a, q]
        for j in range(cand_r.shape[0]):
            b = cand_r[j]
            for q in range(3):
                tr[6 + q] = right_tr[b, q]
            hit = False
            for k in range(pairs.shape[0]):
                if _pair_collides(
                    sq, radius, box, pts, patch_centre, patch_radius, patch_start, part_patch, tr,
                    pairs[k, 0], pairs[k, 1], limit,
                ):  # fmt: skip
                    hit = True
                    break
            out[i, j] = hit


@njit(cache=True, nogil=True)
def _arm_cost(arm_vals, q, out):
    """out[a] = squared angle distance (rad^2) of arm combo a to the query arm q (4,)."""
    for a in range(arm_vals.shape[0]):
        s = 0.0
        for k in range(4):
            d = arm_vals[a, k] - q[k]
            s += d * d
        out[a] = s


@njit(cache=True, nogil=True, inline="always")
def _next_smallest(dl, used):
    """Index of the smallest ``dl`` not yet used (the lowest index on ties), marked used; -1 when none is left."""
    best = np.inf
    k = -1
    for a in range(dl.size):
        if not used[a] and dl[a] < best:
            best = dl[a]
            k = a
    if k < 0:
        for a in range(dl.size):  # only inf costs are left
            if not used[a]:
                k = a
                break
    if k >= 0:
        used[k] = True
    return k


@njit(cache=True, nogil=True, parallel=True)
def nearest_pair_kernel(arm_vals, head_vals, q_head, q_left, q_right, pair_key, head_offset, row_ptr, out):
    """Nearest allowable (head, left, right) triple per query, by squared angle distance.

    arm_vals (A, 4), head_vals (H, 2) rad; q_head (M, 2), q_left/q_right (M, 4)
    rad; pair_key (P,) = l * A + r sorted within each head segment
    head_offset[h]:head_offset[h+1]; row_ptr (H, A + 1) start of left combo l
    inside head h's segment.  out (M,) int64: the pair index p (global over
    all heads), -1 when the grid is empty.  Branch and bound over left combos
    in increasing cost: cost >= d_head + d_left + min_r d_right.  The left
    combos are put in that order lazily (the bound usually stops after a few),
    equal costs in index order; of equal total costs the first one found wins.
    """
    n_arm = arm_vals.shape[0]
    n_head = head_vals.shape[0]
    for m in prange(q_head.shape[0]):
        dl = np.empty(n_arm)
        dr = np.empty(n_arm)
        order = np.empty(n_arm, np.int64)
        used = np.zeros(n_arm, np.bool_)
        _arm_cost(arm_vals, q_left[m], dl)
        _arm_cost(arm_vals, q_right[m], dr)
        n_sorted = 0
        dr_min = np.inf
        for a in range(n_arm):
            if dr[a] < dr_min:
                dr_min = dr[a]
        best = np.inf
        best_p = -1
        if n_arm > 0:
            order[0] = _next_smallest(dl, used)
            n_sorted = 1
        for h in range(n_head):
            if n_arm == 0:
                break
            d0 = head_vals[h, 0] - q_head[m, 0]
            d1 = head_vals[h, 1] - q_head[m, 1]
            dh = d0 * d0 + d1 * d1
            if dh + dl[order[0]] + dr_min >= best:
                continue
            for oi in range(n_arm):
                if oi == n_sorted:
                    order[oi] = _next_smallest(dl, used)
                    n_sorted += 1
                ll = order[oi]
                base = dh + dl[ll]
                if base + dr_min >= best:
                    break
                for p in range(row_ptr[h, ll], row_ptr[h, ll + 1]):
                    c = base + dr[pair_key[p] - ll * n_arm]
                    if c < best:
                        best = c
                        best_p = p
        out[m] = best_p


@njit(cache=True, nogil=True, inline="always")
def python_mod(a, b):
    """``a % b`` for b > 0 with Python's (and numpy's) float semantics, bit for bit, without libm's ``fmod``
    where |a| < 2 b.

    There fmod(a, b) is a, a - b or a + b, and the subtraction is exact (Sterbenz: the operands are within a
    factor 2); Python then adds b once to a negative remainder (rounded, as here) and returns +0.0 for a zero
    one.  Elsewhere (and for NaN) it is ``a % b`` itself.  Five times faster for the circular ψt snap.
    """
    if 0.0 < a < b:
        return a
    if a == 0.0:
        return 0.0
    if b <= a < 2.0 * b:
        r = a - b
        return r if r != 0.0 else 0.0
    if -b < a < 0.0:
        return a + b
    if -2.0 * b < a <= -b:
        r = a + b
        return r + b if r != 0.0 else 0.0
    return a % b


@njit(cache=True, nogil=True)
def snap_kernel(values, x, circular, out):
    """out[n] = index of the table value nearest x[n] (radians), the first on ties; the circular distance
    wrap(x - v) = ((x - v + π) mod 2π) - π when ``circular`` (Python's float modulo, as numpy's)."""
    two_pi = 2.0 * np.pi
    for n in range(x.shape[0]):
        best = np.inf
        arg = 0
        for k in range(values.shape[0]):
            d = x[n] - values[k]
            if circular:
                d = python_mod(d + np.pi, two_pi) - np.pi
            d = abs(d)
            if d < best:
                best = d
                arg = k
        out[n] = arg
