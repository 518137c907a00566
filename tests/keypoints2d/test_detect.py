"""``mvpose detect-keypoints`` (mvpose.keypoints2d.detect): the landmark layout, the run with a stand-in detector,
the message without the extra, and MediaPipe Pose itself where the extra is installed."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import ClassVar

import numpy as np
import pytest
from click.testing import CliRunner
from mvpose_cli.main import cli

from mvpose.keypoints2d.detect import (
    INSTALL_HINT,
    RECORD_FILE,
    DetectorUnavailable,
    DetectSettings,
    detect_keypoints,
    landmarks_to_blazepose,
    mediapipe_detector_factory,
)
from mvpose.keypoints2d.openpose_json import read_keypoints2d
from mvpose.keypoints2d.skeletons import KeypointError
from mvpose.sequence import SequenceWarning
from tests.keypoints2d.rig import keypoints_b, make_cameras, write_sequence

HAS_MEDIAPIPE = importlib.util.find_spec("mediapipe") is not None
TRIAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "pose2sim-balancing"
SHIPPED = TRIAL / "keypoints2d-blazepose"


def test_landmarks_become_blazepose_pixels_with_visibility_as_confidence():
    rng = np.random.default_rng(0)
    norm = np.column_stack([rng.random(33), rng.random(33), rng.random(33)])
    norm[5, 2] = 0.0  # no visibility: missing
    norm[6, 0] = np.nan
    kp = landmarks_to_blazepose(norm, 1080, 1920)
    assert kp.shape == (33, 3)
    np.testing.assert_allclose(kp[0], [norm[0, 0] * 1080, norm[0, 1] * 1920, norm[0, 2]])
    assert np.isnan(kp[5, :2]).all() and kp[5, 2] == 0.0 and kp[6, 2] == 0.0
    # MediaPipe's landmark objects (x, y, visibility; more fields are ignored), directly or as a landmark list.
    objs = [SimpleNamespace(x=a, y=b, z=0.3, visibility=c) for a, b, c in norm]
    np.testing.assert_array_equal(landmarks_to_blazepose(objs, 1080, 1920), kp)
    np.testing.assert_array_equal(landmarks_to_blazepose(SimpleNamespace(landmark=objs), 1080, 1920), kp)
    with pytest.raises(KeypointError, match="33 landmarks"):
        landmarks_to_blazepose(norm[:17], 1080, 1920)
    with pytest.raises(KeypointError, match="shape"):
        landmarks_to_blazepose(norm[:, :2], 1080, 1920)


class _StandIn:
    """Returns a fixed person except in every third frame; records the images it saw."""

    seen: ClassVar[list] = []

    def __init__(self):
        self.calls = 0

    def detect(self, rgb):
        _StandIn.seen.append(rgb.shape)
        self.calls += 1
        if self.calls % 3 == 0:
            return None
        kp = np.zeros((33, 3))
        kp[:, 0], kp[:, 1], kp[:, 2] = np.arange(33), 2 * np.arange(33), 0.9
        kp[0] = (np.nan, np.nan, 0.0)
        return kp

    def close(self):
        pass


def test_detect_writes_a_folder_the_reader_reads(tmp_path):
    seq = write_sequence(tmp_path / "seq", make_cameras(), keypoints_b(6))
    steps = []
    out = tmp_path / "det"
    run = detect_keypoints(
        seq, out, frames=(1, 5), detector=(_StandIn, "stand-in"), progress=lambda *a: steps.append(a)
    )
    assert [c.camera for c in run.cameras] == ["cam01", "cam02", "cam03", "cam04"]
    assert all(c.frames == 4 and c.found == 3 for c in run.cameras)
    assert steps[:4] == [("cam01", 1, 4), ("cam01", 2, 4), ("cam01", 3, 4), ("cam01", 4, 4)]
    det = read_keypoints2d(out)
    assert det.skeleton.name == "BLAZEPOSE" and det.frames.tolist() == [1, 2, 3, 4]
    cam = det.camera("cam02")
    assert cam.n_people.tolist() == [1, 1, 0, 1]
    np.testing.assert_allclose(cam.people[0, 0, 11], [11.0, 22.0, 0.9])
    assert np.isnan(cam.people[0, 0, 0, 0]) and cam.people[0, 0, 0, 2] == 0.0
    record = json.loads((out / RECORD_FILE).read_text())
    assert record["detector"] == "stand-in" and record["frames"] == [1, 5]
    assert record["cameras"]["cam01"]["calibration_name"] == "cam_01" and record["settings"]["tracking"] is True
    assert (240, 320, 3) in _StandIn.seen or (320, 240, 3) in _StandIn.seen
    with pytest.raises(KeypointError, match="--overwrite"):
        detect_keypoints(seq, out, detector=(_StandIn, "stand-in"))
    again = detect_keypoints(seq, out, overwrite=True, detector=(_StandIn, "stand-in"))
    assert again.cameras[0].frames == 6 and read_keypoints2d(out).frames.tolist() == list(range(6))
    with pytest.raises(KeypointError, match="min_detection_confidence"):
        DetectSettings(min_detection_confidence=1.5)


def test_without_the_extra_the_command_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "mediapipe", None)  # import mediapipe fails, installed or not
    with pytest.raises(DetectorUnavailable, match=r"pip install -e '\.\[keypoints\]'"):
        mediapipe_detector_factory(DetectSettings())
    seq = write_sequence(tmp_path / "seq", make_cameras(), keypoints_b(2))
    result = CliRunner().invoke(cli, ["detect-keypoints", "--seq", str(seq), "--out", str(tmp_path / "d")])
    assert result.exit_code == 1 and INSTALL_HINT in result.output and "Traceback" not in result.output
    assert not (tmp_path / "d").exists()


@pytest.mark.skipif(not HAS_MEDIAPIPE, reason=f"the 2D pose detector is not installed ({INSTALL_HINT})")
def test_mediapipe_runs_on_a_simulated_sequence(tmp_path):
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    cfg = {
        "seed": 2,
        "cameras": {"count": 2, "width": 320, "height": 240},
        "effects": {"distractor_people": 0, "train": False, "lighting_steps": 0},
        "sequences": [{"name": "mp", "duration_s": 0.15, "activities": ["wave_right"]}],
    }
    (summary,) = simulate(simulation_config_from_dict(cfg, "mp.toml"), tmp_path, images=True)
    result = CliRunner().invoke(cli, ["detect-keypoints", "--seq", str(summary.path), "--out", str(tmp_path / "d")])
    assert result.exit_code == 0, result.output
    assert "mediapipe" in result.output
    det = read_keypoints2d(tmp_path / "d", "BLAZEPOSE")
    assert det.camera_names == ("cam_1", "cam_2") and det.frames.tolist() == [0, 1, 2]


@pytest.mark.shared_data
@pytest.mark.skipif(not HAS_MEDIAPIPE, reason=f"the 2D pose detector is not installed ({INSTALL_HINT})")
@pytest.mark.skipif(not (SHIPPED / "cam01_json").is_dir(), reason=f"the real trial is not at {TRIAL}")
def test_mediapipe_reproduces_the_real_trials_shipped_detections(tmp_path):
    """The shipped detections are MediaPipe Pose's (full model, tracking): the extra gives the same landmarks."""
    with pytest.warns(SequenceWarning, match="decodes as"):
        run = detect_keypoints(TRIAL, tmp_path / "d", frames=(0, 4))
    assert all(c.found == 4 for c in run.cameras)
    mine, ref = read_keypoints2d(tmp_path / "d"), read_keypoints2d(SHIPPED)
    medians = []
    for cam in mine.camera_names:
        a, b = mine.camera(cam).people[:, 0], ref.camera(cam).people[:4, 0]
        medians.append(np.median(np.linalg.norm(a[..., :2] - b[..., :2], axis=-1)))
    # Three cameras give the shipped landmarks to their rounding; cam02's differ by a few pixels (of 1920).
    assert sorted(medians)[2] < 0.05 and max(medians) < 5.0, medians
