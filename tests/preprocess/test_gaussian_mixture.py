"""The one-sweep Gaussian mixture against OpenCV's BackgroundSubtractorMOG2, label for label."""

import cv2
import numpy as np
import pytest

from mvpose.preprocess.gaussian_mixture import GaussianMixtureBackground, MixtureParameters

H, W = 48, 64


def _opencv(params: MixtureParameters):
    ref = cv2.createBackgroundSubtractorMOG2(
        history=params.history, varThreshold=params.var_threshold, detectShadows=params.detect_shadows
    )
    ref.setShadowThreshold(params.shadow_threshold)
    ref.setShadowValue(params.shadow_value)
    ref.setNMixtures(params.n_mixtures)
    ref.setBackgroundRatio(params.background_ratio)
    ref.setVarThresholdGen(params.var_threshold_gen)
    ref.setVarInit(params.var_init)
    ref.setVarMin(params.var_min)
    ref.setVarMax(params.var_max)
    ref.setComplexityReductionThreshold(params.complexity_reduction)
    return ref


def _frames(n, seed=0):
    """A noisy scene with a moving bright subject, a cast shadow, a lighting step and clutter frames."""
    rng = np.random.default_rng(seed)
    plate = rng.integers(30, 220, (H, W, 3)).astype(np.float32)
    for t in range(n):
        frame = plate + rng.normal(0.0, 3.0, plate.shape)
        if t >= 12:
            x = 4 + (2 * t) % 40
            frame[10:30, x : x + 12] = 240.0
            frame[34:44, 5:40] *= 0.7  # a shadow: darker, same colour
        if t >= 30:
            frame *= 1.15  # a lighting step
        if t % 9 == 4:
            frame = rng.integers(0, 256, plate.shape).astype(np.float32)  # clutter: new modes everywhere
        yield t, np.clip(frame, 0, 255).astype(np.uint8)


@pytest.mark.parametrize(
    "params",
    [
        MixtureParameters(),
        MixtureParameters(detect_shadows=False),
        MixtureParameters(history=40, var_threshold=25.0, n_mixtures=3, background_ratio=0.7, shadow_value=90),
        MixtureParameters(shadow_value=0),
        MixtureParameters(var_threshold_gen=4.0, var_init=10.0, var_min=2.0, var_max=30.0, complexity_reduction=0.2),
    ],
)
def test_labels_and_background_match_opencv(params):
    ref = _opencv(params)
    model = GaussianMixtureBackground((W, H), params)
    seen = set()
    for t, frame in _frames(45):
        rate = -1.0 if t < 15 else (0.02 if t % 5 else 0.0)
        want = ref.apply(frame, learningRate=rate)
        got = model.apply(frame, learning_rate=rate)
        np.testing.assert_array_equal(got, want, err_msg=f"labels of frame {t}")
        np.testing.assert_array_equal(model.background_image(), ref.getBackgroundImage(), err_msg=f"frame {t}")
        seen.update(np.unique(got).tolist())
    # The scene exercised every label, and the clutter filled every mode of some pixels.
    assert seen == ({0, 255} if not params.detect_shadows else {0, params.shadow_value, 255})
    assert model._modes.max() == params.n_mixtures


def test_a_moving_protection_matches_opencv_pixel_by_pixel():
    """Where the mask is, a protected frame is OpenCV's labelling at rate 0 and then learning of the taught
    frame; elsewhere one plain apply.  A moving mask gives each pixel its own history, so the reference is
    one OpenCV model of a 1 x 1 image per sampled pixel (each pixel's mixture is its own)."""
    params = MixtureParameters()
    model = GaussianMixtureBackground((W, H), params)
    sample = [(y, x) for y in range(0, H, 3) for x in range(0, W, 4)]
    refs = [_opencv(params) for _ in sample]
    ys, xs = np.array(sample).T
    for t, frame in _frames(40, seed=1):
        protect = None
        if t % 4 != 1:  # the first frame too: OpenCV learns it at rate 1/2 whatever it is asked
            protect = np.zeros((H, W), np.uint8)
            protect[8:32, max(0, 2 * t % 40) : 2 * t % 40 + 16] = 255
        rate = -1.0 if t < 10 else 0.01
        got = model.apply(frame, learning_rate=rate, protect=protect)
        # The rate of the learning update, from the model's frame count (a protected frame counts twice):
        # the references, whose counts differ, are given it.
        n = model.n_frames
        used = rate if rate >= 0 and n > 1 else 1.0 / min(2 * n, params.history)
        want = np.empty(len(sample), np.uint8)
        bg = np.empty((len(sample), 3), np.uint8)
        for i, (ref, (y, x)) in enumerate(zip(refs, sample, strict=True)):
            pixel = frame[y : y + 1, x : x + 1]
            if protect is not None and (protect[y, x] or t == 0):  # the first frame is learned twice everywhere
                want[i] = ref.apply(pixel, learningRate=0.0)[0, 0]
                taught = ref.getBackgroundImage() if protect[y, x] else pixel
                ref.apply(taught, learningRate=used)
            else:
                want[i] = ref.apply(pixel, learningRate=used)[0, 0]
            bg[i] = ref.getBackgroundImage()[0, 0]
        np.testing.assert_array_equal(got[ys, xs], want, err_msg=f"labels of frame {t}")
        np.testing.assert_array_equal(model.background_image()[ys, xs], bg, err_msg=f"background of frame {t}")


def test_unprotected_pixels_of_a_protected_frame_are_labelled_and_learned_by_one_plain_update():
    """Outside the mask a protected frame is OpenCV's ``apply(frame, rate)``; inside, labelling at rate 0 and
    learning the taught frame.  Each pixel evolves on its own, so with a fixed mask two OpenCV models, one fed
    each way, give the model's labels and background outside and inside the mask."""
    params = MixtureParameters()
    plain = _opencv(params)  # the protected frames as one plain apply at the learning pass's rate
    shielded = _opencv(params)  # as labelling at rate 0, then learning the taught frame
    model = GaussianMixtureBackground((W, H), params)
    protect = np.zeros((H, W), np.uint8)
    protect[6:30, 12:44] = 255
    inside = protect > 0
    for t, frame in _frames(40, seed=4):
        mask = protect if t % 3 else None
        rate = -1.0 if t < 10 else 0.02
        got = model.apply(frame, learning_rate=rate, protect=mask)
        # The rate the model learned this frame at (OpenCV's rule, with both calls of a protected frame counted).
        n = model.n_frames
        used = rate if rate >= 0 and n > 1 else 1.0 / min(2 * n, params.history)
        want_plain = plain.apply(frame, learningRate=used)
        if mask is None:
            want_shielded = shielded.apply(frame, learningRate=used)
        else:
            want_shielded = shielded.apply(frame, learningRate=0.0)
            taught = frame.copy()
            cv2.copyTo(shielded.getBackgroundImage(), protect, taught)
            shielded.apply(taught, learningRate=used)
        np.testing.assert_array_equal(got, np.where(inside, want_shielded, want_plain), err_msg=f"labels {t}")
        bg = np.where(inside[..., None], shielded.getBackgroundImage(), plain.getBackgroundImage())
        np.testing.assert_array_equal(model.background_image(), bg, err_msg=f"background of frame {t}")
    assert len(np.unique(got)) == 3  # background, shadow and foreground all occur


def test_a_subject_standing_still_is_not_absorbed_where_protected():
    rng = np.random.default_rng(2)
    plate = rng.integers(40, 200, (H, W, 3), dtype=np.uint8)
    model = GaussianMixtureBackground((W, H))
    for _ in range(20):
        model.apply(plate)
    still = plate.copy()
    still[10:30, 20:40] = 250
    protect = np.zeros((H, W), np.uint8)
    protect[8:32, 18:42] = 255
    free = GaussianMixtureBackground((W, H))
    for _ in range(20):
        free.apply(plate)
    for _ in range(80):
        model.apply(still, learning_rate=0.05, protect=protect)
        free.apply(still, learning_rate=0.05)
    assert (model.apply(still, learning_rate=0.0)[12:28, 22:38] == 255).all()
    assert (free.apply(still, learning_rate=0.0)[12:28, 22:38] == 0).mean() > 0.9
    np.testing.assert_array_equal(model.background_image()[12:28, 22:38], plate[12:28, 22:38])


def test_the_automatic_rate_and_a_restart_count_frames_as_opencv_does():
    model = GaussianMixtureBackground((W, H))
    ref = _opencv(MixtureParameters())
    frames = [f for _, f in _frames(6, seed=3)]
    for f in frames[:3]:
        np.testing.assert_array_equal(model.apply(f), ref.apply(f))
    assert model.n_frames == 3
    # A rate >= 1 starts the model again from this frame.
    np.testing.assert_array_equal(model.apply(frames[3], learning_rate=1.0), ref.apply(frames[3], learningRate=1.0))
    assert model.n_frames == 1
    np.testing.assert_array_equal(model.background_image(), ref.getBackgroundImage())
    protect = np.full((H, W), 255, np.uint8)
    model.apply(frames[4], learning_rate=0.1, protect=protect)
    assert model.n_frames == 3  # labelling and learning: two of OpenCV's frames


def test_row_spans_model_their_pixels_as_the_whole_image_does_and_leave_the_rest():
    """Inside the spans labels and background equal a whole-image model's, protected frames included;
    outside, labels are 0 and the mixture keeps the state it had when the spans were set."""
    rng = np.random.default_rng(5)
    spans = np.sort(rng.integers(0, W + 1, (H, 2)), axis=1)
    spans[::7] = 0  # some rows not modelled at all
    spans[3] = (0, W)  # and one whole row
    inside = (np.arange(W)[None, :] >= spans[:, :1]) & (np.arange(W)[None, :] < spans[:, 1:])
    whole = GaussianMixtureBackground((W, H))
    part = GaussianMixtureBackground((W, H))
    protect = np.zeros((H, W), np.uint8)
    protect[6:30, 12:44] = 255
    frozen = None
    seen = set()
    for t, frame in _frames(40, seed=6):
        if t == 8:
            part.restrict(spans)
            frozen = part.background_image()
        mask = protect if t % 3 and t > 2 else None
        rate = -1.0 if t < 10 else 0.02
        want = whole.apply(frame, learning_rate=rate, protect=mask)
        got = part.apply(frame, learning_rate=rate, protect=mask)
        if frozen is None:
            np.testing.assert_array_equal(got, want)
            continue
        np.testing.assert_array_equal(got[inside], want[inside], err_msg=f"labels of frame {t}")
        seen.update(np.unique(got[inside]).tolist())
        assert not got[~inside].any()
        bg = part.background_image()
        np.testing.assert_array_equal(bg[inside], whole.background_image()[inside], err_msg=f"background {t}")
        np.testing.assert_array_equal(bg[~inside], frozen[~inside])
    assert 0 < inside.mean() < 1 and seen == {0, 127, 255}
    np.testing.assert_array_equal(part.spans, spans)
    part.restrict(None)
    assert part.spans is None
    with pytest.raises(ValueError, match=r"row spans must be \(48, 2\) integers"):
        part.restrict(np.zeros((H, 3), np.int64))


def test_bad_input_is_refused_with_what_was_expected():
    model = GaussianMixtureBackground((W, H))
    with pytest.raises(ValueError, match=r"BGR frame of shape \(48, 64, 3\) uint8"):
        model.apply(np.zeros((H, W), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        model.apply(np.zeros((H, W, 3), np.float32))
    with pytest.raises(ValueError, match=r"protection mask of shape \(48, 64\)"):
        model.apply(np.zeros((H, W, 3), np.uint8), protect=np.ones((H + 1, W), np.uint8))
    with pytest.raises(ValueError, match="cannot be combined"):
        model.apply(np.zeros((H, W, 3), np.uint8), learning_rate=1.0, protect=np.ones((H, W), np.uint8))
    with pytest.raises(ValueError, match="var_min <= var_init <= var_max"):
        MixtureParameters(var_init=100.0)
    with pytest.raises(ValueError, match="modes per pixel"):
        MixtureParameters(n_mixtures=0)
    with pytest.raises(ValueError, match="255 is foreground"):
        MixtureParameters(shadow_value=255)
    with pytest.raises(ValueError, match="history"):
        MixtureParameters(history=0)
    with pytest.raises(ValueError, match="size must be positive"):
        GaussianMixtureBackground((0, 10))


def test_ties_between_modes_are_ordered_as_opencv_orders_them():
    # Rates of 1/2 and no pruning prior make equal weights common (exact binary fractions): which of two
    # equally weighted modes comes first decides the background image and the labels that follow.
    params = MixtureParameters(complexity_reduction=0.0, n_mixtures=3, background_ratio=0.6)
    ref = _opencv(params)
    model = GaussianMixtureBackground((W, H), params)
    rng = np.random.default_rng(4)
    levels = np.array([40, 120, 200], np.uint8)
    for t in range(30):
        frame = np.repeat(levels[rng.integers(0, 3, (H, W))][..., None], 3, axis=2)
        rate = [0.5, 0.25, 0.0][t % 3]
        np.testing.assert_array_equal(model.apply(frame, learning_rate=rate), ref.apply(frame, learningRate=rate))
        np.testing.assert_array_equal(model.background_image(), ref.getBackgroundImage(), err_msg=f"frame {t}")
