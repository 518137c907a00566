"""Qualisys .qca.txt reader: the shared Pose2Sim original against its TOML, synthetic files, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mvpose.cameras.calibration_qca import read_qca
from mvpose.cameras.calibration_toml import read_calibration
from mvpose.errors import CalibrationError
from mvpose.sequence.camera_names import normalise_camera_name
from tests.cameras.camera_factory import random_camera

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "pose2sim-balancing"


def qca_camera_xml(cam, serial: str, model: str = "Miqus Video", extra: str = "", dist_scale: float = 64.0) -> str:
    """A <camera> element for ``cam`` written the way QTM does (independent of the reader)."""
    # Qualisys camera axes: x right, y up, looking along -z; rows of Q are those axes in the world.
    q = np.diag([1.0, -1.0, -1.0]) @ cam.R
    c = [float(v) for v in cam.centre * 1000.0]
    w, h = cam.size
    fov = f'left="0" top="0" right="{w - 1}" bottom="{h - 1}"'
    r = " ".join(f'r{i + 1}{j + 1}="{float(q[i, j])!r}"' for i in range(3) for j in range(3))
    d = [float(v) for v in cam.dist * dist_scale]
    return (
        f'<camera active="1" serial="{serial}" model="{model}" viewrotation="0" {extra}>'
        f"<fov_video {fov}/><fov_video_max {fov}/>"
        f'<transform x="{c[0]!r}" y="{c[1]!r}" z="{c[2]!r}" {r}/>'
        f'<intrinsic focalLengthU="{cam.fx * 64!r}" focalLengthV="{cam.fy * 64!r}" '
        f'centerPointU="{cam.cx * 64!r}" centerPointV="{cam.cy * 64!r}" '
        f'radialDistortion1="{d[0]!r}" radialDistortion2="{d[1]!r}" radialDistortion3="{d[4]!r}" '
        f'tangentalDistortion1="{d[2]!r}" tangentalDistortion2="{d[3]!r}" skew="0"/>'
        "</camera>"
    )


def qca_text(cameras_xml: list[str]) -> str:
    return (
        "<?xml version='1.0' encoding='ASCII'?>\n<calibration type=\"regular\"><cameras>"
        + "".join(cameras_xml)
        + "</cameras></calibration>\n"
    )


def assert_same_camera(a, b, tol=1e-9):
    assert a.size == b.size
    np.testing.assert_allclose(a.K, b.K, rtol=0, atol=tol * 1e3)
    np.testing.assert_allclose(a.dist, b.dist, rtol=0, atol=tol)
    np.testing.assert_allclose(a.R, b.R, rtol=0, atol=tol)
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=tol)


@pytest.mark.shared_data
@pytest.mark.skipif(not (SHARED / "calibration.qca.txt").is_file(), reason="../shared/data/pose2sim-balancing absent")
def test_shared_qca_matches_pose2sim_toml():
    toml = read_calibration(SHARED / "calibration.toml")
    qca = read_qca(SHARED / "calibration.qca.txt")
    assert [c.name for c in qca] == ["cam01", "cam02", "cam03", "cam04"]
    assert [normalise_camera_name(c.name) for c in qca] == [normalise_camera_name(c.name) for c in toml]
    rng = np.random.default_rng(8)
    points = rng.uniform([-1.0, -1.0, 0.0], [1.0, 1.0, 2.0], (500, 3))
    for a, b in zip(toml, qca, strict=True):
        assert_same_camera(a, b, tol=1e-12)
        np.testing.assert_allclose(a.project(points), b.project(points), rtol=0, atol=1e-8)


def test_synthetic_cameras_round_trip(tmp_path):
    rng = np.random.default_rng(81)
    cams = [random_camera(rng, f"c{i}") for i in range(3)]
    path = tmp_path / "calib.qca.txt"
    # Natural order of serials (cam2 before cam10), a marker camera that is skipped.
    xml = [qca_camera_xml(cams[0], "cam10"), qca_camera_xml(cams[1], "cam2", model="none")]
    xml.append(qca_camera_xml(cams[2], "m1", model="Miqus M3"))
    path.write_text(qca_text(xml), encoding="ascii")
    got = read_qca(path)
    assert [c.name for c in got] == ["cam2", "cam10"]
    assert_same_camera(got[0], cams[1])
    assert_same_camera(got[1], cams[0])


def test_camera_looks_at_its_target(tmp_path):
    """Independent of the conversion formulas: the point the camera aims at is in front, near the centre."""
    cam = random_camera(np.random.default_rng(3), "c", distortion=0.0)
    path = tmp_path / "c.qca.txt"
    path.write_text(qca_text([qca_camera_xml(cam, "c")]), encoding="ascii")
    (got,) = read_qca(path)
    np.testing.assert_allclose(got.centre, cam.centre, atol=1e-12)
    target = cam.centre + 4.0 * cam.R[2]  # 4 m along the optical axis
    assert got.depth(target[None])[0] == pytest.approx(4.0)
    np.testing.assert_allclose(got.project(target[None])[0], [cam.cx, cam.cy], atol=1e-9)


def test_distortion_conventions(tmp_path):
    cam = random_camera(np.random.default_rng(5), "c")
    path = tmp_path / "c.qca.txt"
    path.write_text(qca_text([qca_camera_xml(cam, "c", dist_scale=1.0)]), encoding="ascii")
    (raw,) = read_qca(path, pose2sim_distortion=False)
    (p2s,) = read_qca(path)
    np.testing.assert_allclose(raw.dist, cam.dist, atol=1e-15)
    np.testing.assert_allclose(p2s.dist, cam.dist / 64.0, atol=1e-15)


def test_video_resolution_and_binning(tmp_path):
    rng = np.random.default_rng(9)
    cam = random_camera(rng, "c").with_image_size(1920, 1080)
    path = tmp_path / "c.qca.txt"
    path.write_text(qca_text([qca_camera_xml(cam, "c", extra='video_resolution="720p"')]), encoding="ascii")
    (got,) = read_qca(path)
    assert_same_camera(got, cam.scaled(720 / 1080), tol=1e-9)
    path.write_text(qca_text([qca_camera_xml(cam, "c")]), encoding="ascii")
    (binned,) = read_qca(path, binning_factor=2)
    assert binned.size == (960, 540)
    assert binned.fx == pytest.approx(cam.fx / 2)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace('viewrotation="0"', 'viewrotation="90"'), "viewrotation='90' is not supported"),
        (lambda t: t.replace("focalLengthU=", "focalLengthX="), "no attribute 'focalLengthU'"),
        (lambda t: t.replace('skew="0"', 'skew="0.5"'), "skew=0.5"),
        (lambda t: t.replace('model="Miqus Video"', 'model="Miqus M5"'), "no video camera"),
        (lambda t: t.replace('video_resolution="720p"', 'video_resolution="HD"'), "video_resolution='HD'"),
        (lambda t: t.replace("</cameras>", ""), "not a valid Qualisys XML"),
        (
            lambda t: t.replace("<calibration ", "<calib ").replace("</calibration>", "</calib>"),
            "expected <calibration>",
        ),
    ],
)
def test_errors_name_file_and_camera(tmp_path, edit, message):
    cam = random_camera(np.random.default_rng(1), "c").with_image_size(1920, 1080)
    good = qca_text([qca_camera_xml(cam, "camX", extra='video_resolution="720p"')])
    path = tmp_path / "bad.qca.txt"
    path.write_text(edit(good), encoding="ascii")
    with pytest.raises(CalibrationError, match=r"bad\.qca\.txt") as info:
        read_qca(path)
    assert message in str(info.value)


def test_missing_file_and_bad_binning(tmp_path):
    with pytest.raises(CalibrationError, match="does not exist"):
        read_qca(tmp_path / "nope.qca.txt")
    cam = random_camera(np.random.default_rng(2), "c")
    path = tmp_path / "c.qca.txt"
    path.write_text(qca_text([qca_camera_xml(cam, "c")]), encoding="ascii")
    with pytest.raises(CalibrationError, match="binning_factor"):
        read_qca(path, binning_factor=0)
