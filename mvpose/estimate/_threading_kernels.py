"""A parallel numba kernel that does nothing but load numba's threading layer (no compilation at import)."""

from __future__ import annotations

from numba import njit, prange


@njit(cache=True, nogil=True, parallel=True)
def load_threading_layer(n):
    """Sum of 0 … n - 1 over a parallel loop: launching it makes numba choose and load its threading layer."""
    total = 0
    for i in prange(n):
        total += i
    return total
