import dataclasses

import cv2
import numpy as np
import pytest

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.preprocess.background_model import BackgroundModel, SegmentationConfig


def _camera(w=80, h=60):
    K = np.array([[60.0, 0, w / 2], [0, 60.0, h / 2], [0, 0, 1]])
    return PinholeCamera("c", (w, h), K, np.zeros(5), np.eye(3), np.zeros(3))


def _opencv_mixture(plate, cfg):
    """OpenCV's MOG2 fed the plate as BackgroundModel feeds its own mixture (the same noise)."""
    ref = cv2.createBackgroundSubtractorMOG2(history=cfg.history, varThreshold=cfg.var_threshold, detectShadows=True)
    ref.setShadowThreshold(cfg.shadow_threshold)
    rng = np.random.default_rng(cfg.seed)
    base = plate.astype(np.float32)
    for _ in range(cfg.plate_feeds):
        noisy = base + rng.normal(0.0, cfg.plate_noise, base.shape).astype(np.float32)
        ref.apply(np.clip(noisy, 0, 255).astype(np.uint8), learningRate=-1)
    return ref


def test_protected_pixels_are_learned_from_the_models_own_background():
    # The mixture labels the frame as it is, but learns the protected pixels (the subject) from its own
    # background image: the same as OpenCV's MOG2 labelling the frame at rate 0 and then learning a copy of
    # it with its background image written under the protected pixels.
    rng = np.random.default_rng(0)
    plate = rng.integers(40, 200, (60, 80, 3), dtype=np.uint8)
    cfg = SegmentationConfig(gain_compensation=False, learning_rate=0.05)
    model = BackgroundModel(_camera(), plate, cfg)
    ref = _opencv_mixture(plate, cfg)
    np.testing.assert_array_equal(model.mixture.background_image(), ref.getBackgroundImage())
    for t in range(8):
        frame = plate.copy()
        frame[20:40, 10 + 3 * t : 30 + 3 * t] = 250  # a bright subject moving right
        protect = np.zeros((60, 80), np.uint8)
        protect[18:42, 8 + 3 * t : 32 + 3 * t] = 255
        got = model._mixture(frame, True, protect)
        want = ref.apply(frame, learningRate=0.0)
        taught = frame.copy()
        where = protect > 0
        taught[where] = ref.getBackgroundImage()[where]
        ref.apply(taught, learningRate=cfg.learning_rate)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(model.mixture.background_image(), ref.getBackgroundImage())
    # The subject was never learned: it is still foreground where it stands now.
    assert (model._mixture(frame, False, None)[25:35, 35:45] == 255).all()
    # Without protection the same frames teach it (learned into the background at this rate).
    free = BackgroundModel(_camera(), plate, cfg)
    still = plate.copy()
    still[20:40, 30:50] = 250
    for _ in range(60):
        free._mixture(still, True, None)
    assert (free._mixture(still, False, None)[25:35, 35:45] != 255).mean() > 0.5
    assert cv2.countNonZero(protect) > 0


def test_a_restricted_model_gives_the_whole_image_mask_wherever_it_is_read():
    """Segmenting only around the read pixels (by the morphology's reach) leaves the mask there unchanged,
    with specks, thin bars and holes of the morphology's sizes on both sides of the read region's border."""
    w, h = 160, 120
    rng = np.random.default_rng(3)
    plate = rng.integers(40, 200, (h, w, 3), dtype=np.uint8)
    # At 160 px wide: opening 1 px, closing 3 px, dilation 1 px (the sizes are given at 640 px).
    cfg = SegmentationConfig(gain_compensation=False, learning_rate=0.05, open_px=4, close_px=12, dilate_px=4)
    whole = BackgroundModel(_camera(w, h), plate, cfg)
    part = BackgroundModel(_camera(w, h), plate, cfg)
    assert part.morphology_reach_px == 2 * 1 + 2 * 3 + 1
    read = np.zeros((h, w), np.uint8)
    cv2.circle(read, (80, 60), 35, 255, -1)
    part.restrict_to(read)
    modelled = part.mixture.spans
    assert modelled is not None and (modelled[:, 1] - modelled[:, 0]).sum() < 0.6 * w * h
    differs = 0
    for t in range(12):
        frame = plate.copy()
        for _ in range(250):  # foreground specks and bars of 1-8 px everywhere, and holes of 1-6 px in them
            x, y = rng.integers(0, w), rng.integers(0, h)
            frame[y : y + rng.integers(1, 9), x : x + rng.integers(1, 9)] = 250
            x, y = rng.integers(0, w), rng.integers(0, h)
            frame[y : y + rng.integers(1, 7), x : x + rng.integers(1, 7)] = plate[y : y + 6, x : x + 6][:1, :1]
        protect = np.zeros((h, w), np.uint8)
        protect[40:80, 60 + 2 * t : 90 + 2 * t] = 255
        want = whole.foreground(frame, protect=protect)
        got = part.foreground(frame, protect=protect)
        at = read > 0
        np.testing.assert_array_equal(got[at], want[at], err_msg=f"frame {t}")
        differs += int((got != want).sum())
        assert want[at].any() and (want[at] == 0).any()
    assert differs > 0  # outside, the restricted model labels nothing
    part.restrict_to(None)
    assert part.mixture.spans is None


def _fed_alone(plate, cfg):
    """One camera's model built the direct way: its own generator, its feeds, then its gain sample."""
    from mvpose.preprocess.gaussian_mixture import GaussianMixtureBackground, MixtureParameters

    h, w = plate.shape[:2]
    mixture = GaussianMixtureBackground(
        (w, h), MixtureParameters(history=cfg.history, var_threshold=cfg.var_threshold, shadow_threshold=0.5)
    )
    rng = np.random.default_rng(cfg.seed)
    base = plate.astype(np.float32)
    for _ in range(cfg.plate_feeds):
        noisy = base + rng.normal(0.0, cfg.plate_noise, base.shape).astype(np.float32)
        mixture.apply(np.clip(noisy, 0, 255).astype(np.uint8), learning_rate=-1.0)
    grey = cv2.cvtColor(plate, cv2.COLOR_BGR2GRAY).ravel()
    idx = rng.choice(grey.size, size=min(grey.size, 4000), replace=False)
    return mixture, idx[(grey[idx] > 20) & (grey[idx] < 235)]


@pytest.mark.parametrize("n_threads", [1, 2])
def test_plates_fed_together_give_the_models_fed_one_by_one(n_threads):
    """Cameras of one size share their plate noise (drawn once per feed); each model must end as if fed alone:
    the same mixture state and the same gain-compensation sample, for two sizes and two seeds."""
    from mvpose.preprocess.background_model import _build_models

    rng = np.random.default_rng(1)
    sizes = [(80, 60), (80, 60), (64, 48), (80, 60)]
    plates = [rng.integers(40, 200, (h, w, 3), dtype=np.uint8) for w, h in sizes]
    cfg = SegmentationConfig(plate_feeds=6)
    jobs = [(_camera(w, h), p, None) for (w, h), p in zip(sizes, plates, strict=True)]
    together = _build_models(jobs, cfg, n_threads)
    other_seed = dataclasses.replace(cfg, seed=3)
    together += _build_models(jobs[:1], other_seed, n_threads)
    alone = [_fed_alone(p, cfg) for p in plates] + [_fed_alone(plates[0], other_seed)]
    for a, (mixture, sample) in zip(together, alone, strict=True):
        np.testing.assert_array_equal(a.mixture._state, mixture._state)
        np.testing.assert_array_equal(a.mixture._modes, mixture._modes)
        np.testing.assert_array_equal(a._sample, sample)
        assert a.mixture.n_frames == mixture.n_frames == 6 and len(a._sample) > 50
    # Different plates of one size learned different models; another seed drew other noise.
    assert not np.array_equal(together[0].mixture._state, together[1].mixture._state)
    assert not np.array_equal(together[0].mixture._state, together[4].mixture._state)
