"""Per-camera foreground segmentation by background modelling (§3.3, Zivkovic 2004).

Each camera gets a :class:`BackgroundModel`: Zivkovic's adaptive Gaussian
mixture (:mod:`mvpose.preprocess.gaussian_mixture`, the model of OpenCV's
``BackgroundSubtractorMOG2`` in one sweep per frame) with shadow detection on
(shadow pixels are *not* foreground), initialised by feeding it an empty-scene
plate and adapting online.  The plate is either the sequence's
``background/<camera>.png`` or, when there is none (the subject is
in view in every frame), a plate learned from the clip by the two-pass model
of :mod:`mvpose.preprocess.clip_background`.  For complex environments (texture, lossy video, gain changes,
camouflage) the steps of :mod:`mvpose.preprocess.robust_background` work around the mixture, each switched
by a :class:`SegmentationConfig` field and off by default.

Work happens at a processing resolution (longest side about ``max_side``
pixels): frames are reduced with ``cv2.resize`` (``INTER_AREA``) and the
matching camera is ``PinholeCamera.scaled(factor)`` (same pixel-centre rule),
so everything stays addressable in full-resolution pixels through the factor.
Before the mixture sees a frame its global brightness is matched to the plate
(median intensity ratio over a fixed pixel sample), so a lighting step does not
turn the whole image into foreground.  Morphology: opening removes speckle,
closing fills small holes, a final dilation grows the mask slightly; kernel
sizes scale with the image (given in pixels at a 640-pixel longest side).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import SequenceError
from mvpose.preprocess._carving_kernels import DISPUTED
from mvpose.preprocess.gaussian_mixture import GaussianMixtureBackground, MixtureParameters
from mvpose.preprocess.processing_resolution import processing_camera, processing_factor, reduce_image
from mvpose.preprocess.robust_background import (
    channel_gains,
    deviation_scale,
    drop_small_regions,
    false_shadows,
    learn_with_plates,
    noise_levels,
    normalise,
    smooth,
    trim_blur_rim,
    trusted_sample,
)
from mvpose.preprocess.unseen_background import refine_unseen
from mvpose.thread_jobs import ThreadMap, map_cameras


@dataclass(frozen=True)
class SegmentationConfig:
    """Settings of the per-camera foreground segmentation (pixel sizes are at a 640-px longest side)."""

    max_side: int = 640
    history: int = 500
    var_threshold: float = 16.0
    shadow_threshold: float = 0.5
    learning_rate: float = 0.002
    plate_feeds: int = 30
    plate_noise: float = 2.0
    gain_compensation: bool = True
    open_px: int = 1
    close_px: int = 3
    dilate_px: int = 1
    seed: int = 0
    #: Label the pixels a learned plate never saw by a per-frame graph cut on colour
    #: (:mod:`mvpose.preprocess.unseen_background`) instead of by their difference to the fill.
    refine_unseen: bool = True
    #: Longest image side (px) at which that graph cut runs (never above the processing size), its
    #: iterations, and the margin of seen pixels around the unseen ones (px at a 640-px longest side).
    unseen_long_side_px: int = 320
    unseen_iterations: int = 1
    unseen_margin_px: int = 12
    #: Mark what the cut rejects as disputed (carving keeps a voxel fewer than half of the cameras doubt)
    #: instead of background.  Off: on the real trial a ghost beside the subject, rejected by the cut in
    #: only some cameras, then survived carving and the model went back to it (frame 0).
    unseen_disputed: bool = False
    #: Complex environments (mvpose.preprocess.robust_background, docs/complex_environments.md).  With plates,
    #: learn the background from the clip too (the two-pass model) and keep the plate only where the clip never
    #: shows the scene.
    clip_plates: bool = False
    #: Per-pixel noise learned from the clip; each frame's deviation from the background is scaled by
    #: min(1, noise_reference / noise) before the mixture (grey levels per channel; ``noise_quantile`` the
    #: residual quantile the noise is read from).
    noise_model: bool = False
    noise_reference: float = 2.5
    noise_quantile: float = 0.9
    #: Each frame's per-channel gain from pixels the mixture labelled background in the previous frame (mid grey,
    #: low noise), instead of the grey median over a fixed sample of plate pixels (``gain_compensation``).
    trusted_gain: bool = False
    #: Frames and plates blurred by a Gaussian of this many pixels (of the processing image: noise is per pixel)
    #: before the mixture, with ``noise_model``: fine texture and compression noise average out, a subject's
    #: difference stays.
    smooth_px: float = 0.0
    #: A pixel the mixture takes for shadow whose texture the frame does not keep (normalised cross-correlation
    #: with the background below 0.5 over 7 x 7 px) is foreground: clothes the colour of the floor are no shadow.
    shadow_texture: bool = False
    #: Foreground regions (8-connected) smaller than this many pixels (at a 640-px longest side) are dropped after
    #: the opening: the speckle that texture and compression leave; 0 keeps them all.
    min_region_px: int = 0
    #: A region smaller than ``min_region_px`` within this many pixels (at a 640-px longest side) of a larger one
    #: is kept: a part of the subject cut off by a gap (a head over a neck taken for shadow), not speckle.
    min_region_keep_near_px: int = 0
    #: What the mixture still calls shadow is marked DISPUTED (128) instead of background: carving keeps a voxel
    #: that fewer than half of its cameras doubt, so a person the mixture takes for a shadow in one view survives,
    #: a floor shadow (doubted by every camera) does not.
    shadow_disputed: bool = False
    #: With ``smooth_px`` > 0: the mask's pixels within round(smooth_px) + 1 px (at a 640-px longest side) of the
    #: background that the unblurred frame shows as the sharp plate (largest channel difference below
    #: ``rim_noise_factor`` times the pixel's noise, at least ``noise_reference``) are background: the rim the
    #: blur adds round every silhouette (:func:`~mvpose.preprocess.robust_background.trim_blur_rim`).
    trim_rim: bool = False
    rim_noise_factor: float = 4.0


def _disc(radius_px: float) -> np.ndarray | None:
    r = round(radius_px)
    if r < 1:
        return None
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


#: A frame whose sampled grey levels span fewer than this many levels carries no picture (a dropout).
BLANK_SPAN_LEVELS = 6


def is_blank(image: np.ndarray) -> bool:
    """True for a frame without signal: its grey levels (every 8th pixel) span < BLANK_SPAN_LEVELS levels."""
    sample = np.asarray(image)[::8, ::8]
    return int(sample.max()) - int(sample.min()) < BLANK_SPAN_LEVELS


class BackgroundModel:
    """Foreground segmentation of one camera at its processing resolution.

    ``plate`` : BGR uint8 empty-scene image at the processing size (``camera.size``).
    ``unseen`` : optional bool mask (processing size) of plate pixels that are a guess (a plate learned
    from the clip where the subject always stood); they are labelled by colour in each frame.
    ``noise`` : optional (H, W) per-pixel noise (grey levels per channel) learned from the clip
    (:func:`~mvpose.preprocess.robust_background.noise_levels`); with ``noise_model`` each frame's deviation from
    the plate is scaled by min(1, noise_reference / noise) before the mixture.
    :meth:`foreground` takes a full-resolution (or already reduced) BGR frame
    and returns the uint8 mask (255 = foreground) at the processing size.
    """

    def __init__(
        self,
        camera: PinholeCamera,
        plate: np.ndarray,
        config: SegmentationConfig | None = None,
        unseen: np.ndarray | None = None,
        *,
        feed: bool = True,
        noise: np.ndarray | None = None,
        texture_plate: np.ndarray | None = None,
    ):
        cfg = config or SegmentationConfig()
        self.config = cfg
        self.camera = camera
        w, h = camera.size
        if plate.shape != (h, w, 3) or plate.dtype != np.uint8:
            raise SequenceError(
                f"camera {camera.name}: the background plate must be a {w}x{h} BGR uint8 image, "
                f"got {plate.shape} {plate.dtype}"
            )
        self.plate = np.ascontiguousarray(plate)
        if unseen is not None and unseen.shape != (h, w):
            raise SequenceError(f"camera {camera.name}: the unseen mask must be {w}x{h}, got {unseen.shape}")
        self.unseen = None if unseen is None or not unseen.any() or unseen.all() else unseen.astype(bool)
        self._unseen_scale = min(1.0, cfg.unseen_long_side_px / max(w, h))
        self._unseen_margin = round(cfg.unseen_margin_px * max(w, h) / 640.0)
        self.mixture = GaussianMixtureBackground(
            (w, h),
            MixtureParameters(
                history=cfg.history, var_threshold=cfg.var_threshold, shadow_threshold=cfg.shadow_threshold
            ),
        )
        k = max(w, h) / 640.0
        self._open = _disc(cfg.open_px * k)
        self._close = _disc(cfg.close_px * k)
        self._dilate = _disc(cfg.dilate_px * k)
        self._min_region = round(cfg.min_region_px * k * k)
        self._min_region_near = round(cfg.min_region_keep_near_px * k)
        self._texture_window = max(3, round(7 * k)) | 1
        self._rim_reach = round((round(cfg.smooth_px) + 1) * k) if cfg.trim_rim and cfg.smooth_px > 0 else 0
        if texture_plate is not None and texture_plate.shape != (h, w, 3):
            raise SequenceError(f"camera {camera.name}: the texture plate must be {w}x{h}, got {texture_plate.shape}")
        #: The sharp plate the shadow texture test compares with (the plate itself when none is given).
        self.texture_plate = self.plate if texture_plate is None else np.ascontiguousarray(texture_plate, np.uint8)
        self._sample = np.zeros(0, np.intp)  # the gain compensation's pixels, drawn when the plate is fed
        self._plate_grey = np.zeros(0, np.float32)
        if noise is not None and noise.shape != (h, w):
            raise SequenceError(f"camera {camera.name}: the noise map must be {w}x{h}, got {noise.shape}")
        self.noise = None if noise is None else np.ascontiguousarray(noise, np.float32)
        #: Per-pixel factor on the deviation from the plate (noise model), None without one.
        self.deviation_scale = (
            deviation_scale(self.noise, cfg.noise_reference) if cfg.noise_model and self.noise is not None else None
        )
        #: Grey levels below which a rim pixel's unblurred difference from the sharp plate is the background's.
        self._rim_threshold: np.ndarray | float = cfg.rim_noise_factor * cfg.noise_reference
        if self.noise is not None:
            self._rim_threshold = cfg.rim_noise_factor * np.maximum(
                np.nan_to_num(self.noise, nan=0.0), cfg.noise_reference
            )
        #: Gain-sample pixels the mixture labelled background in the last frame (None: before the first frame).
        self._trusted: np.ndarray | None = None
        self._in_spans: np.ndarray | None = None
        #: The per-channel gain the last frame was divided by.
        self.last_gain = np.ones(3)
        if feed:
            feed_plates([self])

    def _draw_gain_sample(self, rng: np.random.Generator) -> None:
        """The fixed pixel sample of the gain compensation (up to 4 000 plate pixels of mid grey levels)."""
        if self.config.trusted_gain:
            self._sample = trusted_sample(self.plate, self.noise, rng)
            return
        grey = cv2.cvtColor(self.plate, cv2.COLOR_BGR2GRAY).ravel()
        idx = rng.choice(grey.size, size=min(grey.size, 4000), replace=False)
        self._sample = idx[(grey[idx] > 20) & (grey[idx] < 235)]
        self._plate_grey = grey[self._sample].astype(np.float32)

    @property
    def morphology_reach_px(self) -> int:
        """How far (px, in rows or columns) a mixture label can move a pixel of :meth:`foreground`'s mask:
        opening and closing each erode and dilate once, then the final dilation."""
        r = [0 if k is None else k.shape[0] // 2 for k in (self._open, self._close, self._dilate)]
        return 2 * r[0] + 2 * r[1] + r[2]

    def restrict_to(self, read: np.ndarray | None) -> None:
        """Segment only what decides the mask's pixels ``read`` (H, W) (non-zero: read downstream).

        The mixture then models the pixels within :attr:`morphology_reach_px` of them (as row spans) and
        labels the rest background: the mask at ``read`` is the one a whole-image segmentation gives, and
        the pixels nobody reads cost nothing.  A model with unseen plate pixels keeps the whole image (their
        graph cut reads a region around them).  ``None`` segments the whole image again.
        """
        if read is None or self.unseen is not None:
            self.mixture.restrict(None)
            self._in_spans = None
            return
        w, h = self.camera.size
        if read.shape != (h, w):
            raise ValueError(f"camera {self.camera.name}: the read mask must be {w}x{h}, got {read.shape}")
        reach = self.morphology_reach_px + 1
        grown = cv2.dilate((read != 0).astype(np.uint8), np.ones((2 * reach + 1, 2 * reach + 1), np.uint8))
        rows = grown.any(axis=1)
        spans = np.zeros((h, 2), np.int64)
        spans[rows, 0] = grown[rows].argmax(axis=1)
        spans[rows, 1] = w - grown[rows, ::-1].argmax(axis=1)
        self.mixture.restrict(spans)
        # Only pixels the mixture models can be trusted by their label (the others are labelled 0 unseen).
        y, x = np.divmod(self._sample, w)
        inside = (x >= spans[y, 0]) & (x < spans[y, 1])
        self._in_spans = inside if inside.sum() >= 200 else None

    def _compensate(self, frame: np.ndarray) -> np.ndarray:
        cfg = self.config
        if cfg.trusted_gain or self.deviation_scale is not None:
            gain = np.ones(3)
            if cfg.trusted_gain and len(self._sample):
                use = self._sample
                if self._trusted is not None and self._trusted.sum() >= 200:
                    use = self._sample[self._trusted]
                gain = channel_gains(frame, self.plate, use)
            elif cfg.gain_compensation and len(self._sample) >= 50:
                grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).ravel()[self._sample].astype(np.float32)
                g = float(np.median(grey / self._plate_grey))
                gain[:] = g if 0.2 < g < 5.0 else 1.0
            self.last_gain = gain
            return normalise(frame, gain, self.plate, self.deviation_scale)
        if not cfg.gain_compensation or len(self._sample) < 50:
            return frame
        grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).ravel()[self._sample].astype(np.float32)
        gain = float(np.median(grey / self._plate_grey))
        if not 0.2 < gain < 5.0 or abs(gain - 1.0) < 0.02:
            return frame
        return cv2.convertScaleAbs(frame, alpha=1.0 / gain)

    def _mixture(self, small: np.ndarray, learn: bool, protect: np.ndarray | None) -> np.ndarray:
        """Mixture label image (0 background, 127 shadow, 255 foreground) of the reduced, gain-compensated frame.

        ``protect`` : uint8 mask at the processing size of pixels the model must not learn (where the subject
        is): they are labelled from the frame but learned from the model's own background image, so a subject
        who stands still is not absorbed into the background (the mixture absorbs a static foreground after
        about 0.1 / learning_rate frames: 50 frames, 2.5 s at 20 Hz); the other pixels are labelled and
        learned in one update, as by a plain MOG2 ``apply``.  One sweep over the mixture
        (:meth:`GaussianMixtureBackground.apply`).
        """
        rate = self.config.learning_rate if learn else 0.0
        return self.mixture.apply(small, learning_rate=rate, protect=protect if learn else None)

    def foreground(self, frame: np.ndarray, learn: bool = True, protect: np.ndarray | None = None) -> np.ndarray:
        """uint8 mask (255 = foreground, shadows excluded) after opening, closing and dilation.

        ``protect`` : pixels the mixture must not learn this frame (the subject; see :meth:`_mixture`).

        Between closing and dilation the plate's unseen pixels, if any, are relabelled by colour
        (:func:`~mvpose.preprocess.unseen_background.refine_unseen`); with ``unseen_disputed`` those it
        calls background although they differ from the plate get the value ``DISPUTED`` (128, see
        :func:`mvpose.preprocess._carving_kernels.carve`).
        """
        cfg = self.config
        raw = reduce_image(frame, self.camera)
        small = smooth(raw, cfg.smooth_px) if cfg.noise_model and cfg.smooth_px > 0 else raw
        small = self._compensate(small)
        fg = self._mixture(small, learn, protect)
        if cfg.trusted_gain and len(self._sample):
            trusted = fg.reshape(-1)[self._sample] == 0
            self._trusted = trusted if self._in_spans is None else trusted & self._in_spans
        shadow = None
        if cfg.shadow_texture or cfg.shadow_disputed:
            shadow = fg == self.mixture.params.shadow_value
        if cfg.shadow_texture:
            # Texture is compared unsmoothed, against the sharp plate (the correlation ignores the gain).
            wrong = false_shadows(raw, self.texture_plate, shadow, window_px=self._texture_window)
            fg[wrong] = 255
            shadow &= ~wrong
        mask = np.where(fg == 255, np.uint8(255), np.uint8(0))
        if self._open is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open)
        if self._min_region > 0:
            mask = drop_small_regions(mask, self._min_region, self._min_region_near)
        if self._close is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._close)
        if self._rim_reach > 0 and small is not raw:
            mask = trim_blur_rim(mask, raw, self.texture_plate, self.last_gain, self._rim_reach, self._rim_threshold)
        if self.unseen is not None and self.config.refine_unseen:
            mask = refine_unseen(
                small,
                mask,
                self.unseen,
                self._unseen_scale,
                self.config.unseen_iterations,
                self._unseen_margin,
                mark_disputed=self.config.unseen_disputed,
            )
        if self._dilate is not None:
            mask = cv2.dilate(mask, self._dilate)
        if cfg.shadow_disputed and shadow is not None:
            mask[shadow & (mask == 0)] = DISPUTED
        return mask


def feed_plates(models: list[BackgroundModel], n_threads: int = 1) -> None:
    """Initialise each model's mixture from its plate: ``plate_feeds`` copies with Gaussian noise of
    ``plate_noise`` grey levels, learned at OpenCV's automatic rate; then its gain compensation's pixel sample.

    Every model's noise comes from a generator seeded by its configuration's ``seed``, so models whose plates
    have one shape (and the same seed, noise and feed count) draw the same noise: it is drawn once per shape
    and feed and given to each of them, on up to ``n_threads`` threads (the mixture's kernel releases the
    GIL).  Each model ends as if fed alone (tested); the noise is most of the cost (83 M samples for three
    640 × 480 cameras).
    """
    groups: dict[tuple, list[BackgroundModel]] = {}
    for m in models:
        c = m.config
        groups.setdefault((m.plate.shape, c.seed, c.plate_noise, c.plate_feeds), []).append(m)
    for (shape, seed, sigma, feeds), group in groups.items():
        rng = np.random.default_rng(seed)
        bases = [m.plate.astype(np.float32) for m in group]
        for _ in range(feeds):
            noise = rng.normal(0.0, sigma, shape).astype(np.float32)

            def one(i, noise=noise, bases=bases, group=group):
                noisy = bases[i] + noise
                group[i].mixture.apply(np.clip(noisy, 0, 255).astype(np.uint8), learning_rate=-1.0)

            map_cameras(one, len(group), n_threads)
        state = rng.bit_generator.state
        for m in group:  # each model continues from the generator's state after its feeds
            own = np.random.default_rng(seed)
            own.bit_generator.state = state
            m._draw_gain_sample(own)


def _build_models(jobs, config: SegmentationConfig, n_threads: int, noise=None, sharp=None) -> list[BackgroundModel]:
    """One :class:`BackgroundModel` per (camera, plate, unseen) job (and noise map and sharp plate, when given),
    fed together (:func:`feed_plates`) on up to ``n_threads`` threads: the same models as built one by one."""
    noise = noise or [None] * len(jobs)
    sharp = sharp or [None] * len(jobs)
    models = [
        BackgroundModel(cam, plate, config, unseen, feed=False, noise=n, texture_plate=t)
        for (cam, plate, unseen), n, t in zip(jobs, noise, sharp, strict=True)
    ]
    feed_plates(models, n_threads)
    return models


class SequenceBackground:
    """One :class:`BackgroundModel` per camera of a sequence; use :meth:`from_sequence`.

    ``cameras`` are the processing-resolution cameras, ``factors`` the scale
    factors from full resolution, ``mode`` ``"plates"``, ``"plates+clip"`` (plates combined with the clip) or
    ``"two-pass"`` (learned from the clip),
    ``build_seconds`` the time spent building the model; ``n_threads`` (settable) the threads over
    cameras of :meth:`foreground` (results do not depend on it).
    """

    def __init__(
        self,
        models: list[BackgroundModel],
        factors: list[float],
        mode: str,
        build_seconds: float = 0.0,
        n_threads: int = 1,
    ):
        self.models = list(models)
        self.cameras = [m.camera for m in models]
        self.factors = list(factors)
        self.mode = mode
        self.build_seconds = build_seconds
        #: Threads over cameras in :meth:`foreground` (each camera's model is used by one thread at a time).
        self.n_threads = int(n_threads)
        self._pool = ThreadMap()  # one pool for every frame, made at the first frame run on threads

    @classmethod
    def from_plates(
        cls,
        cameras: list[PinholeCamera],
        plates: list[np.ndarray],
        config: SegmentationConfig | None = None,
        n_threads: int = 1,
    ) -> SequenceBackground:
        """Models from full-resolution cameras and their full-resolution plates.

        ``n_threads``: cameras' models built side by side (each is independent: the same models), and
        segmented so in :meth:`foreground`.
        """
        cfg = config or SegmentationConfig()
        start = time.perf_counter()
        factors = [processing_factor(c.size, cfg.max_side) for c in cameras]
        small = [processing_camera(c, f) for c, f in zip(cameras, factors, strict=True)]
        jobs = [(c, reduce_image(p, c), None) for c, p in zip(small, plates, strict=True)]
        models = _build_models(jobs, cfg, n_threads)
        return cls(models, factors, "plates", time.perf_counter() - start, n_threads)

    @classmethod
    def from_sequence(
        cls,
        seq,
        config: SegmentationConfig | None = None,
        use_plates: bool | None = None,
        n_samples: int = 40,
        grid=None,
        n_threads: int = 1,
    ) -> SequenceBackground:
        """Background models for an opened :class:`~mvpose.sequence.Sequence`.

        ``use_plates``: ``None`` uses the plates when every camera has one and
        otherwise learns them from the clip (two-pass model over ``n_samples``
        frames, see :mod:`mvpose.preprocess.clip_background`); ``True``
        requires plates; ``False`` ignores them.  ``grid`` (a
        :class:`~mvpose.preprocess.volume_carving.VoxelGrid`) is used by the
        two-pass model; default from the cameras.  ``n_threads``: cameras' models built side by side (the
        same models), and segmented so in :meth:`foreground`.
        """
        cfg = config or SegmentationConfig()
        plates = [seq.background_plates[name] for name in seq.camera_names]
        have = all(p is not None for p in plates)
        if use_plates and not have:
            missing = [n for n, p in zip(seq.camera_names, plates, strict=True) if p is None]
            raise SequenceError(
                f"{seq.path}: no background plate for camera(s) {', '.join(missing)}; add "
                f"background/<camera>.png or let the plates be learned from the clip (use_plates=None)"
            )
        with_plates = have and use_plates is not False
        if with_plates and not (cfg.clip_plates or cfg.noise_model):
            return cls.from_plates(seq.cameras, plates, cfg, n_threads=n_threads)
        start = time.perf_counter()
        factors = [processing_factor(c.size, cfg.max_side) for c in seq.cameras]
        small = [processing_camera(c, f) for c, f in zip(seq.cameras, factors, strict=True)]
        if with_plates:
            # The clip against the plates: where each sample shows the scene, and (clip_plates) the clip's own view
            # of it where it shows it.
            given = [reduce_image(p, c) for p, c in zip(plates, small, strict=True)]
            with_clip = learn_with_plates(seq, small, given, cfg, n_samples=n_samples, n_threads=n_threads)
            mode = "plates+clip" if cfg.clip_plates else "plates"
            backgrounds, unseen = with_clip.backgrounds, [None] * len(small)
            samples, valid = with_clip.samples, with_clip.valid
            sharp = given
        else:
            from mvpose.preprocess.clip_background import learn_clip

            learned = learn_clip(seq, small, cfg, n_samples=n_samples, grid=grid, n_threads=n_threads)
            mode = "two-pass"
            backgrounds, unseen = learned.plates, learned.unseen
            samples, valid = learned.samples, learned.valid
            sharp = learned.plates
            if cfg.noise_model and cfg.smooth_px > 0:
                backgrounds = [smooth(b, cfg.smooth_px) for b in backgrounds]
                samples = [np.stack([smooth(x, cfg.smooth_px) for x in stack]) for stack in samples]
        noise = None
        if cfg.noise_model:
            noise = map_cameras(
                lambda c: noise_levels(samples[c], valid[c], backgrounds[c], cfg.noise_quantile), len(small), n_threads
            )
        models = _build_models(list(zip(small, backgrounds, unseen, strict=True)), cfg, n_threads, noise, sharp)
        return cls(models, factors, mode, time.perf_counter() - start, n_threads)

    def restrict_to(self, reads: list[np.ndarray | None] | None) -> None:
        """Per camera the pixels its mask is read at (see :meth:`BackgroundModel.restrict_to`); None: all."""
        reads = reads if reads is not None else [None] * len(self.models)
        if len(reads) != len(self.models):
            raise ValueError(f"expected one read mask per camera ({len(self.models)}), got {len(reads)}")
        for m, r in zip(self.models, reads, strict=True):
            m.restrict_to(r)

    def foreground(
        self, images: list[np.ndarray], learn: bool = True, protect: list[np.ndarray | None] | None = None
    ) -> list[np.ndarray | None]:
        """One processing-size mask per camera for one frame set (full-resolution BGR images).

        ``protect`` : per camera a mask of pixels not to learn (see :meth:`BackgroundModel.foreground`).
        A camera whose frame has no signal (:func:`is_blank`: a black, white or frozen-grey frame from a
        dropped connection) gets None and its background model does not learn from it, so it is sound
        again as soon as the signal returns.
        """
        if len(images) != len(self.models):
            raise ValueError(f"expected one image per camera ({len(self.models)}), got {len(images)}")
        protect = protect or [None] * len(self.models)

        def one(job):
            m, im, pr = job
            return None if is_blank(im) else m.foreground(im, learn, pr)

        jobs = list(zip(self.models, images, protect, strict=True))
        # The mixture, morphology and graph cut are OpenCV calls that release the GIL.
        return self._pool.map(one, jobs, self.n_threads)
