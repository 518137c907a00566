import cv2
import numpy as np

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
