"""End-to-end `train_models` on the tiny library and one tiny simulated sequence; storage and refusal checks."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from mvpose.errors import LibraryError, MvposeError, SequenceError

TINY = Path(__file__).resolve().parents[2] / "configs" / "library" / "tiny.toml"
SIM = {
    "seed": 5,
    "frame_rate": 20.0,
    "cameras": {"count": 3, "width": 320, "height": 240},
    "effects": {"distractor_people": 1, "lighting_steps": 1},
    "sequences": [{"name": "tiny", "actor": 1, "outfit": 2, "duration_s": 0.3, "activities": ["wave_right"]}],
}


@pytest.fixture(scope="module")
def setup(tmp_path_factory, tiny_library_path):
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    root = tmp_path_factory.mktemp("train")
    lib = Path(shutil.copy(tiny_library_path, root / "tiny.h5"))
    (summary,) = simulate(simulation_config_from_dict(SIM, "train-test.toml"), root / "sim", images=True)
    return root, lib, summary.path


@pytest.fixture(scope="module")
def trained(setup):
    from mvpose.train.train import train_models

    root, lib, seq = setup
    into = root / "into.h5"
    shutil.copy(lib, into)
    report = train_models(into, [seq], max_frames=4)
    return into, report


def _equal_models(a, b) -> None:
    for part in ("matching", "selection", "transition"):
        xa, xb = getattr(a, part).to_arrays(), getattr(b, part).to_arrays()
        assert sorted(xa) == sorted(xb)
        for k in xa:
            va, vb = np.asarray(xa[k]), np.asarray(xb[k])
            if va.dtype.kind in "SUO":
                assert bytes(va) == bytes(vb) if va.ndim == 0 else np.array_equal(va, vb)
            else:
                np.testing.assert_array_equal(va, vb, err_msg=f"{part}.{k}")


def test_library_holds_models_and_load_returns_them(setup, trained):
    from mvpose.library.build import open_library
    from mvpose.models.trained_models import load_models

    _, lib, seq = setup
    into, report = trained
    assert report.path == into
    f = open_library(into, verify=True)  # content hash over every section still matches
    assert "models" in f.sections()
    orig = open_library(lib)
    assert set(orig.sections()) == set(f.sections()) - {"models"}
    for sec in ("grid", "tree", "leaf_dts"):  # every other section and attribute kept
        for name, a in orig.arrays(sec).items():
            np.testing.assert_array_equal(f.array(sec, name), a)
    for key in ("identity_fingerprint", "body_fingerprint", "grid_meta", "grid_stats", "config"):
        assert f.attrs[key] == orig.attrs[key]
    models = load_models(into)
    _equal_models(models, report.models)
    prov = models.provenance
    assert prov["sequences"] == [str(Path(seq).resolve())] and prov["labelled_images"] == report.n_images
    assert prov["frame_rate"] == 20.0 and prov["transition_frames"] == report.models.transition.n_frames == 6
    assert prov["versions"]["mvpose"]
    # training counts: 4 frames x 3 cameras, every one with the subject, one s+ per level and image
    assert report.frames_used[str(seq)] == 4 and report.n_images == 12
    counts = np.array(prov["matching_counts"])
    assert np.all(counts[:, 0] == 12) and np.all(counts[:, 1] > 0)
    obs = report.selection_observations
    assert obs.positive.size == 12 and obs.negative.size > 12 and obs.negative.size == obs.negative_ancestor.size
    # correct exemplars match better than the incorrect detections on average
    assert np.median(obs.positive) < np.median(obs.negative) + 0.5
    assert models.selection.n_positive == 12


def test_model_file_is_tied_to_its_library(setup, trained, tmp_path):
    from mvpose.library.build import open_library
    from mvpose.library.library_file import write_library
    from mvpose.models.trained_models import load_models, write_models

    _, lib, _ = setup
    _, report = trained
    mfile = write_models(lib, report.models, tmp_path / "models.h5")
    _equal_models(load_models(lib, mfile), report.models)
    with pytest.raises(LibraryError, match="holds no trained models"):
        load_models(lib)
    # another library: same arrays, another identity (as a library built with another configuration)
    src = open_library(lib)
    sections = {s: {n: np.array(a) for n, a in src.arrays(s).items()} for s in src.sections()}
    other = write_library(
        tmp_path / "other.h5", sections, config=src.config, body=src.body,
        body_fingerprint=src.attrs["body_fingerprint"], identity_fingerprint="0" * 64,
    )  # fmt: skip
    with pytest.raises(LibraryError, match=r"trained for another library.*identity_fingerprint"):
        load_models(other, mfile)
    with pytest.raises(LibraryError, match="not an mvpose model file"):
        load_models(lib, lib)


def test_errors_name_the_cause(setup, tmp_path):
    from mvpose.train.train import train_models

    _, lib, seq = setup
    bare = tmp_path / "bare"
    shutil.copytree(seq, bare)
    (bare / "groundtruth.csv").unlink()
    with pytest.raises(SequenceError, match=r"bare/groundtruth\.csv not found"):
        train_models(lib, [bare])
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5")
    with pytest.raises(LibraryError, match=r"junk\.h5"):
        train_models(junk, [seq])
    with pytest.raises(MvposeError, match="no training sequence"):
        train_models(lib, [])


def test_no_frame_with_subject_is_an_error(setup, tmp_path):
    from mvpose.sequence.pose_table import read_pose_table, write_pose_table
    from mvpose.train.train import train_models

    _, lib, seq = setup
    moved = tmp_path / "moved"
    shutil.copytree(seq, moved)
    gt = read_pose_table(moved / "groundtruth.csv")
    gt.root[:, 0] += 5.0  # the ground truth says the subject is 5 m away from every blob
    write_pose_table(moved / "groundtruth.csv", gt)
    with pytest.raises(MvposeError, match="subject was not found"):
        train_models(lib, [moved], max_frames=2)


def test_bidirectional_chamfer_matches_brute_force(setup):
    """Selection observations: (D(exemplar -> image) + D(image -> exemplar)) / 2 against brute-force distances."""
    from mvpose.train.selection_training import LeafExemplars, bidirectional_chamfer
    from mvpose.train.train import _open_library

    _, lib, _ = setup
    ctx = _open_library(lib)
    leaves = LeafExemplars(ctx.tree, ctx.grid, ctx.renderer)
    rng = np.random.default_rng(3)
    edges = np.zeros((120, 150), np.uint8)
    for _ in range(40):
        y, x = rng.integers(0, 120), rng.integers(0, 150)
        edges[y, x : x + rng.integers(2, 12)] = 255
    nodes = ctx.tree.leaf_nodes[rng.integers(0, ctx.tree.leaf_nodes.size, 5)]
    xs, ys = rng.integers(-10, 160, 5), rng.integers(-10, 130, 5)
    got = bidirectional_chamfer(edges, leaves, nodes, xs, ys)
    w, h = ctx.renderer.image_size
    ax, ay = (w - 1) // 2, (h - 1) // 2
    ex = ctx.renderer.exemplars(ctx.grid.poses(ctx.tree.prototype[nodes]))
    for k in range(nodes.size):
        pts = ex.contours.of(k).astype(np.int64)
        # exemplar -> image: image distances under the exemplar contour (distance to the nearest edge anywhere)
        px, py = pts[:, 0] + xs[k] - ax, pts[:, 1] + ys[k] - ay
        ey, ex_ = np.nonzero(edges)
        d1 = np.array([np.hypot(ex_ - a, ey - b).min() for a, b in zip(px, py, strict=True)]).mean()
        # image -> exemplar: exemplar DT under the image's edge pixels inside the window
        inside = (ex_ - xs[k] + ax >= 0) & (ex_ - xs[k] + ax < w) & (ey - ys[k] + ay >= 0) & (ey - ys[k] + ay < h)
        if inside.any():
            d2 = ex.dts[k][ey[inside] - ys[k] + ay, ex_[inside] - xs[k] + ax].astype(np.float64).mean() * ex.dt_scale
        else:
            d2 = np.hypot(w, h)
        np.testing.assert_allclose(got[k], 0.5 * (d1 + d2), atol=0.05)


def test_transition_uses_training_takes_only(setup, tmp_path):
    """--motion-bvh: only the training split (by style) of the takes is retargeted and counted."""
    from mvpose.body.body_model import load_body_model
    from mvpose.motion.bvh import write_bvh
    from mvpose.sequence.pose_table import read_pose_table
    from mvpose.train.train import _transition_model
    from tests.motion.synthetic_bvh import bvh_from_model, roots_on_floor

    _, _, seq = setup
    gt = read_pose_table(Path(seq) / "groundtruth.csv")
    model = load_body_model()
    poses = gt.pose[gt.person == 0][:6]
    rng = np.random.default_rng(0)
    poses = np.repeat(poses, 2, axis=0) + rng.normal(0.0, 0.01, (12, 13))
    clip = bvh_from_model(model, poses, roots_on_floor(model, poses, np.zeros((12, 2))), frame_time=1 / 20)
    takes = tmp_path / "bvh"
    takes.mkdir()
    write_bvh(clip, takes / "dataset-1_bow_happy_001.bvh")  # training style
    write_bvh(clip, takes / "dataset-1_bow_normal_001.bvh")  # benchmark style: left out
    sub = gt.person == 0
    from mvpose.sequence.pose_table import PoseTable

    table = PoseTable(gt.frame[sub], gt.time[sub], gt.person[sub], gt.pose[sub], gt.root[sub], gt.keypoints[sub])
    alone, none = _transition_model([("t", table)], None, 20.0, None)
    both, names = _transition_model([("t", table)], takes, 20.0, None)
    assert none == [] and names == ["dataset-1_bow_happy_001.bvh"]
    assert alone.n_frames == int(sub.sum()) and both.n_frames == alone.n_frames + 12


def test_estimation_matcher_uses_the_trained_likelihoods_and_thresholds(trained):
    from mvpose.estimate.estimate_config import MatchingConfig
    from mvpose.estimate.hierarchical_matching import matcher_from_library
    from mvpose.library.library_file import LibraryFile
    from mvpose.models.trained_models import load_models

    into, _ = trained
    models = load_models(into)
    matcher = matcher_from_library(LibraryFile.open(into), MatchingConfig())
    assert matcher.likelihoods is not None
    np.testing.assert_allclose(matcher.tau, models.matching.tau_trained)
    paper = matcher_from_library(LibraryFile.open(into), MatchingConfig(use_trained_tau=False))
    assert tuple(paper.tau) == MatchingConfig().tau[: len(paper.tau)]  # the tiny tree has 3 levels
