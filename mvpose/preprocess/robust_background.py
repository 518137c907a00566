"""Segmentation that holds up in complex environments: gains from trusted pixels, noise learned from the clip,
plates combined with what the clip shows, shadows that must keep the texture (docs/complex_environments.md).

Steps around Zivkovic's mixture (:mod:`mvpose.preprocess.gaussian_mixture`, unchanged, still OpenCV's MOG2 bit
for bit), each switched by a :class:`~mvpose.preprocess.background_model.SegmentationConfig` field:

- **Noise learned from the clip** (``noise_model``): a plate is one exposure; it says nothing about how much a
  pixel varies.  On fine high-contrast texture in lossy video every frame differs from the plate at nearly
  every pixel, by more than sensor noise, and differently each frame.  The clip's samples, where they show
  the scene (:func:`learn_with_plates` with plates; the two-pass model of
  :mod:`mvpose.preprocess.clip_background` without), give each pixel's noise: the ``noise_quantile`` quantile
  of the residual norm over the three channels, over the chi distribution's quantile with three degrees of
  freedom, so a Gaussian pixel of standard deviation s per channel gets s (:func:`noise_levels`).  Before the
  mixture, frames and plates are blurred by ``smooth_px`` (:func:`smooth`) and each frame's deviation from the
  background is scaled by min(1, ``noise_reference`` / s) (:func:`deviation_scale`, :func:`normalise`): every
  pixel then shows the mixture the noise of a clean pixel, and the mixture's single threshold T_b means the
  same false-alarm rate everywhere.  The map is fixed per pixel and affine, so the mixture still adapts (the
  paper's updating stays) in the scaled frame; a shadow (a darker copy) stays a darker copy.
- **Plates combined with the clip** (``clip_plates``): the plate is trusted only where the clip never shows
  the scene (where the subject stood all the time); elsewhere the background is what the clip shows, which
  has the video's compression, white balance and any object moved since the plate was taken
  (:func:`fuse_plate`).
- **Gain from trusted pixels** (``trusted_gain``): auto exposure, clouds and lights switched on or off scale
  the whole image.  Each frame's per-channel gain against the model's background is the median ratio over a
  fixed sample of pixels the model trusts: mid grey levels, low noise, and labelled background by the mixture
  in the previous frame, so the subject, bystanders and a passing object do not pull it
  (:func:`channel_gains`, :func:`trusted_sample`).
- **Shadows keep the texture** (``shadow_texture``): what the mixture calls a shadow but does not keep the
  background's texture is foreground (:func:`false_shadows`): clothes the colour of the floor.
- **Speckle** (``min_region_px``): small foreground regions are dropped (:func:`drop_small_regions`).
- **The blur's rim** (``trim_rim``): the blur of ``smooth_px`` mixes the subject's colour into the background
  pixels beside it, and the mixture labels them foreground (or shadow, which the texture test may then call
  foreground): every silhouette grows by one or two pixels all round.  Pixels of the mask's outer band that
  the unblurred frame shows as the sharp plate are background again (:func:`trim_blur_rim`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


def chi3_quantile(q: float) -> float:
    """The ``q``-quantile of the chi distribution with 3 degrees of freedom (the residual norm of a pixel whose
    three channels are Gaussian with unit standard deviation)."""
    from scipy.stats import chi

    return float(chi.ppf(q, 3))


def channel_gains(frame: np.ndarray, reference: np.ndarray, pixels: np.ndarray | None = None) -> np.ndarray:
    """Per-channel gain (3,) of ``frame`` against ``reference`` (both (H, W, 3) uint8): the median ratio.

    ``pixels``: flat indices of the pixels to use (default: all).  A channel uses the pixels whose reference
    lies in 20…235 and whose frame value is not saturated (2…252); with fewer than 30 of them its gain is 1.
    The result is clipped to 0.2…5.
    """
    f = frame.reshape(-1, 3)
    b = reference.reshape(-1, 3)
    if pixels is not None:
        f, b = f[pixels], b[pixels]
    gains = np.ones(3)
    for c in range(3):
        fc = f[:, c].astype(np.float32)
        bc = b[:, c].astype(np.float32)
        ok = (bc >= 20) & (bc <= 235) & (fc >= 2) & (fc <= 252)
        if ok.sum() >= 30:
            gains[c] = float(np.median(fc[ok] / bc[ok]))
    return np.clip(gains, 0.2, 5.0)


def trusted_sample(
    reference: np.ndarray, noise: np.ndarray | None, rng: np.random.Generator, n: int = 4000, max_noise: float = 6.0
) -> np.ndarray:
    """Flat indices of up to ``n`` pixels for the gain: mid grey levels (every channel of ``reference`` in
    25…230) and, where ``noise`` (H, W) is given, noise below ``max_noise`` grey levels (texture makes a ratio
    noisy); falls back to the mid-grey pixels alone when fewer than ``n // 4`` are that quiet."""
    px = reference.reshape(-1, 3)
    mid = np.flatnonzero(((px >= 25) & (px <= 230)).all(axis=1))
    if noise is not None and len(mid):
        quiet = mid[noise.reshape(-1)[mid] <= max_noise]
        if len(quiet) >= n // 4:
            mid = quiet
    if len(mid) == 0:
        mid = np.arange(px.shape[0])
    return np.sort(rng.choice(mid, size=min(n, len(mid)), replace=False))


def normalise(
    frame: np.ndarray, gain: np.ndarray, base: np.ndarray | None = None, scale: np.ndarray | None = None
) -> np.ndarray:
    """``frame`` (H, W, 3) uint8 divided by ``gain`` (3,) and, with ``base`` and ``scale`` (H, W), its deviation
    from ``base`` scaled per pixel: round(base + scale * (frame / gain - base)), uint8."""
    from mvpose.preprocess._robust_background_kernels import normalise_frame

    frame = np.ascontiguousarray(frame, np.uint8)
    out = np.empty_like(frame)
    inv = np.ascontiguousarray(1.0 / np.asarray(gain, np.float64).reshape(3))
    if scale is None:
        normalise_frame(frame, inv, frame, np.zeros((0, 0), np.float32), out)
    else:
        if base is None or base.shape != frame.shape or scale.shape != frame.shape[:2]:
            raise ValueError(f"normalise: base {frame.shape} and scale {frame.shape[:2]} must match the frame")
        normalise_frame(frame, inv, np.ascontiguousarray(base, np.uint8), np.ascontiguousarray(scale, np.float32), out)
    return out


def noise_levels(
    samples: np.ndarray,
    valid: np.ndarray,
    background: np.ndarray,
    quantile: float = 0.9,
    min_samples: int = 5,
    fill_sigma_px: float = 8.0,
) -> np.ndarray:
    """Per-pixel noise (H, W) float32, grey levels per channel, of ``samples`` (S, H, W, 3) uint8 around
    ``background`` (H, W, 3) uint8, from the samples where ``valid`` (S, H, W) holds.

    Each sample is first divided by its own per-channel gain (over its valid pixels), so lighting changes
    between samples are not noise.  A pixel's noise is the ``quantile`` of its residual norms over the chi(3)
    quantile; pixels with fewer than ``min_samples`` valid samples take the weighted mean of their neighbours'
    (Gaussian of ``fill_sigma_px``; the clip's median where none is near).  Finally each pixel takes the largest
    value of its 3 x 3 neighbourhood (compression noise is blocky; a neighbour's noise is a likely own).
    """
    from mvpose.preprocess._robust_background_kernels import residual_quantiles

    samples = np.ascontiguousarray(samples, np.uint8)
    valid = np.ascontiguousarray(valid, np.bool_)
    background = np.ascontiguousarray(background, np.uint8)
    n_s, h, w, _ = samples.shape
    if valid.shape != (n_s, h, w) or background.shape != (h, w, 3):
        raise ValueError(f"noise_levels: samples {samples.shape}, valid {valid.shape}, background {background.shape}")
    gains = np.ones((n_s, 3))
    for s in range(n_s):
        idx = np.flatnonzero(valid[s].reshape(-1))[::7]
        if len(idx) >= 100:
            gains[s] = channel_gains(samples[s], background, idx)
    q = np.empty((h, w), np.float32)
    count = np.empty((h, w), np.int64)
    residual_quantiles(samples, gains, valid, background, float(quantile), int(min_samples), q, count)
    sigma = q / np.float32(chi3_quantile(quantile))
    known = np.isfinite(sigma)
    if not known.any():
        return np.full((h, w), np.nan, np.float32)
    if not known.all():
        weight = cv2.GaussianBlur(known.astype(np.float32), (0, 0), fill_sigma_px)
        spread = cv2.GaussianBlur(np.where(known, sigma, 0).astype(np.float32), (0, 0), fill_sigma_px)
        with np.errstate(invalid="ignore", divide="ignore"):
            fill = spread / weight
        fill = np.where(weight > 1e-3, fill, np.float32(np.median(sigma[known])))
        sigma = np.where(known, sigma, fill).astype(np.float32)
    return cv2.dilate(sigma, np.ones((3, 3), np.uint8))


def deviation_scale(noise: np.ndarray, reference: float) -> np.ndarray:
    """Per-pixel factor (H, W) float32 on a frame's deviation from the background: min(1, reference / noise)."""
    noise = np.asarray(noise, np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(noise > reference, np.float32(reference) / noise, np.float32(1.0))
    return np.ascontiguousarray(np.nan_to_num(scale, nan=1.0), np.float32)


def fuse_plate(plate: np.ndarray, clip_plate: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """The background (H, W, 3) uint8: ``clip_plate`` where the clip showed the scene (``seen`` (H, W) bool),
    the ``plate`` elsewhere, brought to the clip's gain (per channel, over the seen pixels)."""
    if plate.shape != clip_plate.shape or seen.shape != plate.shape[:2]:
        raise ValueError(f"fuse_plate: plate {plate.shape}, clip plate {clip_plate.shape} and seen {seen.shape}")
    if seen.all():
        return clip_plate.copy()
    idx = np.flatnonzero(seen.reshape(-1))
    gain = channel_gains(clip_plate, plate, idx[:: max(1, len(idx) // 20000)]) if len(idx) else np.ones(3)
    matched = normalise(plate, 1.0 / gain)
    return np.where(seen[..., None], clip_plate, matched)


def smooth(image: np.ndarray, sigma_px: float) -> np.ndarray:
    """``image`` blurred by a Gaussian of ``sigma_px`` (unchanged for 0): fine texture and compression noise
    average out, a subject's coherent difference from the background stays."""
    if sigma_px <= 0:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigma_px, borderType=cv2.BORDER_REPLICATE)


@dataclass(frozen=True, eq=False)
class PlateLearning:
    """What the clip adds to given plates, per processing camera (see :func:`learn_with_plates`).

    ``backgrounds`` BGR uint8: the plate, or with ``clip_plates`` the clip's view where it showed the scene;
    ``seen`` bool where at least ``min_clear`` samples showed it; ``samples`` (S, H, W, 3) uint8 and ``valid``
    (S, H, W) bool where a sample showed the scene (outside every moving 3D blob's cylinder and every coherent
    change).
    """

    backgrounds: list[np.ndarray]
    seen: list[np.ndarray]
    samples: list[np.ndarray]
    valid: list[np.ndarray]


def learn_with_plates(
    seq,
    cameras,
    plates: list[np.ndarray],
    config,
    n_samples: int = 40,
    change_threshold: float = 20.0,
    change_blur_px: float = 2.0,
    person_radius_m: float = 0.45,
    min_clear: int = 3,
    n_threads: int = 1,
) -> PlateLearning:
    """The clip's samples against given plates: where each shows the scene, and the clip's own background.

    ``cameras`` the processing cameras, ``plates`` their plates at that size, ``config`` a
    :class:`~mvpose.preprocess.background_model.SegmentationConfig` (its ``smooth_px`` and ``clip_plates``).
    Each of ``n_samples`` frames spread over the clip is divided by its per-channel gain against the plate;
    its change is the difference of the two blurred by ``change_blur_px`` (px), beyond
    ``change_threshold`` grey levels in a channel: coherent changes (people, objects, shadows), not texture
    or compression, which the blur averages out.  Changes are carved over all cameras; around every 3D blob
    at least 0.5 m high a vertical cylinder of ``person_radius_m`` up to its top is left out of that sample,
    and so is every change (grown by a few pixels).  What remains are the sample's views of the scene.
    """
    from mvpose.preprocess.blobs import BlobCriteria, find_blobs
    from mvpose.preprocess.clip_background import _sample_indices, cylinder_mask, masked_median
    from mvpose.preprocess.processing_resolution import reduce_image
    from mvpose.preprocess.volume_carving import VolumeCarver, VoxelGrid
    from mvpose.thread_jobs import map_cameras

    indices = _sample_indices(range(seq.n_frames), n_samples)
    k = max(cameras[0].size) / 640.0
    blur = change_blur_px
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * round(4 * k) + 1,) * 2)
    soft_plates = [smooth(p, config.smooth_px) for p in plates]

    def read(c: int):
        stack = np.empty((len(indices), cameras[c].height, cameras[c].width, 3), np.uint8)
        change = np.empty(stack.shape[:3], np.bool_)
        ref = smooth(soft_plates[c], blur).astype(np.int16)
        idx = np.random.default_rng(c).choice(stack.shape[1] * stack.shape[2], size=8000, replace=False)
        for s, index in enumerate(indices):
            frame = smooth(reduce_image(seq.read_camera(c, index), cameras[c]), config.smooth_px)
            stack[s] = normalise(frame, channel_gains(frame, soft_plates[c], idx))
            diff = np.abs(smooth(stack[s], blur).astype(np.int16) - ref).max(axis=-1)
            change[s] = cv2.dilate((diff >= change_threshold).astype(np.uint8), grow) > 0
        return stack, change

    read_out = map_cameras(read, len(cameras), n_threads)
    samples = [r[0] for r in read_out]
    changes = [r[1] for r in read_out]
    grid = VoxelGrid.from_cameras(cameras, voxel_size=0.05)
    carver = VolumeCarver(grid, cameras, dilation=2)
    moving = BlobCriteria(min_mass_m3=0.004, min_voxels=20, min_height_m=0.5, max_bottom_m=2.0, ground_from_m=0.0)
    valid = [~ch for ch in changes]
    for s in range(len(indices)):
        masks = [np.where(ch[s], np.uint8(255), np.uint8(0)) for ch in changes]
        for b in find_blobs(carver.carve(masks), grid, moving):
            for c, cam in enumerate(cameras):
                valid[c][s] &= cylinder_mask(cam, b.ground_xy, person_radius_m, 0.0, float(b.height) + 0.1) == 0
    backgrounds, seen = [], []
    for c in range(len(cameras)):
        clip, count = masked_median(samples[c], valid[c])
        ok = count >= min_clear
        seen.append(ok)
        backgrounds.append(fuse_plate(soft_plates[c], clip, ok) if config.clip_plates else soft_plates[c])
    return PlateLearning(backgrounds, seen, samples, valid)


def false_shadows(
    frame: np.ndarray,
    background: np.ndarray,
    shadow: np.ndarray,
    window_px: int = 7,
    min_contrast: float = 4.0,
    min_correlation: float = 0.5,
    min_support: float = 0.5,
) -> np.ndarray:
    """(H, W) bool: the ``shadow`` pixels whose texture the frame does not keep, so not a shadow but something new.

    A cast shadow darkens a surface and keeps its texture; a person in clothes the colour of the floor, which
    the mixture's shadow test takes for a darker copy of it, brings texture of its own.  Per pixel, the normalised
    cross-correlation of the frame's and the background's grey levels over the ``shadow`` pixels of a
    ``window_px`` square decides: below ``min_correlation`` it is no shadow.  Only the window's shadow pixels
    count, because a window that also holds lit floor or the subject sees the shadow's own edge, or the
    subject's, as texture the background lacks: with all of the window's pixels, the subject's cast shadow at
    its feet and a rim around its outline (pixels the blur of ``smooth_px`` or the lens mixes of subject and
    floor, darker copies to the mixture) were relabelled foreground, a silhouette fattened all round.  The test
    cannot tell, and the shadow stays, where fewer than ``min_support`` of the window's pixels are shadow (a
    rim one or two pixels wide) or where the background is flat (standard deviation over the window's shadow
    pixels below ``min_contrast`` grey levels).
    """
    out = np.zeros(shadow.shape, bool)
    ys, xs = np.nonzero(shadow)
    if len(ys) == 0:
        return out
    pad = window_px
    y0, y1 = max(0, ys.min() - pad), min(shadow.shape[0], ys.max() + pad + 1)
    x0, x1 = max(0, xs.min() - pad), min(shadow.shape[1], xs.max() + pad + 1)
    f = cv2.cvtColor(np.ascontiguousarray(frame[y0:y1, x0:x1]), cv2.COLOR_BGR2GRAY).astype(np.float32)
    b = cv2.cvtColor(np.ascontiguousarray(background[y0:y1, x0:x1]), cv2.COLOR_BGR2GRAY).astype(np.float32)
    w = shadow[y0:y1, x0:x1].astype(np.float32)
    k = (window_px, window_px)

    def mean(x):  # the window's mean over its shadow pixels, times their share of the window
        return cv2.blur(x, k, borderType=cv2.BORDER_CONSTANT)

    n = mean(w)
    support = n >= min_support
    n = np.maximum(n, 1e-6)
    mf, mb = mean(w * f) / n, mean(w * b) / n
    vf = mean(w * f * f) / n - mf * mf
    vb = mean(w * b * b) / n - mb * mb
    cov = mean(w * f * b) / n - mf * mb
    textured = vb >= min_contrast**2
    with np.errstate(invalid="ignore", divide="ignore"):
        ncc = cov / np.sqrt(np.maximum(vf, 1e-6) * np.maximum(vb, 1e-6))
    out[y0:y1, x0:x1] = shadow[y0:y1, x0:x1] & support & textured & (ncc < min_correlation)
    return out


def trim_blur_rim(
    mask: np.ndarray,
    frame: np.ndarray,
    plate: np.ndarray,
    gain: np.ndarray,
    reach_px: int,
    threshold: np.ndarray | float,
) -> np.ndarray:
    """``mask`` (H, W) uint8 without the pixels of its outer band that the unblurred ``frame`` shows as ``plate``.

    The band is the mask's pixels within ``reach_px`` of a background pixel (the reach of the blur of
    ``smooth_px``); a band pixel whose largest channel difference between ``frame`` (H, W, 3) uint8, divided by
    ``gain`` (3,), and the sharp ``plate`` (H, W, 3) uint8 is below ``threshold`` (grey levels; a scalar or
    (H, W) per pixel) is set to 0.  Inside the band the mask is the blurred frame's labelling, so a subject
    whose own pixels differ from the plate keeps its outline; only what the blur added is taken off.  The
    interior is never touched: clothes the colour of the background keep their holes closed.
    """
    if reach_px < 1 or not mask.any():
        return mask
    on = mask != 0
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach_px + 1, 2 * reach_px + 1))
    band = on & (cv2.erode(on.astype(np.uint8), k, borderType=cv2.BORDER_REPLICATE) == 0)
    if not band.any():
        return mask
    ys, xs = np.nonzero(band)
    f = frame[ys, xs].astype(np.float32) / np.asarray(gain, np.float32).reshape(1, 3)
    d = np.abs(f - plate[ys, xs].astype(np.float32)).max(axis=1)
    t = threshold[ys, xs] if np.ndim(threshold) else np.float32(threshold)
    same = d < t
    if not same.any():
        return mask
    out = mask.copy()
    out[ys[same], xs[same]] = 0
    return out


def drop_small_regions(mask: np.ndarray, min_px: int, keep_near_px: int = 0) -> np.ndarray:
    """``mask`` (H, W) uint8 without its 8-connected non-zero regions of fewer than ``min_px`` pixels.

    ``keep_near_px`` > 0: a small region within that many pixels of a region of at least ``min_px`` pixels is
    kept.  Speckle lies anywhere; a small region beside the subject is most often a part of it cut off by a
    gap in the mask (a head over a neck the mixture took for shadow, a hand beyond a thin wrist): dropping it
    took the head off the subject in whole runs of frames on platform-12 footage.
    """
    n, labels, stats, _ = cv2.connectedComponentsWithStats((mask != 0).astype(np.uint8), connectivity=8)
    area = stats[:, cv2.CC_STAT_AREA]
    small = np.flatnonzero(area < min_px)
    small = small[small > 0]
    if len(small) == 0:
        return mask
    keep = np.ones(n, bool)
    keep[small] = False
    keep[0] = True
    if keep_near_px > 0 and n > len(small) + 1:
        large = (keep[labels] & (labels > 0)).astype(np.uint8)
        r = int(keep_near_px)
        near = cv2.dilate(large, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))) > 0
        keep[np.unique(labels[near])] = True
    if keep[small].all():
        return mask
    out = mask.copy()
    out[~keep[labels]] = 0
    return out
