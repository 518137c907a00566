"""Temporal integration (§3.7): the trellis of per-frame hypotheses, K-best trajectories and predictions.

At every frame the ranked hypotheses of the single-frame cascade (detections
and the predictions made at the previous frame) become the nodes of a Viterbi
trellis: node scores are their observation log-likelihoods (eq. 9), edges the
transition log-likelihood of eq. 17 between consecutive frames.  A sliding-
window parallel List Viterbi (:mod:`.list_viterbi`) gives the K_traj best
trajectories over the last T frames (eq. 16); the newest pose of the best one
is the on-line estimate.  A plain Viterbi over the whole sequence
(:mod:`.online_viterbi`) gives, at the end, the best whole trajectory.
Predictions for the next frame (½ K_PosVerRdr) are drawn from the K_traj
trajectories (:mod:`.pose_prediction`: Kalman filtering per joint and inverse
kinematics).

A frame without hypotheses (subject lost, or too few cameras) is a gap: the
window restarts after it, so trajectories never bridge frames without
observations.  With the detections always in the trellis, the trajectories
re-initialise from them when predictions have drifted (the transition floor
of eq. 17 keeps every jump finite).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from mvpose.errors import MvposeError
from mvpose.temporal.list_viterbi import KBestPaths, SlidingListViterbi
from mvpose.temporal.online_viterbi import WholeSequenceViterbi


class TrackerError(MvposeError, ValueError):
    """Bad input to the trajectory tracker."""


@dataclass(frozen=True, eq=False)
class TrellisFrame:
    """The nodes of one frame: hypotheses with their eq. 9 scores.

    pose (N, 13) rad; root (N, 3) m world; score (N,) log p(O_t | π, x); keypoints (N, 8, 3) m (B of eq. 7);
    source (N,) int8, 0 = detection, 1 = prediction; optimised (N,) bool (went through §3.6.3).
    """

    frame: int
    pose: np.ndarray
    root: np.ndarray
    score: np.ndarray
    keypoints: np.ndarray
    source: np.ndarray
    optimised: np.ndarray

    def __post_init__(self):
        n = len(self.score)
        shapes = {
            "pose": (self.pose.shape, (n, 13)),
            "root": (self.root.shape, (n, 3)),
            "keypoints": (self.keypoints.shape, (n, 8, 3)),
            "source": (self.source.shape, (n,)),
            "optimised": (self.optimised.shape, (n,)),
        }
        for name, (got, want) in shapes.items():
            if tuple(got) != want:
                raise TrackerError(f"frame {self.frame}: {name} has shape {tuple(got)}, expected {want}")

    def __len__(self) -> int:
        return len(self.score)


@dataclass(frozen=True, eq=False)
class Trajectories:
    """The K best trajectories over the window at the newest frame (best first).

    frames (L,) frame numbers of the window (oldest first); nodes (M, L) node index per frame; scores (M,) log
    score of eq. 16 over the window.
    """

    frames: np.ndarray
    nodes: np.ndarray
    scores: np.ndarray

    @property
    def n_paths(self) -> int:
        return len(self.scores)


class TrajectoryTracker:
    """The per-sequence state of §3.7: window of trellis frames, List Viterbi and whole-sequence Viterbi.

    ``transition`` : a :class:`mvpose.models.transition_model.TransitionModel` at the sequence frame rate;
    ``window`` : T frames; ``k_traj`` : K_traj trajectories.
    """

    def __init__(self, transition, *, window: int, k_traj: int):
        if int(window) < 1 or int(k_traj) < 1:
            raise TrackerError(f"window (T) and k_traj (K_traj) must be >= 1; got {window}, {k_traj}")
        self.transition = transition
        self.window = int(window)
        self.k_traj = int(k_traj)
        self._lva = SlidingListViterbi(self.window, self.k_traj)
        self._whole = WholeSequenceViterbi()
        self._frames: deque[TrellisFrame] = deque(maxlen=self.window)
        self._pushed: list[int] = []
        self._paths: KBestPaths | None = None

    @property
    def length(self) -> int:
        """Frames in the current window (0 after a gap)."""
        return len(self._frames)

    def push(self, nodes: TrellisFrame | None, frame: int | None = None) -> Trajectories | None:
        """Add a frame's nodes (None or empty: a gap).  Returns the K best trajectories over the window."""
        if nodes is None or len(nodes) == 0:
            f = frame if nodes is None else nodes.frame
            if f is None:
                raise TrackerError("push(None) needs the frame number of the gap")
            self._lva.reset()
            self._frames.clear()
            self._whole.push(np.zeros(0))
            self._pushed.append(int(f))
            self._paths = None
            return None
        obs = np.asarray(nodes.score, dtype=np.float64)
        trans = None
        if self._frames:
            prev = self._frames[-1]
            trans = self.transition.log_likelihood_matrix(prev.keypoints, nodes.keypoints)
        self._paths = self._lva.push(obs, trans)
        self._whole.push(obs, trans)
        self._frames.append(nodes)
        self._pushed.append(int(nodes.frame))
        return self.trajectories()

    def trajectories(self) -> Trajectories | None:
        if self._paths is None or self._paths.n_paths == 0:
            return None
        frames = np.array([f.frame for f in self._frames][-self._paths.length :], dtype=np.int64)
        return Trajectories(frames, np.asarray(self._paths.nodes), np.asarray(self._paths.scores))

    def online_best(self) -> int | None:
        """Node index, in the newest frame, of the best trajectory's pose (the on-line estimate), or None."""
        tr = self.trajectories()
        return None if tr is None else int(tr.nodes[0, -1])

    def trajectory_arrays(self, max_paths: int | None = None):
        """(keypoints (M, L, 8, 3), last pose (M, 13), last root (M, 3), scores (M,)) of the K best trajectories."""
        tr = self.trajectories()
        if tr is None:
            return None
        m = tr.n_paths if max_paths is None else min(int(max_paths), tr.n_paths)
        window = list(self._frames)[-tr.nodes.shape[1] :]
        kp = np.stack([window[t].keypoints[tr.nodes[:m, t]] for t in range(len(window))], axis=1)
        last = window[-1]
        return kp, last.pose[tr.nodes[:m, -1]], last.root[tr.nodes[:m, -1]], tr.scores[:m]

    def predict(self, model, n: int, rng, kalman):
        """½ K_PosVerRdr predictions for the next frame (§3.7), or None without trajectories."""
        from mvpose.temporal.pose_prediction import predict_poses

        arrays = self.trajectory_arrays()
        if arrays is None or n <= 0:
            return None
        kp, pose, root, scores = arrays
        return predict_poses(model, kp, pose, root, scores, int(n), rng, kalman)

    def best_whole_path(self) -> dict[int, int]:
        """frame -> node index of the best whole trajectory over every pushed frame (gap frames left out)."""
        path, _ = self._whole.best_path()
        return {f: int(j) for f, j in zip(self._pushed, path, strict=True) if j >= 0}
