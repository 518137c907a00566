"""Numba kernels of the List Viterbi Algorithm (§3.7; Seshadri & Sundberg 1994): the K best paths of a trellis.

Trellis layout shared by every kernel (built by :mod:`mvpose.temporal.list_viterbi`), for L frames:

- ``sizes`` (L,) int64: N_s, the number of nodes (pose hypotheses) at frame s.
- ``obs`` flat float64, ``obs_off`` (L,) int64: ``obs[obs_off[s] + j]`` = log p(O_s | π_j, x_j) of node j (eq. 9).
- ``tr`` flat float32 or float64, ``tr_off`` (L,) int64: ``tr[tr_off[s] + i * N_s + j]`` = log transition
  likelihood (eq. 17) from node i at frame s - 1 to node j at frame s, row-major (N_{s-1}, N_s); ``tr_off[0]`` is
  not read.  -inf marks a forbidden transition or an impossible node; NaN and +inf never occur (checked upstream).

The score of a path (x_0, ..., x_{L-1}) is the log of eq. 16, accumulated from the oldest frame in one fixed order,
S_0 = obs_0[x_0], S_s = (S_{s-1} + tr_s[x_{s-1}, x_s]) + obs_s[x_s], so that every algorithm here (and a brute-force
check) produces bit-identical scores.

Canonical order of paths (the tie-breaking every kernel follows): the list of paths ending at node j of frame s is
sorted by (S_s descending, x_{s-1} ascending, rank of the prefix in the list of x_{s-1} ascending); the final list by
(S_{L-1} descending, x_{L-1} ascending, rank at x_{L-1} ascending).  Unrolled, a path's sort key is
(-S_{L-1}, x_{L-1}, -S_{L-1}, x_{L-2}, -S_{L-2}, x_{L-3}, ..., -S_1, x_0): among paths of equal score the one whose
node sequence, read from the newest frame back, is lexicographically smaller comes first (the partial scores only
matter when rounding makes two different partial scores meet in the same total).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# Capacity of a node's first stream chunk in the lazy LVA, and its growth factor per refill.
_FIRST_CHUNK = 4
_CHUNK_GROWTH = 4
# Nodes per parallel task of a trellis step (large enough that a task amortises its heap buffers).
_MIN_BLOCK = 16


@njit(cache=True, nogil=True)
def _better(sa, ia, sb, ib):
    """True when candidate (score sa, predecessor ia) precedes (sb, ib) in the canonical order."""
    return sa > sb or (sa == sb and ia < ib)


@njit(cache=True, nogil=True)
def _sift_down(hv, hi, hr, base, n, pos):
    """Restore the max-heap (canonical order, best at ``base``) below ``pos`` in the region base..base+n."""
    v = hv[base + pos]
    i = hi[base + pos]
    r = hr[base + pos]
    while True:
        c = 2 * pos + 1
        if c >= n:
            break
        if c + 1 < n and _better(hv[base + c + 1], hi[base + c + 1], hv[base + c], hi[base + c]):
            c += 1
        if not _better(hv[base + c], hi[base + c], v, i):
            break
        hv[base + pos] = hv[base + c]
        hi[base + pos] = hi[base + c]
        hr[base + pos] = hr[base + c]
        pos = c
    hv[base + pos] = v
    hi[base + pos] = i
    hr[base + pos] = r


@njit(cache=True, nogil=True)
def _sift_up(hv, hi, hr, base, pos):
    """Move the entry at ``pos`` up the max-heap rooted at ``base``."""
    v = hv[base + pos]
    i = hi[base + pos]
    r = hr[base + pos]
    while pos > 0:
        p = (pos - 1) // 2
        if not _better(v, i, hv[base + p], hi[base + p]):
            break
        hv[base + pos] = hv[base + p]
        hi[base + pos] = hi[base + p]
        hr[base + pos] = hr[base + p]
        pos = p
    hv[base + pos] = v
    hi[base + pos] = i
    hr[base + pos] = r


@njit(cache=True, nogil=True)
def forward_best_scores(obs, obs_off, sizes, tr, tr_off, f):
    """Plain Viterbi forward pass: f[obs_off[s] + j] = best partial score S_s of a path ending at node j of frame s.

    ``f`` has the layout of ``obs``; -inf where no path reaches the node.  The value equals the score of the best
    path ending there exactly: max_i((S + tr) + o) == (max_i(S + tr)) + o since rounding is monotone.  Serial: one
    pass is memory-bound and a parallel region per frame costs more than it saves on a loaded machine.
    """
    n_frames = sizes.size
    n_max = 0
    for s in range(n_frames):
        n_max = max(n_max, sizes[s])
    acc = np.empty(n_max)
    prev = np.empty(n_max)
    for j in range(sizes[0]):
        f[obs_off[0] + j] = obs[obs_off[0] + j]
    for s in range(1, n_frames):
        n_prev = sizes[s - 1]
        n_cur = sizes[s]
        for i in range(n_prev):
            prev[i] = f[obs_off[s - 1] + i]
        acc[:n_cur] = -np.inf
        for i in range(n_prev):
            fi = prev[i]
            row = tr[tr_off[s] + i * n_cur : tr_off[s] + (i + 1) * n_cur]
            # Row i is contiguous and the max unconditional: this loop compiles to SIMD.
            for j in range(n_cur):
                acc[j] = max(acc[j], fi + row[j])
        for j in range(n_cur):
            f[obs_off[s] + j] = acc[j] + obs[obs_off[s] + j]


@njit(cache=True, nogil=True)
def _gather_chain_heads(chains, stride, active, prev_at, n_prev):
    """The active chains' vectors at the previous frame as a contiguous (n_prev, chains) table."""
    prev = np.empty((n_prev, active.size))
    for a in range(active.size):
        for i in range(n_prev):
            prev[i, a] = chains[active[a] * stride + prev_at + i]
    return prev


@njit(cache=True, nogil=True)
def _extend_block(chains, stride, active, prev, new_at, n_prev, n_cur, tr, to, obs, oo, j0):
    """Columns j0..j0+63 of :func:`extend_forward_chains` for every active chain."""
    block = 64
    n_act = active.size
    w = min(n_cur, j0 + block) - j0
    acc = np.full((n_act, block), -np.inf)
    seg = np.full(block, -np.inf)
    for i in range(n_prev):
        row = to + i * n_cur + j0
        for jj in range(w):
            seg[jj] = tr[row + jj]
        for a in range(n_act):
            fi = prev[i, a]
            # Unconditional max over a full block: this loop compiles to SIMD.
            for jj in range(block):
                acc[a, jj] = max(acc[a, jj], fi + seg[jj])
    for a in range(n_act):
        out = active[a] * stride + new_at + j0
        for jj in range(w):
            chains[out + jj] = acc[a, jj] + obs[oo + j0 + jj]


@njit(cache=True, nogil=True)
def extend_forward_chains(chains, stride, active, prev_at, new_at, n_prev, n_cur, tr, to, obs, oo):
    """Extend several Viterbi forward passes (one per window start) by the same new frame.

    chains: flat float64; chain c's forward scores at some frame start at ``c * stride + at``, where ``at`` is that
    frame's offset inside a chain (``prev_at`` the previous frame, ``new_at`` the new one).  For each chain c in
    ``active``: new[j] = max_i(prev[i] + tr[to + i * n_cur + j]) + obs[oo + j], the recursion of
    :func:`forward_best_scores`, so the values are identical.  The new matrix is read once for all chains (a block
    of 64 columns stays in L1 while every chain uses it): a window's T forward passes then cost one matrix read per
    frame instead of T.
    """
    prev = _gather_chain_heads(chains, stride, active, prev_at, n_prev)
    for b in range((n_cur + 63) // 64):
        _extend_block(chains, stride, active, prev, new_at, n_prev, n_cur, tr, to, obs, oo, 64 * b)


@njit(cache=True, nogil=True, parallel=True)
def extend_forward_chains_parallel(chains, stride, active, prev_at, new_at, n_prev, n_cur, tr, to, obs, oo):
    """:func:`extend_forward_chains` with the column blocks spread over threads (for large frames)."""
    prev = _gather_chain_heads(chains, stride, active, prev_at, n_prev)
    for b in prange((n_cur + 63) // 64):
        _extend_block(chains, stride, active, prev, new_at, n_prev, n_cur, tr, to, obs, oo, 64 * b)


# ----------------------------------------------------------------------------------------------------------------
# Parallel LVA: every node keeps its K best partial paths.


@njit(cache=True, nogil=True)
def _merge_node(prev_scores, prev_n, col, o, k, hv, hi, hr, out_scores, out_bp, bp_base):
    """K-way heap merge of the sorted predecessor lists for one node.

    prev_scores (N_prev, k) sorted lists, prev_n (N_prev,) their lengths, col (N_prev,) the transition column into
    the node, o its observation term.  Candidates (prev_scores[i, r] + col[i]) + o in canonical order; writes the
    best ``<= k`` finite ones to out_scores[:m] and back-pointers i * k + r to out_bp[bp_base:bp_base + m].
    Returns m.  hv, hi, hr: scratch of length >= N_prev.
    """
    n = 0
    for i in range(prev_n.size):
        if prev_n[i] == 0:
            continue
        c = (prev_scores[i, 0] + col[i]) + o
        if c == -np.inf:
            continue
        hv[n] = c
        hi[n] = i
        hr[n] = 0
        n += 1
    for pos in range(n // 2 - 1, -1, -1):
        _sift_down(hv, hi, hr, 0, n, pos)
    m = 0
    while m < k and n > 0:
        out_scores[m] = hv[0]
        i = hi[0]
        r = hr[0]
        out_bp[bp_base + m] = i * k + r
        m += 1
        r += 1
        c = -np.inf
        if r < prev_n[i]:
            c = (prev_scores[i, r] + col[i]) + o
        if c == -np.inf:
            # The predecessor's list is used up: the last leaf replaces the root.
            n -= 1
            hv[0] = hv[n]
            hi[0] = hi[n]
            hr[0] = hr[n]
        else:
            hv[0] = c
            hr[0] = r
        if n > 0:
            _sift_down(hv, hi, hr, 0, n, 0)
    return m


@njit(cache=True, nogil=True, parallel=True)
def _parallel_step(prev_scores, prev_n, tr, to, obs, co, n_cur, k, cur_scores, cur_n, bp, bp_off, n_threads):
    """One trellis step of the parallel LVA: the K best lists of all n_cur nodes of a frame (prange over nodes)."""
    n_prev = prev_n.size
    n_blocks = max(1, min(4 * n_threads, n_cur // _MIN_BLOCK))
    for b in prange(n_blocks):
        hv = np.empty(n_prev)
        hi = np.empty(n_prev, np.int64)
        hr = np.empty(n_prev, np.int64)
        col = np.empty(n_prev)
        for j in range(b * n_cur // n_blocks, (b + 1) * n_cur // n_blocks):
            for i in range(n_prev):
                col[i] = tr[to + i * n_cur + j]
            cur_n[j] = _merge_node(
                prev_scores, prev_n, col, obs[co + j], k, hv, hi, hr, cur_scores[j], bp, bp_off + j * k
            )


@njit(cache=True, nogil=True)
def parallel_lva(obs, obs_off, sizes, tr, tr_off, k, bp, n_threads):
    """The K best paths by the parallel LVA: K lists per node, merged frame by frame, then backtracked.

    bp: flat int32 or int64 scratch of at least k * sum(sizes[1:]) entries (back-pointers i * k + r), where
    k * max(sizes) fits its type.  Returns (scores (K',) float64, nodes (K', L) int64), best first, K' <= k.
    """
    n_frames = sizes.size
    n_max = 0
    for s in range(n_frames):
        n_max = max(n_max, sizes[s])
    prev_scores = np.empty((n_max, k))
    cur_scores = np.empty((n_max, k))
    n_lists = np.zeros((n_frames, n_max), np.int64)
    bp_off = np.zeros(n_frames, np.int64)
    for j in range(sizes[0]):
        o = obs[obs_off[0] + j]
        cur_scores[j, 0] = o
        n_lists[0, j] = 1 if o > -np.inf else 0
    at = 0
    for s in range(1, n_frames):
        prev_scores, cur_scores = cur_scores, prev_scores
        bp_off[s] = at
        _parallel_step(
            prev_scores,
            n_lists[s - 1, : sizes[s - 1]],
            tr,
            tr_off[s],
            obs,
            obs_off[s],
            sizes[s],
            k,
            cur_scores,
            n_lists[s, : sizes[s]],
            bp,
            at,
            n_threads,
        )
        at += sizes[s] * k
    # Final merge over the nodes of the last frame (no further terms: zero column and observation).
    n_last = sizes[n_frames - 1]
    zeros = np.zeros(n_last)
    out_scores = np.empty(k)
    out_bp = np.empty(k, np.int64)
    hv = np.empty(n_last)
    hi = np.empty(n_last, np.int64)
    hr = np.empty(n_last, np.int64)
    m = _merge_node(cur_scores, n_lists[n_frames - 1, :n_last], zeros, 0.0, k, hv, hi, hr, out_scores, out_bp, 0)
    nodes = np.empty((m, n_frames), np.int64)
    for q in range(m):
        j = out_bp[q] // k
        r = out_bp[q] % k
        for s in range(n_frames - 1, 0, -1):
            nodes[q, s] = j
            code = bp[bp_off[s] + j * k + r]
            j = code // k
            r = code % k
        nodes[q, 0] = j
    return out_scores[:m].copy(), nodes


# ----------------------------------------------------------------------------------------------------------------
# Lazy LVA: the recursive enumeration of Jiménez & Marzal (1999) on top of a plain Viterbi pass.  A node's k-th
# best path is computed only when a successor asks for it, so the cost beyond the forward pass is about K * L heap
# operations instead of N * K per node and frame.


@njit(cache=True, nogil=True)
def _grown(a, size):
    """A copy of ``a`` with capacity ``size`` (>= a.size)."""
    b = np.empty(size, a.dtype)
    b[: a.size] = a
    return b


@njit(cache=True, nogil=True)
def _candidate(s, j, pred_score, i, n_frames, sizes, obs, obs_off, tr, tr_off):
    """Score of extending a path ending at node i of frame s - 1 (score pred_score) to node j of frame s.

    Frame n_frames is the virtual sink after the last frame: no terms are added there.
    """
    if s == n_frames:
        return pred_score
    return (pred_score + tr[tr_off[s] + i * sizes[s] + j]) + obs[obs_off[s] + j]


@njit(cache=True, nogil=True)
def _select_chunk(s, j, tv, ti, size, n_frames, sizes, obs, obs_off, tr, tr_off, f, sv, si):
    """The best ``size`` rank-0 candidates of node (s, j) after (tv, ti) in canonical order, best first.

    A rank-0 candidate from predecessor i extends i's best path (score f); only finite ones count.  Writes
    sv[:m], si[:m] and returns m (< size means the stream is exhausted).  Bounded selection: a heap with the
    worst kept candidate at its root.
    """
    n_prev = sizes[s - 1]
    po = obs_off[s - 1]
    m = 0
    for i in range(n_prev):
        c = _candidate(s, j, f[po + i], i, n_frames, sizes, obs, obs_off, tr, tr_off)
        if c == -np.inf:
            continue
        if not (c < tv or (c == tv and i > ti)):
            continue
        if m < size:
            # Sift up in a min-heap of the canonical order (root = worst).
            pos = m
            m += 1
            while pos > 0:
                p = (pos - 1) // 2
                if not _better(sv[p], si[p], c, i):
                    break
                sv[pos] = sv[p]
                si[pos] = si[p]
                pos = p
            sv[pos] = c
            si[pos] = i
        elif _better(c, i, sv[0], si[0]):
            pos = 0
            while True:
                ch = 2 * pos + 1
                if ch >= m:
                    break
                if ch + 1 < m and _better(sv[ch], si[ch], sv[ch + 1], si[ch + 1]):
                    ch += 1
                if not _better(c, i, sv[ch], si[ch]):
                    break
                sv[pos] = sv[ch]
                si[pos] = si[ch]
                pos = ch
            sv[pos] = c
            si[pos] = i
    # Heap sort: repeatedly move the worst to the end, leaving the array best first.
    for end in range(m - 1, 0, -1):
        wv = sv[0]
        wi = si[0]
        c = sv[end]
        i = si[end]
        sv[end] = wv
        si[end] = wi
        pos = 0
        while True:
            ch = 2 * pos + 1
            if ch >= end:
                break
            if ch + 1 < end and _better(sv[ch], si[ch], sv[ch + 1], si[ch + 1]):
                ch += 1
            if not _better(c, i, sv[ch], si[ch]):
                break
            sv[pos] = sv[ch]
            si[pos] = si[ch]
            pos = ch
        sv[pos] = c
        si[pos] = i
    return m


# Columns of the lazy LVA's node table (one int64 row per node; the sink is the last row).
_N_PATHS = 0  # paths found so far
_FIRST = 1  # path pool id of its best path (-1: none yet)
_LAST = 2  # path pool id of its latest path
_DONE = 3  # 1 when no further path exists
_PEND = 4  # the predecessor path of the latest path, whose successor is still to enter the heap (-1: none)
_STARTED = 5  # 1 once the stream is set up
_ST_START = 6  # the stream's current chunk in the chunk pool: start, length, read position
_ST_LEN = 7
_ST_POS = 8
_ST_MORE = 9  # 1 while candidates beyond the current chunk may exist
_ST_SIZE = 10  # size of the next chunk
_HP_START = 11  # the heap's region in the heap pool: start, capacity, entries
_HP_CAP = 12
_HP_N = 13
_N_FIELDS = 14


@njit(cache=True, nogil=True)
def _ensure(a, need):
    """``a`` itself when it holds ``need`` entries, else a copy grown to max(need, 2 * a.size)."""
    if need <= a.size:
        return a
    return _grown(a, max(need, 2 * a.size))


@njit(cache=True, nogil=True)
def _heap_push(row, c, key, pid, h_val, h_key, h_pid, n_h):
    """Add candidate (score c, predecessor index key, predecessor path pid) to the heap of node table row ``row``.

    A full region moves to a region of twice its capacity at the end of the pool.  Returns the (possibly grown)
    pools and the pool's new end.
    """
    if row[_HP_N] == row[_HP_CAP]:
        cap = max(4, 2 * row[_HP_CAP])
        h_val = _ensure(h_val, n_h + cap)
        h_key = _ensure(h_key, n_h + cap)
        h_pid = _ensure(h_pid, n_h + cap)
        src = row[_HP_START]
        for q in range(row[_HP_N]):
            h_val[n_h + q] = h_val[src + q]
            h_key[n_h + q] = h_key[src + q]
            h_pid[n_h + q] = h_pid[src + q]
        row[_HP_START] = n_h
        row[_HP_CAP] = cap
        n_h += cap
    pos = row[_HP_N]
    base = row[_HP_START]
    h_val[base + pos] = c
    h_key[base + pos] = key
    h_pid[base + pos] = pid
    row[_HP_N] += 1
    _sift_up(h_val, h_key, h_pid, base, pos)
    return h_val, h_key, h_pid, n_h


@njit(cache=True, nogil=True)
def _heap_pop(row, h_val, h_key, h_pid):
    """Remove the best candidate of node table row ``row``'s heap; returns (score, predecessor path)."""
    base = row[_HP_START]
    c = h_val[base]
    pid = h_pid[base]
    row[_HP_N] -= 1
    n = row[_HP_N]
    h_val[base] = h_val[base + n]
    h_key[base] = h_key[base + n]
    h_pid[base] = h_pid[base + n]
    if n > 0:
        _sift_down(h_val, h_key, h_pid, base, n, 0)
    return c, pid


@njit(cache=True, nogil=True)
def _refill_stream(row, s, j, n_frames, sizes, obs, obs_off, tr, tr_off, f, c_val, c_idx, n_c):
    """Select node (s, j)'s next chunk of rank-0 candidates (after the last one selected) into the chunk pool.

    Returns the (possibly grown) pools and the pool's new end.
    """
    if row[_ST_LEN] > 0:
        tv = c_val[row[_ST_START] + row[_ST_LEN] - 1]
        ti = c_idx[row[_ST_START] + row[_ST_LEN] - 1]
    else:
        tv = np.inf
        ti = -1
    size = min(row[_ST_SIZE], sizes[s - 1])
    c_val = _ensure(c_val, n_c + size)
    c_idx = _ensure(c_idx, n_c + size)
    m = _select_chunk(s, j, tv, ti, size, n_frames, sizes, obs, obs_off, tr, tr_off, f, c_val[n_c:], c_idx[n_c:])
    row[_ST_START] = n_c
    row[_ST_LEN] = m
    row[_ST_POS] = 0
    row[_ST_MORE] = 1 if (m == size and size < sizes[s - 1]) else 0
    row[_ST_SIZE] *= _CHUNK_GROWTH
    return c_val, c_idx, n_c + m


@njit(cache=True, nogil=True)
def lazy_lva(obs, obs_off, sizes, tr, tr_off, f, k):
    """The K best paths by lazy (recursive) enumeration after a Viterbi forward pass ``f`` (forward_best_scores).

    Same result, bit for bit, as :func:`parallel_lva`.  Per node: its paths found so far (a linked list in a path
    pool), a stream of rank-0 candidates (its predecessors' best paths, selected in growing chunks from the
    transition column), and a heap of higher-rank candidates, at most one per predecessor.  Asking a node for its
    next path may first ask one predecessor for its next path (the replacement of the candidate last taken) or for
    its first path (the stream head); an explicit stack replaces the recursion (depth <= L + 1).  The virtual sink
    after the last frame collects the final list.
    Returns (scores (K',) float64, nodes (K', L) int64), best first, K' <= k.
    """
    n_frames = sizes.size
    node_off = np.zeros(n_frames + 2, np.int64)
    for s in range(n_frames):
        node_off[s + 1] = node_off[s] + sizes[s]
    sink = node_off[n_frames]
    n_nodes = sink + 1
    node_off[n_frames + 1] = n_nodes
    frame_of = np.empty(n_nodes, np.int64)
    for s in range(n_frames + 1):
        for v in range(node_off[s], node_off[s + 1]):
            frame_of[v] = s
    best_last = -np.inf
    for j in range(sizes[n_frames - 1]):
        best_last = max(best_last, f[obs_off[n_frames - 1] + j])

    node = np.zeros((n_nodes, _N_FIELDS), np.int64)
    node[:, _FIRST] = -1
    node[:, _LAST] = -1
    node[:, _PEND] = -1
    # Path pool: score, node (global id), predecessor path, next path of the same node (-1: not found yet).
    p_score = np.empty(4 * k + 64)
    p_node = np.empty(p_score.size, np.int64)
    p_pred = np.empty(p_score.size, np.int64)
    p_next = np.empty(p_score.size, np.int64)
    n_p = 0
    c_val = np.empty(16 * k + 64)  # chunk pool: rank-0 candidate scores and predecessor indices
    c_idx = np.empty(c_val.size, np.int64)
    n_c = 0
    h_val = np.empty(16 * k + 64)  # heap pool: candidate scores, predecessor indices, predecessor paths
    h_key = np.empty(h_val.size, np.int64)
    h_pid = np.empty(h_val.size, np.int64)
    n_h = 0

    stack = np.empty(n_frames + 2, np.int64)
    for _ in range(k):
        if node[sink, _DONE]:
            break
        depth = 1
        stack[0] = sink
        while depth > 0:
            v = stack[depth - 1]
            row = node[v]
            s = frame_of[v]
            blocked = -1
            new_score = 0.0
            new_pred = -2  # -2: no new path; -1: a frame-0 path (no predecessor)
            if row[_DONE]:
                pass
            elif s == 0:
                if row[_N_PATHS] == 0 and obs[obs_off[0] + v] > -np.inf:
                    new_score = obs[obs_off[0] + v]
                    new_pred = -1
                else:
                    row[_DONE] = 1
            else:
                j = v - node_off[s]
                pf = node_off[s - 1]
                if not row[_STARTED]:
                    row[_STARTED] = 1
                    row[_ST_MORE] = 1 if (best_last if s == n_frames else f[obs_off[s] + j]) > -np.inf else 0
                    row[_ST_SIZE] = _FIRST_CHUNK
                # The candidate last taken is replaced by the same predecessor's next path, once that is known.
                q = row[_PEND]
                if q >= 0:
                    u = p_node[q]
                    if p_next[q] >= 0:
                        nq = p_next[q]
                        c = _candidate(s, j, p_score[nq], u - pf, n_frames, sizes, obs, obs_off, tr, tr_off)
                        if c > -np.inf:
                            h_val, h_key, h_pid, n_h = _heap_push(row, c, u - pf, nq, h_val, h_key, h_pid, n_h)
                        row[_PEND] = -1
                    elif node[u, _DONE]:
                        row[_PEND] = -1
                    else:
                        blocked = u
                if blocked < 0:
                    if row[_ST_POS] == row[_ST_LEN] and row[_ST_MORE]:
                        c_val, c_idx, n_c = _refill_stream(
                            row, s, j, n_frames, sizes, obs, obs_off, tr, tr_off, f, c_val, c_idx, n_c
                        )
                    has_stream = row[_ST_POS] < row[_ST_LEN]
                    cs = row[_ST_START] + row[_ST_POS]
                    hb = row[_HP_START]
                    if not has_stream and row[_HP_N] == 0:
                        row[_DONE] = 1
                    elif has_stream and (row[_HP_N] == 0 or _better(c_val[cs], c_idx[cs], h_val[hb], h_key[hb])):
                        u = pf + c_idx[cs]
                        if node[u, _N_PATHS] == 0:
                            blocked = u  # the stream head's best path is not materialised yet
                        else:
                            row[_ST_POS] += 1
                            new_score = c_val[cs]
                            new_pred = node[u, _FIRST]
                    else:
                        new_score, new_pred = _heap_pop(row, h_val, h_key, h_pid)
                    if new_pred >= 0:
                        row[_PEND] = new_pred
            if blocked >= 0:
                stack[depth] = blocked
                depth += 1
                continue
            if new_pred != -2:
                p_score = _ensure(p_score, n_p + 1)
                p_node = _ensure(p_node, n_p + 1)
                p_pred = _ensure(p_pred, n_p + 1)
                p_next = _ensure(p_next, n_p + 1)
                p_score[n_p] = new_score
                p_node[n_p] = v
                p_pred[n_p] = new_pred
                p_next[n_p] = -1
                if row[_LAST] >= 0:
                    p_next[row[_LAST]] = n_p
                else:
                    row[_FIRST] = n_p
                row[_LAST] = n_p
                row[_N_PATHS] += 1
                n_p += 1
            depth -= 1

    m = node[sink, _N_PATHS]
    scores = np.empty(m)
    nodes = np.empty((m, n_frames), np.int64)
    p = node[sink, _FIRST]
    for q in range(m):
        scores[q] = p_score[p]
        x = p_pred[p]
        for s in range(n_frames - 1, -1, -1):
            nodes[q, s] = p_node[x] - node_off[s]
            x = p_pred[x]
        p = p_next[p]
    return scores, nodes
