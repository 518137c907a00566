"""read_any_calibration: dispatch on file names, folders, YAML pairs; clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mvpose.cameras.calibration_formats import SUPPORTED_FORMATS, calibration_format, read_any_calibration
from mvpose.cameras.calibration_toml import write_calibration
from mvpose.cameras.calibration_yaml import write_yaml_calibration
from mvpose.errors import CalibrationError
from tests.cameras.camera_factory import random_camera
from tests.cameras.test_calibration_qca import qca_camera_xml, qca_text

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "pose2sim-balancing"


@pytest.fixture
def cams():
    rng = np.random.default_rng(808)
    return [random_camera(rng, f"cam{i}") for i in (1, 2)]


def same(a, b, tol=1e-9):
    assert [c.name for c in a] == [c.name for c in b]
    for x, y in zip(a, b, strict=True):
        assert x.size == y.size
        np.testing.assert_allclose(x.K, y.K, atol=tol * 1e3)
        np.testing.assert_allclose(x.R, y.R, atol=tol)
        np.testing.assert_allclose(x.t, y.t, atol=tol)


def test_toml_file_and_folder(tmp_path, cams):
    write_calibration(tmp_path / "calibration.toml", cams)
    same(read_any_calibration(tmp_path / "calibration.toml"), cams)
    same(read_any_calibration(str(tmp_path)), cams)


def test_qca_file_and_folder(tmp_path, cams):
    (tmp_path / "Calib.qca.txt").write_text(qca_text([qca_camera_xml(c, c.name) for c in cams]))
    same(read_any_calibration(tmp_path / "Calib.qca.txt"), cams)
    same(read_any_calibration(tmp_path), cams)


def test_yaml_folder_either_file_and_pair(tmp_path, cams):
    write_yaml_calibration(tmp_path / "intri.yml", tmp_path / "extri.yml", cams)
    same(read_any_calibration(tmp_path), cams, tol=0)
    same(read_any_calibration(tmp_path / "intri.yml"), cams, tol=0)
    same(read_any_calibration(tmp_path / "extri.yml"), cams, tol=0)
    same(read_any_calibration([tmp_path / "extri.yml", tmp_path / "intri.yml"]), cams, tol=0)
    # A named pair such as cam_intri.yaml / cam_extri.yaml.
    write_yaml_calibration(tmp_path / "rig_intri.yaml", tmp_path / "rig_extri.yaml", cams)
    same(read_any_calibration(tmp_path / "rig_extri.yaml"), cams, tol=0)


def test_folder_prefers_calibration_toml(tmp_path, cams):
    write_calibration(tmp_path / "calibration.toml", cams)
    write_calibration(tmp_path / "other.toml", cams[:1])
    assert len(read_any_calibration(tmp_path)) == 2


@pytest.mark.shared_data
@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data/pose2sim-balancing absent")
def test_shared_folder_reads_the_toml():
    cams = read_any_calibration(SHARED)
    assert [c.name for c in cams] == ["cam_01", "cam_02", "cam_03", "cam_04"]


def test_unknown_format_lists_supported(tmp_path):
    path = tmp_path / "cams.json"
    path.write_text("{}")
    with pytest.raises(CalibrationError, match="unknown calibration format") as info:
        read_any_calibration(path)
    for fmt in SUPPORTED_FORMATS:
        assert fmt in str(info.value)
    with pytest.raises(CalibrationError, match="unknown calibration format"):
        calibration_format("calib.yml")  # a YAML that is not an intri/extri file


def test_missing_paths_and_folders(tmp_path, cams):
    with pytest.raises(CalibrationError, match="does not exist"):
        read_any_calibration(tmp_path / "nothing.toml")
    with pytest.raises(CalibrationError, match="no calibration file found"):
        read_any_calibration(tmp_path)
    write_calibration(tmp_path / "a.toml", cams)
    write_calibration(tmp_path / "b.toml", cams)
    with pytest.raises(CalibrationError, match="several calibration files"):
        read_any_calibration(tmp_path)
    with pytest.raises(CalibrationError, match="pair must be"):
        read_any_calibration([tmp_path / "a.toml"])
    write_yaml_calibration(tmp_path / "intri.yml", tmp_path / "extri.yml", cams)
    (tmp_path / "extri.yml").unlink()
    with pytest.raises(CalibrationError, match=r"extri\.yml does not exist"):
        read_any_calibration(tmp_path / "intri.yml")
