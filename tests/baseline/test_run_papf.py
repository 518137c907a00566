import json
import shutil

import h5py
import numpy as np
import pytest

from mvpose.baseline.papf import DOF_NAMES, PAPFConfig
from mvpose.baseline.run_papf import PAPF_SOURCE, estimate_sequence_papf
from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.errors import MvposeError
from mvpose.export.trc import read_trc
from mvpose.sequence.pose_table import read_pose_table

SIM = {
    "seed": 11,
    "frame_rate": 20.0,
    "cameras": {"count": 3, "width": 320, "height": 240},
    "effects": {"distractor_people": 0, "lighting_steps": 1},
    "sequences": [{"name": "papf", "actor": 2, "outfit": 1, "duration_s": 0.25, "activities": ["raise_both"]}],
}
#: Fewer particles than the paper's 200 keep the resume tests fast; the first test runs the paper's setting.
QUICK = PAPFConfig(particles=40, seed=5)


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """A simulated 5-frame, 3-camera sequence with ground truth (written with mvpose.simulate)."""
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    (summary,) = simulate(simulation_config_from_dict(SIM, "papf.toml"), tmp_path_factory.mktemp("papf-sim"))
    return summary.path


def test_exact_edge_features_are_the_euclidean_distance_to_the_edges():
    from types import SimpleNamespace

    from mvpose.baseline.run_papf import exact_edge_features
    from mvpose.render.edges import distance_transform

    rng = np.random.default_rng(3)
    edges = np.where(rng.random((23, 31)) > 0.95, 255, 0).astype(np.uint8)
    ys, xs = np.nonzero(edges)
    gy, gx = np.mgrid[:23, :31]
    brute = np.sqrt(((gy[..., None] - ys) ** 2 + (gx[..., None] - xs) ** 2).min(axis=-1))
    feat = SimpleNamespace(camera=None, edges=edges, dt=distance_transform(edges), roi=(4, 5, 35, 28))
    out = exact_edge_features(feat)
    assert out.dt.dtype == np.float32 and out.roi == (4, 5, 35, 28)
    np.testing.assert_allclose(out.dt, brute, rtol=1e-6)
    np.testing.assert_allclose(out.dt, feat.dt, atol=1e-5)  # the cascade's DT up to float32 rounding


def test_results_folder_layout_and_accuracy(sequence, tmp_path):
    out = tmp_path / "out"
    report = estimate_sequence_papf(sequence, out, frames=(0, 3))
    for name in ("poses.csv", "poses.trc", "poses.json", "hypotheses.h5", "run.json"):
        assert (out / name).is_file(), name
    assert report.n_frames == 3 and report.n_found == 3 and report.resumed_frames == 0
    est, gt = read_pose_table(out / "poses.csv"), read_pose_table(sequence / "groundtruth.csv")
    assert est.frame.tolist() == [0, 1, 2] and set(est.source.tolist()) == {PAPF_SOURCE}
    assert np.isfinite(est.log_likelihood).all() and (est.rank == 0).all()
    model = load_body_model()
    np.testing.assert_allclose(est.keypoints, keypoints(model, est.pose, est.root))
    err = 100 * np.linalg.norm(est.keypoints - gt.keypoints[:3], axis=2).mean(axis=1)
    assert err.max() < 10.0, np.round(err, 1)  # started at the ground truth, 3 frames of a slow motion
    trc = read_trc(out / "poses.trc")
    assert trc.frame_numbers.tolist() == [1, 2, 3] and np.isfinite(trc.positions).all()
    with h5py.File(out / "hypotheses.h5") as h5:
        assert sorted(h5["frames"]) == ["000000", "000001", "000002"]
        g = h5["frames"]["000001"]
        assert g["pose"].shape == (200, 13) and g["root"].shape == (200, 3) and g["score"].shape == (200,)
        assert np.all(np.diff(g["score"][()]) <= 0)  # ranked, best first, like the cascade's hypotheses
        assert g["weight"][()].sum() == pytest.approx(1.0)
        np.testing.assert_array_equal(g["estimate_pose"][()], est.pose[1])
        assert len(json.loads(g.attrs["betas"])) == 4 and bool(g.attrs["found"])
        assert h5["diffusion_covariance"].shape == (16, 16)
    run = json.loads((out / "run.json").read_text())
    assert run["method"] == "papf" and run["config"]["particles"] == 200 and run["frames"]["count"] == 3
    assert set(run["frame_seconds"]) == {"0", "1", "2"} and run["seconds_per_frame"] > 0
    assert run["library_scale_px_per_m"] == 60.0 and run["diffusion"]["source"].startswith("procedural:")
    assert set(run["diffusion"]["sigma_per_frame"]) == set(DOF_NAMES)
    assert run["initialisation"]["frame"] == 0


def test_resume_reproduces_an_uninterrupted_run(sequence, tmp_path):
    full = estimate_sequence_papf(sequence, tmp_path / "full", config=QUICK, frames=(0, 4))
    first = estimate_sequence_papf(sequence, tmp_path / "part", config=QUICK, frames=(0, 2))
    assert full.n_frames == 4 and first.n_frames == 2
    with pytest.raises(MvposeError, match="--resume"):
        estimate_sequence_papf(sequence, tmp_path / "part", config=QUICK, frames=(0, 4))
    again = estimate_sequence_papf(sequence, tmp_path / "part", config=QUICK, frames=(0, 4), resume=True)
    assert again.resumed_frames == 2 and again.n_frames == 4
    a = read_pose_table(tmp_path / "full" / "poses.csv")
    b = read_pose_table(tmp_path / "part" / "poses.csv")
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.root, b.root)
    with h5py.File(tmp_path / "full" / "hypotheses.h5") as fa, h5py.File(tmp_path / "part" / "hypotheses.h5") as fb:
        np.testing.assert_array_equal(fa["frames/000003/pose"][()], fb["frames/000003/pose"][()])
    # A resumed run must keep its settings.
    with pytest.raises(MvposeError, match=r"other settings than these \(config\.seed: 5 -> 6\)"):
        estimate_sequence_papf(
            sequence, tmp_path / "part", config=PAPFConfig(particles=40, seed=6), frames=(0, 4), resume=True
        )


def test_diffusion_from_a_bvh_take(sequence, tmp_path):
    from mvpose.baseline.papf import diffusion_covariance_from_motion
    from mvpose.motion.bvh import read_bvh, write_bvh
    from mvpose.motion.retarget import retarget_bvh
    from tests.motion.synthetic_bvh import bvh_from_model, roots_on_floor

    model = load_body_model()
    t = np.linspace(0.0, 1.0, 12)[:, None]
    poses = np.radians([90, 90, 0, -5, 0, 20, 20, 0, 30, 20, 20, 0, 30]) + np.radians(40.0) * t * np.sin(3 * t + 1)
    take = tmp_path / "take.bvh"
    write_bvh(bvh_from_model(model, poses, roots_on_floor(model, poses, np.zeros((12, 2)))), take)
    estimate_sequence_papf(sequence, tmp_path / "o", config=QUICK, frames=(0, 1), motion_bvh=take)
    run = json.loads((tmp_path / "o" / "run.json").read_text())
    assert run["diffusion"]["source"].startswith("bvh:") and run["frames"]["found"] == 1
    expected = diffusion_covariance_from_motion([retarget_bvh(read_bvh(take), model)], 20.0)
    np.testing.assert_allclose(run["diffusion"]["covariance"], expected, rtol=1e-12, atol=1e-18)
    stages = run["seconds_per_frame_mean_by_stage"]
    assert sum(stages.values()) == pytest.approx(run["seconds_per_frame"], rel=1e-9)


def test_needs_ground_truth_for_the_first_frame(sequence, tmp_path):
    bare = tmp_path / "bare"
    shutil.copytree(sequence, bare)
    (bare / "groundtruth.csv").unlink()
    with pytest.raises(MvposeError, match=r"no groundtruth\.csv"):
        estimate_sequence_papf(bare, tmp_path / "o", config=QUICK, frames=(0, 2))
    assert not (tmp_path / "o" / "hypotheses.h5").exists()


@pytest.mark.filterwarnings("ignore::mvpose.estimate.run_estimate.UntrainedLibraryWarning")
def test_an_interrupted_run_keeps_its_frames_and_resumes_exactly(sequence, tmp_path, tiny_library_path):
    from mvpose.estimate.run_estimate import estimate_sequence
    from mvpose.export.errors import RunInterrupted

    full = tmp_path / "full"
    estimate_sequence_papf(sequence, full, config=QUICK, frames=(0, 5))

    def ctrl_c(done, total, result):
        if done == 3:
            raise KeyboardInterrupt

    out = tmp_path / "int"
    with pytest.raises(RunInterrupted, match=r"stopped after 3 of 5 frames; .*--resume"):
        estimate_sequence_papf(sequence, out, config=QUICK, frames=(0, 5), progress=ctrl_c)
    assert len(read_pose_table(out / "poses.csv")) == 3
    assert json.loads((out / "run.json").read_text())["complete"] is False
    # Another sequence (the same one with another calibration file) and another first frame are refused.
    other = tmp_path / "other"
    shutil.copytree(sequence, other)
    (other / "calibration.toml").write_text((other / "calibration.toml").read_text() + "\n# moved\n")
    with pytest.raises(MvposeError, match="holds the results of another sequence"):
        estimate_sequence_papf(other, out, config=QUICK, frames=(0, 5), resume=True)
    with pytest.raises(MvposeError, match="holds a run of --method papf"):
        estimate_sequence(sequence, tiny_library_path, out, resume=True)
    report = estimate_sequence_papf(sequence, out, config=QUICK, frames=(0, 5), resume=True)
    assert report.resumed_frames == 3
    for name in ("poses.csv", "poses.trc", "poses.json"):
        assert (full / name).read_bytes() == (out / name).read_bytes(), name
    with h5py.File(full / "hypotheses.h5") as fa, h5py.File(out / "hypotheses.h5") as fb:
        for name in fa["frames"]:
            np.testing.assert_array_equal(fa["frames"][name]["pose"][()], fb["frames"][name]["pose"][()])
