"""Sensor noise statistics and seeding."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvpose.simulate.sensor_noise import SensorNoiseConfig, add_sensor_noise


def test_read_noise_has_zero_mean_and_sigma_std_on_a_flat_image():
    sigma = 2.0 / 255.0
    img = np.full((240, 320, 3), 0.5, dtype=np.float32)
    out = add_sensor_noise(img, SensorNoiseConfig(sigma=sigma, shot=0.0), frame=3, camera_index=1)
    diff = out.astype(np.float64) - 0.5
    assert out.dtype == np.float32 and out.shape == img.shape
    assert abs(diff.mean()) < 4 * sigma / np.sqrt(diff.size)
    assert diff.std() == pytest.approx(sigma, rel=0.01)


@pytest.mark.parametrize("level", [0.25, 0.75])
def test_shot_noise_variance_grows_with_intensity(level):
    cfg = SensorNoiseConfig(sigma=0.004, shot=5e-4)
    img = np.full((200, 200, 3), level, dtype=np.float32)
    diff = add_sensor_noise(img, cfg, 0, 0).astype(np.float64) - level
    assert diff.var() == pytest.approx(cfg.sigma**2 + cfg.shot * level, rel=0.03)


def test_seeded_per_frame_and_camera():
    img = np.random.default_rng(0).uniform(0.1, 0.9, (30, 40, 3)).astype(np.float32)
    cfg = SensorNoiseConfig(seed=5)
    a = add_sensor_noise(img, cfg, 7, 2)
    assert np.array_equal(a, add_sensor_noise(img, cfg, 7, 2))
    assert not np.array_equal(a, add_sensor_noise(img, cfg, 8, 2))
    assert not np.array_equal(a, add_sensor_noise(img, cfg, 7, 1))
    assert not np.array_equal(a, add_sensor_noise(img, SensorNoiseConfig(seed=6), 7, 2))
    assert a.min() >= 0.0 and a.max() <= 1.0


def test_blur_is_a_gaussian_blur_before_the_noise():
    img = np.zeros((40, 40, 3), dtype=np.float32)
    img[::4] = 1.0
    cfg = SensorNoiseConfig(sigma=0.0, shot=0.0, blur_sigma_px=1.0)
    ref = cv2.GaussianBlur(img, (0, 0), 1.0, borderType=cv2.BORDER_REFLECT)
    np.testing.assert_allclose(add_sensor_noise(img, cfg, 0, 0), ref, atol=1e-6)


def test_bad_input():
    with pytest.raises(ValueError, match="shape"):
        add_sensor_noise(np.zeros((4, 4)), SensorNoiseConfig(), 0, 0)
