"""`mvpose eval --keypoints2d`'s comparison: the projection against OpenCV, distances and PCK on a case with a
known answer, left/right agreement (a swapped detection reads as disagreement), and the files written."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest

from mvpose.errors import MvposeError
from mvpose.evaluate.keypoint_reprojection import (
    check_keypoint_reprojection,
    compare_arms,
    project_arms,
    subject_height_px,
    summarise,
    up_vector,
)
from mvpose.keypoints2d.skeletons import ARM_JOINTS, BODY_25, JOINTS
from mvpose.sequence.pose_table import PoseTable, write_pose_table
from tests.keypoints2d.rig import FPS, keypoints_b, make_cameras, write_detections, write_sequence

ARMS_J = [JOINTS.index(j) for j in ARM_JOINTS]


def exact_detections(cameras, kp, conf=0.9):
    """(C, F, J, 3) the arm joints of ``kp`` projected exactly, the other joints missing."""
    det = np.full((len(cameras), len(kp), len(JOINTS), 3), np.nan)
    det[..., 2] = 0.0
    for c, cam in enumerate(cameras):
        det[c][:, ARMS_J, :2] = project_arms(cam, kp)
        det[c][:, ARMS_J, 2] = conf
    return det


def test_projection_is_opencvs_with_distortion():
    kp = keypoints_b()
    for cam in make_cameras():
        ours = project_arms(cam, kp)
        arms = kp[:, [2, 3, 4, 5, 6, 7]].reshape(-1, 3)
        theirs, _ = cv2.projectPoints(arms, cam.rvec, cam.t, cam.K, cam.dist)
        np.testing.assert_allclose(ours.reshape(-1, 2), theirs.reshape(-1, 2), atol=1e-9)


def test_subject_height_is_the_projected_vertical_segment():
    cam = make_cameras()[0]
    centre = keypoints_b()[:, 0]
    h = subject_height_px(cam, centre, 1.75, up_vector("+Z"))
    half = np.array([0.0, 0.0, 0.875])
    top, bottom = centre + half, centre - half
    np.testing.assert_allclose(h, np.linalg.norm(cam.project(top) - cam.project(bottom), axis=1))
    depth = cam.depth(centre)
    np.testing.assert_allclose(h, cam.fy * 1.75 / depth, rtol=0.1)  # about f H / z
    assert up_vector("-y").tolist() == [0.0, -1.0, 0.0]
    with pytest.raises(MvposeError, match="up axis"):
        up_vector("up")


def test_distances_and_pck_on_a_known_case():
    cameras, kp = make_cameras(), keypoints_b()
    det = exact_detections(cameras, kp)
    r0 = compare_arms(cameras, np.arange(len(kp)), kp, det)
    assert np.nanmax(r0.distance_px) < 1e-9 and (r0.pck(0.05) == 1.0).all() and (r0.lr_agrees == 1.0).all()
    h = r0.height_px[1, 2]
    lw, re, ls = ARMS_J[2], ARMS_J[4], ARMS_J[0]
    det[1, 2, lw, 0] += 0.07 * h  # between 5 % and 10 %
    det[1, 2, re, 1] += 0.20 * h  # beyond 10 %
    det[1, 2, ls, :2] += 1000.0  # far off, but below the confidence threshold
    det[1, 2, ls, 2] = 0.3
    r = compare_arms(cameras, np.arange(len(kp)), kp, det, min_confidence=0.5)
    assert r.scored[1, 2].sum() == 5 and np.isnan(r.distance_px[1, 2, 0])
    np.testing.assert_allclose(r.mean_px[1, 2], 0.27 * h / 5)
    np.testing.assert_allclose(r.mean_fraction[1, 2], 0.27 / 5)
    assert r.pck(0.05)[1, 2] == pytest.approx(3 / 5) and r.pck(0.10)[1, 2] == pytest.approx(4 / 5)
    s = summarise(r, 1)
    assert s.joints == 6 * len(kp) - 1 and s.pck[0.05] == pytest.approx(1 - 2 / s.joints)
    assert s.joint_mean_px["l_wrist"] == pytest.approx(0.07 * h / len(kp))
    # All but two of the camera's joints are exact, so the median fraction of the height is 0.
    assert s.median_fraction == pytest.approx(0.0, abs=1e-9)
    frac = (r.distance_px[1] / r.height_px[1][:, None])[r.scored[1]]
    assert s.median_fraction == pytest.approx(float(np.median(frac)))
    assert summarise(r, None).camera == "all" and summarise(r, None).joints == 4 * 6 * len(kp) - 1


def test_a_swapped_detection_reads_as_disagreement_and_the_vote_weighs_confidence():
    cameras, kp = make_cameras(), keypoints_b()
    det = exact_detections(cameras, kp)
    left, right = ARMS_J[:3], ARMS_J[3:]
    for c in (0, 1):  # cameras 0 and 1 see the person's left labelled right
        det[c][:, left + right] = det[c][:, right + left]
    det[2:, :, ARMS_J, 2] = 0.6  # the straight cameras are less confident
    r = compare_arms(cameras, np.arange(len(kp)), kp, det)
    assert (r.lr_agrees[:2] == 0.0).all() and (r.lr_agrees[2:] == 1.0).all()
    np.testing.assert_allclose(r.lr_weight[:2], 0.9)
    np.testing.assert_allclose(r.frame_vote, (2 * 0.6 - 2 * 0.9) / (2 * 0.6 + 2 * 0.9))
    det[2:, :, ARMS_J, 2] = 0.95
    r = compare_arms(cameras, np.arange(len(kp)), kp, det)
    assert (r.frame_vote > 0).all()
    # A swapped estimate against straight detections reads the same way.
    swapped = kp.copy()
    swapped[:, [2, 3, 4, 5, 6, 7]] = kp[:, [5, 6, 7, 2, 3, 4]]
    r = compare_arms(cameras, np.arange(len(kp)), swapped, exact_detections(cameras, kp))
    assert (r.lr_agrees == 0.0).all() and (r.frame_vote == -1.0).all()


def test_pairs_need_both_sides_detected():
    cameras, kp = make_cameras(), keypoints_b()
    det = exact_detections(cameras, kp)
    det[0, :, ARMS_J[3:], 2] = 0.1  # camera 0 misses the whole right arm
    r = compare_arms(cameras, np.arange(len(kp)), kp, det)
    assert np.isnan(r.lr_agrees[0]).all() and (r.lr_weight[0] == 0).all()
    assert (r.lr_agrees[1:] == 1.0).all()


def write_estimate(folder, kp):
    n = len(kp)
    folder.mkdir(parents=True)
    table = PoseTable(frame=np.arange(n), time=np.arange(n) / FPS, person=np.zeros(n, np.int64),
                      pose=np.full((n, 13), np.nan), root=kp[:, 0], keypoints=kp, log_likelihood=np.zeros(n),
                      rank=np.zeros(n, np.int64), source=np.array(["detection"] * n))  # fmt: skip
    write_pose_table(folder / "poses.csv", table)
    return folder


def test_check_against_folders_writes_csv_json_png(tmp_path):
    cameras, kp = make_cameras(), keypoints_b()
    seq = write_sequence(tmp_path / "seq", cameras, kp)
    write_detections(tmp_path / "det", cameras[:3], kp, BODY_25)  # cam_04 has no detections
    right = write_estimate(tmp_path / "right", kp)
    swapped = kp.copy()
    swapped[:, [2, 3, 4, 5, 6, 7]] = kp[:, [5, 6, 7, 2, 3, 4]]
    wrong = write_estimate(tmp_path / "wrong", swapped)
    out = tmp_path / "report"
    good = check_keypoint_reprojection(seq, tmp_path / "det", right, label="right", out_dir=out)
    assert good.cameras_without_detections == ("cam_04",)
    assert [s.camera for s in good.summaries] == ["cam_01", "cam_02", "cam_03", "all"]
    assert good.summaries[-1].mean_px < 1e-3 and good.vote_agreement == 1.0 and good.vote_frames == len(kp)
    assert any("cameras without detections: cam_04" in line for line in good.text_lines())
    bad = check_keypoint_reprojection(seq, tmp_path / "det", wrong, label="wrong", out_dir=out)
    assert bad.vote_agreement == 0.0 and bad.summaries[-1].lr_agreement == 0.0
    assert {p.name for p in bad.files} == {"keypoints2d_wrong.csv", "keypoints2d_wrong.json", "keypoints2d_wrong.png"}
    with (out / "keypoints2d_wrong.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 * len(kp) and rows[0]["camera"] == "cam_01" and rows[0]["lr_agrees"] == "0.0"
    assert rows[-1]["camera"] == "cam_04" and rows[-1]["mean_px"] == ""
    summary = json.loads((out / "keypoints2d_wrong.json").read_text())
    assert summary["frame_vote"]["agreement"] == 0.0 and summary["cameras"][-1]["camera"] == "all"
    assert (out / "keypoints2d_wrong.png").stat().st_size > 10_000
