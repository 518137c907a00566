import shutil

from click.testing import CliRunner
from mvpose_cli.main import cli


def test_simulate_then_check_sequence(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        "seed = 2\n[cameras]\nwidth = 320\nheight = 240\n[effects]\ndistractor_people = 0\ntrain = false\n"
        '[[sequences]]\nname = "s"\nduration_s = 0.2\nactivities = ["point"]\n'
    )
    runner = CliRunner()
    result = runner.invoke(cli, ["simulate", "--config", str(cfg), "--out", str(tmp_path / "o"), "--preview"])
    assert result.exit_code == 0, result.output
    assert "s: 4 frames, 1 person(s)" in result.output
    assert (tmp_path / "o" / "s" / "preview.png").is_file()
    again = runner.invoke(cli, ["simulate", "--config", str(cfg), "--out", str(tmp_path / "o")])
    assert "already written, skipped" in again.output
    check = runner.invoke(cli, ["check-sequence", str(tmp_path / "o" / "s"), "--decode"])
    assert check.exit_code == 0, check.output
    assert "3 cameras, 4 frames at 20 fps" in check.output
    assert "decoded all 4 frames" in check.output


def test_check_sequence_reports_a_missing_camera_without_a_traceback(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[cameras]\nwidth = 320\nheight = 240\n[[sequences]]\nname = "s"\nduration_s = 0.1\n')
    runner = CliRunner()
    assert runner.invoke(cli, ["simulate", "--config", str(cfg), "--out", str(tmp_path / "o")]).exit_code == 0
    seq = tmp_path / "o" / "s"
    (seq / "videos" / "cam_2.mp4").unlink()
    shutil.rmtree(seq / "background")
    result = runner.invoke(cli, ["check-sequence", str(seq)])
    assert result.exit_code == 1
    assert "cam_2" in result.output and "Traceback" not in result.output


def test_simulate_rejects_an_unknown_only_name(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[[sequences]]\nname = "s"\n')
    result = CliRunner().invoke(cli, ["simulate", "--config", str(cfg), "--out", str(tmp_path), "--only", "x"])
    assert result.exit_code == 1
    assert "no sequence named x" in result.output
