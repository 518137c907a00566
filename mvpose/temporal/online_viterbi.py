"""The best whole trajectory (§3.7, eq. 16) over a sequence of any length, computed frame by frame.

The sliding-window List Viterbi (:mod:`mvpose.temporal.list_viterbi`) gives the
K_traj best trajectories over the last T frames at each frame.  At the end of a
sequence the user also wants the single best trajectory over *all* frames: a
plain Viterbi (K = 1) forward pass carried over the whole sequence needs only
the per-frame back-pointers (N_t ints), not the transition matrices, so it runs
alongside at the cost of one max-plus product per frame.

A frame without hypotheses (a gap) ends a segment; the best whole trajectory
is the concatenation of each segment's best path, and gap frames have none.
"""

from __future__ import annotations

import numpy as np

from mvpose.errors import MvposeError
from mvpose.temporal._online_viterbi_kernels import viterbi_step_kernel


class OnlineViterbiError(MvposeError, ValueError):
    """Bad trellis input for :class:`WholeSequenceViterbi`."""


class WholeSequenceViterbi:
    """Forward Viterbi over every pushed frame, keeping back-pointers; :meth:`best_path` backtracks."""

    def __init__(self) -> None:
        self._back: list[np.ndarray | None] = []  # per frame: (N_t,) predecessor index, None at a segment start
        self._n: list[int] = []
        self._score: np.ndarray | None = None
        self._closed: list[tuple[int, int, np.ndarray]] = []  # finished segments: (first, last, final scores)
        self._segment_start = 0

    @property
    def n_frames(self) -> int:
        return len(self._n)

    def push(self, obs_ll, trans_ll=None) -> None:
        """Append a frame: obs_ll (N,) log p(O_t | π, x); trans_ll (N_prev, N) from the previous frame, or None to
        start a new segment (first frame or after a gap).  N = 0 is a gap: it closes the current segment."""
        obs = np.ascontiguousarray(obs_ll, dtype=np.float64).reshape(-1)
        if np.isnan(obs).any():
            raise OnlineViterbiError(f"frame {self.n_frames}: obs_ll holds NaN")
        t = self.n_frames
        if len(obs) == 0:
            self._close()
            self._n.append(0)
            self._back.append(None)
            self._segment_start = t + 1
            return
        if trans_ll is None or self._score is None:
            self._close()
            self._segment_start = t
            self._score = obs.copy()
            self._back.append(None)
            self._n.append(len(obs))
            return
        trans = np.ascontiguousarray(trans_ll, dtype=np.float64)
        if trans.shape != (len(self._score), len(obs)):
            raise OnlineViterbiError(
                f"frame {t}: trans_ll has shape {trans.shape}, expected (N_prev, N) = {(len(self._score), len(obs))}"
            )
        if np.isnan(trans).any():
            raise OnlineViterbiError(f"frame {t}: trans_ll holds NaN")
        score = np.empty(len(obs))
        back = np.empty(len(obs), dtype=np.int64)
        viterbi_step_kernel(self._score, trans, obs, score, back)
        if not np.isfinite(score).any():
            # Nothing links the frames: start a new segment here rather than lose the frame.
            self._close()
            self._segment_start = t
            score = obs.copy()
            back = None
        self._score = score
        self._back.append(back)
        self._n.append(len(obs))

    def _close(self) -> None:
        if self._score is not None:
            self._closed.append((self._segment_start, self.n_frames - 1, self._score))
        self._score = None

    def best_path(self) -> tuple[np.ndarray, float]:
        """(node index per pushed frame, -1 in gaps) of the best whole trajectory, and its total log score (the sum
        over segments)."""
        segments = list(self._closed)
        if self._score is not None:
            segments.append((self._segment_start, self.n_frames - 1, self._score))
        path = np.full(self.n_frames, -1, dtype=np.int64)
        total = 0.0
        for first, last, final in segments:
            j = int(np.argmax(final))
            total += float(final[j])
            for t in range(last, first - 1, -1):
                path[t] = j
                back = self._back[t]
                if t > first:
                    j = int(back[j])
        return path, total
