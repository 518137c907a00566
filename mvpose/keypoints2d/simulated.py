"""Synthetic detections with a detector's errors: the ground truth projected, then noise, misses and swaps.

``mvpose simulate`` writes these beside a sequence (``[keypoints2d]`` of the
preset) so that what uses detections is tested against exact ground truth.
Per camera, frame and person, starting from the projection of the joints of
:func:`~mvpose.keypoints2d.synthetic.joints_from_keypoints` (lens distortion
included; hips from the torso, ears either side of the head centre):

* **noise**: a position error per joint and axis of standard deviation
  ``noise_px``, correlated over frames like a detector's jitter (a first-order
  autoregression with frame-to-frame correlation ``noise_correlation``, whose
  spread is ``noise_px`` in every frame);
* **misses**: each joint is absent (c = 0) with probability ``miss_rate``;
  a whole view has nobody in it (``"people": []``) with probability
  ``empty_rate``; joints behind the camera or outside the image are absent;
* **outliers**: each joint lands elsewhere with probability ``outlier_rate``,
  0.1-0.3 of the person's image size away, with a low confidence (0.05-0.4);
* **left/right swaps**: a view labels the person's left joints as right and
  the right as left in a share ``swap_rate`` of the views, in runs of
  ``swap_frames`` frames on average (a two-state Markov chain per camera and
  person whose stationary share is ``swap_rate``), as detectors do;
* **confidence**: the joints found get a confidence drawn from
  ``confidence`` = [low, high].

Everything is drawn from one generator, so a seed gives the same detections.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.keypoints2d.openpose_json import write_openpose_camera
from mvpose.keypoints2d.skeletons import LEFT_RIGHT, KeypointError, Skeleton, skeleton_by_name
from mvpose.keypoints2d.synthetic import joints_from_keypoints, project_joints_to_detections

#: The record of what was done to each view, written beside the camera folders.
ERRORS_FILE = "detector_errors.csv"


@dataclass(frozen=True)
class DetectorErrors:
    """The errors of a simulated detector (module docstring); rates are probabilities in [0, 1]."""

    noise_px: float = 3.0
    noise_correlation: float = 0.6
    miss_rate: float = 0.03
    empty_rate: float = 0.01
    outlier_rate: float = 0.01
    swap_rate: float = 0.05
    swap_frames: float = 5.0
    confidence: tuple[float, float] = (0.7, 1.0)

    def __post_init__(self) -> None:
        rates = {k: getattr(self, k) for k in ("noise_correlation", "miss_rate", "empty_rate", "outlier_rate")}
        rates["swap_rate"] = self.swap_rate
        bad = {k: v for k, v in rates.items() if not 0.0 <= v <= 1.0}
        if bad:
            raise KeypointError(f"detector errors: {bad} must lie in [0, 1]")
        if self.swap_rate >= 1.0:
            raise KeypointError("detector errors: swap_rate must be below 1 (every view swapped is no error)")
        if not self.noise_px >= 0.0:
            raise KeypointError(f"detector errors: noise_px must be >= 0, got {self.noise_px}")
        if not self.swap_frames >= 1.0:
            raise KeypointError(f"detector errors: swap_frames must be >= 1, got {self.swap_frames}")
        lo, hi = self.confidence
        if not 0.0 < lo <= hi <= 1.0:
            raise KeypointError(
                f"detector errors: confidence must be [low, high] with 0 < low <= high <= 1, got {lo, hi}"
            )


@dataclass(frozen=True, eq=False)
class SimulatedDetections:
    """Per camera: ``people`` (F, P, K, 3) x, y (px), c, NaN and c = 0 where absent; ``empty`` (F,) bool:
    the view has nobody in it; ``swapped`` (F, P) bool: the view labels that person's left and right
    the wrong way round; ``outliers`` (F, P, K) bool; ``missed`` (F, P, K) bool: dropped by the miss rate
    (not counting joints out of view)."""

    camera: str
    people: np.ndarray
    empty: np.ndarray
    swapped: np.ndarray
    outliers: np.ndarray
    missed: np.ndarray


def swap_permutation(skeleton: Skeleton) -> np.ndarray:
    """Keypoint permutation that exchanges the skeleton's left and right joints (those of :data:`LEFT_RIGHT`)."""
    perm = np.arange(skeleton.n_keypoints)
    for left, right in LEFT_RIGHT.items():
        i, j = skeleton.index(left), skeleton.index(right)
        if i is not None and j is not None:
            perm[i], perm[j] = j, i
    return perm


def _swap_runs(n_frames: int, rate: float, mean_run: float, rng: np.random.Generator) -> np.ndarray:
    """(n_frames,) bool from a two-state Markov chain with stationary share ``rate`` and mean run ``mean_run``."""
    out = np.zeros(n_frames, dtype=np.bool_)
    if rate <= 0.0 or n_frames == 0:
        return out
    leave = 1.0 / mean_run
    enter = min(1.0, rate * leave / (1.0 - rate))
    u = rng.random(n_frames)
    state = bool(u[0] < rate)
    for f in range(n_frames):
        if f:
            state = (u[f] >= leave) if state else (u[f] < enter)
        out[f] = state
    return out


def _ar1_noise(shape: tuple[int, ...], sigma: float, rho: float, rng: np.random.Generator) -> np.ndarray:
    """Noise (F, ...) with spread ``sigma`` in every frame and correlation ``rho`` from frame to frame."""
    white = rng.normal(0.0, sigma, shape)
    if rho <= 0.0 or shape[0] < 2:
        return white
    out = np.empty(shape)
    out[0] = white[0]
    k = np.sqrt(1.0 - rho * rho)
    for f in range(1, shape[0]):
        out[f] = rho * out[f - 1] + k * white[f]
    return out


def simulate_detections(
    cameras: Sequence[PinholeCamera],
    keypoints: np.ndarray,
    skeleton: str | Skeleton = "BLAZEPOSE",
    errors: DetectorErrors | None = None,
    *,
    rng: np.random.Generator | None = None,
    blank: np.ndarray | None = None,
) -> list[SimulatedDetections]:
    """The detections of a simulated detector (module docstring) of the people of ``keypoints``.

    ``keypoints``: (F, P, 8, 3) the keypoints B of each frame and person (world metres, pose-table order);
    ``blank``: optional (F, C) bool, views with nothing to see (a blacked-out camera): nobody detected.
    Returns one :class:`SimulatedDetections` per camera, in the order of ``cameras``.
    """
    skel = skeleton_by_name(skeleton) if isinstance(skeleton, str) else skeleton
    errors = errors or DetectorErrors()
    rng = rng or np.random.default_rng(0)
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim != 4 or kp.shape[2:] != (8, 3):
        raise KeypointError(f"keypoints must have shape (F, P, 8, 3), got {kp.shape}")
    n_frames, n_people = kp.shape[:2]
    if blank is not None:
        blank = np.asarray(blank, dtype=np.bool_)
        if blank.shape != (n_frames, len(cameras)):
            raise KeypointError(f"blank must have shape ({n_frames}, {len(cameras)}), got {blank.shape}")
    joints = joints_from_keypoints(kp.reshape(-1, 8, 3))
    exact = project_joints_to_detections(cameras, joints, skel, confidence=1.0)
    perm = swap_permutation(skel)
    lo, hi = errors.confidence
    out = []
    for c, cam in enumerate(cameras):
        det = exact[c].reshape(n_frames, n_people, skel.n_keypoints, 3).copy()
        found = det[..., 2] > 0.0
        noise = _ar1_noise(det[..., :2].shape, errors.noise_px, errors.noise_correlation, rng)
        xy = det[..., :2] + noise
        # Outliers: a gross error of 0.1-0.3 of the person's size in the image, in any direction.
        size = np.zeros((n_frames, n_people))
        for f in range(n_frames):
            for p in range(n_people):
                pts = det[f, p, found[f, p], :2]
                if len(pts) >= 2:
                    size[f, p] = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
        outlier = found & (rng.random(found.shape) < errors.outlier_rate)
        angle = rng.uniform(0.0, 2.0 * np.pi, found.shape)
        reach = rng.uniform(0.1, 0.3, found.shape) * size[..., None]
        shift = np.stack([np.cos(angle), np.sin(angle)], axis=-1) * reach[..., None]
        xy = np.where(outlier[..., None], det[..., :2] + shift, xy)
        conf = np.where(outlier, rng.uniform(0.05, 0.4, found.shape), rng.uniform(lo, hi, found.shape))
        missed = found & (rng.random(found.shape) < errors.miss_rate)
        inside = cam.in_image(np.nan_to_num(xy, nan=-1e9).reshape(-1, 2)).reshape(found.shape)
        keep = found & ~missed & inside
        det[..., :2] = np.where(keep[..., None], xy, np.nan)
        det[..., 2] = np.where(keep, conf, 0.0)
        outlier &= keep
        swapped = np.stack(
            [_swap_runs(n_frames, errors.swap_rate, errors.swap_frames, rng) for _ in range(n_people)], axis=1
        ).reshape(n_frames, n_people)
        det[swapped] = det[swapped][:, perm]
        outlier[swapped] = outlier[swapped][:, perm]
        missed[swapped] = missed[swapped][:, perm]
        empty = rng.random(n_frames) < errors.empty_rate
        if blank is not None:
            empty |= blank[:, c]
        empty |= ~(det[..., 2] > 0.0).any(axis=(1, 2))
        out.append(SimulatedDetections(cam.name, det, empty, swapped & ~empty[:, None], outlier, missed))
    return out


def write_simulated_detections(folder: str | Path, detections: Sequence[SimulatedDetections]) -> Path:
    """Write detections as ``folder/<camera>_json/<camera>_<frame:012d>_keypoints.json`` (OpenPose's layout,
    one file per frame, ``"people": []`` where the view is empty; a person with no joint found is left out)
    and ``folder/detector_errors.csv`` (per camera, frame and person: swapped, outlier and missed joints)."""
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    rows = []
    for d in detections:
        per_frame = {}
        for f in range(d.people.shape[0]):
            if d.empty[f]:
                per_frame[f] = np.zeros((0, *d.people.shape[2:]))
                continue
            seen = (d.people[f, :, :, 2] > 0.0).any(axis=1)
            per_frame[f] = d.people[f, seen]
            for p in np.flatnonzero(seen):
                rows.append(
                    (d.camera, f, int(p), int(d.swapped[f, p]), int(d.outliers[f, p].sum()), int(d.missed[f, p].sum()))
                )
        write_openpose_camera(root, d.camera, per_frame)
    with (root / ERRORS_FILE).open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(("camera", "frame", "person", "swapped", "outliers", "missed"))
        w.writerows(rows)
    return root
