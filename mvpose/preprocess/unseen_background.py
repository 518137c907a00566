"""Foreground where the background was never seen: a graph cut on colour (§3.3, for clips without a plate).

A plate learned from the clip (:mod:`mvpose.preprocess.clip_background`) has
pixels that no sample revealed: the subject stood in front of them all the
time.  Their plate value is a guess (an inpainted fill), so the plain
difference to it marks them foreground in every frame: a pillar where the
subject stands most of the clip, beside him when he is elsewhere.  Here those
*unseen* pixels are labelled per frame by colour instead: GrabCut (Rother et
al. 2004, ``cv2.grabCut``) in a box around them, with the seen pixels as hard
labels (the difference mask says what they are: subject or background) and the
unseen ones as soft labels initialised from the difference mask.  Its colour
mixtures then come from this frame's subject and the background right beside
him, and its smoothness term keeps the silhouette in one piece.

The cut runs at ``scale`` of the processing size; the labels are scaled back
with nearest-neighbour interpolation and only the unseen pixels take them.
Measured on the real trial (640-px processing, the subject ~250 px tall):
one iteration at half scale costs about 20 ms per camera, two 35 ms, two at
full scale 140 ms, with masks alike by eye.  The cut needs the subject some
tens of pixels wide: on a 320×240 simulation (a subject ~25 px wide) at half
scale it took the whole torso for background (silhouette IoU 0.24 against 0.75
at full scale), so the caller picks the scale from the image size
(:attr:`~mvpose.preprocess.background_model.SegmentationConfig.unseen_long_side_px`).

A colour cut fails where the subject's colours occur in the background
beside them (a white shirt check on a light floor, skin against a beige wall):
it takes those parts for background.  So an unseen pixel that the cut calls
background while its difference to the fill calls it foreground is marked
*disputed*, not background, and volume carving
(:func:`mvpose.preprocess._carving_kernels.carve`) keeps a voxel that fewer
than half of the cameras doubt: a ghost where the subject is not is doubted by
every camera (it is background in all of them), a shirt check by one or two.
Measured, that is not what happens: on the real trial the cut keeps part of the
ghost in some cameras, so it survives carving (the model stood beside the
subject again at frame 0, and lost him at frame 60); on the in-place balance
simulation it rejected the head in all four cameras (41 cm against 6 cm with
the fill).  So ``mark_disputed`` is off by default, and the clip background
hands the cut only the unseen pixels of a subject who moved
(:func:`mvpose.preprocess.clip_background.learn_plates`).
"""

from __future__ import annotations

import cv2
import numpy as np

from mvpose.preprocess._carving_kernels import DISPUTED


def refine_unseen(
    image: np.ndarray,
    mask: np.ndarray,
    unseen: np.ndarray,
    scale: float = 0.5,
    iterations: int = 2,
    margin_px: int = 12,
    mark_disputed: bool = False,
) -> np.ndarray:
    """``mask`` (uint8, 255 = foreground) with its ``unseen`` (bool) pixels relabelled by GrabCut on ``image``.

    ``image`` BGR uint8 of the mask's size; ``margin_px`` the border of seen pixels around the unseen ones
    that feeds the colour models (pixels of this image).  An unseen pixel that the cut calls background
    but ``mask`` called foreground gets :data:`~mvpose.preprocess._carving_kernels.DISPUTED` with
    ``mark_disputed`` (volume carving then lets the other cameras decide), else 0 (the default).  Returns a new mask;
    ``mask`` is returned
    unchanged when nothing is unseen, or when the box holds no seen background or no foreground at all
    (GrabCut needs a sample of each).
    """
    if image.shape[:2] != mask.shape or unseen.shape != mask.shape:
        raise ValueError(f"image {image.shape[:2]}, mask {mask.shape} and unseen {unseen.shape} must match")
    if not unseen.any():
        return mask
    m = max(1, int(margin_px))
    ys, xs = np.nonzero(unseen)
    h, w = mask.shape
    y0, y1 = max(0, ys.min() - m), min(h, ys.max() + 1 + m)
    x0, x1 = max(0, xs.min() - m), min(w, xs.max() + 1 + m)
    fg = mask[y0:y1, x0:x1] > 0
    un = unseen[y0:y1, x0:x1]
    labels = np.where(fg, np.uint8(cv2.GC_FGD), np.uint8(cv2.GC_BGD))
    labels[un & fg] = cv2.GC_PR_FGD
    labels[un & ~fg] = cv2.GC_PR_BGD
    if not fg.any() or not (~fg & ~un).any():
        return mask
    crop = np.ascontiguousarray(image[y0:y1, x0:x1])
    size = labels.shape[::-1]
    if scale != 1.0:
        small = (max(2, round(size[0] * scale)), max(2, round(size[1] * scale)))
        crop = cv2.resize(crop, small, interpolation=cv2.INTER_AREA)
        labels = cv2.resize(labels, small, interpolation=cv2.INTER_NEAREST)
        # A thin label set may vanish at the small size; GrabCut then has nothing to learn from.
        if not np.isin(labels, (cv2.GC_FGD, cv2.GC_PR_FGD)).any() or not (labels == cv2.GC_BGD).any():
            return mask
    bgd = np.zeros((1, 65), np.float64)
    fgd = np.zeros((1, 65), np.float64)
    # GrabCut seeds its colour mixtures by k-means from OpenCV's (per-thread) default generator: reseed it,
    # so that a frame's labels do not depend on what ran before (and the threads agree with one thread).
    cv2.setRNGSeed(0)
    cv2.grabCut(crop, labels, None, bgd, fgd, int(iterations), cv2.GC_INIT_WITH_MASK)
    if scale != 1.0:
        labels = cv2.resize(labels, size, interpolation=cv2.INTER_NEAREST)
    cut = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    out = mask.copy()
    sub = out[y0:y1, x0:x1]
    doubt = np.uint8(DISPUTED if mark_disputed else 0)
    sub[un] = np.where(cut[un], np.uint8(255), np.where(fg[un], doubt, np.uint8(0)))
    return out


__all__ = ["refine_unseen"]
