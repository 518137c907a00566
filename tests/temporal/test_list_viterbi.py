"""The List Viterbi Algorithm (§3.7) against brute-force enumeration, a plain Viterbi and naive per-node lists."""

import itertools

import numpy as np
import pytest

from mvpose.errors import MvposeError
from mvpose.temporal.list_viterbi import METHODS, KBestPaths, ListViterbiError, SlidingListViterbi, list_viterbi


def _partial_scores(obs, trans, path):
    """S_0..S_{L-1} of a path, accumulated in the documented order."""
    s = [float(obs[0][path[0]])]
    for t in range(1, len(path)):
        s.append((s[-1] + float(trans[t - 1][path[t - 1], path[t]])) + float(obs[t][path[t]]))
    return s


def _brute_force(obs, trans, k):
    """All finite paths sorted by the documented key, the best k: (scores (m,), nodes (m, L))."""
    n_frames = len(obs)
    ranked = []
    for path in itertools.product(*[range(len(o)) for o in obs]):
        s = _partial_scores(obs, trans, path)
        if s[-1] == -np.inf:
            continue
        key = [-s[-1], path[-1]]
        for t in range(n_frames - 2, -1, -1):
            key += [-s[t + 1], path[t]]
        ranked.append((tuple(key), s[-1], path))
    ranked.sort(key=lambda x: x[0])
    ranked = ranked[:k]
    return np.array([r[1] for r in ranked]), np.array([r[2] for r in ranked], np.int64).reshape(-1, n_frames)


def _random_trellis(rng, sizes, *, integer=False, float32=False, p_forbid=0.2, p_impossible=0.1):
    """obs (N_t,) and trans (N_t, N_t+1); integer values make many exact ties."""

    def draw(shape):
        return rng.integers(-3, 1, size=shape).astype(float) if integer else rng.normal(size=shape)

    obs = [draw(n) for n in sizes]
    for o in obs:
        o[rng.random(o.shape) < p_impossible] = -np.inf
    trans = []
    for a, b in itertools.pairwise(sizes):
        m = draw((a, b))
        m[rng.random(m.shape) < p_forbid] = -np.inf
        trans.append(m.astype(np.float32) if float32 else m)
    return obs, trans


def _assert_valid(result, obs, trans):
    """Node indices in range, distinct paths, non-increasing finite scores equal to a recomputation from the arrays."""
    assert isinstance(result, KBestPaths)
    assert result.nodes.dtype == np.int64 and result.scores.dtype == np.float64
    assert result.nodes.shape == (result.n_paths, len(obs)) and result.length == len(obs)
    for t, o in enumerate(obs):
        assert np.all((result.nodes[:, t] >= 0) & (result.nodes[:, t] < len(o)))
    assert len({tuple(p) for p in result.nodes}) == result.n_paths
    assert np.all(np.isfinite(result.scores)) and np.all(np.diff(result.scores) <= 0)
    for path, score in zip(result.nodes, result.scores, strict=True):
        terms = [obs[t][path[t]] for t in range(len(obs))]
        terms += [float(trans[t][path[t], path[t + 1]]) for t in range(len(obs) - 1)]
        np.testing.assert_allclose(np.sum(terms[::-1]), score, rtol=0, atol=1e-9)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", range(24))
def test_k_best_equal_brute_force(seed, method):
    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, 7, size=rng.integers(2, 6))
    obs, trans = _random_trellis(rng, sizes, integer=seed % 2 == 0, float32=seed % 3 == 0)
    k = int(rng.integers(1, 40))
    want_scores, want_nodes = _brute_force(obs, trans, k)
    got = list_viterbi(obs, trans, k, method=method)
    np.testing.assert_allclose(got.scores, want_scores, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.nodes, want_nodes)  # the documented tie-breaking, exactly
    _assert_valid(got, obs, trans)


@pytest.mark.parametrize("method", METHODS)
def test_k_larger_than_the_number_of_paths_returns_them_all(method):
    rng = np.random.default_rng(5)
    obs, trans = _random_trellis(rng, [3, 2, 4], p_forbid=0.3)
    n_finite = len(_brute_force(obs, trans, 10**6)[0])
    assert 0 < n_finite < 24
    got = list_viterbi(obs, trans, 500, method=method)
    assert got.n_paths == n_finite
    np.testing.assert_array_equal(got.nodes, _brute_force(obs, trans, 500)[1])


@pytest.mark.parametrize("method", METHODS)
def test_one_frame_trellis_ranks_the_observations(method):
    obs = [np.array([0.5, -np.inf, 2.0, 0.5, -1.0])]
    got = list_viterbi(obs, [], 4, method=method)
    np.testing.assert_array_equal(got.scores, [2.0, 0.5, 0.5, -1.0])
    np.testing.assert_array_equal(got.nodes[:, 0], [2, 0, 3, 4])  # the tie goes to the smaller index


@pytest.mark.parametrize("method", METHODS)
def test_ties_follow_the_node_sequence_read_from_the_newest_frame(method):
    obs = [np.zeros(2), np.zeros(2)]
    got = list_viterbi(obs, [np.zeros((2, 2))], 4, method=method)
    np.testing.assert_array_equal(got.scores, np.zeros(4))
    np.testing.assert_array_equal(got.nodes, [[0, 0], [1, 0], [0, 1], [1, 1]])


@pytest.mark.parametrize("method", METHODS)
def test_no_finite_path_gives_an_empty_result(method):
    empty_frame = list_viterbi([np.zeros(2), np.zeros(0), np.zeros(3)], [np.zeros((2, 0)), np.zeros((0, 3))], 5)
    assert empty_frame.n_paths == 0 and empty_frame.nodes.shape == (0, 3)
    forbidden = list_viterbi([np.zeros(2), np.zeros(2)], [np.full((2, 2), -np.inf)], 5, method=method)
    assert forbidden.n_paths == 0 and forbidden.nodes.shape == (0, 2) and forbidden.scores.shape == (0,)


def _plain_viterbi(obs, trans):
    """The best path by the textbook recursion (numpy max/argmax over predecessors, then backtracking)."""
    delta = np.asarray(obs[0], float)
    back = []
    for o, m in zip(obs[1:], trans, strict=True):
        cand = delta[:, None] + np.asarray(m, float)
        back.append(np.argmax(cand, axis=0))
        delta = cand.max(axis=0) + o
    path = [int(np.argmax(delta))]
    for b in back[::-1]:
        path.append(int(b[path[-1]]))
    return float(delta.max()), path[::-1]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", range(4))
def test_k_one_equals_plain_viterbi(seed, method):
    rng = np.random.default_rng(100 + seed)
    obs, trans = _random_trellis(rng, rng.integers(20, 50, size=10), p_impossible=0.0)
    score, path = _plain_viterbi(obs, trans)
    got = list_viterbi(obs, trans, 1, method=method)
    assert got.n_paths == 1
    np.testing.assert_allclose(got.scores[0], score, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.nodes[0], path)


def _naive_lists(obs, trans, k):
    """The parallel LVA by definition: per node, sort all N * K candidates (numpy lexsort), keep K; backtrack."""
    lists = [[(float(o), -1, -1)] if o > -np.inf else [] for o in obs[0]]  # (score, predecessor, its rank)
    history = [lists]
    for o, m in zip(obs[1:], trans, strict=True):
        new = []
        for j in range(len(o)):
            cand = [
                ((sc + float(m[i, j])) + float(o[j]), i, r)
                for i, lst in enumerate(lists)
                for r, (sc, _, _) in enumerate(lst)
            ]
            cand = [c for c in cand if c[0] > -np.inf]
            if not cand:
                new.append([])
                continue
            arr = np.array(cand)
            order = np.lexsort((arr[:, 2], arr[:, 1], -arr[:, 0]))[:k]
            new.append([cand[q] for q in order])
        lists = new
        history.append(lists)
    final = [(sc, j, r) for j, lst in enumerate(lists) for r, (sc, _, _) in enumerate(lst)]
    final.sort(key=lambda c: (-c[0], c[1], c[2]))
    scores, nodes = [], []
    for sc, j, r in final[:k]:
        path = [j]
        for t in range(len(obs) - 1, 0, -1):
            _, j, r = history[t][j][r]
            path.append(j)
        scores.append(sc)
        nodes.append(path[::-1])
    return np.array(scores), np.array(nodes, np.int64).reshape(-1, len(obs))


@pytest.mark.parametrize(
    ("sizes", "k", "integer"),
    [
        ([12, 20, 7, 15, 18, 9], 60, False),
        ([12, 20, 7, 15, 18, 9], 60, True),
        ([100, 1, 30], 90, False),  # long candidate streams: the lazy method refills its chunks several times
        ([3, 100], 250, True),
    ],
)
def test_both_methods_equal_naive_per_node_lists(sizes, k, integer):
    rng = np.random.default_rng(sum(sizes) + k)
    obs, trans = _random_trellis(rng, sizes, integer=integer, p_forbid=0.1, p_impossible=0.05)
    want_scores, want_nodes = _naive_lists(obs, trans, k)
    for method in METHODS:
        got = list_viterbi(obs, trans, k, method=method)
        np.testing.assert_array_equal(got.scores, want_scores)
        np.testing.assert_array_equal(got.nodes, want_nodes)
        _assert_valid(got, obs, trans)


def test_methods_agree_bit_for_bit_on_a_larger_trellis():
    rng = np.random.default_rng(7)
    obs, trans = _random_trellis(rng, rng.integers(40, 70, size=8), float32=True, p_forbid=0.05)
    lazy = list_viterbi(obs, trans, 200, method="lazy")
    parallel = list_viterbi(obs, trans, 200, method="parallel")
    assert lazy.n_paths == 200
    np.testing.assert_array_equal(lazy.scores, parallel.scores)
    np.testing.assert_array_equal(lazy.nodes, parallel.nodes)
    _assert_valid(lazy, obs, trans)


def _sliding_stream(rng, n_pushes):
    """(obs, trans or None) pushes with gaps, a frame without hypotheses, and N growing over time."""
    prev = None
    for t in range(n_pushes):
        n = 0 if t == 9 else int(rng.integers(1, 4 + t // 3))
        obs = rng.normal(size=n)
        obs[rng.random(n) < 0.1] = -np.inf
        gap = prev is None or t in (6, 15)
        trans = None if gap else rng.normal(size=(prev, n))
        if trans is not None:
            trans[rng.random(trans.shape) < 0.2] = -np.inf
        yield obs, trans
        prev = n


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("window", [1, 2, 4])
def test_sliding_window_equals_list_viterbi_on_the_last_frames(window, method):
    rng = np.random.default_rng(window)
    lva = SlidingListViterbi(window, 6, method=method)
    obs_hist, trans_hist = [], []
    for obs, trans in _sliding_stream(rng, 20):
        if trans is None:
            obs_hist, trans_hist = [], []
        else:
            trans_hist.append(trans)
        obs_hist.append(obs)
        got = lva.push(obs, trans)
        in_window = obs_hist[-window:]
        want = list_viterbi(in_window, trans_hist[len(trans_hist) - len(in_window) + 1 :], 6)
        assert lva.length == len(in_window) == got.length
        np.testing.assert_array_equal(got.scores, want.scores)
        np.testing.assert_array_equal(got.nodes, want.nodes)


def test_sliding_window_with_threaded_forward_chains_equals_list_viterbi(monkeypatch):
    import mvpose.temporal.list_viterbi as module

    monkeypatch.setattr(module, "_PARALLEL_WORK", 0)  # take the multi-threaded kernel even on small frames
    rng = np.random.default_rng(21)
    obs, trans = _random_trellis(rng, rng.integers(60, 140, size=7))
    lva = SlidingListViterbi(4, 30, threaded=True)
    for t in range(len(obs)):
        got = lva.push(obs[t], None if t == 0 else trans[t - 1])
        lo = max(0, t - 3)
        want = list_viterbi(obs[lo : t + 1], trans[lo:t], 30)
        np.testing.assert_array_equal(got.scores, want.scores)
        np.testing.assert_array_equal(got.nodes, want.nodes)


def test_sliding_window_with_float32_storage_equals_list_viterbi_on_float32_matrices():
    rng = np.random.default_rng(11)
    obs, trans = _random_trellis(rng, [5, 7, 6, 8, 4])
    lva = SlidingListViterbi(3, 10, trans_dtype=np.float32)
    for t in range(len(obs)):
        got = lva.push(obs[t], None if t == 0 else trans[t - 1])
    want = list_viterbi(obs[2:], [m.astype(np.float32) for m in trans[2:]], 10)
    np.testing.assert_array_equal(got.scores, want.scores)
    np.testing.assert_array_equal(got.nodes, want.nodes)


def test_sliding_window_scores_count_only_the_terms_inside_the_window():
    obs = [np.array([100.0, 0.0]), np.array([1.0, 2.0]), np.array([0.5])]
    trans = [np.array([[5.0, -np.inf], [0.0, 0.0]]), np.array([[0.25], [-1.0]])]
    lva = SlidingListViterbi(2, 5)
    lva.push(obs[0], None)
    lva.push(obs[1], trans[0])
    got = lva.push(obs[2], trans[1])
    # Window = frames 1 and 2: obs_1 + trans_1 + obs_2 only (frame 0 and the transition into frame 1 are out).
    np.testing.assert_array_equal(got.scores, [1.0 + 0.25 + 0.5, 2.0 - 1.0 + 0.5])
    np.testing.assert_array_equal(got.nodes, [[0, 0], [1, 0]])


def test_reset_and_none_start_a_new_trellis():
    lva = SlidingListViterbi(5, 3)
    lva.push(np.zeros(2), None)
    lva.push(np.ones(3), np.zeros((2, 3)))
    assert lva.length == 2
    got = lva.push(np.array([4.0, 3.0]), None)
    assert lva.length == 1 and got.length == 1
    np.testing.assert_array_equal(got.scores, [4.0, 3.0])
    lva.reset()
    assert lva.length == 0
    with pytest.raises(ListViterbiError, match=r"no previous frame.*trans_ll=None"):
        lva.push(np.zeros(2), np.zeros((2, 2)))
    assert lva.push(np.zeros(2), None).n_paths == 2
    assert (lva.window, lva.k, lva.method) == (5, 3, "lazy")


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (
            lambda: list_viterbi([np.zeros(2), np.zeros(3)], [np.zeros((2, 4))], 1),
            r"trans_ll\[0\].*\(2, 4\).*frame 0.*frame 1.*\(2, 3\)",
        ),
        (lambda: list_viterbi([np.zeros(2), np.zeros(3)], [], 1), "1 matrices|0 matrices"),
        (lambda: list_viterbi([np.zeros(2)], [np.zeros((2, 2))], 1), "1 matrices but obs_ll has 1 frames"),
        (lambda: list_viterbi([], [], 1), "obs_ll is empty"),
        (lambda: list_viterbi([np.array([0.0, np.nan])], [], 1), r"obs_ll\[0\] holds nan at index 1"),
        (lambda: list_viterbi([np.array([np.inf])], [], 1), r"obs_ll\[0\] holds inf"),
        (
            lambda: list_viterbi([np.zeros(2), np.zeros(2)], [np.array([[0, 0], [np.nan, 0]])], 1),
            r"trans_ll\[0\] holds nan at index \(1, 0\)",
        ),
        (lambda: list_viterbi([np.zeros((2, 2))], [], 1), r"obs_ll\[0\] must be 1-D"),
        (lambda: list_viterbi([np.zeros(2)], [], 0), "k .* >= 1, got 0"),
        (lambda: list_viterbi([np.zeros(2)], [], 2.5), "k .* integer"),
        (lambda: list_viterbi([np.zeros(2)], [], True), "k .* integer"),
        (lambda: list_viterbi([np.zeros(2)], [], 1, method="serial"), "method must be one of"),
        (lambda: SlidingListViterbi(0, 5), "window must be an integer >= 1"),
        (lambda: SlidingListViterbi(3, -1), "k .* >= 1"),
        (lambda: SlidingListViterbi(3, 5, trans_dtype=np.int32), "trans_dtype"),
        (lambda: SlidingListViterbi(3, 5).push(np.zeros(2), np.zeros((2, 2))), "no previous frame"),
        (lambda: SlidingListViterbi(3, 5).push(np.array([np.nan]), None), "obs_ll of push #0 holds nan"),
    ],
)
def test_bad_input_raises_a_clear_error(call, match):
    with pytest.raises(ListViterbiError, match=match) as info:
        call()
    assert isinstance(info.value, MvposeError) and isinstance(info.value, ValueError)


def test_push_with_a_matrix_of_the_wrong_shape_names_the_shapes():
    lva = SlidingListViterbi(3, 5)
    lva.push(np.zeros(2), None)
    with pytest.raises(
        ListViterbiError,
        match=r"push #1 has shape \(3, 4\).*previous frame \(2 hypotheses\).*new one \(4 hypotheses\).*\(2, 4\)",
    ):
        lva.push(np.zeros(4), np.zeros((3, 4)))
    with pytest.raises(ListViterbiError, match=r"push #1 holds inf"):
        lva.push(np.zeros(1), np.array([[np.inf], [0.0]]))
    assert lva.length == 1  # a rejected push changes nothing
