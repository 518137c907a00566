"""poses.c3d: a header parsed by hand (independent of the c3d package), round trip, gaps, errors."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from mvpose.export.c3d_export import read_c3d, write_c3d
from mvpose.export.errors import ExportFormatError
from mvpose.export.trc import TRC_MARKERS, trc_marker_positions
from tests.export.conftest import FRAME_RATE


def _parse_float_c3d(data: bytes) -> tuple[dict, np.ndarray]:
    """The C3D header (first 512-byte block, Intel floats) and the point records, by the format's definition."""
    param_block, key = data[0], data[1]
    assert key == 0x50
    n_points, _n_analog, first, last, _max_gap = struct.unpack_from("<5H", data, 2)
    (scale,) = struct.unpack_from("<f", data, 12)
    (data_block,) = struct.unpack_from("<H", data, 16)
    (rate,) = struct.unpack_from("<f", data, 20)
    header = {"param_block": param_block, "n_points": n_points, "first": first, "last": last, "scale": scale}
    header["rate"] = rate
    n_frames = last - first + 1
    start = 512 * (data_block - 1)
    values = np.frombuffer(data, dtype="<f4", count=n_frames * n_points * 4, offset=start)
    return header, values.reshape(n_frames, n_points, 4)


def test_header_and_points_parsed_by_hand(tmp_path, table):
    path = write_c3d(tmp_path / "poses.c3d", table, FRAME_RATE)
    header, points = _parse_float_c3d(path.read_bytes())
    assert header["n_points"] == len(TRC_MARKERS)
    assert header["scale"] < 0  # float storage
    assert header["rate"] == pytest.approx(FRAME_RATE)
    assert header["first"] == int(table.frame[0]) + 1 and header["last"] == int(table.frame[-1]) + 1
    expected = trc_marker_positions(table.keypoints) * 1000.0  # world mm, Z up
    ok = np.isfinite(table.keypoints).all(axis=(1, 2))
    np.testing.assert_allclose(points[ok, :, :3], expected[ok], rtol=1e-6, atol=1e-3)
    # C3D's invalid-point mark: a negative residual word on the frames without an estimate.
    assert (points[~ok, :, 3] < 0).all() and (points[ok, :, 3] >= 0).all()


def test_round_trip_through_the_reader(tmp_path, table):
    c3d = read_c3d(write_c3d(tmp_path / "poses.c3d", table, FRAME_RATE))
    assert c3d.marker_names == TRC_MARKERS
    assert c3d.frame_rate == pytest.approx(FRAME_RATE)
    assert c3d.first_frame == int(table.frame[0]) + 1
    expected = trc_marker_positions(table.keypoints)
    np.testing.assert_allclose(c3d.positions, expected, atol=1e-6, equal_nan=True)
    np.testing.assert_allclose(c3d.marker("Torso"), table.root, atol=1e-6, equal_nan=True)


def test_errors(tmp_path, table):
    with pytest.raises(ValueError, match="frame_rate"):
        write_c3d(tmp_path / "p.c3d", table, 0.0)
    with pytest.raises(ExportFormatError, match="no such C3D file"):
        read_c3d(tmp_path / "absent.c3d")
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(b"not a c3d file at all" * 3)
    with pytest.raises(ExportFormatError, match="not a readable C3D"):
        read_c3d(bad)
    c3d = read_c3d(write_c3d(tmp_path / "p.c3d", table, FRAME_RATE))
    with pytest.raises(ExportFormatError, match="no marker 'Hip'"):
        c3d.marker("Hip")
