"""Simulated detector errors (mvpose.keypoints2d.simulated) and ``mvpose simulate``'s ``[keypoints2d]`` output."""

import csv
import json

import numpy as np
import pytest

from mvpose.cameras.calibration_toml import read_calibration
from mvpose.errors import ConfigError
from mvpose.keypoints2d.openpose_json import map_joints, read_keypoints2d
from mvpose.keypoints2d.simulated import (
    ERRORS_FILE,
    DetectorErrors,
    simulate_detections,
    swap_permutation,
    write_simulated_detections,
)
from mvpose.keypoints2d.skeletons import BLAZEPOSE, BODY_25, JOINTS, LEFT_RIGHT, KeypointError
from mvpose.keypoints2d.synthetic import joints_from_keypoints, project_joints_to_detections
from mvpose.sequence.pose_table import read_pose_table
from mvpose.simulate.sim_config import simulation_config_from_dict
from tests.keypoints2d.rig import keypoints_b, make_cameras

_J = {name: i for i, name in enumerate(JOINTS)}
_IDX = np.array(BLAZEPOSE.joint_indices())
_MIRROR = np.array([_J[LEFT_RIGHT.get(j, next((k for k, v in LEFT_RIGHT.items() if v == j), j))] for j in JOINTS])


def _exact(cams, kp):
    """Per camera the exact projections (F, J, 3) of the joints, c = 1 where seen."""
    joints = joints_from_keypoints(kp)
    return [map_joints(d[:, 0], BLAZEPOSE) for d in project_joints_to_detections(cams, joints, BLAZEPOSE)]


def _residuals(found, exact, clean):
    """Position errors (n, 2) of the joints found in ``clean`` entries (both found and exactly projected)."""
    ok = clean & (found[..., 2] > 0) & (exact[..., 2] > 0)
    return (found[..., :2] - exact[..., :2])[ok]


def test_swap_permutation_exchanges_left_and_right_only():
    perm = swap_permutation(BLAZEPOSE)
    assert perm[11] == 12 and perm[12] == 11 and perm[15] == 16 and perm[23] == 24 and perm[7] == 8
    assert perm[0] == 0 and perm[1] == 1  # the nose and a landmark mvpose does not map stay
    assert sorted(perm.tolist()) == list(range(33))
    perm25 = swap_permutation(BODY_25)
    assert perm25[2] == 5 and perm25[9] == 12 and perm25[17] == 18 and perm25[1] == 1


def test_errors_match_their_settings_over_many_frames():
    cams = make_cameras()
    n = 2000
    kp = keypoints_b(n)[:, None]
    errors = DetectorErrors(noise_px=2.0, noise_correlation=0.6, miss_rate=0.05, empty_rate=0.02, outlier_rate=0.01,
                            swap_rate=0.05, swap_frames=5.0)  # fmt: skip
    dets = simulate_detections(cams, kp, "BLAZEPOSE", errors, rng=np.random.default_rng(4))
    exact = _exact(cams, kp[:, 0])
    swapped = np.concatenate([d.swapped[:, 0] for d in dets])
    empty = np.concatenate([d.empty for d in dets])
    assert swapped.mean() == pytest.approx(0.05, abs=0.02)
    assert empty.mean() == pytest.approx(0.02, abs=0.01)
    # Swaps come in runs (about swap_frames long), as a detector's confusions do.
    runs = [np.diff(np.flatnonzero(np.diff(np.r_[0, d.swapped[:, 0].astype(int), 0])))[::2] for d in dets]
    assert 3.0 < np.mean(np.concatenate(runs)) < 8.0
    res, miss, seen, corr = [], [], [], []
    for d, e in zip(dets, exact, strict=True):
        found = map_joints(d.people[:, 0], BLAZEPOSE)
        clean = ~d.swapped[:, :1] & ~d.empty[:, None] & ~d.outliers[:, 0][:, _IDX]
        r = found[..., :2] - e[..., :2]
        res.append(_residuals(found, e, clean))
        visible = (e[..., 2] > 0) & ~d.empty[:, None] & ~d.swapped[:, :1]
        miss.append(found[..., 2][visible] <= 0)
        seen.append(found[..., 2][visible & (found[..., 2] > 0)])
        both = clean[1:] & clean[:-1] & np.isfinite(r[1:, :, 0]) & np.isfinite(r[:-1, :, 0])
        corr.append(np.corrcoef(r[1:, :, 0][both], r[:-1, :, 0][both])[0, 1])
    res = np.concatenate(res)
    assert np.std(res, axis=0) == pytest.approx([2.0, 2.0], rel=0.1)
    assert np.abs(res).max() < 6 * 2.0  # outliers are the only gross errors
    assert np.mean(corr) == pytest.approx(0.6, abs=0.1)
    assert np.concatenate(miss).mean() == pytest.approx(0.05, abs=0.015)
    conf = np.concatenate(seen)
    assert conf.min() >= 0.05 and np.median(conf) > 0.8
    # Outliers are far off and carry a low confidence.
    d, e = dets[0], exact[0]
    o = d.outliers[:, 0] & ~d.swapped[:, :1]
    assert o.sum() > 20
    kp_exact = np.full_like(d.people[:, 0], np.nan)
    kp_exact[:, list(BLAZEPOSE.joint_indices())] = e
    assert (d.people[:, 0, :, 2][o] <= 0.4).all()
    assert np.median(np.linalg.norm(d.people[:, 0, :, :2][o] - kp_exact[..., :2][o], axis=1)) > 5 * 2.0


def test_swapped_views_hold_the_other_sides_joint_and_a_seed_repeats():
    cams = make_cameras()
    kp = keypoints_b(200)[:, None]
    errors = DetectorErrors(noise_px=0.0, miss_rate=0.0, empty_rate=0.0, outlier_rate=0.0, swap_rate=0.3)
    dets = simulate_detections(cams, kp, "BLAZEPOSE", errors, rng=np.random.default_rng(1))
    again = simulate_detections(cams, kp, "BLAZEPOSE", errors, rng=np.random.default_rng(1))
    exact = _exact(cams, kp[:, 0])
    for d, a, e in zip(dets, again, exact, strict=True):
        np.testing.assert_array_equal(d.people, a.people)
        np.testing.assert_array_equal(d.swapped, a.swapped)
        found = map_joints(d.people[:, 0], BLAZEPOSE)
        s = d.swapped[:, 0]
        assert 0 < s.sum() < len(s)
        ok = (e[..., 2] > 0)[:, :, None]
        np.testing.assert_allclose(np.where(ok, found, 0)[~s][..., :2], np.where(ok, e, 0)[~s][..., :2], atol=1e-9)
        mirrored = e[:, _MIRROR]
        ok_m = (mirrored[..., 2] > 0)[:, :, None]
        np.testing.assert_allclose(
            np.where(ok_m, found, 0)[s][..., :2], np.where(ok_m, mirrored, 0)[s][..., :2], atol=1e-9
        )


def test_blank_views_see_nobody_and_bad_settings_are_refused(tmp_path):
    cams = make_cameras()
    kp = keypoints_b(4)[:, None]
    blank = np.zeros((4, 4), dtype=bool)
    blank[1:3, 2] = True
    dets = simulate_detections(cams, kp, BLAZEPOSE, DetectorErrors(empty_rate=0.0), blank=blank)
    np.testing.assert_array_equal(dets[2].empty, [False, True, True, False])
    root = write_simulated_detections(tmp_path / "k", dets)
    doc = json.loads((root / "cam_03_json" / "cam_03_000000000001_keypoints.json").read_text())
    assert doc["people"] == []
    assert read_keypoints2d(root).camera("cam_03").n_people.tolist() == [1, 0, 0, 1]
    with pytest.raises(KeypointError, match="swap_rate"):
        DetectorErrors(swap_rate=1.0)
    with pytest.raises(KeypointError, match="confidence"):
        DetectorErrors(confidence=(0.9, 0.5))
    with pytest.raises(KeypointError, match=r"\(F, P, 8, 3\)"):
        simulate_detections(cams, kp[:, 0], BLAZEPOSE)
    with pytest.raises(KeypointError, match="blank"):
        simulate_detections(cams, kp, BLAZEPOSE, blank=blank[:2])


SIM = {
    "seed": 3,
    "frame_rate": 20.0,
    "cameras": {"count": 8, "width": 160, "height": 120},
    "effects": {"distractor_people": 0, "train": False, "lighting_steps": 0, "props": False, "textures": False,
                "shadows": False},
    "keypoints2d": {"write": True, "noise_px": 1.5, "swap_rate": 0.2, "swap_frames": 1.0, "outlier_rate": 0.0},
    "sequences": [{"name": "k2d", "duration_s": 1.0, "activities": ["wave_right"], "blackout_cameras": [1],
                   "blackout_s": [0.2, 0.4]}],
}  # fmt: skip


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    from mvpose.simulate.simulator import simulate

    (summary,) = simulate(simulation_config_from_dict(SIM, "k2d.toml"), tmp_path_factory.mktemp("sim"), images=True)
    return summary.path


def test_simulate_writes_detections_near_the_projected_ground_truth(simulated):
    det = read_keypoints2d(simulated / "keypoints2d")
    cams = read_calibration(simulated / "calibration.toml")
    gt = read_pose_table(simulated / "groundtruth.csv")
    assert det.skeleton.name == "BLAZEPOSE" and det.frames.tolist() == list(range(20))
    assert det.camera_names == tuple(c.name for c in cams)
    with (simulated / "keypoints2d" / ERRORS_FILE).open() as fh:
        rows = list(csv.DictReader(fh))
    swapped = {(r["camera"], int(r["frame"])) for r in rows if r["swapped"] == "1"}
    listed = {(r["camera"], int(r["frame"])) for r in rows}
    exact = _exact(cams, gt.keypoints[:, None].reshape(-1, 8, 3))
    res = []
    for cam, e in zip(cams, exact, strict=True):
        found = map_joints(det.camera(cam.name).people[:, 0], BLAZEPOSE)
        clean = np.array([(cam.name, f) in listed and (cam.name, f) not in swapped for f in range(20)])
        res.append(_residuals(found, e, clean[:, None]))
        if cam.name == "cam_2":  # blacked out in frames 4-7: nobody seen
            assert det.camera(cam.name).n_people[4:8].tolist() == [0, 0, 0, 0]
    res = np.concatenate(res)
    assert len(res) > 1000
    assert np.abs(res).max() < 6 * 1.5 and np.std(res) == pytest.approx(1.5, rel=0.2)
    views = len(listed)
    assert len(swapped) / views == pytest.approx(0.2, abs=0.08)


def test_simulate_detections_are_off_by_default_and_checked_before_rendering(tmp_path):
    from mvpose.simulate.simulator import simulate

    cfg = dict(SIM, keypoints2d={"write": True, "confidence": [0.9, 0.5]})
    with pytest.raises(KeypointError, match="confidence"):
        simulate(simulation_config_from_dict(cfg, "k2d.toml"), tmp_path, images=True)
    assert not (tmp_path / "k2d").exists() and not (tmp_path / "k2d.partial").exists()
    with pytest.raises(ConfigError, match="skeleton"):
        simulation_config_from_dict(dict(SIM, keypoints2d={"skeleton": "OPENPOSE"}), "k2d.toml")
    assert not simulation_config_from_dict({k: v for k, v in SIM.items() if k != "keypoints2d"}, "x").keypoints2d.write
