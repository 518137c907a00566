from __future__ import annotations

from pathlib import Path

import pytest

from tests.sequence.synthetic import build_sequence, write_video

SHARED_TRIAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "pose2sim-balancing"


@pytest.fixture(scope="session")
def video_sequence_dir(tmp_path_factory) -> Path:
    """3 cameras x 12 frames x 64x48 mp4v videos, calibration names cam_0k vs files cam0k."""
    return build_sequence(
        tmp_path_factory.mktemp("video_seq"),
        backgrounds=[(0, "cam01"), (2, "cam_03")],
    )


@pytest.fixture(scope="session")
def image_sequence_dir(tmp_path_factory) -> Path:
    """3 cameras x 12 PNG frames, exact names, frame_rate from sequence.toml."""
    return build_sequence(
        tmp_path_factory.mktemp("image_seq"),
        calib_names=("a", "b", "c"),
        media_names=("a", "b", "c"),
        kind="images",
        sequence_toml='frame_rate = 30.0\nup_axis = "z"\nnotes = "synthetic"\n',
    )


@pytest.fixture(scope="session")
def video_file(tmp_path_factory) -> Path:
    """One 12-frame mp4v video of camera 1."""
    return write_video(tmp_path_factory.mktemp("video") / "cam.mp4", 12, 1)
