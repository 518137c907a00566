"""`mvpose train` through click's CliRunner: summary lines, the models in the library, plots, errors."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner
from mvpose_cli.main import cli

TINY = Path(__file__).resolve().parents[2] / "configs" / "library" / "tiny.toml"
SIM = {
    "seed": 11,
    "frame_rate": 20.0,
    "cameras": {"count": 3, "width": 320, "height": 240},
    "effects": {"distractor_people": 0, "lighting_steps": 1},
    "sequences": [{"name": "cli", "actor": 2, "outfit": 1, "duration_s": 0.25, "activities": ["wave_left"]}],
}


@pytest.fixture(scope="module")
def setup(tmp_path_factory, tiny_library_path):
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    root = tmp_path_factory.mktemp("train-cli")
    lib = Path(shutil.copy(tiny_library_path, root / "tiny.h5"))
    (summary,) = simulate(simulation_config_from_dict(SIM, "cli.toml"), root / "sim", images=True)
    return root, lib, summary.path


def test_train_writes_models_and_prints_summary(setup, tmp_path):
    from mvpose.models.trained_models import load_models

    _, lib, seq = setup
    into = tmp_path / "lib.h5"
    shutil.copy(lib, into)
    plots = tmp_path / "plots"
    result = CliRunner().invoke(
        cli, ["train", "--library", str(into), "--seqs", str(seq), "--max-frames", "4", "--plots", str(plots)]
    )
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert f"models written to {into}" in out
    assert "labelled images: 12 from 4 frames of 1 sequence(s)" in out
    assert "matching likelihoods: L1: 12+" in out and "selection PDFs: 12 correct" in out
    assert "transition model: 5 frames (4 pairs) at 20 fps, 0 BVH take(s)" in out
    for name in ("selection_pdfs.png", "matching_likelihoods.png", "transition_model.png"):
        assert (plots / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    models = load_models(into)
    assert models.provenance["frames_used"] == {str(seq): 4}


def test_train_out_writes_a_separate_model_file(setup, tmp_path):
    from mvpose.library.build import open_library
    from mvpose.models.trained_models import load_models

    _, lib, seq = setup
    mfile = tmp_path / "m.h5"
    result = CliRunner().invoke(
        cli, ["train", "--library", str(lib), "--seqs", str(seq), "--max-frames", "4", "--out", str(mfile)]
    )
    assert result.exit_code == 0, result.output
    assert "models" not in open_library(lib).sections()  # the library itself is untouched
    assert load_models(lib, mfile).selection.n_positive == 12


def test_missing_groundtruth_exits_1_naming_the_file(setup, tmp_path):
    _, lib, seq = setup
    bare = tmp_path / "unlabelled"
    shutil.copytree(seq, bare)
    (bare / "groundtruth.csv").unlink()
    result = CliRunner().invoke(cli, ["train", "--library", str(lib), "--seqs", str(bare)])
    assert result.exit_code == 1
    assert f"{bare / 'groundtruth.csv'} not found" in result.output
    assert "Traceback" not in result.output


def test_not_a_library_exits_1(setup, tmp_path):
    _, _, seq = setup
    junk = tmp_path / "junk.h5"
    junk.write_text("hello")
    result = CliRunner().invoke(cli, ["train", "--library", str(junk), "--seqs", str(seq)])
    assert result.exit_code == 1 and "junk.h5" in result.output and "library" in result.output
