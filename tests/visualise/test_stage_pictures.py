"""``render_stages`` (``mvpose render --stages``): per camera and stage, what the cascade saw, on a tiny simulated
sequence whose hypotheses.h5 holds the ground truth (rank 1) and two shifted copies (no estimate run)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from mvpose_cli.main import cli

from mvpose.sequence.pose_table import read_pose_table
from mvpose.sequence.sequence_folder import open_sequence
from mvpose.visualise import RenderError, RenderWarning
from mvpose.visualise.overlay import resize_to_tile
from mvpose.visualise.stage_pictures import (
    DEFAULT_LIBRARY_SCALE,
    HYPOTHESIS_STAGES,
    PANELS,
    RANK_COLOURS,
    StageDrawer,
    render_stages,
    run_preprocess_config,
)

SIM = {
    "seed": 5,
    "frame_rate": 20.0,
    "cameras": {"count": 3, "width": 320, "height": 240},
    "effects": {"distractor_people": 1, "lighting_steps": 0, "train": False},
    "sequences": [{"name": "stages", "actor": 1, "outfit": 2, "duration_s": 0.3, "activities": ["wave_right"]}],
}
#: Frames without a group in the hypotheses.h5 of the fixture.
NOT_ESTIMATED = (5,)


def write_hypotheses(folder: Path, truth, sequence: Path, settings: dict | None = None) -> Path:
    """A results folder whose hypotheses.h5 stores, per frame and stage, the truth then two shifted copies."""
    folder.mkdir(parents=True, exist_ok=True)
    with h5py.File(folder / "hypotheses.h5", "w") as h5:
        h5.attrs["settings"] = json.dumps(settings if settings is not None else {"config": {"preprocess": {}}})
        h5.attrs["first_frame"] = 0
        for i, f in enumerate(truth.frame):
            if int(f) in NOT_ESTIMATED:
                continue
            g = h5.create_group(f"frames/{int(f):06d}")
            for stage, _ in HYPOTHESIS_STAGES:
                sg = g.create_group(f"stage_{stage}")
                sg["pose"] = np.tile(truth.pose[i], (4, 1))
                sg["root"] = truth.root[i] + np.array([[0, 0, 0], [0.25, 0, 0], [0, 0.3, 0], [0.5, 0.5, 0]])
    (folder / "run.json").write_text(json.dumps({"sequence": str(sequence.resolve())}))
    return folder


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    root = tmp_path_factory.mktemp("stages")
    (summary,) = simulate(simulation_config_from_dict(SIM, "stages.toml"), root / "sim")
    truth = read_pose_table(summary.path / "groundtruth.csv")
    results = write_hypotheses(root / "results", truth, summary.path)
    return summary.path, results, truth


def _cell(picture: np.ndarray, drawer: StageDrawer, camera: int, panel: int) -> tuple[np.ndarray, int, int]:
    """The tile of ``camera`` in column ``panel`` of a picture, and its top-left corner (x, y)."""
    w, h = drawer.tile_sizes[camera]
    x = panel * drawer.cell_width + (drawer.cell_width - w) // 2
    y = drawer.header + drawer.label_band + camera * drawer.height
    return picture[y : y + h, x : x + w], x, y


def _upper_body_box(camera, root: np.ndarray, scale: float, pad_px: float = 4.0) -> tuple[float, float, float, float]:
    """Bounding box (tile px) of a 0.5 m cylinder around the subject's root from 0.6 m to 2.0 m high."""
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([0.5 * np.cos(a), 0.5 * np.sin(a)], axis=1)
    pts = np.concatenate([np.c_[root[:2] + ring, np.full(24, z)] for z in (0.6, 2.0)])
    uv = scale * (camera.project(pts) + 0.5) - 0.5
    return uv[:, 0].min() - pad_px, uv[:, 1].min() - pad_px, uv[:, 0].max() + pad_px, uv[:, 1].max() + pad_px


def test_pictures_show_the_masks_where_the_subject_is(staged, tmp_path):
    seq_dir, results, truth = staged
    seen = []
    report = render_stages(seq_dir, results, out_dir=tmp_path, png_every=2, progress=lambda d, n: seen.append((d, n)))
    n = len(truth)
    assert report.frames == range(0, n - len(NOT_ESTIMATED))  # the frames hypotheses.h5 holds
    assert report.processed_from == 0 and report.library is None and report.library_scale == DEFAULT_LIBRARY_SCALE
    assert seen == [(i, len(report.frames)) for i in range(1, len(report.frames) + 1)]
    assert [p.name for p in report.png_files] == ["frame_000000.png", "frame_000002.png", "frame_000004.png"]
    assert sorted(p.name for p in report.png_dir.iterdir()) == [p.name for p in report.png_files]
    assert report.n_subject == 3 and report.n_estimated == 3

    with open_sequence(seq_dir) as seq:
        cameras = seq.cameras
        images = dict(seq.iter_frames(0, 5))
    drawer = StageDrawer(cameras, 240)
    assert report.size == drawer.size
    for png in report.png_files:
        f = int(png.stem.split("_")[1])
        picture = cv2.imread(str(png))
        assert picture.shape == (report.size[1], report.size[0], 3)
        root = truth.root[f]
        torso = truth.keypoints[f, 0]
        for c, camera in enumerate(cameras):
            scale = drawer.scales[c]
            base = resize_to_tile(images[f][c], drawer.tile_sizes[c]).astype(int)
            u, v = np.round(scale * (camera.project(torso[None])[0] + 0.5) - 0.5).astype(int)
            # Foreground: the segmentation's magenta over the torso.
            fg, _, _ = _cell(picture, drawer, c, 0)
            b, g, r = fg[v, u].astype(int)
            assert b > g + 40 and r > g + 40, (png.name, camera.name, fg[v, u])
            # Subject mask: green over the torso, and drawn only around the subject.
            sub, _, _ = _cell(picture, drawer, c, 1)
            dimmed = (base * 0.8 + 0.5).astype(int)
            changed = np.abs(sub.astype(int) - dimmed).max(axis=2) > 25
            window = changed[v - 2 : v + 3, u - 2 : u + 3]
            assert window.mean() > 0.8, (png.name, camera.name)
            assert sub[v, u, 1] > sub[v, u, 0] + 30 and sub[v, u, 1] > sub[v, u, 2] + 30
            x0, y0, x1, y1 = _upper_body_box(camera, root, scale)
            ii, jj = np.nonzero(changed)
            outside = (jj < x0) | (jj > x1) | (ii < y0) | (ii > y1)
            assert outside.mean() < 0.01, (png.name, camera.name, outside.sum())
            # Carved blobs: the subject's upper voxels (yellow) over the torso.
            blob, _, _ = _cell(picture, drawer, c, 2)
            b, g, r = blob[v, u].astype(int)
            assert r > b + 60 and g > b + 60, (png.name, camera.name, blob[v, u])
            # Each stage: the 1st hypothesis' bones (green) near the torso, the 2nd's (magenta) somewhere.
            for p in range(3, len(PANELS)):
                cell, _, _ = _cell(picture, drawer, c, p)
                for k, colour in enumerate(RANK_COLOURS[:2]):
                    near = np.abs(cell.astype(int) - np.array(colour)).max(axis=2) < 40
                    assert near.sum() >= 4, (png.name, camera.name, PANELS[p], k)
                first = np.abs(cell.astype(int) - np.array(RANK_COLOURS[0])).max(axis=2) < 40
                ii, jj = np.nonzero(first)
                assert np.hypot(jj - u, ii - v).min() < 6


def test_frames_outside_the_hypotheses_and_fewer_hypotheses(staged, tmp_path):
    seq_dir, results, _ = staged
    report = render_stages(seq_dir, results, out_dir=tmp_path, frames=(4, 6), n_hypotheses=1, height=120)
    assert [p.name for p in report.png_files] == ["frame_000004.png", "frame_000005.png"]
    assert report.n_estimated == 1 and report.processed_from == 0
    drawer = StageDrawer(open_sequence(seq_dir).cameras, 120)
    assert report.size == drawer.size
    for png in report.png_files:
        picture = cv2.imread(str(png))
        cell, _, _ = _cell(picture, drawer, 0, len(PANELS) - 1)
        second = np.abs(cell.astype(int) - np.array(RANK_COLOURS[1])).max(axis=2) < 30
        assert second.sum() == 0  # only the best is drawn, or none at all
        first = np.abs(cell.astype(int) - np.array(RANK_COLOURS[0])).max(axis=2) < 40
        assert (first.sum() > 0) == (png.name == "frame_000004.png")


def test_command_line(staged, tmp_path):
    seq_dir, results, _ = staged
    out = tmp_path / "render"
    args = ["render", "--seq", str(seq_dir), "--results", str(results), "--out", str(out), "--stages"]
    result = CliRunner().invoke(cli, [*args, "--frames", "1:3", "--height", "96", "--top", "2", "-j", "2"])
    assert result.exit_code == 0, result.output
    assert "drew the stages of frames 1:3 (pre-processed from frame 0; subject masks at 60 px/m (default))" in (
        result.output
    )
    assert "2 pictures in" in result.output and "a subject blob in 2, hypotheses stored for 2" in result.output
    assert sorted(p.name for p in (out / "stages").iterdir()) == ["frame_000001.png", "frame_000002.png"]
    for extra in (["--png"], ["--no-video"], ["--poses", "poses_online.csv"]):
        result = CliRunner().invoke(cli, [*args, *extra])
        assert result.exit_code == 2 and "--stages writes only the stage pictures" in result.output
    result = CliRunner().invoke(cli, ["render", "--seq", str(seq_dir), "--results", str(results), "--top", "2"])
    assert result.exit_code == 2 and "go with --stages" in result.output


def test_clear_errors(staged, tmp_path):
    seq_dir, results, truth = staged
    (tmp_path / "empty").mkdir()
    with pytest.raises(RenderError, match=r"no hypotheses\.h5"):
        render_stages(seq_dir, tmp_path / "empty")
    with pytest.raises(RenderError, match="outside the sequence"):
        render_stages(seq_dir, results, out_dir=tmp_path, frames=(0, 99))
    for bad in (0, 4, True):
        with pytest.raises(RenderError, match="1 to 3"):
            render_stages(seq_dir, results, out_dir=tmp_path, n_hypotheses=bad)
    with pytest.raises(RenderError, match="png_every"):
        render_stages(seq_dir, results, out_dir=tmp_path, png_every=0)
    broken = write_hypotheses(tmp_path / "broken", truth, seq_dir, {"config": {"preprocess": {"voxel_size_m": -1.0}}})
    with pytest.raises(RenderError, match=r"preprocess\.voxel_size_m: -1\.0 m is outside"):
        render_stages(seq_dir, broken, out_dir=tmp_path)
    gone = write_hypotheses(tmp_path / "gone", truth, seq_dir)
    run = json.loads((gone / "run.json").read_text())
    (gone / "run.json").write_text(json.dumps({**run, "library": str(tmp_path / "no-such.h5")}))
    with pytest.warns(RenderWarning, match="which is gone"):
        report = render_stages(seq_dir, gone, out_dir=tmp_path, frames=(0, 1))
    assert report.library_scale == DEFAULT_LIBRARY_SCALE


def test_settings_follow_the_estimate_config():
    """The pictures re-run the pre-processing with every [preprocess] setting the run recorded (the robust
    steps included), as ``mvpose estimate`` ran it."""
    from mvpose.estimate.estimate_config import PreprocessConfig
    from mvpose.library.library_config import ExemplarConfig

    fields = {f.name: f for f in ExemplarConfig.__dataclass_fields__.values()}
    assert fields["scale_px_per_m"].default == DEFAULT_LIBRARY_SCALE
    assert run_preprocess_config(None, "x") == PreprocessConfig()
    table = {
        "preprocess": {"voxel_size_m": 0.05, "upright_views": True, "noise_model": True, "trim_rim": True, "gone": 1},
        "cascade": {},
    }
    got = run_preprocess_config(table, "x")
    assert got == PreprocessConfig(voxel_size_m=0.05, upright_views=True, noise_model=True, trim_rim=True)
    assert got.segmentation().noise_model and got.segmentation().trim_rim
    with pytest.raises(RenderError, match="refine_unseen"):
        run_preprocess_config({"preprocess": {"refine_unseen": 1}}, "x")
