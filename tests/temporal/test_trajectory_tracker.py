"""The trajectory tracker: trellis wiring, K-best trajectories, gaps and the best whole trajectory."""

import itertools

import numpy as np
import pytest

from mvpose.temporal.list_viterbi import list_viterbi
from mvpose.temporal.trajectory_tracker import TrackerError, TrajectoryTracker, TrellisFrame


class QuadraticTransition:
    """A stand-in for eq. 17: log p = -Σ_k |b_k - a_k|² / (2 · 0.05²) over the keypoints."""

    def log_likelihood_matrix(self, a, b):
        d = a[:, None] - b[None]
        return -(d**2).sum(axis=(2, 3)) / (2 * 0.05**2)


def _frame(f, kp, score, source=None):
    n = len(score)
    pose = np.zeros((n, 13))
    pose[:, 0] = np.arange(n)  # tag the node
    root = kp[:, 0]
    src = np.zeros(n, np.int8) if source is None else np.asarray(source, np.int8)
    return TrellisFrame(f, pose, root, np.asarray(score, float), kp, src, np.zeros(n, bool))


def _random_frames(rng, sizes):
    return [_frame(f, rng.normal(scale=0.05, size=(n, 8, 3)), rng.normal(size=n)) for f, n in enumerate(sizes)]


def test_trajectories_equal_list_viterbi_over_the_window():
    rng = np.random.default_rng(0)
    frames = _random_frames(rng, [3, 4, 2, 5, 3, 4])
    tr = QuadraticTransition()
    tracker = TrajectoryTracker(tr, window=3, k_traj=7)
    for t, fr in enumerate(frames):
        got = tracker.push(fr)
        win = frames[max(0, t - 2) : t + 1]
        want = list_viterbi(
            [w.score for w in win],
            [tr.log_likelihood_matrix(a.keypoints, b.keypoints) for a, b in itertools.pairwise(win)],
            7,
        )
        np.testing.assert_allclose(got.scores, want.scores, atol=1e-9)
        np.testing.assert_array_equal(got.frames, [w.frame for w in win])
        assert tracker.online_best() == int(want.nodes[0, -1])
        kp, pose, _, _ = tracker.trajectory_arrays()
        assert kp.shape == (len(want.scores), len(win), 8, 3)
        np.testing.assert_array_equal(pose[:, 0], want.nodes[:, -1])  # the newest node of each path


def test_best_whole_path_is_the_brute_force_optimum_and_gaps_split_it():
    rng = np.random.default_rng(1)
    tr = QuadraticTransition()
    a = _random_frames(rng, [2, 3, 2])
    b = [_frame(f + 4, fr.keypoints, fr.score) for f, fr in enumerate(_random_frames(rng, [3, 2]))]
    tracker = TrajectoryTracker(tr, window=10, k_traj=5)
    for fr in a:
        tracker.push(fr)
    assert tracker.push(None, frame=3) is None and tracker.length == 0
    for fr in b:
        tracker.push(fr)

    def brute(frames):
        best = max(
            itertools.product(*[range(len(f)) for f in frames]),
            key=lambda p: (
                sum(f.score[j] for f, j in zip(frames, p, strict=True))
                + sum(
                    tr.log_likelihood_matrix(frames[t].keypoints, frames[t + 1].keypoints)[p[t], p[t + 1]]
                    for t in range(len(p) - 1)
                )
            ),
        )
        return dict(zip([f.frame for f in frames], best, strict=True))

    assert tracker.best_whole_path() == brute(a) | brute(b)
    assert tracker.trajectories().frames.tolist() == [4, 5]  # the window restarted after the gap


def test_a_consistent_track_wins_over_higher_scoring_jumps():
    # Node 0 follows a smooth path; node 1 jumps around with a slightly better observation score.
    rng = np.random.default_rng(2)
    tracker = TrajectoryTracker(QuadraticTransition(), window=5, k_traj=3)
    for f in range(5):
        smooth = np.full((8, 3), 0.01 * f)
        jumpy = rng.normal(scale=0.5, size=(8, 3))
        tracker.push(_frame(f, np.stack([smooth, jumpy]), [0.0, 1.0]))
    assert tracker.trajectories().nodes[0].tolist() == [0] * 5


def test_clear_errors():
    with pytest.raises(TrackerError, match=">= 1"):
        TrajectoryTracker(QuadraticTransition(), window=0, k_traj=1)
    with pytest.raises(TrackerError, match="keypoints has shape"):
        TrellisFrame(0, np.zeros((2, 13)), np.zeros((2, 3)), np.zeros(2), np.zeros((3, 8, 3)), np.zeros(2), np.zeros(2))
    with pytest.raises(TrackerError, match="frame number"):
        TrajectoryTracker(QuadraticTransition(), window=2, k_traj=1).push(None)
