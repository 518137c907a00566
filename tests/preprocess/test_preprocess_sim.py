"""§3.3 pre-processing on simulated sequences with ground truth (distractors, train, shadows, lighting step)."""

import dataclasses

import cv2
import numpy as np
import pytest
from scipy import ndimage

from mvpose.preprocess.foreground_features import Preprocessor
from mvpose.sequence import open_sequence
from tests.preprocess.conftest import subject_silhouettes

LIBRARY_SCALE = 60.0  # px/m


def _to_full(cf, shape):
    """Cleaned ROI mask of CameraFeatures ``cf`` resampled to the full-resolution image (nearest)."""
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]]
    uv = cf.from_full(np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64))
    us = (np.floor(uv[:, 0] + 0.5).astype(int) - cf.roi[0]).reshape(shape)
    vs = (np.floor(uv[:, 1] + 0.5).astype(int) - cf.roi[1]).reshape(shape)
    ok = (us >= 0) & (vs >= 0) & (us < cf.mask.shape[1]) & (vs < cf.mask.shape[0])
    out = np.zeros(shape, bool)
    out[ok] = cf.mask[vs[ok], us[ok]] > 0
    return out


def _run(config, path, use_plates):
    seq = open_sequence(path)
    sil, gt = subject_silhouettes(config, path, seq.cameras)
    pre = Preprocessor.from_sequence(seq, LIBRARY_SCALE, use_plates=use_plates)
    results = [pre.process(f, images) for f, images in seq.iter_frames()]
    seq.close()
    return seq, pre, results, sil, gt


def _iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


@pytest.fixture(scope="module")
def with_plates(sim_config, sim_sequence):
    return _run(sim_config, sim_sequence, None)


def test_cleaned_mask_matches_the_subject_above_h_torso(with_plates):
    _, pre, results, sil, _ = with_plates
    assert pre.background.mode == "plates"
    for r in results:
        assert r.found
        for c, cf in enumerate(r.cameras):
            full, above = sil[r.frame][c]
            assert _iou(_to_full(cf, full.shape), above) > 0.6, (r.frame, c)


def test_distractors_and_shadows_in_the_raw_mask_are_removed(with_plates):
    _, _, results, sil, _ = with_plates
    raw_total = clean_total = 0
    for r in results:
        for c, cf in enumerate(r.cameras):
            full, _ = sil[r.frame][c]
            far = ndimage.binary_dilation(full, iterations=4) == 0  # not the subject (nor its rim)
            raw = cv2.resize(r.segmentation[c], full.shape[::-1], interpolation=cv2.INTER_NEAREST) > 0
            raw_total += (raw & far).sum()
            clean_total += (_to_full(cf, full.shape) & far).sum()
    assert raw_total > 2000  # the scene's clutter shows up in the per-camera segmentation ...
    assert clean_total < 0.05 * raw_total  # ... and carving + blob selection removes it


def test_subject_ground_position_is_the_root(with_plates):
    _, _, results, _, gt = with_plates
    err = [np.linalg.norm(r.subject.ground_xy - gt.root[r.frame][:2]) for r in results]
    assert max(err) < 0.15


def test_features_scale_roi_and_distance_transform(with_plates):
    seq, _, results, _, _ = with_plates
    r = results[-1]
    for c, cf in enumerate(r.cameras):
        cam = seq.cameras[c]
        assert not cf.upright
        assert cf.image_scale == pytest.approx(cam.fx / cf.depth)
        assert cf.factor * cf.image_scale == pytest.approx(LIBRARY_SCALE)
        assert cf.camera.fx == pytest.approx(cam.fx * cf.factor)
        x0, y0, x1, y1 = cf.roi
        assert cf.mask.shape == cf.edges.shape == cf.dt.shape == cf.image.shape[:2] == (y1 - y0, x1 - x0)
        # ROI pixels map back inside the full-resolution ROI
        corners = cf.to_full(np.array([[0.0, 0.0], [x1 - x0 - 1.0, y1 - y0 - 1.0]]))
        fx0, fy0, fx1, fy1 = cf.roi_full
        assert np.all(corners[0] >= [fx0 - 1, fy0 - 1]) and np.all(corners[1] <= [fx1, fy1])
        exact = ndimage.distance_transform_edt(cf.edges == 0)
        np.testing.assert_allclose(cf.dt, exact, atol=1e-3)
        assert set(np.unique(cf.edges)) <= {0, 255} and (cf.edges > 0).sum() > 20
    assert set(r.timings) == {"segmentation", "carving", "blobs", "features", "total"}


def test_upright_features_match_the_subject_too(with_plates):
    """The features in each camera's upright view (no distortion, the blob's centre on the axis at library scale)
    cover the same subject as those in the camera itself."""
    seq, pre, results, sil, _ = with_plates
    r = results[-1]
    from mvpose.preprocess.foreground_features import camera_features

    points = pre.carver.grid.index_to_world(r.subject.upper)
    for c, cam in enumerate(seq.cameras):
        images = [np.zeros((cam.height, cam.width, 3), np.uint8)]
        cf = camera_features(
            cam.name, images[0], r.segmentation[c], pre.background.cameras[c], cam, points,
            pre.carver.grid.voxel_size, LIBRARY_SCALE, upright=True,
        )  # fmt: skip
        assert cf.upright and cf.full_camera is cam
        assert cf.camera.fx / cf.depth == pytest.approx(LIBRARY_SCALE)
        assert np.allclose(cf.camera.dist, 0.0) and np.allclose(cf.camera.centre, cam.centre)
        np.testing.assert_allclose(cf.camera.project(points.mean(axis=0)[None])[0], cf.camera.K[:2, 2], atol=1e-6)
        full, above = sil[r.frame][c]
        assert _iou(_to_full(cf, full.shape), above) > 0.6, c


@pytest.fixture(scope="module")
def walking(sim_config, tmp_path_factory):
    from mvpose.simulate.simulator import simulate

    spec = dataclasses.replace(sim_config.sequences[0], duration_s=2.0, activities=("walk", "wave_right"))
    config = dataclasses.replace(sim_config, frame_rate=8.0, sequences=(spec,))
    (summary,) = simulate(config, tmp_path_factory.mktemp("walk"), images=True)
    return _run(config, summary.path, False)


def test_no_plate_mode_learns_the_background_from_the_clip(walking):
    _, pre, results, sil, gt = walking
    assert pre.background.mode == "two-pass"
    ious = []
    for r in results:
        assert r.found
        assert np.linalg.norm(r.subject.ground_xy - gt.root[r.frame][:2]) < 0.15
        ious.append(
            [_iou(_to_full(cf, sil[r.frame][c][1].shape), sil[r.frame][c][1]) for c, cf in enumerate(r.cameras)]
        )
    assert np.all(np.median(ious, axis=0) > 0.5), np.round(ious, 2)


def test_a_blacked_out_camera_is_left_out_and_its_model_keeps_working(sim_sequence):
    seq = open_sequence(sim_sequence)
    pre = Preprocessor.from_sequence(seq, LIBRARY_SCALE)
    frames = list(seq.iter_frames())
    seq.close()
    for f, images in frames[:3]:
        dark = [np.zeros_like(images[0]), *images[1:]]
        r = pre.process(f, dark)
        assert r.cameras[0] is None and r.found  # two cameras still carve the subject
        assert all(cf is not None for cf in r.cameras[1:])
    r = pre.process(frames[3][0], frames[3][1])  # the signal returns: the model did not learn black
    assert r.found and r.cameras[0] is not None and (r.cameras[0].mask > 0).mean() < 0.5


@pytest.mark.slow
def test_a_subject_standing_still_is_not_absorbed_into_the_background(sim_config, tmp_path):
    from mvpose.simulate.sim_config import SequenceSpec
    from mvpose.simulate.simulator import simulate

    # MOG2 at learning rate 0.002 absorbs a static foreground after ~50 frames; 4.5 s = 90 frames.
    spec = SequenceSpec(name="still", actor=1, outfit=2, duration_s=4.5, activities=("stand",))
    cfg = dataclasses.replace(sim_config, sequences=(spec,))
    (summary,) = simulate(cfg, tmp_path, images=True)
    seq = open_sequence(summary.path)
    pre = Preprocessor.from_sequence(seq, LIBRARY_SCALE)
    found = [pre.process(f, images).found for f, images in seq.iter_frames()]
    seq.close()
    assert all(found[60:]), "".join("x" if f else "." for f in found)


@pytest.fixture(scope="module")
def gesturing_in_place(sim_config, tmp_path_factory):
    """The real trial's condition: no plate, the subject never leaves their spot, only the arms move."""
    from mvpose.simulate.simulator import simulate

    spec = dataclasses.replace(
        sim_config.sequences[0], duration_s=2.0, activities=("raise_both", "gesticulate"), plates=False
    )
    config = dataclasses.replace(sim_config, frame_rate=10.0, sequences=(spec,))
    (summary,) = simulate(config, tmp_path_factory.mktemp("inplace"), images=True)
    return _run(config, summary.path, None)


def test_a_subject_who_never_leaves_their_spot_is_segmented_without_a_plate(gesturing_in_place):
    seq, pre, results, sil, gt = gesturing_in_place
    assert not (seq.path / "background").exists() and pre.background.mode == "two-pass"
    ious = []
    for r in results:
        assert r.found, r.frame
        assert np.linalg.norm(r.subject.ground_xy - gt.root[r.frame][:2]) < 0.15
        ious.append(
            [_iou(_to_full(cf, sil[r.frame][c][1].shape), sil[r.frame][c][1]) for c, cf in enumerate(r.cameras)]
        )
    # Without the person cylinders and the multi-view ghost fill, the torso stays in the learned plate: the
    # subject is lost after a few frames.
    assert np.all(np.median(ious, axis=0) > 0.5), np.round(ious, 2)


@pytest.mark.parametrize("use_plates", [None, False])
def test_threads_over_cameras_give_the_same_masks(sim_sequence, use_plates):
    """Models built (plates, or the two-pass plates learned from the clip) and applied on threads."""
    from mvpose.preprocess.background_model import SequenceBackground

    seq = open_sequence(sim_sequence)
    frames = [images for _, images in seq.iter_frames()][:3]
    backgrounds = [SequenceBackground.from_sequence(seq, use_plates=use_plates, n_threads=n) for n in (1, 2)]
    seq.close()
    assert backgrounds[0].mode == ("plates" if use_plates is None else "two-pass")
    for a, b in zip(*(bg.models for bg in backgrounds), strict=True):
        np.testing.assert_array_equal(a.plate, b.plate)
        np.testing.assert_array_equal(a.mixture.background_image(), b.mixture.background_image())
        assert (a.unseen is None) == (b.unseen is None)
        if a.unseen is not None:
            np.testing.assert_array_equal(a.unseen, b.unseen)
    backgrounds[1].n_threads = 2
    for images in frames:
        one, two = (bg.foreground(images) for bg in backgrounds)
        assert all(np.array_equal(a, b) for a, b in zip(one, two, strict=True))


def test_the_read_mask_holds_every_pixel_carving_and_the_features_read(sim_sequence):
    """Carving's look-up pixels and the discs of every grid voxel (the features' cover at the segmentation's
    size, splatted independently) lie inside :func:`grid_read_mask`; with its 2 px margin it is not the
    whole image of this scene."""
    from mvpose.preprocess.foreground_features import grid_read_mask
    from mvpose.preprocess.volume_carving import reproject_voxels

    seq = open_sequence(sim_sequence)
    pre = Preprocessor.from_sequence(seq, LIBRARY_SCALE)
    seq.close()
    centres = pre.grid.centres()
    fractions = []
    for c, cam in enumerate(pre.background.cameras):
        read = grid_read_mask(pre.grid, cam) > 0
        hit = pre.carver.lookup[c][pre.carver.lookup[c] >= 0] - pre.carver.offsets[c]
        assert read.ravel()[hit].all()
        assert read[reproject_voxels(centres, pre.grid.voxel_size, cam) > 0].all()
        fractions.append(read.mean())
    assert min(fractions) < 0.95, fractions


def test_segmenting_only_what_is_read_changes_no_feature(sim_config, sim_sequence):
    """The pre-processor segments only the grid's read mask; the same run segmenting whole images gives the
    same occupancy, subject and features in every frame."""
    seq = open_sequence(sim_sequence)
    restricted = Preprocessor.from_sequence(seq, LIBRARY_SCALE)
    whole = Preprocessor.from_sequence(seq, LIBRARY_SCALE)
    whole.background.restrict_to(None)
    assert any(m.mixture.spans is not None for m in restricted.background.models)
    assert all(m.mixture.spans is None for m in whole.background.models)
    n_features = 0
    for f, images in seq.iter_frames():
        a, b = restricted.process(f, images), whole.process(f, images)
        np.testing.assert_array_equal(a.occupancy, b.occupancy)
        assert (a.subject is None) == (b.subject is None)
        for ca, cb in zip(a.cameras, b.cameras, strict=True):
            assert (ca is None) == (cb is None)
            if ca is None:
                continue
            assert ca.roi == cb.roi
            for name in ("mask", "edges", "dt", "image"):
                np.testing.assert_array_equal(getattr(ca, name), getattr(cb, name), err_msg=f"{name}, frame {f}")
            n_features += 1
    seq.close()
    assert n_features > 0
