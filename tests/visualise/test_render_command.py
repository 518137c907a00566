"""``mvpose render`` through click."""

from __future__ import annotations

from click.testing import CliRunner
from mvpose_cli.main import cli


def test_render_command_writes_and_reports(sequence_dir, results_dir, tmp_path):
    out = tmp_path / "render"
    args = ["render", "--seq", str(sequence_dir), "--results", str(results_dir), "--out", str(out)]
    result = CliRunner().invoke(cli, [*args, "--png-every", "3", "--height", "64"])
    assert result.exit_code == 0, result.output
    assert "rendered frames 0:6 (6 frames, 5 with an estimate from poses.csv)" in result.output
    for name in ("overlay.mp4", "trajectories.png", "overlay_frames"):
        assert str(out / name) in result.output
        assert (out / name).exists()
    assert sorted(p.name for p in (out / "overlay_frames").iterdir()) == ["frame_000000.png", "frame_000003.png"]


def test_render_command_clear_errors(sequence_dir, tmp_path):
    (tmp_path / "empty").mkdir()
    args = ["render", "--seq", str(sequence_dir), "--results", str(tmp_path / "empty")]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 1
    assert "Error:" in result.output and "no poses.csv" in result.output and "Traceback" not in result.output
    result = CliRunner().invoke(cli, [*args, "--no-video"])
    assert result.exit_code == 2 and "--no-video needs --png" in result.output
    assert "render" in CliRunner().invoke(cli, ["--help"]).output
