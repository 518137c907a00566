"""Read a calibration in any supported format, chosen by file name.

Supported (:data:`SUPPORTED_FORMATS`):

* Pose2Sim / Anipose / FreeMoCap TOML: ``*.toml``
  (:func:`mvpose.cameras.calibration_toml.read_calibration`);
* Qualisys QTM export: ``*.qca.txt`` or ``*.qca``
  (:func:`mvpose.cameras.calibration_qca.read_qca`);
* EasyMocap / OpenCV FileStorage pair ``intri.yml`` + ``extri.yml``
  (``.yaml`` too): a folder holding both, either file of the pair (the other
  is the file of the same name with ``intri`` <-> ``extri``), or the pair as
  a two-item sequence (:func:`mvpose.cameras.calibration_yaml.read_yaml_calibration`).

A folder without the YAML pair is searched for exactly one ``*.toml`` or
``*.qca.txt`` file (``calibration.toml`` wins when there are several).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import CalibrationError

SUPPORTED_FORMATS: tuple[str, ...] = (
    "Pose2Sim/Anipose TOML (*.toml)",
    "Qualisys QTM export (*.qca.txt)",
    "EasyMocap/OpenCV intri.yml + extri.yml (a folder holding both, or either file)",
)
_YAML_SUFFIXES = (".yml", ".yaml")


def _supported() -> str:
    return "supported formats: " + "; ".join(SUPPORTED_FORMATS)


def calibration_format(path: str | Path) -> str:
    """The format of a calibration file by its name: ``"toml"``, ``"qca"`` or ``"yaml"``."""
    name = Path(path).name.lower()
    if name.endswith(".toml"):
        return "toml"
    if name.endswith(".qca.txt") or name.endswith(".qca"):
        return "qca"
    if name.endswith(_YAML_SUFFIXES) and ("intri" in name or "extri" in name):
        return "yaml"
    raise CalibrationError(f"{path}: unknown calibration format; {_supported()}")


def _yaml_pair(path: Path) -> tuple[Path, Path]:
    name = path.name
    low = name.lower()
    if "intri" in low:
        i = low.index("intri")
        return path, path.with_name(name[:i] + "extri" + name[i + 5 :])
    i = low.index("extri")
    return path.with_name(name[:i] + "intri" + name[i + 5 :]), path


def _folder_yaml(folder: Path) -> tuple[Path, Path] | None:
    for suffix in _YAML_SUFFIXES:
        intri, extri = folder / f"intri{suffix}", folder / f"extri{suffix}"
        if intri.is_file() and extri.is_file():
            return intri, extri
    return None


def _folder_file(folder: Path) -> Path:
    candidates = sorted(
        p for p in folder.iterdir() if p.is_file() and p.name.lower().endswith((".toml", ".qca.txt", ".qca"))
    )
    preferred = [p for p in candidates if p.name == "calibration.toml"]
    if preferred:
        return preferred[0]
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise CalibrationError(f"{folder}: no calibration file found in this folder; {_supported()}")
    raise CalibrationError(
        f"{folder}: several calibration files ({', '.join(p.name for p in candidates)}); give the path of one of them"
    )


def read_any_calibration(path_or_folder: str | Path | Sequence[str | Path]) -> list[PinholeCamera]:
    """Cameras of a calibration file, folder or YAML file pair, dispatched on the file names.

    Raises :class:`CalibrationError` for a missing path or an unknown format
    (the message lists the supported formats), and whatever the reader of
    the format raises for a malformed file.
    """
    if not isinstance(path_or_folder, (str, Path)):
        pair = [Path(p) for p in path_or_folder]
        if len(pair) != 2:
            raise CalibrationError(
                f"a calibration file pair must be (intri.yml, extri.yml), got {len(pair)} paths; {_supported()}"
            )
        from mvpose.cameras.calibration_yaml import read_yaml_calibration

        intri, extri = sorted(pair, key=lambda p: "extri" in p.name.lower())
        return read_yaml_calibration(intri, extri)
    path = Path(path_or_folder)
    if path.is_dir():
        pair = _folder_yaml(path)
        if pair is not None:
            from mvpose.cameras.calibration_yaml import read_yaml_calibration

            return read_yaml_calibration(*pair)
        path = _folder_file(path)
    elif not path.exists():
        raise CalibrationError(f"calibration {path} does not exist; give a calibration file or folder ({_supported()})")
    fmt = calibration_format(path)
    if fmt == "toml":
        from mvpose.cameras.calibration_toml import read_calibration

        return read_calibration(path)
    if fmt == "qca":
        from mvpose.cameras.calibration_qca import read_qca

        return read_qca(path)
    from mvpose.cameras.calibration_yaml import read_yaml_calibration

    return read_yaml_calibration(*_yaml_pair(path))
