"""Write and read ``poses.trc``: keypoint trajectories in the TRC format of Pose2Sim and OpenSim.

Markers (:data:`TRC_MARKERS`), named the way Pose2Sim names its keypoints:
``Head`` (the head centre), ``Neck`` (the midpoint of the two shoulder
joints: the body model has no neck keypoint), ``RShoulder``, ``RElbow``,
``RWrist``, ``LShoulder``, ``LElbow``, ``LWrist`` and ``Torso`` (the torso
centre, the root x of eq. 3; Pose2Sim has no marker there, so the name does
not collide with one of its markers such as ``Hip``).

Axes and units: metres; TRC columns ``X, Y, Z`` = world ``y, z, x``
(:data:`WORLD_TO_TRC`), the Y-up convention Pose2Sim and OpenSim use (a
proper rotation, no mirroring).  Layout (tab separated)::

    PathFileType  4  (X/Y/Z)  poses.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    60  60  100  9  m  60  1  100
    Frame#  Time  Head  <tab><tab>  Neck ...
            X1  Y1  Z1  X2  Y2  Z2 ...
    1  0.0  x  y  z ...

``Frame#`` is the 1-based frame number (``frame + 1``), one row for every
frame from the first to the last frame of the table; a frame without an
estimate has ``NaN`` cells (OpenSim and Pose2Sim read them as missing markers;
OpenSim refuses a row of empty cells).  Floats are written with ``repr``, so
write -> read is exact.  The file is written whole or not at all
(:mod:`mvpose.atomic_files`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvpose.atomic_files import write_text_atomic
from mvpose.export._rows import person_rows
from mvpose.export.errors import ExportFormatError
from mvpose.sequence.pose_table import KEYPOINT_NAMES, PoseTable

TRC_MARKERS: tuple[str, ...] = (
    "Head",
    "Neck",
    "RShoulder",
    "RElbow",
    "RWrist",
    "LShoulder",
    "LElbow",
    "LWrist",
    "Torso",
)
#: TRC (X, Y, Z) = WORLD_TO_TRC @ world (x, y, z): X = y, Y = z, Z = x.
WORLD_TO_TRC = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
HEADER_KEYS: tuple[str, ...] = (
    "DataRate",
    "CameraRate",
    "NumFrames",
    "NumMarkers",
    "Units",
    "OrigDataRate",
    "OrigDataStartFrame",
    "OrigNumFrames",
)
_UNIT_TO_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}
_KP = {name: i for i, name in enumerate(KEYPOINT_NAMES)}


@dataclass(frozen=True, eq=False)
class TrcData:
    """The content of a TRC file.

    ``positions`` (F, M, 3) are in the file's axes and ``units`` (NaN where
    a cell is empty); ``frame_numbers`` (F,) are the file's ``Frame#``;
    ``time`` (F,) seconds.  :meth:`world_positions` converts to this
    project's world frame in metres.
    """

    marker_names: tuple[str, ...]
    frame_numbers: np.ndarray
    time: np.ndarray
    positions: np.ndarray
    data_rate: float
    camera_rate: float
    units: str
    orig_data_rate: float
    orig_data_start_frame: int
    orig_num_frames: int
    file_name: str = ""

    def world_positions(self) -> np.ndarray:
        """(F, M, 3) positions in the world frame (metres, +Z up), undoing :data:`WORLD_TO_TRC`."""
        scale = _UNIT_TO_M.get(self.units.lower())
        if scale is None:
            raise ExportFormatError(
                f"{self.file_name}: unknown TRC units {self.units!r}; expected one of {sorted(_UNIT_TO_M)}"
            )
        return scale * self.positions @ WORLD_TO_TRC

    def marker(self, name: str) -> np.ndarray:
        """(F, 3) positions of one marker (file axes and units)."""
        try:
            return self.positions[:, self.marker_names.index(name)]
        except ValueError:
            raise ExportFormatError(
                f"{self.file_name}: no marker {name!r}; markers are {', '.join(self.marker_names)}"
            ) from None


def trc_marker_positions(keypoints) -> np.ndarray:
    """(N, 9, 3) world positions of :data:`TRC_MARKERS` from keypoints B (N, 8, 3) (docs/contracts.md order)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim != 3 or kp.shape[1:] != (len(KEYPOINT_NAMES), 3):
        raise ValueError(f"keypoints must have shape (N, {len(KEYPOINT_NAMES)}, 3), got {kp.shape}")
    neck = 0.5 * (kp[:, _KP["l_shoulder"]] + kp[:, _KP["r_shoulder"]])
    cols = [
        kp[:, _KP["head_center"]],
        neck,
        kp[:, _KP["r_shoulder"]],
        kp[:, _KP["r_elbow"]],
        kp[:, _KP["r_wrist"]],
        kp[:, _KP["l_shoulder"]],
        kp[:, _KP["l_elbow"]],
        kp[:, _KP["l_wrist"]],
        kp[:, _KP["torso_center"]],
    ]
    return np.stack(cols, axis=1)


def _num(x: float) -> str:
    # OpenSim refuses a row with empty cells ("Unexpected number of columns"); NaN cells load as missing markers.
    return "NaN" if math.isnan(x) else repr(float(x))


def _rate(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def trc_text(table: PoseTable, frame_rate: float, *, person: int | None = None, file_name: str = "poses.trc") -> str:
    """The text :func:`write_trc` writes."""
    rate = float(frame_rate)
    if not (math.isfinite(rate) and rate > 0.0):
        raise ValueError(f"frame_rate must be > 0 frames per second, got {frame_rate!r}")
    frames, rows = person_rows(table, np.isfinite(table.keypoints).any(axis=(1, 2)), person)
    markers = trc_marker_positions(table.keypoints) @ WORLD_TO_TRC.T
    # Time: the table's time where present, else frame / rate shifted like the known times.
    known = np.isfinite(table.time)
    offset = float(np.median(table.time[known] - table.frame[known] / rate)) if known.any() else 0.0
    n_m = len(TRC_MARKERS)
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{file_name}",
        "\t".join(HEADER_KEYS),
        "\t".join(
            [
                _rate(rate),
                _rate(rate),
                str(frames.size),
                str(n_m),
                "m",
                _rate(rate),
                str(frames[0] + 1),
                str(frames.size),
            ]
        ),
        "Frame#\tTime\t" + "\t\t\t".join(TRC_MARKERS) + "\t\t",
        "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(n_m)),
    ]
    for frame, row in zip(frames, rows, strict=True):
        if row >= 0 and math.isfinite(table.time[row]):
            t = float(table.time[row])
        else:
            t = float(frame / rate + offset)
        cells = [str(int(frame) + 1), repr(t)]
        values = markers[row].reshape(-1) if row >= 0 else np.full(3 * n_m, np.nan)
        cells += [_num(v) for v in values]
        lines.append("\t".join(cells))
    return "\n".join(lines) + "\n"


def write_trc(path: str | Path, table: PoseTable, frame_rate: float, *, person: int | None = None) -> Path:
    """Write the keypoints of ``table`` (one person) as a Pose2Sim/OpenSim TRC file; returns the path.

    ``frame_rate`` (frames per second) fills DataRate, CameraRate and
    OrigDataRate.  ``person`` selects one person when the table holds
    several (rows with ``person == -1`` are frames without an estimate).
    """
    path = Path(path)
    return write_text_atomic(path, trc_text(table, frame_rate, person=person, file_name=path.name))


def _cells(line: str) -> list[str]:
    line = line.rstrip("\r\n")
    return line.split("\t") if "\t" in line else line.split()


def read_trc(path: str | Path) -> TrcData:
    """Read a TRC file (tab- or space-separated); empty and ``NaN`` cells become NaN."""
    path = Path(path)
    if not path.is_file():
        raise ExportFormatError(f"TRC file {path} does not exist")
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    if len(lines) < 5:
        raise ExportFormatError(f"{path}: a TRC file has 5 header lines, this one has {len(lines)} lines")
    first = _cells(lines[0])
    if not first or first[0] != "PathFileType":
        raise ExportFormatError(f"{path}, line 1: a TRC file starts with 'PathFileType', got {lines[0][:40]!r}")
    keys, values = [c.strip() for c in _cells(lines[1])], [c.strip() for c in _cells(lines[2])]
    keys, values = [k for k in keys if k], [v for v in values if v]
    if len(keys) != len(values):
        raise ExportFormatError(f"{path}, lines 2-3: {len(keys)} header keys but {len(values)} values")
    header = dict(zip(keys, values, strict=True))
    missing = [k for k in HEADER_KEYS if k not in header]
    if missing:
        raise ExportFormatError(f"{path}, line 2: missing header key(s) {', '.join(missing)}")
    try:
        n_markers = int(header["NumMarkers"])
        n_frames = int(header["NumFrames"])
        data_rate, camera_rate = float(header["DataRate"]), float(header["CameraRate"])
        orig_rate = float(header["OrigDataRate"])
        orig_start, orig_frames = int(header["OrigDataStartFrame"]), int(header["OrigNumFrames"])
    except ValueError as exc:
        raise ExportFormatError(f"{path}, line 3: bad header value ({exc})") from None
    names_line = [c.strip() for c in _cells(lines[3])]
    if names_line[:2] != ["Frame#", "Time"]:
        raise ExportFormatError(f"{path}, line 4: expected 'Frame#' and 'Time' first, got {names_line[:2]}")
    names = tuple(c for c in names_line[2:] if c)
    if len(names) != n_markers:
        raise ExportFormatError(f"{path}, line 4: {len(names)} marker names but NumMarkers = {n_markers}")
    frames, times, rows = [], [], []
    width = 3 * n_markers
    for k, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = _cells(line)
        if len(cells) > 2 + width and any(c.strip() for c in cells[2 + width :]):
            raise ExportFormatError(f"{path}, line {k}: {len(cells)} cells, more than 2 + 3 x {n_markers}")
        cells = (cells + [""] * (2 + width))[: 2 + width]
        try:
            frames.append(int(cells[0]))
            times.append(float(cells[1]))
            rows.append([float(c) if c.strip() else math.nan for c in cells[2:]])
        except ValueError as exc:
            raise ExportFormatError(f"{path}, line {k}: not a number ({exc}); fix the row") from None
    if len(frames) != n_frames:
        raise ExportFormatError(f"{path}: NumFrames = {n_frames} but the file has {len(frames)} data rows")
    return TrcData(
        marker_names=names,
        frame_numbers=np.asarray(frames, dtype=np.int64),
        time=np.asarray(times, dtype=np.float64),
        positions=np.asarray(rows, dtype=np.float64).reshape(len(frames), n_markers, 3),
        data_rate=data_rate,
        camera_rate=camera_rate,
        units=header["Units"],
        orig_data_rate=orig_rate,
        orig_data_start_frame=orig_start,
        orig_num_frames=orig_frames,
        file_name=str(path),
    )
