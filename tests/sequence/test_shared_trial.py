"""End to end on the real Pose2Sim "Balancing" trial (4 cameras x 100 frames, 60 fps)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from mvpose.sequence import SequenceWarning, open_sequence
from tests.sequence.conftest import SHARED_TRIAL

pytestmark = [
    pytest.mark.slow,
    pytest.mark.shared_data,
    pytest.mark.skipif(
        not (SHARED_TRIAL / "calibration.toml").is_file(),
        reason=f"shared real footage not found at {SHARED_TRIAL} (../shared/data beside the repo)",
    ),
]


def test_stream_whole_trial():
    start = time.perf_counter()
    with pytest.warns(SequenceWarning) as record:
        seq = open_sequence(SHARED_TRIAL)
    messages = [str(w.message) for w in record]
    assert len(messages) == 2
    assert "cam_01 decodes as 1080x1920 but the calibration says 1088x1920" in messages[0]
    assert "cam_02 decodes as 1080x1920 but the calibration says 1088x1920" in messages[1]
    with seq:
        assert seq.camera_names == ["cam_01", "cam_02", "cam_03", "cam_04"]
        assert seq.media_names == ["cam01", "cam02", "cam03", "cam04"]
        assert seq.n_frames == 100 and seq.frame_rate == pytest.approx(60.0)
        sizes = [(1080, 1920), (1080, 1920), (1088, 1920), (1088, 1920)]
        assert [c.size for c in seq.cameras] == sizes
        assert seq.groundtruth_path is None
        assert all(plate is None for plate in seq.background_plates.values())
        count, checksums = 0, []
        for index, images in seq.iter_frames():
            assert index == count
            assert [im.shape[1::-1] for im in images] == sizes
            if index in (0, 57):
                checksums.append([float(im.mean()) for im in images])
            count += 1
        assert count == 100
        again = [float(im.mean()) for im in seq.read_frame(57)]  # random access == streaming
        np.testing.assert_array_equal(again, checksums[1])
    assert time.perf_counter() - start < 40.0
