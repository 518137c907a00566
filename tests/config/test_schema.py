from dataclasses import dataclass, field

import pytest

from mvpose.config.schema import from_table, meta, to_table
from mvpose.errors import ConfigError


@dataclass(frozen=True)
class Inner:
    size: tuple[int, int] = (640, 480)
    mode: str = field(default="fast", metadata=meta(choices=("fast", "paper")))


@dataclass(frozen=True)
class Outer:
    rate: float = field(metadata=meta(unit="Hz", min=1.0, max=100.0))
    flag: bool = True
    names: tuple[str, ...] = ()
    inner: Inner = field(default_factory=Inner)


def test_valid_table_round_trips():
    cfg = from_table(Outer, {"rate": 20, "names": ["a"], "inner": {"size": [32, 24]}}, "f.toml")
    assert cfg == Outer(rate=20.0, names=("a",), inner=Inner(size=(32, 24)))
    assert from_table(Outer, to_table(cfg), "again") == cfg


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"rate": 20, "rat": 1}, r"f\.toml: unknown key\(s\) rat; allowed keys are: flag, inner, names, rate"),
        ({}, r"f\.toml\.rate: missing required key"),
        ({"rate": 500}, r"f\.toml\.rate: 500\.0 Hz is outside the allowed range \[1\.0, 100\.0\] Hz"),
        ({"rate": "fast"}, r"f\.toml\.rate: expected a number"),
        ({"rate": 20, "flag": 1}, r"f\.toml\.flag: expected true or false"),
        ({"rate": 20, "inner": {"mode": "slow"}}, r"f\.toml\.inner\.mode: 'slow' is not one of 'fast', 'paper'"),
        ({"rate": 20, "inner": {"size": [1, 2, 3]}}, r"f\.toml\.inner\.size: expected 2 values, got 3"),
        ({"rate": 20, "inner": 5}, r"f\.toml\.inner: expected a table"),
    ],
)
def test_errors_name_file_key_and_allowed_values(table, message):
    with pytest.raises(ConfigError, match=message):
        from_table(Outer, table, "f.toml")
