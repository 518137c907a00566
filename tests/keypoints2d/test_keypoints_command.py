"""`mvpose triangulate-keypoints` and `mvpose eval --keypoints2d` end to end on a tiny synthetic folder."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from mvpose_cli.main import cli

from mvpose.keypoints2d.skeletons import HALPE_26
from tests.keypoints2d.rig import keypoints_b, make_cameras, write_detections, write_sequence


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("kp-cli")
    cameras, kp = make_cameras(), keypoints_b()
    write_sequence(root / "seq", cameras, kp)
    write_detections(root / "det", cameras, kp, HALPE_26, noise_px=0.3)
    return root


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_triangulate_then_eval_against_ground_truth_and_detections(folders, tmp_path):
    out = tmp_path / "tri"
    result = run("triangulate-keypoints", "--seq", folders / "seq", "--keypoints2d", folders / "det", "--out", out)
    assert result.exit_code == 0, result.output
    assert "skeleton HALPE_26; frames 6, complete (all 8 keypoints, rows of poses.csv) 6" in result.output
    assert f"results written to {out}" in result.output
    assert json.loads((out / "run.json").read_text())["settings"]["threshold_px"] == 20.0

    scored = run("eval", "--gt", folders / "seq", "--pred", out)
    assert scored.exit_code == 0, scored.output
    row = scored.stdout.splitlines()[1].split()
    assert row[:5] == ["estimate", "seq", "6", "6", "0"] and float(row[5]) < 1.0  # cm

    report = tmp_path / "report"
    args = ("eval", "--keypoints2d", folders / "det", "--seq", folders / "seq", "--pred", f"tri={out}")
    checked = run(*args, "--out", report, "--min-confidence", "0.4")
    assert checked.exit_code == 0, checked.output
    assert "tri: estimate" in checked.output and "confidence >= 0.4" in checked.output
    assert "100.0 % of 6 frame(s) agree with the detections" in checked.output
    for suffix in ("csv", "json", "png"):
        assert (report / f"keypoints2d_tri.{suffix}").is_file()

    both = run("eval", "--keypoints2d", folders / "det", "--gt", folders / "seq", "--pred", out, "--no-plots")
    assert both.exit_code == 0, both.output
    assert "estimate: estimate" in both.output and "configuration  sequence" in both.output


def test_usage_and_data_errors(folders, tmp_path):
    r = run("eval", "--seq", folders / "seq", "--pred", tmp_path)
    assert r.exit_code == 2 and "--seq goes with --keypoints2d" in r.output
    r = run("eval", "--keypoints2d", folders / "det", "--seq", folders / "seq")
    assert r.exit_code == 2 and "--keypoints2d needs --pred" in r.output
    bad = tmp_path / "bad" / "cam01_json"
    bad.mkdir(parents=True)
    (bad / "cam01_000000000004_keypoints.json").write_text("{")
    r = run("triangulate-keypoints", "--seq", folders / "seq", "--keypoints2d", bad.parent, "--out", tmp_path / "o")
    assert r.exit_code == 1 and "cam01_000000000004_keypoints.json (frame 4): not valid JSON" in r.output
    assert "Traceback" not in r.output
