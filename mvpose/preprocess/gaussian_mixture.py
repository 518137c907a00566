"""Zivkovic's adaptive Gaussian mixture background model (§3.3), one camera, in one pass per frame.

The paper segments each camera with Zivkovic's mixture (Zivkovic, ICPR 2004; Zivkovic & van der Heijden,
Pattern Recognition Letters 27, 2006), which OpenCV ships as ``BackgroundSubtractorMOG2``.  This class
computes the same model with the same single-precision arithmetic (labels and background images agree
with OpenCV's bit for bit, ``tests/preprocess/test_gaussian_mixture.py``), for one reason: the subject's
pixels must be labelled from the frame but learned from the model's own background (a subject who stands
still would otherwise be absorbed after about 0.1 / learning rate frames).  With OpenCV that takes a
labelling pass at rate 0, a pass for the background image and a learning pass, three sweeps over about
30 MB of mixture state per 640 × 480 camera.  :meth:`GaussianMixtureBackground.apply` with ``protect``
does the three in one sweep, and only where they are needed: a protected pixel is labelled at rate 0 and
then learns its background value, every other pixel is labelled and learned in OpenCV's single update of
a plain ``apply``.

Parameters keep OpenCV's names and defaults: ``var_threshold`` is T_b (squared Mahalanobis distance for
"background"), ``var_threshold_gen`` T_g (distance for "explained by a mode"), ``background_ratio`` T_B
(the weight the background modes add up to), ``complexity_reduction`` c_T (the prior that prunes modes),
``shadow_threshold`` τ (a shadow is at most 1 / τ times darker than the background).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpose.errors import ConfigError
from mvpose.preprocess._gaussian_mixture_kernels import apply_mixture, background_image


@dataclass(frozen=True)
class MixtureParameters:
    """Settings of the mixture (OpenCV's names; variances in squared grey levels)."""

    history: int = 500
    var_threshold: float = 16.0
    detect_shadows: bool = True
    shadow_threshold: float = 0.5
    shadow_value: int = 127
    n_mixtures: int = 5
    background_ratio: float = 0.9
    var_threshold_gen: float = 9.0
    var_init: float = 15.0
    var_min: float = 4.0
    var_max: float = 75.0
    complexity_reduction: float = 0.05

    def __post_init__(self):
        if self.history < 1:
            raise ConfigError(f"the mixture's history must be at least 1 frame, got {self.history}")
        if not 1 <= self.n_mixtures <= 255:
            raise ConfigError(f"the mixture needs 1 to 255 modes per pixel, got {self.n_mixtures}")
        if not self.var_min <= self.var_init <= self.var_max:
            # A mode starts at var_init and is then kept within [var_min, var_max]; the rate-0 sweep relies on it.
            raise ConfigError(
                f"the mixture's variances need var_min <= var_init <= var_max, got {self.var_min}, {self.var_init}, "
                f"{self.var_max}"
            )
        if not 0 <= self.shadow_value <= 254:
            raise ConfigError(f"the shadow label must be 0…254 (255 is foreground), got {self.shadow_value}")


class GaussianMixtureBackground:
    """The mixture of one camera: ``apply`` labels a frame and learns it.

    ``size`` : (width, height) of the frames in pixels; frames are BGR uint8 (height, width, 3).
    """

    def __init__(self, size: tuple[int, int], params: MixtureParameters | None = None):
        self.params = params or MixtureParameters()
        w, h = (int(size[0]), int(size[1]))
        if w < 1 or h < 1:
            raise ValueError(f"the mixture's image size must be positive, got {w}x{h}")
        self.size = (w, h)
        self._state = np.zeros((self.params.n_mixtures, h, w, 5), np.float32)
        self._modes = np.zeros((h, w), np.uint8)
        self._no_protect = np.zeros((0, 0), np.uint8)
        self._spans = np.zeros((0, 2), np.int64)
        p = self.params
        f32 = np.float32
        self._constants = (
            f32(p.var_threshold),
            f32(p.background_ratio),
            f32(p.var_threshold_gen),
            f32(p.var_init),
            f32(p.var_min),
            f32(p.var_max),
            f32(p.shadow_threshold),
            int(p.shadow_value) if p.detect_shadows else -1,
        )
        #: Frames learned so far (OpenCV's ``nframes``: a rate < 0 means 1 / min(2 · n_frames, history)).
        self.n_frames = 0

    @property
    def spans(self) -> np.ndarray | None:
        """(H, 2) int64 per row the modelled pixels [x0, x1), or None: every pixel (see :meth:`restrict`)."""
        return None if self._spans.shape[0] == 0 else self._spans.copy()

    def restrict(self, spans: np.ndarray | None) -> None:
        """Model only the pixels ``spans[y, 0] <= x < spans[y, 1]`` of each row y from the next frame on.

        The others are labelled background (0) by :meth:`apply` and their modes stay as they are: for pixels
        nothing downstream reads (outside the projection of the carving grid), whose labels would be thrown
        away.  ``None`` models every pixel again.
        """
        if spans is None:
            self._spans = np.zeros((0, 2), np.int64)
            return
        w, h = self.size
        spans = np.asarray(spans)
        if spans.shape != (h, 2) or not np.issubdtype(spans.dtype, np.integer):
            raise ValueError(f"the mixture's row spans must be ({h}, 2) integers, got {spans.shape} {spans.dtype}")
        self._spans = np.ascontiguousarray(np.clip(spans, 0, w), dtype=np.int64)

    def _rate(self, learning_rate: float) -> tuple[np.float32, np.float32]:
        """(alpha, prune) of the next update, with OpenCV's bookkeeping of the automatic rate."""
        if learning_rate >= 1:
            # A restart.  Before the first frame the state is still the zeros it was made with (not zeroed
            # again: 30 MB of page faults).
            if self.n_frames > 0:
                self._state[...] = 0.0
                self._modes[...] = 0
            self.n_frames = 0
        self.n_frames += 1
        if not (learning_rate >= 0 and self.n_frames > 1):
            learning_rate = 1.0 / min(2 * self.n_frames, self.params.history)
        cut = float(np.float32(self.params.complexity_reduction))
        return np.float32(learning_rate), np.float32(-learning_rate * cut)

    def _check(self, image: np.ndarray, what: str, channels: int | None) -> np.ndarray:
        w, h = self.size
        shape = (h, w) if channels is None else (h, w, channels)
        if image.shape != shape or image.dtype != np.uint8:
            raise ValueError(f"the mixture expects a {what} of shape {shape} uint8, got {image.shape} {image.dtype}")
        return np.ascontiguousarray(image)

    def apply(self, frame: np.ndarray, learning_rate: float = -1.0, protect: np.ndarray | None = None) -> np.ndarray:
        """Labels (H, W) uint8 of ``frame`` (0 background, ``shadow_value`` shadow, 255 foreground), then learn it.

        ``learning_rate`` : the weight of this frame (OpenCV's rule: < 0 picks 1 / min(2 n, history), ≥ 1
        restarts the model from this frame).
        ``protect`` : optional (H, W) uint8 mask of pixels not to learn from the frame: they are labelled
        before any learning (as OpenCV's ``apply(frame, 0)`` labels them) and then learn the model's background
        value instead of the frame; the frame counts twice in ``n_frames``, as those two calls.  The other
        pixels are labelled and learned as by a plain ``apply(frame, learning_rate)``, at the rate of the
        second call.
        """
        frame = self._check(frame, "BGR frame", 3)
        if protect is None or not protect.any():
            alpha, prune = self._rate(learning_rate)
            return apply_mixture(
                frame, self._state, self._modes, self._no_protect, self._spans, alpha, prune, *self._constants
            )
        if learning_rate >= 1:
            raise ValueError("a learning rate >= 1 restarts the mixture: it cannot be combined with protected pixels")
        protect = self._check(protect, "protection mask", None)
        if self.n_frames == 0:
            # OpenCV learns the very first frame at rate 1/2 whatever it is asked: no labelling-only pass.
            labels = self.apply(frame, 0.0)
            taught = frame.copy()
            taught[protect > 0] = self.background_image()[protect > 0]
            self.apply(taught, learning_rate)
            return labels
        self._rate(0.0)
        alpha, prune = self._rate(learning_rate)
        return apply_mixture(frame, self._state, self._modes, protect, self._spans, alpha, prune, *self._constants)

    def background_image(self) -> np.ndarray:
        """BGR uint8 (H, W, 3): per pixel the weighted mean of the modes that make up the background (T_B)."""
        return background_image(self._state, self._modes, self._constants[1])
