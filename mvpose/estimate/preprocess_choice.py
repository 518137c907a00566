"""Which pre-processing a run uses: the plain §3.3 models, or the robust ones where the footage defeats them.

The plain pre-processing (Zivkovic's mixture started from the empty-scene plates, §3.3) is what the paper
runs and what platform-12, the demo and the real trial are measured with.  On footage whose plates do not
match its frames (lossy video against lossless plates, fine high-contrast texture, a gain step) it labels a
third of every image foreground, the carved volume fills with noise and the chosen blob is not the subject;
the robust table (:data:`~mvpose.estimate.estimate_config.ROBUST_SETTINGS`, docs/complex_environments.md)
holds up there but costs a little on clean footage.  So a run with plates and the plain settings first
pre-processes its first ``robust_probe_frames`` frames; when in most of them the segmentation is defeated by
their health record (:mod:`mvpose.preprocess.frame_health`: foreground share, carved volume or blob count; the
subject's size alone does not count) the run uses the robust table instead.  Otherwise the probe's
pre-processor carries on into the run with those frames already done
(:meth:`~mvpose.preprocess.foreground_features.Preprocessor.process_ahead`), so a run on clean footage gives
exactly what it gave without the probe, and pays nothing for it.

Without plates the background is learned from the clip (two-pass model): its health records look plausible
even where it fails, and the robust table does not rescue it there (docs/complex_environments.md), so there
is no probe.  Nor when any robust setting is already chosen, or with ``robust_fallback = false``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from mvpose.estimate.estimate_config import ROBUST_SETTINGS, PreprocessConfig
from mvpose.preprocess.frame_health import FrameHealth, HealthLimits


class RobustPreprocessWarning(UserWarning):
    """The plain pre-processing found the footage implausible and the run switched to the robust settings."""


@dataclass(frozen=True)
class PreprocessChoice:
    """The pre-processing a run uses and why.

    config : the [preprocess] settings the run uses; switched : True when they are the robust table the probe
    chose instead of the given plain ones; probed_frames : the frames the plain pre-processing was tried on
    (empty: no probe); implausible : per probed frame, the health record's reasons (empty tuple: plausible);
    seconds : the probe's time (s), the plain pre-processor's set-up included.
    """

    config: PreprocessConfig
    switched: bool = False
    probed_frames: tuple[int, ...] = ()
    implausible: tuple[tuple[str, ...], ...] = ()
    seconds: float = 0.0
    preprocessor: object | None = field(default=None, repr=False, compare=False)

    @property
    def n_implausible(self) -> int:
        return sum(1 for r in self.implausible if r)

    def to_record(self) -> dict:
        """run.json's ``preprocess_choice``."""
        return {
            "settings": "robust" if self.switched else ("plain" if self.config.is_plain() else "given"),
            "switched_to_robust": bool(self.switched),
            "probed_frames": [int(f) for f in self.probed_frames],
            "implausible_probe_frames": [
                int(f) for f, r in zip(self.probed_frames, self.implausible, strict=True) if r
            ],
            "reasons": list(next((r for r in self.implausible if r), ())),  # the first implausible frame's
            "probe_seconds": round(float(self.seconds), 3),
        }

    def message(self) -> str:
        """What a user reads when the run switched (empty when it did not)."""
        if not self.switched:
            return ""
        first = next(r for r in self.implausible if r)
        keys = ", ".join(f"{k} = {str(v).lower()}" for k, v in ROBUST_SETTINGS.items())
        return (
            f"the plain pre-processing found {self.n_implausible} of the first {len(self.probed_frames)} frames "
            f"implausible ({first[0]}); this run uses the robust settings for footage the plates do not match "
            f"(docs/complex_environments.md: {keys}). Set [preprocess] robust_fallback = false to keep the plain "
            "settings."
        )


def segmentation_defeated(health: FrameHealth, limits: HealthLimits) -> bool:
    """Whether a frame's health record shows the segmentation itself defeated: too much of the image foreground
    in the median camera, too much carved, too many blobs.  A subject blob of implausible size alone does not
    count (a subject entering the view, or far away, carves little on clean footage too)."""
    return limits.segmentation_defeated(health.foreground_fraction, health.volume_m3, health.n_blobs)


def choose_preprocessing(
    config: PreprocessConfig,
    sequence,
    library_scale: float,
    *,
    use_plates: bool | None = None,
    n_threads: int = 1,
) -> PreprocessChoice:
    """The pre-processing for a run on ``sequence`` (an opened :class:`~mvpose.sequence.Sequence`, its frame
    range the run's) given the [preprocess] settings ``config``.

    Probes (see the module) when ``config.robust_fallback`` is on, ``config`` is plain and the plates are used
    (every camera has one and ``use_plates`` is not False).  When the plain settings stay, the returned
    ``preprocessor`` holds the probed frames already processed (None otherwise: the caller builds one from
    ``config``).
    """
    if not config.robust_fallback or not config.is_plain() or use_plates is False:
        return PreprocessChoice(config)
    plates = sequence.background_plates
    if not all(plates[name] is not None for name in sequence.camera_names):
        return PreprocessChoice(config)
    frames = list(sequence.frames)[: int(config.robust_probe_frames)]
    if not frames:
        return PreprocessChoice(config)
    t = time.perf_counter()
    plain = config.preprocessor(sequence, library_scale, use_plates=use_plates, n_threads=n_threads)
    results = plain.process_ahead((f, sequence.read_frame(f)) for f in frames)
    limits = config.health_limits()
    implausible = tuple(
        tuple(ff.health.reasons) if ff.health is not None and segmentation_defeated(ff.health, limits) else ()
        for ff in results
    )
    seconds = time.perf_counter() - t
    n_bad = sum(1 for r in implausible if r)
    if 2 * n_bad > len(frames):
        return PreprocessChoice(config.robust(), True, tuple(frames), implausible, seconds)
    return PreprocessChoice(config, False, tuple(frames), implausible, seconds, plain)
