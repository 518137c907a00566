"""`mvpose eval` through click's CliRunner: the printed table, the report folder, the batch forms, the errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from mvpose_cli.main import cli

from tests.evaluate.test_eval_report import write_results, write_sequence

CM = np.array([3.0, 6.0, 12.0, 2.0, 8.0, 20.0])


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval-cli").resolve()
    gt = write_sequence(root / "seq", 6, seed=21)
    write_results(root / "out", gt, CM, missing=(2,), seconds=1.5, seed=22)
    write_results(root / "det", gt, CM + 1.0)
    other = write_sequence(root / "seq2", 4, seed=23)
    write_results(root / "out2", other, [1.0, 1.0, 1.0, 1.0], seconds=0.5, seed=24)
    return root


def run(*args):
    return CliRunner().invoke(cli, ["eval", *map(str, args)])


def test_pred_gt_prints_table1_without_writing(pair):
    result = run("--pred", pair / "out", "--gt", pair / "seq")
    assert result.exit_code == 0, result.output
    kept = np.delete(CM, 2)
    header, row = result.stdout.splitlines()[:2]
    assert header.split()[:5] == ["configuration", "sequence", "frames", "scored", "missing"]
    assert row.split() == ["estimate", "seq", "6", "5", "1", f"{kept.mean():.2f}", "±", f"{kept.std():.2f}",
                           f"{np.median(kept):.2f}", f"{100 * np.mean(kept < 10):.1f}", "%", "1.500",
                           "5/5"]  # fmt: skip
    assert "mean±std cm (all 8)" in header and header.endswith("facing right")
    assert "estimate on seq: 1 frame(s) without an estimate, 0 estimated frame(s) without ground truth" in result.stdout
    assert "note:" in result.stdout and "says it was estimated on elsewhere" in result.stdout
    assert not (pair / "out" / "report.md").exists()


def test_labelled_preds_and_out_write_the_report(pair, tmp_path):
    out = tmp_path / "report"
    result = run(
        "--gt", pair / "seq", "--pred", f"full={pair / 'out'}", "--pred", f"shape-det={pair / 'det'}", "--out", out
    )
    assert result.exit_code == 0, result.output
    assert f"report written to {out / 'report.md'}" in result.stdout
    lines = result.stdout.splitlines()
    assert lines[1].startswith("full ") and lines[2].startswith("shape-det ")
    md = (out / "report.md").read_text()
    assert f"| shape-det | 6 | 6 | 0 | {(CM + 1).mean():.2f} | {(CM + 1).std():.2f} |" in md
    # The reproducing command line, with absolute paths, in the canonical --case form.
    assert f"mvpose eval --case {pair / 'seq'} full={pair / 'out'} --case {pair / 'seq'} shape-det={pair / 'det'}" in md
    for name in ("errors.csv", "summary.json", "pose_error_over_time_seq.png", "best_of_top_k_full.png"):
        assert (out / name).is_file(), name
    assert (out / "pose_error_over_time_seq.png").stat().st_size > 10_000


def test_case_batch_pools_a_label_over_sequences(pair, tmp_path):
    out = tmp_path / "r"
    result = run("--case", pair / "seq", f"full={pair / 'out'}", "--case", pair / "seq2", f"full={pair / 'out2'}",
                 "--out", out, "--no-plots")  # fmt: skip
    assert result.exit_code == 0, result.output
    pooled = np.concatenate([np.delete(CM, 2), np.ones(4)])
    overall = [line for line in result.stdout.splitlines() if line.split()[:2] == ["full", "all"]]
    assert overall and f"{pooled.mean():.2f} ± {pooled.std():.2f}" in overall[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["configurations"]["full"]["summary"]["n_scored"] == 9
    assert not list(out.glob("*.png"))


def test_cases_file(pair, tmp_path):
    cases = pair / "cases.toml"
    cases.write_text('[[case]]\ngt = "seq"\npred = { a = "out", b = "det" }\n[[case]]\ngt = "seq2"\npred = "out2"\n')
    result = run("--cases", cases)
    assert result.exit_code == 0, result.output
    labels = [line.split()[0] for line in result.stdout.splitlines()[1:4]]
    assert labels == ["a", "b", "estimate"]


def test_correct_cm_changes_the_threshold(pair):
    result = run("--pred", pair / "out", "--gt", pair / "seq", "--correct-cm", "5")
    assert result.exit_code == 0, result.output
    assert "<5cm" in result.stdout.splitlines()[0] and "40.0 %" in result.stdout


def test_user_errors_exit_1_with_a_clear_message(pair, tmp_path):
    no_poses = run("--pred", pair / "seq", "--gt", pair / "seq")
    assert no_poses.exit_code == 1
    assert "holds no poses.csv, so it is not a results folder of `mvpose estimate`" in no_poses.output
    no_gt = run("--pred", pair / "out", "--gt", pair / "out")
    assert no_gt.exit_code == 1 and "holds no groundtruth.csv" in no_gt.output
    longer = run("--case", pair / "seq2", pair / "out")  # estimate frames 0–5, ground truth 0–3: scored, and said
    assert longer.exit_code == 0, longer.output
    assert "1 frame(s) without an estimate, 2 estimated frame(s) without ground truth" in longer.stdout
    late = write_sequence(tmp_path / "late", 2, seed=3, first=40)
    write_results(tmp_path / "late_out", late, [1.0, 1.0])
    disjoint = run("--pred", tmp_path / "late_out", "--gt", pair / "seq")
    assert disjoint.exit_code == 1 and "(40–41)" in disjoint.output and "do not overlap" in disjoint.output
    bad = tmp_path / "bad"
    bad.mkdir()
    text = (pair / "out" / "poses.csv").read_text().replace("l_wrist_x", "left_wrist_x", 1)
    (bad / "poses.csv").write_text(text)
    columns = run("--pred", bad, "--gt", pair / "seq")
    assert columns.exit_code == 1
    assert "bad header: missing column(s) l_wrist_x; unknown column(s) left_wrist_x" in columns.output
    for r in (no_poses, no_gt, disjoint, columns):
        assert "Traceback" not in r.output


def test_usage_errors_exit_2(pair):
    assert "--pred needs --gt" in run("--pred", pair / "out").output
    assert "--gt needs at least one --pred" in run("--gt", pair / "seq").output
    nothing = run()
    assert nothing.exit_code == 2 and "nothing to score" in nothing.output
    bad_label = run("--pred", "=x", "--gt", pair / "seq")
    assert bad_label.exit_code == 2 and "non-empty label" in bad_label.output
    help_text = run("--help").output
    assert "mvpose eval --gt sim/seq02 --pred full=out/full/seq02" in help_text and "--cases" in help_text
    assert "--joints arms" in help_text and "facing right" in help_text
    bad_joints = run("--pred", pair / "out", "--gt", pair / "seq", "--joints", "legs")
    assert bad_joints.exit_code == 2 and "'legs' is not one of 'all', 'arms'" in bad_joints.output


def test_joints_arms_scores_the_arm_joints(pair):
    result = run("--pred", pair / "det", "--gt", pair / "seq", "--joints", "arms")
    assert result.exit_code == 0, result.output
    header, row = result.stdout.splitlines()[:2]
    arm = (CM + 1.0) * (np.arange(3, 9) / 4.5).mean()
    assert "mean±std cm (arms)" in header
    assert f"{arm.mean():.2f} ± {arm.std():.2f}" in row and row.endswith(" 6/6")


def test_gt_may_be_a_reference_pose_table(pair, tmp_path):
    # A reference table (e.g. triangulated detections) scores like the sequence folder holding it.
    folder = run("--pred", pair / "det", "--gt", pair / "seq", "--joints", "arms")
    table = run("--pred", pair / "det", "--gt", pair / "seq" / "groundtruth.csv", "--joints", "arms")
    assert table.exit_code == 0, table.output
    assert table.stdout.splitlines()[1] == folder.stdout.splitlines()[1]
    assert "note:" not in table.stdout
    other = tmp_path / "reference.txt"
    other.write_text("x")
    wrong = run("--pred", pair / "det", "--gt", other)
    assert wrong.exit_code == 1 and "neither a sequence folder nor a .csv pose table" in wrong.output
    k2d = run("--pred", pair / "det", "--gt", pair / "seq" / "groundtruth.csv", "--keypoints2d", tmp_path)
    assert k2d.exit_code == 2 and "give --seq SEQDIR for --keypoints2d" in k2d.output
