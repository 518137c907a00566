"""Facing on the Pose2Sim balancing trial's rig, with exact ground truth.

Four portrait cameras, two in front of the subject and two behind, rolled and pitched, with their lens
distortion and off-centre principal points: the rig on which a front/back flip casts nearly the same
silhouettes.  Filmed by our simulator (a body of the estimator's family) through the trial's calibration,
the paper's system (tiny library, fast preset, with its temporal integration) must face the subject the right
way: on this rig the flips seen on other footage come from the subject's body, not from the cameras'
geometry (docs/facing.md).
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mvpose.estimate.estimate_config import load_estimate_config
from mvpose.estimate.run_estimate import estimate_sequence
from mvpose.sequence.pose_table import read_pose_table
from mvpose.simulate.sim_config import load_simulation_config
from mvpose.simulate.simulator import simulate

pytestmark = pytest.mark.filterwarnings("ignore::mvpose.estimate.run_estimate.UntrainedLibraryWarning")
ROOT = Path(__file__).resolve().parents[2]
ARMS = [2, 3, 4, 5, 6, 7]
SWAPPED = [5, 6, 7, 2, 3, 4]


@pytest.mark.slow
def test_the_cascade_faces_the_subject_right_on_the_trials_rig(tmp_path, tiny_library_path):
    preset = (ROOT / "configs" / "sim" / "pose2sim_rig.toml").read_text()
    preset = preset.replace(
        'calibration = "pose2sim_calibration.toml"', f'calibration = "{ROOT}/configs/sim/pose2sim_calibration.toml"'
    )
    preset = preset.replace("duration_s = 2.0", "duration_s = 0.2")
    cfg_path = tmp_path / "rig.toml"
    cfg_path.write_text(preset)
    simulate(load_simulation_config(cfg_path), tmp_path / "sim")
    seq = tmp_path / "sim" / "pose2sim_rig"
    config = replace(load_estimate_config(ROOT / "configs" / "estimate" / "fast.toml"), mode="full")
    estimate_sequence(seq, tiny_library_path, tmp_path / "est", config=config, n_jobs=2)
    gt = read_pose_table(seq / "groundtruth.csv")
    est = read_pose_table(tmp_path / "est" / "poses.csv")
    truth = {int(f): k for f, k in zip(gt.frame, gt.keypoints, strict=True)}
    right = []
    for f, k in zip(est.frame, est.keypoints, strict=True):
        g = truth[int(f)]
        as_labelled = np.linalg.norm(k[ARMS] - g[ARMS], axis=1).mean()
        swapped = np.linalg.norm(k[SWAPPED] - g[ARMS], axis=1).mean()
        right.append(as_labelled < swapped)
    assert len(right) == len(gt.frame)
    assert np.mean(right) >= 0.9, right
