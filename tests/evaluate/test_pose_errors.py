"""Eq. 7 per frame and per keypoint, the Table 1/2 summaries, and the hypothesis measures behind Figs. 10 and 13."""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.errors import MvposeError
from mvpose.evaluate.pose_errors import (
    ARM_JOINTS,
    SWAPPED_ARM_JOINTS,
    arm_errors_cm,
    best_of_top_k,
    format_frames,
    frame_errors,
    hypothesis_errors_cm,
    keypoint_errors_cm,
    pool_best_of_top_k,
    summarise_errors,
)
from mvpose.sequence.pose_table import PoseTable, write_pose_table


def table(frames, kp, *, person=None, estimate=True, rank=None, source=None) -> PoseTable:
    """A pose table with the given keypoints (N, 8, 3) m; angles and root are not used by the measure."""
    frames = np.asarray(frames, dtype=np.int64)
    kp = np.asarray(kp, dtype=np.float64).reshape(len(frames), 8, 3)
    n = len(frames)
    has = np.isfinite(kp).all(axis=(1, 2))
    extras = {}
    if estimate:
        extras = {
            "log_likelihood": np.where(has, -1.0, np.nan),
            "rank": np.where(has, 0, -1) if rank is None else np.asarray(rank),
            "source": np.where(has, "detection", "") if source is None else np.asarray(source),
        }
    return PoseTable(
        frame=frames,
        time=frames / 20.0,
        person=(np.where(has, 0, -1) if estimate else np.zeros(n, np.int64)) if person is None else np.asarray(person),
        pose=np.full((n, 13), np.nan),
        root=np.full((n, 3), np.nan),
        keypoints=kp,
        **extras,
    )


def random_keypoints(rng, n) -> np.ndarray:
    return rng.normal([0.0, 0.0, 1.2], 0.3, size=(n, 8, 3))


def shifted(kp, cm) -> np.ndarray:
    """Every keypoint of frame i moved by cm[i] centimetres along x: eq. 7 gives exactly cm[i]."""
    out = kp.copy()
    out[..., 0] += np.asarray(cm, dtype=np.float64)[:, None] / 100.0
    return out


def test_eq7_matches_an_explicit_loop_over_keypoints():
    rng = np.random.default_rng(0)
    gt = random_keypoints(rng, 12)
    est = gt + rng.normal(0.0, 0.05, size=gt.shape)
    e = frame_errors(table(range(12), est), table(range(12), gt, estimate=False))
    expected = np.empty(12)
    per_kp = np.empty((12, 8))
    for i in range(12):
        total = 0.0
        for k in range(8):
            d = math.sqrt(sum((est[i, k, a] - gt[i, k, a]) ** 2 for a in range(3)))
            per_kp[i, k] = 100.0 * d
            total += d
        expected[i] = 100.0 * total / 8
    np.testing.assert_allclose(e.error_cm, expected, rtol=1e-12)
    np.testing.assert_allclose(e.keypoint_error_cm, per_kp, rtol=1e-12)
    np.testing.assert_allclose(keypoint_errors_cm(est, gt), per_kp, rtol=1e-12)
    np.testing.assert_array_equal(e.frame, np.arange(12))
    np.testing.assert_allclose(e.time, np.arange(12) / 20.0)
    assert set(e.source) == {"detection"}


def test_mean_std_median_and_fraction_below_10cm_on_known_errors():
    cm = np.array([2.0, 5.0, 8.0, 12.0, 20.0, 9.5])
    gt = random_keypoints(np.random.default_rng(1), len(cm))
    e = frame_errors(table(range(6), shifted(gt, cm)), table(range(6), gt, estimate=False))
    np.testing.assert_allclose(e.error_cm, cm, atol=1e-9)
    s = summarise_errors(e)
    assert s.n_frames == s.n_scored == 6 and s.n_missing == 0
    assert s.mean_cm == pytest.approx(np.mean(cm))
    assert s.std_cm == pytest.approx(np.std(cm))  # population std, ddof = 0
    assert s.median_cm == pytest.approx(np.median(cm))
    assert s.max_cm == pytest.approx(20.0)
    assert s.fraction_below == pytest.approx(4 / 6)
    assert summarise_errors(e, correct_cm=5.0).fraction_below == pytest.approx(1 / 6)  # strictly below
    np.testing.assert_allclose(s.keypoint_mean_cm, [np.mean(cm)] * 8)
    np.testing.assert_allclose(s.keypoint_std_cm, [np.std(cm)] * 8)


def test_per_keypoint_errors_table2():
    gt = random_keypoints(np.random.default_rng(2), 4)
    est = gt.copy()
    moves = np.array([[1, 2, 3, 4, 5, 6, 7, 8], [3, 2, 1, 0, 0, 1, 2, 3], [0] * 8, [8] * 8], dtype=float)
    est[..., 2] += moves / 100.0
    s = summarise_errors(frame_errors(table(range(4), est), table(range(4), gt, estimate=False)))
    np.testing.assert_allclose(s.keypoint_mean_cm, moves.mean(axis=0), atol=1e-9)
    np.testing.assert_allclose(s.keypoint_std_cm, moves.std(axis=0), atol=1e-9)
    assert s.mean_cm == pytest.approx(moves.mean(axis=1).mean())


def test_missing_frames_are_counted_excluded_from_the_mean_and_reported():
    cm = np.arange(1.0, 11.0) * 2.0  # 2, 4, ..., 20
    gt = random_keypoints(np.random.default_rng(3), 10)
    est = shifted(gt, cm)
    est[[3, 7]] = np.nan  # empty rows in poses.csv
    e = frame_errors(table(range(10), est), table(range(10), gt, estimate=False))
    np.testing.assert_array_equal(e.missing_frames, [3, 7])
    assert np.isnan(e.error_cm[[3, 7]]).all() and list(e.source[[3, 7]]) == ["", ""]
    s = summarise_errors(e)
    kept = np.delete(cm, [3, 7])
    assert (s.n_frames, s.n_scored, s.n_missing) == (10, 8, 2)
    assert s.mean_cm == pytest.approx(kept.mean())
    assert s.std_cm == pytest.approx(kept.std())
    assert s.fraction_below == pytest.approx(np.mean(kept < 10.0))  # 2, 4 and 6 cm of the 8 scored
    assert s.fraction_below_of_all == pytest.approx(np.sum(kept < 10.0) / 10)
    assert s.n_by_source == {"detection": 8}
    assert s.to_dict()["n_missing"] == 2


def test_rows_absent_inside_the_range_are_missing_and_frames_outside_are_counted():
    gt = random_keypoints(np.random.default_rng(4), 30)
    frames = np.array([5, 6, 8, 9, 31, 32])  # 7 absent; 31, 32 have no ground truth
    est_kp = np.concatenate([gt[[5, 6, 8, 9]], gt[[0, 1]]])
    e = frame_errors(table(frames, est_kp), table(range(30), gt, estimate=False))
    np.testing.assert_array_equal(e.frame, np.arange(5, 30))  # ground truth within the estimate's range
    np.testing.assert_array_equal(e.frames_without_groundtruth, [31, 32])
    np.testing.assert_array_equal(e.frames_outside_estimate, np.arange(5))
    np.testing.assert_array_equal(e.missing_frames, [7, *range(10, 30)])
    s = summarise_errors(e)
    assert (s.n_scored, s.n_missing, s.n_without_groundtruth, s.n_outside_estimate) == (4, 21, 2, 5)
    assert s.mean_cm == pytest.approx(0.0, abs=1e-12)


def test_subject_is_person_0_and_the_best_ranked_estimate_is_used():
    rng = np.random.default_rng(5)
    gt0, gt1 = random_keypoints(rng, 3), random_keypoints(rng, 3)
    gt = table([0, 0, 1, 1, 2, 2], np.stack([gt0[0], gt1[0], gt0[1], gt1[1], gt0[2], gt1[2]]),
               person=[0, 1, 0, 1, 0, 1], estimate=False)  # fmt: skip
    est_kp = np.stack([shifted(gt0, [3, 3, 3])[0], gt0[0], shifted(gt0, [4, 4, 4])[1], gt0[2]])
    est = table([0, 0, 1, 2], est_kp, rank=[1, 0, 0, 0], person=[0, 0, 0, 0], source=["prediction", "detection"] * 2)
    e = frame_errors(est, gt)
    np.testing.assert_allclose(e.error_cm, [0.0, 4.0, 0.0], atol=1e-9)
    assert list(e.source) == ["detection", "prediction", "detection"]  # frame 0: the rank-0 row
    tie = table([0, 0], est_kp[:2], rank=[0, 0], person=[0, 0])
    with pytest.raises(MvposeError, match="frame 0 has several poses for person 0 with the same rank"):
        frame_errors(tie, gt, estimate_name="out/poses.csv")
    twice = table([1, 1], gt0[:2], estimate=False)
    with pytest.raises(MvposeError, match="frame 1 has several rows for person 0"):
        frame_errors(table([1], gt0[:1]), twice)


def test_no_overlap_partial_rows_and_empty_estimates_are_clear_errors():
    gt = random_keypoints(np.random.default_rng(6), 5)
    no_overlap = r"the frames of out/poses.csv \(100–104\) and of seq/groundtruth.csv \(0–4\) do not overlap"
    with pytest.raises(MvposeError, match=no_overlap):
        frame_errors(
            table(range(100, 105), gt), table(range(5), gt, estimate=False),
            estimate_name="out/poses.csv", groundtruth_name="seq/groundtruth.csv",
        )  # fmt: skip
    partial = gt.copy()
    partial[2, 3, 1] = np.nan
    with pytest.raises(MvposeError, match=r"poses.csv: frame\(s\) 2 give only some of the keypoint columns"):
        frame_errors(table(range(5), partial, person=[0] * 5), table(range(5), gt, estimate=False))
    with pytest.raises(MvposeError, match="holds no rows"):
        frame_errors(table([], np.zeros((0, 8, 3))), table(range(5), gt, estimate=False))
    with pytest.raises(MvposeError, match="no ground truth for person 0"):
        frame_errors(table(range(5), gt), table(range(5), gt, person=[1] * 5, estimate=False))


def test_summaries_over_many_sequences_pool_the_frames():
    rng = np.random.default_rng(7)
    parts, all_cm = [], []
    for n in (4, 9):
        cm = rng.uniform(1.0, 30.0, n)
        gt = random_keypoints(rng, n)
        parts.append(frame_errors(table(range(n), shifted(gt, cm)), table(range(n), gt, estimate=False)))
        all_cm.append(cm)
    s = summarise_errors(parts)
    pooled = np.concatenate(all_cm)
    assert s.n_sequences == 2 and s.n_frames == 13
    assert s.mean_cm == pytest.approx(pooled.mean()) and s.std_cm == pytest.approx(pooled.std())
    assert s.fraction_below == pytest.approx(np.mean(pooled < 10.0))


def test_a_summary_without_scored_frames_is_nan_not_an_error():
    gt = random_keypoints(np.random.default_rng(8), 3)
    s = summarise_errors(frame_errors(table(range(3), np.full_like(gt, np.nan)), table(range(3), gt, estimate=False)))
    assert (s.n_frames, s.n_scored, s.n_missing) == (3, 0, 3)
    assert math.isnan(s.mean_cm) and s.fraction_below_of_all == 0.0
    assert s.to_dict()["mean_cm"] is None


def test_format_frames():
    assert format_frames([0, 1, 2, 5, 7, 8]) == "0–2, 5, 7–8"
    assert format_frames([]) == "none"
    assert format_frames([3]) == "3"


# -- hypotheses.h5: Fig. 13's background and Fig. 10's best of the top K -------------------------------------------


def random_poses(rng, n) -> tuple[np.ndarray, np.ndarray]:
    from mvpose.motion.retarget import ANGLE_BOUNDS

    lo, hi = ANGLE_BOUNDS[:, 0].copy(), ANGLE_BOUNDS[:, 1].copy()
    lo[2], hi[2] = -np.pi, np.pi
    poses = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), size=(n, 13))
    roots = rng.normal([0.0, 0.0, 1.2], 0.2, size=(n, 3))
    return poses, roots


def write_hypotheses(path, frames: dict, stages: dict | None = None) -> None:
    """frames: {frame: (pose, root)}; stages: {frame: {stage: (pose, root)}}; plus an unknown group."""
    with h5py.File(path, "w") as h5:
        for f, (pose, root) in frames.items():
            g = h5.create_group(f"frames/{f:06d}")
            g["pose"], g["root"], g["score"] = pose, root, -np.arange(len(pose), dtype=float)
            for stage, (sp, sr) in (stages or {}).get(f, {}).items():
                g[f"stage_{stage}/pose"], g[f"stage_{stage}/root"] = sp, sr
        h5.create_group("trajectories")["best"] = np.zeros(3)


def groundtruth_of(model, poses, roots) -> PoseTable:
    return table(range(len(poses)), keypoints(model, poses, roots), estimate=False)


def brute_force_error_cm(model, pose, root, gt_kp) -> np.ndarray:
    kp = keypoints(model, pose, root)
    return np.array([100.0 * np.mean([np.linalg.norm(kp[h, k] - gt_kp[k]) for k in range(8)]) for h in range(len(kp))])


def test_hypothesis_errors_are_eq7_per_hypothesis_and_ignore_unknown_groups(tmp_path):
    model = load_body_model()
    rng = np.random.default_rng(9)
    gt_pose, gt_root = random_poses(rng, 3)
    gt = groundtruth_of(model, gt_pose, gt_root)
    hyps = {}
    for f in range(3):
        p, r = random_poses(rng, 5)
        p[0], r[0] = gt_pose[f], gt_root[f]
        hyps[f] = (p, r)
    hyps[7] = random_poses(rng, 2)  # no ground truth: left out
    write_hypotheses(tmp_path / "h.h5", hyps)
    errs = hypothesis_errors_cm(tmp_path / "h.h5", gt, model=model)
    assert list(errs) == [0, 1, 2]
    for f in range(3):
        np.testing.assert_allclose(errs[f], brute_force_error_cm(model, *hyps[f], gt.keypoints[f]), atol=1e-9)
        assert errs[f][0] == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(MvposeError, match="not a readable HDF5 file"):
        (tmp_path / "bad.h5").write_text("not hdf5")
        hypothesis_errors_cm(tmp_path / "bad.h5", gt)


def test_best_of_top_k_and_its_pooling_over_sequences(tmp_path):
    model = load_body_model()
    rng = np.random.default_rng(10)
    parts, brute = [], {}
    for s, n_frames in enumerate((2, 3)):
        gt_pose, gt_root = random_poses(rng, n_frames)
        gt = groundtruth_of(model, gt_pose, gt_root)
        write_pose_table(tmp_path / f"gt{s}.csv", gt)
        names = ("optimisation", "exemplar_verification")
        stages = {f: {st: random_poses(rng, 6) for st in names} for f in range(n_frames)}
        write_hypotheses(tmp_path / f"h{s}.h5", {f: random_poses(rng, 2) for f in range(n_frames)}, stages)
        curves, counts = best_of_top_k(tmp_path / f"h{s}.h5", tmp_path / f"gt{s}.csv", ks=(1, 3, 6), model=model)
        assert list(curves) == ["exemplar_verification", "optimisation"]  # cascade order
        assert counts == {"exemplar_verification": n_frames, "optimisation": n_frames}
        for st in curves:
            for k in (1, 3, 6):
                mins = [brute_force_error_cm(model, *stages[f][st], gt.keypoints[f])[:k].min() for f in range(n_frames)]
                assert curves[st][k] == pytest.approx(np.mean(mins))
                brute.setdefault((st, k), []).extend(mins)
        parts.append((curves, counts))
    pooled, n = pool_best_of_top_k(parts)
    assert n == {"exemplar_verification": 5, "optimisation": 5}
    for (st, k), mins in brute.items():
        assert pooled[st][k] == pytest.approx(np.mean(mins))


# A standing subject facing +x (the left arm at +y), metres, in KEYPOINT_NAMES order.
FRONT = np.array([
    [0.0, 0.0, 1.10], [0.0, 0.0, 1.50],                      # torso centre, head centre
    [0.0, 0.20, 1.35], [0.0, 0.25, 1.10], [0.10, 0.25, 0.90],  # left shoulder, elbow, wrist
    [0.0, -0.20, 1.35], [0.0, -0.25, 1.10], [0.10, -0.25, 0.90],  # right shoulder, elbow, wrist
])  # fmt: skip
#: Moves of the arm joints in the "by hand" estimate (m): 3-4-5 triangles, so the distances are 5, 10, 15, 5, 10, 15 cm.
ARM_MOVES = np.array(
    [[0.03, 0.04, 0], [0.06, 0.08, 0], [0, 0.09, 0.12], [0.04, 0, 0.03], [0, 0.06, 0.08], [0.09, 0, 0.12]]
)


def left_right_swapped(kp) -> np.ndarray:
    out = np.array(kp, dtype=np.float64)
    out[..., ARM_JOINTS, :] = np.asarray(kp)[..., SWAPPED_ARM_JOINTS, :]
    return out


def by_hand_estimate(n: int) -> np.ndarray:
    """FRONT with the arm joints moved by ARM_MOVES and the torso and head centres by 1 m (not scored by "arms")."""
    est = np.repeat(FRONT[None], n, axis=0)
    est[:, list(ARM_JOINTS)] += ARM_MOVES
    est[:, :2, 2] += 1.0
    return est


def test_arm_joints_error_by_hand_and_all_joints_still_eq7():
    gt = table(range(4), np.repeat(FRONT[None], 4, axis=0), estimate=False)
    est = table(range(4), by_hand_estimate(4))
    arms = frame_errors(est, gt, joints="arms")
    # Mean of 5, 10, 15, 5, 10, 15 cm; the torso and head centres, 100 cm off, are not scored.
    np.testing.assert_allclose(arms.error_cm, 10.0)
    everything = frame_errors(est, gt)
    np.testing.assert_allclose(everything.error_cm, (2 * 100.0 + 6 * 10.0) / 8)
    assert arms.joints == "arms" and everything.joints == "all"
    s = summarise_errors(arms)
    assert s.mean_cm == pytest.approx(10.0) and s.keypoint_names[0] == "l_shoulder" and len(s.keypoint_names) == 6
    np.testing.assert_allclose(s.keypoint_mean_cm, [5.0, 10.0, 15.0, 5.0, 10.0, 15.0])
    assert s.to_dict()["keypoint_mean_cm"] == pytest.approx(
        {"l_shoulder": 5.0, "l_elbow": 10.0, "l_wrist": 15.0, "r_shoulder": 5.0, "r_elbow": 10.0, "r_wrist": 15.0}
    )
    assert summarise_errors(everything).mean_cm == pytest.approx(32.5)
    with pytest.raises(MvposeError, match="cannot pool errors over different joint sets"):
        summarise_errors([arms, everything])
    with pytest.raises(MvposeError, match="unknown joint set 'legs'"):
        frame_errors(est, gt, joints="legs")


def test_facing_the_truth_is_100_percent_a_swapped_estimate_0():
    rng = np.random.default_rng(12)
    gt_kp = np.repeat(FRONT[None], 5, axis=0) + rng.normal(0, 0.01, (5, 8, 3))
    gt = table(range(5), gt_kp, estimate=False)
    truth = summarise_errors(frame_errors(table(range(5), gt_kp), gt))
    assert (truth.n_facing_right, truth.n_scored, truth.facing_right_fraction) == (5, 5, 1.0)
    assert truth.arm_mean_cm == pytest.approx(0.0) and truth.facing_text == "5/5"
    swapped = frame_errors(table(range(5), left_right_swapped(gt_kp)), gt, joints="arms")
    s = summarise_errors(swapped)
    assert (s.n_facing_right, s.facing_right_fraction) == (0, 0.0)
    # Exchanged back, the swapped estimate is the truth; as labelled each arm joint is its mirror image's distance.
    assert s.arm_swapped_mean_cm == pytest.approx(0.0, abs=1e-9)
    mirror = 100 * np.linalg.norm(gt_kp[:, SWAPPED_ARM_JOINTS] - gt_kp[:, ARM_JOINTS], axis=-1).mean()
    assert s.arm_mean_cm == pytest.approx(mirror) and s.mean_cm == pytest.approx(mirror)
    # A front/back flip (the body turned 180° about the vertical through the torso centre) shows as a swap.
    turned = gt_kp.copy()
    turned[..., :2] = 2 * gt_kp[:, :1, :2] - gt_kp[..., :2]
    assert summarise_errors(frame_errors(table(range(5), turned), gt)).n_facing_right == 0


def test_facing_counts_only_scored_frames_and_arm_errors_by_hand():
    gt_kp = np.repeat(FRONT[None], 4, axis=0)
    est_kp = by_hand_estimate(4)
    est_kp[1] = left_right_swapped(est_kp[1])
    est_kp[3] = np.nan  # missing: neither right nor wrong
    e = frame_errors(table(range(4), est_kp), table(range(4), gt_kp, estimate=False), joints="arms")
    assert e.facing_right.tolist() == [True, False, True, False]
    s = summarise_errors(e)
    assert (s.n_facing_right, s.n_scored, s.n_missing) == (2, 3, 1) and s.facing_right_fraction == pytest.approx(2 / 3)
    labelled, exchanged = arm_errors_cm(est_kp[0], gt_kp[0])
    assert labelled == pytest.approx(10.0)
    # Exchanged, each estimated arm joint is compared with the other side's truth: 0.4 m apart in y, moved as above.
    other = FRONT[list(SWAPPED_ARM_JOINTS)] + ARM_MOVES[[3, 4, 5, 0, 1, 2]]
    assert exchanged == pytest.approx(100 * np.linalg.norm(other - FRONT[list(ARM_JOINTS)], axis=1).mean())


def test_arms_accepts_ground_truth_without_torso_and_head_centres():
    gt_kp = np.repeat(FRONT[None], 3, axis=0)
    gt_kp[:, :2] = np.nan  # torso and head centres not given
    gt = table(range(3), gt_kp, estimate=False)
    est = table(range(3), by_hand_estimate(3))
    np.testing.assert_allclose(frame_errors(est, gt, joints="arms").error_cm, 10.0)
    with pytest.raises(MvposeError, match=r"give only some of the keypoint columns .*give all 24 values"):
        frame_errors(est, gt)
    half_arm = by_hand_estimate(3)
    half_arm[1, 4] = np.nan
    with pytest.raises(MvposeError, match=r"frame\(s\) 1 give only some .*l_shoulder.*give all 18 values"):
        frame_errors(table(range(3), half_arm, person=[0] * 3), gt, joints="arms")


def test_hypothesis_errors_and_best_of_top_k_on_the_arm_joints(tmp_path):
    model = load_body_model()
    rng = np.random.default_rng(13)
    gt_pose, gt_root = random_poses(rng, 2)
    gt = groundtruth_of(model, gt_pose, gt_root)
    write_pose_table(tmp_path / "gt.csv", gt)
    hyps = {f: random_poses(rng, 4) for f in range(2)}
    stages = {f: {"optimisation": random_poses(rng, 5)} for f in range(2)}
    write_hypotheses(tmp_path / "h.h5", hyps, stages)

    def arm_brute(pose, root, truth):
        kp = keypoints(model, pose, root)
        return np.array(
            [100 * np.mean([np.linalg.norm(kp[h, k] - truth[k]) for k in range(2, 8)]) for h in range(len(kp))]
        )

    errs = hypothesis_errors_cm(tmp_path / "h.h5", gt, model=model, joints="arms")
    for f in range(2):
        np.testing.assert_allclose(errs[f], arm_brute(*hyps[f], gt.keypoints[f]), atol=1e-9)
    curves, counts = best_of_top_k(tmp_path / "h.h5", tmp_path / "gt.csv", ks=(1, 2, 9), model=model, joints="arms")
    assert counts == {"optimisation": 2}
    for k in (1, 2, 9):
        mins = [arm_brute(*stages[f]["optimisation"], gt.keypoints[f])[:k].min() for f in range(2)]
        assert curves["optimisation"][k] == pytest.approx(np.mean(mins))
    everything, _ = best_of_top_k(tmp_path / "h.h5", tmp_path / "gt.csv", ks=(1,), model=model)
    first = [brute_force_error_cm(model, *stages[f]["optimisation"], gt.keypoints[f])[0] for f in range(2)]
    assert everything["optimisation"][1] == pytest.approx(np.mean(first))
