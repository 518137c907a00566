"""The optional ``sequence.toml`` of a sequence folder (frame rate, up axis, notes).

Keys (all optional): ``frame_rate`` (frames per second, > 0), ``up_axis``
(one of ``+X -X +Y -Y +Z -Z``; a bare ``Z`` means ``+Z``), ``floor_height``
(metres along the up axis), ``notes`` (free text).  Any other key is an
error that names the file, the key and the allowed keys.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from mvpose.errors import SequenceError

SEQUENCE_TOML_KEYS = ("frame_rate", "up_axis", "floor_height", "notes", "simulation")
UP_AXES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")


@dataclass(frozen=True)
class SequenceInfo:
    """Validated contents of ``sequence.toml``.

    ``frame_rate`` in frames per second (``None``: not given),
    ``up_axis`` world axis pointing up (``"+Z"`` by default),
    ``floor_height`` in metres along the up axis, ``notes`` free text.
    """

    frame_rate: float | None = None
    up_axis: str = "+Z"
    floor_height: float = 0.0
    notes: str = ""
    #: Provenance written by ``mvpose simulate`` (seed, settings, motion sources); free-form.
    simulation: dict = field(default_factory=dict)


def _number(path: Path, key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SequenceError(f"{path}: key '{key}' must be a finite number, got {value!r}; fix the value")
    return float(value)


def read_sequence_toml(path: str | Path) -> SequenceInfo:
    """Read and validate a ``sequence.toml`` file into a :class:`SequenceInfo`."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise SequenceError(f"{path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise SequenceError(f"{path}: TOML syntax error: {exc}; fix the file") from None
    unknown = [k for k in data if k not in SEQUENCE_TOML_KEYS]
    if unknown:
        raise SequenceError(
            f"{path}: unknown key(s) {', '.join(repr(k) for k in unknown)}; allowed keys are "
            f"{', '.join(SEQUENCE_TOML_KEYS)}"
        )
    kwargs: dict[str, object] = {}
    if "frame_rate" in data:
        rate = _number(path, "frame_rate", data["frame_rate"])
        if rate <= 0:
            raise SequenceError(f"{path}: key 'frame_rate' must be > 0 frames per second, got {rate!r}")
        kwargs["frame_rate"] = rate
    if "up_axis" in data:
        axis = data["up_axis"]
        norm = axis.strip().upper() if isinstance(axis, str) else None
        if norm is not None and len(norm) == 1:
            norm = "+" + norm
        if norm not in UP_AXES:
            raise SequenceError(f"{path}: key 'up_axis' must be one of {', '.join(UP_AXES)}, got {axis!r}")
        kwargs["up_axis"] = norm
    if "floor_height" in data:
        kwargs["floor_height"] = _number(path, "floor_height", data["floor_height"])
    if "notes" in data:
        if not isinstance(data["notes"], str):
            raise SequenceError(f"{path}: key 'notes' must be a string, got {data['notes']!r}")
        kwargs["notes"] = data["notes"]
    if "simulation" in data:
        if not isinstance(data["simulation"], dict):
            raise SequenceError(f"{path}: 'simulation' must be a table, got {data['simulation']!r}")
        kwargs["simulation"] = data["simulation"]
    return SequenceInfo(**kwargs)
