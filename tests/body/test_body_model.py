import numpy as np
import pytest

from mvpose.body.body_model import PART_NAMES, load_body_model
from mvpose.config.schema import read_toml
from mvpose.errors import ConfigError


def test_generic_model_loads_with_documented_shape(body):
    assert body.part_names == PART_NAMES
    assert body.sq_params.shape == (9, 7)
    assert body.sq_params.flags.c_contiguous and not body.sq_params.flags.writeable
    # Left and right arms are the same shape, their centres mirror images.
    np.testing.assert_array_equal(body.sq_params[3:6], body.sq_params[6:9])
    np.testing.assert_array_equal(body.part_centres[3:6] * [1, -1, 1], body.part_centres[6:9])
    assert body.joint_offsets[2, 1] == -body.joint_offsets[3, 1] > 0


def test_fingerprint_changes_with_dimensions(tmp_path, body):
    from importlib import resources

    text = (resources.files("mvpose") / "data" / "body_generic.toml").read_text()
    path = tmp_path / "b.toml"
    path.write_text(text.replace("upper_arm_length = 0.30", "upper_arm_length = 0.31"))
    other = load_body_model(path)
    assert other.fingerprint() != body.fingerprint()
    assert load_body_model().fingerprint() == body.fingerprint()


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("a1 = 0.11", "a1 = 0.11\nwidth = 3", r"\[torso\]|torso: unknown key\(s\) width"),
        ("a1 = 0.11", "a1 = -0.11", r"torso\.a1: -0\.11 m is outside the allowed range"),
        ("e1 = 0.5", "e1 = 'round'", r"torso\.e1: expected a number"),
        ("upper_arm_length = 0.30", "", r"joints\.upper_arm_length: missing required key"),
        ("left_shoulder = [0.0, 0.19, 0.20]", "left_shoulder = [0.19, 0.20]", r"expected 3 values"),
    ],
)
def test_bad_body_files_name_file_and_key(tmp_path, old, new, message):
    from importlib import resources

    text = (resources.files("mvpose") / "data" / "body_generic.toml").read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError, match=message) as info:
        load_body_model(path)
    assert str(path) in str(info.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_body_model(tmp_path / "nope.toml")
    bad = tmp_path / "syntax.toml"
    bad.write_text("a = [1, 2\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        read_toml(bad)
