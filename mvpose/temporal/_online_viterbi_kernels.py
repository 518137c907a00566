"""Numba kernel of the plain (K = 1) Viterbi step used for the best whole trajectory (§3.7, eq. 16)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, parallel=True)
def viterbi_step_kernel(prev_score, trans, obs, score_out, back_out):
    """score_out[j] = obs[j] + max_i (prev_score[i] + trans[i, j]); back_out[j] = the arg max (lowest i on ties).

    prev_score (Np,), trans (Np, N), obs (N,) float64; -inf allowed (back_out = -1 when nothing reaches j).
    """
    n_prev, n = trans.shape
    for j in numba.prange(n):
        best = -np.inf
        arg = -1
        for i in range(n_prev):
            v = prev_score[i] + trans[i, j]
            if v > best:
                best = v
                arg = i
        score_out[j] = best + obs[j] if arg >= 0 else -np.inf
        back_out[j] = arg
