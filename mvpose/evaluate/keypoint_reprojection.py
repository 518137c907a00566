"""Check an estimate against per-camera 2D keypoint detections (``mvpose eval --keypoints2d``).

Where there is no 3D ground truth (real footage), a learned 2D detector's
keypoints are a second opinion.  For every camera and frame the estimate's
shoulders, elbows and wrists (``poses.csv``, world metres) are projected
through the camera (:meth:`mvpose.cameras.pinhole.PinholeCamera.project`,
lens distortion included, at the decoded frame size) and compared with the
subject's detection (:mod:`mvpose.keypoints2d.openpose_json`; in each camera
the person nearest to the projected estimate).  Detected joints below
``min_confidence`` are ignored.

Measures per camera and frame:

* the reprojection distance (px) of each arm joint, and their mean;
* the subject's image height ``h``: the projected length of a vertical segment
  of ``subject_height_m`` (default 1.75 m) centred at the estimate's torso
  centre (along the sequence's up axis).  It depends only on where the
  estimate puts the subject, not on which joints the detector saw, so it is
  the same yardstick in every frame; the mean distance is also given as a
  fraction of ``h``;
* PCK: the share of scored joints closer than 5 % and 10 % of ``h`` (about 9
  and 17 cm at the subject for 1.75 m);
* left/right agreement: per joint pair (shoulders, elbows, wrists) whose two
  sides are detected, the cost of pairing the estimate's left with the
  detected left (and right with right), |eL - dL| + |eR - dR|, against the
  swapped pairing |eL - dR| + |eR - dL|; averaged over the pairs, the camera
  *agrees* when the straight pairing costs less.  Its weight is the mean
  confidence of the detected joints used.  Per frame the cameras vote with
  their weights: the frame agrees when the weighted vote is positive.

A swapped estimate (facing the wrong way, arms exchanged) reads as
disagreement in the cameras that see both arms apart; the detector's own
left/right confusions read as disagreement too, so this is agreement with the
detector, not correctness.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import MvposeError
from mvpose.keypoints2d.skeletons import ARM_JOINTS, JOINTS
from mvpose.sequence.pose_table import KEYPOINT_NAMES, MISSING_INT, PoseTable

#: Detected joints below this confidence are not compared.
DEFAULT_MIN_CONFIDENCE = 0.5
#: Height (m) whose projection at the estimate's torso centre is the subject's image height.
DEFAULT_SUBJECT_HEIGHT_M = 1.75
#: PCK thresholds as fractions of the subject's image height.
PCK_FRACTIONS = (0.05, 0.10)
_ARMS_B = [KEYPOINT_NAMES.index(j) for j in ARM_JOINTS]  # rows of the keypoints B
_ARMS_J = [JOINTS.index(j) for j in ARM_JOINTS]  # rows of the detected joints
_TORSO_B = KEYPOINT_NAMES.index("torso_center")
_UP = {"X": 0, "Y": 1, "Z": 2}


def up_vector(up_axis: str) -> np.ndarray:
    """Unit world vector of an up axis written like ``"+Z"``."""
    text = str(up_axis).strip().upper()
    axis = text[-1:]
    if axis not in _UP or text[:-1] not in ("", "+", "-"):
        raise MvposeError(f"up axis must be one of +X -X +Y -Y +Z -Z, got {up_axis!r}")
    v = np.zeros(3)
    v[_UP[axis]] = -1.0 if text.startswith("-") else 1.0
    return v


@dataclass(frozen=True, eq=False)
class KeypointReprojection:
    """The comparison, per camera c and frame f (module docstring).

    ``camera_names`` (C,); ``frames`` (F,); ``estimate_px`` (C, F, 6, 2) the projected arm joints of the
    estimate in :data:`~mvpose.keypoints2d.skeletons.ARM_JOINTS` order (NaN where unknown or behind the
    camera); ``detected`` (C, F, 6, 3) the subject's detected arm joints (x, y px, confidence; NaN, 0 where
    missing); ``distance_px`` (C, F, 6) NaN where not scored; ``height_px`` (C, F); ``lr_same_px`` and
    ``lr_swapped_px`` (C, F) the mean pairing costs (NaN without a detected pair); ``lr_weight`` (C, F);
    ``min_confidence``.
    """

    camera_names: tuple[str, ...]
    frames: np.ndarray
    estimate_px: np.ndarray
    detected: np.ndarray
    distance_px: np.ndarray
    height_px: np.ndarray
    lr_same_px: np.ndarray
    lr_swapped_px: np.ndarray
    lr_weight: np.ndarray
    min_confidence: float

    @property
    def scored(self) -> np.ndarray:
        """(C, F, 6) bool: the joint was compared."""
        return np.isfinite(self.distance_px)

    @property
    def mean_px(self) -> np.ndarray:
        """(C, F) mean reprojection distance over the scored joints (px), NaN where none."""
        n = self.scored.sum(axis=-1)
        return np.where(n > 0, np.nansum(self.distance_px, axis=-1) / np.maximum(n, 1), np.nan)

    @property
    def mean_fraction(self) -> np.ndarray:
        """(C, F) :attr:`mean_px` as a fraction of the subject's image height."""
        return self.mean_px / self.height_px

    def pck(self, fraction: float) -> np.ndarray:
        """(C, F) share of the scored joints closer than ``fraction`` times the subject's image height."""
        n = self.scored.sum(axis=-1)
        hit = (self.distance_px < fraction * self.height_px[..., None]) & self.scored
        return np.where(n > 0, hit.sum(axis=-1) / np.maximum(n, 1), np.nan)

    @property
    def lr_agrees(self) -> np.ndarray:
        """(C, F) 1.0 where the estimate's left/right fit the detection's, 0.0 where swapped fits better,
        NaN where no joint pair was detected (or both pairings cost the same)."""
        same, swapped = self.lr_same_px, self.lr_swapped_px
        decided = np.isfinite(same) & np.isfinite(swapped) & (same != swapped)
        return np.where(decided, (same < swapped).astype(np.float64), np.nan)

    @property
    def frame_vote(self) -> np.ndarray:
        """(F,) confidence-weighted vote of the cameras in [-1, 1] (+1: all agree), NaN where none decides."""
        agrees = self.lr_agrees
        decided = np.isfinite(agrees)
        w = np.where(decided, self.lr_weight, 0.0)
        signed = np.where(decided, 2.0 * np.nan_to_num(agrees) - 1.0, 0.0)
        total = w.sum(axis=0)
        vote = np.where(total > 0, (w * signed).sum(axis=0) / np.where(total > 0, total, 1.0), np.nan)
        return np.where(vote == 0.0, np.nan, vote)


def project_arms(camera: PinholeCamera, keypoints: np.ndarray) -> np.ndarray:
    """(F, 8, 3) keypoints B (world m) -> (F, 6, 2) pixels of the arm joints; NaN where unknown or behind."""
    arms = np.asarray(keypoints, dtype=np.float64)[:, _ARMS_B]
    out = np.full((*arms.shape[:-1], 2), np.nan)
    known = np.isfinite(arms).all(axis=-1)
    if known.any():
        front = np.zeros_like(known)
        front[known] = camera.depth(arms[known]) > 0.0
        if front.any():
            out[front] = camera.project(arms[front])
    return out


def subject_height_px(camera: PinholeCamera, centre: np.ndarray, height_m: float, up: np.ndarray) -> np.ndarray:
    """(F,) projected length (px) of a segment of ``height_m`` along ``up`` centred at ``centre`` (F, 3)."""
    c = np.asarray(centre, dtype=np.float64)
    out = np.full(c.shape[0], np.nan)
    half = 0.5 * float(height_m) * np.asarray(up, dtype=np.float64)
    known = np.isfinite(c).all(axis=1)
    if known.any():
        top, bottom = c[known] + half, c[known] - half
        front = (camera.depth(top) > 0.0) & (camera.depth(bottom) > 0.0)
        length = np.linalg.norm(camera.project(top) - camera.project(bottom), axis=1)
        out[np.flatnonzero(known)] = np.where(front, length, np.nan)
    return out


def compare_arms(
    cameras: Sequence[PinholeCamera],
    frames: np.ndarray,
    estimate_keypoints: np.ndarray,
    detected_joints: np.ndarray,
    *,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    subject_height_m: float = DEFAULT_SUBJECT_HEIGHT_M,
    up_axis: str = "+Z",
) -> KeypointReprojection:
    """Compare the estimate with the detections (module docstring).

    ``estimate_keypoints`` (F, 8, 3) keypoints B in world metres (NaN where no estimate);
    ``detected_joints`` (C, F, J, 3): per camera the subject's joints in
    :data:`~mvpose.keypoints2d.skeletons.JOINTS` order (x, y px of the decoded frame, confidence;
    NaN where missing).
    """
    if not 0.0 <= min_confidence <= 1.0:
        raise MvposeError(f"min_confidence must lie in [0, 1], got {min_confidence}")
    if not (subject_height_m > 0 and math.isfinite(subject_height_m)):
        raise MvposeError(f"subject height must be a positive number of metres, got {subject_height_m}")
    cams = list(cameras)
    est = np.asarray(estimate_keypoints, dtype=np.float64)
    det = np.asarray(detected_joints, dtype=np.float64)
    n_f = len(frames)
    if est.shape != (n_f, len(KEYPOINT_NAMES), 3) or det.shape != (len(cams), n_f, len(JOINTS), 3):
        raise MvposeError(
            f"compare_arms: estimate_keypoints must be ({n_f}, 8, 3) and detected_joints "
            f"({len(cams)}, {n_f}, {len(JOINTS)}, 3); got {est.shape} and {det.shape}"
        )
    up = up_vector(up_axis)
    arms = det[:, :, _ARMS_J]  # (C, F, 6, 3)
    projected = np.stack([project_arms(c, est) for c in cams]) if cams else np.zeros((0, n_f, 6, 2))
    height = np.stack([subject_height_px(c, est[:, _TORSO_B], subject_height_m, up) for c in cams])
    seen = (arms[..., 2] >= min_confidence) & np.isfinite(arms[..., :2]).all(axis=-1)
    known = np.isfinite(projected).all(axis=-1)
    distance = np.where(seen & known, np.linalg.norm(projected - arms[..., :2], axis=-1), np.nan)
    # Left/right: pair k of (shoulder, elbow, wrist) counts where both sides are seen and projected.
    left, right = slice(0, 3), slice(3, 6)
    pair_ok = seen[..., left] & seen[..., right] & known[..., left] & known[..., right]
    e_l, e_r = projected[..., left, :], projected[..., right, :]
    d_l, d_r = arms[..., left, :2], arms[..., right, :2]
    same = np.linalg.norm(e_l - d_l, axis=-1) + np.linalg.norm(e_r - d_r, axis=-1)
    swapped = np.linalg.norm(e_l - d_r, axis=-1) + np.linalg.norm(e_r - d_l, axis=-1)
    n_pairs = pair_ok.sum(axis=-1)

    def mean_over_pairs(v):
        return np.where(n_pairs > 0, np.where(pair_ok, v, 0.0).sum(axis=-1) / np.maximum(n_pairs, 1), np.nan)

    conf = 0.5 * (arms[..., left, 2] + arms[..., right, 2])
    return KeypointReprojection(
        camera_names=tuple(c.name for c in cams),
        frames=np.asarray(frames, dtype=np.int64),
        estimate_px=projected,
        detected=arms,
        distance_px=distance,
        height_px=height,
        lr_same_px=mean_over_pairs(same),
        lr_swapped_px=mean_over_pairs(swapped),
        lr_weight=np.where(n_pairs > 0, mean_over_pairs(conf), 0.0),
        min_confidence=float(min_confidence),
    )


# -- summaries ------------------------------------------------------------------------------------------------


def _share(values: np.ndarray) -> float:
    v = values[np.isfinite(values)]
    return float(v.mean()) if v.size else math.nan


@dataclass(frozen=True)
class ReprojectionSummary:
    """Pooled numbers of one camera (or of all, ``camera = "all"``).

    ``frames`` compared (at least one scored joint); ``joints`` scored; ``mean_px``, ``median_px`` over
    the scored joints; ``mean_fraction`` mean over frames of the mean distance / image height;
    ``median_fraction`` median over the scored joints of distance / the subject's height in that image; ``pck``
    fraction -> share of scored joints within it; ``lr_frames`` frames with a left/right decision,
    ``lr_agreement`` the share of them that agree; ``joint_mean_px`` per arm joint.
    """

    camera: str
    frames: int
    joints: int
    mean_px: float
    median_px: float
    mean_fraction: float
    median_fraction: float
    pck: dict[float, float]
    lr_frames: int
    lr_agreement: float
    joint_mean_px: dict[str, float]

    def to_dict(self) -> dict:
        names = ("camera", "frames", "joints", "mean_px", "median_px", "mean_fraction", "median_fraction")
        d = {k: getattr(self, k) for k in names}
        d["pck"] = {f"{100 * k:g}%": v for k, v in self.pck.items()}
        d.update(lr_frames=self.lr_frames, lr_agreement=self.lr_agreement, joint_mean_px=self.joint_mean_px)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def summarise(r: KeypointReprojection, camera: int | None) -> ReprojectionSummary:
    """Summary of camera index ``camera`` (None: all cameras pooled)."""
    sl = slice(None) if camera is None else slice(camera, camera + 1)
    dist = r.distance_px[sl]
    scored = np.isfinite(dist)
    d = dist[scored]
    frac = r.mean_fraction[sl]
    # Each joint's distance as a fraction of its camera-frame's subject height (the goal's measure).
    joint_frac = (dist / r.height_px[sl][..., None])[scored]
    pck = {}
    for f in PCK_FRACTIONS:
        hit = (dist < f * r.height_px[sl][..., None]) & scored
        pck[f] = float(hit.sum() / scored.sum()) if scored.any() else math.nan
    agrees = r.lr_agrees[sl]
    per_joint = {}
    for j, name in enumerate(ARM_JOINTS):
        v = dist[..., j][np.isfinite(dist[..., j])]
        per_joint[name] = float(v.mean()) if v.size else math.nan
    return ReprojectionSummary(
        camera="all" if camera is None else r.camera_names[camera],
        frames=int(scored.any(axis=-1).sum()),
        joints=int(scored.sum()),
        mean_px=float(d.mean()) if d.size else math.nan,
        median_px=float(np.median(d)) if d.size else math.nan,
        mean_fraction=_share(frac),
        median_fraction=float(np.median(joint_frac)) if joint_frac.size else math.nan,
        pck=pck,
        lr_frames=int(np.isfinite(agrees).sum()),
        lr_agreement=_share(agrees),
        joint_mean_px=per_joint,
    )


# -- from folders -------------------------------------------------------------------------------------------


def estimate_keypoints(table: PoseTable, frames: np.ndarray, subject: int = 0) -> np.ndarray:
    """(F, 8, 3) keypoints B of ``subject`` in ``frames`` (the best-ranked row per frame; NaN where none)."""
    out = np.full((len(frames), len(KEYPOINT_NAMES), 3), np.nan)
    where = {int(f): i for i, f in enumerate(frames)}
    rank = table.rank if table.rank is not None else np.full(len(table), MISSING_INT)
    best: dict[int, float] = {}
    for i in np.flatnonzero((table.person == subject) | (table.person == MISSING_INT)):
        f = int(table.frame[i])
        if f not in where or not np.isfinite(table.keypoints[i]).any():
            continue
        r = float(rank[i]) if rank[i] >= 0 else math.inf
        if f not in best or r < best[f]:
            best[f] = r
            out[where[f]] = table.keypoints[i]
    return out


@dataclass
class ReprojectionReport:
    """What :func:`check_keypoint_reprojection` computed and wrote: the comparison ``result``, the
    ``summaries`` (per camera, then ``all``), the frame votes' agreement, the cameras without detections,
    the ``subject_height_m`` used and the ``files`` written."""

    label: str
    pred: Path
    result: KeypointReprojection
    summaries: list[ReprojectionSummary]
    vote_frames: int
    vote_agreement: float
    cameras_without_detections: tuple[str, ...]
    frames_without_estimate: int
    subject_height_m: float = DEFAULT_SUBJECT_HEIGHT_M
    files: list[Path] = field(default_factory=list)

    def text_lines(self) -> list[str]:
        """The report as aligned plain-text lines (per camera, then all cameras)."""
        p5, p10 = (f"PCK@{100 * f:g}%" for f in PCK_FRACTIONS)
        head = ("camera", "frames", "joints", "mean px", "median px", "mean/height", "median/height", p5, p10,
                "L/R agree")  # fmt: skip
        rows = [head]
        for s in self.summaries:
            lr = f"{_pct(s.lr_agreement)} of {s.lr_frames}"
            pck = [_pct(s.pck[f]) for f in PCK_FRACTIONS]
            rows.append((s.camera, str(s.frames), str(s.joints), _f(s.mean_px, 1), _f(s.median_px, 1),
                         _pct(s.mean_fraction), _pct(s.median_fraction), *pck, lr))  # fmt: skip
        widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
        lines = [
            f"{self.label}: estimate {self.pred} against 2D detections (arm joints, confidence >= "
            f"{self.result.min_confidence:g}; height = projected {self.subject_height_m:g} m at the torso centre)"
        ]
        lines += ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
        lines.append(
            f"  left/right, per frame by a confidence-weighted vote of the cameras: {_pct(self.vote_agreement)} "
            f"of {self.vote_frames} frame(s) agree with the detections"
        )
        if self.cameras_without_detections:
            lines.append(f"  cameras without detections: {', '.join(self.cameras_without_detections)}")
        if self.frames_without_estimate:
            lines.append(f"  {self.frames_without_estimate} detection frame(s) without an estimate (not compared)")
        return lines


def _f(x: float, digits: int) -> str:
    return "–" if not math.isfinite(x) else f"{x:.{digits}f}"


def _pct(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{100 * x:.1f} %"


def _results_table(pred: Path) -> Path:
    if pred.is_file() and pred.suffix.lower() == ".csv":
        return pred
    if not (pred / "poses.csv").is_file():
        raise MvposeError(
            f"{pred} is neither a results folder with poses.csv nor a .csv pose table; point --pred at the folder "
            "given to `mvpose estimate --out` (or `mvpose triangulate-keypoints --out`)"
        )
    return pred / "poses.csv"


def check_keypoint_reprojection(
    seq_dir: str | Path,
    keypoints_dir: str | Path,
    pred: str | Path,
    *,
    label: str = "estimate",
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    subject_height_m: float = DEFAULT_SUBJECT_HEIGHT_M,
    skeleton: str | None = None,
    out_dir: str | Path | None = None,
    plots: bool = True,
) -> ReprojectionReport:
    """Compare the estimate in ``pred`` (results folder or pose table) with the detections in ``keypoints_dir``
    through the cameras of ``seq_dir`` (module docstring).  With ``out_dir`` writes
    ``keypoints2d_<label>.csv`` (per camera and frame), ``keypoints2d_<label>.json`` (the summary) and,
    with ``plots``, ``keypoints2d_<label>.png`` (over time)."""
    from mvpose.keypoints2d.openpose_json import map_joints, pick_subject, read_keypoints2d
    from mvpose.sequence.pose_table import read_pose_table
    from mvpose.sequence.sequence_folder import open_sequence

    pred = Path(pred)
    table = read_pose_table(_results_table(pred))
    if out_dir is not None and plots:
        from mvpose.evaluate.eval_plots import require_matplotlib

        require_matplotlib()
    detections = read_keypoints2d(keypoints_dir, skeleton)
    with open_sequence(seq_dir, verify=False) as seq:
        cameras, up_axis = list(seq.cameras), seq.info.up_axis
    matched, match = detections.match_cameras([c.name for c in cameras])
    has_pose = np.isfinite(table.keypoints).any(axis=(1, 2))
    estimated = np.unique(table.frame[has_pose])
    frames = estimated[np.isin(estimated, detections.frames)]
    if not frames.size:
        raise MvposeError(
            f"{pred}: no frame with an estimate has detections in {keypoints_dir} (estimate frames "
            f"{_span(estimated)}, detection frames {_span(detections.frames)}); is this the right pair?"
        )
    est = estimate_keypoints(table, frames)
    positions = detections.frame_positions(frames)
    joints = np.full((len(cameras), len(frames), len(JOINTS), 3), np.nan)
    joints[..., 2] = 0.0
    arm_rows = np.array(_ARMS_J)
    for c, cam in enumerate(cameras):
        det = matched.get(cam.name)
        if det is None:
            continue
        # The subject in this camera: the person nearest to the projected estimate.
        reference = np.full((len(detections.frames), len(JOINTS), 2), np.nan)
        reference[positions[:, None], arm_rows[None, :]] = project_arms(cam, est)
        subject = pick_subject(det, detections.skeleton, reference=reference, min_confidence=min_confidence)
        joints[c] = map_joints(subject.keypoints[positions], detections.skeleton)
    result = compare_arms(cameras, frames, est, joints, min_confidence=min_confidence,
                          subject_height_m=subject_height_m, up_axis=up_axis)  # fmt: skip
    vote = result.frame_vote
    decided = np.isfinite(vote)
    report = ReprojectionReport(
        label=label,
        pred=pred,
        result=result,
        summaries=[summarise(result, c) for c in range(len(cameras)) if cameras[c].name in matched]
        + [summarise(result, None)],
        vote_frames=int(decided.sum()),
        vote_agreement=float((vote[decided] > 0).mean()) if decided.any() else math.nan,
        cameras_without_detections=tuple(match.missing),
        frames_without_estimate=int(np.count_nonzero(~np.isin(detections.frames, estimated))),
        subject_height_m=float(subject_height_m),
    )
    if out_dir is not None:
        _write_outputs(report, Path(out_dir), plots)
    return report


def _span(frames: np.ndarray) -> str:
    return "none" if not len(frames) else f"{int(frames[0])}–{int(frames[-1])}"


def _safe(name: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "estimate"


def _num(x: float) -> str:
    return "" if not math.isfinite(x) else repr(float(x))


def _write_outputs(report: ReprojectionReport, out: Path, plots: bool) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MvposeError(f"cannot create the report folder {out}: {exc}") from None
    r = report.result
    stem = f"keypoints2d_{_safe(report.label)}"
    csv_path, json_path = out / f"{stem}.csv", out / f"{stem}.json"
    mean, frac, agrees, vote = r.mean_px, r.mean_fraction, r.lr_agrees, r.frame_vote
    pcks = [r.pck(f) for f in PCK_FRACTIONS]
    with csv_path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["camera", "frame", "joints_scored", "mean_px", "height_px", "mean_fraction",
                    *(f"pck_{100 * p:g}" for p in PCK_FRACTIONS), *(f"{j}_px" for j in ARM_JOINTS),
                    "lr_same_px", "lr_swapped_px", "lr_agrees", "lr_weight", "frame_lr_vote"])  # fmt: skip
        for c, name in enumerate(r.camera_names):
            for i, frame in enumerate(r.frames):
                w.writerow([name, int(frame), int(r.scored[c, i].sum()), _num(mean[c, i]), _num(r.height_px[c, i]),
                            _num(frac[c, i]), *(_num(p[c, i]) for p in pcks),
                            *(_num(v) for v in r.distance_px[c, i]), _num(r.lr_same_px[c, i]),
                            _num(r.lr_swapped_px[c, i]), _num(agrees[c, i]), _num(r.lr_weight[c, i]),
                            _num(vote[i])])  # fmt: skip
    files = [csv_path, json_path]
    if plots:
        png = out / f"{stem}.png"
        plot_reprojection_over_time(png, r, title=f"{report.label}: estimate against 2D detections")
        files.append(png)
    summary = {
        "label": report.label,
        "pred": str(report.pred.resolve()),
        "min_confidence": r.min_confidence,
        "subject_height_m": report.subject_height_m,
        "cameras": [s.to_dict() for s in report.summaries],
        "frame_vote": {
            "frames": report.vote_frames,
            "agreement": None if not math.isfinite(report.vote_agreement) else report.vote_agreement,
            "per_frame": {
                str(int(f)): (None if not math.isfinite(v) else float(v)) for f, v in zip(r.frames, vote, strict=True)
            },
        },
        "cameras_without_detections": list(report.cameras_without_detections),
        "files": [p.name for p in files],
    }
    json_path.write_text(json.dumps(summary, indent=2), encoding="utf-8")
    report.files = files


def plot_reprojection_over_time(path: str | Path, r: KeypointReprojection, *, title: str = "") -> Path:
    """Two panels over the frames: each camera's mean reprojection distance (% of the subject's image height,
    with the PCK thresholds) and its left/right margin (swapped - straight cost over their sum: > 0 agrees),
    with the frames' weighted vote."""
    from mvpose.evaluate.eval_plots import require_matplotlib

    plt = require_matplotlib()
    path = Path(path)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, constrained_layout=True)
    frames = r.frames
    for c, name in enumerate(r.camera_names):
        top.plot(frames, 100.0 * r.mean_fraction[c], lw=1.3, label=name)
        same, swapped = r.lr_same_px[c], r.lr_swapped_px[c]
        with np.errstate(invalid="ignore", divide="ignore"):
            margin = (swapped - same) / (swapped + same)
        bottom.plot(frames, margin, lw=1.0, label=name)
    for f in PCK_FRACTIONS:
        top.axhline(100.0 * f, color="0.5", lw=0.8, ls="--")
    vote = r.frame_vote
    ok = np.isfinite(vote)
    bottom.scatter(frames[ok], vote[ok], s=10, color="black", zorder=3, label="frame vote (weighted)")
    bottom.axhline(0.0, color="tab:red", lw=0.9)
    top.set_ylabel("mean distance (% of height)")
    top.set_ylim(bottom=0.0)
    bottom.set_ylabel("left/right margin (> 0 agrees)")
    bottom.set_ylim(-1.05, 1.05)
    bottom.set_xlabel("frame")
    top.set_title(title or "Estimate against 2D detections")
    top.legend(fontsize=8, loc="upper right")
    bottom.legend(fontsize=8, loc="lower right")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
