"""Strict loading of TOML files into frozen, typed dataclasses.

Configuration is validated once, at the boundary: an unknown key, a wrong
type, a number that is not finite (TOML's ``nan``, ``inf``) or a value out
of range is a :class:`~mvpose.errors.ConfigError` that names the file, the
key and the allowed values.  Range limits and units live
in each field's ``metadata`` (``field(metadata=meta(min=0, unit="m"))``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

from mvpose.errors import ConfigError


def meta(
    *,
    doc: str = "",
    unit: str = "",
    min: float | None = None,
    max: float | None = None,
    choices: tuple[Any, ...] | None = None,
    length: int | None = None,
) -> dict[str, Any]:
    """Field metadata understood by :func:`from_table`."""
    return {"doc": doc, "unit": unit, "min": min, "max": max, "choices": choices, "length": length}


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O and syntax errors into a ConfigError."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"configuration file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, where: str, md: dict[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        return from_table(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where, md)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[-1])
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            items = [_convert(v, args[0], f"{where}[{i}]", {}) for i, v in enumerate(value)]
            length = md.get("length")
            if length is not None and len(items) != length:
                raise ConfigError(f"{where}: expected {length} values, got {len(items)}")
        else:
            if len(value) != len(args):
                raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
            items = [_convert(v, a, f"{where}[{i}]", {}) for i, (v, a) in enumerate(zip(value, args, strict=True))]
        for i, item in enumerate(items):
            _check_range(item, f"{where}[{i}]", md)
        return tuple(items)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):  # TOML accepts nan and inf; no setting means them
            raise ConfigError(f"{where}: {value!r} is not a finite number; give a number")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
    elif tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
    else:  # pragma: no cover - a programming error in a schema
        raise TypeError(f"unsupported config field type {_type_name(tp)} at {where}")
    _check_range(value, where, md)
    return value


def _check_range(value: Any, where: str, md: dict[str, Any]) -> None:
    unit = f" {md['unit']}" if md.get("unit") else ""
    if md.get("choices") is not None and value not in md["choices"]:
        allowed = ", ".join(repr(c) for c in md["choices"])
        raise ConfigError(f"{where}: {value!r} is not one of {allowed}")
    if isinstance(value, int | float) and not isinstance(value, bool):
        lo, hi = md.get("min"), md.get("max")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            lo_s = "-inf" if lo is None else f"{lo}"
            hi_s = "inf" if hi is None else f"{hi}"
            raise ConfigError(f"{where}: {value}{unit} is outside the allowed range [{lo_s}, {hi_s}]{unit}")


def from_table(cls: type, table: dict[str, Any], where: str) -> Any:
    """Build dataclass ``cls`` from a TOML table, strictly.

    ``where`` names the origin for messages, e.g. ``"configs/body/x.toml [torso]"``.
    Unknown keys are rejected with the list of allowed keys; missing keys take
    the field default, or are an error when the field has none.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        allowed = ", ".join(sorted(fields))
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed keys are: {allowed}")
    kwargs = {}
    for name, f in fields.items():
        key_where = f"{where}.{name}" if where else name
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{key_where}: missing required key")
            continue
        kwargs[name] = _convert(table[name], hints[name], key_where, dict(f.metadata))
    return cls(**kwargs)


def to_table(obj: Any) -> dict[str, Any]:
    """Inverse of :func:`from_table`: a plain dict ready for TOML or JSON."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            value = to_table(value)
        elif isinstance(value, tuple):
            value = [to_table(v) if dataclasses.is_dataclass(v) else v for v in value]
        out[f.name] = value
    return out
