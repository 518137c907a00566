"""Read and write the Pose2Sim/OpenCV calibration TOML.

Layout (one table per camera, in order; a ``[metadata]`` table is ignored)::

    [cam_01]
    name = "cam_01"
    size = [ 1088.0, 1920.0]                # [width, height] pixels
    matrix = [ [fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    distortions = [ k1, k2, p1, p2]          # optional 5th value k3
    rotation = [ rx, ry, rz]                 # Rodrigues, world -> camera, radians
    translation = [ tx, ty, tz]              # metres, world -> camera
    fisheye = false                          # fisheye models are not supported

Writing is done by hand (``tomllib`` only reads) with ``repr`` floats, so a
write -> read round trip is exact.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import CalibrationError

_REQUIRED = ("size", "matrix", "distortions", "rotation", "translation")
_IGNORED_TABLES = ("metadata",)
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def read_calibration(path: str | Path) -> list[PinholeCamera]:
    """Cameras of a calibration TOML file, in file order.

    The camera name is the ``name`` key, else the table name.  Raises
    :class:`CalibrationError` naming the file, table and key for a missing
    file, a TOML syntax error, a missing key, a wrong shape, a non-finite
    value, ``fisheye = true`` or duplicate names.
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(
            f"calibration file {path} does not exist; give the path of a Pose2Sim/OpenCV calibration.toml"
        )
    try:
        with path.open("rb") as fh:
            doc = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{path}: TOML syntax error: {exc}; fix the file") from exc
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"{path}: not a UTF-8 text file ({exc})") from exc

    cameras: list[PinholeCamera] = []
    for section, table in doc.items():
        if section in _IGNORED_TABLES:
            continue
        if not isinstance(table, dict):
            raise CalibrationError(
                f"{path}: top-level key {section!r} is not a camera table; every camera must "
                f"be a [table] with keys name, {', '.join(_REQUIRED)}"
            )
        cameras.append(_camera_from_table(path, section, table))
    if not cameras:
        raise CalibrationError(f"{path}: no camera tables found; add one [table] per camera")
    names = [c.name for c in cameras]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise CalibrationError(f"{path}: duplicate camera names {dupes}; give each a unique name")
    return cameras


def _camera_from_table(path: Path, section: str, table: dict) -> PinholeCamera:
    where = f"{path}: [{section}]"
    for key in _REQUIRED:
        if key not in table:
            raise CalibrationError(f"{where}: missing key {key!r}; add it (see the Pose2Sim layout)")
    name = table.get("name", section)
    if not isinstance(name, str) or not name:
        raise CalibrationError(f"{where}: key 'name' must be a non-empty string, got {name!r}")
    fisheye = table.get("fisheye", False)
    if not isinstance(fisheye, bool):
        raise CalibrationError(f"{where}: key 'fisheye' must be true or false, got {fisheye!r}")
    if fisheye:
        raise CalibrationError(
            f"{where}: fisheye = true is not supported; recalibrate with the pinhole "
            "(OpenCV standard) distortion model and set fisheye = false"
        )
    size = _numbers(where, "size", table["size"], (2,))
    matrix = _numbers(where, "matrix", table["matrix"], (3, 3))
    dist = _numbers(where, "distortions", table["distortions"], ((4,), (5,)))
    rvec = _numbers(where, "rotation", table["rotation"], (3,))
    tvec = _numbers(where, "translation", table["translation"], (3,))
    try:
        return PinholeCamera.from_rodrigues(name, tuple(size), matrix, dist, rvec, tvec)
    except CalibrationError as exc:
        raise CalibrationError(f"{where}: {exc}") from exc


def _numbers(where: str, key: str, value, shapes) -> np.ndarray:
    shapes = shapes if isinstance(shapes[0], tuple) else (shapes,)
    wanted = " or ".join(str(list(s)) for s in shapes)
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(
            f"{where}: key {key!r} must be an array of numbers of shape {wanted}, got {value!r}"
        ) from exc
    if a.shape not in shapes:
        raise CalibrationError(f"{where}: key {key!r} must have shape {wanted}, got shape {list(a.shape)}")
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f"{where}: key {key!r} contains nan or inf: {a.tolist()}")
    return a


def _float(x: float) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise CalibrationError(f"cannot write non-finite value {x} to a calibration file")
    return repr(x)


def _array(values) -> str:
    return "[ " + ", ".join(_float(v) for v in values) + "]"


def _key(name: str) -> str:
    return name if _BARE_KEY.match(name) else json.dumps(name, ensure_ascii=False)


def calibration_text(cameras: Sequence[PinholeCamera]) -> str:
    """The TOML text :func:`write_calibration` writes (Pose2Sim layout)."""
    names = [c.name for c in cameras]
    if not cameras:
        raise CalibrationError("write_calibration: no cameras given")
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise CalibrationError(f"write_calibration: duplicate camera names {dupes}")
    if any(n in _IGNORED_TABLES for n in names):
        raise CalibrationError(f"write_calibration: a camera may not be named {_IGNORED_TABLES}; rename it")
    blocks = []
    for cam in cameras:
        matrix = "[ " + ", ".join(_array(row) for row in cam.K) + "]"
        blocks.append(
            "\n".join(
                [
                    f"[{_key(cam.name)}]",
                    f"name = {json.dumps(cam.name, ensure_ascii=False)}",
                    f"size = {_array(cam.size)}",
                    f"matrix = {matrix}",
                    f"distortions = {_array(cam.dist if cam.dist[4] != 0.0 else cam.dist[:4])}",
                    f"rotation = {_array(cam.rvec)}",
                    f"translation = {_array(cam.t)}",
                    "fisheye = false",
                ]
            )
        )
    blocks.append("[metadata]\nadjusted = false\nerror = 0.0")
    return "\n\n".join(blocks) + "\n"


def write_calibration(path: str | Path, cameras: Sequence[PinholeCamera]) -> None:
    """Write cameras to a calibration TOML (k3 only when it is non-zero)."""
    text = calibration_text(list(cameras))
    Path(path).write_text(text, encoding="utf-8")
