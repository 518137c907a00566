"""``render_results``: the overlay video, PNG frames, trajectory plot, and the clear errors."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from mvpose.errors import SequenceError
from mvpose.sequence.pose_table import write_pose_table
from mvpose.visualise import RenderError, RenderWarning
from mvpose.visualise.overlay import WARNING_COLOUR
from mvpose.visualise.render_results import render_results
from tests.visualise.conftest import (
    MISSING,
    N_FRAMES,
    POSE_FRAMES,
    make_cameras,
    poses_table,
    write_results,
    write_sequence,
)


def _video_frames(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened()
    frames = []
    while True:
        ok, image = cap.read()
        if not ok:
            break
        frames.append(image)
    cap.release()
    return frames


def _red_header_pixels(image: np.ndarray, header: int) -> int:
    band = image[:header].astype(int)
    return int((np.abs(band - np.array(WARNING_COLOUR)).sum(axis=2) < 60).sum())


def test_video_pngs_and_plot(sequence_dir, results_dir, tmp_path):
    seen = []
    report = render_results(
        sequence_dir, results_dir, out_dir=tmp_path, height=120, png_every=2, progress=lambda d, n: seen.append((d, n))
    )
    assert report.frames == range(0, POSE_FRAMES)  # the frames poses.csv covers
    assert report.n_estimated == POSE_FRAMES - 1
    assert seen == [(i, POSE_FRAMES) for i in range(1, POSE_FRAMES + 1)]
    assert report.video == tmp_path / "overlay.mp4"
    frames = _video_frames(report.video)
    assert len(frames) == POSE_FRAMES
    assert frames[0].shape == (report.size[1], report.size[0], 3)
    assert [p.name for p in report.png_files] == ["frame_000000.png", "frame_000002.png", "frame_000004.png"]
    assert report.png_dir == tmp_path / "overlay_frames"
    assert sorted(p.name for p in report.png_dir.iterdir()) == [p.name for p in report.png_files]
    pngs = {p.name: cv2.imread(str(p)) for p in report.png_files}
    header = report.size[1] - 120
    # "no estimate" (red) on the frame without one only
    assert _red_header_pixels(pngs[f"frame_{MISSING:06d}.png"], header) > 20
    assert _red_header_pixels(pngs["frame_000000.png"], header) == 0
    assert cv2.imread(str(report.trajectory_plot)) is not None
    assert report.trajectory_plot == tmp_path / "trajectories.png"
    assert not list(tmp_path.glob(".*partial*"))
    assert not (results_dir / "overlay.mp4").exists()  # --out elsewhere leaves the results folder alone


def test_frame_range_png_only_and_old_pngs_removed(sequence_dir, results_dir, tmp_path):
    (tmp_path / "overlay_frames").mkdir()
    (tmp_path / "overlay_frames" / "frame_000099.png").write_bytes(b"old")
    report = render_results(
        sequence_dir, results_dir, out_dir=tmp_path, frames=(3, None), height=64, video=False, png_every=1,
        trajectory_plot=False,
    )  # fmt: skip
    assert report.frames == range(3, N_FRAMES) and report.n_estimated == POSE_FRAMES - 3
    assert [p.name for p in report.png_files] == [f"frame_{i:06d}.png" for i in range(3, N_FRAMES)]
    assert not (tmp_path / "overlay_frames" / "frame_000099.png").exists()
    assert report.video is None and report.trajectory_plot is None
    assert not (tmp_path / "overlay.mp4").exists()


def test_other_pose_file_in_the_results_folder(sequence_dir, results_dir, tmp_path, model):
    results = Path(shutil.copytree(results_dir, tmp_path / "r"))
    write_pose_table(results / "poses_online.csv", poses_table(model, n=3, missing=None, first=4))
    report = render_results(sequence_dir, results, poses="poses_online.csv", height=64, video=False, png_every=1)
    assert report.poses_path == results / "poses_online.csv"
    assert report.frames == range(4, 7) and report.n_estimated == 3
    with pytest.raises(RenderError, match=r"pose file nope\.csv not found .*poses\.csv, poses_online\.csv"):
        render_results(sequence_dir, results, poses="nope.csv")


def test_results_folder_without_poses(sequence_dir, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(RenderError, match=r"no poses\.csv, so this is not a results folder of `mvpose estimate`"):
        render_results(sequence_dir, tmp_path / "empty")
    with pytest.raises(RenderError, match="does not exist"):
        render_results(sequence_dir, tmp_path / "missing")


def test_poses_outside_the_sequence(sequence_dir, tmp_path, model):
    results = write_results(tmp_path / "r", poses_table(model, n=4, first=N_FRAMES - 2), sequence_dir)
    with pytest.raises(RenderError, match=rf"frames {N_FRAMES}\.\.{N_FRAMES + 1} lie outside the sequence .* has 8"):
        render_results(sequence_dir, results, out_dir=tmp_path / "o")


def test_frames_option_outside_the_sequence(sequence_dir, results_dir, tmp_path):
    with pytest.raises(RenderError, match="outside the sequence"):
        render_results(sequence_dir, results_dir, out_dir=tmp_path, frames=(5, 20))


def test_results_of_a_sequence_with_other_cameras(sequence_dir, tmp_path, model):
    cams = make_cameras()
    moved = [c if k != 1 else type(c)(c.name, c.size, c.K, c.dist, c.R, c.t + 0.3) for k, c in enumerate(cams)]
    other = write_sequence(tmp_path / "other", moved, n_frames=2)
    results = write_results(tmp_path / "r", poses_table(model), other)
    with pytest.raises(RenderError, match=r"was estimated on .*other \(run.json\), whose cameras .* differ"):
        render_results(sequence_dir, results, out_dir=tmp_path / "o")


def test_run_json_naming_a_missing_sequence_warns(sequence_dir, tmp_path, model):
    results = write_results(tmp_path / "r", poses_table(model), tmp_path / "gone")
    with pytest.warns(RenderWarning, match="which is gone"):
        render_results(sequence_dir, results, out_dir=tmp_path / "o", height=32, video=False, png_every=5)
    (results / "run.json").write_text("{not json")
    with pytest.raises(RenderError, match=r"not a run\.json"):
        render_results(sequence_dir, results, out_dir=tmp_path / "o")


def test_poses_that_project_into_no_camera(sequence_dir, tmp_path, model):
    table = poses_table(model)
    up = np.array([0.0, 0.0, 200.0])
    far = dataclasses.replace(table, root=table.root + up, keypoints=table.keypoints + up)
    results = write_results(tmp_path / "r", far, None)
    with pytest.raises(RenderError, match="projects into any camera image"):
        render_results(sequence_dir, results, out_dir=tmp_path / "o")


def test_keypoints_from_another_body_warn(sequence_dir, tmp_path, model):
    table = poses_table(model)
    shifted = dataclasses.replace(table, keypoints=table.keypoints + np.array([0.0, 0.0, 0.05]))
    results = write_results(tmp_path / "r", shifted, sequence_dir)
    with pytest.warns(RenderWarning, match="differ by up to 5.0 cm"):
        render_results(sequence_dir, results, out_dir=tmp_path / "o", height=32, video=False, png_every=5)


def test_a_results_folder_with_a_body_is_drawn_with_it(sequence_dir, tmp_path, model):
    """Poses of an adapted (or given) body: the folder's body.toml is the default --body, so the skeletons and
    silhouettes agree; without it the generic body's keypoints differ and the render says so."""
    import warnings

    from mvpose.estimate.body_adaptation import BodyScales, scaled_body, write_body_toml

    narrow = scaled_body(model, BodyScales(shoulder_width=0.6, arm_length=0.8))
    results = write_results(tmp_path / "r", poses_table(narrow), sequence_dir)
    write_body_toml(results / "body.toml", narrow)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RenderWarning)
        render_results(sequence_dir, results, out_dir=tmp_path / "o", height=32, video=False, png_every=5)
    (results / "body.toml").unlink()
    with pytest.warns(RenderWarning, match="pass the body model of these poses"):
        render_results(sequence_dir, results, out_dir=tmp_path / "o2", height=32, video=False, png_every=5)


def test_bad_sequence_folder(results_dir, tmp_path):
    with pytest.raises(SequenceError, match="does not exist"):
        render_results(tmp_path / "noseq", results_dir, out_dir=tmp_path)


def test_nothing_to_write_and_bad_png_every(sequence_dir, results_dir, tmp_path):
    with pytest.raises(RenderError, match="nothing to write"):
        render_results(sequence_dir, results_dir, video=False, trajectory_plot=False)
    with pytest.raises(RenderError, match="png_every"):
        render_results(sequence_dir, results_dir, png_every=0)


def test_run_json_is_only_read(sequence_dir, results_dir):
    run = json.loads((results_dir / "run.json").read_text())
    assert Path(run["sequence"]) == sequence_dir.resolve()


def test_interrupted_render_leaves_no_video(sequence_dir, results_dir, tmp_path):
    def stop(done, total):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        render_results(sequence_dir, results_dir, out_dir=tmp_path, height=32, progress=stop)
    assert not (tmp_path / "overlay.mp4").exists()
    assert not list(tmp_path.glob(".*partial*"))
