"""Read and write EasyMocap / OpenCV FileStorage calibrations: ``intri.yml`` + ``extri.yml``.

``intri.yml`` (OpenCV FileStorage YAML)::

    names: [ "01", "02" ]             # camera names, in order
    K_01: !!opencv-matrix 3x3         # intrinsics, pixels
    dist_01: !!opencv-matrix 1x5      # k1 k2 p1 p2 k3 (1x4 also read)
    H_01: 1080                        # optional image height, pixels
    W_01: 1920                        # optional image width, pixels

``extri.yml``::

    names: [ "01", "02" ]
    R_01: !!opencv-matrix 3x1         # Rodrigues vector, world -> camera, radians
    Rot_01: !!opencv-matrix 3x3       # the same rotation as a matrix
    T_01: !!opencv-matrix 3x1         # translation, world -> camera, metres

``Rot_<cam>`` is used when present (it is exact), else ``R_<cam>``; when both
are present they must agree (1e-6).  EasyMocap files often have no ``H``/``W``:
the size then defaults to the one that puts the principal point at the
image centre, ``(round(2 cx + 1), round(2 cy + 1))`` (pixel centres at
integer coordinates), unless ``image_size`` is given; check it against the
videos.  Values are written as float64 (``%.17g``), so write -> read is
exact.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import CalibrationError

#: Largest |Rot - Rodrigues(R)| accepted when a file has both forms.
ROTATION_AGREEMENT = 1e-6


def _open(path: Path, what: str) -> cv2.FileStorage:
    if not path.is_file():
        raise CalibrationError(
            f"{what} file {path} does not exist; an EasyMocap calibration is a pair intri.yml + extri.yml"
        )
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise CalibrationError(f"{path}: not a valid OpenCV FileStorage YAML file ({exc.err}); fix the file") from None
    if not fs.isOpened():
        raise CalibrationError(f"{path}: OpenCV cannot open it as a FileStorage YAML/XML file")
    return fs


def _names(fs: cv2.FileStorage, path: Path) -> list[str]:
    node = fs.getNode("names")
    if node.empty() or not node.isSeq():
        raise CalibrationError(f"{path}: missing key 'names' (a list of camera names); add it")
    names = []
    for i in range(node.size()):
        item = node.at(i)
        if item.isString():
            names.append(item.string())
        elif item.isInt() or item.isReal():
            names.append(str(int(item.real())))
        else:
            raise CalibrationError(f"{path}: entry {i} of 'names' is not a string or a number")
    if not names:
        raise CalibrationError(f"{path}: 'names' is empty; list the cameras")
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise CalibrationError(f"{path}: duplicate camera names {dupes} in 'names'")
    return names


def _matrix(fs: cv2.FileStorage, path: Path, key: str, sizes: tuple[int, ...], required: bool = True):
    node = fs.getNode(key)
    if node.empty():
        if required:
            raise CalibrationError(f"{path}: missing key {key!r}; add it (an !!opencv-matrix)")
        return None
    m = node.mat()
    if m is None:
        raise CalibrationError(f"{path}: key {key!r} is not an !!opencv-matrix")
    m = np.asarray(m, dtype=np.float64)
    if m.size not in sizes:
        raise CalibrationError(f"{path}: key {key!r} has {m.size} values {list(m.shape)}, expected {sizes} values")
    if not np.all(np.isfinite(m)):
        raise CalibrationError(f"{path}: key {key!r} contains nan or inf")
    return m


def _int_key(fs: cv2.FileStorage, path: Path, key: str) -> int | None:
    node = fs.getNode(key)
    if node.empty():
        return None
    value = node.real()
    if not (node.isInt() or node.isReal()) or not float(value).is_integer() or value <= 0:
        raise CalibrationError(f"{path}: key {key!r} must be a positive whole number of pixels")
    return int(value)


def read_yaml_calibration(
    intri_path: str | Path, extri_path: str | Path, *, image_size: tuple[int, int] | None = None
) -> list[PinholeCamera]:
    """Cameras of an EasyMocap ``intri.yml`` + ``extri.yml`` pair, in the order of ``names``.

    ``image_size`` (width, height) is used for cameras without ``W``/``H``.
    Raises :class:`CalibrationError` naming the file and key for a missing
    file or key, a wrong matrix size, cameras missing from the other file or
    disagreeing rotations.
    """
    intri_path, extri_path = Path(intri_path), Path(extri_path)
    fi = _open(intri_path, "intrinsics")
    fe = _open(extri_path, "extrinsics")
    try:
        names = _names(fi, intri_path)
        ext_names = _names(fe, extri_path)
        missing = [n for n in names if n not in ext_names]
        if missing:
            raise CalibrationError(
                f"{extri_path}: cameras {missing} of {intri_path.name} have no extrinsics; add R_/T_ for them"
            )
        cameras = []
        for name in names:
            K = _matrix(fi, intri_path, f"K_{name}", (9,)).reshape(3, 3)
            dist = _matrix(fi, intri_path, f"dist_{name}", (4, 5)).reshape(-1)
            w, h = _int_key(fi, intri_path, f"W_{name}"), _int_key(fi, intri_path, f"H_{name}")
            if w is None or h is None:
                if image_size is not None:
                    w, h = image_size
                else:
                    w, h = round(2.0 * K[0, 2] + 1.0), round(2.0 * K[1, 2] + 1.0)
            rot = _matrix(fe, extri_path, f"Rot_{name}", (9,), required=False)
            rvec = _matrix(fe, extri_path, f"R_{name}", (3,), required=rot is None)
            t = _matrix(fe, extri_path, f"T_{name}", (3,)).reshape(3)
            if rot is not None:
                R = rot.reshape(3, 3)
                if rvec is not None:
                    gap = float(np.max(np.abs(cv2.Rodrigues(rvec.reshape(3, 1))[0] - R)))
                    if gap > ROTATION_AGREEMENT:
                        raise CalibrationError(
                            f"{extri_path}: camera {name!r}: Rot_{name} and R_{name} disagree by {gap:.3g}; "
                            f"remove one of them"
                        )
                try:
                    cam = PinholeCamera(name, (w, h), K, dist, R, t)
                except CalibrationError as exc:
                    raise CalibrationError(f"{intri_path} / {extri_path}: {exc}") from exc
            else:
                try:
                    cam = PinholeCamera.from_rodrigues(name, (w, h), K, dist, rvec.reshape(3), t)
                except CalibrationError as exc:
                    raise CalibrationError(f"{intri_path} / {extri_path}: {exc}") from exc
            cameras.append(cam)
        return cameras
    finally:
        fi.release()
        fe.release()


def _write_names(fs: cv2.FileStorage, names: Sequence[str]) -> None:
    fs.startWriteStruct("names", cv2.FileNode_SEQ)
    for n in names:
        fs.write("", n)
    fs.endWriteStruct()


def write_yaml_calibration(intri_path: str | Path, extri_path: str | Path, cameras: Sequence[PinholeCamera]) -> None:
    """Write cameras as an EasyMocap ``intri.yml`` (K, dist 1x5, W, H) + ``extri.yml`` (R, Rot, T)."""
    cameras = list(cameras)
    if not cameras:
        raise CalibrationError("write_yaml_calibration: no cameras given")
    names = [c.name for c in cameras]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise CalibrationError(f"write_yaml_calibration: duplicate camera names {dupes}")
    bad = [n for n in names if not n or not all(ch.isalnum() or ch in "_-" for ch in n)]
    if bad:
        raise CalibrationError(
            f"write_yaml_calibration: camera names {bad} cannot be FileStorage keys (K_<name>); "
            "use letters, digits, '_' or '-'"
        )
    for cam in cameras:
        arrays = (cam.K, cam.dist, cam.R, cam.t)
        if not all(np.all(np.isfinite(a)) for a in arrays) or not math.isfinite(cam.fx):
            raise CalibrationError(f"write_yaml_calibration: camera {cam.name!r} has non-finite values")
    fi = cv2.FileStorage(str(intri_path), cv2.FILE_STORAGE_WRITE)
    fe = cv2.FileStorage(str(extri_path), cv2.FILE_STORAGE_WRITE)
    try:
        _write_names(fi, names)
        _write_names(fe, names)
        for cam in cameras:
            fi.write(f"K_{cam.name}", np.ascontiguousarray(cam.K, dtype=np.float64))
            fi.write(f"dist_{cam.name}", np.ascontiguousarray(cam.dist.reshape(1, 5), dtype=np.float64))
            fi.write(f"W_{cam.name}", int(cam.width))
            fi.write(f"H_{cam.name}", int(cam.height))
            fe.write(f"R_{cam.name}", np.ascontiguousarray(cam.rvec.reshape(3, 1), dtype=np.float64))
            fe.write(f"Rot_{cam.name}", np.ascontiguousarray(cam.R, dtype=np.float64))
            fe.write(f"T_{cam.name}", np.ascontiguousarray(cam.t.reshape(3, 1), dtype=np.float64))
    finally:
        fi.release()
        fe.release()
