import zipfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mvpose.cameras.calibration_toml import read_calibration
from mvpose.errors import SequenceError
from mvpose.sequence.fetch_demo import DEMO_PREFIX, download_pose2sim_wheel, unpack_pose2sim_demo
from mvpose.sequence.sequence_folder import SequenceWarning, open_sequence

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "pose2sim-balancing"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason=f"shared real footage not found at {SHARED}")


@pytest.fixture(scope="module")
def fake_wheel(tmp_path_factory):
    """A wheel with the layout of pose2sim's, made from the shared trial (no download in tests)."""
    path = tmp_path_factory.mktemp("wheel") / "pose2sim-0.10.49-py3-none-any.whl"
    with zipfile.ZipFile(path, "w") as z:
        for video in sorted((SHARED / "videos").glob("*.mp4")):
            z.write(video, DEMO_PREFIX + "videos/" + video.name)
        z.write(SHARED / "calibration.qca.txt", DEMO_PREFIX + "calibration/Calib.qca.txt")
        z.writestr(DEMO_PREFIX + "Config.toml", "# not needed\n")
        z.write(SHARED / "LICENSE-pose2sim.txt", "pose2sim-0.10.49.dist-info/licenses/LICENSE")
    return path


@needs_shared
def test_unpacked_demo_is_the_shared_trial(fake_wheel, tmp_path):
    dest = unpack_pose2sim_demo(fake_wheel, tmp_path / "demo")
    ours, shared = read_calibration(dest / "calibration.toml"), read_calibration(SHARED / "calibration.toml")
    assert [c.name for c in ours] == ["cam01", "cam02", "cam03", "cam04"]
    for a, b in zip(ours, shared, strict=True):
        np.testing.assert_allclose(a.K, b.K, atol=1e-9)
        np.testing.assert_allclose(a.R, b.R, atol=1e-9)
        np.testing.assert_allclose(a.t, b.t, atol=1e-9)
    assert (dest / "LICENSE-pose2sim.txt").is_file()
    with pytest.warns(SequenceWarning, match="decodes as 1080x1920"):
        seq = open_sequence(dest)
    with seq:
        assert seq.n_cameras == 4 and seq.n_frames == 100 and seq.frame_rate == 60.0


@needs_shared
def test_cli_with_a_given_wheel_and_overwrite_guard(fake_wheel, tmp_path):
    from mvpose_cli.main import cli

    runner = CliRunner()
    result = runner.invoke(cli, ["fetch-demo", "pose2sim", str(tmp_path / "d"), "--wheel", str(fake_wheel)])
    assert result.exit_code == 0, result.output
    assert "4 videos" in result.output
    again = runner.invoke(cli, ["fetch-demo", "pose2sim", str(tmp_path / "d"), "--wheel", str(fake_wheel)])
    assert again.exit_code == 1 and "not empty" in again.output


def test_bad_wheels_are_clear_errors(tmp_path):
    junk = tmp_path / "x.whl"
    junk.write_bytes(b"not a zip")
    with pytest.raises(SequenceError, match="not a readable wheel"):
        unpack_pose2sim_demo(junk, tmp_path / "a")
    empty = tmp_path / "e.whl"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("other/file.txt", "x")
    with pytest.raises(SequenceError, match="no Pose2Sim/Demo_SinglePerson/ trial"):
        unpack_pose2sim_demo(empty, tmp_path / "b")


def test_failed_download_says_what_to_do(tmp_path):
    with pytest.raises(SequenceError, match="pass it with --wheel"):
        download_pose2sim_wheel(tmp_path, version="0.10.49", python="/bin/false")
