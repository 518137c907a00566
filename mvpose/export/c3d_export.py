"""Write and read ``poses.c3d``: keypoint trajectories as a C3D file (biomechanics tools, Mokka, Visual3D).

The markers are those of ``poses.trc`` (:data:`mvpose.export.trc.TRC_MARKERS`:
``Head``, ``Neck``, shoulders, elbows, wrists, ``Torso``), in millimetres, in
the world frame of the calibration (+Z up, the lab convention C3D readers
expect; no axis swap, unlike TRC's Y-up).  Points are stored as floats
(``POINT:SCALE`` < 0).  A frame without an estimate is written with residual
-1, the C3D mark of an invalid point, so readers show a gap rather than a
marker at the origin.  ``TRIAL:ACTUAL_START_FIELD`` holds the first frame
number (1-based, ``frame + 1``, as in the TRC).

Written with the ``c3d`` package (pure Python, a dependency of mvpose).
"""

from __future__ import annotations

import math
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvpose.atomic_files import atomic_path
from mvpose.export._rows import person_rows
from mvpose.export.errors import ExportFormatError
from mvpose.export.trc import TRC_MARKERS, trc_marker_positions
from mvpose.sequence.pose_table import PoseTable

#: C3D point units and the factor from metres.
C3D_UNITS = "mm"
_M_TO_MM = 1000.0


@dataclass(frozen=True)
class C3dData:
    """A C3D file read back: ``positions`` (N, M, 3) world metres, NaN where a point is invalid."""

    frame_rate: float
    first_frame: int
    marker_names: tuple[str, ...]
    positions: np.ndarray

    def marker(self, name: str) -> np.ndarray:
        """(N, 3) world metres of one marker."""
        try:
            return self.positions[:, self.marker_names.index(name)]
        except ValueError:
            raise ExportFormatError(
                f"no marker {name!r} in the C3D; markers are {', '.join(self.marker_names)}"
            ) from None


def write_c3d(path: str | Path, table: PoseTable, frame_rate: float, *, person: int | None = None) -> Path:
    """Write the keypoints of ``table`` (one person) as a C3D file; returns the path.

    ``frame_rate`` (frames per second) is the point rate.  ``person`` selects
    one person when the table holds several.  Every frame from the table's
    first to its last is written; frames without an estimate are invalid points.
    """
    import c3d

    rate = float(frame_rate)
    if not (math.isfinite(rate) and rate > 0.0):
        raise ValueError(f"frame_rate must be > 0 frames per second, got {frame_rate!r}")
    frames, rows = person_rows(table, np.isfinite(table.keypoints).any(axis=(1, 2)), person)
    markers = trc_marker_positions(table.keypoints) * _M_TO_MM
    n_m = len(TRC_MARKERS)
    writer = c3d.Writer(point_rate=rate, analog_rate=0.0, point_scale=-1.0, point_units=f"{C3D_UNITS:<4}")
    writer.set_point_labels(list(TRC_MARKERS))
    empty_analog = np.zeros((0, 0), dtype=np.float32)
    batch = []
    for row in rows:
        points = np.zeros((n_m, 5), dtype=np.float32)
        if row >= 0:
            xyz = markers[row]
            ok = np.isfinite(xyz).all(axis=1)
            points[ok, :3] = xyz[ok]
            points[~ok, 3] = -1.0
        else:
            points[:, 3] = -1.0
        batch.append((points, empty_analog))
    writer.add_frames(batch)
    writer.set_start_frame(int(frames[0]) + 1)
    path = Path(path)
    with atomic_path(path) as tmp, tmp.open("wb") as handle, warnings.catch_warnings():
        # The c3d package warns that a file has no analog channels: none are meant.
        warnings.filterwarnings("ignore", message="No analog data", category=UserWarning)
        writer.write(handle)
    return path


def read_c3d(path: str | Path) -> C3dData:
    """Read a C3D file's points (any writer) into world metres; invalid points (residual < 0) become NaN."""
    import c3d

    path = Path(path)
    if not path.is_file():
        raise ExportFormatError(f"{path}: no such C3D file")
    try:
        with path.open("rb") as handle, warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="No analog data", category=UserWarning)
            reader = c3d.Reader(handle)
            labels = tuple(str(s).strip() for s in reader.point_labels)
            units = reader.get("POINT:UNITS").string_value.strip().lower() if reader.get("POINT:UNITS") else "mm"
            scale = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}.get(units)
            if scale is None:
                raise ExportFormatError(f"{path}: POINT:UNITS {units!r} is not one of mm, cm, m")
            first = int(reader.first_frame)
            rate = float(reader.point_rate)
            data = []
            for _, points, _ in reader.read_frames():
                xyz = points[:, :3].astype(np.float64) * scale
                xyz[points[:, 3] < 0] = np.nan
                data.append(xyz)
    except (ValueError, AssertionError, EOFError, OSError, KeyError, struct.error) as exc:
        raise ExportFormatError(f"{path}: not a readable C3D file ({exc})") from exc
    positions = np.stack(data) if data else np.zeros((0, len(labels), 3))
    return C3dData(frame_rate=rate, first_frame=first, marker_names=labels[: positions.shape[1]], positions=positions)
