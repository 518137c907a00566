"""Write and read ``poses.json``: the estimated poses, one record per frame and person.

Layout::

    {
      "format": "mvpose-poses", "version": 1,
      "units": {"angles": "deg", "lengths": "m"},
      "world_frame": "metres, +Z up, floor z = 0",
      "angle_names": ["phi_t", ...],          # eq. 3 order
      "keypoint_names": ["torso_center", ...],
      "frame_rate": 60.0,                     # or null
      "records": [
        {"frame": 0, "time": 0.0, "person": 0,
         "pose_deg": {"phi_t": 90.0, ...},    # π (eq. 3) in degrees, by name
         "root": [x, y, z],                   # torso centre, world metres
         "keypoints": {"torso_center": [x, y, z], ...},
         "log_likelihood": -12.5, "rank": 0, "source": "detection"},
        {"frame": 1, "time": 0.0167, "person": null, "pose_deg": null, ...}   # no estimate
      ]
    }

A missing value is ``null`` (NaN in memory; ``person``/``rank`` -1, ``source``
"" as in :class:`~mvpose.sequence.pose_table.PoseTable`).  Angles are written
as the shortest decimal degrees that read back to the same radians
(:func:`~mvpose.sequence.pose_table.radians_to_degrees_text`), so table ->
file -> table is exact.
"""

from __future__ import annotations

import json
import math
import re
from decimal import Decimal
from pathlib import Path

import numpy as np

from mvpose.atomic_files import write_text_atomic
from mvpose.export.errors import ExportFormatError
from mvpose.sequence.pose_table import (
    ANGLE_COLUMNS,
    KEYPOINT_NAMES,
    MISSING_INT,
    PoseTable,
    degrees_text_to_radians,
    radians_to_degrees_text,
)

FORMAT_NAME = "mvpose-poses"
FORMAT_VERSION = 1


#: Angles are written as exact decimal text: a placeholder string, unquoted after dumping.
_DEG_MARK = "@deg:"
_DEG_PLACEHOLDER = re.compile(r'"@deg:([-+0-9.eE]+)"')


def _num(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def _vec(v: np.ndarray) -> list | None:
    return None if np.isnan(v).all() else [_num(x) for x in v]


def _degrees(x: float) -> str | None:
    if math.isnan(x):
        return None
    if not math.isfinite(x):
        raise ValueError(f"cannot write the infinite angle {x} to poses.json")
    return _DEG_MARK + radians_to_degrees_text(x)


def poses_document(table: PoseTable, *, frame_rate: float | None = None) -> dict:
    """The JSON document :func:`write_poses_json` writes, as a dict.

    Angles are strings ``"@deg:<decimal degrees>"`` here; the writer turns
    them into bare JSON numbers.
    """
    records = []
    for i in range(len(table)):
        pose = table.pose[i]
        rec: dict = {
            "frame": int(table.frame[i]),
            "time": _num(table.time[i]),
            "person": None if table.person[i] == MISSING_INT else int(table.person[i]),
            "pose_deg": None
            if np.isnan(pose).all()
            else {name: _degrees(v) for name, v in zip(ANGLE_COLUMNS, pose, strict=True)},
            "root": _vec(table.root[i]),
            "keypoints": None
            if np.isnan(table.keypoints[i]).all()
            else {name: _vec(p) for name, p in zip(KEYPOINT_NAMES, table.keypoints[i], strict=True)},
        }
        if table.has_estimates:
            rec["log_likelihood"] = _num(table.log_likelihood[i])
            rec["rank"] = None if table.rank[i] == MISSING_INT else int(table.rank[i])
            rec["source"] = str(table.source[i]) or None
        records.append(rec)
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "units": {"angles": "deg", "lengths": "m"},
        "world_frame": "metres, +Z up, floor z = 0",
        "angle_names": list(ANGLE_COLUMNS),
        "keypoint_names": list(KEYPOINT_NAMES),
        "frame_rate": None if frame_rate is None else float(frame_rate),
        "records": records,
    }


def write_poses_json(path: str | Path, table: PoseTable, *, frame_rate: float | None = None) -> Path:
    """Write ``table`` as ``poses.json`` (layout in the module docstring); returns the path."""
    path = Path(path)
    text = json.dumps(poses_document(table, frame_rate=frame_rate), indent=1, allow_nan=False)
    text = _DEG_PLACEHOLDER.sub(r"\1", text)
    return write_text_atomic(path, text + "\n")


def _fail(path: Path, msg: str):
    raise ExportFormatError(f"{path}: {msg}")


def _vector(path: Path, where: str, value, n: int = 3) -> list[float]:
    if value is None:
        return [math.nan] * n
    if not isinstance(value, list) or len(value) != n:
        _fail(path, f"{where} must be a list of {n} numbers or null, got {value!r}")
    out = []
    for v in value:
        if v is None:
            out.append(math.nan)
        elif isinstance(v, Decimal):
            out.append(float(v))
        else:
            _fail(path, f"{where} must hold numbers, got {v!r}")
    return out


def read_poses_json(path: str | Path) -> tuple[PoseTable, float | None]:
    """Read ``poses.json`` back: (table with angles in radians, frame rate or None)."""
    path = Path(path)
    if not path.is_file():
        raise ExportFormatError(f"poses file {path} does not exist")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"), parse_float=Decimal)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ExportFormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
        _fail(path, f'not an mvpose poses file (expected "format": "{FORMAT_NAME}")')
    if doc.get("version") != FORMAT_VERSION:
        _fail(path, f"version {doc.get('version')!r} is not supported (this mvpose reads version {FORMAT_VERSION})")
    if doc.get("angle_names") != list(ANGLE_COLUMNS) or doc.get("keypoint_names") != list(KEYPOINT_NAMES):
        _fail(path, "angle_names/keypoint_names differ from this mvpose's body model")
    records = doc.get("records")
    if not isinstance(records, list):
        _fail(path, "key 'records' must be a list")
    has_est = any("log_likelihood" in r for r in records if isinstance(r, dict))
    cols: dict[str, list] = {k: [] for k in ("frame", "time", "person", "pose", "root", "kp", "ll", "rank", "src")}
    for k, rec in enumerate(records):
        where = f"records[{k}]"
        if not isinstance(rec, dict) or not isinstance(rec.get("frame"), int):
            _fail(path, f"{where} must be an object with an integer 'frame'")
        cols["frame"].append(rec["frame"])
        cols["time"].append(_vector(path, f"{where}.time", [rec.get("time")], 1)[0])
        person = rec.get("person")
        if person is not None and not isinstance(person, int):
            _fail(path, f"{where}.person must be an integer or null, got {person!r}")
        cols["person"].append(MISSING_INT if person is None else person)
        pose = rec.get("pose_deg")
        if pose is None:
            cols["pose"].append([math.nan] * len(ANGLE_COLUMNS))
        else:
            if not isinstance(pose, dict) or set(pose) != set(ANGLE_COLUMNS):
                _fail(path, f"{where}.pose_deg must map exactly the angles {', '.join(ANGLE_COLUMNS)}")
            cols["pose"].append(
                [math.nan if pose[a] is None else degrees_text_to_radians(str(pose[a])) for a in ANGLE_COLUMNS]
            )
        cols["root"].append(_vector(path, f"{where}.root", rec.get("root")))
        kps = rec.get("keypoints")
        if kps is None:
            cols["kp"].append([[math.nan] * 3] * len(KEYPOINT_NAMES))
        else:
            if not isinstance(kps, dict) or set(kps) != set(KEYPOINT_NAMES):
                _fail(path, f"{where}.keypoints must map exactly the keypoints {', '.join(KEYPOINT_NAMES)}")
            cols["kp"].append([_vector(path, f"{where}.keypoints.{n}", kps[n]) for n in KEYPOINT_NAMES])
        if has_est:
            cols["ll"].append(_vector(path, f"{where}.log_likelihood", [rec.get("log_likelihood")], 1)[0])
            rank = rec.get("rank")
            if rank is not None and not isinstance(rank, int):
                _fail(path, f"{where}.rank must be an integer or null, got {rank!r}")
            cols["rank"].append(MISSING_INT if rank is None else rank)
            cols["src"].append(rec.get("source") or "")
    n = len(records)
    try:
        table = PoseTable(
            frame=np.asarray(cols["frame"], dtype=np.int64),
            time=np.asarray(cols["time"], dtype=np.float64),
            person=np.asarray(cols["person"], dtype=np.int64),
            pose=np.asarray(cols["pose"], dtype=np.float64).reshape(n, len(ANGLE_COLUMNS)),
            root=np.asarray(cols["root"], dtype=np.float64).reshape(n, 3),
            keypoints=np.asarray(cols["kp"], dtype=np.float64).reshape(n, len(KEYPOINT_NAMES), 3),
            log_likelihood=np.asarray(cols["ll"], dtype=np.float64) if has_est else None,
            rank=np.asarray(cols["rank"], dtype=np.int64) if has_est else None,
            source=np.asarray(cols["src"], dtype=str) if has_est else None,
        )
    except ValueError as exc:
        raise ExportFormatError(f"{path}: {exc}") from None
    rate = doc.get("frame_rate")
    return table, None if rate is None else float(rate)
