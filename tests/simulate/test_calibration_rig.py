"""``[cameras] calibration = "FILE"``: the simulator films through the cameras of a calibration file."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from mvpose.cameras.calibration_toml import read_calibration, write_calibration
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import ConfigError
from mvpose.sequence.pose_table import read_pose_table
from mvpose.sequence.sequence_folder import open_sequence
from mvpose.simulate.camera_rig import check_subject_in_view, look_at_rotation
from mvpose.simulate.sim_config import load_simulation_config, simulation_config_from_dict

ROOT = Path(__file__).resolve().parents[2]
START = (-1.0, 0.5)
HEADING_DEG = 30.0
SHARED_CALIBRATION = ROOT.parent / "shared" / "data" / "pose2sim-balancing" / "calibration.toml"


def small_rig() -> list[PinholeCamera]:
    """Three cameras of different sizes (one portrait), each with its own K and lens distortion."""
    target = np.array([START[0], START[1], 1.0])
    specs = [
        ("left", (200, 150), [2.2, -2.4, 2.1], [-0.12, 0.03, 4e-4, -3e-4, 0.002]),
        ("portrait", (120, 168), [1.9, 2.3, 1.8], [0.04, -0.01, 0.0, 0.0, 0.0]),
        ("far", (176, 132), [-4.6, 1.8, 2.6], [-0.05, 0.0, -2e-4, 1e-4, 0.0]),
    ]
    cams = []
    for i, (name, (w, h), centre, dist) in enumerate(specs):
        f = (1.05 + 0.1 * i) * max(w, h)
        K = np.array([[f, 0.0, 0.5 * w + 1.7 - i], [0.0, f * 1.002, 0.5 * h - 2.1 + i], [0.0, 0.0, 1.0]])
        R = look_at_rotation(centre, target)
        cams.append(PinholeCamera(name, (w, h), K, np.array(dist), R, -R @ np.asarray(centre, float)))
    return cams


def preset(calibration: str = "rig/calibration.toml", **sequence) -> dict:
    return {
        "seed": 3,
        "frame_rate": 20.0,
        "cameras": {"calibration": calibration},
        "effects": {"props": False, "distractor_people": 0, "train": False, "lighting_steps": 0},
        "sequences": [
            {
                "name": "through_file",
                "actor": 1,
                "duration_s": 0.25,
                "activities": ["raise_both"],
                "start_xy": list(START),
                "heading_deg": HEADING_DEG,
                **sequence,
            }
        ],
    }


@pytest.fixture(scope="module")
def rig_folder(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("calib-rig")
    (folder / "rig").mkdir()
    write_calibration(folder / "rig" / "calibration.toml", small_rig())
    return folder


def test_the_sequence_has_exactly_the_cameras_of_the_file(rig_folder, tmp_path):
    from mvpose.simulate.simulator import simulate

    config = simulation_config_from_dict(preset(), str(rig_folder / "preset.toml"))  # relative to the preset
    assert config.cameras.count == 3
    (summary,) = simulate(config, tmp_path)
    want = small_rig()
    got = read_calibration(summary.path / "calibration.toml")
    assert [c.name for c in got] == [c.name for c in want]
    for a, b in zip(got, want, strict=True):
        assert a.size == b.size
        for key in ("K", "dist", "R", "t"):
            np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=1e-12, atol=1e-12, err_msg=key)
    truth = read_pose_table(summary.path / "groundtruth.csv")
    assert len(truth) == 5
    # The subject starts where the preset puts it, facing the preset's heading.
    np.testing.assert_allclose(truth.root[0, :2], START, atol=0.1)
    assert np.degrees(truth.pose[0, 2]) == pytest.approx(HEADING_DEG, abs=5.0)
    with open_sequence(summary.path) as seq:
        assert [tuple(c.size) for c in seq.cameras] == [tuple(c.size) for c in want]
        for cam in want:
            assert seq.background_plates[cam.name].shape == (cam.height, cam.width, 3)
        images = dict(seq.iter_frames(0, 1))[0]
    for cam, image in zip(want, images, strict=True):
        assert image.shape == (cam.height, cam.width, 3)
        # Every ground-truth keypoint of every frame projects inside every image.
        pts = truth.keypoints.reshape(-1, 3)
        assert (cam.depth(pts) > 0.5).all()
        assert cam.in_image(cam.project(pts)).all(), cam.name
    info = tomllib.loads((summary.path / "sequence.toml").read_text())["simulation"]["settings"]
    assert Path(info["cameras"]["calibration"]) == (rig_folder / "rig" / "calibration.toml").resolve()
    assert info["sequences"][0]["start_xy"] == list(START) and info["sequences"][0]["heading_deg"] == HEADING_DEG


def test_a_subject_out_of_view_is_refused(rig_folder, tmp_path):
    from mvpose.simulate.simulator import simulate

    config = simulation_config_from_dict(preset(start_xy=[6.0, -6.0]), str(rig_folder / "preset.toml"))
    with pytest.raises(ConfigError, match=r"do not all see the subject at its start \(6, -6\) m: left sees"):
        simulate(config, tmp_path)
    assert not list(tmp_path.iterdir())
    # A wall between a camera and the subject: a camera outside the hall.
    outside = small_rig()[:1]
    R = look_at_rotation([0.0, -14.0, 2.0], [0.0, 0.0, 1.0])
    far = PinholeCamera("outside", (160, 120), outside[0].K, np.zeros(5), R, -R @ np.array([0.0, -14.0, 2.0]))
    depth = np.full((120, 160), 5.0, np.float32)  # a wall 5 m in front of it, the subject 14 m away
    with pytest.raises(ConfigError, match="the scene hides the person from outside"):
        check_subject_in_view([far], (0.0, 0.0), [depth])
    check_subject_in_view([far], (0.0, 0.0), [np.full((120, 160), np.inf, np.float32)])


def test_preset_errors(rig_folder):
    source = str(rig_folder / "preset.toml")
    table = preset()
    table["cameras"] = {"calibration": "rig/calibration.toml", "count": 3, "width": 640}
    with pytest.raises(ConfigError, match=r"leave out cameras\.count, cameras\.width"):
        simulation_config_from_dict(table, source)
    with pytest.raises(ConfigError, match=r"cameras\.calibration = 'rig/none\.toml': .* does not exist"):
        simulation_config_from_dict(preset("rig/none.toml"), source)
    (rig_folder / "broken.toml").write_text("[cam]\nname = 'cam'\n")
    with pytest.raises(ConfigError, match=r"cameras\.calibration = 'broken\.toml'"):
        simulation_config_from_dict(preset("broken.toml"), source)
    with pytest.raises(ConfigError, match=r"heading_deg = 'north'"):
        simulation_config_from_dict(preset(heading_deg="north"), source)
    with pytest.raises(ConfigError, match=r"heading_deg: 400\.0 deg is outside"):
        simulation_config_from_dict(preset(heading_deg=400.0), source)
    random = simulation_config_from_dict(preset(heading_deg="random"), source)
    assert random.sequences[0].heading_deg == "random"
    bad = preset(blackout_cameras=[3])
    with pytest.raises(ConfigError, match=r"blackout_cameras \[3\] do not exist"):
        simulation_config_from_dict(bad, source)


def test_the_pose2sim_rig_preset():
    config = load_simulation_config(ROOT / "configs" / "sim" / "pose2sim_rig.toml")
    cameras = read_calibration(config.cameras.calibration)
    assert [c.name for c in cameras] == ["cam_01", "cam_02", "cam_03", "cam_04"] and config.cameras.count == 4
    assert config.frame_rate == 60.0
    (spec,) = config.sequences
    assert spec.duration_s == 2.0 and spec.start_xy == (-1.0, 0.0) and spec.heading_deg == 0.0 and spec.plates
    check_subject_in_view(cameras, spec.start_xy)
    # Facing +x: cam_01 and cam_02 stand in front of the subject (x > -1), cam_03 and cam_04 behind it.
    assert [bool(c.centre[0] > spec.start_xy[0]) for c in cameras] == [True, True, False, False]
    if SHARED_CALIBRATION.is_file():  # the shipped copy is the trial's calibration, unchanged
        assert cameras == read_calibration(SHARED_CALIBRATION)
