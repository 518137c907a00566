from __future__ import annotations

import pytest

from mvpose.errors import SequenceError
from mvpose.sequence.sequence_toml import SequenceInfo, read_sequence_toml


def test_defaults_and_values(tmp_path):
    path = tmp_path / "sequence.toml"
    path.write_text("")
    assert read_sequence_toml(path) == SequenceInfo()
    path.write_text('frame_rate = 60\nup_axis = "-y"\nfloor_height = -0.25\nnotes = "lab"\n')
    assert read_sequence_toml(path) == SequenceInfo(60.0, "-Y", -0.25, "lab")


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        (
            "framerate = 60",
            r"unknown key\(s\) 'framerate'; allowed keys are frame_rate, up_axis, "
            r"floor_height, notes",
        ),
        ("frame_rate = 0", "'frame_rate' must be > 0"),
        ('frame_rate = "60"', "'frame_rate' must be a finite number"),
        ("frame_rate = nan", "'frame_rate' must be a finite number"),
        ('up_axis = "w"', r"'up_axis' must be one of \+X"),
        ("floor_height = true", "'floor_height' must be a finite number"),
        ("notes = 3", "'notes' must be a string"),
        ("frame_rate = = 3", "TOML syntax error"),
    ],
)
def test_errors_name_file_and_key(tmp_path, text, pattern):
    path = tmp_path / "sequence.toml"
    path.write_text(text)
    with pytest.raises(SequenceError, match=pattern) as info:
        read_sequence_toml(path)
    assert str(path) in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(SequenceError, match="does not exist"):
        read_sequence_toml(tmp_path / "sequence.toml")
