import dataclasses
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.errors import MvposeError
from mvpose.estimate.estimate_config import load_estimate_config
from mvpose.estimate.facing_twins import other_facing
from mvpose.estimate.run_estimate import estimate_sequence
from mvpose.export.c3d_export import read_c3d
from mvpose.sequence.pose_table import read_pose_table

# The tiny library is untrained: the transition model falls back to procedural motion, with a warning.
pytestmark = pytest.mark.filterwarnings("ignore::mvpose.estimate.run_estimate.UntrainedLibraryWarning")

ROOT = Path(__file__).resolve().parents[2]
FAST = ROOT / "configs" / "estimate" / "fast.toml"
SIM = {
    "seed": 11,
    "frame_rate": 20.0,
    "cameras": {"count": 3, "width": 640, "height": 480},
    "effects": {"distractor_people": 1, "lighting_steps": 1},
    "sequences": [{"name": "est", "actor": 2, "outfit": 1, "duration_s": 0.3, "activities": ["raise_both"]}],
}


@pytest.fixture(scope="module")
def setup(tmp_path_factory, tiny_library_path):
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    root = tmp_path_factory.mktemp("est")
    lib = Path(shutil.copy(tiny_library_path, root / "tiny.h5"))
    (seq,) = simulate(simulation_config_from_dict(SIM, "est.toml"), root / "sim")
    config = load_estimate_config(FAST)
    report = estimate_sequence(seq.path, lib, root / "out", config=config)
    return root, lib, seq.path, config, report


def test_results_folder_and_accuracy(setup):
    root, _, seq, _, report = setup
    out = root / "out"
    for name in ("poses.csv", "poses.trc", "poses.json", "poses.bvh", "poses.c3d", "hypotheses.h5", "run.json"):
        assert (out / name).is_file(), name
    est, gt = read_pose_table(out / "poses.csv"), read_pose_table(seq / "groundtruth.csv")
    # The exports carry the same keypoints as poses.csv.
    np.testing.assert_allclose(read_c3d(out / "poses.c3d").marker("RWrist"), est.keypoints[:, 7], atol=1e-6)
    assert len(est) == report.n_frames == 6 and report.n_found == 6
    # Frame 0 has nothing to predict from; later frames may take a prediction or a carried hypothesis.
    assert est.source[0] == "detection" and set(est.source.tolist()) <= {"detection", "prediction"}
    model = load_body_model()
    top10 = []
    with h5py.File(out / "hypotheses.h5") as h5:
        for i, name in enumerate(sorted(h5["frames"])):
            g = h5["frames"][name]
            kp = keypoints(model, g["pose"][:10], g["root"][:10])
            top10.append((np.linalg.norm(kp - gt.keypoints[i], axis=2).mean(axis=1) * 100).min())
    # The best of the top 10 after optimisation is within 10 cm for most frames.
    assert np.mean(np.array(top10) < 10.0) >= 0.8, np.round(top10, 1)
    best = np.linalg.norm(est.keypoints - gt.keypoints, axis=2).mean(axis=1) * 100
    assert np.median(best) < 12.0, np.round(best, 1)
    run = json.loads((out / "run.json").read_text())
    assert run["frames"]["count"] == 6 and set(run["seconds_per_frame_mean_by_stage"]) >= {"matching", "optimisation"}
    assert run["library_leaf_dts"] == "stored"  # the tiny preset stores them: nothing rendered per frame
    # Every frame records the pre-processing's health; this clean simulation flags none.
    assert run["preprocess_health"] == {"n_flagged": 0, "flagged_frames": [], "reasons": {}}
    assert report.flagged_frames == ()
    with h5py.File(out / "hypotheses.h5") as h5:
        records = [json.loads(h5["frames"][name].attrs["preprocess_health"]) for name in sorted(h5["frames"])]
    assert len(records) == 6 and all(r["ok"] and r["reasons"] == [] for r in records)


def test_flagged_frames_reach_run_json(tmp_path):
    from mvpose.estimate.run_estimate import _flagged_frames

    with h5py.File(tmp_path / "h.h5", "w") as h5:
        for f, rec in [(3, {"ok": True, "reasons": []}), (4, {"ok": False, "reasons": ["40 % foreground"]})]:
            h5.require_group("frames").create_group(f"{f:06d}").attrs["preprocess_health"] = json.dumps(rec)
        h5.require_group("frames").create_group("000005")  # a frame written before health records existed
        got = _flagged_frames(h5, [3, 4, 5])
    assert got == {"n_flagged": 1, "flagged_frames": [4], "reasons": {"4": ["40 % foreground"]}}


def test_resume_keeps_finished_frames(setup, tmp_path):
    _, lib, seq, config, _ = setup
    quick = dataclasses.replace(config, cascade=dataclasses.replace(config.cascade, k_pos_ver_rdr_opt=0))
    first = estimate_sequence(seq, lib, tmp_path / "o", config=quick, frames=(0, 2))
    assert first.n_frames == 2
    with pytest.raises(MvposeError, match="--resume"):
        estimate_sequence(seq, lib, tmp_path / "o", config=quick, frames=(0, 3))
    # Other settings than the finished frames': refused, naming what differs.
    other = dataclasses.replace(quick, cascade=dataclasses.replace(quick.cascade, opt_rim_every=3))
    with pytest.raises(MvposeError, match=r"cascade\.opt_rim_every: 10 -> 3"):
        estimate_sequence(seq, lib, tmp_path / "o", config=other, frames=(0, 3), resume=True)
    again = estimate_sequence(seq, lib, tmp_path / "o", config=quick, frames=(0, 3), resume=True)
    assert again.resumed_frames == 2 and again.n_frames == 3
    assert len(read_pose_table(tmp_path / "o" / "poses.csv")) == 3
    # A folder written before settings were recorded resumes, with a warning.
    with h5py.File(tmp_path / "o" / "hypotheses.h5", "a") as h5:
        del h5.attrs["settings"]
    from mvpose.estimate.run_estimate import UncheckedResumeWarning

    with pytest.warns(UncheckedResumeWarning, match="records no settings"):
        estimate_sequence(seq, lib, tmp_path / "o", config=quick, frames=(0, 3), resume=True)


@pytest.mark.parametrize("threadsafe", [True, False])
def test_threads_and_frames_ahead_give_the_same_frames(setup, tmp_path, monkeypatch, threadsafe):
    # -j 2 pre-processes each frame two frames ahead and detects it one frame ahead, on two threads (one
    # frame of pre-processing alone ahead where numba's threading layer is not thread-safe); with a resume
    # in between (the replayed frames are pre-processed again, not detected) the hypotheses are still those of the
    # one-thread run.
    import mvpose.estimate.run_estimate as run_estimate

    monkeypatch.setattr(run_estimate, "parallel_kernels_threadsafe", lambda: threadsafe)
    root, lib, seq, config, _ = setup
    estimate_sequence(seq, lib, tmp_path / "j2", config=config, frames=(0, 2), n_jobs=2)
    report = estimate_sequence(seq, lib, tmp_path / "j2", config=config, frames=(0, 4), n_jobs=2, resume=True)
    assert report.resumed_frames == 2 and report.wall_seconds_per_frame > 0
    with h5py.File(root / "out" / "hypotheses.h5") as one, h5py.File(tmp_path / "j2" / "hypotheses.h5") as two:
        assert sorted(two["frames"]) == sorted(one["frames"])[:4]
        for name in two["frames"]:
            for key in ("pose", "root", "score"):
                np.testing.assert_array_equal(two["frames"][name][key][()], one["frames"][name][key][()])
            assert two["frames"][name].attrs["wall_seconds"] > 0


def test_numbas_threading_layer_is_probed():
    import numba

    from mvpose.estimate.frames_ahead import parallel_kernels_threadsafe

    assert parallel_kernels_threadsafe() == (numba.threading_layer() in ("omp", "tbb"))


def test_estimate_command(setup, tmp_path):
    from mvpose_cli.main import cli

    _, lib, seq, _, _ = setup
    args = [
        "estimate",
        "--seq",
        str(seq),
        "--library",
        str(lib),
        "--out",
        str(tmp_path / "c"),
        "--frames",
        "1:3",
        "--config",
        str(FAST),
    ]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    # fast.toml adapts the body: its first pass over frame 1 (the only calibration frame) starts the main pass.
    assert "2 frames (1 from the body adaptation's first pass), subject found in 2" in result.output
    bad = CliRunner().invoke(cli, [*args[:-4], "--frames", "5:2"])
    assert bad.exit_code == 2 and "need 0 <= A < B" in bad.output


def test_best_of_top_k_per_stage_like_fig10(setup):
    from mvpose.estimate.run_estimate import best_of_top_k_errors

    root, _, seq, _, _ = setup
    errs = best_of_top_k_errors(root / "out" / "hypotheses.h5", seq / "groundtruth.csv", ks=(1, 10, 50))
    # fast.toml runs the arm search after the optimisation.
    assert set(errs) == {"exemplar_verification", "rendering_verification", "optimisation", "arm_search"}
    for stage, per_k in errs.items():
        assert per_k[1] >= per_k[10] >= per_k[50] > 0, (stage, per_k)
    # Verification, optimisation and the arm search improve the best of the top 10.
    assert errs["optimisation"][10] <= errs["exemplar_verification"][10] + 1.0
    assert errs["arm_search"][10] <= errs["optimisation"][10] + 1.0


def test_estimate_command_runs_the_papf_baseline_and_checks_its_options(setup, tmp_path):
    from mvpose_cli.main import cli

    _, _, seq, _, _ = setup
    base = ["estimate", "--seq", str(seq), "--frames", "0:2"]
    result = CliRunner().invoke(cli, [*base, "--out", str(tmp_path / "p"), "--method", "papf"])
    assert result.exit_code == 0, result.output
    est = read_pose_table(tmp_path / "p" / "poses.csv")
    assert len(est) == 2 and set(est.source.tolist()) == {"papf"}
    no_lib = CliRunner().invoke(cli, [*base, "--out", str(tmp_path / "c")])
    assert no_lib.exit_code == 2 and "--library is required" in no_lib.output
    mixed = CliRunner().invoke(cli, [*base, "--out", str(tmp_path / "m"), "--method", "papf", "--mode", "full"])
    assert mixed.exit_code == 2 and "does not apply to papf" in mixed.output


def test_modes_and_temporal_outputs(setup, tmp_path):
    _, lib, seq, config, _ = setup
    quick = dataclasses.replace(config, cascade=dataclasses.replace(config.cascade, k_pos_ver_rdr_opt=1))
    quick = dataclasses.replace(quick, texture=dataclasses.replace(quick.texture, start_frame=2))
    for mode in ("shape-detections", "shape-predictions", "full"):
        out = tmp_path / mode
        cfg = dataclasses.replace(quick, mode=mode)
        report = estimate_sequence(seq, lib, out, config=cfg, frames=(0, 4), texture_figures=True)
        assert report.mode == mode and report.n_found == 4
        for name in ("poses.csv", "poses_online.csv", "poses_single_frame.csv", "poses_online.trc"):
            assert len(read_pose_table(out / name) if name.endswith(".csv") else [1]) > 0
        run = json.loads((out / "run.json").read_text())
        assert run["mode"] == mode and {"temporal_integration", "prediction"} <= set(
            run["seconds_per_frame_mean_by_stage"]
        )
        with h5py.File(out / "hypotheses.h5") as h5:
            n_pred = [int(h5["frames"][f]["source"][()].sum()) for f in sorted(h5["frames"])]
            traj = h5["frames"][sorted(h5["frames"])[-1]]["trajectories"]
            assert traj["nodes"].shape[1] == 4 and np.all(np.diff(traj["scores"][()]) <= 0)
        # Frame 0 has no trajectory to predict from; later frames carry predictions only in that mode.
        assert n_pred[0] == 0
        assert (sum(n_pred[1:]) > 0) == (mode != "shape-detections"), n_pred
        # The texture model is learned from frame start_frame on (after 2 tracked frames) only in mode full.
        with h5py.File(out / "hypotheses.h5") as h5:
            assert ("texture" in h5) == (mode == "full")
            if mode == "full":
                assert h5["texture"].attrs["frame"] == 3
        assert (out / "texture_views.png").is_file() == (out / "texture_progression.png").is_file() == (mode == "full")


def test_detections_only_stops_after_the_single_frame_cascade(setup, tmp_path):
    """--detections-only: poses.* are the best single-frame pose of each frame, the same poses a
    shape-detections run ranks first per frame before its List Viterbi; no temporal stage runs; it resumes."""
    from mvpose_cli.main import cli

    _, lib, seq, config, _ = setup
    quick = dataclasses.replace(config, cascade=dataclasses.replace(config.cascade, k_pos_ver_rdr_opt=1))
    ref = estimate_sequence(seq, lib, tmp_path / "sd", config=dataclasses.replace(quick, mode="shape-detections"),
                            frames=(0, 4))  # fmt: skip
    assert ref.n_found == 4
    out = tmp_path / "single"
    cfg = dataclasses.replace(quick, mode="detections-only")
    estimate_sequence(seq, lib, out, config=cfg, frames=(0, 2))
    report = estimate_sequence(seq, lib, out, config=cfg, frames=(0, 4), resume=True)
    assert report.mode == "detections-only" and report.resumed_frames == 2 and report.n_found == 4
    got, want = read_pose_table(out / "poses.csv"), read_pose_table(tmp_path / "sd" / "poses_single_frame.csv")
    np.testing.assert_array_equal(got.pose, want.pose)
    np.testing.assert_array_equal(got.root, want.root)
    np.testing.assert_array_equal(got.pose, read_pose_table(out / "poses_single_frame.csv").pose)
    assert (out / "poses.trc").is_file() and not (out / "poses_online.csv").exists()
    run = json.loads((out / "run.json").read_text())
    assert run["mode"] == "detections-only"
    assert not {"temporal_integration", "prediction", "texture"} & set(run["seconds_per_frame_mean_by_stage"])
    with h5py.File(out / "hypotheses.h5") as h5:
        assert "texture" not in h5
        for name in sorted(h5["frames"]):
            assert "trajectories" not in h5["frames"][name] and h5["frames"][name]["source"][()].sum() == 0
    # The command line: the flag, and a contradiction refused.
    base = ["estimate", "--seq", str(seq), "--library", str(lib), "--config", str(FAST), "--frames", "0:1"]
    result = CliRunner().invoke(cli, [*base, "--out", str(tmp_path / "cli"), "--detections-only"])
    assert result.exit_code == 0, result.output
    assert "[detections-only]" in result.output and (tmp_path / "cli" / "poses.csv").is_file()
    both = CliRunner().invoke(cli, [*base, "--out", str(tmp_path / "x"), "--detections-only", "--mode", "full"])
    assert both.exit_code == 2 and "contradict" in both.output


def test_detections_are_reused_exactly_and_mismatches_refused(setup, tmp_path):
    root, lib, seq, config, _ = setup
    cfg = dataclasses.replace(config, mode="shape-detections")
    fresh = tmp_path / "fresh"
    estimate_sequence(seq, lib, fresh, config=cfg, frames=(0, 3))
    for jobs in (1, 2):  # with -j 2 the stored detections are read while the frame before finishes
        reused = tmp_path / f"reused{jobs}"
        report = estimate_sequence(
            seq, lib, reused, config=cfg, frames=(0, 3), detections_from=root / "out", n_jobs=jobs
        )
        assert report.stage_seconds["matching"] == 0.0
        a, b = read_pose_table(fresh / "poses.csv"), read_pose_table(reused / "poses.csv")
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-9)
    other = dataclasses.replace(cfg, cascade=dataclasses.replace(cfg.cascade, k_pos_ver_ex=7))
    with pytest.raises(MvposeError, match="other detection settings"):
        estimate_sequence(seq, lib, tmp_path / "bad", config=other, frames=(0, 3), detections_from=root / "out")


def test_start_position_picks_the_subject_and_is_validated(setup, tmp_path):
    _, lib, seq, config, _ = setup
    gt = read_pose_table(seq / "groundtruth.csv")
    quick = dataclasses.replace(config, mode="shape-detections")
    xy = tuple(gt.root[(gt.person == 0) & (gt.frame == 0)][0, :2])
    report = estimate_sequence(seq, lib, tmp_path / "s", config=quick, frames=(0, 1), start_xy=xy)
    assert report.n_found == 1
    with pytest.raises(MvposeError, match="start_xy must be two finite numbers"):
        estimate_sequence(seq, lib, tmp_path / "bad", config=quick, frames=(0, 1), start_xy=(float("nan"), 0.0))


def test_pipeline_takes_its_render_mesh_and_contour_samples_from_the_config(setup):
    from mvpose.estimate.single_frame import SingleFramePipeline
    from mvpose.render.body_mesh import BodyMesh
    from mvpose.sequence.sequence_folder import open_sequence

    _, lib, seq, config, _ = setup
    cas = dataclasses.replace(config.cascade, rdr_mesh_resolution=(6, 9), opt_contour_spacing_px=2.0)
    with open_sequence(seq) as s:
        p = SingleFramePipeline(lib, s, dataclasses.replace(config, cascade=cas))
    assert p.render_mesh.triangles.shape == BodyMesh.from_model(p.model, 6, 9).triangles.shape
    assert p.sampler.spacing == pytest.approx(2.0 / p.library_scale)  # px at the library scale -> m


def test_pipeline_passes_the_exemplar_verification_settings(setup, monkeypatch):
    """[cascade] ex_depth_samples, ex_depth_range_m and ex_search_px reach §3.6.1's search."""
    from mvpose.estimate import exemplar_verification
    from mvpose.estimate.single_frame import SingleFramePipeline
    from mvpose.sequence.sequence_folder import open_sequence

    _, lib, seq, config, _ = setup
    seen = []
    real = exemplar_verification.verify_by_exemplars

    def spy(*args, **kwargs):
        seen.append({k: kwargs[k] for k in ("depth_samples", "depth_range_m", "search_px")})
        return real(*args, **kwargs)

    monkeypatch.setattr(exemplar_verification, "verify_by_exemplars", spy)
    cas = dataclasses.replace(config.cascade, ex_depth_samples=5, ex_depth_range_m=0.25, ex_search_px=1)
    with open_sequence(seq) as s:
        p = SingleFramePipeline(lib, s, dataclasses.replace(config, cascade=cas))
        r = p.process(0, s.read_frame(0))
    assert seen == [{"depth_samples": 5, "depth_range_m": 0.25, "search_px": 1}]
    assert r.found


def _write_stand_in_models(lib: Path) -> None:
    """A ``models`` section in ``lib``: flat matching likelihoods, fitted selection PDFs, a procedural transition."""
    from mvpose.library.build import open_library
    from mvpose.models.matching_likelihoods import MatchingLikelihoods
    from mvpose.models.selection_pdfs import SelectionPdfs
    from mvpose.models.trained_models import TrainedModels, write_models
    from mvpose.models.transition_model import TransitionModel
    from mvpose.motion.procedural import generate_motion

    n_levels, n_bins = len(open_library(lib).exemplar_tree().level_sizes), 4
    flat = np.full((n_levels - 1, n_bins, n_bins), 1.0 / n_bins)
    matching = MatchingLikelihoods(
        1.0, np.full(n_bins, 1.0 / n_bins), np.full(n_bins, 1.0 / n_bins), flat, flat, flat, 0.5,
        np.full(n_levels, 0.5), np.zeros(n_levels), np.ones((n_levels, 3)), path_posterior=np.zeros((5, n_levels)),
    )  # fmt: skip
    rng = np.random.default_rng(0)
    selection = SelectionPdfs.fit(rng.lognormal(0.5, 0.3, 500), rng.normal(8, 1, 500), np.zeros(500, int), 1, 10)
    transition = TransitionModel.fit([generate_motion(seed, 60.0, 20.0) for seed in range(2)], 20.0)
    write_models(lib, TrainedModels(matching, selection, transition, {"by": "test"}))


def test_a_run_opens_the_library_once(setup, tmp_path, monkeypatch):
    # The pipeline, its selection PDFs and the transition model all read the one opened library file.
    from mvpose.library.library_file import LibraryFile

    _, lib, seq, config, _ = setup
    trained = Path(shutil.copy(lib, tmp_path / "trained.h5"))
    _write_stand_in_models(trained)
    opens, h5_opens = [], []
    real_open = LibraryFile.open

    def counting_open(cls, path, **kwargs):
        opens.append(Path(path).resolve())
        return real_open(path, **kwargs)

    class CountingFile(h5py.File):
        def __init__(self, name, *args, **kwargs):
            if isinstance(name, (str, Path)) and Path(name).resolve() == trained.resolve():
                h5_opens.append(name)
            super().__init__(name, *args, **kwargs)

    monkeypatch.setattr(LibraryFile, "open", classmethod(counting_open))
    monkeypatch.setattr(h5py, "File", CountingFile)
    quick = dataclasses.replace(config, cascade=dataclasses.replace(config.cascade, k_pos_ver_rdr_opt=0))
    report = estimate_sequence(seq, trained, tmp_path / "o", config=quick, frames=(0, 2))
    assert report.n_frames == 2
    assert opens == [trained.resolve()]
    assert len(h5_opens) == 1


def test_arm_search_joins_the_cascade_and_keeps_the_estimate(setup, tmp_path):
    """With ``[cascade] arm_search_hypotheses`` (fast.toml: 2) the arm search's candidates join eq. 9's ranking:
    it is timed and counted, its stage is stored for ``mvpose render --stages``, and on this raise-both-arms
    clip the estimate is no worse than the paper's cascade alone (``arm_search_hypotheses = 0``)."""
    root, lib, seq, config, _ = setup
    assert config.cascade.arm_search_hypotheses == 2
    run = json.loads((root / "out" / "run.json").read_text())
    assert run["config"]["cascade"]["arm_search_hypotheses"] == 2
    assert run["counts_mean_by_stage"]["arm_search"] > 0
    assert run["seconds_per_frame_mean_by_stage"]["arm_search"] > 0
    with h5py.File(root / "out" / "hypotheses.h5") as h5:
        assert all("stage_arm_search" in h5["frames"][name] for name in h5["frames"])
        # The search proposes arms, not a facing: the best candidate after it faces as the optimisation's best.
        for name in h5["frames"]:
            g = h5["frames"][name]
            lead, after = g["stage_optimisation"]["pose"][0], g["stage_arm_search"]["pose"][0]
            assert not other_facing(lead, after[None])[0], name
    cas = dataclasses.replace(config.cascade, arm_search_hypotheses=0)
    off = tmp_path / "plain"
    estimate_sequence(seq, lib, off, config=dataclasses.replace(config, cascade=cas))
    plain = json.loads((off / "run.json").read_text())
    assert plain["counts_mean_by_stage"]["arm_search"] == 0
    gt = read_pose_table(seq / "groundtruth.csv")
    err = {}
    for name, folder in (("plain", off), ("arm", root / "out")):
        est = read_pose_table(folder / "poses_single_frame.csv")
        err[name] = float(np.mean(np.linalg.norm(est.keypoints[:, 2:] - gt.keypoints[:, 2:], axis=2)) * 100)
    assert err["arm"] <= err["plain"] + 1.0, err


def test_carried_hypotheses_join_the_next_frames_predictions(setup, tmp_path, monkeypatch):
    """``[temporal] carry_forward``: the best N hypotheses of each frame (detections and predictions), as they
    are, follow the next frame's Kalman/IK predictions; a resumed run carries what an uninterrupted one does."""
    from mvpose.estimate.single_frame import SingleFramePipeline

    _, lib, seq, config, _ = setup
    quick = dataclasses.replace(config, cascade=dataclasses.replace(config.cascade, k_pos_ver_rdr_opt=1))
    cfg = dataclasses.replace(quick, temporal=dataclasses.replace(quick.temporal, carry_forward=3))
    seen: dict[int, tuple] = {}
    results: dict[int, tuple] = {}
    real = SingleFramePipeline.process

    def spy(self, frame, images, **kw):
        seen[frame] = kw.get("predictions")
        r = real(self, frame, images, **kw)
        results[frame] = (r.pose.copy(), r.root.copy(), int((r.source == 1).sum()))
        return r

    monkeypatch.setattr(SingleFramePipeline, "process", spy)
    estimate_sequence(seq, lib, tmp_path / "carry", config=cfg, frames=(0, 4))
    n_pred = round(cfg.temporal.prediction_fraction * cfg.cascade.k_pos_ver_rdr)
    assert seen[0] is None
    for f in (1, 2, 3):
        pose, root = seen[f]
        assert len(pose) == n_pred + 3
        np.testing.assert_array_equal(pose[-3:], results[f - 1][0][:3])
        np.testing.assert_array_equal(root[-3:], results[f - 1][1][:3])
    # Interrupted after frame 1 and resumed: frame 2 gets the same carried hypotheses.
    first = seen[2]
    seen.clear()
    estimate_sequence(seq, lib, tmp_path / "resumed", config=cfg, frames=(0, 2))
    estimate_sequence(seq, lib, tmp_path / "resumed", config=cfg, frames=(0, 4), resume=True)
    np.testing.assert_array_equal(seen[2][0], first[0])
