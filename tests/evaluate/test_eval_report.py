"""evaluate(): report.md tables with the right numbers, errors.csv, summary.json, plots, labels and clear errors."""

from __future__ import annotations

import csv
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.errors import MvposeError
from mvpose.evaluate.eval_report import EvalCase, evaluate, load_cases_file, read_run_times
from mvpose.sequence.pose_table import PoseTable, read_pose_table, write_pose_table
from tests.evaluate.test_pose_errors import left_right_swapped, random_poses, write_hypotheses

#: Weights of the keypoints' shifts (mean 1): keypoint k of frame i moves by cm[i] * W[k], so eq. 7 is cm[i].
W = np.arange(1, 9) / 4.5
STAGE_SECONDS = {"preprocess": 0.25, "matching": 0.5, "optimisation": 0.25}


def write_sequence(seq_dir: Path, n: int, seed: int, first: int = 0) -> PoseTable:
    """A sequence folder holding only groundtruth.csv (person 0 plus a distractor, person 1)."""
    model = load_body_model()
    pose, root = random_poses(np.random.default_rng(seed), 2 * n)
    frames = np.repeat(np.arange(first, first + n), 2)
    gt = PoseTable(frame=frames, time=frames / 20.0, person=np.tile([0, 1], n), pose=pose, root=root,
                   keypoints=keypoints(model, pose, root))  # fmt: skip
    seq_dir.mkdir(parents=True)
    write_pose_table(seq_dir / "groundtruth.csv", gt)
    return gt


def write_results(pred_dir: Path, gt: PoseTable, cm, *, missing=(), seconds=None, frames_computed=None, seed=0):
    """A results folder whose estimate has eq. 7 error cm[i] in frame i (NaN rows for ``missing``)."""
    subject = gt.person == 0
    frame, kp = gt.frame[subject], gt.keypoints[subject].copy()
    kp[..., 0] += np.asarray(cm, float)[:, None] * W[None, :] / 100.0
    has = ~np.isin(frame, missing)
    kp[~has] = np.nan
    n = len(frame)
    table = PoseTable(
        frame=frame,
        time=frame / 20.0,
        person=np.where(has, 0, -1),
        pose=np.where(has[:, None], gt.pose[subject], np.nan),
        root=np.where(has[:, None], gt.root[subject], np.nan),
        keypoints=kp,
        log_likelihood=np.where(has, -1.0, np.nan),
        rank=np.where(has, 0, -1),
        source=np.where(has, "detection", ""),
    )
    pred_dir.mkdir(parents=True)
    write_pose_table(pred_dir / "poses.csv", table)
    if seconds is not None:
        stages = {k: v * seconds for k, v in STAGE_SECONDS.items()}
        count = n if frames_computed is None else frames_computed
        run = {"sequence": "elsewhere", "frames": {"count": n, "computed": count}, "seconds_per_frame": seconds,
               "seconds_per_frame_mean_by_stage": stages}  # fmt: skip
        (pred_dir / "run.json").write_text(json.dumps(run))
        rng = np.random.default_rng(seed)
        hyps, stages = {}, {}
        for i, f in enumerate(frame):
            p, r = random_poses(rng, 20)
            p[:3] = gt.pose[subject][i] + rng.normal(0, 0.05, (3, 13))
            r[:3] = gt.root[subject][i]
            hyps[int(f)] = (p, r)
            stages[int(f)] = {"exemplar_verification": random_poses(rng, 8), "optimisation": (p[:5], r[:5])}
        write_hypotheses(pred_dir / "hypotheses.h5", hyps, stages)


CM_A_FULL = np.array([2.0, 4.0, 6.0, 8.0, 11.0, 14.0, 3.0, 25.0, 9.0, 1.0])
CM_A_SHAPE = np.array([12.0, 14.0, 16.0, 8.0, 21.0, 9.0, 13.0, 5.0, 19.0, 30.0])
CM_B_FULL = np.array([5.0, 7.0, 9.0, 15.0, 2.0])


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    gt_a = write_sequence(root / "seqA", 10, seed=1)
    gt_b = write_sequence(root / "seqB", 5, seed=2)
    write_results(root / "full_a", gt_a, CM_A_FULL, missing=(4, 7), seconds=2.0, seed=3)
    write_results(root / "shape_a", gt_a, CM_A_SHAPE, seconds=1.0, seed=4)
    write_results(root / "full_b", gt_b, CM_B_FULL, seconds=4.0, seed=5)
    pairs = [(root / "full_a", root / "seqA"), (root / "shape_a", root / "seqA"), (root / "full_b", root / "seqB")]
    report = evaluate(pairs, root / "report", labels=["full", "shape-det", "full"], command_line="mvpose eval --x")
    return root, report


def table1_row(label, cm, n_frames, missing, seconds):
    cm = np.asarray(cm)
    pct = f"{100 * np.mean(cm < 10.0):.1f} %"
    return (f"| {label} | {n_frames} | {len(cm)} | {missing} | {cm.mean():.2f} | {cm.std():.2f} | {np.median(cm):.2f} "
            f"| {pct} | {seconds:.3f} |")  # fmt: skip


def test_report_has_table1_with_the_right_numbers(data):
    root, report = data
    md = (root / "report" / "report.md").read_text()
    full_a = np.delete(CM_A_FULL, [4, 7])
    pooled = np.concatenate([full_a, CM_B_FULL])
    # Time per frame weighted by frames: (2 s * 10 + 4 s * 5) / 15.
    assert table1_row("full", pooled, 15, 2, (2.0 * 10 + 4.0 * 5) / 15) in md
    assert table1_row("shape-det", CM_A_SHAPE, 10, 0, 1.0) in md
    # Per sequence: seqA has both configurations, seqB one.
    seq_a = md[md.index("### seqA") : md.index("### seqB")]
    assert table1_row("full", full_a, 10, 2, 2.0) in seq_a and table1_row("shape-det", CM_A_SHAPE, 10, 0, 1.0) in seq_a
    assert table1_row("full", CM_B_FULL, 5, 0, 4.0) in md[md.index("### seqB") :]
    assert "without an estimate: 4, 7;" in seq_a
    assert "mvpose eval --x" in md
    assert report.overall["full"].mean_cm == pytest.approx(pooled.mean())


def test_report_has_table2_per_keypoint(data):
    root, _ = data
    md = (root / "report" / "report.md").read_text()
    pooled = np.concatenate([np.delete(CM_A_FULL, [4, 7]), CM_B_FULL])
    mean = " | ".join(f"{v:.2f}" for v in pooled.mean() * W)
    std = " | ".join(f"{v:.2f}" for v in pooled.std() * W)
    assert "| Configuration | | Torso ctr. | Head ctr. | L. shoulder | L. elbow | L. wrist | R. shoulder |" in md
    assert f"| full | Avg. pose error | {mean} |" in md
    assert f"| full | Std. dev. | {std} |" in md


def test_report_has_the_stage_times_and_fig10_numbers(data):
    root, report = data
    md = (root / "report" / "report.md").read_text()
    assert "| Configuration | preprocess | matching | optimisation | total |" in md
    w = (2.0 * 10 + 4.0 * 5) / 15
    assert f"| full | {0.25 * w:.3f} | {0.5 * w:.3f} | {0.25 * w:.3f} | {w:.3f} |" in md
    curves, n_frames = report.top_k["full"]
    assert n_frames == {"exemplar_verification": 15, "optimisation": 15}
    per_case = [r.top_k["optimisation"][1] * 10 if r.sequence == "seqA" else r.top_k["optimisation"][1] * 5
                for r in report.cases if r.case.label == "full"]  # fmt: skip
    assert curves["optimisation"][1] == pytest.approx(sum(per_case) / 15)
    cells = " | ".join(f"{curves['optimisation'][k]:.2f}" for k in (1, 10, 50, 100))
    assert f"| full | optimisation | 15 | {cells} |" in md
    assert "](best_of_top_k_full.png)" in md and "](best_of_top_k_shape-det.png)" in md


def test_errors_csv_has_a_row_per_frame(data):
    root, _ = data
    with (root / "report" / "errors.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 25
    a_full = [r for r in rows if r["configuration"] == "full" and r["sequence"] == "seqA"]
    assert [r["status"] for r in a_full].count("missing") == 2
    for r in a_full:
        i = int(r["frame"])
        if i in (4, 7):
            assert r["error_cm"] == "" and r["source"] == ""
        else:
            assert float(r["error_cm"]) == pytest.approx(CM_A_FULL[i])
            assert float(r["l_wrist_cm"]) == pytest.approx(CM_A_FULL[i] * W[4])


def test_summary_json_holds_the_numbers(data):
    root, _ = data
    s = json.loads((root / "report" / "summary.json").read_text())
    full = s["configurations"]["full"]["summary"]
    assert full["n_missing"] == 2 and full["n_scored"] == 13 and full["n_sequences"] == 2
    assert full["std_cm"] == pytest.approx(np.concatenate([np.delete(CM_A_FULL, [4, 7]), CM_B_FULL]).std())
    case = next(c for c in s["cases"] if c["configuration"] == "full" and c["sequence"] == "seqA")
    assert case["missing_frames"] == [4, 7] and case["frames_without_groundtruth"] == []
    assert s["configurations"]["shape-det"]["time_per_frame"]["seconds_per_frame"] == 1.0
    assert set(s["files"]) >= {"report.md", "errors.csv", "summary.json", "pose_error_over_time_seqA.png"}


def test_plots_are_written_and_not_blank(data):
    import matplotlib.image

    root, report = data
    names = ["pose_error_over_time_seqA.png", "pose_error_over_time_seqB.png", "best_of_top_k_full.png",
             "best_of_top_k_shape-det.png"]  # fmt: skip
    for name in names:
        path = root / "report" / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert path.stat().st_size > 10_000, name
        image = matplotlib.image.imread(path)
        assert image.shape[0] > 300 and image[..., :3].std() > 0.05, name
        assert path in report.files
    assert "![seqA: pose error over time](pose_error_over_time_seqA.png)" in (root / "report" / "report.md").read_text()


def test_without_out_dir_nothing_is_written_and_the_table_is_text(data, tmp_path):
    root, _ = data
    report = evaluate([(root / "full_b", root / "seqB")], None)
    assert report.files == [] and report.out_dir is None
    text = report.table_text()
    assert text.splitlines()[0].split()[:3] == ["configuration", "sequence", "frames"]
    assert f"estimate       seqB      5       5       0        {CM_B_FULL.mean():.2f} ± {CM_B_FULL.std():.2f}" in text
    assert report.cases[0].estimated_on == "elsewhere"  # run.json names another sequence


def test_default_labels_and_duplicates(data):
    root, _ = data
    two = evaluate([(root / "full_a", root / "seqA"), (root / "shape_a", root / "seqA")], None)
    assert two.labels == ["full_a", "shape_a"]  # one sequence, several results: the folder names
    one_each = evaluate([(root / "full_a", root / "seqA"), (root / "full_b", root / "seqB")], None)
    assert one_each.labels == ["estimate"] and len(one_each.table_text().splitlines()) == 4  # + pooled row
    with pytest.raises(MvposeError, match="configuration 'x' is given twice for sequence"):
        evaluate([(root / "full_a", root / "seqA", "x"), (root / "shape_a", root / "seqA", "x")], None)
    for bad in ("a=b", "a/b", " "):
        with pytest.raises(MvposeError, match="use a non-empty name without '='"):
            evaluate([EvalCase(root / "full_a", root / "seqA", bad)], None)


def test_a_pose_table_of_the_folder_can_be_scored_instead_of_poses_csv(data, tmp_path):
    root, _ = data
    folder = Path(shutil.copytree(root / "full_a", tmp_path / "full_a"))
    single = folder / "poses_single_frame.csv"
    single.write_text((root / "shape_a" / "poses.csv").read_text())
    report = evaluate([(folder, root / "seqA"), (single, root / "seqA")], tmp_path / "r", plots=False)
    assert report.labels == ["full_a", "poses_single_frame"]
    by_label = {r.case.label: r for r in report.cases}
    assert by_label["poses_single_frame"].summary.mean_cm == pytest.approx(CM_A_SHAPE.mean())
    # run.json and hypotheses.h5 come from beside the table.
    assert by_label["poses_single_frame"].times.seconds_per_frame == 2.0
    # A run that recorded its wall time per frame (stage times overlapping) is reported by it.
    run = json.loads((folder / "run.json").read_text())
    (folder / "run.json").write_text(json.dumps({**run, "wall_seconds_per_frame": 1.5}))
    assert read_run_times(folder).seconds_per_frame == 1.5
    assert by_label["poses_single_frame"].top_k_frames == {"exemplar_verification": 10, "optimisation": 10}


def test_missing_files_and_bad_tables_are_clear_errors(data, tmp_path):
    root, _ = data
    (tmp_path / "empty").mkdir()
    with pytest.raises(MvposeError, match=r"empty holds no poses.csv, so it is not a results folder"):
        evaluate([(tmp_path / "empty", root / "seqA")], None)
    with pytest.raises(MvposeError, match=r"empty holds no groundtruth.csv"):
        evaluate([(root / "full_a", tmp_path / "empty")], None)
    with pytest.raises(MvposeError, match=r"results folder .*nowhere does not exist"):
        evaluate([(tmp_path / "nowhere", root / "seqA")], None)
    bad = tmp_path / "bad"
    bad.mkdir()
    lines = (root / "full_a" / "poses.csv").read_text().splitlines()
    (bad / "poses.csv").write_text("\n".join(line.rsplit(",", 1)[0] for line in lines) + "\n")  # no 'source'
    with pytest.raises(MvposeError, match=r"poses.csv: bad header: missing column\(s\) source"):
        evaluate([(bad, root / "seqA")], None)
    late = write_sequence(tmp_path / "late", 3, seed=9, first=50)
    write_results(tmp_path / "late_out", late, [1.0, 2.0, 3.0])
    with pytest.raises(MvposeError, match=r"\(50–52\) and of .*groundtruth.csv \(0–9\) do not overlap"):
        evaluate([(tmp_path / "late_out", root / "seqA")], None)


def test_cases_file_with_relative_paths(data, tmp_path):
    root, _ = data
    cases = root / "cases.toml"
    cases.write_text(
        '[[case]]\ngt = "seqA"\npred = { full = "full_a", shape-det = "shape_a" }\n'
        '[[case]]\ngt = "seqB"\npred = "full_b"\n'
    )
    loaded = load_cases_file(cases)
    assert loaded == [EvalCase(root / "full_a", root / "seqA", "full"),
                      EvalCase(root / "shape_a", root / "seqA", "shape-det"),
                      EvalCase(root / "full_b", root / "seqB", None)]  # fmt: skip
    report = evaluate(loaded, None)
    assert report.labels == ["full", "shape-det", "estimate"]
    (tmp_path / "bad.toml").write_text('[[case]]\ngt = "seqA"\nprediction = "x"\n')
    with pytest.raises(MvposeError, match=r"bad.toml, case 1: needs keys gt .* unknown key\(s\) prediction"):
        load_cases_file(tmp_path / "bad.toml")
    (tmp_path / "broken.toml").write_text("[[case]\n")
    with pytest.raises(MvposeError, match="not valid TOML"):
        load_cases_file(tmp_path / "broken.toml")


def test_results_without_run_json_or_hypotheses(tmp_path):
    gt = write_sequence(tmp_path / "s", 4, seed=11)
    write_results(tmp_path / "o", gt, [1.0, 2.0, 30.0, 4.0])
    report = evaluate([(tmp_path / "o", tmp_path / "s")], tmp_path / "r", plots=True)
    md = (tmp_path / "r" / "report.md").read_text()
    assert "| estimate | 4 | 4 | 0 | 9.25 |" in md and "| 75.0 % | – |" in md
    assert "No hypotheses.h5 with verification stages" in md and "No run.json with per-stage times" in md
    assert (tmp_path / "r" / "pose_error_over_time_s.png").is_file()  # no background, still a timeline
    assert not list((tmp_path / "r").glob("best_of_top_k_*.png"))
    assert math.isclose(report.overall["estimate"].fraction_below, 0.75)


def test_no_plots_and_missing_matplotlib(data, tmp_path, monkeypatch):
    root, _ = data
    evaluate([(root / "full_b", root / "seqB")], tmp_path / "r", plots=False)
    assert not list((tmp_path / "r").glob("*.png")) and (tmp_path / "r" / "report.md").is_file()
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(MvposeError, match=r"pip install mvpose\[plots\]"):
        evaluate([(root / "full_b", root / "seqB")], tmp_path / "r2")
    assert not (tmp_path / "r2").exists()  # checked before any work


#: The arm joints' mean weight in W: with --joints arms the error of frame i is cm[i] * ARM_W.
ARM_W = W[2:].mean()


def test_arms_scores_only_the_arm_joints_everywhere_and_the_facing(data, tmp_path):
    root, _ = data
    folder = Path(shutil.copytree(root / "full_b", tmp_path / "swapped_b"))
    table = read_pose_table(folder / "poses.csv")
    table.keypoints[:] = left_right_swapped(table.keypoints)
    write_pose_table(folder / "poses.csv", table)
    pairs = [(root / "full_b", root / "seqB", "full"), (folder, root / "seqB", "swapped")]
    report = evaluate(pairs, tmp_path / "r", joints="arms")
    assert report.overall["full"].mean_cm == pytest.approx(CM_B_FULL.mean() * ARM_W)
    assert (report.overall["full"].n_facing_right, report.overall["swapped"].n_facing_right) == (5, 0)
    text = report.table_text()
    assert "mean±std cm (arms)" in text.splitlines()[0] and text.splitlines()[0].endswith("facing right")
    assert text.splitlines()[1].endswith(" 5/5") and text.splitlines()[2].endswith(" 0/5")

    md = (tmp_path / "r" / "report.md").read_text()
    assert md.startswith("# Pose error against ground truth, arm joints only")
    assert "| Mean pose error, 6 arm joints (cm) |" in md and "--joints arms" in md
    arm = CM_B_FULL * ARM_W
    assert f"| full | 5 | 5 | 0 | {arm.mean():.2f} | {arm.std():.2f} | {np.median(arm):.2f} |" in md
    assert "| 5/5 (100.0 %) |" in md and "| 0/5 (0.0 %) |" in md
    assert "| Configuration | | L. shoulder | L. elbow | L. wrist | R. shoulder | R. elbow | R. wrist |" in md
    assert "Torso ctr." not in md and "Head ctr." not in md
    assert f"| full | Avg. pose error | {CM_B_FULL.mean() * W[2]:.2f} |" in md

    with (tmp_path / "r" / "errors.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert "torso_center_cm" not in rows[0] and "head_center_cm" not in rows[0]
    full = [r for r in rows if r["configuration"] == "full"]
    assert {r["joints"] for r in rows} == {"arms"} and [r["facing_right"] for r in full] == ["1"] * 5
    for r, cm in zip(full, CM_B_FULL, strict=True):
        assert float(r["error_cm"]) == pytest.approx(cm * ARM_W) == pytest.approx(float(r["arm_error_cm"]))
        assert float(r["arm_swapped_cm"]) > float(r["arm_error_cm"])
    assert {r["facing_right"] for r in rows if r["configuration"] == "swapped"} == {"0"}

    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["joints"] == "arms" and s["joint_names"][0] == "l_shoulder" and len(s["joint_names"]) == 6
    full_s, swapped_s = (s["configurations"][k]["summary"] for k in ("full", "swapped"))
    assert full_s["joints"] == "arms" and set(full_s["keypoint_mean_cm"]) == set(s["joint_names"])
    assert (full_s["n_facing_right"], full_s["facing_right_fraction"]) == (5, 1.0)
    assert (swapped_s["n_facing_right"], swapped_s["facing_right_fraction"]) == (0, 0.0)
    # The swapped estimate exchanged back is the full one.
    assert swapped_s["arm_swapped_mean_cm"] == pytest.approx(full_s["arm_mean_cm"])
    assert (tmp_path / "r" / "pose_error_over_time_seqB.png").is_file()


def test_all_joints_report_names_eq7_and_still_reports_the_facing(data):
    root, _ = data
    md = (root / "report" / "report.md").read_text()
    assert md.startswith("# Pose error against ground truth (§4, eq. 7)")
    assert "| Mean pose error, 8 keypoints (cm) |" in md and "| Facing right |" in md
    s = json.loads((root / "report" / "summary.json").read_text())
    assert s["joints"] == "all" and s["configurations"]["full"]["summary"]["n_facing_right"] == 13
    with pytest.raises(MvposeError, match="unknown joint set 'legs'"):
        evaluate([(root / "full_b", root / "seqB")], None, joints="legs")
