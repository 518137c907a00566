"""poses.trc: Pose2Sim/OpenSim layout, axes, round trip, a third-party reader, errors."""

from __future__ import annotations

import numpy as np
import pytest

from mvpose.export.errors import ExportFormatError
from mvpose.export.trc import HEADER_KEYS, TRC_MARKERS, read_trc, trc_marker_positions, write_trc
from mvpose.sequence.pose_table import PoseTable
from tests.export.conftest import FRAME_RATE, make_table


def test_header_is_the_trc_layout(tmp_path, table):
    path = write_trc(tmp_path / "poses.trc", table, FRAME_RATE)
    lines = path.read_text().split("\n")
    assert lines[0] == "PathFileType\t4\t(X/Y/Z)\tposes.trc"
    assert lines[1].split("\t") == list(HEADER_KEYS)
    assert HEADER_KEYS == tuple(
        "DataRate CameraRate NumFrames NumMarkers Units OrigDataRate OrigDataStartFrame OrigNumFrames".split()
    )
    assert lines[2].split("\t") == ["60", "60", "12", "9", "m", "60", "6", "12"]
    names = lines[3].split("\t")
    assert names[:2] == ["Frame#", "Time"] and len(names) == 2 + 3 * 9
    assert names[2::3] == list(TRC_MARKERS) and not any(names[3::3] + names[4::3])
    sub = lines[4].split("\t")
    assert sub[:2] == ["", ""] and sub[2:5] == ["X1", "Y1", "Z1"] and sub[-3:] == ["X9", "Y9", "Z9"]
    missing_row = lines[5 + 3].split("\t")  # frame index 3 has no estimate
    # NaN cells, not empty ones: OpenSim refuses a row of empty cells ("Unexpected number of columns").
    assert missing_row[0] == "9" and missing_row[2:] == ["NaN"] * 27
    # Every data row has all 2 + 3 x 9 cells, none empty (OpenSim counts the columns of each row).
    assert all(len(row.split("\t")) == 29 and "" not in row.split("\t") for row in lines[5:-1])
    assert len(lines) == 5 + 12 + 1 and lines[-1] == ""


def test_axes_units_and_marker_definitions(tmp_path, table):
    """TRC X, Y, Z = world y, z, x; Neck = shoulder midpoint; Head = head centre; Torso = torso centre."""
    trc = read_trc(write_trc(tmp_path / "poses.trc", table, FRAME_RATE))
    kp = table.keypoints[0]
    neck = trc.marker("Neck")[0]
    mid = 0.5 * (kp[2] + kp[5])
    np.testing.assert_array_equal(neck, [mid[1], mid[2], mid[0]])
    np.testing.assert_array_equal(trc.marker("Head")[0], kp[1][[1, 2, 0]])
    np.testing.assert_array_equal(trc.marker("Torso")[0], table.root[0][[1, 2, 0]])
    np.testing.assert_array_equal(trc.marker("LWrist")[0], kp[4][[1, 2, 0]])
    np.testing.assert_array_equal(trc.marker("RElbow")[0], kp[6][[1, 2, 0]])
    assert trc.units == "m"


def test_round_trip_exact(tmp_path, table):
    trc = read_trc(write_trc(tmp_path / "poses.trc", table, FRAME_RATE))
    np.testing.assert_array_equal(trc.frame_numbers, table.frame + 1)
    np.testing.assert_array_equal(trc.time, table.time)
    np.testing.assert_array_equal(trc.world_positions(), trc_marker_positions(table.keypoints))  # NaN == NaN here
    assert trc.marker_names == TRC_MARKERS
    assert (trc.data_rate, trc.camera_rate, trc.orig_data_start_frame, trc.orig_num_frames) == (60.0, 60.0, 6, 12)


def test_gaps_in_the_table_become_nan_rows(tmp_path, body):
    t = make_table(body, np.random.default_rng(1), n=6, missing=())
    keep = np.array([0, 1, 4, 5])  # frames 7 and 8 are absent from the table
    sub = PoseTable(t.frame[keep], t.time[keep], t.person[keep], t.pose[keep], t.root[keep], t.keypoints[keep])
    trc = read_trc(write_trc(tmp_path / "p.trc", sub, FRAME_RATE))
    np.testing.assert_array_equal(trc.frame_numbers, np.arange(6, 12))
    np.testing.assert_allclose(trc.time, np.arange(5, 11) / FRAME_RATE, rtol=0, atol=1e-15)
    assert np.isnan(trc.positions[2:4]).all() and np.isfinite(trc.positions[[0, 1, 4, 5]]).all()


def test_third_party_reader(tmp_path, table):
    trc_module = pytest.importorskip("trc", reason="trc-data-reader (PyPI) not installed")
    if not hasattr(trc_module, "TRCData"):
        pytest.skip("the installed 'trc' module is not trc-data-reader")
    path = write_trc(tmp_path / "poses.trc", table, FRAME_RATE)
    data = trc_module.TRCData()
    data.load(str(path))
    assert data["Markers"] == list(TRC_MARKERS)
    assert data["NumFrames"] == 12 and data["DataRate"] == 60.0 and data["Units"] == "m"
    assert data["Frame#"] == list(range(6, 18))
    ours = read_trc(path)
    for m, name in enumerate(TRC_MARKERS):
        np.testing.assert_array_equal(np.array(data[name], dtype=float), ours.positions[:, m])


def test_person_selection(tmp_path, body):
    a = make_table(body, np.random.default_rng(2), n=4, missing=())
    b = make_table(body, np.random.default_rng(3), n=4, missing=())
    both = PoseTable(
        np.concatenate([a.frame, b.frame]),
        np.concatenate([a.time, b.time]),
        np.array([0] * 4 + [1] * 4),
        np.concatenate([a.pose, b.pose]),
        np.concatenate([a.root, b.root]),
        np.concatenate([a.keypoints, b.keypoints]),
    )
    with pytest.raises(ValueError, match=r"persons \[0, 1\].*person="):
        write_trc(tmp_path / "p.trc", both, FRAME_RATE)
    trc = read_trc(write_trc(tmp_path / "p.trc", both, FRAME_RATE, person=1))
    np.testing.assert_array_equal(trc.world_positions(), trc_marker_positions(b.keypoints))
    with pytest.raises(ValueError, match="frame_rate"):
        write_trc(tmp_path / "p.trc", a, 0.0)


@pytest.mark.parametrize(
    ("line", "edit", "message"),
    [
        (0, lambda s: "Path\t4", "starts with 'PathFileType'"),
        (2, lambda s: s.replace("\t9\t", "\t8\t"), "NumMarkers = 8"),
        (2, lambda s: s.replace("\t12\t", "\t13\t", 1), "NumFrames = 13"),
        (1, lambda s: s.replace("\tUnits", ""), "lines 2-3"),
        (5, lambda s: s.replace("\t", "\tx", 3), "line 6: not a number"),
    ],
)
def test_reader_errors(tmp_path, table, line, edit, message):
    path = write_trc(tmp_path / "poses.trc", table, FRAME_RATE)
    lines = path.read_text().split("\n")
    lines[line] = edit(lines[line])
    path.write_text("\n".join(lines))
    with pytest.raises(ExportFormatError, match=r"poses\.trc") as info:
        read_trc(path)
    assert message in str(info.value)
    with pytest.raises(ExportFormatError, match="does not exist"):
        read_trc(tmp_path / "none.trc")
