"""Pre-processing on the shared real trial: no plate, bystanders in two views, 4 x 1088x1920 at 60 fps."""

import warnings

import numpy as np
import pytest

from mvpose.preprocess.foreground_features import Preprocessor
from mvpose.sequence import SequenceWarning, open_sequence
from tests.preprocess.conftest import SHARED_TRIAL

pytestmark = [
    pytest.mark.slow,
    pytest.mark.shared_data,
    pytest.mark.skipif(
        not (SHARED_TRIAL / "calibration.toml").is_file(),
        reason=f"shared real footage not found at {SHARED_TRIAL} (../shared/data beside the repo)",
    ),
]


def test_subject_blob_in_every_frame_at_a_plausible_height_and_continuous():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SequenceWarning)  # two videos decode 1080 wide (tested elsewhere)
        seq = open_sequence(SHARED_TRIAL, frames=(0, 20))
    with seq:
        pre = Preprocessor.from_sequence(seq, library_scale=60.0)
        assert pre.background.mode == "two-pass"
        assert pre.background.cameras[0].size == (360, 640)  # processed at a 640-px longest side
        positions = []
        for f, images in seq.iter_frames():
            r = pre.process(f, images)
            assert r.found, f
            assert 1.3 <= r.subject.height <= 2.0
            assert all(cf is not None and cf.mask.any() for cf in r.cameras)
            positions.append(r.subject.ground_xy)
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    assert steps.max() < 0.10, steps.round(3)
