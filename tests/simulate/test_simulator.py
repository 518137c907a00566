import dataclasses
import filecmp
import tomllib

import cv2
import numpy as np
import pytest

from mvpose.cameras.calibration_toml import read_calibration
from mvpose.errors import ConfigError
from mvpose.render.rasterize import render_silhouette
from mvpose.sequence.pose_table import read_pose_table
from mvpose.sequence.sequence_folder import open_sequence
from mvpose.simulate.actors import OUTFITS, make_actor
from mvpose.simulate.sim_config import simulation_config_from_dict
from mvpose.simulate.simulator import simulate
from mvpose.simulate.subject_render import SubjectModel
from tests.simulate.conftest import TINY


def test_writes_the_sequence_folder_layout(tiny_sequence):
    root = tiny_sequence.path
    assert tiny_sequence.n_frames == 8
    for name in ("calibration.toml", "groundtruth.csv", "sequence.toml", "preview.png"):
        assert (root / name).is_file(), name
    cams = read_calibration(root / "calibration.toml")
    assert [c.name for c in cams] == ["cam_1", "cam_2", "cam_3"]
    for cam in cams:
        assert (root / "background" / f"{cam.name}.png").is_file()
        assert len(list((root / "images" / cam.name).glob("*.png"))) == 8
    info = tomllib.loads((root / "sequence.toml").read_text())
    assert info["frame_rate"] == 20.0
    assert info["simulation"]["seed"] == 5
    assert info["simulation"]["motion_sources"][0].startswith("procedural")
    with open_sequence(root) as seq:  # the estimator's reader accepts it
        assert seq.n_frames == 8 and seq.frame_rate == 20.0
        assert seq.background_plates["cam_1"].shape == (240, 320, 3)


def test_ground_truth_is_the_rendered_actor_and_reprojects_inside_its_silhouette(tiny_sequence, tiny_config):
    root = tiny_sequence.path
    gt = read_pose_table(root / "groundtruth.csv")
    assert len(gt) == 8 and set(gt.person.tolist()) == {0}
    cams = read_calibration(root / "calibration.toml")
    actor = make_actor(1, tiny_config.seed, tiny_config.actor_deviation_cm)
    subject = SubjectModel.build(actor, OUTFITS[2])
    info = tomllib.loads((root / "sequence.toml").read_text())["simulation"]
    assert info["actor_deviation_cm"][0] == pytest.approx(actor.deviation_cm, abs=1e-3)
    inside = []
    for i in range(len(gt)):
        # Keypoints in the file are the actor's forward kinematics (not the generic model's).
        legs = np.zeros((2, 4, 3))
        legs[:, :, 2] = -5.0  # legs out of the way: only the upper body is checked
        T, kp = subject.part_transforms(gt.pose[i], gt.root[i], legs)
        np.testing.assert_allclose(kp, gt.keypoints[i], atol=1e-9)
        for cam in cams:
            r = render_silhouette(subject.mesh, T, cam)
            px = np.round(cam.project(gt.keypoints[i])).astype(int)
            inside.append(r.mask[px[:, 1], px[:, 0]] > 0)
    assert np.all(inside)


def test_keypoints_land_on_the_person_in_the_written_images(tiny_sequence):
    root = tiny_sequence.path
    gt = read_pose_table(root / "groundtruth.csv")
    cams = read_calibration(root / "calibration.toml")
    changed = []
    for cam in cams:
        plate = cv2.imread(str(root / "background" / f"{cam.name}.png")).astype(int)
        for i in range(len(gt)):
            img = cv2.imread(str(root / "images" / cam.name / f"{i:06d}.png")).astype(int)
            px = np.round(cam.project(gt.keypoints[i])).astype(int)
            diff = np.abs(img[px[:, 1], px[:, 0]] - plate[px[:, 1], px[:, 0]]).sum(axis=1)
            changed.append(diff > 30)
    # Nearly every keypoint shows the person, not the empty scene (rarely, a pillar hides one).
    assert np.mean(changed) > 0.9


def test_same_seed_gives_identical_files(tiny_config, tiny_sequence, tmp_path):
    (again,) = simulate(tiny_config, tmp_path, images=True)
    a, b = tiny_sequence.path, again.path
    assert (a / "groundtruth.csv").read_bytes() == (b / "groundtruth.csv").read_bytes()
    for cam in ("cam_1", "cam_3"):
        files = sorted(p.name for p in (a / "images" / cam).iterdir())
        _match, mismatch, errors = filecmp.cmpfiles(a / "images" / cam, b / "images" / cam, files, shallow=False)
        assert not mismatch and not errors
    other = dataclasses.replace(tiny_config, seed=6)
    (changed,) = simulate(other, tmp_path / "other", images=True)
    assert (changed.path / "groundtruth.csv").read_bytes() != (a / "groundtruth.csv").read_bytes()


def test_finished_sequences_are_skipped_and_partial_ones_redone(tiny_config, tmp_path):
    cfg = dataclasses.replace(tiny_config, sequences=(dataclasses.replace(tiny_config.sequences[0], duration_s=0.1),))
    (first,) = simulate(cfg, tmp_path, images=True)
    assert not first.skipped
    (second,) = simulate(cfg, tmp_path, images=True)
    assert second.skipped
    (tmp_path / "tiny.partial").mkdir()  # left by an interrupted run
    (third,) = simulate(cfg, tmp_path, images=True, overwrite=True)
    assert not third.skipped and not (tmp_path / "tiny.partial").exists()


def test_videos_are_written_and_read_back(tiny_config, tmp_path):
    cfg = dataclasses.replace(tiny_config, sequences=(dataclasses.replace(tiny_config.sequences[0], duration_s=0.25),))
    (summary,) = simulate(cfg, tmp_path)
    with open_sequence(summary.path) as seq:
        frames = list(seq.iter_frames())
    assert len(frames) == summary.n_frames == 5
    assert frames[0][1][0].shape == (240, 320, 3)


def test_blackout_gives_black_frames_in_the_interval_only(tiny_config, tmp_path):
    spec = dataclasses.replace(tiny_config.sequences[0], duration_s=0.25, blackout_cameras=(1,), blackout_s=(0.1, 0.2))
    (summary,) = simulate(dataclasses.replace(tiny_config, sequences=(spec,)), tmp_path, images=True)
    with open_sequence(summary.path) as seq:
        frames = list(seq.iter_frames())
    black = [[int(img.max()) == 0 for img in images] for _, images in frames]
    # 20 fps: frames 2 and 3 (t = 0.10, 0.15 s) of camera 1 only.
    assert black == [[False, f in (2, 3), False] for f in range(5)]


def test_multi_person_scene_has_ground_truth_per_person(two_person_config, tmp_path):
    (summary,) = simulate(two_person_config, tmp_path, images=True)
    gt = read_pose_table(summary.path / "groundtruth.csv")
    assert summary.n_persons == 2
    assert sorted(set(gt.person.tolist())) == [0, 1]
    d = np.linalg.norm(gt.root[gt.person == 0] - gt.root[gt.person == 1], axis=1)
    assert d.min() > 0.5  # two different people in different places


def test_actor_bodies_differ_from_the_generic_model_like_the_papers_actors():
    devs = [make_actor(i, 0).deviation_cm for i in range(6)]
    assert all(2.5 - 1e-6 <= d <= 4.0 + 1e-6 for d in devs)
    assert len({round(d, 3) for d in devs}) == 6


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"effects": {"trains": True}}, r"unknown key\(s\) trains"),
        ({"cameras": {"count": 3, "width": 320, "height": 240, "distance_m": [1.0, 1.2]}}, "impossible camera layout"),
        ({"sequences": [{"name": "x", "activities": ["moonwalk"]}]}, "unknown activities moonwalk"),
        ({"sequences": [{"name": "x"}, {"name": "x"}]}, "repeated: x"),
        ({"sequences": []}, r"at least one \[\[sequences\]\]"),
        ({"frame_rate": 0}, r"frame_rate: 0\.0 Hz is outside"),
        ({"sequences": [{"name": "x", "blackout_cameras": [3]}]}, r"blackout_cameras \[3\] do not exist"),
    ],
)
def test_bad_presets_name_the_key(tmp_path, change, message):
    with pytest.raises(ConfigError, match=message):
        cfg = simulation_config_from_dict(TINY | change, "bad.toml")
        simulate(cfg, tmp_path, images=True)


SHARED_BVH = (
    __import__("pathlib").Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap-bandai-namco" / "bvh"
)


@pytest.mark.slow
@pytest.mark.shared_data
@pytest.mark.skipif(not SHARED_BVH.is_dir(), reason=f"shared BVH takes not found at {SHARED_BVH}")
def test_motion_capture_drives_the_subject_from_the_benchmark_split(tiny_config, tmp_path):
    from mvpose.motion.takes import split_takes

    benchmark, training = split_takes(SHARED_BVH)
    cfg = dataclasses.replace(tiny_config, sequences=(dataclasses.replace(tiny_config.sequences[0], duration_s=0.3),))
    (summary,) = simulate(cfg, tmp_path, images=True, motion_bvh=SHARED_BVH)
    sources = summary.motion_sources[0].split("+")
    names = {p.name for p in benchmark}
    assert sources and all(s in names for s in sources)
    assert not names & {p.name for p in training}
    gt = read_pose_table(summary.path / "groundtruth.csv")
    assert len(gt) == 6 and np.isfinite(gt.keypoints).all()
    # Mocap motion is continuous at 20 Hz: no keypoint jumps more than 25 cm between frames.
    assert np.abs(np.diff(gt.keypoints, axis=0)).max() < 0.25


def test_malformed_bvh_is_a_clear_error_from_the_command_line(tmp_path):
    from click.testing import CliRunner
    from mvpose_cli.main import cli

    bvh_dir = tmp_path / "bvh"
    bvh_dir.mkdir()
    (bvh_dir / "dataset-1_wave_normal_001.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    cfg = tmp_path / "c.toml"
    cfg.write_text('[[sequences]]\nname = "a"\nduration_s = 0.1\n')
    result = CliRunner().invoke(
        cli, ["simulate", "--config", str(cfg), "--out", str(tmp_path / "o"), "--motion-bvh", str(bvh_dir)]
    )
    assert result.exit_code == 1
    assert "dataset-1_wave_normal_001.bvh" in result.output
    assert "Traceback" not in result.output


def test_a_sequence_written_alone_is_the_one_the_whole_preset_writes(tiny_config, tmp_path):
    # Its seed (and so its motion) follows its place in the preset, not its place among the ones asked for.
    first = dataclasses.replace(tiny_config.sequences[0], duration_s=0.1)
    second = dataclasses.replace(first, name="second", actor=2)
    cfg = dataclasses.replace(tiny_config, sequences=(first, second))
    whole = simulate(cfg, tmp_path / "whole", images=True)
    (alone,) = simulate(cfg, tmp_path / "alone", images=True, only=["second"])
    assert [s.name for s in whole] == ["tiny", "second"] and alone.name == "second"
    assert not (tmp_path / "alone" / "tiny").exists()
    for name in ("groundtruth.csv", "sequence.toml"):
        assert (alone.path / name).read_bytes() == (whole[1].path / name).read_bytes()
    with pytest.raises(ConfigError, match="no sequence named third"):
        simulate(cfg, tmp_path / "x", only=["third"])
    assert not (tmp_path / "x").exists()
