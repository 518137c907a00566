"""The search-or-objective check (mvpose.evaluate.objective_check, ``mvpose check-objective``) on a simulated
sequence of the estimator's own body family, where the truth must fit and win."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from mvpose_cli.main import cli

from mvpose.body.kinematics import keypoints
from mvpose.config.schema import to_table
from mvpose.estimate.estimate_config import load_estimate_config
from mvpose.estimate.rendering_verification import verify_by_rendering
from mvpose.estimate.single_frame import SingleFramePipeline
from mvpose.evaluate.objective_check import check_objective
from mvpose.sequence.pose_table import PoseTable, read_pose_table, write_pose_table
from mvpose.sequence.sequence_folder import open_sequence

ROOT = Path(__file__).resolve().parents[2]
FAST = ROOT / "configs" / "estimate" / "fast.toml"
pytestmark = pytest.mark.filterwarnings("ignore::mvpose.estimate.run_estimate.UntrainedLibraryWarning")


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    root = tmp_path_factory.mktemp("objective")
    cfg = root / "c.toml"
    cfg.write_text(
        "seed = 5\n[cameras]\nwidth = 320\nheight = 240\n[effects]\ndistractor_people = 0\ntrain = false\n"
        '[[sequences]]\nname = "s"\nduration_s = 0.2\nactivities = ["wave_right"]\n'
    )
    assert CliRunner().invoke(cli, ["simulate", "--config", str(cfg), "--out", str(root / "o")]).exit_code == 0
    return root / "o" / "s"


def _wrong(gt: PoseTable) -> PoseTable:
    """The truth with both upper arms raised to the horizontal and the elbows bent 90°: a wrong estimate."""
    pose = gt.pose.copy()
    pose[:, [6, 10]] = np.radians(100.0)
    pose[:, [8, 12]] = np.radians(90.0)
    return replace(gt, pose=pose)


def test_a_wrong_estimate_on_the_estimators_own_body_is_a_search_failure(sequence, tiny_library_path):
    seq = open_sequence(sequence)
    gt = read_pose_table(sequence / "groundtruth.csv")
    config = load_estimate_config(FAST)
    rows = check_objective(SingleFramePipeline(tiny_library_path, seq, config), seq, _wrong(gt), gt, [1, 3])
    assert [r.frame for r in rows] == [1, 3]
    for r in rows:
        assert r.fit_cm < 3.0  # the same body family: the fit reproduces the truth
        assert r.estimate_cm > 10.0
        assert max(r.fit_score, r.refined_score) > r.estimate_score
        assert r.verdict == "search"


def test_the_scores_are_eq9_as_rendering_verification_computes_it(sequence, tiny_library_path):
    seq = open_sequence(sequence)
    gt = read_pose_table(sequence / "groundtruth.csv")
    config = load_estimate_config(FAST)
    wrong = _wrong(gt)
    (row,) = check_objective(SingleFramePipeline(tiny_library_path, seq, config), seq, wrong, gt, [3])
    # independently: a fresh pipeline's pre-processing up to frame 3, then verify_by_rendering by hand
    pipeline = SingleFramePipeline(tiny_library_path, seq, config)
    for f in range(4):
        prepared = pipeline.prepare(f, seq.read_frame(f), detect=False)
    i = int(np.flatnonzero(wrong.frame == 3)[0])
    cas = config.cascade
    direct = verify_by_rendering(
        pipeline.model,
        wrong.pose[i][None],
        wrong.root[i][None],
        None,
        prepared.features_in_view,
        k_keep=1,
        mesh=pipeline.render_mesh,
        truncate_px=cas.rdr_chamfer_truncation_px or None,
    )
    assert row.estimate_score == pytest.approx(float(direct.shape_log_likelihood[0]), rel=1e-9)
    # the distance: the estimate's model keypoints to the reference's arm joints
    kp = keypoints(pipeline.model, wrong.pose[i][None], wrong.root[i][None])[0]
    j = int(np.flatnonzero(gt.frame == 3)[0])
    expected = np.linalg.norm(kp[2:8] - gt.keypoints[j][2:8], axis=1).mean() * 100.0
    assert row.estimate_cm == pytest.approx(expected, rel=1e-9)


def test_the_command_prints_the_table_and_writes_the_csv(sequence, tiny_library_path, tmp_path):
    gt = read_pose_table(sequence / "groundtruth.csv")
    results = tmp_path / "results"
    results.mkdir()
    write_pose_table(results / "poses.csv", _wrong(gt))
    config = load_estimate_config(FAST)
    (results / "run.json").write_text(json.dumps({"config": to_table(config), "library": str(tiny_library_path)}))
    out = tmp_path / "check.csv"
    args = ["check-objective", "--seq", sequence, "--results", results, "--reference", sequence / "groundtruth.csv"]
    result = CliRunner().invoke(cli, [*map(str, args), "--every", "2", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "verdict" in result.output and "search" in result.output
    lines = out.read_text().splitlines()
    assert lines[0].startswith("frame,estimate_cm") and len(lines) == 1 + len(range(0, len(set(gt.frame)), 2))


def test_the_command_refuses_a_folder_without_run_json(sequence, tmp_path):
    args = ["check-objective", "--seq", sequence, "--results", tmp_path, "--reference", sequence / "groundtruth.csv"]
    result = CliRunner().invoke(cli, list(map(str, args)))
    assert result.exit_code != 0
    assert "run.json" in result.output and "Traceback" not in result.output
