"""Motion clips: poses π, roots x and leg points over time, and their resampling.

A :class:`MotionClip` is what drives a synthetic subject: per frame the 13
joint angles of eq. 3 (radians), the root x (torso centre, world metres, +Z
up) and, for the legs the upper-body model lacks, four world points per leg
(hip, knee, ankle, toe; left leg first).  Angles may leave [-π, π]: the torso
yaw ψt is kept continuous over time (unwrapped), so two full turns read as a
ramp of 4π.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mvpose.body.body_model import N_ANGLES

LEG_POINT_NAMES: tuple[str, ...] = ("hip", "knee", "ankle", "toe")


@dataclass(frozen=True, eq=False)
class MotionClip:
    """A motion at a fixed frame rate.

    frame_rate : frames per second.
    poses : (F, 13) float64, π per frame (eq. 3 order, radians; ψt unwrapped).
    roots : (F, 3) float64, torso centre x per frame (world, m).
    legs : (F, 2, 4, 3) float64, per leg (left, right) the hip, knee, ankle and
        toe points (world, m).
    source : where the motion came from (a BVH path, or ``procedural:seed=...``).
    """

    frame_rate: float
    poses: np.ndarray
    roots: np.ndarray
    legs: np.ndarray
    source: str

    def __post_init__(self):
        n = self.poses.shape[0] if self.poses.ndim == 2 else -1
        if self.poses.shape != (n, N_ANGLES):
            raise ValueError(f"poses must be (F, 13), got {self.poses.shape} ({self.source})")
        if self.roots.shape != (n, 3) or self.legs.shape != (n, 2, 4, 3):
            raise ValueError(
                f"roots (F,3) and legs (F,2,4,3) must match {n} poses; got "
                f"{self.roots.shape}, {self.legs.shape} ({self.source})"
            )
        if not self.frame_rate > 0:
            raise ValueError(f"frame_rate must be > 0, got {self.frame_rate}")

    @property
    def n_frames(self) -> int:
        return int(self.poses.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame (s)."""
        return (self.n_frames - 1) / self.frame_rate

    @property
    def times(self) -> np.ndarray:
        """(F,) time of each frame (s), starting at 0."""
        return np.arange(self.n_frames) / self.frame_rate


def _interp(t_new: np.ndarray, t_old: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Linear interpolation of values (F, ...) along axis 0."""
    flat = values.reshape(values.shape[0], -1)
    i = np.clip(np.searchsorted(t_old, t_new, side="right") - 1, 0, max(len(t_old) - 2, 0))
    if len(t_old) == 1:
        return np.repeat(values[:1], len(t_new), axis=0)
    w = ((t_new - t_old[i]) / (t_old[i + 1] - t_old[i]))[:, None]
    out = flat[i] * (1.0 - w) + flat[i + 1] * w
    return out.reshape((len(t_new), *values.shape[1:]))


def resample(clip: MotionClip, frame_rate: float) -> MotionClip:
    """The clip at another frame rate, over the same time span (frames at k / frame_rate).

    Positions (roots, legs) are interpolated linearly; angles are unwrapped
    over time first (so a torso turn through ±180° stays continuous) and then
    interpolated linearly, which for these Euler angles is the per-angle
    analogue of slerp.  Per-frame extras of subclasses with shape (F, ...)
    are interpolated linearly too.
    """
    if not frame_rate > 0:
        raise ValueError(f"frame_rate must be > 0, got {frame_rate}")
    t_old = clip.times
    n_new = int(np.floor(clip.duration_s * frame_rate + 1e-9)) + 1
    t_new = np.arange(n_new) / frame_rate
    changes = {
        "frame_rate": float(frame_rate),
        "poses": _interp(t_new, t_old, np.unwrap(clip.poses, axis=0)),
        "roots": _interp(t_new, t_old, clip.roots),
        "legs": _interp(t_new, t_old, clip.legs),
    }
    base = {f.name for f in dataclasses.fields(MotionClip)}
    for f in dataclasses.fields(clip):
        value = getattr(clip, f.name)
        if f.name in base or not isinstance(value, np.ndarray):
            continue
        if value.ndim >= 1 and value.shape[0] == clip.n_frames:
            changes[f.name] = _interp(t_new, t_old, value.astype(np.float64))
    return dataclasses.replace(clip, **changes)
