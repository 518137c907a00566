"""The OpenPose JSON reader: every skeleton, missing cameras/frames/joints, malformed files, several people."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mvpose.keypoints2d.openpose_json import (
    map_joints,
    pick_subject,
    read_keypoints2d,
    write_openpose_camera,
)
from mvpose.keypoints2d.skeletons import (
    BLAZEPOSE,
    BODY_25,
    COCO_17,
    HALPE_26,
    JOINTS,
    SKELETONS,
    KeypointError,
    skeleton_by_name,
    skeleton_for_count,
)


def person(n_keypoints: int, x0: float, y0: float, scale: float = 1.0, conf: float = 0.9) -> list[float]:
    """A flat pose_keypoints_2d list: keypoint k at (x0 + k, y0 + scale * 10 k)."""
    out = []
    for k in range(n_keypoints):
        out += [x0 + k, y0 + scale * 10.0 * k, conf]
    return out


def write_file(folder, camera: str, frame: int, people: list[list[float]]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    doc = {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": p} for p in people]}
    (folder / f"{camera}_{frame:012d}_keypoints.json").write_text(json.dumps(doc))


@pytest.mark.parametrize("skeleton", list(SKELETONS.values()), ids=list(SKELETONS))
def test_each_skeleton_is_told_by_its_count_and_mapped(tmp_path, skeleton):
    n = skeleton.n_keypoints
    write_file(tmp_path / "cam01_json", "cam01", 0, [person(n, 100.0, 50.0)])
    write_file(tmp_path / "cam01_json", "cam01", 2, [])
    write_file(tmp_path / "cam02_json", "cam02", 1, [person(n, 300.0, 60.0)])
    kp = read_keypoints2d(tmp_path)
    assert kp.skeleton is skeleton
    assert kp.frames.tolist() == [0, 1, 2]
    assert kp.camera_names == ("cam01", "cam02")
    c1, c2 = kp.cameras
    assert c1.people.shape == (3, 1, n, 3) and c2.people.shape == (3, 1, n, 3)
    assert c1.has_file.tolist() == [True, False, True] and c1.n_people.tolist() == [1, 0, 0]
    assert c2.has_file.tolist() == [False, True, False]
    assert np.isnan(c1.people[1:, :, :, :2]).all() and (c1.people[1:, :, :, 2] == 0).all()
    joints = map_joints(c1.people[0, 0], skeleton)
    for j, name in enumerate(JOINTS):
        k = skeleton.index(name)
        assert joints[j, 0] == 100.0 + k and joints[j, 1] == 50.0 + 10.0 * k and joints[j, 2] == pytest.approx(0.9)


def test_known_landmark_indices():
    assert (BLAZEPOSE.index("l_shoulder"), BLAZEPOSE.index("r_wrist"), BLAZEPOSE.index("l_hip")) == (11, 16, 23)
    assert (BODY_25.index("r_shoulder"), BODY_25.index("l_wrist"), BODY_25.index("l_ear")) == (2, 7, 18)
    assert (COCO_17.index("l_shoulder"), COCO_17.index("r_hip")) == (5, 12)
    assert HALPE_26.joints == COCO_17.joints and HALPE_26.n_keypoints == 26
    assert skeleton_for_count(33) is BLAZEPOSE and skeleton_for_count(18) is None
    assert skeleton_by_name("body_25") is BODY_25
    with pytest.raises(KeypointError, match="unknown skeleton 'MPII'"):
        skeleton_by_name("MPII")


def test_missing_keypoints_and_several_people(tmp_path):
    a = person(17, 10.0, 10.0, scale=1.0)
    b = person(17, 200.0, 10.0, scale=3.0)  # the larger person
    a[3 * 5 + 2] = 0.0  # left shoulder not found: c = 0
    b[3 * 6 : 3 * 6 + 2] = [0, 0]  # OpenPose's 0, 0, 0 for a missing keypoint
    b[3 * 6 + 2] = 0
    write_file(tmp_path / "cam_a_json", "cam_a", 7, [a, b])
    kp = read_keypoints2d(tmp_path)
    cam = kp.camera("cam_a")
    assert cam.people.shape == (1, 2, 17, 3) and cam.n_people.tolist() == [2]
    assert np.isnan(cam.people[0, 0, 5, :2]).all() and cam.people[0, 0, 5, 2] == 0
    assert np.isnan(cam.people[0, 1, 6, :2]).all()
    assert pick_subject(cam, kp.skeleton).person.tolist() == [1]  # default: the largest


def test_skeleton_override_and_mismatch(tmp_path):
    write_file(tmp_path / "c_json", "c", 0, [person(26, 0.0, 0.0)])
    assert read_keypoints2d(tmp_path, "HALPE_26").skeleton is HALPE_26
    with pytest.raises(KeypointError, match=r"c_000000000000_keypoints.json \(frame 0\), person 0: 26 keypoints"):
        read_keypoints2d(tmp_path, "COCO_17")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{not json", r"frame 3\): not valid JSON"),
        ('{"version": 1.3}', r'frame 3\): expected an object with a "people" list'),
        ('{"people": [{"pose_keypoints_2d": [1, 2, 3, 4]}]}', r"frame 3\), person 0: pose_keypoints_2d has 4 values"),
        ('{"people": [{"pose_keypoints_2d": [1, "2", 3]}]}', r"person 0: pose_keypoints_2d\[1\] = '2' is not a number"),
        ('{"people": [{"pose_keypoints_2d": [1, 2, null]}]}', r"pose_keypoints_2d\[2\] = None is not a number"),
        ('{"people": [{"keypoints": []}]}', r'person 0: expected an object with a "pose_keypoints_2d" list'),
    ],
)
def test_malformed_files_name_file_and_frame(tmp_path, text, message):
    write_file(tmp_path / "cam1_json", "cam1", 0, [person(17, 0.0, 0.0)])
    bad = tmp_path / "cam1_json" / "cam1_000000000003_keypoints.json"
    bad.write_text(text)
    with pytest.raises(KeypointError, match=message) as info:
        read_keypoints2d(tmp_path)
    assert str(bad) in str(info.value)


def test_a_wrong_count_in_one_file_names_it(tmp_path):
    write_file(tmp_path / "cam1_json", "cam1", 0, [person(33, 0.0, 0.0)])
    write_file(tmp_path / "cam2_json", "cam2", 5, [person(25, 0.0, 0.0)])
    with pytest.raises(KeypointError, match=r"cam2_000000000005_keypoints.json \(frame 5\), person 0: 25 keypoints"):
        read_keypoints2d(tmp_path)


def test_unparseable_frame_number_and_duplicates(tmp_path):
    write_file(tmp_path / "cam1_json", "cam1", 0, [person(17, 0.0, 0.0)])
    (tmp_path / "cam1_json" / "cam1_last_keypoints.json").write_text('{"people": []}')
    with pytest.raises(KeypointError, match=r"cam1_last_keypoints\.json: cannot read a frame number"):
        read_keypoints2d(tmp_path)
    (tmp_path / "cam1_json" / "cam1_last_keypoints.json").unlink()
    (tmp_path / "cam1_json" / "cam1_0_keypoints.json").write_text('{"people": []}')
    with pytest.raises(KeypointError, match="frame 0 has two files"):
        read_keypoints2d(tmp_path)


def test_empty_or_absent_folders(tmp_path):
    with pytest.raises(KeypointError, match="does not exist"):
        read_keypoints2d(tmp_path / "nothing")
    with pytest.raises(KeypointError, match="no camera folders"):
        read_keypoints2d(tmp_path)
    write_file(tmp_path / "cam1_json", "cam1", 0, [])
    with pytest.raises(KeypointError, match="no file holds a detected person"):
        read_keypoints2d(tmp_path)
    assert read_keypoints2d(tmp_path, "COCO_17").cameras[0].people.shape == (1, 0, 17, 3)


def test_cameras_match_calibration_names_like_videos(tmp_path):
    for name in ("cam01", "cam02", "cam09"):
        write_file(tmp_path / f"{name}_json", name, 0, [person(17, 0.0, 0.0)])
    kp = read_keypoints2d(tmp_path)
    matched, match = kp.match_cameras(["cam_01", "cam_02", "cam_03"])
    assert {k: v.camera for k, v in matched.items()} == {"cam_01": "cam01", "cam_02": "cam02"}
    assert match.missing == ("cam_03",) and match.extra == ("cam09",)
    with pytest.raises(KeypointError, match="no detection folder matches a camera"):
        kp.match_cameras(["left", "right"])


def test_pick_subject_largest_track_and_reference(tmp_path):
    big = person(17, 0.0, 0.0, scale=3.0)
    small_near = person(17, 500.0, 0.0, scale=1.0)
    # frame 0: big on the left; frame 1: big moved far right, a small one where big was; frame 2: both gone.
    write_file(tmp_path / "c_json", "c", 0, [small_near, big])
    write_file(tmp_path / "c_json", "c", 1, [person(17, 900.0, 0.0, scale=3.0), person(17, 2.0, 0.0, scale=1.0)])
    write_file(tmp_path / "c_json", "c", 2, [])
    kp = read_keypoints2d(tmp_path)
    cam = kp.cameras[0]
    assert pick_subject(cam, kp.skeleton).person.tolist() == [1, 0, -1]
    tracked = pick_subject(cam, kp.skeleton, method="track")
    assert tracked.person.tolist() == [1, 1, -1]  # nearest to the previous pick, not the largest
    assert np.isnan(tracked.keypoints[2, :, :2]).all() and (tracked.keypoints[2, :, 2] == 0).all()
    ref = np.full((3, len(JOINTS), 2), np.nan)
    ref[0] = map_joints(np.array(small_near, float).reshape(17, 3), kp.skeleton)[:, :2] + 1.0
    assert pick_subject(cam, kp.skeleton, reference=ref).person.tolist() == [0, 0, -1]
    with pytest.raises(KeypointError, match="unknown person pick method"):
        pick_subject(cam, kp.skeleton, method="nearest")


def test_writer_reads_back(tmp_path):
    det = np.full((2, 17, 3), np.nan)
    det[0] = np.array(person(17, 1.5, 2.25)).reshape(17, 3)
    det[0, 4] = (np.nan, np.nan, 0.0)
    write_openpose_camera(tmp_path, "camX", {4: det[:1], 5: np.zeros((0, 17, 3))})
    kp = read_keypoints2d(tmp_path)
    assert kp.frames.tolist() == [4, 5] and kp.cameras[0].n_people.tolist() == [1, 0]
    got = kp.cameras[0].people[0, 0]
    np.testing.assert_allclose(np.delete(got, 4, axis=0), np.delete(det[0], 4, axis=0))
    assert np.isnan(got[4, :2]).all() and got[4, 2] == 0.0
