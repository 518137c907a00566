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
            # Below the 2.0 m of the ghost pillar that the learned plate's fill left where he stands later.
            assert 1.3 <= r.subject.height <= 1.9, (f, r.subject.height)
            assert all(cf is not None and cf.mask.any() for cf in r.cameras)
            positions.append(r.subject.ground_xy)
    positions = np.array(positions)
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    # Continuous (a jump to a bystander or to the ghost is 0.3 m or more) ...
    assert steps.max() < 0.15 and np.median(steps) < 0.01, steps.round(3)
    # ... and on him, not on the ghost: he steps along the beam (x grows) from about 0.25 m before the spot
    # (x = -1.0 m) where he stands for most of the clip; a blob held by the ghost stays at -1.0.
    assert positions[0, 0] < -1.15 and positions[-1, 0] > positions[0, 0] + 0.1, positions.round(2)
