"""Segmentation for complex environments (mvpose.preprocess.robust_background): gains from trusted pixels,
noise learned from the clip, shadows that keep the texture, plates combined with the clip."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.preprocess.background_model import BackgroundModel, SegmentationConfig
from mvpose.preprocess.robust_background import (
    channel_gains,
    chi3_quantile,
    deviation_scale,
    false_shadows,
    fuse_plate,
    noise_levels,
    normalise,
)

W, H = 160, 120


def _camera() -> PinholeCamera:
    K = np.array([[150.0, 0.0, (W - 1) / 2], [0.0, 150.0, (H - 1) / 2], [0.0, 0.0, 1.0]])
    return PinholeCamera("cam", (W, H), K, np.zeros(5), np.eye(3), np.array([0.0, 0.0, 4.0]))


def _textured_plate(seed: int = 0) -> np.ndarray:
    """A plate of fine high-contrast texture (2 x 2 px cells) over mid grey levels."""
    rng = np.random.default_rng(seed)
    cells = rng.integers(50, 200, size=(H // 2, W // 2, 3))
    return np.repeat(np.repeat(cells, 2, axis=0), 2, axis=1).astype(np.uint8)


def _gained(image: np.ndarray, gain) -> np.ndarray:
    """The closed-form gain change of a camera: every channel scaled, rounded, saturated."""
    return np.clip(np.rint(image.astype(np.float64) * np.asarray(gain)), 0, 255).astype(np.uint8)


def test_channel_gains_recover_a_closed_form_gain_change():
    plate = _textured_plate()
    gain = np.array([0.88, 0.9, 0.93])  # BGR: a light switched off (-10 %) with a slight colour shift
    np.testing.assert_allclose(channel_gains(_gained(plate, gain), plate), gain, atol=0.003)
    np.testing.assert_allclose(channel_gains(_gained(plate, 1.12), plate), 1.12, atol=0.003)
    # Dividing it out restores the plate within the rounding of the two steps.
    back = normalise(_gained(plate, gain), gain)
    assert np.abs(back.astype(int) - plate).max() <= 1


def test_gain_from_trusted_pixels_ignores_what_the_model_labelled_foreground():
    plate = _textured_plate()
    model = BackgroundModel(_camera(), plate, SegmentationConfig(trusted_gain=True, plate_feeds=6, dilate_px=0))
    first = model.foreground(_gained(plate, 1.0), learn=False)
    assert np.count_nonzero(first) == 0
    # A dark object over 45 % of the image and a -10 % gain: the gain is read from the rest.
    frame = _gained(plate, 0.9)
    frame[:, : int(0.45 * W)] = 20
    model._trusted = np.ones(len(model._sample), bool)
    model._trusted[np.divmod(model._sample, W)[1] < int(0.45 * W) + 2] = False
    mask = model.foreground(frame, learn=False)
    np.testing.assert_allclose(model.last_gain, 0.9, atol=0.005)
    assert np.count_nonzero(mask[:, int(0.45 * W) + 2 :]) == 0  # the rest is background again
    assert np.count_nonzero(mask[:, : int(0.45 * W) - 2]) > 0.95 * H * (int(0.45 * W) - 2)


def test_without_trust_the_median_gain_is_pulled_by_a_large_object():
    plate = _textured_plate()
    frame = _gained(plate, 0.9)
    frame[:, : int(0.6 * W)] = 20
    assert abs(channel_gains(frame, plate)[0] - 0.9) > 0.05  # what the trusted pixels avoid


def _noisy_frames(plate, sigma_map, n, seed):
    rng = np.random.default_rng(seed)
    noise = rng.normal(size=(n, H, W, 3)) * sigma_map[None, :, :, None]
    return np.clip(np.rint(plate[None].astype(np.float64) + noise), 0, 255).astype(np.uint8)


def test_the_noise_model_recovers_a_known_per_pixel_noise():
    plate = np.full((H, W, 3), 120, np.uint8)
    sigma = np.where(np.arange(W)[None, :] < W // 2, 2.0, 8.0) * np.ones((H, 1))
    samples = _noisy_frames(plate, sigma, 40, 1)
    valid = np.ones(samples.shape[:3], bool)
    valid[:, :20, :20] = False  # a corner never seen: filled from its neighbours
    est = noise_levels(samples, valid, plate, quantile=0.9)
    inner = np.s_[30:-30]
    left, right = est[inner, 10 : W // 2 - 3], est[inner, W // 2 + 3 : -10]
    # The 3 x 3 maximum makes it a slight over-estimate, never an under-estimate.
    assert np.median(left) == pytest.approx(2.0, rel=0.2) and np.median(right) == pytest.approx(8.0, rel=0.2)
    assert np.isfinite(est).all() and np.median(est[:20, :20]) == pytest.approx(2.0, rel=0.3)
    assert chi3_quantile(0.5) == pytest.approx(1.5382, abs=1e-4)


def test_noise_learned_from_the_clip_makes_noisy_pixels_quiet_and_keeps_a_subject():
    """A plate and frames with known noise: sigma 1.5 on the left half, 9 (texture under compression) on the right."""
    plate = _textured_plate(3)
    sigma = np.where(np.arange(W)[None, :] < W // 2, 1.5, 9.0) * np.ones((H, 1))
    samples = _noisy_frames(plate, sigma, 30, 2)
    noise = noise_levels(samples, np.ones(samples.shape[:3], bool), plate)
    cfg = SegmentationConfig(plate_feeds=6, dilate_px=0, open_px=0, close_px=0)
    plain = BackgroundModel(_camera(), plate, cfg)
    robust = BackgroundModel(_camera(), plate, dataclasses.replace(cfg, noise_model=True), noise=noise)
    np.testing.assert_allclose(robust.deviation_scale[:, : W // 2 - 2], 1.0)
    assert robust.deviation_scale[:, W // 2 + 2 :].max() < 0.5
    frame = _noisy_frames(plate, sigma, 1, 9)[0]
    frame[40:80, 100:130] = np.clip(plate[40:80, 100:130].astype(int) + 70, 0, 255)  # a subject, 70 levels off
    subject = np.zeros((H, W), bool)
    subject[40:80, 100:130] = True
    fg_plain = plain.foreground(frame, learn=False) > 0
    fg_robust = robust.foreground(frame, learn=False) > 0
    assert fg_plain[~subject].mean() > 0.1  # the noisy half is speckle for the plate-trusting model
    assert fg_robust[~subject].mean() < 0.01
    assert fg_robust[subject].mean() > 0.9


def test_deviation_scale_is_one_where_the_noise_is_below_the_reference():
    scale = deviation_scale(np.array([[1.0, 3.0, 6.0, np.nan]]), 3.0)
    np.testing.assert_allclose(scale, [[1.0, 1.0, 0.5, 1.0]])
    plate = np.full((4, 4, 3), 100, np.uint8)
    frame = np.full((4, 4, 3), 140, np.uint8)
    out = normalise(frame, np.ones(3), plate, np.full((4, 4), 0.5, np.float32))
    assert (out == 120).all()


def test_a_shadow_keeps_the_texture_and_clothes_do_not():
    plate = _textured_plate(5)
    frame = plate.copy()
    frame[:, :60] = (plate[:, :60] * 0.7).astype(np.uint8)  # a cast shadow: a darker copy, texture kept
    frame[:, 100:] = 90  # flat grey clothes over the texture, darker than most of it
    shadow = np.zeros((H, W), bool)
    shadow[:, :60] = True
    shadow[:, 100:] = True
    wrong = false_shadows(frame, plate, shadow)
    assert wrong[:, 4:56].mean() < 0.02  # the real shadow stays a shadow
    assert wrong[:, 104:-4].mean() > 0.95
    flat = np.full((H, W, 3), 120, np.uint8)  # on a flat background the test cannot tell: the shadow stays
    assert not false_shadows(np.full((H, W, 3), 80, np.uint8), flat, np.ones((H, W), bool)).any()


def test_a_shadow_stays_a_shadow_up_to_its_own_edge_and_a_thin_rim_is_left_alone():
    plate = _textured_plate(8)
    frame = plate.copy()
    frame[20:60, 20:50] = (plate[20:60, 20:50] * 0.6).astype(np.uint8)  # a cast shadow beside the subject's feet
    frame[20:60, 50:70] = 30  # the subject, dark and flat, labelled foreground
    shadow = np.zeros((H, W), bool)
    shadow[20:60, 20:50] = True
    # Every pixel of the shadow, its edges against the lit floor and the subject included, keeps the texture
    # (the window's lit floor and subject pixels are not compared: their step is not the surface's texture).
    assert not false_shadows(frame, plate, shadow).any()
    # A rim one pixel wide around a flat subject, darker than the floor: too few shadow pixels to tell.
    frame = plate.copy()
    frame[30:90, 60:100] = 60
    rim = np.zeros((H, W), bool)
    rim[29:91, 59:101] = True
    rim[30:90, 60:100] = False
    frame[rim] = (plate[rim] * 0.5).astype(np.uint8) + 20  # a blend of subject and floor: no texture of its own
    assert not false_shadows(frame, plate, rim).any()
    # The same flat colour over a whole region the mixture calls shadow is clothes, not a shadow.
    clothes = np.zeros((H, W), bool)
    clothes[30:90, 60:100] = True
    assert false_shadows(frame, plate, clothes)[33:87, 63:97].mean() > 0.95


def test_plates_are_kept_only_where_the_clip_never_shows_the_scene():
    plate = _textured_plate(6)
    clip = _gained(plate, 1.1)
    clip[:10] = 0  # something moved since the plate was taken: the clip is right
    seen = np.ones((H, W), bool)
    seen[50:70, 50:70] = False  # where the subject stood all the time
    fused = fuse_plate(plate, clip, seen)
    np.testing.assert_array_equal(fused[seen], clip[seen])
    # The plate fills the rest, brought to the clip's gain.
    assert np.abs(fused[~seen].astype(int) - _gained(plate, 1.1)[~seen]).max() <= 2


def test_clothes_the_mixture_takes_for_shadow_are_foreground_or_disputed():
    rng = np.random.default_rng(7)  # a grey floor of fine texture, and grey clothes darker than all of it
    cells = rng.integers(130, 200, size=(H // 2, W // 2, 1)).repeat(3, axis=2)
    plate = np.repeat(np.repeat(cells, 2, axis=0), 2, axis=1).astype(np.uint8)
    cfg = SegmentationConfig(plate_feeds=6, dilate_px=0, open_px=0, close_px=0)
    frame = plate.copy()
    frame[30:90, 20:60] = (plate[30:90, 20:60] * 0.7).astype(np.uint8)  # a cast shadow
    frame[30:90, 100:140] = 115  # flat clothes, darker than the floor: "shadow" to MOG2
    plain = BackgroundModel(_camera(), plate, cfg).foreground(frame, learn=False)
    textured = BackgroundModel(_camera(), plate, dataclasses.replace(cfg, shadow_texture=True))
    fg = textured.foreground(frame, learn=False)
    assert (plain[30:90, 100:140] == 255).mean() < 0.5  # most of the clothes are shadow to the plain model
    assert (fg[32:88, 102:138] == 255).mean() > 0.95
    assert (fg[34:86, 24:56] == 255).mean() < 0.05  # the real shadow is still no foreground
    disputed = BackgroundModel(_camera(), plate, dataclasses.replace(cfg, shadow_disputed=True))
    marked = disputed.foreground(frame, learn=False)
    assert (marked[34:86, 24:56] == 128).mean() > 0.9  # shadows are doubtful hits for carving
    assert set(np.unique(marked).tolist()) <= {0, 128, 255}


def test_small_regions_are_dropped_and_large_ones_kept():
    from mvpose.preprocess.robust_background import drop_small_regions

    mask = np.zeros((H, W), np.uint8)
    mask[10:40, 10:30] = 255  # 600 px: a person
    mask[60:63, 80:83] = 255  # 9 px of speckle
    mask[100, 150] = 255
    out = drop_small_regions(mask, 50)
    assert (out[10:40, 10:30] == 255).all() and np.count_nonzero(out) == 600
    assert drop_small_regions(out, 50) is out  # nothing small left: unchanged
    model = BackgroundModel(
        _camera(), _textured_plate(), SegmentationConfig(plate_feeds=6, dilate_px=0, min_region_px=400)
    )
    assert model._min_region == round(400 * (W / 640) ** 2)


def test_a_part_of_the_subject_cut_off_by_a_gap_is_kept_and_speckle_far_away_is_not():
    from mvpose.preprocess.robust_background import drop_small_regions

    mask = np.zeros((H, W), np.uint8)
    mask[40:100, 60:80] = 255  # the subject's body
    mask[26:34, 66:74] = 255  # 64 px: its head over a neck labelled shadow, 6 px above the body
    mask[10:18, 140:148] = 255  # 64 px of speckle far from anything
    out = drop_small_regions(mask, 100, keep_near_px=8)
    assert (out[26:34, 66:74] == 255).all()
    assert not out[10:18, 140:148].any()
    assert (out[40:100, 60:80] == 255).all()
    # Without the margin both small regions go.
    assert not drop_small_regions(mask, 100)[26:34, 66:74].any()
    assert drop_small_regions(mask, 100, keep_near_px=100) is mask  # everything near a large region: unchanged
    model = BackgroundModel(_camera(), _textured_plate(), SegmentationConfig(plate_feeds=6, min_region_keep_near_px=24))
    assert model._min_region_near == round(24 * W / 640)


def _striped_subject_scene():
    """A 640 x 480 floor of fine grey texture and a subject on it: a torso of horizontal white and blue stripes
    (4 px each, like the demo sequence's shirt) over flat grey trousers darker than the floor (shadow to MOG2)."""
    w, h = 640, 480
    rng = np.random.default_rng(11)
    cells = rng.integers(130, 200, size=(h // 2, w // 2, 1)).repeat(3, axis=2)
    plate = np.repeat(np.repeat(cells, 2, axis=0), 2, axis=1).astype(np.uint8)
    frame = plate.copy()
    subject = np.zeros((h, w), bool)
    subject[150:250, 280:360] = True  # torso
    subject[250:380, 290:350] = True  # trousers
    rows = np.arange(150, 250)
    stripes = np.where(((rows - 150) // 4)[:, None, None] % 2 == 0, (240, 240, 240), (170, 70, 40))
    frame[150:250, 280:360] = stripes.astype(np.uint8)
    frame[250:380, 290:350] = 115
    noise = (frame.astype(np.float64) + rng.normal(0.0, 1.5, frame.shape)).clip(0, 255).astype(np.uint8)
    K = np.array([[600.0, 0.0, (w - 1) / 2], [0.0, 600.0, (h - 1) / 2], [0.0, 0.0, 1.0]])
    camera = PinholeCamera("cam", (w, h), K, np.zeros(5), np.eye(3), np.array([0.0, 0.0, 4.0]))
    return camera, plate, noise, subject


@pytest.mark.parametrize("trim", [False, True])
def test_a_striped_subject_stays_one_solid_blob_under_the_robust_steps(trim):
    """The robust steps together (blur, noise scaling, trusted gain, texture test, speckle removal) keep a striped
    torso and flat trousers the mixture takes for shadow one solid region; with ``trim_rim`` the rim the blur adds
    round the silhouette is taken off (the plain model's mask is 1 px wider than the subject, from its dilation)."""
    import cv2

    from mvpose.preprocess.robust_background import smooth

    camera, plate, frame, subject = _striped_subject_scene()
    cfg = SegmentationConfig(
        plate_feeds=6,
        noise_model=True,
        smooth_px=1.5,
        trusted_gain=True,
        shadow_texture=True,
        min_region_px=200,
        trim_rim=trim,
    )
    model = BackgroundModel(camera, smooth(plate, 1.5), cfg, noise=np.full(subject.shape, 2.0), texture_plate=plate)
    fg = model.foreground(frame, learn=False) == 255
    inner = cv2.erode(subject.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert fg[inner].all()  # no hole, no stripe, inside the body
    n, _ = cv2.connectedComponents(fg.astype(np.uint8), connectivity=8)
    assert n == 2  # background and one region
    distance = cv2.distanceTransform((~subject).astype(np.uint8), cv2.DIST_L2, 3)
    assert fg[distance > 6].mean() < 1e-4  # nothing away from the subject
    rim = fg[(distance > 1.5) & (distance <= 3.5)].mean()  # 2-3 px outside the subject
    if trim:
        assert rim < 0.05
    else:
        assert rim > 0.3  # the blur's rim: what trim_rim is for


def test_the_blur_rim_is_trimmed_where_the_sharp_frame_shows_the_plate_and_the_interior_is_kept():
    from mvpose.preprocess.robust_background import trim_blur_rim

    plate = _textured_plate(5)
    frame = plate.copy()
    frame[40:80, 60:100] = 230  # the subject
    frame[55:65, 75:85] = plate[55:65, 75:85]  # clothes the plate's colour, inside the body
    mask = np.zeros((H, W), np.uint8)
    mask[37:83, 57:103] = 255  # the subject grown by 3 px, as a blur makes it
    out = trim_blur_rim(mask, frame, plate, np.ones(3), 3, 8.0)
    expected = np.zeros((H, W), np.uint8)
    expected[40:80, 60:100] = 255
    np.testing.assert_array_equal(out, expected)  # the rim is off; the interior patch is kept
    gained = _gained(frame, 1.2)
    np.testing.assert_array_equal(trim_blur_rim(mask, gained, plate, np.full(3, 1.2), 3, 8.0), expected)
    assert trim_blur_rim(mask, frame, plate, np.ones(3), 0, 8.0) is mask  # no reach: unchanged
