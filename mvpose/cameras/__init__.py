"""Cameras: pinhole and orthographic models, calibration files, triangulation.

Names are imported lazily (``from mvpose.cameras import PinholeCamera``) so
that importing this package stays cheap.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "PinholeCamera": "mvpose.cameras.pinhole",
    "OrthographicCamera": "mvpose.cameras.orthographic",
    "read_calibration": "mvpose.cameras.calibration_toml",
    "write_calibration": "mvpose.cameras.calibration_toml",
    "read_qca": "mvpose.cameras.calibration_qca",
    "read_yaml_calibration": "mvpose.cameras.calibration_yaml",
    "write_yaml_calibration": "mvpose.cameras.calibration_yaml",
    "read_any_calibration": "mvpose.cameras.calibration_formats",
    "triangulate_point": "mvpose.cameras.triangulation",
    "triangulate_points": "mvpose.cameras.triangulation",
    "TriangulationResult": "mvpose.cameras.triangulation",
    "TriangulationBatch": "mvpose.cameras.triangulation",
    "ray_closest_points": "mvpose.cameras.triangulation",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'mvpose.cameras' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
