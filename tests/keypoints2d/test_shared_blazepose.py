"""The real trial's BlazePose detections (the shared data beside the checkout): read,
triangulated, and the triangulation checked against them (cam_02's detector swaps left and right for a while)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mvpose.evaluate.keypoint_reprojection import check_keypoint_reprojection
from mvpose.keypoints2d.openpose_json import read_keypoints2d
from mvpose.keypoints2d.triangulate import run_triangulate_keypoints
from mvpose.sequence import SequenceWarning

TRIAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "pose2sim-balancing"
DETECTIONS = TRIAL / "keypoints2d-blazepose"

pytestmark = [
    pytest.mark.shared_data,
    pytest.mark.skipif(
        not (DETECTIONS / "cam01_json").is_dir(),
        reason=f"the real trial's BlazePose detections are not at {DETECTIONS} (../shared/data beside the repo)",
    ),
]


def test_read_the_real_detections():
    kp = read_keypoints2d(DETECTIONS)
    assert kp.skeleton.name == "BLAZEPOSE" and kp.camera_names == ("cam01", "cam02", "cam03", "cam04")
    assert kp.frames.tolist() == list(range(100))
    assert all(c.n_frames_detected == 100 for c in kp.cameras)


def test_triangulate_and_check_the_real_trial(tmp_path):
    with pytest.warns(SequenceWarning, match="decodes as 1080x1920"):
        run = run_triangulate_keypoints(TRIAL, DETECTIONS, tmp_path / "tri")
    r = run.result
    assert r.complete.sum() >= 95
    arms = np.isfinite(r.keypoints[:, 2:]).all(axis=2)
    assert arms.mean() > 0.95
    with pytest.warns(SequenceWarning, match="decodes as 1080x1920"):
        report = check_keypoint_reprojection(TRIAL, DETECTIONS, tmp_path / "tri")
    by_camera = {s.camera: s for s in report.summaries}
    assert by_camera["cam_04"].median_px < 15 and by_camera["cam_01"].lr_agreement > 0.95
    assert by_camera["cam_02"].lr_agreement < 0.8  # the detector's own left/right swap in cam_02
    assert report.vote_agreement > 0.95  # outvoted by the other cameras
