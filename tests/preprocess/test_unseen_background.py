"""The per-frame graph cut over pixels a learned plate never saw (mvpose.preprocess.unseen_background)."""

import numpy as np
import pytest

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.preprocess._carving_kernels import DISPUTED
from mvpose.preprocess.background_model import BackgroundModel, SegmentationConfig
from mvpose.preprocess.unseen_background import refine_unseen

H, W = 240, 320


def _scene(rng):
    """A cluttered background: blue floor, a beige wall with dark shelves, sensor noise."""
    bg = np.zeros((H, W, 3), np.float32)
    bg[:] = (200, 215, 225)  # wall (BGR)
    bg[150:] = (170, 90, 40)  # blue floor
    for x0, y0, x1, y1 in ((20, 30, 80, 60), (230, 40, 300, 110), (120, 20, 150, 130)):
        bg[y0:y1, x0:x1] = (60, 60, 70)
    return bg


def _subject(cx):
    """Ellipse silhouette (bool) of a standing subject centred at column ``cx``."""
    ys, xs = np.mgrid[0:H, 0:W]
    return ((xs - cx) / 28.0) ** 2 + ((ys - 125) / 90.0) ** 2 <= 1.0


def _frame(bg, sil, rng):
    im = bg.copy()
    im[sil] = (120, 150, 200)  # skin
    im[sil & (np.mgrid[0:H, 0:W][0] > 150)] = (30, 30, 30)  # dark shorts
    return np.clip(im + rng.normal(0, 3, im.shape), 0, 255).astype(np.uint8)


@pytest.fixture
def ghost_case():
    """The subject stood at column 190 for most of the clip (unseen there); now he is at 150."""
    rng = np.random.default_rng(0)
    bg = _scene(rng)
    unseen = _subject(190)
    truth = _subject(150)
    frame = _frame(bg, truth, rng)
    # The plain difference to an inexact fill: everything unseen looks like foreground.
    mask = np.where(truth | unseen, np.uint8(255), np.uint8(0))
    return frame, mask, unseen, truth


def _iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_unseen_pixels_are_labelled_by_colour(ghost_case, scale):
    frame, mask, unseen, truth = ghost_case
    before = _iou(mask > 0, truth)
    out = refine_unseen(frame, mask, unseen, scale=scale, iterations=2, margin_px=12, mark_disputed=True)
    assert before < 0.7
    assert _iou(out == 255, truth) > 0.9, (before, _iou(out == 255, truth))
    # Only unseen pixels change; the ghost is disputed (foreground by the fill, background by colour).
    assert np.array_equal(out[~unseen], mask[~unseen])
    ghost = unseen & ~truth
    assert (out[ghost] == DISPUTED).mean() > 0.9
    plain = refine_unseen(frame, mask, unseen, scale=scale, iterations=2, margin_px=12)
    assert np.array_equal(plain == 255, out == 255) and not (plain == DISPUTED).any()


def test_nothing_unseen_or_no_background_sample_leaves_the_mask(ghost_case):
    frame, mask, unseen, _ = ghost_case
    assert refine_unseen(frame, mask, np.zeros_like(unseen)) is mask
    full = np.full_like(mask, 255)
    assert refine_unseen(frame, full, np.ones_like(unseen)) is full
    with pytest.raises(ValueError, match="must match"):
        refine_unseen(frame[:10], mask, unseen)


def test_background_model_applies_it_to_learned_plates(ghost_case):
    frame, _, unseen, truth = ghost_case
    rng = np.random.default_rng(1)
    plate = _frame(_scene(rng), np.zeros_like(unseen), rng)
    plate[unseen] = (128, 128, 128)  # the fill: a guess
    K = np.array([[300.0, 0, W / 2], [0, 300.0, H / 2], [0, 0, 1]])
    cam = PinholeCamera("c", (W, H), K, np.zeros(5), np.eye(3), np.zeros(3))
    plain = BackgroundModel(cam, plate, SegmentationConfig(dilate_px=0))
    cut = BackgroundModel(cam, plate, SegmentationConfig(dilate_px=0), unseen)
    off = BackgroundModel(cam, plate, SegmentationConfig(dilate_px=0, refine_unseen=False), unseen)
    a, b, c = (m.foreground(frame, learn=False) == 255 for m in (plain, cut, off))
    assert _iou(a, truth) < 0.7 and _iou(c, truth) < 0.7  # the fill's ghost
    assert _iou(b, truth) > 0.85
    with pytest.raises(Exception, match="unseen mask"):
        BackgroundModel(cam, plate, None, unseen[:10])


def test_subject_drift_compares_the_first_and_last_third_of_the_clip():
    from mvpose.preprocess.clip_background import subject_drift_m

    walk = [np.array([-1.3 + 0.6 * i / 8, 0.0]) for i in range(9)]
    assert subject_drift_m(walk) == pytest.approx(0.6 * 6 / 8)  # medians of samples 0-2 and 6-8
    still = [np.array([0.01 * (-1) ** i, 0.0]) for i in range(9)]
    assert subject_drift_m(still) < 0.03
    assert subject_drift_m([None, None, None, np.zeros(2)]) == 0.0
