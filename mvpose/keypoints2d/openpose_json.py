"""Per-camera 2D keypoint detections in OpenPose's JSON layout (as Pose2Sim reads them): read, pick, write.

Layout of a detections folder::

    <root>/<camera>_json/<camera>_<frame:012d>_keypoints.json     one file per camera and frame

(a camera folder without the ``_json`` suffix is accepted too).  Each file is
``{"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d":
[x0, y0, c0, x1, y1, c1, ...]}, ...]}``: per person the detector's keypoints
as x, y in pixels of the decoded frame (OpenCV's convention, the centre of the
top-left pixel at (0, 0)) and a confidence c, ``people`` empty where nobody was
found.  The frame is the number before ``_keypoints.json``.  A keypoint with
c <= 0 or a non-finite value is missing (OpenPose writes 0, 0, 0).

In memory (:class:`Keypoints2D`) every camera holds an array (F, P, K, 3) over
the union of the frame numbers of all cameras: x, y (px), c, with x = y = NaN
and c = 0 where a keypoint, a person or a whole file is missing.  The skeleton
(:mod:`mvpose.keypoints2d.skeletons`) is told by the keypoint count.

Several people in a frame are all kept; :func:`pick_subject` chooses the
subject's person per frame (the largest and most confident, the one nearest
the previous frame's pick, or the one nearest a reference pose such as an
estimate projected into the camera).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvpose.keypoints2d.skeletons import JOINTS, KeypointError, Skeleton, skeleton_by_name, skeleton_for_count
from mvpose.sequence.camera_names import CameraNameMatch, match_camera_names

#: The number before ``_keypoints.json`` is the frame.
_FILE_NAME = re.compile(r"(\d+)_keypoints\.json$", re.IGNORECASE)
#: How a person is chosen in each frame by :func:`pick_subject`.
PICK_METHODS = ("largest", "track")
#: Keypoints at or above this confidence count as found when a person's size or distance is measured.
DEFAULT_PICK_CONFIDENCE = 0.3


@dataclass(frozen=True, eq=False)
class CameraKeypoints:
    """One camera's detections over the frames of its :class:`Keypoints2D`.

    ``camera``: the camera's name as the folder gives it (``cam01`` for
    ``cam01_json``); ``folder`` that folder; ``has_file`` (F,) bool: the frame
    has a file; ``people`` (F, P, K, 3) float64: x, y (px, decoded frame), c
    per person and keypoint (P: the most people in one frame of this camera,
    0 when none), NaN x, y and c = 0 where missing; ``n_people`` (F,) int.
    """

    camera: str
    folder: Path
    has_file: np.ndarray
    people: np.ndarray
    n_people: np.ndarray

    @property
    def n_frames_detected(self) -> int:
        """Frames in which at least one person was found."""
        return int(np.count_nonzero(self.n_people))


@dataclass(frozen=True, eq=False)
class Keypoints2D:
    """A detections folder: ``skeleton``, ``frames`` (F,) the frame numbers (ascending; the union over
    cameras), ``cameras`` one :class:`CameraKeypoints` per camera folder (sorted by name)."""

    folder: Path
    skeleton: Skeleton
    frames: np.ndarray
    cameras: tuple[CameraKeypoints, ...]

    @property
    def camera_names(self) -> tuple[str, ...]:
        return tuple(c.camera for c in self.cameras)

    def camera(self, name: str) -> CameraKeypoints:
        """The detections of the camera folder called ``name``."""
        for c in self.cameras:
            if c.camera == name:
                return c
        raise KeypointError(f"{self.folder}: no detections of camera {name!r}; cameras: {', '.join(self.camera_names)}")

    def frame_positions(self, frames: Sequence[int] | np.ndarray) -> np.ndarray:
        """Position of each of ``frames`` on the frame axis, -1 where no camera has that frame."""
        position = {int(f): i for i, f in enumerate(self.frames)}
        return np.array([position.get(int(f), -1) for f in np.asarray(frames).reshape(-1)], dtype=np.int64)

    def match_cameras(self, camera_names: Sequence[str]) -> tuple[dict[str, CameraKeypoints], CameraNameMatch]:
        """Pair calibration camera names with the camera folders, the way videos are paired with them.

        Exact names first, else after normalisation (``cam_01`` == ``cam01``), never by position
        (:mod:`mvpose.sequence.camera_names`).  Returns (calibration name -> detections, for the cameras
        that have some; the full match with ``missing`` and ``extra`` names).  Raises when no camera
        matches or a name fits several folders.
        """
        match = match_camera_names(list(camera_names), list(self.camera_names))
        if match.ambiguous or not match.pairs:
            problem = (
                f"camera(s) {', '.join(match.ambiguous)} match several detection folders"
                if match.ambiguous
                else "no detection folder matches a camera of the calibration"
            )
            raise KeypointError(
                f"{self.folder}: {problem}. Calibration cameras: {', '.join(camera_names)}; detection folders: "
                f"{', '.join(c.folder.name for c in self.cameras)}. Names are matched exactly or after lower-casing "
                "and dropping non-alphanumerics (cam_01 == cam01_json without its _json), never by position: "
                "rename the folders <camera>_json"
            )
        return {cal: self.camera(det) for cal, det in match.pairs.items()}, match


def map_joints(keypoints: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """The detector's keypoints (..., K, 3) -> the joints of :data:`JOINTS` (..., J, 3); NaN, c = 0 where absent."""
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.shape[-2:] != (skeleton.n_keypoints, 3):
        raise KeypointError(
            f"keypoints must have shape (..., {skeleton.n_keypoints}, 3) for skeleton {skeleton.name}, got {kp.shape}"
        )
    idx = np.array(skeleton.joint_indices())
    out = kp[..., np.maximum(idx, 0), :].copy()
    out[..., idx < 0, :2] = np.nan
    out[..., idx < 0, 2] = 0.0
    return out


# -- reading ------------------------------------------------------------------------------------------------


def _camera_folders(root: Path) -> list[tuple[str, Path]]:
    if not root.is_dir():
        raise KeypointError(f"detections folder {root} does not exist or is not a folder")
    found = []
    for p in sorted(root.iterdir()):
        if not p.is_dir() or p.name.startswith("."):
            continue
        if p.name.lower().endswith("_json"):
            found.append((p.name[: -len("_json")], p))
        elif any(q.suffix.lower() == ".json" for q in p.iterdir()):
            found.append((p.name, p))
    if not found:
        raise KeypointError(
            f"{root}: no camera folders of detections; the layout is <camera>_json/<camera>_<frame>_keypoints.json "
            "(OpenPose's JSON output, one folder per camera)"
        )
    names = [n for n, _ in found]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise KeypointError(f"{root}: camera(s) {', '.join(twice)} have several folders (with and without _json)")
    return found


def _frame_files(folder: Path) -> dict[int, Path]:
    files: dict[int, Path] = {}
    for p in sorted(folder.iterdir()):
        if not p.is_file() or p.name.startswith(".") or p.suffix.lower() != ".json":
            continue
        m = _FILE_NAME.search(p.name)
        if m is None:
            raise KeypointError(
                f"{p}: cannot read a frame number from the file name; OpenPose names its files "
                "<camera>_<frame:012d>_keypoints.json (rename it or move it out of the folder)"
            )
        frame = int(m.group(1))
        if frame in files:
            raise KeypointError(f"{folder}: frame {frame} has two files ({files[frame].name}, {p.name}); keep one")
        files[frame] = p
    return files


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _read_people(path: Path, frame: int) -> list[np.ndarray]:
    """The people of one file, each (K', 3) with its own K' (checked against the skeleton later)."""
    where = f"{path} (frame {frame})"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise KeypointError(f"{where}: not a text file ({exc})") from None
    except json.JSONDecodeError as exc:
        raise KeypointError(f"{where}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("people"), list):
        raise KeypointError(f'{where}: expected an object with a "people" list (OpenPose JSON)')
    people = []
    for i, person in enumerate(doc["people"]):
        values = person.get("pose_keypoints_2d") if isinstance(person, dict) else None
        if not isinstance(values, list):
            raise KeypointError(f'{where}, person {i}: expected an object with a "pose_keypoints_2d" list')
        if not values:
            continue  # OpenPose run without its body model: no body keypoints
        if len(values) % 3:
            raise KeypointError(
                f"{where}, person {i}: pose_keypoints_2d has {len(values)} values, not a multiple of 3 (x, y, c)"
            )
        bad = next((j for j, v in enumerate(values) if not _is_number(v)), None)
        if bad is not None:
            raise KeypointError(
                f"{where}, person {i}: pose_keypoints_2d[{bad}] = {values[bad]!r} is not a number "
                f"(keypoint {bad // 3}, {'xyc'[bad % 3]})"
            )
        people.append(np.asarray(values, dtype=np.float64).reshape(-1, 3))
    return people


def read_keypoints2d(folder: str | Path, skeleton: str | Skeleton | None = None) -> Keypoints2D:
    """Read a folder of per-camera OpenPose JSON detections (module docstring) into :class:`Keypoints2D`.

    ``skeleton``: a :class:`Skeleton` or its name; None tells it from the keypoint count (33 BLAZEPOSE,
    25 BODY_25, 17 COCO_17, 26 HALPE_26).  Raises :class:`KeypointError` naming the file and frame for
    bad JSON, a wrong keypoint count, non-numeric values or an unreadable frame number.
    """
    root = Path(folder)
    chosen = skeleton_by_name(skeleton) if isinstance(skeleton, str) else skeleton
    raw: list[tuple[str, Path, dict[int, list[np.ndarray]], dict[int, Path]]] = []
    for name, sub in _camera_folders(root):
        files = _frame_files(sub)
        raw.append((name, sub, {f: _read_people(p, f) for f, p in files.items()}, files))
    if chosen is None:
        first = next(((p, f, people[0]) for _, _, per, files in raw for f, people in sorted(per.items())
                      if people for p in (files[f],)), None)  # fmt: skip
        if first is None:
            raise KeypointError(
                f"{root}: no file holds a detected person, so the skeleton cannot be told; pass the skeleton by name"
            )
        path, frame, person = first
        chosen = skeleton_for_count(len(person))
        if chosen is None:
            raise KeypointError(
                f"{path} (frame {frame}): {len(person)} keypoints per person fit no known skeleton "
                "(33 BLAZEPOSE, 25 BODY_25, 17 COCO_17, 26 HALPE_26); pass the skeleton by name"
            )
    frames = np.array(sorted({f for _, _, per, _ in raw for f in per}), dtype=np.int64)
    position = {int(f): i for i, f in enumerate(frames)}
    n_kp = chosen.n_keypoints
    cameras = []
    for name, sub, per, files in raw:
        n_max = max((len(p) for p in per.values()), default=0)
        people = np.full((len(frames), n_max, n_kp, 3), np.nan)
        people[..., 2] = 0.0
        has_file = np.zeros(len(frames), dtype=np.bool_)
        n_people = np.zeros(len(frames), dtype=np.int64)
        for f, persons in per.items():
            i = position[f]
            has_file[i] = True
            n_people[i] = len(persons)
            for j, kp in enumerate(persons):
                if len(kp) != n_kp:
                    raise KeypointError(
                        f"{files[f]} (frame {f}), person {j}: {len(kp)} keypoints, but the skeleton is "
                        f"{chosen.name} with {n_kp}; one detector per folder (or pass the right skeleton)"
                    )
                people[i, j] = kp
        missing = ~np.isfinite(people).all(axis=-1) | (people[..., 2] <= 0.0)
        people[missing] = (np.nan, np.nan, 0.0)
        cameras.append(CameraKeypoints(name, sub, has_file, people, n_people))
    return Keypoints2D(root, chosen, frames, tuple(cameras))


# -- choosing the subject -------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SubjectKeypoints:
    """The subject's keypoints in one camera: ``keypoints`` (F, K, 3) (NaN, c = 0 where nobody was picked)
    and ``person`` (F,) the index picked in each frame, -1 where none."""

    keypoints: np.ndarray
    person: np.ndarray


def _size_scores(people: np.ndarray, min_confidence: float) -> np.ndarray:
    """(..., P) person size (diagonal of the confident keypoints' box, px) times mean confidence."""
    ok = people[..., 2] >= min_confidence
    x, y = people[..., 0], people[..., 1]
    w = np.where(ok, x, -np.inf).max(axis=-1) - np.where(ok, x, np.inf).min(axis=-1)
    h = np.where(ok, y, -np.inf).max(axis=-1) - np.where(ok, y, np.inf).min(axis=-1)
    diag = np.where(ok.any(axis=-1), np.hypot(w, h), 0.0)
    return diag * people[..., 2].mean(axis=-1)


def _mean_distance(people: np.ndarray, target: np.ndarray, min_confidence: float) -> np.ndarray:
    """(P,) mean pixel distance of each person's confident keypoints to ``target`` (K, 2) (finite entries)."""
    ok = (people[..., 2] >= min_confidence) & np.isfinite(target).all(axis=-1)[None]
    d = np.linalg.norm(people[..., :2] - target[None], axis=-1)
    n = ok.sum(axis=-1)
    total = np.where(ok, d, 0.0).sum(axis=-1)
    return np.where(n > 0, total / np.maximum(n, 1), np.inf)


def pick_subject(
    camera: CameraKeypoints,
    skeleton: Skeleton,
    *,
    method: str = "largest",
    reference: np.ndarray | None = None,
    min_confidence: float = DEFAULT_PICK_CONFIDENCE,
) -> SubjectKeypoints:
    """Choose the subject's person in each frame of one camera.

    ``method``: ``"largest"`` (default) picks, per frame, the person whose keypoints with confidence >=
    ``min_confidence`` span the largest box (its diagonal, px) times their mean confidence; ``"track"``
    picks the largest in the first frame with people, then in each frame the person nearest (mean
    pixel distance over keypoints confident in both) to the previous pick.  ``reference`` (F, J, 2)
    pixels in :data:`~mvpose.keypoints2d.skeletons.JOINTS` order, NaN where unknown (e.g. an estimate
    projected into this camera): where it gives joints, the person nearest to it (mean distance over its
    confident joints) is picked, and ``method`` decides the other frames.
    """
    if method not in PICK_METHODS:
        raise KeypointError(f"unknown person pick method {method!r}; choose one of {', '.join(PICK_METHODS)}")
    people = camera.people
    n_frames, n_max = people.shape[:2]
    if reference is not None:
        reference = np.asarray(reference, dtype=np.float64)
        if reference.shape != (n_frames, len(JOINTS), 2):
            raise KeypointError(
                f"reference must have shape ({n_frames}, {len(JOINTS)}, 2) pixels, got {reference.shape}"
            )
    picked = np.full(n_frames, -1, dtype=np.int64)
    if n_max:
        present = np.arange(n_max)[None, :] < camera.n_people[:, None]
        size = np.where(present, _size_scores(people, min_confidence), -np.inf)
        joints = map_joints(people, skeleton) if reference is not None else None
        previous: np.ndarray | None = None
        for i in range(n_frames):
            n = int(camera.n_people[i])
            if n == 0:
                continue
            choice = -1
            if reference is not None and np.isfinite(reference[i]).any():
                d = _mean_distance(joints[i, :n], reference[i], min_confidence)
                if np.isfinite(d).any():
                    choice = int(np.argmin(d))
            if choice < 0 and method == "track" and previous is not None and n > 1:
                d = _mean_distance(people[i, :n], previous[:, :2], min_confidence)
                ok = previous[:, 2] >= min_confidence
                d = np.where(ok.any(), d, np.inf)
                if np.isfinite(d).any():
                    choice = int(np.argmin(d))
            if choice < 0:
                choice = int(np.argmax(size[i, :n]))
            picked[i] = choice
            previous = people[i, choice]
    keypoints = np.full((n_frames, skeleton.n_keypoints, 3), np.nan)
    keypoints[..., 2] = 0.0
    rows = np.flatnonzero(picked >= 0)
    keypoints[rows] = people[rows, picked[rows]]
    return SubjectKeypoints(keypoints, picked)


# -- writing --------------------------------------------------------------------------------------------------


def _number(v: float) -> float | int:
    return 0 if not math.isfinite(v) else round(float(v), 4)


def write_openpose_camera(
    folder: str | Path, camera: str, people_per_frame: Mapping[int, np.ndarray | Sequence[np.ndarray]]
) -> Path:
    """Write one camera's detections as ``folder/<camera>_json/<camera>_<frame:012d>_keypoints.json``.

    ``people_per_frame``: frame -> the people of that frame, an array (P, K, 3) of x, y (px), c
    (non-finite or c <= 0: written as OpenPose's 0, 0, 0; P = 0 writes ``"people": []``).  Returns the
    camera folder.
    """
    sub = Path(folder) / f"{camera}_json"
    sub.mkdir(parents=True, exist_ok=True)
    for frame, people in people_per_frame.items():
        arr = np.asarray(people, dtype=np.float64)
        persons = []
        for kp in arr.reshape(-1, *arr.shape[-2:]) if arr.size else ():
            kp = np.array(kp, dtype=np.float64)
            gone = ~np.isfinite(kp).all(axis=1) | (kp[:, 2] <= 0.0)
            kp[gone] = 0.0
            persons.append({"person_id": [-1], "pose_keypoints_2d": [_number(v) for v in kp.reshape(-1)]})
        doc = {"version": 1.3, "people": persons}
        (sub / f"{camera}_{int(frame):012d}_keypoints.json").write_text(json.dumps(doc), encoding="utf-8")
    return sub
