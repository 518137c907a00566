"""The K best pose trajectories through the Viterbi trellis (§3.7, eq. 16; List Viterbi, Seshadri & Sundberg 1994).

The trellis has, at each frame t, N_t pose hypotheses (nodes) with observation log-likelihoods ``obs_ll[t]`` (N_t,)
(log p(O_t | π, x), eq. 9) and, between frames t and t + 1, transition log-likelihoods ``trans_ll[t]``
(N_t, N_{t+1}) (log of eq. 17; -inf forbids a transition).  A path picks one node per frame; its score is the log
of eq. 16, the sum of its observation and transition terms, accumulated from the oldest frame as
S_0 = obs_0[x_0], S_t = (S_{t-1} + trans_{t-1}[x_{t-1}, x_t]) + obs_t[x_t] (natural log, float64).

Two exact algorithms give bit-identical results (scores and paths, ties included):

- ``method="parallel"``: the parallel List Viterbi Algorithm named in §3.7.  Every node keeps its K best partial
  paths; the step to a frame merges, for each node, its predecessors' sorted lists with a K-way heap
  (O(N + K log N) per node, numba ``prange`` over nodes).  Cost O(L N (N + K log N)), memory O(L N K) back-pointers.
- ``method="lazy"`` (default): a plain Viterbi forward pass (O(L N²), SIMD over contiguous rows), then the
  recursive enumeration of Jiménez & Marzal (1999), which computes a node's r-th best partial path only when a
  successor asks for it — the parallel LVA's lists, evaluated on demand.  Cost O(L N²) plus about K L heap operations
  and one pass over a transition column per node the K paths touch; memory O(K L) plus the visited columns' chunks.

Tie-breaking (deterministic, the same in both): paths of equal score are ordered by their node index at the newest
frame, then at the frame before, and so on back to the oldest (lexicographic order of the node sequence read from
the newest frame back).  Exactly: the key is (-S_{L-1}, x_{L-1}, -S_{L-1}, x_{L-2}, -S_{L-2}, ..., -S_1, x_0),
where a partial score only decides when float rounding makes different partial scores meet in one total.

Paths with score -inf are never returned; when fewer than K finite paths exist all of them are returned.

:class:`SlidingListViterbi` gives, at every frame, the exact K best paths over the last T frames (the on-line use
of §3.7).  With "lazy" it keeps, for every frame in the window, the Viterbi forward pass of the trellis that starts
there, and extends all T of them by each new matrix in one pass over it (T N² max-plus operations, vectorised, one
read of the matrix); the newest window's forward pass is then ready and only the enumeration remains.  With
"parallel" it re-solves the window from scratch (T steps of the parallel LVA).  Measured per frame
(``benchmarks/bench_list_viterbi.py``, N = 800 / 1200, K = 500, T = 50, on 2 cores shared with other jobs):
lazy 13-20 / 19-26 ms (up to ~45 / ~65 ms when the machine is loaded), parallel 0.66-0.87 / 0.98-1.85 s.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mvpose.errors import MvposeError

#: The exact algorithms :func:`list_viterbi` and :class:`SlidingListViterbi` offer (module docstring).
METHODS = ("lazy", "parallel")
# Max-plus operations per push above which the forward chains are extended by several threads.
_PARALLEL_WORK = 1 << 22


class ListViterbiError(MvposeError, ValueError):
    """Malformed input to the List Viterbi solver: shapes that do not chain, NaN or +inf, bad k or window."""


@dataclass(frozen=True)
class KBestPaths:
    """The K' <= K best paths of a trellis, best first.

    ``nodes`` (K', L) int64: the node index (into that frame's hypotheses) at each of the L frames, oldest first.
    ``scores`` (K',) float64: each path's total log score (log of eq. 16), non-increasing.
    """

    nodes: np.ndarray
    scores: np.ndarray

    @property
    def n_paths(self) -> int:
        """Number of paths K' (fewer than K when fewer finite paths exist)."""
        return int(self.scores.shape[0])

    @property
    def length(self) -> int:
        """Number of frames L each path spans."""
        return int(self.nodes.shape[1])


def list_viterbi(
    obs_ll: Sequence[np.ndarray], trans_ll: Sequence[np.ndarray], k: int, *, method: str = "lazy"
) -> KBestPaths:
    """Exact K best paths through the whole trellis (§3.7, log of eq. 16).

    obs_ll: L arrays (N_t,) of log p(O_t | π, x) (eq. 9); -inf marks an impossible hypothesis; N_t may be 0.
    trans_ll: L - 1 arrays; trans_ll[t] (N_t, N_{t+1}) holds the log transition likelihood (eq. 17) from node i of
    frame t to node j of frame t + 1; -inf forbids it.  float32 matrices are used as float32 (each term widened
    exactly to float64), anything else as float64.
    k: number of paths wanted (>= 1).  method: "lazy" or "parallel" (same result; module docstring).
    Returns :class:`KBestPaths` with the best min(k, number of finite paths) paths, ties broken as documented above.
    """
    k = _checked_k(k)
    method = _checked_method(method)
    obs = [_checked_obs(a, f"obs_ll[{t}]") for t, a in enumerate(obs_ll)]
    n_frames = len(obs)
    if n_frames == 0:
        raise ListViterbiError("obs_ll is empty: give at least one frame of observation log-likelihoods")
    trans = list(trans_ll)
    if len(trans) != n_frames - 1:
        raise ListViterbiError(
            f"trans_ll has {len(trans)} matrices but obs_ll has {n_frames} frames: "
            f"give one (N_t, N_t+1) matrix per pair of consecutive frames ({n_frames - 1})"
        )
    dtype = np.float32 if trans and all(np.asarray(a).dtype == np.float32 for a in trans) else np.float64
    sizes = np.array([a.size for a in obs], np.int64)
    flat_tr = [np.zeros(0, dtype)]
    for t, a in enumerate(trans):
        link = f"frame {t} ({sizes[t]} hypotheses) to frame {t + 1} ({sizes[t + 1]} hypotheses)"
        m = _checked_trans(a, f"trans_ll[{t}]", link, sizes[t], sizes[t + 1], dtype)
        flat_tr.append(m.ravel())
    obs_off = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    tr_sizes = np.array([a.size for a in flat_tr], np.int64)
    tr_off = np.concatenate([[0], np.cumsum(tr_sizes)[:-1]]).astype(np.int64)
    return _solve(np.concatenate(obs), obs_off, sizes, np.concatenate(flat_tr), tr_off, k, method)


class SlidingListViterbi:
    """On-line K best paths over the last ``window`` frames (§3.7: eq. 16 computed at each frame over a window).

    Each :meth:`push` appends a frame and returns the exact K best paths over the frames now in the window (at most
    ``window``, oldest first): a path starts at the oldest frame in the window and its score counts only the terms
    inside the window (the oldest frame's observation term, not the transition into it).  The result equals
    :func:`list_viterbi` on those frames bit for bit (with the matrices rounded to ``trans_dtype`` first).

    method: "lazy" (default) keeps one Viterbi forward pass per window start and extends them all at each push
    (module docstring), then enumerates; "parallel" re-solves the window with the paper's parallel LVA at every push
    (``window`` times the cost of one step; kept as the reference).  Both are exact.
    trans_dtype: storage of the window's transition matrices, a ring buffer of window x N² values: float64 (default;
    exact for any input, 256 MB at N = 800, T = 50) or float32 (half the memory; transition terms rounded to float32,
    scores still accumulated in float64).  "lazy" also keeps window² x N float64 forward scores (16 MB at N = 800).
    threaded: extend the forward passes with numba threads (column blocks in parallel, frames of >= 4M max-plus
    operations only).  Off by default: on the 2-core development machine shared with other jobs the serial pass was
    faster (18-23 vs 25-40 ms per frame at N = 800); on an idle multi-core machine threads save a few ms per frame.
    """

    def __init__(self, window: int, k: int, *, method: str = "lazy", trans_dtype=np.float64, threaded: bool = False):
        if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
            raise ListViterbiError(f"window must be an integer >= 1 (frames), got {window!r}")
        self._window = int(window)
        self._k = _checked_k(k)
        self._method = _checked_method(method)
        try:
            dtype = np.dtype(trans_dtype)
        except TypeError:
            dtype = None
        if dtype not in (np.float32, np.float64):
            raise ListViterbiError(f"trans_dtype must be numpy.float32 or numpy.float64, got {trans_dtype!r}")
        self._dtype = dtype.type
        self._threaded = bool(threaded)
        self._obs = np.zeros((self._window, 0))
        self._tr = np.zeros((self._window, 0), self._dtype)
        self._sizes = np.zeros(self._window, np.int64)
        self._chains = np.zeros((self._window, self._window, 0)) if self._method == "lazy" else None
        self._start = 0
        self._len = 0
        self._pushed = 0

    @property
    def window(self) -> int:
        """Maximum number of frames a path spans."""
        return self._window

    @property
    def k(self) -> int:
        """Number of paths asked for."""
        return self._k

    @property
    def method(self) -> str:
        """The algorithm solving each window ("lazy" or "parallel")."""
        return self._method

    @property
    def length(self) -> int:
        """Number of frames currently in the window."""
        return self._len

    def reset(self) -> None:
        """Forget every frame; the next push must start a new trellis (``trans_ll=None``)."""
        self._start = 0
        self._len = 0

    def push(self, obs_ll: np.ndarray, trans_ll: np.ndarray | None) -> KBestPaths:
        """Append a frame and return the K best paths over the frames now in the window.

        obs_ll (N_new,): log p(O_t | π, x) of the new frame's hypotheses (eq. 9).  trans_ll (N_prev, N_new): log
        transition likelihoods (eq. 17) from the previously pushed frame's hypotheses to the new ones, or None to
        start a new trellis (first frame, or after a gap with no hypotheses): the earlier frames are dropped.
        """
        frame = self._pushed
        obs = _checked_obs(obs_ll, f"obs_ll of push #{frame}")
        n_new = obs.size
        if trans_ll is None:
            self.reset()
            tr = None
        else:
            if self._len == 0:
                raise ListViterbiError(
                    f"push #{frame} got a transition matrix but no previous frame is in the window; "
                    "pass trans_ll=None to start a new trellis"
                )
            newest = (self._start + self._len - 1) % self._window
            n_prev = int(self._sizes[newest])
            link = f"the previous frame ({n_prev} hypotheses) to the new one ({n_new} hypotheses)"
            tr = _checked_trans(trans_ll, f"trans_ll of push #{frame}", link, n_prev, n_new, self._dtype)
        self._reserve(n_new, 0 if tr is None else tr.size)
        if self._len < self._window:
            slot = (self._start + self._len) % self._window
            self._len += 1
        else:
            slot = self._start
            self._start = (self._start + 1) % self._window
        cap_n = self._obs.shape[1]
        cap_t = self._tr.shape[1]
        self._obs[slot, :n_new] = obs
        if tr is not None:
            self._tr[slot, : tr.size] = tr.ravel()
        self._sizes[slot] = n_new
        self._pushed += 1
        slots = (self._start + np.arange(self._len)) % self._window
        obs_off = (slots * cap_n).astype(np.int64)
        tr_off = (slots * cap_t).astype(np.int64)
        sizes = self._sizes[slots].copy()
        f = None
        if self._method == "lazy":
            f = self._advance_chains(slots, obs_off, tr_off, sizes)
        return _solve(self._obs.reshape(-1), obs_off, sizes, self._tr.reshape(-1), tr_off, self._k, self._method, f)

    def _advance_chains(self, slots, obs_off, tr_off, sizes) -> np.ndarray:
        """Extend every window start's forward pass by the newest frame; return the oldest start's pass.

        Chain c holds the plain Viterbi forward scores (forward_best_scores) of the trellis that starts at the frame
        in ring slot c, at every later frame in the window: chains[c, s, :N_s].  A push extends all of them by the
        new matrix in one pass over it and starts a new chain at the new frame, so the forward scores of the
        current window are always ready (exactly those a fresh pass would compute).
        """
        from mvpose.temporal import _list_viterbi_kernels as kern

        new = slots[-1]
        n_new = int(sizes[-1])
        self._chains[new, new, :n_new] = self._obs[new, :n_new]
        if slots.size > 1:
            cap_n = self._obs.shape[1]
            # A parallel region only pays for large frames (and on a busy machine its start can cost ms).
            work = (slots.size - 1) * int(sizes[-2]) * n_new
            threads = self._threaded and work >= _PARALLEL_WORK
            extend = kern.extend_forward_chains_parallel if threads else kern.extend_forward_chains
            extend(
                self._chains.reshape(-1),
                self._window * cap_n,
                slots[:-1].astype(np.int64),
                int(obs_off[-2]),
                int(obs_off[-1]),
                int(sizes[-2]),
                n_new,
                self._tr.reshape(-1),
                int(tr_off[-1]),
                self._obs.reshape(-1),
                int(obs_off[-1]),
            )
        return self._chains[slots[0]].reshape(-1)

    def _reserve(self, n_new: int, n_tr: int) -> None:
        """Grow the ring buffers (by >= 25 %, keeping their frames) so a frame of n_new nodes and n_tr terms fits."""
        if n_new > self._obs.shape[1]:
            cap = max(n_new, int(1.25 * self._obs.shape[1]))
            grown = np.zeros((self._window, cap))
            grown[:, : self._obs.shape[1]] = self._obs
            self._obs = grown
            if self._method == "lazy":
                chains = np.full((self._window, self._window, cap), -np.inf)
                chains[:, :, : self._chains.shape[2]] = self._chains
                self._chains = chains
        if n_tr > self._tr.shape[1]:
            cap = max(n_tr, int(1.25 * self._tr.shape[1]))
            grown = np.zeros((self._window, cap), self._dtype)
            grown[:, : self._tr.shape[1]] = self._tr
            self._tr = grown


def _solve(obs, obs_off, sizes, tr, tr_off, k, method, f=None) -> KBestPaths:
    """Call the kernel of ``method`` on a trellis in the kernels' layout (see _list_viterbi_kernels).

    f: for "lazy", the forward scores of this trellis if already computed (layout of obs), else None.
    """
    import numba

    from mvpose.temporal import _list_viterbi_kernels as kern

    n_threads = numba.get_num_threads()

    obs = np.ascontiguousarray(obs, np.float64)
    tr = np.ascontiguousarray(tr)
    if method == "parallel":
        n_max = int(sizes.max()) if sizes.size else 0
        bp_type = np.int32 if (n_max + 1) * k < 2**31 else np.int64
        bp = np.empty(k * int(sizes[1:].sum()), bp_type)
        scores, nodes = kern.parallel_lva(obs, obs_off, sizes, tr, tr_off, k, bp, n_threads)
    else:
        if f is None:
            f = np.empty_like(obs)
            kern.forward_best_scores(obs, obs_off, sizes, tr, tr_off, f)
        scores, nodes = kern.lazy_lva(obs, obs_off, sizes, tr, tr_off, f, k)
    return KBestPaths(nodes=nodes, scores=scores)


def _checked_k(k) -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ListViterbiError(f"k (number of paths) must be an integer >= 1, got {k!r}")
    return int(k)


def _checked_method(method) -> str:
    if method not in METHODS:
        raise ListViterbiError(f"method must be one of {', '.join(map(repr, METHODS))}, got {method!r}")
    return method


def _checked_obs(a, name: str) -> np.ndarray:
    """A float64 (N,) copy of observation log-likelihoods, with no NaN or +inf."""
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ListViterbiError(f"{name} must be a 1-D array of log-likelihoods: {exc}") from None
    if arr.ndim != 1:
        raise ListViterbiError(f"{name} must be 1-D (one log-likelihood per hypothesis), got shape {arr.shape}")
    _check_values(arr, name)
    return np.ascontiguousarray(arr)


def _checked_trans(a, name: str, link: str, n_prev: int, n_cur: int, dtype) -> np.ndarray:
    """The (n_prev, n_cur) transition matrix as a C-contiguous ``dtype`` array, with no NaN or +inf."""
    try:
        arr = np.asarray(a)
        arr = arr.astype(dtype, copy=False) if arr.dtype != dtype else arr
    except (TypeError, ValueError) as exc:
        raise ListViterbiError(f"{name} must be a 2-D array of log-likelihoods: {exc}") from None
    if arr.shape != (n_prev, n_cur):
        raise ListViterbiError(f"{name} has shape {arr.shape} but it links {link}: expected shape ({n_prev}, {n_cur})")
    _check_values(arr, name)
    return np.ascontiguousarray(arr)


def _check_values(arr: np.ndarray, name: str) -> None:
    # One reduction finds both: the max is NaN if any entry is, and +inf if any entry is (and none is NaN).
    if arr.size == 0 or arr.max() < np.inf:
        return
    bad = np.isnan(arr) | np.isposinf(arr)
    if bad.any():
        where = tuple(int(x) for x in np.argwhere(bad)[0])
        value = arr[where]
        raise ListViterbiError(
            f"{name} holds {value} at index {where if len(where) > 1 else where[0]}: log-likelihoods must be finite "
            "or -inf (use -inf for an impossible hypothesis or a forbidden transition)"
        )
