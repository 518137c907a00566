"""Read Qualisys Track Manager calibration exports (``*.qca.txt``, XML).

Layout (one ``<camera>`` per camera under ``<calibration><cameras>``)::

    <camera serial="cam01" model="Miqus Video" viewrotation="0" video_resolution="1080p" ...>
      <fov_video left="0" top="0" right="1087" bottom="1919"/>      <!-- pixels, inclusive -->
      <fov_video_max left="0" top="0" right="1087" bottom="1919"/>  <!-- full sensor -->
      <transform x=".." y=".." z=".." r11=".." ... r33=".."/>      <!-- mm; see below -->
      <intrinsic focalLengthU=".." focalLengthV=".." centerPointU=".." centerPointV=".."
                 radialDistortion1..3=".." tangentalDistortion1..2=".." skew=".."/>
    </camera>

Conversion to :class:`~mvpose.cameras.pinhole.PinholeCamera` (world -> OpenCV
camera, metres, pixels), checked against the Pose2Sim conversion of the
shared ``pose2sim-balancing`` trial (``calibration.toml`` next to the
``.qca.txt``):

* ``x, y, z`` is the camera centre C in the world, millimetres -> C / 1000.
* With ``Q[i, j] = r<i+1><j+1>``, the rows of Q are the Qualisys camera axes
  in world coordinates (Qualisys writes its camera -> world matrix column by
  column).  The Qualisys camera looks along its -z with y up; turning it by
  180 deg about x gives the OpenCV camera (x right, y down, z forward), so
  ``R = diag(1, -1, -1) @ Q`` and ``t = -R @ C``.
* Intrinsics are in sensor sub-pixels, 64 per pixel (``SUBPIXELS_PER_PIXEL``):
  ``fx = focalLengthU / 64``, ``cx = centerPointU / 64 - fov_video.left``
  (same for v / y / top).
* ``video_resolution="720p"`` (or other ``<N>p``) means the video was
  recorded below the sensor's full resolution: K and the size scale by
  ``N / full`` where ``full`` is the short side of ``fov_video_max``, with
  1088 read as 1080 (Miqus Video sensors are 1088 rows for 1080p videos).
  The principal point scales with the pixel-centre convention of
  :meth:`PinholeCamera.scaled`.  ``binning_factor`` divides further, like
  Pose2Sim's option of the same name.
* Distortion: Qualisys's k1, k2, p1, p2 (k3 when non-zero).  Pose2Sim (and
  so every ``calibration.toml`` it converted, the shared one included)
  divides them by 64 as well; ``pose2sim_distortion=True`` (the default)
  does the same so that both routes give the same cameras.  Pass False to
  keep Qualisys's coefficients as written.

Only video cameras are kept (``model`` containing "video", or "none" as in
exported files), sorted by serial in natural order (``cam2`` before
``cam10``); the camera name is the serial.  ``viewrotation`` other than 0
(cameras mounted on their side and rotated in QTM) is not supported.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import CalibrationError

#: Qualisys sensor coordinates are sub-pixels: 64 per image pixel.
SUBPIXELS_PER_PIXEL = 64.0
#: Qualisys camera axes (x right, y up, looking along -z) -> OpenCV axes.
QUALISYS_TO_OPENCV = np.diag([1.0, -1.0, -1.0])

_TRANSFORM_KEYS = ("x", "y", "z", *(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)))
_INTRINSIC_KEYS = (
    "focalLengthU",
    "focalLengthV",
    "centerPointU",
    "centerPointV",
    "radialDistortion1",
    "radialDistortion2",
    "tangentalDistortion1",
    "tangentalDistortion2",
)
_FOV_KEYS = ("left", "top", "right", "bottom")


def _natural_key(name: str) -> list:
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", name)]


def _is_video_camera(cam: ET.Element) -> bool:
    model = cam.get("model", "none").strip().lower()
    return model == "none" or "video" in model


def _attr_float(where: str, elem: ET.Element, key: str, default: float | None = None) -> float:
    text = elem.get(key)
    if text is None:
        if default is not None:
            return default
        raise CalibrationError(f"{where}: <{elem.tag}> has no attribute {key!r}; re-export the calibration from QTM")
    try:
        value = float(text)
    except ValueError:
        raise CalibrationError(f"{where}: <{elem.tag} {key}={text!r}> is not a number") from None
    if not math.isfinite(value):
        raise CalibrationError(f"{where}: <{elem.tag} {key}={text!r}> is not finite")
    return value


def _child(where: str, cam: ET.Element, tag: str) -> ET.Element:
    elem = cam.find(tag)
    if elem is None:
        raise CalibrationError(f"{where}: missing <{tag}> element; re-export the calibration from QTM")
    return elem


def _resolution_scale(where: str, cam: ET.Element, fov_max: tuple[float, ...]) -> float:
    text = cam.get("video_resolution")
    if text is None or text.strip().upper() in ("", "N/A", "NONE"):
        return 1.0
    m = re.fullmatch(r"\s*(\d+)\s*[pP]\s*", text)
    if m is None:
        raise CalibrationError(
            f"{where}: video_resolution={text!r} is not of the form '<rows>p' (e.g. '1080p', '720p')"
        )
    rows = float(m.group(1))
    left, top, right, bottom = fov_max
    full = min(right - left + 1.0, bottom - top + 1.0)
    if full == 1088.0:
        full = 1080.0
    if rows <= 0.0 or rows > full:
        raise CalibrationError(
            f"{where}: video_resolution={text!r} does not fit the sensor ({full:.0f} rows at full resolution)"
        )
    return rows / full


def _camera(path: Path, cam: ET.Element, binning_factor: float, pose2sim_distortion: bool) -> PinholeCamera:
    serial = cam.get("serial")
    if not serial:
        raise CalibrationError(f"{path}: a <camera> has no 'serial' attribute; every camera needs one as its name")
    where = f"{path}: camera {serial!r}"
    rotation = cam.get("viewrotation", "0").strip()
    if rotation not in ("0", "0.0", ""):
        raise CalibrationError(
            f"{where}: viewrotation={rotation!r} is not supported; set the view rotation to 0 in QTM "
            "and re-export, or convert the calibration with Pose2Sim and rotate it there"
        )
    fov_elem = _child(where, cam, "fov_video")
    fov = tuple(_attr_float(where, fov_elem, k) for k in _FOV_KEYS)
    fov_max_elem = cam.find("fov_video_max")
    fov_max = fov if fov_max_elem is None else tuple(_attr_float(where, fov_max_elem, k) for k in _FOV_KEYS)
    left, top, right, bottom = fov
    if right < left or bottom < top:
        raise CalibrationError(
            f"{where}: <fov_video> is empty (left={left}, right={right}, top={top}, bottom={bottom})"
        )

    intr = _child(where, cam, "intrinsic")
    fu, fv, cu, cv, k1, k2, p1, p2 = (_attr_float(where, intr, k) for k in _INTRINSIC_KEYS)
    k3 = _attr_float(where, intr, "radialDistortion3", 0.0)
    skew = _attr_float(where, intr, "skew", 0.0)
    if skew != 0.0:
        raise CalibrationError(f"{where}: skew={skew} is not supported (OpenCV pinhole cameras have no skew)")

    s = _resolution_scale(where, cam, fov_max) / binning_factor
    fx = fu / SUBPIXELS_PER_PIXEL * s
    fy = fv / SUBPIXELS_PER_PIXEL * s
    cx = cu / SUBPIXELS_PER_PIXEL - left
    cy = cv / SUBPIXELS_PER_PIXEL - top
    if s != 1.0:  # pixel centres at integer coordinates, as PinholeCamera.scaled
        cx, cy = s * (cx + 0.5) - 0.5, s * (cy + 0.5) - 0.5
    width = max(1, round((right - left + 1.0) * s))
    height = max(1, round((bottom - top + 1.0) * s))
    dist = np.array([k1, k2, p1, p2, k3])
    if pose2sim_distortion:
        dist = dist / SUBPIXELS_PER_PIXEL / binning_factor
    if dist[4] == 0.0:
        dist = dist[:4]

    tr = _child(where, cam, "transform")
    vals = {k: _attr_float(where, tr, k) for k in _TRANSFORM_KEYS}
    centre = np.array([vals["x"], vals["y"], vals["z"]]) / 1000.0
    q = np.array([[vals[f"r{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)])
    R = QUALISYS_TO_OPENCV @ q
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    try:
        return PinholeCamera(serial, (width, height), K, dist, R, -R @ centre)
    except CalibrationError as exc:
        raise CalibrationError(f"{path}: {exc}") from exc


def read_qca(path: str | Path, *, binning_factor: float = 1.0, pose2sim_distortion: bool = True) -> list[PinholeCamera]:
    """Cameras of a Qualisys ``.qca.txt`` calibration, video cameras only, natural serial order.

    See the module docstring for the conversion.  ``binning_factor`` (>= 1)
    is the pixel binning of the videos (2 when 540p videos use the full
    sensor).  Raises :class:`CalibrationError` naming the file and camera for
    a missing file, malformed XML, missing elements or attributes, a
    non-zero view rotation or skew, or no video camera.
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"Qualisys calibration {path} does not exist; give the path of a QTM .qca.txt export")
    b = float(binning_factor)
    if not (math.isfinite(b) and b >= 1.0):
        raise CalibrationError(f"{path}: binning_factor must be >= 1 (1 = no binning), got {binning_factor!r}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise CalibrationError(f"{path}: not a valid Qualisys XML calibration ({exc}); re-export it from QTM") from None
    if root.tag != "calibration":
        raise CalibrationError(f"{path}: root element is <{root.tag}>, expected <calibration> (a QTM .qca.txt export)")
    cams = root.findall("cameras/camera")
    video = [c for c in cams if _is_video_camera(c)]
    if not video:
        models = sorted({c.get("model", "none") for c in cams})
        raise CalibrationError(
            f"{path}: no video camera found ({len(cams)} camera(s), models {models}); "
            "mvpose needs the calibration of the video cameras"
        )
    cameras = [_camera(path, c, b, pose2sim_distortion) for c in video]
    names = [c.name for c in cameras]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise CalibrationError(f"{path}: duplicate camera serials {dupes}; give each camera a unique serial")
    return sorted(cameras, key=lambda c: _natural_key(c.name))
