import dataclasses
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mvpose.body.body_model import body_model_from_dict, load_body_model
from mvpose.errors import LibraryError
from mvpose.library.build import build_library, library_identity, open_library
from mvpose.library.exemplar_tree import ExemplarTree
from mvpose.library.library_config import load_library_config
from mvpose.library.library_file import LibraryFile
from mvpose.library.pose_grid import PoseGrid

TINY = Path(__file__).resolve().parents[2] / "configs" / "library" / "tiny.toml"


@pytest.fixture(scope="module")
def tiny_library(tmp_path_factory):
    config = load_library_config(TINY)
    path = tmp_path_factory.mktemp("lib") / "tiny.h5"
    report = build_library(config, path)
    return config, report


def test_tiny_library_builds_and_reads_back(tiny_library):
    config, report = tiny_library
    lib = open_library(report.path, verify=True)
    grid_arrays = lib.arrays("grid")
    grid = PoseGrid.build(config.grid, load_body_model())
    fresh, _ = grid.to_arrays()
    for name, a in fresh.items():
        np.testing.assert_array_equal(np.asarray(grid_arrays[name]), a)  # memory-mapped read == what was built
    tree = ExemplarTree.from_arrays({k: np.asarray(v) for k, v in lib.arrays("tree").items()})
    assert tree.n_poses == report.n_poses == grid.n_poses
    assert list(tree.level_sizes) == report.level_sizes
    # Every allowable pose is in exactly one leaf, and leaves' poses match their exemplar within tolerance.
    counts = np.bincount(tree.leaf_pose_ids, minlength=tree.n_poses)
    assert counts.min() == counts.max() == 1
    assert report.max_leaf_distance_px < 4.0 and report.mean_leaf_distance_px < 1.0
    assert lib.attrs["identity_fingerprint"] == library_identity(config, load_body_model())


def test_library_for_another_body_is_refused(tiny_library):
    _, report = tiny_library
    spec = load_body_model().to_dict()
    spec["joints"]["upper_arm_length"] = 0.33
    other = body_model_from_dict(spec, "other body")
    with pytest.raises(LibraryError, match="another body model"):
        open_library(report.path, model=other)


def test_truncated_library_is_refused(tiny_library, tmp_path):
    _, report = tiny_library
    data = report.path.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(LibraryError, match=r"truncated|not a readable"):
        LibraryFile.open(cut)


def test_kmeans_comparison_tree_has_the_same_poses(tiny_library, tmp_path):
    config, report = tiny_library
    km = dataclasses.replace(config, tree=dataclasses.replace(config.tree, method="kmeans"))
    r = build_library(km, tmp_path / "km.h5")
    assert r.n_poses == report.n_poses
    assert r.path.is_file()


def test_build_library_command(tmp_path):
    from mvpose_cli.main import cli

    out = tmp_path / "t.h5"
    result = CliRunner().invoke(cli, ["build-library", "--config", str(TINY), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "after collisions 4552" in result.output
    assert out.is_file()
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.read_text().replace("\n[tree]\n", "\n[tree]\nbranchs = 3\n"))
    result = CliRunner().invoke(cli, ["build-library", "--config", str(bad), "--out", str(out)])
    assert result.exit_code == 1 and "unknown key(s) branchs" in result.output
