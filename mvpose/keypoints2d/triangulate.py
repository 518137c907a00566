"""Baseline (``mvpose triangulate-keypoints``): per-camera 2D keypoint detections triangulated into the keypoints B.

Per frame and joint of :data:`~mvpose.keypoints2d.skeletons.JOINTS`:

1. the views are the cameras whose subject detection has the joint with
   confidence >= ``min_confidence``;
2. with two views or more the point is triangulated with the project's own
   triangulation (:func:`mvpose.cameras.triangulation.triangulate_points`:
   DLT on undistorted coordinates, then Levenberg-Marquardt on the pixel
   error, lens distortion included);
3. while its largest reprojection error exceeds ``threshold_px`` (pixels of
   the decoded frames) or it lies behind a camera, and more than
   ``min_views`` views are left, every subset with one view fewer is
   triangulated and the one with the smallest largest error is kept: one bad
   view (a left/right swap, a detection on a bystander) is dropped;
4. a point still inconsistent with ``min_views`` views is rejected (NaN).

The subject's person in each camera is chosen by
:func:`~mvpose.keypoints2d.openpose_json.pick_subject` (``pick``); where a
camera has several people in some frame, a second pass re-picks in each camera
the person nearest to the first pass's points projected into it, and
triangulates again.

The keypoints B (:data:`mvpose.sequence.pose_table.KEYPOINT_NAMES`) are:

* shoulders, elbows, wrists: the triangulated joints;
* torso centre: the mean of both shoulders and both hips (the midpoint of the
  shoulder and hip midpoints; the generic body model's torso centre is 20 cm
  below the shoulders, about 0.43 of the way to the hips, so this one sits a
  few cm lower);
* head centre: the midpoint of the ears (they flank the head's centre); where
  an ear is missing, the mean of the face joints found (nose, eyes, ear),
  which lies some cm in front of the centre.

A frame's row in ``poses.csv`` holds all eight keypoints or none (the pose
table's rule): a frame missing any of them is left empty there, and
``keypoints3d.csv`` keeps every joint that was triangulated.  The angles of eq. 3
are not estimated (NaN), so no BVH is written.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.cameras.triangulation import triangulate_points
from mvpose.keypoints2d.openpose_json import (
    PICK_METHODS,
    CameraKeypoints,
    Keypoints2D,
    SubjectKeypoints,
    map_joints,
    pick_subject,
    read_keypoints2d,
)
from mvpose.keypoints2d.skeletons import HEAD_JOINTS, JOINTS, KeypointError, Skeleton
from mvpose.sequence.pose_table import ANGLE_COLUMNS, KEYPOINT_NAMES, PoseTable

#: Formats of the results folder's pose files (no BVH: the angles are not estimated).
POSE_FORMATS = ("csv", "trc", "json", "c3d")
_J = {name: i for i, name in enumerate(JOINTS)}


@dataclass(frozen=True)
class TriangulationSettings:
    """``min_confidence``: a detection's joint is a view from this confidence on; ``threshold_px``: the
    largest reprojection error (decoded pixels) a triangulated point may keep; ``min_views``: the fewest
    views a point is triangulated from (>= 2); ``pick``: how the subject's person is chosen per camera
    (``largest`` or ``track``, see :func:`~mvpose.keypoints2d.openpose_json.pick_subject`)."""

    min_confidence: float = 0.5
    threshold_px: float = 20.0
    min_views: int = 2
    pick: str = "largest"

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_confidence <= 1.0:
            raise KeypointError(f"min_confidence must lie in [0, 1], got {self.min_confidence}")
        if not (self.threshold_px > 0.0 and math.isfinite(self.threshold_px)):
            raise KeypointError(f"threshold_px must be a positive number of pixels, got {self.threshold_px}")
        if isinstance(self.min_views, bool) or int(self.min_views) != self.min_views or self.min_views < 2:
            raise KeypointError(f"min_views must be a whole number >= 2, got {self.min_views}")
        if self.pick not in PICK_METHODS:
            raise KeypointError(f"pick must be one of {', '.join(PICK_METHODS)}, got {self.pick!r}")


@dataclass(frozen=True, eq=False)
class KeypointTriangulation:
    """Triangulated joints per frame.

    ``frames`` (F,); ``camera_names`` (C,) the calibration's cameras; ``points`` (F, J, 3) world metres
    in :data:`JOINTS` order, NaN where not triangulated; ``detected`` (F, J, C) bool: the joint was a
    view (confidence >= the threshold); ``used`` (F, J, C) bool: the views the point was made from;
    ``reprojection_px`` (F, J, C) pixel error in the used views (NaN elsewhere); ``keypoints`` (F, 8, 3)
    world metres, the keypoints B (module docstring); ``head_from_ears`` (F,) bool: the head centre is
    the ears' midpoint (not the face fallback).
    """

    frames: np.ndarray
    camera_names: tuple[str, ...]
    points: np.ndarray
    detected: np.ndarray
    used: np.ndarray
    reprojection_px: np.ndarray
    keypoints: np.ndarray
    head_from_ears: np.ndarray

    @property
    def complete(self) -> np.ndarray:
        """(F,) bool: all eight keypoints B are known (the frame has a row in poses.csv)."""
        return np.isfinite(self.keypoints).all(axis=(1, 2))


def _triangulate_robust(
    cameras: Sequence[PinholeCamera], pixels: np.ndarray, views: np.ndarray, settings: TriangulationSettings
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, C, 2) pixels, (N, C) views -> points (N, 3), used (N, C), errors (N, C) (module docstring, steps 2-4)."""
    n, n_cams = views.shape
    points = np.full((n, 3), np.nan)
    errors = np.full((n, n_cams), np.nan)
    used = views & (views.sum(axis=1) >= settings.min_views)[:, None]
    todo = np.flatnonzero(used.any(axis=1))
    if todo.size:
        batch = triangulate_points(cameras, pixels[todo], used[todo], settings.threshold_px)
        points[todo], errors[todo] = batch.points, batch.reprojection_errors
        failing = todo[~(batch.ok & batch.consistent)]
    else:
        failing = todo
    while failing.size:
        can_drop = failing[used[failing].sum(axis=1) > settings.min_views]
        rejected = np.setdiff1d(failing, can_drop)
        points[rejected], errors[rejected] = np.nan, np.nan
        used[rejected] = False
        if not can_drop.size:
            break
        # Every subset of each failing point's views with one view fewer, in one batch.
        rows, dropped = np.nonzero(used[can_drop])
        trial = used[can_drop][rows].copy()
        trial[np.arange(rows.size), dropped] = False
        batch = triangulate_points(cameras, pixels[can_drop][rows], trial, settings.threshold_px)
        score = np.where(batch.ok, np.nanmax(np.where(trial, batch.reprojection_errors, -np.inf), axis=1), np.inf)
        score = np.where(batch.ok & ~batch.consistent, score + 1e12, score)  # a consistent subset always wins
        still = []
        for k, i in enumerate(can_drop):
            mine = np.flatnonzero(rows == k)
            best = mine[np.argmin(score[mine])]
            used[i] = trial[best]
            points[i], errors[i] = batch.points[best], batch.reprojection_errors[best]
            if not (batch.ok[best] and batch.consistent[best]):
                still.append(i)
        failing = np.array(still, dtype=np.int64)
    errors = np.where(used, errors, np.nan)
    return points, used, errors


def _project_joints(cameras: Sequence[PinholeCamera], points: np.ndarray) -> np.ndarray:
    """(F, J, 3) world points -> (C, F, J, 2) pixels (NaN where the point is unknown or behind the camera)."""
    out = np.full((len(cameras), *points.shape[:-1], 2), np.nan)
    known = np.isfinite(points).all(axis=-1)
    for c, cam in enumerate(cameras):
        front = known & (np.where(known, cam.depth(np.nan_to_num(points)), -1.0) > 0.0)
        if front.any():
            out[c][front] = cam.project(points[front])
    return out


def _keypoints_b(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, J, 3) joints -> (F, 8, 3) keypoints B in KEYPOINT_NAMES order, and (F,) head centre from the ears."""
    n = points.shape[0]
    kp = np.full((n, len(KEYPOINT_NAMES), 3), np.nan)
    for k, name in enumerate(KEYPOINT_NAMES[2:], start=2):
        kp[:, k] = points[:, _J[name]]
    torso = points[:, [_J["l_shoulder"], _J["r_shoulder"], _J["l_hip"], _J["r_hip"]]]
    kp[:, 0] = torso.mean(axis=1)  # NaN unless all four are known
    ears = points[:, [_J["l_ear"], _J["r_ear"]]]
    from_ears = np.isfinite(ears).all(axis=(1, 2))
    face = points[:, [_J[j] for j in HEAD_JOINTS]]
    found = np.isfinite(face).all(axis=2)
    n_found = found.sum(axis=1)
    face_mean = np.where(found[..., None], face, 0.0).sum(axis=1) / np.maximum(n_found, 1)[:, None]
    kp[:, 1] = np.where(from_ears[:, None], ears.mean(axis=1), np.where(n_found[:, None] > 0, face_mean, np.nan))
    return kp, from_ears


def _subject_joints(
    keypoints: Keypoints2D,
    per_camera: Sequence[CameraKeypoints | None],
    positions: np.ndarray,
    settings: TriangulationSettings,
    reference: np.ndarray | None,
) -> np.ndarray:
    """(C, F, J, 3) the subject's joints per calibration camera on the requested frames (NaN, c = 0 where none)."""
    n_frames = positions.size
    out = np.full((len(per_camera), n_frames, len(JOINTS), 3), np.nan)
    out[..., 2] = 0.0
    have = positions >= 0
    for c, det in enumerate(per_camera):
        if det is None:
            continue
        ref = None
        if reference is not None:
            ref = np.full((len(keypoints.frames), len(JOINTS), 2), np.nan)
            ref[positions[have]] = reference[c][have]
        subject: SubjectKeypoints = pick_subject(det, keypoints.skeleton, method=settings.pick, reference=ref)
        out[c, have] = map_joints(subject.keypoints[positions[have]], keypoints.skeleton)
    return out


def triangulate_detections(
    cameras: Sequence[PinholeCamera],
    keypoints: Keypoints2D,
    frames: Sequence[int] | np.ndarray,
    settings: TriangulationSettings | None = None,
) -> KeypointTriangulation:
    """Triangulate the subject's joints in ``frames`` from the detections of the matching cameras.

    ``cameras``: the calibration's cameras at the decoded frame size (as
    :func:`mvpose.sequence.open_sequence` gives them), matched to the
    detection folders by name (:meth:`Keypoints2D.match_cameras`); a camera
    without a folder gives no views.  ``frames``: frame numbers; a frame
    without detections gives NaN points.
    """
    settings = settings or TriangulationSettings()
    cams = list(cameras)
    matched, _ = keypoints.match_cameras([c.name for c in cams])
    per_camera = [matched.get(c.name) for c in cams]
    frames = np.asarray(frames, dtype=np.int64)
    positions = keypoints.frame_positions(frames)
    n_f, n_j, n_c = frames.size, len(JOINTS), len(cams)

    def run(reference):
        joints = _subject_joints(keypoints, per_camera, positions, settings, reference)  # (C, F, J, 3)
        pixels = np.ascontiguousarray(joints[..., :2].transpose(1, 2, 0, 3).reshape(n_f * n_j, n_c, 2))
        conf = joints[..., 2].transpose(1, 2, 0).reshape(n_f * n_j, n_c)
        detected = (conf >= settings.min_confidence) & np.isfinite(pixels).all(axis=2)
        points, used, errors = _triangulate_robust(cams, pixels, detected, settings)
        return (points.reshape(n_f, n_j, 3), detected.reshape(n_f, n_j, n_c), used.reshape(n_f, n_j, n_c),
                errors.reshape(n_f, n_j, n_c))  # fmt: skip

    points, detected, used, errors = run(None)
    crowded = any(det is not None and (det.n_people > 1).any() for det in per_camera)
    if crowded and np.isfinite(points).any():
        points, detected, used, errors = run(_project_joints(cams, points))
    kp, from_ears = _keypoints_b(points)
    return KeypointTriangulation(frames, tuple(c.name for c in cams), points, detected, used, errors, kp, from_ears)


# -- the results folder ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TriangulationRun:
    """What :func:`run_triangulate_keypoints` did: the ``result``, the ``files`` written, the calibration
    cameras without detections (``cameras_without_detections``), the detection folders matching no camera
    (``unmatched_folders``), the detection frames outside the sequence (``frames_outside``), the
    ``skeleton`` and the wall time ``seconds``."""

    result: KeypointTriangulation
    files: tuple[Path, ...]
    cameras_without_detections: tuple[str, ...]
    unmatched_folders: tuple[str, ...]
    frames_outside: int
    skeleton: Skeleton
    seconds: float

    def summary_lines(self) -> list[str]:
        """Plain-text lines for the user: frames and joints triangulated, views used, reprojection error."""
        r = self.result
        n = len(r.frames)
        tri = np.isfinite(r.points).all(axis=2)
        lines = [
            f"skeleton {self.skeleton.name}; frames {n}, complete (all 8 keypoints, rows of poses.csv) "
            f"{int(r.complete.sum())}; joints triangulated {int(tri.sum())} of {tri.size}",
            f"{'joint':<11} {'triangulated':>12} {'detected in >=2':>15} {'mean views':>10} "
            f"{'views dropped':>13} {'median err px':>13}",
        ]
        for j, name in enumerate(JOINTS):
            ok = tri[:, j]
            views = r.used[:, j].sum(axis=1)
            dropped = int((r.detected[:, j].sum(axis=1) - views)[ok].sum())
            err = r.reprojection_px[:, j][ok]
            med = float(np.nanmedian(err)) if np.isfinite(err).any() else math.nan
            two = int((r.detected[:, j].sum(axis=1) >= 2).sum())
            mean_views = f"{views[ok].mean():.2f}" if ok.any() else "–"
            lines.append(
                f"{name:<11} {int(ok.sum()):>12} {two:>15} {mean_views:>10} {dropped:>13} "
                f"{'–' if math.isnan(med) else f'{med:.1f}':>13}"
            )
        lines.append(
            f"head centre from the ears in {int(r.head_from_ears.sum())} frame(s), from other face joints in "
            f"{int((np.isfinite(r.keypoints[:, 1]).all(axis=1) & ~r.head_from_ears).sum())}"
        )
        if self.cameras_without_detections:
            lines.append(f"cameras without detections: {', '.join(self.cameras_without_detections)}")
        if self.unmatched_folders:
            lines.append(f"detection folders matching no camera (ignored): {', '.join(self.unmatched_folders)}")
        if self.frames_outside:
            lines.append(f"{self.frames_outside} detection frame(s) outside the sequence's frames (ignored)")
        return lines


def pose_table(result: KeypointTriangulation, frame_rate: float) -> PoseTable:
    """The ``poses.csv`` table: keypoints B where complete, the root = torso centre, angles NaN, source "detection"."""
    n = len(result.frames)
    ok = result.complete
    kp = np.where(ok[:, None, None], result.keypoints, np.nan)
    return PoseTable(
        frame=result.frames,
        time=result.frames / float(frame_rate),
        person=np.where(ok, 0, -1),
        pose=np.full((n, len(ANGLE_COLUMNS)), np.nan),
        root=kp[:, 0],
        keypoints=kp,
        log_likelihood=np.full(n, np.nan),
        rank=np.where(ok, 0, -1),
        source=np.where(ok, "detection", ""),
    )


def _num(x: float) -> str:
    return "" if not math.isfinite(x) else repr(float(x))


def write_keypoints3d_csv(path: Path, result: KeypointTriangulation, frame_rate: float) -> None:
    """One row per frame and joint: the point (m), its views, the cameras used and the reprojection errors (px)."""
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["frame", "time", "joint", "x", "y", "z", "n_detected", "n_views", "cameras",
                    "max_reprojection_px", "mean_reprojection_px"])  # fmt: skip
        for i, frame in enumerate(result.frames):
            for j, name in enumerate(JOINTS):
                p = result.points[i, j]
                err = result.reprojection_px[i, j]
                used = result.used[i, j]
                known = bool(np.isfinite(p).all())
                cams = ";".join(c for c, u in zip(result.camera_names, used, strict=True) if u)
                row = [int(frame), repr(float(frame) / frame_rate), name, *(_num(v) for v in p),
                       int(result.detected[i, j].sum()), int(used.sum()), cams,
                       _num(float(np.max(err[used]))) if known else "",
                       _num(float(np.mean(err[used]))) if known else ""]  # fmt: skip
                w.writerow(row)


def run_triangulate_keypoints(
    seq_dir: str | Path,
    keypoints_dir: str | Path,
    out_dir: str | Path,
    settings: TriangulationSettings | None = None,
    *,
    skeleton: str | None = None,
    frames: tuple[int, int | None] | None = None,
) -> TriangulationRun:
    """``mvpose triangulate-keypoints``: triangulate a detections folder over a sequence and write a results folder.

    ``out_dir`` receives ``poses.csv`` (+ ``.trc``, ``.json``, ``.c3d``; one row per frame, see the module
    docstring), ``keypoints3d.csv`` (every joint) and ``run.json`` (settings and counts), so that
    ``mvpose eval --gt SEQDIR --pred OUTDIR`` scores it.  ``frames``: (start, stop) of the sequence's frames
    (stop None: to the end; default all).
    """
    from mvpose.body.body_model import load_body_model
    from mvpose.export.results_files import write_pose_files
    from mvpose.sequence.sequence_folder import open_sequence

    settings = settings or TriangulationSettings()
    t0 = time.perf_counter()
    detections = read_keypoints2d(keypoints_dir, skeleton)
    with open_sequence(seq_dir, frames=frames, verify=False) as seq:
        cameras, frame_range, rate, seq_path = list(seq.cameras), seq.frames, seq.frame_rate, seq.path
        n_seq = seq.n_frames
    matched, match = detections.match_cameras([c.name for c in cameras])
    selected = np.arange(frame_range.start, frame_range.stop, dtype=np.int64)
    outside = int(np.count_nonzero((detections.frames < 0) | (detections.frames >= n_seq)))
    result = triangulate_detections(cameras, detections, selected, settings)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise KeypointError(f"cannot create the results folder {out}: {exc}") from None
    files = write_pose_files(out, "poses", pose_table(result, rate), rate, load_body_model(), formats=POSE_FORMATS)
    write_keypoints3d_csv(out / "keypoints3d.csv", result, rate)
    seconds = time.perf_counter() - t0
    tri = np.isfinite(result.points).all(axis=2)
    run = {
        "method": "triangulate-keypoints",
        "sequence": str(Path(seq_path).resolve()),
        "keypoints2d": str(Path(keypoints_dir).resolve()),
        "skeleton": detections.skeleton.name,
        "cameras": {c.name: (matched[c.name].folder.name if c.name in matched else None) for c in cameras},
        "settings": asdict(settings),
        "frames": {
            "first": int(frame_range.start),
            "count": len(selected),
            "computed": len(selected),
            "complete": int(result.complete.sum()),
        },
        "joints_triangulated": {name: int(tri[:, j].sum()) for j, name in enumerate(JOINTS)},
        "head_centre_from_ears": int(result.head_from_ears.sum()),
        "seconds_per_frame": seconds / max(len(selected), 1),
        "wall_seconds": seconds,
    }
    (out / "run.json").write_text(json.dumps(run, indent=2), encoding="utf-8")
    return TriangulationRun(
        result=result,
        files=(*files, out / "keypoints3d.csv", out / "run.json"),
        cameras_without_detections=tuple(match.missing),
        unmatched_folders=tuple(match.extra),
        frames_outside=outside,
        skeleton=detections.skeleton,
        seconds=seconds,
    )
