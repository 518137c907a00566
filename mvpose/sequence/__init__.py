"""Sequence folders: streaming frames from videos/image folders, and pose tables.

See :func:`open_sequence` (sequence folder), :class:`VideoFrameSource` and
:class:`ImageFolderFrameSource` (per-camera frame streams) and
:func:`read_pose_table` / :func:`write_pose_table` (``groundtruth.csv``,
``poses.csv``).
"""

from mvpose.sequence.camera_names import match_camera_names, normalise_camera_name
from mvpose.sequence.frame_source import (
    ImageFolderFrameSource,
    VideoFrameSource,
    open_frame_source,
)
from mvpose.sequence.pose_table import (
    ANGLE_COLUMNS,
    ESTIMATE_COLUMNS,
    GROUNDTRUTH_COLUMNS,
    KEYPOINT_COLUMNS,
    KEYPOINT_NAMES,
    POSES_COLUMNS,
    ROOT_COLUMNS,
    PoseTable,
    read_pose_table,
    write_pose_table,
)
from mvpose.sequence.sequence_folder import Sequence, SequenceWarning, open_sequence
from mvpose.sequence.sequence_toml import SequenceInfo, read_sequence_toml

__all__ = [
    "ANGLE_COLUMNS",
    "ESTIMATE_COLUMNS",
    "GROUNDTRUTH_COLUMNS",
    "KEYPOINT_COLUMNS",
    "KEYPOINT_NAMES",
    "POSES_COLUMNS",
    "ROOT_COLUMNS",
    "ImageFolderFrameSource",
    "PoseTable",
    "Sequence",
    "SequenceInfo",
    "SequenceWarning",
    "VideoFrameSource",
    "match_camera_names",
    "normalise_camera_name",
    "open_frame_source",
    "open_sequence",
    "read_pose_table",
    "read_sequence_toml",
    "write_pose_table",
]
