"""Fig. 9 (§4.1): counting of correct pose hypotheses per tree, against a brute-force loop; the plot; the script."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.estimate.estimate_config import load_estimate_config
from mvpose.evaluate.tree_comparison import (
    GridKeypoints,
    TreeComparison,
    compare_trees,
    leaf_pose_errors_cm,
    ranked_leaves,
    top_n_counts,
)
from mvpose.evaluate.tree_plots import plot_tree_comparison
from tests.cameras.camera_factory import random_camera

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "library" / "tiny.toml"
PAPER = ROOT / "configs" / "estimate" / "paper.toml"
SIM = {
    "seed": 5,
    "frame_rate": 20.0,
    "cameras": {"count": 3, "width": 640, "height": 480},
    "effects": {"distractor_people": 1, "lighting_steps": 1},
    "sequences": [{"name": "trees", "actor": 1, "outfit": 1, "duration_s": 0.2, "activities": ["wave_right"]}],
}
TOP_N = (1, 2, 5, 10, 50, 200, 1000)
THRESHOLDS = (10.0, 15.0, 20.0)


@pytest.fixture(scope="module")
def kmeans_library_path(tmp_path_factory) -> Path:
    """The tiny preset with the joint-angle k-means tree of §4.1 (a few seconds)."""
    from mvpose.library.build import build_library
    from mvpose.library.library_config import load_library_config

    cfg = load_library_config(TINY)
    cfg = dataclasses.replace(cfg, tree=dataclasses.replace(cfg.tree, method="kmeans"))
    path = tmp_path_factory.mktemp("tiny-kmeans") / "tiny_kmeans.h5"
    build_library(cfg, path, n_jobs=1)
    return path


@pytest.fixture(scope="module")
def sequence_path(tmp_path_factory) -> Path:
    """A 4-frame simulated sequence with ground truth."""
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    (summary,) = simulate(simulation_config_from_dict(SIM, "trees.toml"), tmp_path_factory.mktemp("trees-sim"))
    return summary.path


@pytest.fixture(scope="module")
def comparison(sequence_path, tiny_library_path, kmeans_library_path) -> TreeComparison:
    return compare_trees(
        sequence_path,
        {"hybrid": tiny_library_path, "kmeans": kmeans_library_path},
        load_estimate_config(PAPER),
        top_n=TOP_N,
        thresholds_cm=THRESHOLDS,
    )


def _library_parts(path):
    from mvpose.library.build import open_library
    from mvpose.library.exemplar_tree import ExemplarTree
    from mvpose.library.pose_grid import PoseGrid

    lib = open_library(path)
    grid = PoseGrid.from_arrays(
        {k: np.asarray(v) for k, v in lib.arrays("grid").items()}, json.loads(lib.attrs["grid_meta"])
    )
    tree = ExemplarTree.from_arrays({k: np.asarray(v) for k, v in lib.arrays("tree").items()})
    return grid, tree


def _brute_force(model, grid, tree, leaves, camera, root, gt_kp, top_n, thresholds):
    """Per N: (correct per threshold, extracted, best error) by a plain loop, one pose at a time."""
    azimuth = math.atan2(camera.centre[1] - root[1], camera.centre[0] - root[0])
    errors_per_leaf = []
    for leaf in leaves:
        errs = []
        for pid in tree.poses_of_leaf(int(leaf)):
            pose = grid.poses(np.array([pid]))[0].copy()
            pose[2] = (pose[2] + azimuth + math.pi) % (2 * math.pi) - math.pi
            kp = keypoints(model, pose[None], root[None])[0]
            errs.append(100.0 * sum(math.dist(kp[j], gt_kp[j]) for j in range(8)) / 8.0)
        errors_per_leaf.append(errs)
    out = []
    for n in top_n:
        pooled = [e for errs in errors_per_leaf[:n] for e in errs]
        correct = [sum(e < t for e in pooled) for t in thresholds]
        out.append((correct, len(pooled), min(pooled) if pooled else math.nan))
    return out


@pytest.mark.parametrize(("which", "precompute"), [("hybrid", True), ("hybrid", False), ("kmeans", True)])
def test_counts_match_a_brute_force_loop(which, precompute, tiny_library_path, kmeans_library_path):
    model = load_body_model()
    grid, tree = _library_parts(tiny_library_path if which == "hybrid" else kmeans_library_path)
    rng = np.random.default_rng(3)
    camera = random_camera(rng)
    leaves = rng.choice(tree.leaf_nodes, 25, replace=False)
    root = np.array([0.3, -0.2, 1.1])
    # Ground truth: one of the leaves' own poses, seen from the camera, plus a few cm of noise, so that some
    # hypotheses are correct and most are not.
    pid = tree.poses_of_leaf(int(leaves[3]))[0]
    from mvpose.estimate.camera_relative import world_pose_from_relative

    truth = world_pose_from_relative(grid.poses(np.array([pid])), root[None], camera)
    gt_kp = keypoints(model, truth, root[None])[0] + rng.normal(0.0, 0.02, (8, 3))
    top_n = (1, 3, 4, 10, 25, 40)
    cache = GridKeypoints(model, grid, precompute_max_poses=10**9 if precompute else 0, batch=7)
    err, off = leaf_pose_errors_cm(model, grid, tree, leaves, camera, root, gt_kp, grid_keypoints=cache, batch=5)
    correct, extracted, used, best = top_n_counts(err, off, top_n, THRESHOLDS)
    expected = _brute_force(model, grid, tree, leaves, camera, root, gt_kp, top_n, THRESHOLDS)
    for k, (c, e, b) in enumerate(expected):
        assert correct[:, k].tolist() == c
        assert extracted[k] == e
        assert best[k] == pytest.approx(b, abs=1e-9)
    assert cache.precompute == precompute and (cache._all is not None) == precompute
    assert used.tolist() == [min(n, leaves.size) for n in top_n]
    assert correct[0, -1] >= 1  # the ground truth's own pose is within 10 cm


def test_ranked_leaves_keep_each_leaf_once_at_its_best_rank():
    match = type("M", (), {"node": np.array([7, 3, 7, 9, 3, 1])})()
    assert ranked_leaves(match).tolist() == [7, 3, 9, 1]
    assert ranked_leaves(type("M", (), {"node": np.zeros(0, np.int64)})()).size == 0


def test_top_n_counts_validates_and_handles_no_match():
    correct, extracted, used, best = top_n_counts(np.zeros(0), np.zeros(1, np.int64), (1, 10))
    assert correct.tolist() == [[0, 0]] and extracted.tolist() == [0, 0] and used.tolist() == [0, 0]
    assert np.isnan(best).all()
    with pytest.raises(ValueError, match="top_n"):
        top_n_counts(np.zeros(2), np.array([0, 2]), (5, 5))
    with pytest.raises(ValueError, match="thresholds_cm"):
        top_n_counts(np.zeros(2), np.array([0, 2]), (1,), (-1.0,))
    with pytest.raises(ValueError, match="leaf_offsets"):
        top_n_counts(np.zeros(2), np.array([0, 3]), (1,))


def test_comparison_counts_are_monotone_and_consistent(comparison):
    r = comparison
    t, v = len(r.trees), r.n_views
    assert r.trees == ("hybrid", "kmeans") and v >= 3 and r.views.shape == (v, 2)
    # Untrained libraries: both trees are searched with the same fallback thresholds (the paper's "same τ_l").
    assert r.matching[0] == r.matching[1] and r.matching[0].startswith("untrained fallback")
    assert r.correct_per_view.shape == (t, v, len(THRESHOLDS), len(TOP_N))
    assert np.all(np.diff(r.correct_per_view, axis=3) >= 0)  # more exemplars, more correct poses
    assert np.all(np.diff(r.correct_per_view, axis=2) >= 0)  # a looser threshold, more correct poses
    assert np.all(np.diff(r.extracted_per_view, axis=2) >= 0)
    assert np.all(r.correct_per_view <= r.extracted_per_view[:, :, None, :])
    assert np.all(r.leaves_per_view <= np.minimum(np.asarray(TOP_N), r.matched_leaves[..., None]))
    best = np.where(np.isnan(r.best_error_cm), np.inf, r.best_error_cm)
    assert np.all(np.diff(best, axis=2) <= 0)
    # Means and ratios follow from the per-view arrays.
    np.testing.assert_allclose(r.correct(1), r.correct_per_view[:, :, 1, :].mean(axis=1))
    c, e = r.correct(0), r.extracted
    with np.errstate(divide="ignore", invalid="ignore"):
        np.testing.assert_allclose(r.ratio(0), np.where(c[1] > 0, c[0] / c[1], np.nan))
        np.testing.assert_allclose(
            r.normalised_ratio(0), np.where(c[1] > 0, (c[0] / e[0]) / (c[1] / e[1]), np.nan), equal_nan=True
        )
    # With every matched leaf, each tree proposes a pose near the truth (the body-shape floor is a few cm).
    assert np.nanmean(r.best_error_cm[:, :, -1]) < 15.0
    d = r.to_dict()
    json.dumps(d)
    assert d["mean"]["hybrid"]["correct"]["10"] == pytest.approx(r.correct(0)[0].tolist())


def test_comparison_refuses_bad_inputs(sequence_path, tiny_library_path, tmp_path):
    with pytest.raises(ValueError, match="at least two"):
        compare_trees(sequence_path, {"hybrid": tiny_library_path})
    seq = tmp_path / "seq"
    shutil.copytree(sequence_path, seq)
    (seq / "groundtruth.csv").unlink()
    from mvpose.errors import MvposeError

    with pytest.raises(MvposeError, match=r"groundtruth\.csv"):
        compare_trees(seq, {"a": tiny_library_path, "b": tiny_library_path})


def _synthetic(correct_second: float) -> TreeComparison:
    top_n = np.array([1, 10, 100])
    correct = np.zeros((2, 2, 1, 3), np.int64)
    correct[0, :, 0] = [[1, 3, 9], [2, 4, 8]]
    correct[1, :, 0] = correct_second
    extracted = np.array([[[5, 50, 400], [5, 60, 500]], [[2, 20, 200], [2, 20, 200]]])
    return TreeComparison(
        trees=("hybrid", "kmeans"),
        libraries=("a.h5", "b.h5"),
        level_sizes=((2, 10, 100), (2, 10, 100)),
        top_n=top_n,
        thresholds_cm=np.array([10.0]),
        views=np.array([[0, 0], [0, 1]]),
        correct_per_view=correct,
        extracted_per_view=extracted,
        leaves_per_view=np.broadcast_to(top_n, (2, 2, 3)).copy(),
        best_error_cm=np.full((2, 2, 3), 8.0),
        matched_leaves=np.full((2, 2), 100),
    )


@pytest.mark.parametrize("second", [1.0, 0.0])
def test_plot_is_written(second, tmp_path):
    r = _synthetic(second)
    if second:
        np.testing.assert_allclose(r.ratio(), [1.5, 3.5, 8.5])
        # hybrid fractions 1.5/5, 3.5/55, 8.5/450 over k-means 1/2, 1/20, 1/200
        np.testing.assert_allclose(r.normalised_ratio(), [0.6, 3.5 / 55 * 20, 8.5 / 450 * 200])
    else:
        assert np.isnan(r.ratio()).all()  # no correct pose in the second tree: no ratio, and no warning
    path = plot_tree_comparison(r, tmp_path / "fig9.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def _benchmark_module():
    spec = importlib.util.spec_from_file_location("tree_comparison_bench", ROOT / "benchmarks" / "tree_comparison.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_benchmark_script_on_two_frames(sequence_path, tiny_library_path, kmeans_library_path, tmp_path, capsys):
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(tiny_library_path, work / "tiny_hybrid.h5")  # reused by name: <preset>_<tree>.h5
    shutil.copy(kmeans_library_path, work / "tiny_kmeans.h5")
    out = tmp_path / "out"
    argv = ["--work", str(work), "--seq", str(sequence_path), "--frames", "2", "--top-n", "1,10,100"]
    argv += ["--thresholds", "10,20", "--out", str(out)]
    paths = _benchmark_module().main(argv)
    assert capsys.readouterr().out.count("reusing") == 2
    assert {p.name for p in paths.values()} == {
        "fig9_tree_comparison.png",
        "tree_comparison.md",
        "tree_comparison.json",
    }
    data = json.loads((out / "tree_comparison.json").read_text())
    assert data["top_n"] == [1, 10, 100] and data["thresholds_cm"] == [10.0, 20.0]
    assert {f for f, _ in data["views"]} == {0, 1}
    md = (out / "tree_comparison.md").read_text()
    assert "| 10 |" in md and "benchmarks/tree_comparison.py --work" in md
    assert (out / "fig9_tree_comparison.png").stat().st_size > 10_000


def test_benchmark_help_and_frame_parsing():
    mod = _benchmark_module()
    with pytest.raises(SystemExit) as exc:
        mod.parse_args(["--help"])
    assert exc.value.code == 0
    assert mod.parse_args(["--frames", "3:7"]).frames == (3, 7)
    assert mod.parse_args(["--frames", "4"]).frames == (0, 4)
    with pytest.raises(SystemExit):
        mod.parse_args(["--frames", "7:3"])
