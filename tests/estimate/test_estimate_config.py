import dataclasses
from pathlib import Path

import pytest

from mvpose.errors import ConfigError
from mvpose.estimate.estimate_config import EstimateConfig, estimate_config_from_dict, load_estimate_config

PAPER = Path(__file__).resolve().parents[2] / "configs" / "estimate" / "paper.toml"


def test_paper_preset_holds_appendix_a_values():
    cfg = load_estimate_config(PAPER)
    assert cfg == EstimateConfig()
    assert cfg.matching.grid_px == (6, 3, 1, 1) and cfg.matching.tau == (0.01, 0.016, 0.02, 0.024)
    c = cfg.cascade
    assert (c.k_pos_sel, c.k_pos_ver_ex, c.k_pos_ver_rdr, c.k_pos_ver_rdr_opt) == (30000, 2000, 800, 50)
    assert (c.u_pos_sel_cm, c.u_pos_ver_ex_cm) == (1.25, 1.75)
    assert (cfg.temporal.window_frames, cfg.temporal.k_traj, cfg.texture.alpha) == (50, 500, 0.1)


def test_bad_values_are_named():
    with pytest.raises(ConfigError, match=r"x\.toml\.mode: 'fast' is not one of"):
        estimate_config_from_dict({"mode": "fast"}, "x.toml")
    with pytest.raises(ConfigError, match="one value per tree level"):
        estimate_config_from_dict({"matching": {"grid_px": [6, 3], "tau": [0.1]}}, "x.toml")


@pytest.mark.parametrize("name", ["fast.toml", "lean_fast.toml"])
def test_other_presets_load_and_differ_from_the_paper_only_in_speed_settings(name):
    cfg = load_estimate_config(PAPER.parent / name)
    assert cfg.cascade.k_pos_sel < EstimateConfig().cascade.k_pos_sel
    assert cfg.preprocess == EstimateConfig().preprocess and cfg.matching.tau == EstimateConfig().matching.tau
    if name == "lean_fast.toml":
        assert cfg.matching.max_survivors_per_level == 30000


def test_balanced_preset_keeps_the_papers_cascade_and_prunes_the_traversal():
    paper = load_estimate_config(PAPER)
    cfg = load_estimate_config(PAPER.parent / "balanced.toml")
    # Every K value and threshold of the paper's cascade; only the optimisation's rim settings, which the
    # paper leaves open, are coarser (docs/estimate_speed.md, "Settings the paper leaves open"), and eq. 9's
    # chamfer is capped (docs/robust_chamfer.md).
    assert (cfg.cascade.opt_rim_every, cfg.cascade.opt_contour_spacing_px) == (20, 1.5)
    assert (cfg.cascade.rdr_chamfer_truncation_px, paper.cascade.rdr_chamfer_truncation_px) == (5.0, 0.0)
    same_rims = dataclasses.replace(
        cfg.cascade,
        opt_rim_every=paper.cascade.opt_rim_every,
        opt_contour_spacing_px=paper.cascade.opt_contour_spacing_px,
        rdr_chamfer_truncation_px=paper.cascade.rdr_chamfer_truncation_px,
    )
    assert same_rims == paper.cascade and cfg.preprocess == paper.preprocess and cfg.temporal == paper.temporal
    assert cfg.matching.survival_quantile > paper.matching.survival_quantile
    assert cfg.matching.max_survivors_per_level < paper.matching.max_survivors_per_level


def test_preprocess_switches_are_typed():
    cfg = estimate_config_from_dict({"preprocess": {"refine_unseen": False}}, "x.toml")
    assert cfg.preprocess.refine_unseen is False
    with pytest.raises(ConfigError, match="refine_unseen"):
        estimate_config_from_dict({"preprocess": {"refine_unseen": 3}}, "x.toml")


def test_the_beam_is_one_number_or_one_per_tree_level():
    cfg = estimate_config_from_dict({"matching": {"max_survivors_per_level": [5000, 300, 5000, 5000]}}, "x.toml")
    assert cfg.matching.max_survivors_per_level == (5000, 300, 5000, 5000)
    assert (
        estimate_config_from_dict(
            {"matching": {"max_survivors_per_level": 7}}, "x.toml"
        ).matching.max_survivors_per_level
        == 7
    )
    with pytest.raises(ConfigError, match=r"gives 3 values for the 4 tree levels"):
        estimate_config_from_dict({"matching": {"max_survivors_per_level": [1, 2, 3]}}, "x.toml")
    with pytest.raises(ConfigError, match=r"max_survivors_per_level\[1\]"):
        estimate_config_from_dict({"matching": {"max_survivors_per_level": [10, 0, 10, 10]}}, "x.toml")
    with pytest.raises(ConfigError, match="max_survivors_per_level"):
        estimate_config_from_dict({"matching": {"max_survivors_per_level": "wide"}}, "x.toml")
