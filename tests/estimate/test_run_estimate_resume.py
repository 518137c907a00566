"""``mvpose estimate`` stopped in every way resumes to the same result, bit for bit, as a run never stopped.

Stops: ``--frames`` ending early, an interrupt (Ctrl-C), a process killed at any point of a frame's writes
(SIGKILL, or a fault raised there), a full disk (a small tmpfs when one can be mounted, else the free-space
probe told so).  Also: a results folder refuses another sequence or first frame, an interrupted folder is
readable, and out-of-space, read-only and missing folders end in a clear error, never a traceback.
"""

import dataclasses
import errno
import filecmp
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mvpose.errors import MvposeError, OutputWriteError
from mvpose.estimate.estimate_config import load_estimate_config
from mvpose.estimate.run_estimate import estimate_sequence
from mvpose.export.errors import RunInterrupted
from mvpose.sequence.pose_table import read_pose_table

pytestmark = pytest.mark.filterwarnings("ignore::mvpose.estimate.run_estimate.UntrainedLibraryWarning")

ROOT = Path(__file__).resolve().parents[2]
FAST = ROOT / "configs" / "estimate" / "fast.toml"
SIM = {
    "seed": 12,
    "frame_rate": 20.0,
    "cameras": {"count": 3, "width": 640, "height": 480},
    "effects": {"distractor_people": 1, "lighting_steps": 1},
    "sequences": [{"name": "res", "actor": 1, "outfit": 2, "duration_s": 0.4, "activities": ["wave_right"]}],
}
N_FRAMES = 8
POSE_FILES = ("poses.csv", "poses.trc", "poses.json", "poses.bvh", "poses.c3d", "poses_online.csv",
              "poses_online.trc", "poses_single_frame.csv")  # fmt: skip
#: Attributes that hold times (they differ between any two runs).
TIMES = {"timings", "wall_seconds"}


def _config():
    """The fast preset, with a short trellis window and the texture model learned from the third frame on, so
    that a resume has a sliding window, predictions and a texture model to get right."""
    c = load_estimate_config(FAST)
    c = dataclasses.replace(c, cascade=dataclasses.replace(c.cascade, k_pos_ver_rdr_opt=2))
    c = dataclasses.replace(c, temporal=dataclasses.replace(c.temporal, window_frames=3))
    return dataclasses.replace(c, texture=dataclasses.replace(c.texture, start_frame=2))


@pytest.fixture(scope="module")
def case(tmp_path_factory, tiny_library_path):
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    root = tmp_path_factory.mktemp("resume")
    lib = Path(shutil.copy(tiny_library_path, root / "tiny.h5"))
    (seq,) = simulate(simulation_config_from_dict(SIM, "res.toml"), root / "sim")
    config = _config()
    reference = root / "reference"
    report = estimate_sequence(seq.path, lib, reference, config=config, n_jobs=2)
    assert report.n_frames == N_FRAMES
    with h5py.File(reference / "hypotheses.h5") as h5:
        assert h5["texture"].attrs["frame"] == N_FRAMES - 1  # learned, and updated to the last frame
        assert sum(int(h5["frames"][f]["source"][()].sum()) > 0 for f in h5["frames"]) > 0  # predictions used
    return root, lib, seq.path, config, reference


def _walk(a, b, path, problems):
    for k in a:
        if k not in b:
            problems.append(f"{path}/{k} missing")
        elif isinstance(a[k], h5py.Group):
            _walk(a[k], b[k], f"{path}/{k}", problems)
        elif not np.array_equal(a[k][()], b[k][()], equal_nan=a[k].dtype.kind == "f"):
            problems.append(f"{path}/{k} differs")
    for k in set(a) ^ set(b):
        if k not in a:
            problems.append(f"{path}/{k} extra")
    for k, v in a.attrs.items():
        if k not in TIMES and (k not in b.attrs or not np.array_equal(np.asarray(v), np.asarray(b.attrs[k]))):
            problems.append(f"{path} attribute {k} differs")


def assert_same_results(reference: Path, out: Path) -> None:
    """Every frame's hypotheses, trajectories and attributes, the texture model and the pose files, bit for bit."""
    problems: list[str] = []
    with h5py.File(reference / "hypotheses.h5") as a, h5py.File(out / "hypotheses.h5") as b:
        _walk(a["frames"], b["frames"], "frames", problems)
        _walk(a["texture"], b["texture"], "texture", problems)
        assert sorted(b["frames"]) == sorted(a["frames"])
    for name in POSE_FILES:
        if not filecmp.cmp(reference / name, out / name, shallow=False):
            problems.append(f"{name} differs")
    assert not problems, problems[:10]
    run = json.loads((out / "run.json").read_text())
    assert run["complete"] and run["frames"]["count"] == run["frames"]["requested"] == N_FRAMES


@pytest.mark.parametrize("stop", [1, 3, 6])
def test_resume_after_frames_stop_early_is_exact(case, tmp_path, stop):
    # The case: --frames 0:7 then --resume over the whole sequence differed by up to 8 cm, because the
    # replayed frames were not pre-processed again (the background models and tracking prior fell behind).
    _, lib, seq, config, reference = case
    out = tmp_path / "out"
    first = estimate_sequence(seq, lib, out, config=config, frames=(0, stop), n_jobs=2)
    assert first.n_frames == stop
    report = estimate_sequence(seq, lib, out, config=config, resume=True, n_jobs=2)
    assert report.resumed_frames == stop and report.n_frames == N_FRAMES
    assert_same_results(reference, out)


def test_an_interrupt_keeps_a_readable_folder_and_says_how_to_resume(case, tmp_path):
    _, lib, seq, config, reference = case
    out = tmp_path / "out"

    def ctrl_c(done, total, result):
        if done == 4:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted, match=r"stopped after 4 of 8 frames; .*\(hypotheses\.h5, poses\.\*\).*--resume"):
        estimate_sequence(seq, lib, out, config=config, n_jobs=2, progress=ctrl_c)
    # Readable: the pose files of the finished frames (eval needs poses.csv), and a run.json that says unfinished.
    assert len(read_pose_table(out / "poses.csv")) == 4
    run = json.loads((out / "run.json").read_text())
    assert run["complete"] is False and run["frames"]["count"] == 4 and run["frames"]["requested"] == N_FRAMES
    estimate_sequence(seq, lib, out, config=config, resume=True, n_jobs=2)
    assert_same_results(reference, out)


class _Killed(BaseException):
    """Stands for a SIGKILL at one point of a frame's writes (a BaseException: nothing catches it on the way)."""


@pytest.mark.parametrize("where", ["texture_written", "frame_written", "texture_promoted"])
def test_a_run_killed_at_any_point_of_a_frame_resumes_exactly(case, tmp_path, monkeypatch, where):
    """A kill between the texture model's write and its frame's (the model a finished frame needs must survive),
    between the frame's write and the texture slots' swap, and in the middle of the swap."""
    import mvpose.estimate.run_estimate as run_estimate
    from mvpose.export.results_folder import ResultsFolder

    _, lib, seq, config, reference = case
    out = tmp_path / "out"
    at = 4
    real_fill, real_promote, real_write = run_estimate._fill_frame, run_estimate._promote_texture, None
    real_write = ResultsFolder.write_frame

    def fill(g, r, *args):
        if where == "texture_written" and r.frame == at:
            raise _Killed  # the texture model after frame 4 is in its slot, frame 4 is not written
        return real_fill(g, r, *args)

    def write_frame(self, frame, fn):
        real_write(self, frame, fn)
        if where == "frame_written" and frame == at:
            raise _Killed  # frame 4 is written, its texture model not yet promoted

    def promote(h5):
        if where == "texture_promoted" and "frames/000004" in h5:
            h5.move("texture", "texture_swap")
            raise _Killed  # half way through the swap of the slots
        return real_promote(h5)

    monkeypatch.setattr(run_estimate, "_fill_frame", fill)
    monkeypatch.setattr(ResultsFolder, "write_frame", write_frame)
    monkeypatch.setattr(run_estimate, "_promote_texture", promote)
    with pytest.raises(_Killed):
        estimate_sequence(seq, lib, out, config=config, n_jobs=2)
    monkeypatch.undo()
    report = estimate_sequence(seq, lib, out, config=config, resume=True, n_jobs=2)
    assert report.resumed_frames == (at if where == "texture_written" else at + 1)
    assert_same_results(reference, out)


def test_a_process_killed_with_sigkill_resumes_exactly(case, tmp_path):
    _, lib, seq, config, reference = case
    out = tmp_path / "out"
    cfg = tmp_path / "config.json"
    cfg.write_text(json.dumps(config.to_dict()))
    script = textwrap.dedent(f"""
        import json, os, signal, warnings
        warnings.simplefilter("ignore")
        from mvpose.estimate.estimate_config import estimate_config_from_dict
        from mvpose.estimate.run_estimate import estimate_sequence

        config = estimate_config_from_dict(json.loads(open({str(cfg)!r}).read()), "config")

        def kill(done, total, result):
            if done == 3:
                os.kill(os.getpid(), signal.SIGKILL)

        estimate_sequence({str(seq)!r}, {str(lib)!r}, {str(out)!r}, config=config, n_jobs=2, progress=kill)
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == -9, done.stderr[-2000:]
    # The folder of the killed run is readable: the pose files were written after the first frame.
    assert (out / "poses.csv").is_file() and not json.loads((out / "run.json").read_text())["complete"]
    report = estimate_sequence(seq, lib, out, config=config, resume=True, n_jobs=2)
    assert report.resumed_frames == 3
    assert_same_results(reference, out)


def test_resume_refuses_another_sequence_and_another_first_frame(case, tmp_path):
    _, lib, seq, config, _ = case
    out = tmp_path / "out"
    estimate_sequence(seq, lib, out, config=config, frames=(0, 2))
    # The case: --resume with another --seq exited 0, kept the first sequence's poses and named the new
    # one in run.json.
    other = tmp_path / "other"
    shutil.copytree(seq, other)
    with open(other / "calibration.toml", "a") as f:
        f.write("\n# recalibrated\n")
    with pytest.raises(MvposeError, match=r"holds the results of another sequence .*calibration_sha256.*--seq"):
        estimate_sequence(other, lib, out, config=config, resume=True)
    with pytest.raises(MvposeError, match=r"was started at frame 0.*--frames 0:B"):
        estimate_sequence(seq, lib, out, config=config, frames=(1, 4), resume=True)
    # The same sequence copied elsewhere is the same sequence.
    moved = tmp_path / "moved"
    shutil.copytree(seq, moved)
    assert estimate_sequence(moved, lib, out, config=config, frames=(0, 3), resume=True).resumed_frames == 2


def test_a_full_disk_stops_before_a_frame_and_the_run_resumes_exactly(case, tmp_path, monkeypatch):
    """Fault injection of the free-space probe (the tmpfs test below does it for real where it can mount one)."""
    import mvpose.export.results_folder as results_folder

    _, lib, seq, config, reference = case
    out = tmp_path / "out"
    calls = []

    def free(path):
        calls.append(1)
        return 1 << 20 if len(calls) > 6 else 1 << 40  # asked twice per frame: before its texture and its write

    monkeypatch.setattr(results_folder, "free_bytes", free)
    with pytest.raises(OutputWriteError, match=r"only 1\.0 MiB free .*stopped before frame 3 .*--resume"):
        estimate_sequence(seq, lib, out, config=config, n_jobs=2)
    monkeypatch.undo()
    assert len(read_pose_table(out / "poses.csv")) == 3
    estimate_sequence(seq, lib, out, config=config, resume=True, n_jobs=2)
    assert_same_results(reference, out)


def test_failed_writes_of_the_pose_files_keep_the_files_before(case, tmp_path, monkeypatch):
    """Full during the final export (the issue: a traceback and a truncated, invalid poses.json)."""
    import mvpose.atomic_files as atomic_files

    _, lib, seq, config, reference = case
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    before = {name: (out / name).read_bytes() for name in POSE_FILES}

    def no_space(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic_files.os, "replace", no_space)
    with pytest.raises(OutputWriteError, match=r"no space left on the device of .* while writing poses\.csv"):
        estimate_sequence(seq, lib, out, config=config, resume=True)
    monkeypatch.undo()
    assert {name: (out / name).read_bytes() for name in POSE_FILES} == before
    assert not [p for p in out.iterdir() if ".partial-" in p.name]  # no temporary file left behind


def test_unwritable_and_missing_folders_are_clear_errors(case, tmp_path, monkeypatch):
    _, lib, seq, config, _ = case
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(MvposeError, match="is a file; give a folder"):
        estimate_sequence(seq, lib, blocker, config=config, frames=(0, 1))
    with pytest.raises(OutputWriteError, match="a file is in the way"):
        estimate_sequence(seq, lib, blocker / "out", config=config, frames=(0, 1))
    real_mkdir = Path.mkdir

    def read_only(self, *args, **kwargs):
        if self.name == "ro":
            raise OSError(errno.EROFS, "Read-only file system", str(self))
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", read_only)
    with pytest.raises(OutputWriteError, match=r"cannot create the folder .*ro: .* is read-only"):
        estimate_sequence(seq, lib, tmp_path / "ro", config=config, frames=(0, 1))


def _mount_tmpfs(path: Path, size: str) -> bool:
    if not sys.platform.startswith("linux") or os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    return done.returncode == 0


@pytest.fixture
def small_disk(tmp_path):
    """A 4.6 MiB tmpfs (Linux, as root); skipped where it cannot be mounted."""
    mount = tmp_path / "disk"
    if not _mount_tmpfs(mount, "4700k"):
        pytest.skip("a tmpfs cannot be mounted here (needs Linux and root)")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def test_on_a_small_disk_a_run_stops_cleanly_keeps_its_frames_and_resumes_exactly(case, tmp_path, small_disk):
    # The case: a disk that filled while estimating ended in a segfault and 16 h5py tracebacks.
    _, lib, seq, config, reference = case
    out = small_disk / "out"
    with pytest.raises(OutputWriteError, match=r"MiB free on the device .*stopped before frame \d+ so that"):
        estimate_sequence(seq, lib, out, config=config, n_jobs=2)
    with h5py.File(out / "hypotheses.h5") as h5:  # whole: every finished frame reads back
        finished = sorted(h5["frames"])
        for name in finished:
            assert h5["frames"][name]["pose"].shape[0] > 0
    assert len(finished) >= 1 and len(read_pose_table(out / "poses.csv")) == len(finished)
    # Full to the last byte: the final export fails cleanly, and the files before stay.
    before = {name: (out / name).read_bytes() for name in ("poses.csv", "poses.json", "run.json")}
    fd = os.open(small_disk / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        while os.write(fd, b"\0" * 4096):
            pass
    except OSError:
        pass
    finally:
        os.close(fd)
    with pytest.raises(OutputWriteError, match=r"no space left on the device .*--resume"):
        estimate_sequence(seq, lib, out, config=config, frames=(0, len(finished)), resume=True)
    assert {name: (out / name).read_bytes() for name in before} == before
    # Read-only: a clear error.
    (small_disk / "filler").unlink()
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    with pytest.raises(OutputWriteError, match="read-only"):
        estimate_sequence(seq, lib, out, config=config, resume=True)
    # Moved to a disk with room, the run resumes to the uninterrupted result.
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    estimate_sequence(seq, lib, moved, config=config, resume=True, n_jobs=2)
    assert_same_results(reference, moved)


def test_the_command_line_reports_interrupts_full_disks_and_refusals_without_tracebacks(case, tmp_path, monkeypatch):
    from mvpose_cli.main import cli

    import mvpose.estimate.run_estimate as run_estimate
    import mvpose.export.results_folder as results_folder

    _, lib, seq, _, _ = case
    base = ["estimate", "--seq", str(seq), "--library", str(lib), "--config", str(FAST), "--frames", "0:4"]
    real_step = run_estimate._CascadeRun.step

    def interrupted(self, f, images, pre):
        if f == 2:
            raise KeyboardInterrupt
        return real_step(self, f, images, pre)

    monkeypatch.setattr(run_estimate._CascadeRun, "step", interrupted)
    result = CliRunner().invoke(cli, [*base, "--out", str(tmp_path / "int")])
    assert result.exit_code == 130, result.output
    assert "Interrupted: stopped after 2 of 4 frames" in result.output and "--resume" in result.output
    monkeypatch.undo()
    monkeypatch.setattr(results_folder, "free_bytes", lambda path: 1000)
    result = CliRunner().invoke(cli, [*base, "--out", str(tmp_path / "full")])
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert "Error: only 0.0 MiB free" in result.output and "stopped before frame 0" in result.output
    assert not (tmp_path / "full").exists()  # nothing finished: the folder the run made is gone again
    monkeypatch.undo()
    # A refused run leaves no output folder: a corrupt library, a NaN in the configuration.
    bad_lib = tmp_path / "bad.h5"
    shutil.copy(lib, bad_lib)
    with h5py.File(bad_lib, "r") as f:
        offset = f["leaf_dts"]["dts"].id.get_offset()
    data = bytearray(bad_lib.read_bytes())
    data[offset + 100 : offset + 110] = b"\xff" * 10
    bad_lib.write_bytes(bytes(data))
    result = CliRunner().invoke(cli, [*base[:3], "--library", str(bad_lib), "--out", str(tmp_path / "r1")])
    assert result.exit_code == 1 and "is corrupt" in result.output and not (tmp_path / "r1").exists()
    nan = tmp_path / "nan.toml"
    nan.write_text("[cascade]\nopt_lambda = nan\n")
    result = CliRunner().invoke(cli, [*base[:5], "--config", str(nan), "--out", str(tmp_path / "r2")])
    assert result.exit_code == 1 and "opt_lambda: nan is not a finite number" in result.output
    assert not (tmp_path / "r2").exists()
