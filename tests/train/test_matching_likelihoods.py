import shutil
from pathlib import Path

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.estimate.estimate_config import MatchingConfig
from mvpose.estimate.hierarchical_matching import matcher_from_library
from mvpose.library.build import open_library
from mvpose.library.library_config import load_library_config
from mvpose.library.library_file import LibraryFile, write_library
from mvpose.library.pose_grid import PoseGrid
from mvpose.models.matching_likelihoods import MatchingLikelihoods
from mvpose.render.edges import distance_transform, silhouette_edges
from mvpose.train.matching_likelihoods import (
    ancestors,
    correct_leaf,
    path_posteriors,
    simulated_samples,
    train_matching_likelihoods,
)

TINY = Path(__file__).resolve().parents[2] / "configs" / "library" / "tiny.toml"


@pytest.fixture(scope="module")
def trained(tmp_path_factory, tiny_library_path):
    config = load_library_config(TINY)
    path = tmp_path_factory.mktemp("lib") / "tiny.h5"
    shutil.copy(tiny_library_path, path)
    lib = open_library(path)
    matcher = matcher_from_library(lib, MatchingConfig())
    model = load_body_model()
    grid = PoseGrid.build(config.grid, model)
    ex = config.exemplars
    rng = np.random.default_rng(7)
    samples, _ = simulated_samples(matcher.tree, grid, model, ex.scale_px_per_m, ex.elevation_deg, 24, rng)
    lk, report = train_matching_likelihoods(matcher, samples)
    return config, matcher, grid, samples, lk, report


def test_correct_leaf_and_ancestors(trained):
    _, matcher, grid, _, _, _ = trained
    tree = matcher.tree
    ids = np.array([0, 5, grid.n_poses - 1])
    np.testing.assert_array_equal(correct_leaf(tree, grid, grid.poses(ids)), tree.leaf_of_pose[ids])
    path = ancestors(tree, int(tree.leaf_of_pose[5]))
    assert path.size == tree.n_levels
    np.testing.assert_array_equal(tree.level[path], np.arange(1, tree.n_levels + 1))
    assert all(tree.parent[path[k + 1]] == path[k] for k in range(path.size - 1))


def test_histograms_are_normalised_and_separate(trained):
    _, matcher, _, samples, lk, report = trained
    w = lk.bin_width_px
    assert report["samples_used"] == len(samples)
    np.testing.assert_allclose(lk.level1_pos.sum() * w, 1.0)
    np.testing.assert_allclose(lk.level1_neg.sum() * w, 1.0)
    for t in (lk.trans_pp, lk.trans_mp, lk.trans_mm):
        assert t.shape == (matcher.tree.n_levels - 1, lk.n_bins, lk.n_bins) and np.all(t > 0)
        np.testing.assert_allclose(t.sum(axis=2) * w, 1.0)
    assert 0 < lk.prior_level1 < 0.05 and np.all((lk.p_plus_given_plus > 0) & (lk.p_plus_given_plus < 1))
    # optimal-path observations are smaller than off-path ones at every level
    assert np.all(np.array(report["mean_optimal_obs_px"]) < np.array(report["mean_off_path_obs_px"]))
    # the trained densities prefer small chamfer distances for correct matches
    bins = np.arange(lk.n_bins) * w
    assert (bins * lk.level1_pos).sum() < (bins * lk.level1_neg).sum()
    counts = np.array(report["counts"])
    assert np.all(counts[:, 0] == len(samples)) and np.all(counts[1:, 2] > 0)


def test_trained_tau_keeps_99_percent_of_training_paths(trained):
    _, matcher, _, samples, lk, report = trained
    post = path_posteriors(matcher.with_likelihoods(lk), report["optimal_path_obs"])
    np.testing.assert_allclose(post, report["optimal_path_posterior"])
    survive = np.all(post >= lk.tau_trained[None, :], axis=1)
    assert survive.mean() >= 0.99
    # a traversal with the trained model and thresholds finds the correct leaf on its training images
    m = matcher.with_likelihoods(lk, lk.tau_trained)
    found = 0
    for s in samples:
        r = m.match(s.dt, s.roi)
        found += bool(np.any((r.node == s.leaf) & (np.abs(r.root_xy() - s.root_xy).max(axis=1) <= 2.5)))
    assert found >= 0.9 * len(samples)


def test_round_trip_through_library_file(trained, tmp_path):
    _, _, _, _, lk, _ = trained
    arrays = lk.to_arrays()
    write_library(
        tmp_path / "m.h5", {"matching": arrays}, config={}, body={}, body_fingerprint="b", identity_fingerprint="i"
    )
    back = MatchingLikelihoods.from_arrays(LibraryFile.open(tmp_path / "m.h5", verify=True).arrays("matching"))
    for k, v in arrays.items():
        np.testing.assert_array_equal(np.asarray(back.to_arrays()[k]), v)
    with pytest.raises(ValueError, match="missing arrays"):
        MatchingLikelihoods.from_arrays({"bin_width_px": arrays["bin_width_px"]})


def test_survival_quantile_sets_thresholds_from_the_kept_training_paths(trained, tiny_library_path):
    _, _, _, _, lk, report = trained
    post = report["optimal_path_posterior"]
    np.testing.assert_array_equal(lk.path_posterior, post)
    # The training target reproduces the trained tau; a larger target prunes harder and keeps fewer paths.
    np.testing.assert_array_equal(lk.tau_for(lk.survival_quantile), lk.tau_trained)
    loose, tight = lk.tau_for(0.01), lk.tau_for(0.5)
    assert np.all(tight >= loose) and np.any(tight > loose)
    kept = np.all(post >= tight[None, :], axis=1).mean()
    assert 0.5 <= kept < 1.0
    with pytest.raises(ValueError, match="must lie in"):
        lk.tau_for(1.5)
    # The estimate config's matching.survival_quantile picks the thresholds (0 = as trained).
    lib = open_library(tiny_library_path)
    assert matcher_from_library(lib, MatchingConfig(), likelihoods=lk).tau == tuple(lk.tau_trained)
    m = matcher_from_library(lib, MatchingConfig(survival_quantile=0.5), likelihoods=lk)
    assert m.tau == tuple(float(t) for t in tight)
    # A model trained before the paths were kept still loads, and says what to do when asked for a target.
    arrays = {k: v for k, v in lk.to_arrays().items() if k != "path_posterior"}
    old = MatchingLikelihoods.from_arrays(arrays)
    np.testing.assert_array_equal(old.tau_trained, lk.tau_trained)
    with pytest.raises(ValueError, match="retrain it with `mvpose train`"):
        old.tau_for(0.1)


def test_planted_leaf_ranks_high_with_trained_model(trained):
    config, matcher, grid, _, lk, _ = trained
    from mvpose.library.exemplars import ExemplarRenderer

    renderer = ExemplarRenderer(load_body_model(), config.exemplars)
    m = matcher.with_likelihoods(lk, np.zeros(matcher.tree.n_levels))
    rng = np.random.default_rng(11)
    for leaf in rng.choice(matcher.tree.leaf_nodes, 3, replace=False):
        mask = renderer.masks(grid.poses([matcher.tree.prototype[leaf]]))[0]
        img = np.zeros((160, 160), np.uint8)
        img[30:126, 25:121] = mask
        dt = distance_transform(silhouette_edges(img))
        anchor = np.array([25 + 47, 30 + 47])
        r = m.match(dt, (anchor[0] - 12, anchor[1] - 12, anchor[0] + 12, anchor[1] + 12))
        hit = np.flatnonzero((r.node == leaf) & (np.abs(r.x - anchor[0]) <= 1) & (np.abs(r.y - anchor[1]) <= 1))
        assert hit.size and hit[0] < 10
        assert np.all(np.diff(r.posterior) <= 0)
