"""The whole-sequence Viterbi against brute-force enumeration of all paths."""

import itertools

import numpy as np
import pytest

from mvpose.temporal.online_viterbi import OnlineViterbiError, WholeSequenceViterbi


def _brute(obs, trans):
    best, arg = -np.inf, None
    for path in itertools.product(*[range(len(o)) for o in obs]):
        s = sum(o[j] for o, j in zip(obs, path, strict=True))
        s += sum(trans[t][path[t], path[t + 1]] for t in range(len(path) - 1))
        if s > best:
            best, arg = s, path
    return best, arg


@pytest.mark.parametrize("seed", range(8))
def test_best_path_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, 5, size=rng.integers(1, 6))
    obs = [rng.normal(size=n) for n in sizes]
    trans = [rng.normal(size=(a, b)) for a, b in itertools.pairwise(sizes)]
    for tr in trans:
        tr[rng.random(tr.shape) < 0.2] = -np.inf
    v = WholeSequenceViterbi()
    v.push(obs[0])
    for o, tr in zip(obs[1:], trans, strict=True):
        v.push(o, tr)
    path, score = v.best_path()
    want, want_path = _brute(obs, trans)
    if np.isfinite(want):
        assert score == pytest.approx(want, abs=1e-9)
        assert tuple(path) == want_path


def test_gap_splits_into_segments():
    rng = np.random.default_rng(3)
    a = [rng.normal(size=3), rng.normal(size=2)]
    ta = [rng.normal(size=(3, 2))]
    b = [rng.normal(size=4), rng.normal(size=3)]
    tb = [rng.normal(size=(4, 3))]
    v = WholeSequenceViterbi()
    v.push(a[0])
    v.push(a[1], ta[0])
    v.push(np.zeros(0))  # gap
    v.push(b[0], None)
    v.push(b[1], tb[0])
    path, score = v.best_path()
    sa, pa = _brute(a, ta)
    sb, pb = _brute(b, tb)
    assert path.tolist() == [*pa, -1, *pb]
    assert score == pytest.approx(sa + sb)


def test_unlinked_frames_start_a_new_segment():
    v = WholeSequenceViterbi()
    v.push(np.array([0.0, 1.0]))
    v.push(np.array([2.0, 0.5]), np.full((2, 2), -np.inf))
    path, score = v.best_path()
    assert path.tolist() == [1, 0]
    assert score == pytest.approx(3.0)


def test_clear_errors():
    v = WholeSequenceViterbi()
    v.push(np.zeros(2))
    with pytest.raises(OnlineViterbiError, match="expected"):
        v.push(np.zeros(3), np.zeros((3, 3)))
    with pytest.raises(OnlineViterbiError, match="NaN"):
        v.push(np.array([np.nan]))
