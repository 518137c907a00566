"""Subject selection that cannot be stolen (blobs.SubjectTrack) and the frame health record (frame_health)."""

from __future__ import annotations

import json

import numpy as np

from mvpose.preprocess.blobs import BlobCriteria, SubjectTrack, crop_blob, find_blobs, select_subject
from mvpose.preprocess.frame_health import HealthLimits, frame_health
from mvpose.preprocess.volume_carving import VoxelGrid

GRID = VoxelGrid.from_bounds((-3.0, -3.0, 0.0), (3.0, 3.0, 2.2), 0.04)
CRIT = BlobCriteria.for_upper_body()


def _person(occ, xy, half_m=0.15, height_m=1.8):
    lo = np.floor((np.array([xy[0] - half_m, xy[1] - half_m, 0.0]) - GRID.origin) / GRID.voxel_size).astype(int)
    hi = np.ceil((np.array([xy[0] + half_m, xy[1] + half_m, height_m]) - GRID.origin) / GRID.voxel_size).astype(int)
    occ[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] = 1


def _frame(*people):
    occ = np.zeros(GRID.shape, np.uint8)
    for p in people:
        _person(occ, *p)
    return find_blobs(occ, GRID, CRIT)


def test_a_larger_bystander_further_out_is_never_selected():
    track = SubjectTrack(centre_xy=np.zeros(2), gate_m=0.45, criteria=CRIT)
    subject = [0.0, 0.0]
    for f in range(40):
        subject[0] = 0.01 * f  # the subject moves slowly
        bystander = (2.6 - 0.08 * f, 0.6)  # a bigger person walks in from 2.6 m and passes 0.6 m beside
        blobs = _frame((tuple(subject),), (bystander, 0.25, 1.9))
        assert len(blobs) == 2
        chosen = track.select(blobs, GRID)
        assert chosen is not None and np.linalg.norm(chosen.ground_xy - subject) < 0.1, f
        # The old rule (largest blob, then the gate) starts on the bystander.
        if f == 0:
            assert np.linalg.norm(select_subject(blobs).ground_xy - bystander) < 0.1


def test_noise_blobs_and_a_lost_subject_do_not_take_over():
    track = SubjectTrack(centre_xy=np.zeros(2), gate_m=0.45, reacquire_frames=5, criteria=CRIT)
    assert np.linalg.norm(track.select(_frame(((0.0, 0.0),)), GRID).ground_xy) < 0.1
    # The subject vanishes (an occluder, a dropped camera); a bystander stands 2 m away: no subject, not them.
    for _ in range(3):
        assert track.select(_frame(((2.0, 0.0), 0.2)), GRID) is None
    # A small noise blob near the last position is no person-sized candidate of the same height.
    assert track.select(_frame(((2.0, 0.0), 0.2), ((0.1, 0.0), 0.1, 1.8)), GRID) is not None  # gated, consistent
    assert track.lost == 0


def test_a_blob_merged_with_a_passing_object_is_cropped_to_the_subject():
    track = SubjectTrack(centre_xy=np.zeros(2), gate_m=0.45, criteria=CRIT)
    for _ in range(3):
        track.select(_frame(((0.0, 0.0),)), GRID)
    merged = _frame(((0.0, 0.0),), ((0.55, 0.0), 0.45, 1.5))  # an object touching the subject: one blob
    assert len(merged) == 1 and merged[0].mass_m3 > 3 * track.mass
    chosen = track.select(merged, GRID)
    assert chosen.mass_m3 < 0.6 * merged[0].mass_m3
    assert np.linalg.norm(chosen.ground_xy) < 0.15
    same = crop_blob(merged[0], GRID, np.zeros(2), 10.0)
    assert same is merged[0]


def test_the_health_record_flags_noise_and_passes_a_clean_frame():
    clean_masks = [np.zeros((120, 160), np.uint8) for _ in range(3)]
    for m in clean_masks:
        m[40:100, 70:90] = 255
    occ = np.zeros(GRID.shape, np.uint8)
    _person(occ, (0.0, 0.0))
    blobs = find_blobs(occ, GRID, CRIT)
    ok = frame_health(clean_masks, occ, GRID.voxel_size, blobs, blobs[0], camera_names=["a", "b", "c"])
    assert ok.ok and ok.n_blobs == 1 and 0.05 < ok.subject_mass_m3 < 0.3
    rng = np.random.default_rng(0)
    noisy = [np.where(rng.random((120, 160)) < 0.35, 255, 0).astype(np.uint8) for _ in range(3)]
    noisy[2] = None  # a camera without signal is left out
    junk = (rng.random(GRID.shape) < 0.1).astype(np.uint8)
    bad = frame_health(noisy, junk, GRID.voxel_size, blobs, blobs[0], camera_names=["a", "b", "c"])
    assert not bad.ok and len(bad.reasons) == 2
    assert "foreground in the median camera" in bad.reasons[0] and "carved volume" in bad.reasons[1]
    record = json.loads(json.dumps(bad.to_record()))
    assert record["ok"] is False and record["foreground_fraction"][2] is None
    # One camera covered by an object is no failure of the footage; a subject of 3 m³ is.
    covered = [clean_masks[0], clean_masks[1], np.full((120, 160), 255, np.uint8)]
    assert frame_health(covered, occ, GRID.voxel_size, blobs, blobs[0]).ok
    big = frame_health(clean_masks, occ, GRID.voxel_size, blobs, blobs[0], HealthLimits(subject_mass_m3=(0.3, 1.0)))
    assert not big.ok and "subject's blob" in big.reasons[0]
