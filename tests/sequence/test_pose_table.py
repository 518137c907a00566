from __future__ import annotations

import csv

import numpy as np
import pytest

from mvpose.errors import SequenceError
from mvpose.sequence.pose_table import (
    ANGLE_COLUMNS,
    GROUNDTRUTH_COLUMNS,
    KEYPOINT_NAMES,
    POSES_COLUMNS,
    PoseTable,
    degrees_text_to_radians,
    radians_to_degrees_text,
    read_pose_table,
    write_pose_table,
)

# The header of docs/contracts.md "Pose tables", spelt out independently of the module's constants.
DESIGN_HEADER = (
    "frame,time,person,phi_t,theta_t,psi_t,phi_h,psi_h,phi_s_l,theta_s_l,psi_s_l,theta_e_l,"
    "phi_s_r,theta_s_r,psi_s_r,theta_e_r,root_x,root_y,root_z,"
    "torso_center_x,torso_center_y,torso_center_z,head_center_x,head_center_y,head_center_z,"
    "l_shoulder_x,l_shoulder_y,l_shoulder_z,l_elbow_x,l_elbow_y,l_elbow_z,"
    "l_wrist_x,l_wrist_y,l_wrist_z,r_shoulder_x,r_shoulder_y,r_shoulder_z,"
    "r_elbow_x,r_elbow_y,r_elbow_z,r_wrist_x,r_wrist_y,r_wrist_z"
)


def random_table(n: int, seed: int, estimates: bool, missing_rows=(2,)) -> PoseTable:
    rng = np.random.default_rng(seed)
    frame = np.arange(n) // 2
    time = frame / 60.0
    person = np.arange(n) % 2
    pose = rng.uniform(-np.pi, np.pi, (n, 13))
    root = rng.normal(0.0, 2.0, (n, 3))
    keypoints = rng.normal(0.0, 1.0, (n, 8, 3)) * 10.0 ** rng.integers(-8, 3, (n, 8, 3))
    extras = {}
    if estimates:
        extras = dict(
            log_likelihood=-rng.exponential(100.0, n),
            rank=rng.integers(0, 5, n),
            source=np.where(rng.random(n) < 0.5, "detection", "prediction"),
        )
    for i in missing_rows:  # a frame with no estimate: everything but frame/time empty
        person[i] = -1
        pose[i] = root[i] = keypoints[i] = np.nan
        if estimates:
            extras["log_likelihood"][i] = np.nan
            extras["rank"][i] = -1
            extras["source"][i] = ""
    return PoseTable(frame, time, person, pose, root, keypoints, **extras)


def assert_tables_equal(a: PoseTable, b: PoseTable) -> None:
    for name in ("frame", "time", "person", "root", "keypoints"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.pose, b.pose)  # exact despite the degrees in the file
    assert a.has_estimates == b.has_estimates
    if a.has_estimates:
        np.testing.assert_array_equal(a.log_likelihood, b.log_likelihood)
        np.testing.assert_array_equal(a.rank, b.rank)
        assert a.source.tolist() == b.source.tolist()


@pytest.mark.parametrize("estimates", [False, True])
def test_round_trip(tmp_path, estimates):
    table = random_table(9, seed=5, estimates=estimates)
    first, second = tmp_path / "a.csv", tmp_path / "b.csv"
    write_pose_table(first, table)
    back = read_pose_table(first)
    assert_tables_equal(table, back)
    write_pose_table(second, back)
    assert second.read_bytes() == first.read_bytes()  # file -> table -> file is exact
    assert_tables_equal(back, read_pose_table(second))


def test_written_file_matches_design_layout(tmp_path):
    table = random_table(5, seed=1, estimates=True)
    path = tmp_path / "poses.csv"
    write_pose_table(path, table)
    lines = path.read_text().splitlines()
    assert lines[0] == DESIGN_HEADER + ",log_likelihood,rank,source"
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 5
    row = rows[3]
    assert int(row["frame"]) == table.frame[3] and int(row["person"]) == table.person[3]
    degrees = np.array([float(row[c]) for c in ANGLE_COLUMNS])  # degrees in the file
    np.testing.assert_allclose(degrees, np.degrees(table.pose[3]), rtol=1e-15, atol=1e-13)
    assert float(row["l_elbow_y"]) == table.keypoints[3, 3, 1]
    assert float(row["root_z"]) == table.root[3, 2]
    assert row["source"] == table.source[3]
    missing = rows[2]
    assert missing["frame"] != "" and missing["time"] != ""
    assert all(missing[c] == "" for c in POSES_COLUMNS[2:])


def test_angle_text_is_shortest_exact_decimal():
    # Hand-picked angles: the shortest decimal that reads back exactly.
    for text in ("30", "12.5", "-45.25", "0.001", "179.99", "1e-20"):
        assert radians_to_degrees_text(degrees_text_to_radians(text)) == text
    # np.radians rounds twice, so it can be 1 ulp off the correctly rounded 30 degrees.
    assert abs(float(radians_to_degrees_text(np.radians(30.0))) - 30.0) < 1e-13
    assert radians_to_degrees_text(np.pi / 2) == "90"
    assert radians_to_degrees_text(-np.pi) == "-180"
    assert radians_to_degrees_text(0.0) == "0"
    assert degrees_text_to_radians("90") == np.pi / 2
    rng = np.random.default_rng(11)
    for x in np.concatenate([rng.uniform(-7, 7, 2000), 10.0 ** rng.uniform(-300, 2, 200)]):
        text = radians_to_degrees_text(x)
        assert degrees_text_to_radians(text) == x
        assert len(text.lstrip("-").replace(".", "").lstrip("0").split("e")[0]) <= 17
        assert abs(float(text) - np.degrees(x)) <= 1e-15 * abs(np.degrees(x))


def test_groundtruth_header_and_constants(tmp_path):
    assert ",".join(GROUNDTRUTH_COLUMNS) == DESIGN_HEADER
    assert len(ANGLE_COLUMNS) == 13 and len(KEYPOINT_NAMES) == 8
    path = tmp_path / "groundtruth.csv"
    write_pose_table(path, random_table(3, seed=2, estimates=False, missing_rows=()))
    assert path.read_text().splitlines()[0] == DESIGN_HEADER


def test_empty_table_round_trip(tmp_path):
    empty = PoseTable(
        np.zeros(0, int),
        np.zeros(0),
        np.zeros(0, int),
        np.zeros((0, 13)),
        np.zeros((0, 3)),
        np.zeros((0, 8, 3)),
    )
    write_pose_table(tmp_path / "e.csv", empty)
    back = read_pose_table(tmp_path / "e.csv")
    assert len(back) == 0 and back.pose.shape == (0, 13) and not back.has_estimates


def test_columns_in_any_order_are_read(tmp_path):
    table = random_table(4, seed=3, estimates=False, missing_rows=())
    path = tmp_path / "a.csv"
    write_pose_table(path, table)
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    order = np.random.default_rng(0).permutation(len(rows[0]))
    with (tmp_path / "b.csv").open("w", newline="") as f:
        csv.writer(f).writerows([[r[j] for j in order] for r in rows])
    assert_tables_equal(table, read_pose_table(tmp_path / "b.csv"))


def _rewrite_header(path, old, new):
    text = path.read_text()
    lines = text.split("\n")
    lines[0] = lines[0].replace(old, new)
    path.write_text("\n".join(lines))


@pytest.mark.parametrize(
    ("old", "new", "pattern"),
    [
        ("root_y,", "", r"missing column\(s\) root_y"),
        ("root_y", "root_yy", r"missing column\(s\) root_y; unknown column\(s\) root_yy"),
        ("theta_t", "psi_t", r"missing column\(s\) theta_t; .*duplicated column\(s\) psi_t"),
        ("r_wrist_z", "r_wrist_z,log_likelihood", r"missing column\(s\) rank, source"),
    ],
)
def test_header_errors_name_columns(tmp_path, old, new, pattern):
    path = tmp_path / "groundtruth.csv"
    write_pose_table(path, random_table(0, seed=0, estimates=False, missing_rows=()))
    _rewrite_header(path, old, new)
    with pytest.raises(SequenceError, match=pattern) as info:
        read_pose_table(path)
    assert str(path) in str(info.value)


def test_cell_errors_name_line_and_column(tmp_path):
    path = tmp_path / "poses.csv"
    write_pose_table(path, random_table(3, seed=4, estimates=True, missing_rows=()))
    lines = path.read_text().splitlines()
    cells = lines[2].split(",")
    cells[POSES_COLUMNS.index("root_x")] = "abc"
    (tmp_path / "bad.csv").write_text("\n".join([lines[0], lines[1], ",".join(cells)]) + "\n")
    with pytest.raises(SequenceError, match=r"bad\.csv, line 3, column 'root_x': 'abc' is not a valid number"):
        read_pose_table(tmp_path / "bad.csv")
    cells = lines[1].split(",")
    cells[-1] = "guess"
    (tmp_path / "src.csv").write_text("\n".join([lines[0], ",".join(cells)]) + "\n")
    with pytest.raises(SequenceError, match=r"line 2, column 'source': 'guess'"):
        read_pose_table(tmp_path / "src.csv")
    (tmp_path / "short.csv").write_text(lines[0] + "\n1,2,3\n")
    with pytest.raises(SequenceError, match="line 2: 3 cells"):
        read_pose_table(tmp_path / "short.csv")
    (tmp_path / "noframe.csv").write_text(lines[0] + "\n" + "," * (len(POSES_COLUMNS) - 1) + "\n")
    with pytest.raises(SequenceError, match="'frame' is empty"):
        read_pose_table(tmp_path / "noframe.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(SequenceError, match="empty"):
        read_pose_table(tmp_path / "empty.csv")
    with pytest.raises(SequenceError, match="does not exist"):
        read_pose_table(tmp_path / "none.csv")


def test_pose_table_validation():
    good = random_table(3, seed=0, estimates=True, missing_rows=())
    with pytest.raises(SequenceError, match=r"pose must have shape \(3, 13\)"):
        PoseTable(good.frame, good.time, good.person, good.pose[:, :12], good.root, good.keypoints)
    with pytest.raises(SequenceError, match="together"):
        PoseTable(
            good.frame,
            good.time,
            good.person,
            good.pose,
            good.root,
            good.keypoints,
            log_likelihood=good.time,
        )
    with pytest.raises(SequenceError, match="person must be an integer"):
        PoseTable(good.frame, good.time, good.time, good.pose, good.root, good.keypoints)
    with pytest.raises(SequenceError, match="source values"):
        PoseTable(
            good.frame, good.time, good.person, good.pose, good.root, good.keypoints,
            log_likelihood=good.time, rank=good.person, source=["a", "b", "c"],
        )  # fmt: skip
