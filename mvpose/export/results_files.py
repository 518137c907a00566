"""The pose files of a results folder (:mod:`mvpose.export.results_folder`), written together from one pose table.

``write_pose_files(out, "poses", table, frame_rate, model)`` writes
``poses.csv`` (the pose table), ``poses.trc`` (Pose2Sim/OpenSim markers),
``poses.json``, ``poses.bvh`` (the upper-body skeleton animated, for
animation tools) and ``poses.c3d`` (the markers in world millimetres, for
biomechanics tools).  The BVH needs at least one estimated frame; without one
it is left out (the other files still record the empty frames).  Each file is written whole or not at
all (:mod:`mvpose.atomic_files`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose.body.body_model import BodyModel
from mvpose.export.bvh_export import write_bvh_export
from mvpose.export.c3d_export import write_c3d
from mvpose.export.json_export import write_poses_json
from mvpose.export.trc import write_trc
from mvpose.sequence.pose_table import PoseTable, write_pose_table

#: Every format ``write_pose_files`` can write, by file suffix.
POSE_FILE_FORMATS: tuple[str, ...] = ("csv", "trc", "json", "bvh", "c3d")


def write_pose_files(
    out_dir: str | Path,
    stem: str,
    table: PoseTable,
    frame_rate: float,
    model: BodyModel,
    formats: tuple[str, ...] = POSE_FILE_FORMATS,
) -> list[Path]:
    """Write ``<stem>.<suffix>`` in ``out_dir`` for each of ``formats``; returns the paths written."""
    unknown = sorted(set(formats) - set(POSE_FILE_FORMATS))
    if unknown:
        raise ValueError(f"unknown pose file formats {unknown}; choose from {', '.join(POSE_FILE_FORMATS)}")
    out = Path(out_dir)
    estimated = bool(len(table)) and bool(np.isfinite(table.keypoints).any())
    written: list[Path] = []
    for suffix in formats:
        path = out / f"{stem}.{suffix}"
        if suffix == "csv":
            write_pose_table(path, table)
        elif suffix == "trc":
            write_trc(path, table, frame_rate)
        elif suffix == "json":
            write_poses_json(path, table, frame_rate=frame_rate)
        elif suffix == "bvh":
            if not estimated:
                continue
            write_bvh_export(path, model, table, frame_rate)
        elif suffix == "c3d":
            if not len(table):
                continue
            write_c3d(path, table, frame_rate)
        written.append(path)
    return written
