import tomllib

import pytest

from mvpose.config.toml_writer import toml_text


def test_round_trip_of_nested_tables_and_arrays():
    data = {
        "seed": 3,
        "rate": 0.1 + 0.2,
        "name": 'a "quoted"\nline',
        "flag": False,
        "sizes": [[1, 2], [3, 4]],
        "cameras": {"count": 3, "fov": 62.5, "inner": {"x": [1.5, -2.0]}},
        "sequences": [{"name": "s1", "activities": ["wave", "turn"]}, {"name": "s2", "activities": []}],
    }
    assert tomllib.loads(toml_text(data)) == data


def test_unsupported_value_is_a_type_error():
    with pytest.raises(TypeError, match="cannot write"):
        toml_text({"x": object()})


def test_numpy_scalars_are_written_as_plain_numbers():
    import numpy as np

    text = toml_text({"a": np.float64(0.25), "b": [np.float64(1.5), np.int64(3)], "c": np.int64(2)})
    assert tomllib.loads(text) == {"a": 0.25, "b": [1.5, 3], "c": 2}
