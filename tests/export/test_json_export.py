"""poses.json: layout, exact round trip, missing values, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mvpose.export.errors import ExportFormatError
from mvpose.export.json_export import read_poses_json, write_poses_json
from mvpose.sequence.pose_table import ANGLE_COLUMNS, KEYPOINT_NAMES
from tests.export.conftest import FRAME_RATE, make_table


def assert_tables_equal(a, b):
    for name in ("frame", "time", "person", "pose", "root", "keypoints", "log_likelihood", "rank", "source"):
        x, y = getattr(a, name), getattr(b, name)
        if x is None:
            assert y is None
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)  # NaN matches NaN, floats bit for bit


def test_layout_is_plain_json_in_degrees(tmp_path, table):
    path = write_poses_json(tmp_path / "poses.json", table, frame_rate=FRAME_RATE)
    doc = json.loads(path.read_text())
    assert doc["format"] == "mvpose-poses" and doc["units"] == {"angles": "deg", "lengths": "m"}
    assert doc["frame_rate"] == 60.0 and len(doc["records"]) == len(table)
    rec = doc["records"][0]
    assert list(rec["pose_deg"]) == list(ANGLE_COLUMNS) and list(rec["keypoints"]) == list(KEYPOINT_NAMES)
    np.testing.assert_allclose([rec["pose_deg"][a] for a in ANGLE_COLUMNS], np.degrees(table.pose[0]), rtol=1e-15)
    assert rec["root"] == table.root[0].tolist()
    assert rec["keypoints"]["l_elbow"] == table.keypoints[0, 3].tolist()
    assert rec["source"] == "detection" and rec["rank"] == 0
    gap = doc["records"][3]
    assert gap["pose_deg"] is None and gap["keypoints"] is None and gap["person"] is None
    assert gap["log_likelihood"] is None and gap["rank"] is None and gap["source"] is None


def test_round_trip_is_exact(tmp_path, table):
    back, rate = read_poses_json(write_poses_json(tmp_path / "poses.json", table, frame_rate=FRAME_RATE))
    assert rate == FRAME_RATE
    assert_tables_equal(table, back)


def test_round_trip_of_many_angles_and_groundtruth_tables(tmp_path, body):
    rng = np.random.default_rng(17)
    t = make_table(body, rng, n=200, missing=(0, 199), estimates=False)
    pose = t.pose.copy()
    pose[1:-1] = rng.uniform(-4.0, 4.0, pose[1:-1].shape)  # awkward radians: degrees are not short decimals
    t = type(t)(t.frame, t.time, t.person, pose, t.root, t.keypoints)
    back, rate = read_poses_json(write_poses_json(tmp_path / "gt.json", t))
    assert rate is None and not back.has_estimates
    assert_tables_equal(t, back)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(format="other"), "not an mvpose poses file"),
        (lambda d: d.update(version=99), "version 99"),
        (lambda d: d["records"][0]["pose_deg"].pop("phi_t"), "records[0].pose_deg must map exactly"),
        (lambda d: d["records"][1].update(root=[1.0, 2.0]), "records[1].root must be a list of 3"),
        (lambda d: d["records"][2].update(frame="x"), "records[2] must be an object with an integer 'frame'"),
        (lambda d: d["records"][0].update(source="guess"), "source values ['guess']"),
    ],
)
def test_reader_errors(tmp_path, table, edit, message):
    path = write_poses_json(tmp_path / "poses.json", table)
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(ExportFormatError, match=r"poses\.json") as info:
        read_poses_json(path)
    assert message in str(info.value)


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ExportFormatError, match="does not exist"):
        read_poses_json(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ExportFormatError, match="not valid JSON"):
        read_poses_json(tmp_path / "bad.json")
