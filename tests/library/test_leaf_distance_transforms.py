"""The leaf DTs stored at build time (``[build] store_leaf_dts``) are the ones pose selection renders on demand."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from mvpose_cli.main import cli

from mvpose.body.body_model import load_body_model
from mvpose.errors import LibraryError
from mvpose.estimate.pose_selection import LeafDistanceTransforms
from mvpose.library.build import build_library, open_library
from mvpose.library.exemplars import ExemplarRenderer
from mvpose.library.leaf_distance_transforms import (
    SECTION,
    add_leaf_distance_transforms,
    stored_leaf_distance_transforms,
)
from mvpose.library.library_config import load_library_config
from mvpose.library.library_file import write_library

TINY = Path(__file__).resolve().parents[2] / "configs" / "library" / "tiny.toml"


def _open(path):
    lib = open_library(path)
    return lib, lib.pose_grid(), lib.exemplar_tree()


def test_stored_leaf_dts_equal_the_on_demand_renders(tiny_library_path):
    config = load_library_config(TINY)
    lib, grid, tree = _open(tiny_library_path)
    renderer = ExemplarRenderer(load_body_model(), config.exemplars)
    stored = stored_leaf_distance_transforms(lib, tree, renderer)
    leaf0 = int(tree.level_offsets[-2])
    assert stored.shape == (tree.n_nodes - leaf0, config.exemplars.height_px, config.exemplars.width_px)
    assert stored.dtype == np.uint8 and not stored.flags.writeable  # memory-mapped read-only from the file
    # Every leaf, rendered one at a time here (the build renders them in chunks on threads).
    cache = LeafDistanceTransforms(renderer, grid, tree, capacity=tree.n_nodes)
    leaves = np.arange(leaf0, tree.n_nodes)[::-1]
    dts, slot = cache.stack(leaves)
    np.testing.assert_array_equal(stored[leaves - leaf0], dts[slot])
    from_file = LeafDistanceTransforms(renderer, grid, tree, stored=stored)
    asked = leaves[[5, 0, 5, 17]]
    f_dts, f_slot = from_file.stack(asked)
    np.testing.assert_array_equal(f_dts[f_slot], dts[slot][[5, 0, 5, 17]])
    assert from_file.dt_scale == cache.dt_scale == renderer.dt_scale


def test_a_library_built_without_them_renders_on_demand_and_can_be_completed(tmp_path, tiny_library_path):
    config = load_library_config(TINY)
    off = dataclasses.replace(config, build=dataclasses.replace(config.build, store_leaf_dts=False))
    report = build_library(off, tmp_path / "no-dts.h5")
    assert "leaf_dts" not in report.seconds
    lib, _, tree = _open(report.path)
    assert not lib.has(SECTION)
    renderer = ExemplarRenderer(load_body_model(), config.exemplars)
    assert stored_leaf_distance_transforms(lib, tree, renderer) is None
    before = {(s, n): np.array(a) for s in lib.sections() for n, a in lib.arrays(s).items()}
    attrs = dict(lib.attrs)
    # `mvpose add-leaf-dts`: the same section a build with the option on writes, everything else kept.
    result = CliRunner().invoke(cli, ["add-leaf-dts", "--library", str(report.path), "-j", "2"])
    assert result.exit_code == 0, result.output
    assert "leaf distance transforms stored" in result.output
    done = open_library(report.path, verify=True)  # the content hash covers the new section
    built = open_library(tiny_library_path)
    np.testing.assert_array_equal(
        stored_leaf_distance_transforms(done, tree, renderer), stored_leaf_distance_transforms(built, tree, renderer)
    )
    for (sec, name), a in before.items():
        np.testing.assert_array_equal(done.array(sec, name), a)
    for key in ("identity_fingerprint", "body_fingerprint", "grid_meta", "grid_stats", "n_coarse", "config"):
        assert done.attrs[key] == attrs[key]
    again = CliRunner().invoke(cli, ["add-leaf-dts", "--library", str(report.path)])
    assert again.exit_code == 0 and "already stores" in again.output


def test_add_leaf_dts_refuses_a_model_file(tmp_path, tiny_library_path):
    lib = open_library(tiny_library_path)
    attrs = dict(lib.attrs)
    models = write_library(
        tmp_path / "models.h5", {"models": {"x": np.zeros(3)}}, config=lib.config, body=lib.body,
        body_fingerprint=attrs["body_fingerprint"], identity_fingerprint=attrs["identity_fingerprint"],
        extra_attrs={"model_file": True},
    )  # fmt: skip
    with pytest.raises(LibraryError, match="model file"):
        add_leaf_distance_transforms(models)
    result = CliRunner().invoke(cli, ["add-leaf-dts", "--library", str(models)])
    assert result.exit_code != 0 and "model file" in result.output and "Traceback" not in result.output


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda s: s.update(dts=s["dts"][:-1]), "shape"),
        (lambda s: s.update(dts=s["dts"].astype(np.float32)), "dtype"),
        (lambda s: s.update(dt_scale=np.array([0.5])), "dt_scale"),
        (lambda s: s.pop("dt_scale"), "incomplete"),
    ],
)
def test_a_section_that_does_not_match_the_library_is_refused(tiny_library_path, tmp_path, change, message):
    lib, _, tree = _open(tiny_library_path)
    sections = {s: {n: np.array(a) for n, a in lib.arrays(s).items()} for s in lib.sections()}
    change(sections[SECTION])
    attrs = dict(lib.attrs)
    extra = {k: json.loads(attrs[k]) for k in ("grid_meta", "grid_stats", "n_coarse")}
    bad = write_library(
        tmp_path / "bad.h5", sections, config=lib.config, body=lib.body, body_fingerprint=attrs["body_fingerprint"],
        identity_fingerprint=attrs["identity_fingerprint"], extra_attrs=extra,
    )  # fmt: skip
    renderer = ExemplarRenderer(load_body_model(), load_library_config(TINY).exemplars)
    with pytest.raises(LibraryError, match=rf"{message}.*rebuild"):
        stored_leaf_distance_transforms(open_library(bad), tree, renderer)


def test_estimate_warns_and_records_when_the_library_stores_none(tmp_path):
    """A library without them still estimates (rendering leaves on demand), says so, and run.json records it."""
    from mvpose.estimate.estimate_config import load_estimate_config
    from mvpose.estimate.run_estimate import UntrainedLibraryWarning, estimate_sequence
    from mvpose.library.leaf_distance_transforms import NoStoredLeafDTsWarning
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    config = load_library_config(TINY)
    off = dataclasses.replace(config, build=dataclasses.replace(config.build, store_leaf_dts=False))
    lib = build_library(off, tmp_path / "no-dts.h5").path
    sim = {
        "seed": 4,
        "frame_rate": 20.0,
        "cameras": {"count": 3, "width": 320, "height": 240},
        "sequences": [{"name": "s", "actor": 1, "outfit": 0, "duration_s": 0.1, "activities": ["raise_both"]}],
    }
    (seq,) = simulate(simulation_config_from_dict(sim, "s.toml"), tmp_path / "sim")
    est = load_estimate_config(Path(TINY).parents[1] / "estimate" / "fast.toml")
    with pytest.warns(NoStoredLeafDTsWarning, match="stores no leaf distance transforms.*add-leaf-dts"):
        with pytest.warns(UntrainedLibraryWarning):
            report = estimate_sequence(seq.path, lib, tmp_path / "out", config=est, frames=(0, 1))
    assert json.loads((report.out_dir / "run.json").read_text())["library_leaf_dts"] == "rendered on demand"
