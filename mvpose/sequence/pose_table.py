"""Read and write pose tables: ``groundtruth.csv`` and ``poses.csv``.

One row per frame and person.  Columns, in this order: ``frame`` (0-based),
``time`` (s), ``person`` (0-based), the 13 angles of π (eq. 3) in DEGREES
(:data:`ANGLE_COLUMNS`), the root ``root_x, root_y, root_z`` (m, world), and
for each keypoint of B (eq. 7, :data:`KEYPOINT_NAMES`) ``<name>_x, _y, _z``
(m, world).  ``poses.csv`` adds ``log_likelihood``, ``rank`` and ``source``
(``detection`` or ``prediction``).  A frame without an estimate is a row
whose cells after ``frame`` (and ``time``) are empty.

In memory (:class:`PoseTable`) angles are radians and missing values are
NaN; for the integer columns ``person`` and ``rank`` a missing value is
:data:`MISSING_INT` (-1) and for ``source`` the empty string.  Floats are
written with ``repr`` (shortest round-trip form).  Angles are converted
with exact decimal arithmetic: a radian value is written as the shortest
decimal number of degrees that reads back (degrees * pi / 180, correctly
rounded) to the same float64, so table -> file -> table is bit-exact for
every column and file -> table -> file is byte-exact for files written here.
A table is written whole or not at all (:mod:`mvpose.atomic_files`).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from decimal import Context, Decimal
from pathlib import Path

import numpy as np

from mvpose.errors import SequenceError

ANGLE_COLUMNS = (
    "phi_t", "theta_t", "psi_t", "phi_h", "psi_h",
    "phi_s_l", "theta_s_l", "psi_s_l", "theta_e_l",
    "phi_s_r", "theta_s_r", "psi_s_r", "theta_e_r",
)  # fmt: skip
ROOT_COLUMNS = ("root_x", "root_y", "root_z")
KEYPOINT_NAMES = (
    "torso_center", "head_center",
    "l_shoulder", "l_elbow", "l_wrist",
    "r_shoulder", "r_elbow", "r_wrist",
)  # fmt: skip
KEYPOINT_COLUMNS = tuple(f"{k}_{a}" for k in KEYPOINT_NAMES for a in "xyz")
INDEX_COLUMNS = ("frame", "time", "person")
GROUNDTRUTH_COLUMNS = INDEX_COLUMNS + ANGLE_COLUMNS + ROOT_COLUMNS + KEYPOINT_COLUMNS
ESTIMATE_COLUMNS = ("log_likelihood", "rank", "source")
POSES_COLUMNS = GROUNDTRUTH_COLUMNS + ESTIMATE_COLUMNS
SOURCE_VALUES = ("detection", "prediction", "papf")
MISSING_INT = -1

_EXACT = Context(prec=60)
_PI = Decimal("3.14159265358979323846264338327950288419716939937510582097494459230781640629")
_DEG_PER_RAD = _EXACT.divide(Decimal(180), _PI)
_RAD_PER_DEG = _EXACT.divide(_PI, Decimal(180))
_ROUNDING_CONTEXTS = tuple(Context(prec=p) for p in range(1, 20))


def degrees_text_to_radians(text: str) -> float:
    """Radians (float64, correctly rounded) of an angle written in decimal degrees."""
    return float(_EXACT.multiply(Decimal(text), _RAD_PER_DEG))


def radians_to_degrees_text(x: float) -> str:
    """Shortest decimal degrees that :func:`degrees_text_to_radians` maps back to ``x``."""
    x = float(x)
    if not math.isfinite(x):
        return "" if math.isnan(x) else repr(math.degrees(x))
    if x == 0.0:
        return "-0" if math.copysign(1.0, x) < 0 else "0"
    exact = _EXACT.multiply(Decimal(x), _DEG_PER_RAD)
    # Only a decimal within one ulp of x (in degrees) can read back to x:
    # skip the full check for roundings further away than that.
    reach = _EXACT.multiply(Decimal(math.ulp(x)), _DEG_PER_RAD)
    for context in _ROUNDING_CONTEXTS:
        d = context.plus(exact)
        if abs(_EXACT.subtract(d, exact)) > reach:
            continue
        text = format(d, "f") if -7 <= d.adjusted() < 16 else format(d, "e")
        if degrees_text_to_radians(text) == x:
            return text
    return repr(float(exact))  # not reached: 17 significant digits always suffice


def _float_array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise SequenceError(f"PoseTable: {name} must have shape {shape}, got {arr.shape}")
    return arr


def _int_array(name: str, value: object, n: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != (n,) or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise SequenceError(f"PoseTable: {name} must be an integer array of shape ({n},), got {arr.dtype} {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class PoseTable:
    """Poses per frame and person, as in ``groundtruth.csv``/``poses.csv``.

    ``frame`` (N,) int; ``time`` (N,) s; ``person`` (N,) int (-1: none);
    ``pose`` (N, 13) radians in eq. 3 order; ``root`` (N, 3) m, world;
    ``keypoints`` (N, 8, 3) m, world, in :data:`KEYPOINT_NAMES` order.
    Estimates (``poses.csv``) also carry ``log_likelihood`` (N,), ``rank``
    (N,) int (-1: none) and ``source`` (N,) str ("detection", "prediction"
    or "" when missing); all three or none.  Missing floats are NaN.
    """

    frame: np.ndarray
    time: np.ndarray
    person: np.ndarray
    pose: np.ndarray
    root: np.ndarray
    keypoints: np.ndarray
    log_likelihood: np.ndarray | None = None
    rank: np.ndarray | None = None
    source: np.ndarray | None = None

    def __post_init__(self) -> None:
        frame = np.asarray(self.frame)
        if frame.ndim != 1:
            raise SequenceError(f"PoseTable: frame must be 1-D, got shape {frame.shape}")
        n = frame.shape[0]
        put = object.__setattr__
        put(self, "frame", _int_array("frame", frame, n))
        put(self, "time", _float_array("time", self.time, (n,)))
        put(self, "person", _int_array("person", self.person, n))
        put(self, "pose", _float_array("pose", self.pose, (n, len(ANGLE_COLUMNS))))
        put(self, "root", _float_array("root", self.root, (n, 3)))
        put(
            self,
            "keypoints",
            _float_array("keypoints", self.keypoints, (n, len(KEYPOINT_NAMES), 3)),
        )
        extras = (self.log_likelihood, self.rank, self.source)
        if any(e is not None for e in extras) and any(e is None for e in extras):
            raise SequenceError(
                "PoseTable: give log_likelihood, rank and source together (poses.csv) or none of them (groundtruth.csv)"
            )
        if self.log_likelihood is not None:
            put(self, "log_likelihood", _float_array("log_likelihood", self.log_likelihood, (n,)))
            put(self, "rank", _int_array("rank", self.rank, n))
            source = np.asarray(self.source, dtype=str)
            if source.shape != (n,):
                raise SequenceError(f"PoseTable: source must have shape ({n},), got {source.shape}")
            bad = sorted({s for s in source.tolist() if s not in (*SOURCE_VALUES, "")})
            if bad:
                raise SequenceError(
                    f"PoseTable: source values {bad} are not allowed; use {', '.join(SOURCE_VALUES)} or '' (missing)"
                )
            put(self, "source", source)

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    @property
    def has_estimates(self) -> bool:
        """True for a ``poses.csv`` table (log_likelihood, rank, source present)."""
        return self.log_likelihood is not None

    @property
    def columns(self) -> tuple[str, ...]:
        """The CSV columns this table is written with."""
        return POSES_COLUMNS if self.has_estimates else GROUNDTRUTH_COLUMNS


def _fmt_float(x: float) -> str:
    return "" if math.isnan(x) else repr(float(x))


def _fmt_int(x: int) -> str:
    return "" if x == MISSING_INT else str(int(x))


def write_pose_table(path: str | Path, table: PoseTable) -> None:
    """Write ``table`` as CSV (degrees for angles, ``repr`` precision for floats)."""
    from mvpose.atomic_files import atomic_path

    path = Path(path)
    keypoints = table.keypoints.reshape(len(table), 3 * len(KEYPOINT_NAMES))
    with atomic_path(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(table.columns)
        for i in range(len(table)):
            row = [str(int(table.frame[i])), _fmt_float(table.time[i]), _fmt_int(table.person[i])]
            row += [radians_to_degrees_text(v) for v in table.pose[i]]
            row += [_fmt_float(v) for v in table.root[i]]
            row += [_fmt_float(v) for v in keypoints[i]]
            if table.has_estimates:
                row += [
                    _fmt_float(table.log_likelihood[i]),
                    _fmt_int(table.rank[i]),
                    str(table.source[i]),
                ]
            writer.writerow(row)


def _check_header(path: Path, header: list[str]) -> bool:
    """Validate the header; return True for a poses.csv layout."""
    duplicates = sorted({c for c in header if header.count(c) > 1})
    unknown = [c for c in header if c not in POSES_COLUMNS]
    present = set(header)
    has_extras = any(c in present for c in ESTIMATE_COLUMNS)
    expected = POSES_COLUMNS if has_extras else GROUNDTRUTH_COLUMNS
    missing = [c for c in expected if c not in present]
    if duplicates or unknown or missing:
        parts = []
        if missing:
            parts.append(f"missing column(s) {', '.join(missing)}")
        if unknown:
            parts.append(f"unknown column(s) {', '.join(unknown)}")
        if duplicates:
            parts.append(f"duplicated column(s) {', '.join(duplicates)}")
        raise SequenceError(
            f"{path}: bad header: {'; '.join(parts)}. A pose table has the columns "
            f"{', '.join(GROUNDTRUTH_COLUMNS)}, and poses.csv also {', '.join(ESTIMATE_COLUMNS)}; "
            "write the header row with these names"
        )
    return has_extras


def read_pose_table(path: str | Path) -> PoseTable:
    """Read a ``groundtruth.csv`` or ``poses.csv`` into a :class:`PoseTable` (angles -> radians)."""
    path = Path(path)
    try:
        f = path.open("r", newline="", encoding="utf-8")
    except FileNotFoundError:
        raise SequenceError(f"pose table {path} does not exist") from None
    with f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise SequenceError(f"{path}: the file is empty; a pose table needs a header row")
        header = [h.strip() for h in header]
        has_extras = _check_header(path, header)
        col = {name: j for j, name in enumerate(header)}
        angle_cols = [col[c] for c in ANGLE_COLUMNS]
        float_cols = [col[c] for c in ROOT_COLUMNS + KEYPOINT_COLUMNS]
        if has_extras:
            float_cols.append(col["log_likelihood"])
        frames, times, persons, angles, values, ranks, sources = [], [], [], [], [], [], []
        for row in reader:
            line = reader.line_num
            if not row:
                continue
            if len(row) != len(header):
                raise SequenceError(
                    f"{path}, line {line}: {len(row)} cells but the header has {len(header)}; fix the row"
                )

            def parse(j: int, kind, missing: object, row=row, line=line) -> object:
                cell = row[j].strip()
                if cell == "":
                    return missing
                try:
                    return kind(cell)
                except (ValueError, ArithmeticError):
                    what = "integer" if kind is int else "number"
                    raise SequenceError(
                        f"{path}, line {line}, column '{header[j]}': {cell!r} is not a valid {what}; fix the value"
                    ) from None

            frame = parse(col["frame"], int, None)
            if frame is None:
                raise SequenceError(f"{path}, line {line}: column 'frame' is empty; every row needs its frame")
            frames.append(frame)
            times.append(parse(col["time"], float, math.nan))
            persons.append(parse(col["person"], int, MISSING_INT))
            angles.append([parse(j, degrees_text_to_radians, math.nan) for j in angle_cols])
            values.append([parse(j, float, math.nan) for j in float_cols])
            if has_extras:
                ranks.append(parse(col["rank"], int, MISSING_INT))
                source = row[col["source"]].strip()
                if source not in (*SOURCE_VALUES, ""):
                    raise SequenceError(
                        f"{path}, line {line}, column 'source': {source!r} is not one of "
                        f"{', '.join(SOURCE_VALUES)} (or empty)"
                    )
                sources.append(source)
    n = len(frames)
    v = np.asarray(values, dtype=np.float64).reshape(n, len(float_cols))
    nk = len(KEYPOINT_COLUMNS)
    return PoseTable(
        frame=np.asarray(frames, dtype=np.int64),
        time=np.asarray(times, dtype=np.float64),
        person=np.asarray(persons, dtype=np.int64),
        pose=np.asarray(angles, dtype=np.float64).reshape(n, len(ANGLE_COLUMNS)),
        root=v[:, :3],
        keypoints=v[:, 3 : 3 + nk].reshape(n, len(KEYPOINT_NAMES), 3),
        log_likelihood=v[:, -1] if has_extras else None,
        rank=np.asarray(ranks, dtype=np.int64) if has_extras else None,
        source=np.asarray(sources, dtype=str) if has_extras else None,
    )
