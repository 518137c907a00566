"""The pose error of §4: eq. 7 per frame against ground truth, per keypoint (Table 2) and summarised (Table 1).

The error of a frame is d_x of eq. 7, the mean Euclidean distance over the
keypoints B (torso centre, head centre, left shoulder, elbow, wrist, right
shoulder, elbow, wrist) between the estimate and the ground truth, in cm.
The keypoints are read from the tables (``poses.csv``, ``groundtruth.csv``,
metres, world frame), so the measure does not depend on a body model.

Which frames count:

* the subject is person 0 of the ground truth; the estimate's rows for
  person 0 (or for no person, the empty rows) are used;
* a frame is *evaluated* when it has ground truth and lies within the
  estimate's frame range (first to last frame listed in ``poses.csv``);
* an evaluated frame is *scored* when the estimate has a pose for it, and
  *missing* when its row is empty or absent: missing frames are left out of
  the mean and standard deviation but counted, and they count as not correct
  in :attr:`ErrorSummary.fraction_below_of_all`;
* estimate rows without ground truth, and ground-truth frames outside the
  estimate's range, are counted and listed, never scored.

Summaries pool the per-frame errors (of one or many sequences): mean, standard
deviation (population, ``ddof=0``), median and the fraction below the paper's
10 cm "correct" threshold (§4.1), per frame and per keypoint.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvpose.body.pose_distance import keypoint_distance_cm
from mvpose.errors import MvposeError
from mvpose.sequence.pose_table import KEYPOINT_NAMES, MISSING_INT, PoseTable

#: Table 2's column names for the keypoints B, in :data:`KEYPOINT_NAMES` order.
KEYPOINT_LABELS = (
    "Torso ctr.", "Head ctr.",
    "L. shoulder", "L. elbow", "L. wrist",
    "R. shoulder", "R. elbow", "R. wrist",
)  # fmt: skip
#: A pose closer than this to the ground truth (eq. 7, cm) is "correct" (§4.1).
CORRECT_CM = 10.0
#: The verification stages of §3.6.1–3.6.3 in cascade order (Fig. 10's curves).
VERIFICATION_STAGES = ("exemplar_verification", "rendering_verification", "optimisation")


def keypoint_errors_cm(estimate_keypoints, groundtruth_keypoints) -> np.ndarray:
    """Summands of eq. 7: Euclidean distance per keypoint, (..., 8, 3) metres -> (..., 8) cm (Table 2)."""
    a = np.asarray(estimate_keypoints, dtype=np.float64)
    b = np.asarray(groundtruth_keypoints, dtype=np.float64)
    if a.shape[-2:] != (len(KEYPOINT_NAMES), 3) or a.shape != b.shape:
        raise MvposeError(f"keypoints must both have shape (..., 8, 3); got {a.shape} and {b.shape}")
    return 100.0 * np.linalg.norm(a - b, axis=-1)


@dataclass(frozen=True, eq=False)
class FrameErrors:
    """Eq. 7 errors of one estimate against one sequence's ground truth, per evaluated frame.

    ``frame`` (N,) int, ascending: the frames with ground truth in the estimate's
    range; ``time`` (N,) s, from the ground truth; ``error_cm`` (N,) eq. 7 in cm,
    NaN where the estimate has no pose (missing); ``keypoint_error_cm`` (N, 8) cm
    in :data:`KEYPOINT_NAMES` order; ``source`` (N,) "detection", "prediction"
    or "" (missing, or not given); ``frames_without_groundtruth`` the estimate's
    frames (with a pose or not) that have no ground truth;
    ``frames_outside_estimate`` the ground-truth frames before the estimate's
    first or after its last frame.
    """

    frame: np.ndarray
    time: np.ndarray
    error_cm: np.ndarray
    keypoint_error_cm: np.ndarray
    source: np.ndarray
    frames_without_groundtruth: np.ndarray
    frames_outside_estimate: np.ndarray

    @property
    def scored(self) -> np.ndarray:
        """(N,) bool: the frame has an estimate and an error."""
        return np.isfinite(self.error_cm)

    @property
    def missing_frames(self) -> np.ndarray:
        """Evaluated frames without an estimate (empty or absent row in poses.csv)."""
        return self.frame[~self.scored]

    def __len__(self) -> int:
        return int(self.frame.shape[0])


def _complete_rows(table: PoseTable, rows: np.ndarray, what: str) -> np.ndarray:
    """(len(rows),) bool: keypoints all given; raise for rows with only some of them."""
    finite = np.isfinite(table.keypoints[rows]).reshape(len(rows), 3 * len(KEYPOINT_NAMES))
    partial = finite.any(axis=1) & ~finite.all(axis=1)
    if partial.any():
        bad = table.frame[rows][partial]
        raise MvposeError(
            f"{what}: frame(s) {format_frames(bad)} give only some of the keypoint columns "
            f"(<name>_x/_y/_z of {', '.join(KEYPOINT_NAMES)}); give all 24 values or leave the row empty"
        )
    return finite.all(axis=1)


def _groundtruth_keypoints(groundtruth: PoseTable, subject: int, what: str) -> dict[int, tuple[np.ndarray, float]]:
    rows = np.flatnonzero(groundtruth.person == subject)
    present = _complete_rows(groundtruth, rows, what)
    out: dict[int, tuple[np.ndarray, float]] = {}
    for i in rows[present]:
        f = int(groundtruth.frame[i])
        if f in out:
            raise MvposeError(f"{what}: frame {f} has several rows for person {subject}; keep one row per frame")
        out[f] = (groundtruth.keypoints[i], float(groundtruth.time[i]))
    return out


def _estimate_rows(estimate: PoseTable, subject: int, what: str) -> dict[int, int]:
    """frame -> row of the subject's pose (the best-ranked one where several are given)."""
    rows = np.flatnonzero((estimate.person == subject) | (estimate.person == MISSING_INT))
    present = _complete_rows(estimate, rows, what)
    rank = estimate.rank if estimate.rank is not None else np.full(len(estimate), MISSING_INT)
    best: dict[int, int] = {}
    for i in rows[present]:
        f = int(estimate.frame[i])
        j = best.get(f)
        if j is None:
            best[f] = int(i)
            continue
        # Several poses of the subject for one frame: the best-ranked one is the estimate (-1: unranked, last).
        ri, rj = (int(rank[k]) if rank[k] >= 0 else math.inf for k in (i, j))
        if ri == rj:
            raise MvposeError(
                f"{what}: frame {f} has several poses for person {subject} with the same rank; "
                "keep one row per frame (or rank them in the 'rank' column)"
            )
        if ri < rj:
            best[f] = int(i)
    return best


def frame_errors(
    estimate: PoseTable,
    groundtruth: PoseTable,
    *,
    subject: int = 0,
    estimate_name: str = "poses.csv",
    groundtruth_name: str = "groundtruth.csv",
) -> FrameErrors:
    """Per-frame eq. 7 error (cm) and its per-keypoint summands of ``estimate`` against ``groundtruth``.

    ``subject`` is the ground-truth person scored.  The names are used in error
    messages (pass the file paths).  Raises :class:`MvposeError` when no frame
    of the estimate has ground truth.
    """
    if len(estimate) == 0:
        raise MvposeError(f"{estimate_name} holds no rows; run `mvpose estimate` again or pick another results folder")
    gt = _groundtruth_keypoints(groundtruth, subject, groundtruth_name)
    if not gt:
        raise MvposeError(
            f"{groundtruth_name} holds no ground truth for person {subject} "
            "(rows with all keypoint columns); the subject is person 0"
        )
    est = _estimate_rows(estimate, subject, estimate_name)
    listed = np.unique(estimate.frame)
    first, last = int(listed[0]), int(listed[-1])
    gt_frames = np.array(sorted(gt), dtype=np.int64)
    if not np.isin(listed, gt_frames).any():
        raise MvposeError(
            f"the frames of {estimate_name} ({format_frames(listed)}) and of {groundtruth_name} "
            f"({format_frames(gt_frames)}) do not overlap; is this the right sequence for these results?"
        )
    inside = (gt_frames >= first) & (gt_frames <= last)
    frames = gt_frames[inside]
    n = len(frames)
    gt_kp = np.stack([gt[int(f)][0] for f in frames]).reshape(n, len(KEYPOINT_NAMES), 3)
    est_kp = np.full_like(gt_kp, np.nan)
    source = np.full(n, "", dtype=object)
    for j, f in enumerate(frames):
        i = est.get(int(f))
        if i is not None:
            est_kp[j] = estimate.keypoints[i]
            if estimate.source is not None:
                source[j] = str(estimate.source[i])
    return FrameErrors(
        frame=frames,
        time=np.array([gt[int(f)][1] for f in frames], dtype=np.float64),
        error_cm=keypoint_distance_cm(est_kp, gt_kp),
        keypoint_error_cm=keypoint_errors_cm(est_kp, gt_kp),
        source=source.astype(str),
        frames_without_groundtruth=listed[~np.isin(listed, gt_frames)],
        frames_outside_estimate=gt_frames[~inside],
    )


@dataclass(frozen=True)
class ErrorSummary:
    """Table 1 / Table 2 numbers over the frames of one or more :class:`FrameErrors`.

    ``mean_cm``, ``std_cm`` (population, ddof=0), ``median_cm``, ``max_cm``:
    of the per-frame eq. 7 errors of the scored frames (NaN when none is
    scored).  ``fraction_below``: scored frames with error < ``correct_cm``
    over scored frames; ``fraction_below_of_all``: the same over all
    evaluated frames (a missing frame is not correct).  ``keypoint_mean_cm``
    and ``keypoint_std_cm``: per keypoint of B (Table 2), over scored frames.
    ``n_by_source``: scored frames per ``source`` value.
    """

    n_sequences: int
    n_frames: int
    n_scored: int
    n_missing: int
    n_without_groundtruth: int
    n_outside_estimate: int
    mean_cm: float
    std_cm: float
    median_cm: float
    max_cm: float
    correct_cm: float
    fraction_below: float
    fraction_below_of_all: float
    keypoint_mean_cm: tuple[float, ...]
    keypoint_std_cm: tuple[float, ...]
    n_by_source: Mapping[str, int]

    def to_dict(self) -> dict:
        """JSON-ready dict (NaN -> None; per-keypoint values keyed by keypoint name)."""

        def num(x: float) -> float | None:
            return None if not math.isfinite(x) else float(x)

        return {
            "n_sequences": self.n_sequences,
            "n_frames": self.n_frames,
            "n_scored": self.n_scored,
            "n_missing": self.n_missing,
            "n_without_groundtruth": self.n_without_groundtruth,
            "n_outside_estimate": self.n_outside_estimate,
            "mean_cm": num(self.mean_cm),
            "std_cm": num(self.std_cm),
            "median_cm": num(self.median_cm),
            "max_cm": num(self.max_cm),
            "correct_cm": self.correct_cm,
            "fraction_below": num(self.fraction_below),
            "fraction_below_of_all": num(self.fraction_below_of_all),
            "keypoint_mean_cm": {k: num(v) for k, v in zip(KEYPOINT_NAMES, self.keypoint_mean_cm, strict=True)},
            "keypoint_std_cm": {k: num(v) for k, v in zip(KEYPOINT_NAMES, self.keypoint_std_cm, strict=True)},
            "n_by_source": dict(self.n_by_source),
        }


def summarise_errors(errors: FrameErrors | Iterable[FrameErrors], correct_cm: float = CORRECT_CM) -> ErrorSummary:
    """Pool the per-frame errors of one or many sequences into Table 1's and Table 2's numbers."""
    parts = [errors] if isinstance(errors, FrameErrors) else list(errors)
    if not parts:
        raise MvposeError("summarise_errors needs at least one FrameErrors")
    e = np.concatenate([p.error_cm for p in parts])
    kp = np.concatenate([p.keypoint_error_cm for p in parts]).reshape(-1, len(KEYPOINT_NAMES))
    source = np.concatenate([p.source for p in parts])
    scored = np.isfinite(e)
    es, ks = e[scored], kp[scored]
    have = es.size > 0
    below = int(np.count_nonzero(es < correct_cm))
    sources, counts = np.unique(source[scored], return_counts=True)
    nan8 = (math.nan,) * len(KEYPOINT_NAMES)
    return ErrorSummary(
        n_sequences=len(parts),
        n_frames=int(e.size),
        n_scored=int(es.size),
        n_missing=int(e.size - es.size),
        n_without_groundtruth=sum(len(p.frames_without_groundtruth) for p in parts),
        n_outside_estimate=sum(len(p.frames_outside_estimate) for p in parts),
        mean_cm=float(es.mean()) if have else math.nan,
        std_cm=float(es.std()) if have else math.nan,
        median_cm=float(np.median(es)) if have else math.nan,
        max_cm=float(es.max()) if have else math.nan,
        correct_cm=float(correct_cm),
        fraction_below=below / es.size if have else math.nan,
        fraction_below_of_all=below / e.size if e.size else math.nan,
        keypoint_mean_cm=tuple(float(v) for v in ks.mean(axis=0)) if have else nan8,
        keypoint_std_cm=tuple(float(v) for v in ks.std(axis=0)) if have else nan8,
        n_by_source={str(s) or "unspecified": int(c) for s, c in zip(sources, counts, strict=True)},
    )


def format_frames(frames) -> str:
    """Frame numbers as compact ranges: [0, 1, 2, 5, 7, 8] -> '0–2, 5, 7–8' ('none' when empty)."""
    f = np.unique(np.asarray(frames, dtype=np.int64))
    if f.size == 0:
        return "none"
    breaks = np.flatnonzero(np.diff(f) != 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [f.size - 1]])
    return ", ".join(str(f[a]) if a == b else f"{f[a]}–{f[b]}" for a, b in zip(starts, ends, strict=True))


def _open_hypotheses(path: Path):
    import h5py

    try:
        return h5py.File(path, "r")
    except FileNotFoundError:
        raise MvposeError(f"{path} does not exist") from None
    except OSError as exc:
        raise MvposeError(f"{path} is not a readable HDF5 file ({exc}); re-run `mvpose estimate`") from None


def hypothesis_errors_cm(
    hypotheses_path: str | Path, groundtruth: PoseTable, *, subject: int = 0, model=None
) -> dict[int, np.ndarray]:
    """Eq. 7 error (cm) of every final hypothesis per frame (``frames/<frame>/pose,root`` of hypotheses.h5).

    The background of Fig. 13: the distribution of the pose error over the
    poses a frame's cascade produced, in rank order.  The keypoints of each
    hypothesis (π, x) come from forward kinematics of ``model`` (default: the
    generic body model the estimate uses, §3.2).  Frames without ground truth
    or hypotheses are left out; other groups in the file are ignored.
    """
    from mvpose.body.body_model import load_body_model
    from mvpose.body.kinematics import keypoints

    path = Path(hypotheses_path)
    gt = _groundtruth_keypoints(groundtruth, subject, "ground truth")
    model = model or load_body_model()
    out: dict[int, np.ndarray] = {}
    with _open_hypotheses(path) as h5:
        frames = h5.get("frames")
        if frames is None:
            return out
        for name, g in frames.items():
            try:
                f = int(name)
            except ValueError:
                continue
            if f not in gt or "pose" not in g or "root" not in g:
                continue
            pose = np.asarray(g["pose"][()], np.float64).reshape(-1, 13)
            root = np.asarray(g["root"][()], np.float64).reshape(-1, 3)
            if len(pose) == 0:
                continue
            out[f] = keypoint_distance_cm(keypoints(model, pose, root), gt[f][0][None])
    return dict(sorted(out.items()))


def best_of_top_k(
    hypotheses_path: str | Path, groundtruth_path: str | Path, ks: Iterable[int] = range(1, 101), *, model=None
) -> tuple[dict[str, dict[int, float]], dict[str, int]]:
    """Fig. 10's measure for one results folder, and the number of frames behind each stage's curve.

    Returns ``(curves, n_frames)``: ``curves[stage][K]`` is the mean over frames
    of the smallest eq. 7 error (cm) among the K best-ranked hypotheses after
    that verification stage (§3.6.1–3.6.3), from
    :func:`mvpose.estimate.run_estimate.best_of_top_k_errors`; ``n_frames[stage]``
    counts the frames with ground truth and hypotheses at that stage (the
    weights of :func:`pool_best_of_top_k`).  Stages are in cascade order.
    """
    from mvpose.estimate.run_estimate import best_of_top_k_errors
    from mvpose.sequence.pose_table import read_pose_table

    path = Path(hypotheses_path)
    ks = tuple(int(k) for k in ks)
    gt = read_pose_table(groundtruth_path)
    gt_frames = {int(f) for f in gt.frame[gt.person == 0]}
    counts: dict[str, int] = {}
    # Opened here first for a clear message on a missing or corrupt file.
    with _open_hypotheses(path) as h5:
        for name, g in h5.get("frames", {}).items():
            if not name.isdigit() or int(name) not in gt_frames:
                continue
            for key in g:
                if key.startswith("stage_") and "pose" in g[key] and len(g[key]["pose"]) > 0:
                    stage = key[len("stage_") :]
                    counts[stage] = counts.get(stage, 0) + 1
    curves = best_of_top_k_errors(path, groundtruth_path, ks=ks, model=model)
    order = [s for s in VERIFICATION_STAGES if s in curves] + sorted(s for s in curves if s not in VERIFICATION_STAGES)
    return {s: curves[s] for s in order}, {s: counts.get(s, 0) for s in order}


def pool_best_of_top_k(
    parts: Iterable[tuple[Mapping[str, Mapping[int, float]], Mapping[str, int]]],
) -> tuple[dict[str, dict[int, float]], dict[str, int]]:
    """Combine :func:`best_of_top_k` results of several sequences: frame-weighted means per stage and K."""
    sums: dict[str, dict[int, float]] = {}
    weights: dict[str, dict[int, int]] = {}
    frames: dict[str, int] = {}
    for curves, counts in parts:
        for stage, per_k in curves.items():
            n = int(counts.get(stage, 0))
            if n == 0:
                continue
            frames[stage] = frames.get(stage, 0) + n
            for k, v in per_k.items():
                sums.setdefault(stage, {}).setdefault(k, 0.0)
                weights.setdefault(stage, {}).setdefault(k, 0)
                sums[stage][k] += n * float(v)
                weights[stage][k] += n
    order = [s for s in VERIFICATION_STAGES if s in sums] + sorted(s for s in sums if s not in VERIFICATION_STAGES)
    pooled = {s: {k: sums[s][k] / weights[s][k] for k in sorted(sums[s])} for s in order}
    return pooled, {s: frames[s] for s in order}
