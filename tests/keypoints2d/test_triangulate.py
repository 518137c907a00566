"""The triangulation baseline: exact synthetic projections give the joints back, one bad view is dropped,
the keypoints B follow their definitions, and the results folder is scored by `mvpose eval`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mvpose.evaluate.eval_report import evaluate
from mvpose.keypoints2d.openpose_json import pick_subject, read_keypoints2d, write_openpose_camera
from mvpose.keypoints2d.skeletons import BLAZEPOSE, BODY_25, COCO_17, JOINTS, KeypointError
from mvpose.keypoints2d.synthetic import joints_from_keypoints, project_joints_to_detections
from mvpose.keypoints2d.triangulate import (
    TriangulationSettings,
    run_triangulate_keypoints,
    triangulate_detections,
)
from mvpose.sequence.pose_table import read_pose_table
from tests.keypoints2d.rig import keypoints_b, make_cameras, write_detections, write_sequence

J = {name: i for i, name in enumerate(JOINTS)}


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    root = tmp_path_factory.mktemp("kp-rig")
    cameras, kp = make_cameras(), keypoints_b()
    seq = write_sequence(root / "seq", cameras, kp)
    write_detections(root / "det", cameras, kp, COCO_17)
    return root, seq, cameras, kp


def test_exact_projections_triangulate_to_the_joints(rig):
    root, _, cameras, kp = rig
    result = triangulate_detections(cameras, read_keypoints2d(root / "det"), np.arange(len(kp)))
    truth = joints_from_keypoints(kp)
    made = np.isfinite(truth).all(axis=2)
    np.testing.assert_allclose(result.points[made], truth[made], atol=1e-5)  # the writer rounds to 1e-4 px
    assert np.isnan(result.points[~made]).all()  # nose and eyes were never detected
    assert result.used[made].all() and (result.reprojection_px[made] < 1e-3).all()
    np.testing.assert_allclose(result.keypoints, kp, atol=1e-5)  # torso and head centres by their definitions
    assert result.complete.all() and result.head_from_ears.all()


def test_one_corrupted_view_is_dropped(rig, tmp_path):
    _, _, cameras, kp = rig
    dets = project_joints_to_detections(cameras, joints_from_keypoints(kp), BLAZEPOSE, noise_px=0.5)
    bad = 2
    dets[bad][:, 0, :, 1] += 60.0  # cam_03 shifted down by 60 px in every frame
    swap = [BLAZEPOSE.index("l_wrist"), BLAZEPOSE.index("r_wrist")]
    dets[0][3, 0, swap] = dets[0][3, 0, swap[::-1]]  # and cam_01 swaps the wrists in frame 3
    for cam, det in zip(cameras, dets, strict=True):
        write_openpose_camera(tmp_path, cam.name, {i: det[i] for i in range(len(kp))})
    result = triangulate_detections(cameras, read_keypoints2d(tmp_path), np.arange(len(kp)))
    arms = [J[n] for n in ("l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist")]
    assert not result.used[:, arms, bad].any()
    assert result.used[:, arms][:, :, [0, 1, 3]].sum() == len(kp) * 6 * 3 - 2  # cam_01's swapped wrists
    assert not result.used[3, [J["l_wrist"], J["r_wrist"]], 0].any()
    err = np.linalg.norm(result.keypoints - kp, axis=2)
    assert err.mean() < 0.01 and err.max() < 0.03  # 0.5 px noise is about 0.5 cm at 4 m
    # Without the robust step (a huge threshold), the bad view pulls every joint off.
    plain = triangulate_detections(
        cameras, read_keypoints2d(tmp_path), np.arange(len(kp)), TriangulationSettings(threshold_px=1e9)
    )
    assert np.linalg.norm(plain.keypoints - kp, axis=2).mean() > 0.02


def test_low_confidence_and_two_views_rejected_when_inconsistent(rig, tmp_path):
    _, _, cameras, kp = rig
    dets = project_joints_to_detections(cameras, joints_from_keypoints(kp), BODY_25, confidence=0.9)
    lw = BODY_25.index("l_wrist")
    for c in (2, 3):
        dets[c][:, 0, lw, 2] = 0.2  # below min_confidence: only cam_01 and cam_02 see the left wrist
    dets[1][0, 0, lw, 1] += 80.0  # and they disagree in frame 0
    for cam, det in zip(cameras, dets, strict=True):
        write_openpose_camera(tmp_path, cam.name.replace("_", ""), {i: det[i] for i in range(len(kp))})
    result = triangulate_detections(cameras, read_keypoints2d(tmp_path), np.arange(len(kp)))
    assert result.detected[:, J["l_wrist"]].sum(axis=1).tolist() == [2] * len(kp)
    assert np.isnan(result.points[0, J["l_wrist"]]).all() and not result.complete[0]
    assert np.isfinite(result.points[1:, J["l_wrist"]]).all() and result.complete[1:].all()
    three = TriangulationSettings(min_views=3)
    strict = triangulate_detections(cameras, read_keypoints2d(tmp_path), np.arange(len(kp)), three)
    assert np.isnan(strict.points[:, J["l_wrist"]]).all()


def test_settings_are_checked():
    with pytest.raises(KeypointError, match="min_views must be a whole number >= 2"):
        TriangulationSettings(min_views=1)
    with pytest.raises(KeypointError, match="threshold_px must be a positive"):
        TriangulationSettings(threshold_px=0.0)
    with pytest.raises(KeypointError, match="pick must be one of"):
        TriangulationSettings(pick="nearest")


def test_results_folder_is_scored_by_eval(rig, tmp_path):
    root, seq, _, kp = rig
    out = tmp_path / "tri"
    run = run_triangulate_keypoints(seq, root / "det", out)
    names = {p.name for p in run.files}
    assert {"poses.csv", "poses.trc", "poses.json", "poses.c3d", "keypoints3d.csv", "run.json"} <= names
    table = read_pose_table(out / "poses.csv")
    np.testing.assert_allclose(table.keypoints, kp, atol=1e-5)
    assert np.isnan(table.pose).all() and (table.source == "detection").all()
    info = json.loads((out / "run.json").read_text())
    assert info["frames"]["complete"] == len(kp) and info["skeleton"] == "COCO_17"
    assert any("complete (all 8 keypoints" in line for line in run.summary_lines())
    report = evaluate([(out, seq)], None)
    assert report.cases[0].summary.n_scored == len(kp)
    assert report.cases[0].summary.mean_cm < 0.01


def test_a_larger_bystander_in_two_cameras_is_replaced_by_the_subject(rig, tmp_path):
    _, _, cameras, kp = rig
    dets = project_joints_to_detections(cameras, joints_from_keypoints(kp), COCO_17)
    for c in (0, 3):  # in cam_01 and cam_04 a bystander, drawn larger than the subject, comes first
        subject = dets[c][:, 0]
        centre = np.nanmean(subject[..., :2], axis=1, keepdims=True)
        bystander = subject.copy()
        bystander[..., :2] = centre + 1.6 * (subject[..., :2] - centre) + np.array([35.0, 10.0])
        dets[c] = np.stack([bystander, subject], axis=1)
    for cam, det in zip(cameras, dets, strict=True):
        write_openpose_camera(tmp_path, cam.name, {i: det[i] for i in range(len(kp))})
    detections = read_keypoints2d(tmp_path)
    assert detections.camera("cam_01").n_people.tolist() == [2] * len(kp)
    assert (pick_subject(detections.camera("cam_01"), COCO_17).person == 0).all()  # the first pass's pick
    result = triangulate_detections(cameras, detections, np.arange(len(kp)))
    made = np.isfinite(joints_from_keypoints(kp)).all(axis=2)
    assert result.used[made].all()  # the second pass picked the subject in every camera
    np.testing.assert_allclose(result.keypoints, kp, atol=1e-5)
