"""Pre-processing on a simulated complex environment (textured clutter, lossy frames against lossless plates,
a -10 % light step, a bystander, camouflaged capsule body): the robust settings against the plain ones."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvpose.estimate.estimate_config import PreprocessConfig, estimate_config_from_dict
from mvpose.preprocess.blobs import BlobCriteria
from mvpose.preprocess.foreground_features import Preprocessor
from mvpose.sequence.pose_table import read_pose_table
from mvpose.sequence.sequence_folder import open_sequence

ROBUST = {
    "noise_model": True,
    "clip_plates": True,
    "trusted_gain": True,
    "shadow_texture": True,
    "consistent_subject": True,
}


def _run(path, prep: PreprocessConfig):
    gt = read_pose_table(path / "groundtruth.csv")
    out = []
    with open_sequence(path) as seq:
        pre = Preprocessor.from_sequence(
            seq,
            60.0,
            segmentation=prep.segmentation(),
            criteria=BlobCriteria.for_upper_body(),
            consistent_subject=prep.consistent_subject,
            health_limits=prep.health_limits(),
        )
        for f, images in seq.iter_frames():
            ff = pre.process(f, images)
            false = []
            for c, name in enumerate(seq.camera_names):
                truth = cv2.imread(str(path / "truth" / name / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
                moving = cv2.dilate((truth != 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
                false.append(((ff.segmentation[c] != 0) & ~moving).mean())
            root = gt.root[(gt.frame == f) & (gt.person == 0)][0]
            found = ff.subject is not None and np.linalg.norm(ff.subject.ground_xy - root[:2]) < 0.4
            out.append((float(np.mean(false)), found, ff.health))
    return out


def test_the_robust_settings_survive_what_defeats_the_plain_ones(hard_sequence):
    plain = _run(hard_sequence, PreprocessConfig())
    robust = _run(hard_sequence, PreprocessConfig(**ROBUST))
    false_plain = np.mean([r[0] for r in plain])
    false_robust = np.mean([r[0] for r in robust])
    assert false_plain > 0.1  # texture under compression: a speckle over the image
    assert false_robust < 0.03
    assert all(r[1] for r in robust)  # the subject in every frame
    assert all(r[2] is not None and r[2].ok for r in robust)
    assert not all(r[2].ok for r in plain)  # the plain model's frames are flagged


def test_the_preprocess_table_reaches_the_segmentation():
    cfg = estimate_config_from_dict({"preprocess": ROBUST | {"noise_reference": 4.0, "smooth_px": 1.0}}, "x.toml")
    seg = cfg.preprocess.segmentation()
    assert seg.noise_model and seg.clip_plates and seg.trusted_gain and seg.shadow_texture
    assert (seg.noise_reference, seg.smooth_px) == (4.0, 1.0)
    assert cfg.preprocess.health_limits().max_volume_m3 == cfg.preprocess.health_max_volume_m3
    from mvpose.errors import ConfigError

    with pytest.raises(ConfigError, match="noise_reference"):
        estimate_config_from_dict({"preprocess": {"noise_reference": 0.0}}, "x.toml")
