"""The plain pre-processing where it holds, the robust one where the first frames show it defeated."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mvpose.estimate.estimate_config import ROBUST_SETTINGS, EstimateConfig, PreprocessConfig
from mvpose.estimate.preprocess_choice import RobustPreprocessWarning, choose_preprocessing
from mvpose.sequence.sequence_folder import open_sequence

SCALE = 60.0


def test_the_robust_table_is_the_documented_one():
    plain = PreprocessConfig()
    assert plain.is_plain() and plain.robust_fallback
    robust = plain.robust()
    assert not robust.is_plain()
    assert all(getattr(robust, k) == v for k, v in ROBUST_SETTINGS.items())
    assert robust.h_torso_cm == plain.h_torso_cm  # nothing else changes
    assert not PreprocessConfig(min_region_px=50).is_plain()


def test_clean_footage_keeps_the_plain_settings_and_gives_the_same_features(clean_sequence):
    with open_sequence(clean_sequence) as seq:
        choice = choose_preprocessing(PreprocessConfig(), seq, SCALE)
        assert not choice.switched and choice.config == PreprocessConfig()
        assert choice.probed_frames == (0, 1, 2) and choice.n_implausible == 0
        primed = choice.preprocessor
        assert primed is not None and primed.frames_ahead == (0, 1, 2)
        fresh = PreprocessConfig().preprocessor(seq, SCALE)
        for f, images in seq.iter_frames():
            a, b = primed.process(f, images), fresh.process(f, images)
            for ma, mb in zip(a.segmentation, b.segmentation, strict=True):
                assert np.array_equal(ma, mb), f"frame {f}"
            assert np.array_equal(a.subject.voxels, b.subject.voxels), f"frame {f}"
        assert primed.frames_ahead == ()
    record = choice.to_record()
    assert record["settings"] == "plain" and not record["switched_to_robust"]
    assert record["implausible_probe_frames"] == [] and choice.message() == ""


def test_footage_that_defeats_the_plain_settings_switches_to_the_robust_ones(hard_sequence):
    with open_sequence(hard_sequence) as seq:
        choice = choose_preprocessing(PreprocessConfig(), seq, SCALE)
    assert choice.switched and choice.preprocessor is None
    assert choice.config == PreprocessConfig().robust()
    assert choice.n_implausible >= 2
    record = choice.to_record()
    assert record["settings"] == "robust" and record["reasons"]
    message = choice.message()
    assert "robust_fallback = false" in message and "implausible" in message


def test_no_probe_when_switched_off_already_robust_or_without_plates(hard_sequence):
    with open_sequence(hard_sequence) as seq:
        for config, use_plates in (
            (PreprocessConfig(robust_fallback=False), None),
            (PreprocessConfig(noise_model=True), None),
            (PreprocessConfig(), False),
        ):
            choice = choose_preprocessing(config, seq, SCALE, use_plates=use_plates)
            assert choice.probed_frames == () and not choice.switched and choice.config == config


def test_frames_processed_ahead_must_come_first(clean_sequence):
    with open_sequence(clean_sequence) as seq:
        pre = PreprocessConfig().preprocessor(seq, SCALE)
        pre.process_ahead((f, seq.read_frame(f)) for f in (0, 1))
        with pytest.raises(ValueError, match="pre-processed ahead"):
            pre.process(2, seq.read_frame(2))


@pytest.mark.filterwarnings("ignore::mvpose.estimate.run_estimate.UntrainedLibraryWarning")
def test_the_pipeline_switches_warns_and_the_run_records_it(hard_sequence, tiny_library_path, tmp_path):
    from mvpose.estimate.run_estimate import estimate_sequence

    config = EstimateConfig()
    with pytest.warns(RobustPreprocessWarning, match="robust settings"):
        estimate_sequence(
            hard_sequence, tiny_library_path, tmp_path / "run", config=config, frames=(0, 3), checkpoint_seconds=None
        )
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["preprocess_choice"]["switched_to_robust"]
    assert run["config"]["preprocess"]["noise_model"] is True  # the settings the run used
    assert run["preprocess_choice"]["probed_frames"] == [0, 1, 2]


def test_a_pass_that_starts_later_preprocesses_afresh(clean_sequence, tiny_library_path):
    from mvpose.estimate.single_frame import SingleFramePipeline

    with open_sequence(clean_sequence) as seq:
        pipeline = SingleFramePipeline(tiny_library_path, seq, EstimateConfig())
        assert pipeline.preprocessor.frames_ahead == (0, 1, 2)
        later = pipeline.prepare(5, seq.read_frame(5), detect=False)  # as `mvpose check-objective --frames` may
        fresh = PreprocessConfig().preprocessor(seq, pipeline.library_scale).process(5, seq.read_frame(5))
        assert pipeline.preprocessor.frames_ahead == ()
        for ma, mb in zip(later.features.segmentation, fresh.segmentation, strict=True):
            assert np.array_equal(ma, mb)


def test_a_start_position_reaches_every_frame(clean_sequence, tiny_library_path):
    from mvpose.estimate.single_frame import SingleFramePipeline

    with open_sequence(clean_sequence) as seq:
        pipeline = SingleFramePipeline(tiny_library_path, seq, EstimateConfig())
        pipeline.start_at(seq, (0.5, -0.25))
        # The probe's frames were pre-processed without the prior: they are done again, with it.
        assert pipeline.preprocessor.frames_ahead == ()
        assert np.array_equal(pipeline.preprocessor.prior_xy, [0.5, -0.25])
        assert np.array_equal(pipeline.start_xy, [0.5, -0.25])


def test_only_a_defeated_segmentation_counts_not_the_subjects_size():
    from mvpose.estimate.preprocess_choice import segmentation_defeated
    from mvpose.preprocess.frame_health import FrameHealth, HealthLimits

    lim = HealthLimits()
    clean = FrameHealth((0.02, 0.03, float("nan")), 0.2, 1, 0.01, ("the subject's blob is 0.010 m³",))
    assert not segmentation_defeated(clean, lim)  # a subject entering the view carves little
    assert segmentation_defeated(FrameHealth((0.3, 0.31, 0.2), 0.5, 2, 0.2), lim)  # median camera 30 %
    assert not segmentation_defeated(FrameHealth((0.9, 0.05, 0.04), 0.5, 2, 0.2), lim)  # one camera's view covered
    assert segmentation_defeated(FrameHealth((0.05, 0.05, 0.05), 5.0, 2, 0.2), lim)
    assert segmentation_defeated(FrameHealth((0.05, 0.05, 0.05), 0.5, 21, 0.2), lim)
