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


@dataclass(frozen=True)
class Weights:
    scale: float = field(default=1.0, metadata=meta(min=0.0))
    weights: tuple[float, ...] = ()
    limit: float | None = None


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"scale": float("nan")}, r"w\.toml\.scale: nan is not a finite number"),
        ({"scale": float("inf")}, r"w\.toml\.scale: inf is not a finite number"),
        ({"weights": [1.0, float("-inf")]}, r"w\.toml\.weights\[1\]: -inf is not a finite number"),
        ({"limit": float("nan")}, r"w\.toml\.limit: nan is not a finite number"),
    ],
)
def test_numbers_must_be_finite(table, message):
    # TOML accepts nan and inf; a NaN setting used to run silently (opt_lambda = nan) or fail deep inside.
    with pytest.raises(ConfigError, match=message):
        from_table(Weights, table, "w.toml")


def test_a_nan_in_an_estimate_config_file_is_refused(tmp_path):
    from mvpose.estimate.estimate_config import load_estimate_config

    path = tmp_path / "nan.toml"
    for key in ("opt_lambda", "u_pos_sel_cm"):
        path.write_text(f"[cascade]\n{key} = nan\n")
        with pytest.raises(ConfigError, match=rf"cascade\.{key}: nan is not a finite number"):
            load_estimate_config(path)
