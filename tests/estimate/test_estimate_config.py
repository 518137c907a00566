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
