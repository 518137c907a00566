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

Which keypoints are scored (``joints``, :data:`JOINT_SETS`): ``"all"`` is
eq. 7 over the 8 keypoints; ``"arms"`` scores only the six arm joints (left and
right shoulder, elbow, wrist), for ground truth whose torso and head centres
are defined otherwise (e.g. from a motion-capture skeleton).  With ``"arms"`` a
row needs only the arm joints; with ``"all"`` it needs all 8.

The *facing* is always measured, on the arm joints: a scored frame faces the
right way when the mean distance of the six arm joints as labelled is smaller
than with the estimate's left and right exchanged (a front/back flip of the
body shows as such a swap); a tie counts as not facing the right way.

Summaries pool the per-frame errors (of one or many sequences): mean, standard
deviation (population, ``ddof=0``), median and the fraction below the paper's
10 cm "correct" threshold (§4.1), per frame and per keypoint, and the share of
frames facing the right way.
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
#: The keypoint sets ``mvpose eval --joints`` scores: name -> indices into :data:`KEYPOINT_NAMES`.
JOINT_SETS = {"all": tuple(range(len(KEYPOINT_NAMES))), "arms": (2, 3, 4, 5, 6, 7)}
#: How reports name each joint set.
JOINT_SET_TEXT = {
    "all": "all 8 keypoints (eq. 7)",
    "arms": "the 6 arm joints (shoulders, elbows, wrists)",
}
#: The arm joints (left shoulder, elbow, wrist, right shoulder, elbow, wrist) ...
ARM_JOINTS = JOINT_SETS["arms"]
#: ... and, position by position, the joint of the other side (left and right exchanged).
SWAPPED_ARM_JOINTS = (5, 6, 7, 2, 3, 4)
#: A pose closer than this to the ground truth (eq. 7, cm) is "correct" (§4.1).
CORRECT_CM = 10.0
#: The verification stages of §3.6.1–3.6.3 in cascade order (Fig. 10's curves).
VERIFICATION_STAGES = ("exemplar_verification", "rendering_verification", "optimisation")


def joint_indices(joints: str) -> tuple[int, ...]:
    """Indices into :data:`KEYPOINT_NAMES` of the joint set ``joints`` ("all" or "arms")."""
    try:
        return JOINT_SETS[joints]
    except KeyError:
        raise MvposeError(f"unknown joint set {joints!r}: use {' or '.join(map(repr, JOINT_SETS))}") from None


def arm_errors_cm(estimate_keypoints, groundtruth_keypoints) -> tuple[np.ndarray, np.ndarray]:
    """Mean distance (cm) of the six arm joints as labelled and with the estimate's left and right exchanged.

    (..., 8, 3) metres -> two (...) arrays in cm; NaN where a keypoint is missing.
    A frame faces the right way when the first is smaller than the second.
    """
    a = np.asarray(estimate_keypoints, dtype=np.float64)
    b = np.asarray(groundtruth_keypoints, dtype=np.float64)
    truth = b[..., ARM_JOINTS, :]
    as_labelled = 100.0 * np.linalg.norm(a[..., ARM_JOINTS, :] - truth, axis=-1).mean(axis=-1)
    swapped = 100.0 * np.linalg.norm(a[..., SWAPPED_ARM_JOINTS, :] - truth, axis=-1).mean(axis=-1)
    return as_labelled, swapped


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
    first or after its last frame.  ``joints``: the joint set ``error_cm``
    averages (:data:`JOINT_SETS`; eq. 7 is "all"); ``arm_error_cm`` and
    ``arm_swapped_error_cm`` (N,) cm: mean distance of the six arm joints as
    labelled and with left and right exchanged (:func:`arm_errors_cm`), NaN
    where missing.
    """

    frame: np.ndarray
    time: np.ndarray
    error_cm: np.ndarray
    keypoint_error_cm: np.ndarray
    source: np.ndarray
    frames_without_groundtruth: np.ndarray
    frames_outside_estimate: np.ndarray
    arm_error_cm: np.ndarray
    arm_swapped_error_cm: np.ndarray
    joints: str = "all"

    @property
    def facing_right(self) -> np.ndarray:
        """(N,) bool: scored, and the labels as given fit the truth better than left and right exchanged."""
        return self.scored & (self.arm_error_cm < self.arm_swapped_error_cm)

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


def _complete_rows(table: PoseTable, rows: np.ndarray, what: str, joints: str = "all") -> np.ndarray:
    """(len(rows),) bool: the keypoints of ``joints`` all given; raise for rows with only some of them."""
    idx = joint_indices(joints)
    finite = np.isfinite(table.keypoints[rows][:, idx]).reshape(len(rows), 3 * len(idx))
    partial = finite.any(axis=1) & ~finite.all(axis=1)
    if partial.any():
        bad = table.frame[rows][partial]
        names = [KEYPOINT_NAMES[i] for i in idx]
        raise MvposeError(
            f"{what}: frame(s) {format_frames(bad)} give only some of the keypoint columns "
            f"(<name>_x/_y/_z of {', '.join(names)}); give all {3 * len(idx)} values or leave the row empty"
        )
    return finite.all(axis=1)


def _groundtruth_keypoints(
    groundtruth: PoseTable, subject: int, what: str, joints: str = "all"
) -> dict[int, tuple[np.ndarray, float]]:
    rows = np.flatnonzero(groundtruth.person == subject)
    present = _complete_rows(groundtruth, rows, what, joints)
    out: dict[int, tuple[np.ndarray, float]] = {}
    for i in rows[present]:
        f = int(groundtruth.frame[i])
        if f in out:
            raise MvposeError(f"{what}: frame {f} has several rows for person {subject}; keep one row per frame")
        out[f] = (groundtruth.keypoints[i], float(groundtruth.time[i]))
    return out


def _estimate_rows(estimate: PoseTable, subject: int, what: str, joints: str = "all") -> dict[int, int]:
    """frame -> row of the subject's pose (the best-ranked one where several are given)."""
    rows = np.flatnonzero((estimate.person == subject) | (estimate.person == MISSING_INT))
    present = _complete_rows(estimate, rows, what, joints)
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
    joints: str = "all",
) -> FrameErrors:
    """Per-frame eq. 7 error (cm) and its per-keypoint summands of ``estimate`` against ``groundtruth``.

    ``subject`` is the ground-truth person scored.  ``joints`` ("all" or
    "arms", :data:`JOINT_SETS`): the keypoints the frame error averages and
    that a row must give.  The names are used in error messages (pass the
    file paths).  Raises :class:`MvposeError` when no frame of the estimate
    has ground truth.
    """
    idx = joint_indices(joints)
    if len(estimate) == 0:
        raise MvposeError(f"{estimate_name} holds no rows; run `mvpose estimate` again or pick another results folder")
    gt = _groundtruth_keypoints(groundtruth, subject, groundtruth_name, joints)
    if not gt:
        raise MvposeError(
            f"{groundtruth_name} holds no ground truth for person {subject} "
            f"(rows with the keypoint columns of {JOINT_SET_TEXT[joints]}); the subject is person 0"
        )
    est = _estimate_rows(estimate, subject, estimate_name, joints)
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
    per_keypoint = keypoint_errors_cm(est_kp, gt_kp)
    arm, arm_swapped = arm_errors_cm(est_kp, gt_kp)
    return FrameErrors(
        frame=frames,
        time=np.array([gt[int(f)][1] for f in frames], dtype=np.float64),
        error_cm=keypoint_distance_cm(est_kp, gt_kp) if joints == "all" else per_keypoint[:, idx].mean(axis=1),
        keypoint_error_cm=per_keypoint,
        source=source.astype(str),
        frames_without_groundtruth=listed[~np.isin(listed, gt_frames)],
        frames_outside_estimate=gt_frames[~inside],
        arm_error_cm=arm,
        arm_swapped_error_cm=arm_swapped,
        joints=joints,
    )


@dataclass(frozen=True)
class ErrorSummary:
    """Table 1 / Table 2 numbers over the frames of one or more :class:`FrameErrors`.

    ``joints``: the joint set scored (:data:`JOINT_SETS`); ``mean_cm``,
    ``std_cm`` (population, ddof=0), ``median_cm``, ``max_cm``: of the
    per-frame errors over those joints (eq. 7 for "all") of the scored frames
    (NaN when none is scored).  ``fraction_below``: scored frames with error <
    ``correct_cm`` over scored frames; ``fraction_below_of_all``: the same over
    all evaluated frames (a missing frame is not correct).
    ``keypoint_mean_cm`` and ``keypoint_std_cm``: per scored keypoint (names
    in ``keypoint_names``, Table 2), over scored frames.  ``n_by_source``:
    scored frames per ``source`` value.  The facing, whatever ``joints``:
    ``n_facing_right`` scored frames whose left/right labels fit the truth
    better than exchanged, ``facing_right_fraction`` their share of the scored
    frames; ``arm_mean_cm`` and ``arm_swapped_mean_cm`` the mean over scored
    frames of the six arm joints' mean distance as labelled and with left and
    right exchanged (cm).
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
    joints: str
    keypoint_names: tuple[str, ...]
    n_facing_right: int
    facing_right_fraction: float
    arm_mean_cm: float
    arm_swapped_mean_cm: float

    @property
    def facing_text(self) -> str:
        """'facing right N of M' as ``N/M``."""
        return f"{self.n_facing_right}/{self.n_scored}"

    def to_dict(self) -> dict:
        """JSON-ready dict (NaN -> None; per-keypoint values keyed by keypoint name)."""

        def num(x: float) -> float | None:
            return None if not math.isfinite(x) else float(x)

        names = self.keypoint_names
        return {
            "joints": self.joints,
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
            "keypoint_mean_cm": {k: num(v) for k, v in zip(names, self.keypoint_mean_cm, strict=True)},
            "keypoint_std_cm": {k: num(v) for k, v in zip(names, self.keypoint_std_cm, strict=True)},
            "n_by_source": dict(self.n_by_source),
            "n_facing_right": self.n_facing_right,
            "facing_right_fraction": num(self.facing_right_fraction),
            "arm_mean_cm": num(self.arm_mean_cm),
            "arm_swapped_mean_cm": num(self.arm_swapped_mean_cm),
        }


def summarise_errors(errors: FrameErrors | Iterable[FrameErrors], correct_cm: float = CORRECT_CM) -> ErrorSummary:
    """Pool the per-frame errors of one or many sequences into Table 1's and Table 2's numbers and the facing.

    All parts must score the same joint set.
    """
    parts = [errors] if isinstance(errors, FrameErrors) else list(errors)
    if not parts:
        raise MvposeError("summarise_errors needs at least one FrameErrors")
    joints = {p.joints for p in parts}
    if len(joints) > 1:
        raise MvposeError(f"cannot pool errors over different joint sets ({', '.join(sorted(joints))})")
    (joints,) = joints
    idx = joint_indices(joints)
    e = np.concatenate([p.error_cm for p in parts])
    kp = np.concatenate([p.keypoint_error_cm for p in parts]).reshape(-1, len(KEYPOINT_NAMES))[:, idx]
    source = np.concatenate([p.source for p in parts])
    arm = np.concatenate([p.arm_error_cm for p in parts])
    arm_swapped = np.concatenate([p.arm_swapped_error_cm for p in parts])
    right = int(sum(np.count_nonzero(p.facing_right) for p in parts))
    scored = np.isfinite(e)
    es, ks = e[scored], kp[scored]
    have = es.size > 0
    below = int(np.count_nonzero(es < correct_cm))
    sources, counts = np.unique(source[scored], return_counts=True)
    nans = (math.nan,) * len(idx)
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
        keypoint_mean_cm=tuple(float(v) for v in ks.mean(axis=0)) if have else nans,
        keypoint_std_cm=tuple(float(v) for v in ks.std(axis=0)) if have else nans,
        n_by_source={str(s) or "unspecified": int(c) for s, c in zip(sources, counts, strict=True)},
        joints=joints,
        keypoint_names=tuple(KEYPOINT_NAMES[i] for i in idx),
        n_facing_right=right,
        facing_right_fraction=right / es.size if have else math.nan,
        arm_mean_cm=float(arm[scored].mean()) if have else math.nan,
        arm_swapped_mean_cm=float(arm_swapped[scored].mean()) if have else math.nan,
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


def _joint_error_cm(kp, gt_kp, idx: tuple[int, ...]) -> np.ndarray:
    """(H, 8, 3) hypotheses' keypoints against (8, 3) truth -> (H,) mean distance over ``idx`` in cm."""
    return 100.0 * np.linalg.norm(kp[:, idx] - gt_kp[None, idx], axis=-1).mean(axis=-1)


def hypothesis_errors_cm(
    hypotheses_path: str | Path, groundtruth: PoseTable, *, subject: int = 0, model=None, joints: str = "all"
) -> dict[int, np.ndarray]:
    """Error (cm) of every final hypothesis per frame (``frames/<frame>/pose,root`` of hypotheses.h5).

    The background of Fig. 13: the distribution of the pose error over the
    poses a frame's cascade produced, in rank order; the mean distance over
    the keypoints of ``joints`` (:data:`JOINT_SETS`; eq. 7 for "all").  The
    keypoints of each hypothesis (π, x) come from forward kinematics of
    ``model`` (default: the generic body model the estimate uses, §3.2).
    Frames without ground truth or hypotheses are left out; other groups in
    the file are ignored.
    """
    from mvpose.body.body_model import load_body_model
    from mvpose.body.kinematics import keypoints

    idx = joint_indices(joints)
    path = Path(hypotheses_path)
    gt = _groundtruth_keypoints(groundtruth, subject, "ground truth", joints)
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
            out[f] = _joint_error_cm(keypoints(model, pose, root), gt[f][0], idx)
    return dict(sorted(out.items()))


def best_of_top_k(
    hypotheses_path: str | Path,
    groundtruth_path: str | Path,
    ks: Iterable[int] = range(1, 101),
    *,
    model=None,
    joints: str = "all",
) -> tuple[dict[str, dict[int, float]], dict[str, int]]:
    """Fig. 10's measure for one results folder, and the number of frames behind each stage's curve.

    Returns ``(curves, n_frames)``: ``curves[stage][K]`` is the mean over frames
    of the smallest error (cm) among the K best-ranked hypotheses after that
    verification stage (§3.6.1–3.6.3; ``stage_<name>`` groups of
    hypotheses.h5), the error being the mean distance over the keypoints of
    ``joints`` (eq. 7 for "all"); ``n_frames[stage]`` counts the frames with
    ground truth and hypotheses at that stage (the weights of
    :func:`pool_best_of_top_k`).  Stages are in cascade order.
    """
    from mvpose.body.body_model import load_body_model
    from mvpose.body.kinematics import keypoints
    from mvpose.sequence.pose_table import read_pose_table

    idx = joint_indices(joints)
    path = Path(hypotheses_path)
    ks = tuple(int(k) for k in ks)
    gt = _groundtruth_keypoints(read_pose_table(groundtruth_path), 0, str(groundtruth_path), joints)
    model = model or load_body_model()
    best: dict[str, list[np.ndarray]] = {}  # stage -> per frame, the best error among the top K for each K
    with _open_hypotheses(path) as h5:
        for name, g in h5.get("frames", {}).items():
            if not name.isdigit() or int(name) not in gt:
                continue
            truth = gt[int(name)][0]
            for key in g:
                if not key.startswith("stage_") or "pose" not in g[key] or len(g[key]["pose"]) == 0:
                    continue
                pose = np.asarray(g[key]["pose"][()], np.float64).reshape(-1, 13)
                root = np.asarray(g[key]["root"][()], np.float64).reshape(-1, 3)
                running = np.minimum.accumulate(_joint_error_cm(keypoints(model, pose, root), truth, idx))
                best.setdefault(key[len("stage_") :], []).append(running[np.minimum(ks, len(running)) - 1])
    order = [s for s in VERIFICATION_STAGES if s in best] + sorted(s for s in best if s not in VERIFICATION_STAGES)
    curves = {s: dict(zip(ks, (float(v) for v in np.mean(best[s], axis=0)), strict=True)) for s in order}
    return curves, {s: len(best[s]) for s in order}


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
