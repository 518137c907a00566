"""The adaptive texture model (§3.8): eqs. 18–19 update, eq. 20 distance, the likelihood and storage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.errors import MvposeError
from mvpose.render.body_mesh import BodyMesh
from mvpose.texture.texture_model import TextureModel
from tests.texture.test_texture_acquisition import POSE_ASYM_DEG, ROOT, paint_images, ring_cameras


@pytest.fixture(scope="module")
def model():
    return load_body_model()


@pytest.fixture(scope="module")
def empty(model):
    return TextureModel.from_model(model)


@pytest.fixture(scope="module")
def scene(model):
    """Three cameras around the body in POSE_ASYM_DEG, painted part colours, and a model learnt from 3 frames."""
    mesh = BodyMesh.from_model(model, 32, 48)
    cams = ring_cameras([0, 120, 240])
    images = paint_images(model, mesh, POSE_ASYM_DEG, ROOT, cams)
    tm = TextureModel.from_model(model)
    for _ in range(3):
        tm.update(images, cams, np.radians(POSE_ASYM_DEG), ROOT)
    return cams, images, tm


def _fresh(empty: TextureModel) -> TextureModel:
    tm = empty.copy()
    tm.mean[:] = 0.0
    tm.variance[:] = 0.0
    tm.textured[:] = False
    tm.n_updates[:] = 0
    return tm


def test_update_follows_eqs_18_and_19(empty):
    """Against a plain-Python loop over texels on random measurements with random visibility."""
    tm = _fresh(empty)
    t_count = tm.layout.n_texels
    rng = np.random.default_rng(1)
    mean = [None] * t_count
    var = [None] * t_count
    alpha, s0 = tm.alpha, tm.initial_variance
    for _ in range(6):
        x = rng.uniform(0.0, 1.2, (t_count, 3))
        valid = rng.uniform(size=t_count) < 0.7
        tm.apply_measurement(x, valid)
        for t in range(t_count):
            if not valid[t]:
                continue
            if mean[t] is None:
                mean[t], var[t] = list(x[t]), s0
                continue
            mu = [(1 - alpha) * mean[t][c] + alpha * x[t][c] for c in range(3)]
            var[t] = (1 - alpha) * var[t] + alpha * sum((x[t][c] - mu[c]) ** 2 for c in range(3))
            mean[t] = mu
    seen = np.array([m is not None for m in mean])
    np.testing.assert_array_equal(tm.textured, seen)
    np.testing.assert_allclose(tm.mean[seen], np.array([m for m in mean if m is not None]), rtol=1e-12)
    np.testing.assert_allclose(tm.variance[seen], np.array([v for v in var if v is not None]), rtol=1e-12)
    assert tm.has_model
    maps = tm.mean_maps()
    assert np.isnan(maps["torso"][~tm.textured_maps()["torso"]]).all()
    assert np.isnan(tm.variance_maps()["head"][~tm.textured_maps()["head"]]).all()


def test_first_acquisition_initialises_with_the_measurement_and_the_user_variance(model):
    tm = TextureModel.from_model(model, initial_variance=0.02, alpha=0.25)
    x = np.full((tm.layout.n_texels, 3), 0.4)
    valid = np.zeros(tm.layout.n_texels, dtype=bool)
    valid[:10] = True
    tm.apply_measurement(x, valid)
    np.testing.assert_allclose(tm.mean[:10], 0.4)
    np.testing.assert_allclose(tm.variance[:10], 0.02)
    assert not tm.textured[10:].any()
    tm.apply_measurement(x + 0.2, valid)
    np.testing.assert_allclose(tm.mean[:10], 0.45)  # 0.75 * 0.4 + 0.25 * 0.6
    np.testing.assert_allclose(tm.variance[:10], 0.75 * 0.02 + 0.25 * 3 * 0.15**2)


def test_eq_20_distance_against_numpy(empty):
    tm = _fresh(empty)
    rng = np.random.default_rng(2)
    t_count = tm.layout.n_texels
    tm.mean[:] = rng.uniform(0, 1, (t_count, 3))
    tm.variance[:] = rng.uniform(0, 0.05, t_count)
    tm.textured[:] = rng.uniform(size=t_count) < 0.8
    x = rng.uniform(0, 1, (4, t_count, 3))
    valid = rng.uniform(size=(4, t_count)) < 0.6
    valid[1, tm.layout.part_slice(2)] = False  # no common texel in the head of map 1
    got = tm.map_distances(x, valid)
    d = np.sqrt(((x - tm.mean) ** 2).sum(axis=2) / np.maximum(tm.variance, tm.min_variance))
    for n in range(4):
        for b in range(tm.layout.n_parts):
            use = valid[n] & tm.textured & (tm.layout.part == b)
            if use.any():
                assert got[n, b] == pytest.approx(d[n, use].mean(), rel=1e-12)
            else:
                assert np.isnan(got[n, b])
    assert np.isnan(got[1, 2])


def test_part_distances_combine_into_the_log_likelihood(model, empty):
    tm = _fresh(empty)
    tm.textured[:] = True
    d = np.array([[1.0, 2.0, np.nan, 3.0, 1.0, 1.0, 1.0, 1.0, 1.0]])
    tm.weight = 2.0
    tm.missing_part_distance = None
    assert tm.combine_part_distances(d)[0] == pytest.approx(-2.0 * 11.0 / 8)
    tm.missing_part_distance = 5.0
    assert tm.combine_part_distances(d)[0] == pytest.approx(-2.0 * 16.0 / 9)
    tm.part_reduction = "sum"
    assert tm.combine_part_distances(d)[0] == pytest.approx(-2.0 * 16.0)
    tm.textured[tm.layout.part_slice(2)] = False  # a part the model has never seen does not count
    assert tm.combine_part_distances(d)[0] == pytest.approx(-2.0 * 11.0)


def test_no_model_gives_zero_log_likelihood(empty, scene):
    cams, images, _ = scene
    assert not empty.has_model
    ll = empty.log_likelihood(images, cams, np.radians([POSE_ASYM_DEG] * 3), np.tile(ROOT, (3, 1)))
    np.testing.assert_array_equal(ll, np.zeros(3))


def test_learnt_model_has_the_painted_colours(scene):
    _cams, _images, tm = scene
    seen = tm.textured
    assert seen.mean() > 0.6
    assert tm.n_acquisitions == 3 and tm.display_luminance > 0
    assert np.all(tm.n_updates[seen] == 3)
    torso = tm.mean_maps()["torso"]
    red = np.nanmedian(torso.reshape(-1, 3), axis=0) * tm.display_luminance
    np.testing.assert_allclose(red, [210, 40, 40], atol=1.0)  # PALETTE_BGR torso (40, 40, 210) in RGB
    # the same image three times: σ² decays from the initial variance, eq. 19 with X = μ
    mostly = np.median(tm.variance[seen])
    assert mostly == pytest.approx(tm.initial_variance * 0.9**2, rel=1e-9)


def test_fused_kernel_matches_acquire_then_eq_20(model, scene):
    cams, images, tm = scene
    full = tm.copy()
    full.likelihood_stride = 1
    rng = np.random.default_rng(4)
    poses = np.radians(POSE_ASYM_DEG) + rng.normal(scale=0.15, size=(5, 13))
    roots = ROOT + rng.normal(scale=0.03, size=(5, 3))
    acq = full.acquire(images, cams, poses, roots)
    np.testing.assert_allclose(
        full.part_distances(images, cams, poses, roots), full.map_distances(acq.colours, acq.valid), rtol=1e-10
    )


def test_likelihood_prefers_the_true_pose(scene):
    cams, images, tm = scene
    true = np.radians(POSE_ASYM_DEG)
    swapped = true.copy()
    swapped[5:9], swapped[9:13] = true[9:13], true[5:9]  # left and right arm angles exchanged
    turned = true.copy()
    turned[2] += math.radians(35)  # torso turned
    arm = true.copy()
    arm[6] -= math.radians(40)  # left arm lowered
    arm[7] += math.radians(40)  # and twisted
    shifted = true.copy()
    poses = np.stack([true, swapped, turned, arm, shifted])
    roots = np.tile(ROOT, (5, 1))
    roots[4] += [0.0, 0.08, 0.0]  # the whole body 8 cm to the side
    ll = tm.log_likelihood(images, cams, poses, roots)
    assert ll.shape == (5,)
    assert ll[0] > -0.5  # the true pose reads the model's own colours (silhouette borders aside)
    assert np.all(ll[0] > ll[1:] + 0.5)
    # weight scales the log-likelihood linearly
    heavy = tm.copy()
    heavy.weight = 3.0 * tm.weight
    np.testing.assert_allclose(heavy.log_likelihood(images, cams, poses, roots), 3.0 * ll)


def test_to_arrays_round_trip_through_hdf5(tmp_path, model, scene):
    import h5py

    _cams, _images, tm = scene
    with h5py.File(tmp_path / "t.h5", "w") as f:
        g = f.create_group("texture")
        for k, v in tm.to_arrays().items():
            g[k] = v
    with h5py.File(tmp_path / "t.h5", "r") as f:
        arrays = {k: f["texture"][k][()] for k in f["texture"]}
    back = TextureModel.from_arrays(model, arrays)
    for name in ("mean", "variance", "textured", "n_updates"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tm, name))
    for name in ("alpha", "initial_variance", "weight", "min_variance", "min_cos", "likelihood_stride"):
        assert getattr(back, name) == getattr(tm, name)
    assert back.missing_part_distance == tm.missing_part_distance and back.max_texel_distance is None
    np.testing.assert_array_equal(back.likelihood_mask, tm.likelihood_mask)
    assert back.display_luminance == tm.display_luminance
    with pytest.raises(MvposeError, match="lack 'mean'"):
        TextureModel.from_arrays(model, {k: v for k, v in arrays.items() if k != "mean"})
    bad = dict(arrays, sq_params=arrays["sq_params"] * 1.1)
    with pytest.raises(MvposeError, match="another body model"):
        TextureModel.from_arrays(model, bad)


def test_custom_resolutions_and_parameter_errors(model):
    tm = TextureModel.from_model(model, resolutions={"torso": 8, "upper_arm": 4})
    assert tm.mean_maps()["torso"].shape == (8, 8, 3)
    assert tm.mean_maps()["r_upper_arm"].shape == (4, 4, 3)
    for bad in ({"alpha": 0.0}, {"alpha": 1.5}, {"initial_variance": -1.0}, {"weight": float("nan")}):
        with pytest.raises(MvposeError):
            TextureModel.from_model(model, **bad)
    with pytest.raises(MvposeError, match="part_reduction"):
        TextureModel.from_model(model, part_reduction="max")
    with pytest.raises(MvposeError, match="likelihood_stride"):
        tm.likelihood_stride = 0
    with pytest.raises(MvposeError, match="one pose"):
        tm.update([], [], np.zeros((2, 13)), np.zeros((2, 3)))


def test_likelihood_parts_leave_the_other_parts_out(model, scene):
    """With ``likelihood_parts`` the torso, neck and head only, moving the arms changes log p_T only where they
    hide the torso from a camera, turning the torso as before; the choice survives storage."""
    cams, images, tm = scene
    core = tm.copy()
    core.likelihood_mask = np.array([n in ("torso", "neck", "head") for n in model.part_names])
    core._update_likelihood_texels()
    assert np.all(np.isin(core.layout.part[core._likelihood_texels], [0, 1, 2]))
    true = np.radians(POSE_ASYM_DEG)
    arm, turned = true.copy(), true.copy()
    arm[6] -= math.radians(40)  # left arm lowered
    arm[10] += math.radians(30)  # right arm raised
    turned[2] += math.radians(35)
    poses, roots = np.stack([true, arm, turned]), np.tile(ROOT, (3, 1))
    every, only = tm.log_likelihood(images, cams, poses, roots), core.log_likelihood(images, cams, poses, roots)
    assert every[0] > every[1] + 0.1  # all parts: the moved arms cost
    assert abs(only[1] - only[0]) < 0.2 * (every[0] - every[1])  # torso, neck and head only: hardly
    assert only[0] > only[2] + 0.1
    built = TextureModel.from_model(model, likelihood_parts=("torso", "head"))
    assert built.likelihood_mask.tolist() == [n in ("torso", "head") for n in model.part_names]
    back = TextureModel.from_arrays(model, built.to_arrays())
    np.testing.assert_array_equal(back.likelihood_mask, built.likelihood_mask)
    old = {k: v for k, v in built.to_arrays().items() if k != "likelihood_parts"}
    assert TextureModel.from_arrays(model, old).likelihood_mask.all()  # stored before the choice: all parts
    for bad in (("torso", "tail"), ()):
        with pytest.raises(MvposeError, match="likelihood_parts"):
            TextureModel.from_model(model, likelihood_parts=bad)
