"""Saying when the footage defeats the pre-processing: a health record per frame (§3.3's outputs checked).

When segmentation fails (a light change the model cannot follow, texture and compression it takes for
motion, a camera knocked), a large share of the image turns foreground, the carved volume fills with
noise, and the blob that is picked is not a person.  The estimate would then run confidently on noise.
:func:`frame_health` measures, per frame, the share of each camera's image labelled foreground, the carved
volume, the number of blobs and the subject blob's volume, and names every value beyond its
:class:`HealthLimits`.  The library only records it (``FrameFeatures.health``); what to print, or whether to
skip a frame, is the caller's decision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HealthLimits:
    """Beyond these a frame's pre-processing is implausible.

    One person at 3-6 m fills 1-6 % of a camera's image and a few people carve well under 1 m³ with three
    cameras (the visual hull is larger than the bodies); a bystander, a train or an object add to that, noise
    adds far more.  ``max_foreground_fraction``: the median over the cameras of the share of the image that is
    foreground (an object in front of one camera can cover half its view; a segmentation that fails, fails in
    every camera); ``max_volume_m3``: all occupied voxels; ``max_blobs``: accepted blobs;
    ``subject_mass_m3``: the range of the subject blob's volume.
    """

    max_foreground_fraction: float = 0.25
    max_volume_m3: float = 4.0
    max_blobs: int = 20
    subject_mass_m3: tuple[float, float] = (0.02, 1.5)

    def median_foreground(self, fractions) -> float | None:
        """The median over the cameras with a signal of the foreground shares ``fractions`` (None: no camera)."""
        seen = [f for f in fractions if np.isfinite(f)]
        return float(np.median(seen)) if seen else None

    def segmentation_defeated(self, fractions, volume_m3: float, n_blobs: int) -> bool:
        """Whether the segmentation itself is beyond these limits: the median camera's foreground share, the
        carved volume or the blob count (the subject blob's size is not the segmentation's)."""
        median = self.median_foreground(fractions)
        return bool(
            (median is not None and median > self.max_foreground_fraction)
            or volume_m3 > self.max_volume_m3
            or n_blobs > self.max_blobs
        )


@dataclass(frozen=True)
class FrameHealth:
    """The pre-processing health of one frame: measurements and the reasons it is implausible (none: ``ok``).

    ``foreground_fraction`` per camera (NaN for a camera without signal), ``volume_m3`` of all occupied voxels,
    ``n_blobs`` accepted blobs, ``subject_mass_m3`` the selected blob's volume (None without a subject).
    """

    foreground_fraction: tuple[float, ...]
    volume_m3: float
    n_blobs: int
    subject_mass_m3: float | None
    reasons: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.reasons

    def to_record(self) -> dict:
        """A JSON-ready record (``ok``, ``reasons``, the measurements rounded)."""
        return {
            "ok": self.ok,
            "reasons": list(self.reasons),
            "foreground_fraction": [
                None if not np.isfinite(f) else round(float(f), 4) for f in self.foreground_fraction
            ],
            "volume_m3": round(float(self.volume_m3), 4),
            "n_blobs": int(self.n_blobs),
            "subject_mass_m3": None if self.subject_mass_m3 is None else round(float(self.subject_mass_m3), 4),
        }


def frame_health(
    segmentation: list[np.ndarray | None],
    occupancy: np.ndarray,
    voxel_size: float,
    blobs: list,
    subject,
    limits: HealthLimits | None = None,
    camera_names: list[str] | None = None,
) -> FrameHealth:
    """The :class:`FrameHealth` of one frame from its masks (None: no signal), occupancy, blobs and subject."""
    lim = limits or HealthLimits()
    names = camera_names or [f"camera {c}" for c in range(len(segmentation))]
    fractions = tuple(float("nan") if m is None else float(np.count_nonzero(m)) / m.size for m in segmentation)
    volume = float(np.count_nonzero(occupancy)) * voxel_size**3
    reasons = []
    median = lim.median_foreground(fractions)
    if median is not None and median > lim.max_foreground_fraction:
        each = ", ".join(f"{n} {100 * f:.0f} %" for n, f in zip(names, fractions, strict=True) if np.isfinite(f))
        reasons.append(
            f"{100 * median:.0f} % of the image is foreground in the median camera ({each}; at most "
            f"{100 * lim.max_foreground_fraction:.0f} % is plausible)"
        )
    if volume > lim.max_volume_m3:
        reasons.append(f"the carved volume is {volume:.2f} m³ (at most {lim.max_volume_m3:.1f} m³ is plausible)")
    if len(blobs) > lim.max_blobs:
        reasons.append(f"{len(blobs)} blobs (at most {lim.max_blobs} are plausible)")
    mass = None if subject is None else float(subject.mass_m3)
    lo, hi = lim.subject_mass_m3
    if mass is not None and not lo <= mass <= hi:
        reasons.append(f"the subject's blob is {mass:.3f} m³ (a person carves {lo}-{hi} m³)")
    return FrameHealth(fractions, volume, len(blobs), mass, tuple(reasons))
