"""Body-shape adaptation (mvpose.estimate.body_adaptation): the scaled body, its TOML, the fit on a synthetic rig,
the [body_adaptation] configuration, and ``mvpose estimate`` with an adapted or a given body (resume included)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import forward_kinematics, keypoints
from mvpose.errors import ConfigError, MvposeError
from mvpose.estimate import body_adaptation as ba
from mvpose.estimate.estimate_config import (
    BodyAdaptationConfig,
    CascadeConfig,
    estimate_config_from_dict,
    load_estimate_config,
)
from mvpose.estimate.rendering_verification import edge_features_from_mask
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.rasterize import render_silhouette
from mvpose.sequence.pose_table import read_pose_table
from mvpose.train.matching_likelihoods import look_at_camera

pytestmark = pytest.mark.filterwarnings("ignore::mvpose.estimate.run_estimate.UntrainedLibraryWarning")

ROOT = Path(__file__).resolve().parents[2]
FAST = ROOT / "configs" / "estimate" / "fast.toml"
GENERIC = load_body_model()


def _shoulder_distance(kp):
    return float(np.linalg.norm(kp[..., 2, :] - kp[..., 5, :], axis=-1).mean())


# -- the scaled body and its file -----------------------------------------------------------------------------
def test_unit_scales_give_the_generic_body_and_each_factor_changes_its_dimensions():
    same = ba.scaled_body(GENERIC, ba.BodyScales())
    assert same.fingerprint() == GENERIC.fingerprint()
    assert ba.PARAMETERS == tuple(f.name for f in dataclasses.fields(ba.BodyScales))
    assert set(ba.PARAMETERS) == set(BodyAdaptationConfig().bounds())
    s = ba.BodyScales(torso_size=0.9, torso_length=1.3, shoulder_width=0.6, arm_length=0.8, girth=1.2)
    body = ba.scaled_body(GENERIC, s, "small")
    d, g = ba.body_dimensions(body), ba.body_dimensions(GENERIC)
    assert body.name == "small"
    assert d["shoulder_distance_m"] == pytest.approx(0.9 * 0.6 * g["shoulder_distance_m"])
    assert d["upper_arm_m"] == pytest.approx(0.8 * g["upper_arm_m"])
    assert d["forearm_m"] == pytest.approx(0.8 * g["forearm_m"])
    assert d["torso_centre_to_shoulders_m"] == pytest.approx(0.9 * g["torso_centre_to_shoulders_m"])
    # torso (part 0): the top stays where torso_size puts it, the bottom goes down; girth widens it.
    t0, t1 = GENERIC.sq_params[0], body.sq_params[0]
    assert body.part_centres[0, 2] + t1[2] == pytest.approx(0.9 * (GENERIC.part_centres[0, 2] + t0[2]))
    top = GENERIC.part_centres[0, 2] + t0[2]
    assert body.part_centres[0, 2] - t1[2] == pytest.approx(0.9 * (top - 2 * 1.3 * t0[2]))  # 1.3 x as long
    assert t1[1] == pytest.approx(0.9 * 1.2 * t0[1])
    # the arms: girth on the cross-section, arm_length on the long axis; the head only by torso_size.
    assert body.sq_params[3, 0] == pytest.approx(1.2 * GENERIC.sq_params[3, 0])
    assert body.sq_params[3, 2] == pytest.approx(0.8 * GENERIC.sq_params[3, 2])
    np.testing.assert_allclose(body.sq_params[2, :3], 0.9 * GENERIC.sq_params[2, :3])
    # the keypoints of the same pose follow.
    pose = np.zeros(13)
    pose[[0, 1]] = np.pi / 2
    kp_g, kp_s = keypoints(GENERIC, pose[None], np.zeros((1, 3))), keypoints(body, pose[None], np.zeros((1, 3)))
    assert _shoulder_distance(kp_s) == pytest.approx(0.9 * 0.6 * _shoulder_distance(kp_g))


def test_body_toml_is_read_back_by_the_loader(tmp_path):
    body = ba.scaled_body(GENERIC, ba.BodyScales(shoulder_width=0.77, arm_length=1.1), "mine")
    path = ba.write_body_toml(tmp_path / "body.toml", body, "a comment\nover two lines")
    text = path.read_text()
    assert text.startswith("# a comment\n# over two lines\n")
    again = load_body_model(path)
    assert again.fingerprint() == body.fingerprint()
    np.testing.assert_array_equal(again.sq_params, body.sq_params)


def test_out_of_range_factors_are_refused_with_the_loaders_message():
    with pytest.raises(ConfigError, match="a2"):
        ba.scaled_body(GENERIC, ba.BodyScales(girth=8.0))


def test_calibration_frames_and_hypotheses():
    assert ba.calibration_frame_indices(range(3, 40), 4, 5) == [3, 8, 13, 18]
    assert ba.calibration_frame_indices(range(0, 7), 8, 5) == [0, 5]
    with pytest.raises(ValueError):
        ba.calibration_frame_indices(range(10), 0, 5)
    pose = np.zeros((5, 13))
    pose[:, 2] = [0.0, 0.1, 0.2, np.pi, np.pi]
    p, r = ba.calibration_hypotheses(pose, np.arange(15.0).reshape(5, 3), 2)
    np.testing.assert_array_equal(p[:, 2], [0.0, 0.1, np.pi])  # the best two and the best facing away
    np.testing.assert_array_equal(r[2], [9.0, 10.0, 11.0])
    p, _ = ba.calibration_hypotheses(pose, np.zeros((5, 3)), 4)
    assert len(p) == 4  # the other facing is among them already


# -- the fit on a synthetic rig ---------------------------------------------------------------------------------
def _rig():
    centre = np.array([0.0, 0.0, 1.1])
    cams = []
    for k, a in enumerate(np.radians([20.0, 110.0, 200.0, 290.0])):
        eye = centre + 4.0 * np.array([np.cos(a), np.sin(a), 0.0]) + [0.0, 0.0, 0.4]
        cams.append(look_at_camera(f"c{k}", eye, centre, size=(120, 150), focal_px=240.0))  # ~60 px/m
    return cams


def _frames(body, poses, roots, cams):
    """Per frame the features of each camera: edges and DT (eq. 9) and the mask (the arm search)."""
    mesh = BodyMesh.from_model(body, 16, 24)
    frames = []
    for f, (p, r) in enumerate(zip(poses, roots, strict=True)):
        T = forward_kinematics(body, p[None], r[None]).part_transforms[0]
        masks = [render_silhouette(mesh, T, c, mask_only=True).mask.copy() for c in cams]
        feats = [SimpleNamespace(**vars(edge_features_from_mask(c, m)), mask=m)
                 for c, m in zip(cams, masks, strict=True)]  # fmt: skip
        frames.append((f, feats))
    return frames


def _poses():
    """Arms hanging with the elbows bent forward (the upper arm's length shows), and both arms stretched forward
    (the shoulder width shows between them from the front, their length from the side)."""
    pose = np.zeros((2, 13))
    pose[:, [0, 1]] = np.pi / 2
    pose[0, [6, 8, 10, 12]] = np.radians([15.0, 90.0, 15.0, 90.0])
    pose[1, [5, 6, 9, 10]] = np.radians([90.0, 90.0, 90.0, 90.0])
    pose[1, 2] = np.radians(30.0)
    return pose, np.array([[0.0, 0.0, 1.1], [0.05, -0.03, 1.1]])


def test_fit_recovers_a_scaled_body_from_the_generic_start():
    truth = ba.BodyScales(shoulder_width=0.75, arm_length=0.85)
    subject = ba.scaled_body(GENERIC, truth)
    pose, root = _poses()
    cams = _rig()
    frames = [
        # the hypotheses: the true poses, a little off (the fit re-optimises them with each candidate body).
        ba.CalibrationFrame(f, feats, (pose[f] + np.radians(4.0))[None], (root[f] + [0.02, 0.0, 0.0])[None])
        for f, feats in _frames(subject, pose, root, cams)
    ]
    settings = BodyAdaptationConfig(
        torso_size=(1.0, 1.0),
        torso_length=(1.0, 1.0),
        girth=(1.0, 1.0),
        shoulder_width=(0.5, 1.3),
        arm_length=(0.7, 1.3),
        sweeps=2,
        grid_points=5,
        tolerance=0.03,
        confidence=0.0,  # two frames cannot make a gain significant; the search is under test here
        arm_search=False,  # the hypotheses are near the truth; the arm-searched objective has a test of its own
    )
    cascade = CascadeConfig(opt_max_iterations=40)
    fit = ba.fit_body(GENERIC, frames, cascade, library_scale=60.0, settings=settings, n_threads=2)
    assert fit.significance["kept"] and fit.significance["frames_better"] == 2
    assert fit.scales.shoulder_width == pytest.approx(0.75, abs=0.05)
    assert fit.scales.arm_length == pytest.approx(0.85, abs=0.05)
    assert (fit.scales.torso_size, fit.scales.torso_length, fit.scales.girth) == (1.0, 1.0, 1.0)  # fixed
    assert fit.chamfer_end_px < 0.7 * fit.chamfer_start_px
    assert fit.chamfer_end_px == min(v for _, v in fit.trace) and fit.n_evaluations == len(fit.trace)
    assert fit.frames == (0, 1) and fit.per_frame_end_px.shape == (2,)
    record = fit.to_record()
    assert json.loads(json.dumps(record)) == record
    # At 95 % confidence two frames are too few: the fit is reported, the generic body kept.
    strict = ba.fit_body(GENERIC, frames, cascade, library_scale=60.0, settings=dataclasses.replace(settings,
                         confidence=0.95), n_threads=2)  # fmt: skip
    assert not strict.significance["kept"] and strict.scales == ba.BodyScales()
    assert strict.fitted_scales == fit.fitted_scales
    assert ba.body_dimensions(strict.model) == ba.body_dimensions(GENERIC)
    # The generic subject is left (nearly) generic.
    generic_frames = [
        ba.CalibrationFrame(f, feats, pose[f][None], root[f][None]) for f, feats in _frames(GENERIC, pose, root, cams)
    ]
    fit = ba.fit_body(GENERIC, generic_frames, cascade, library_scale=60.0, settings=settings, n_threads=2)
    assert fit.scales.shoulder_width == pytest.approx(1.0, abs=0.06)
    assert fit.scales.arm_length == pytest.approx(1.0, abs=0.05)


def test_the_arm_search_lets_the_fit_find_the_body_from_hypotheses_with_the_arms_wrong():
    """The first pass's arms are often far from the subject's (the rig-check: hanging where they are raised); the
    local optimisation alone cannot carry them there, so E then rewards the body that best fits those wrong
    arms.  With ``arm_search`` each candidate body gets arms placed for it and the fit finds the subject's body;
    ``apply`` keeps the fitted factors it names and sets the others back to 1."""
    truth = ba.BodyScales(shoulder_width=0.7, arm_length=0.8)
    subject = ba.scaled_body(GENERIC, truth)
    pose, root = _poses()
    cams = _rig()
    wrong = pose.copy()
    wrong[:, 5:13] = 0.0  # arms hanging straight
    wrong[:, [6, 10]] = np.radians(10.0)
    frames = [
        ba.CalibrationFrame(f, feats, wrong[f][None], root[f][None]) for f, feats in _frames(subject, pose, root, cams)
    ]
    settings = BodyAdaptationConfig(
        torso_length=(1.0, 1.0), shoulder_width=(0.5, 1.3), arm_length=(0.7, 1.3), sweeps=2, grid_points=5,
        tolerance=0.03, arm_search=True, apply=("arm_length",), confidence=0.0,
    )  # fmt: skip
    cascade = CascadeConfig(opt_max_iterations=40, arm_search_hypotheses=1)
    calls = []
    fit = ba.fit_body(GENERIC, frames, cascade, library_scale=60.0, settings=settings, n_threads=2,
                      progress=lambda i, n: calls.append((i, n)))  # fmt: skip
    assert fit.fitted_scales.shoulder_width == pytest.approx(0.7, abs=0.06)
    assert fit.fitted_scales.arm_length == pytest.approx(0.8, abs=0.05)
    # Only arm_length is applied: the model is the generic body with that factor alone.
    assert fit.scales == ba.BodyScales(arm_length=fit.fitted_scales.arm_length)
    assert ba.body_dimensions(fit.model) == ba.body_dimensions(ba.scaled_body(GENERIC, fit.scales))
    assert fit.to_record()["fitted_scales"]["shoulder_width"] == fit.fitted_scales.shoulder_width
    # Progress after every evaluation, never past the bound, ending at it.
    n = ba.expected_evaluations(settings)
    assert fit.n_evaluations <= n and calls[-1] == (n, n)
    assert [i for i, _ in calls[:-1]] == list(range(1, fit.n_evaluations + 1))
    # Without the arm search the same frames lead the fit astray.
    without = dataclasses.replace(settings, arm_search=False)
    plain = ba.fit_body(GENERIC, frames, cascade, library_scale=60.0, settings=without, n_threads=2)
    off = abs(plain.fitted_scales.shoulder_width - 0.7) + abs(plain.fitted_scales.arm_length - 0.8)
    assert off > 0.15


def test_the_first_sweep_searches_shoulder_width_and_arm_length_together(monkeypatch):
    """E with a narrow valley at the right body (shoulders 0.72, arms 0.70) and a wide one at a worse body
    (1.03, 1.30), as the rig-check's E had: one factor at a time from the generic body the search ends in the
    wide valley; the joint grid of the first sweep finds the narrow one."""

    class Landscape(ba._Objective):
        def __init__(self, *args, **kwargs):
            self.cache, self.trace, self.progress = {}, [], None

        def per_frame(self, values):
            key = tuple(round(float(v), 6) for v in values)
            if key not in self.cache:
                sw, arm = key[2], key[3]
                right = 1.32 + 40.0 * ((sw - 0.72) ** 2 + (arm - 0.70) ** 2)
                wrong = 1.44 + ((sw - 1.03) ** 2 + (arm - 1.30) ** 2)
                value = min(right, wrong)
                self.cache[key] = (value, np.full(3, value))
                self.trace.append((key, value))
            return self.cache[key]

    monkeypatch.setattr(ba, "_Objective", Landscape)
    frames = [ba.CalibrationFrame(0, [object()], np.zeros((1, 13)), np.zeros((1, 3)))]
    settings = BodyAdaptationConfig(torso_length=(1.0, 1.0), confidence=0.0, tolerance=0.01)
    fit = ba.fit_body(GENERIC, frames, CascadeConfig(), library_scale=60.0, settings=settings)
    assert fit.fitted_scales.shoulder_width == pytest.approx(0.72, abs=0.02)
    assert fit.fitted_scales.arm_length == pytest.approx(0.70, abs=0.02)
    assert fit.n_evaluations <= ba.expected_evaluations(settings)
    # Without the joint grid (no coupled pair is free) the same landscape holds the search in the wide valley.
    monkeypatch.setattr(ba, "COUPLED", ("torso_size", "girth"))
    apart = ba.fit_body(GENERIC, frames, CascadeConfig(), library_scale=60.0, settings=settings)
    assert apart.fitted_scales.arm_length > 1.2
    assert apart.n_evaluations <= ba.expected_evaluations(settings)


def test_fit_without_usable_frames_says_so():
    with pytest.raises(MvposeError, match="no calibration frame"):
        ba.fit_body(GENERIC, [], CascadeConfig(), library_scale=60.0)


# -- configuration --------------------------------------------------------------------------------------------
def test_body_adaptation_config_is_off_by_default_on_in_the_fast_preset_and_validated():
    # fast.toml turns it on with the defaults; the paper's preset leaves it off (the paper has one generic body).
    assert load_estimate_config(FAST).body_adaptation == BodyAdaptationConfig(enabled=True)
    assert not load_estimate_config(ROOT / "configs" / "estimate" / "paper.toml").body_adaptation.enabled
    assert not BodyAdaptationConfig().enabled
    c = estimate_config_from_dict({"body_adaptation": {"enabled": True, "frames": 4, "girth": [1.0, 1.0]}}, "x.toml")
    assert c.body_adaptation.enabled and c.body_adaptation.frames == 4
    assert c.body_adaptation.bounds()["girth"] == (1.0, 1.0)
    free = [p for p, (lo, hi) in BodyAdaptationConfig().bounds().items() if lo < hi]
    assert free == ["torso_length", "shoulder_width", "arm_length"]
    assert BodyAdaptationConfig().apply == ("shoulder_width", "arm_length")  # torso_length only explains the hips
    with pytest.raises(ConfigError, match="apply"):
        estimate_config_from_dict({"body_adaptation": {"apply": ["arms"]}}, "x.toml")
    with pytest.raises(ConfigError, match="first_pass"):
        estimate_config_from_dict({"body_adaptation": {"first_pass": "both"}}, "x.toml")
    with pytest.raises(ConfigError, match=r"body_adaptation.*frame"):
        estimate_config_from_dict({"body_adaptation": {"frame": 4}}, "x.toml")
    with pytest.raises(ConfigError, match="arm_length"):
        estimate_config_from_dict({"body_adaptation": {"arm_length": [1.2, 0.9]}}, "x.toml")
    with pytest.raises(ConfigError, match="girth"):
        estimate_config_from_dict({"body_adaptation": {"girth": [0.1, 1.0]}}, "x.toml")
    with pytest.raises(ConfigError, match="stride"):
        estimate_config_from_dict({"body_adaptation": {"stride": 0}}, "x.toml")
    with pytest.raises(ConfigError, match="raised_wrists"):
        estimate_config_from_dict({"body_adaptation": {"raised_wrists": 3}}, "x.toml")
    with pytest.raises(ConfigError, match="min_gap_s"):
        estimate_config_from_dict({"body_adaptation": {"min_gap_s": -0.1}}, "x.toml")


# -- mvpose estimate with an adapted or a given body ------------------------------------------------------------
SIM = {
    "seed": 13,
    "frame_rate": 20.0,
    "cameras": {"count": 3, "width": 640, "height": 480},
    "sequences": [{"name": "body", "actor": 3, "outfit": 1, "duration_s": 0.25, "activities": ["raise_both"]}],
}
#: Only arm_length searched, coarsely: the run's wiring is under test here, not the search.
ADAPT = {"enabled": True, "frames": 2, "stride": 2, "hypotheses": 1, "sweeps": 1, "grid_points": 3,
         "tolerance": 0.1, "torso_size": [1.0, 1.0], "torso_length": [1.0, 1.0], "shoulder_width": [1.0, 1.0],
         "girth": [1.0, 1.0], "arm_length": [0.8, 1.2], "min_frames": 1, "first_pass": "single-frame",
         "arm_search": False}  # fmt: skip


def _adapting_config():
    c = load_estimate_config(FAST)
    table = c.to_dict()
    table["cascade"]["k_pos_ver_rdr_opt"] = 2
    table["body_adaptation"] = ADAPT
    return estimate_config_from_dict(table, "adapt.toml")


@pytest.fixture(scope="module")
def adapted(tmp_path_factory, tiny_library_path):
    from mvpose.estimate.run_estimate import estimate_sequence
    from mvpose.simulate.sim_config import simulation_config_from_dict
    from mvpose.simulate.simulator import simulate

    root = tmp_path_factory.mktemp("body")
    lib = Path(shutil.copy(tiny_library_path, root / "tiny.h5"))
    (seq,) = simulate(simulation_config_from_dict(SIM, "body.toml"), root / "sim")
    calls = []
    report = estimate_sequence(
        seq.path, lib, root / "ref", config=_adapting_config(), n_jobs=2,
        body_progress=lambda step, i, n: calls.append((step, n)),
    )  # fmt: skip
    return root, lib, seq.path, report, calls


def test_an_adapting_run_stores_its_body_and_estimates_with_it(adapted):
    root, _, _, report, calls = adapted
    out = root / "ref"
    body = load_body_model(out / "body.toml")
    run = json.loads((out / "run.json").read_text())
    assert run["body"]["source"] == "adapted" and run["body"] == report.body
    assert run["body"]["fingerprint"] == body.fingerprint()
    assert run["body"]["calibration_frames"] == [0, 2]
    passes = [n for step, n in calls if step == "calibration frames"]
    assert passes and passes[-1] == 3  # the first pass pre-processed frames 0..2
    assert calls[-1][0] == "fit"  # then the fit reported its evaluations
    assert run["config"]["body_adaptation"]["enabled"] is True
    scales = run["body"]["scales"]
    assert (scales["torso_size"], scales["shoulder_width"], scales["girth"]) == (1.0, 1.0, 1.0)
    # poses.csv holds the adapted body's keypoints of its poses.
    est = read_pose_table(out / "poses.csv")
    np.testing.assert_allclose(est.keypoints, keypoints(body, est.pose, est.root), atol=1e-9)


def test_a_resumed_run_reuses_the_stored_body(adapted, tmp_path, monkeypatch):
    from mvpose.estimate.run_estimate import estimate_sequence

    root, lib, seq, _, _ = adapted
    out = tmp_path / "resumed"
    estimate_sequence(seq, lib, out, config=_adapting_config(), n_jobs=2, frames=(0, 3))
    stored = (out / "body.toml").read_bytes()
    assert stored == (root / "ref" / "body.toml").read_bytes()  # the same fit

    def refit(*args, **kwargs):
        raise AssertionError("a resumed run must not fit the body again")

    monkeypatch.setattr(ba, "fit_body", refit)
    report = estimate_sequence(seq, lib, out, config=_adapting_config(), n_jobs=2, resume=True)
    assert report.resumed_frames == 3 and (out / "body.toml").read_bytes() == stored
    assert (out / "poses.csv").read_bytes() == (root / "ref" / "poses.csv").read_bytes()
    # A folder whose body was replaced is refused.
    (out / "body.toml").write_text(ba.body_toml_text(GENERIC))
    with pytest.raises(MvposeError, match="not the body this run fitted"):
        estimate_sequence(seq, lib, out, config=_adapting_config(), n_jobs=2, resume=True)


def test_calibration_frames_among_raised_wrists():
    """``raised_arm_frames``: frames whose wrists (both, or either) are at least ``raised_wrist_m`` above the torso
    centre and ``min_gap`` frames apart, ``n_frames`` of them evenly spread; non-finite keypoints never count."""
    lift = np.array([[-0.3, -0.3], [0.1, -0.3], [0.2, 0.1], [-0.2, 0.4], [0.3, 0.3], [np.nan, 0.5], [0.05, 0.6]])
    kp = np.zeros((len(lift), 8, 3))
    kp[:, 0, 2] = 1.2  # torso centre
    kp[:, 4, 2], kp[:, 7, 2] = 1.2 + lift[:, 0], 1.2 + lift[:, 1]
    table = SimpleNamespace(frame=np.arange(10, 10 + len(lift)), keypoints=kp)
    assert ba.raised_arm_frames(table, 10, 0.0, wrists=2) == [12, 14, 16]
    assert ba.raised_arm_frames(table, 10, 0.0, wrists=1) == [11, 12, 13, 14, 16]
    assert ba.raised_arm_frames(table, 10, 0.15, wrists=2) == [14]
    assert ba.raised_arm_frames(table, 3, 0.0, wrists=1) == [11, 13, 16]
    # At least min_gap frames apart, in order from the first: 11, (12 too close), 13, (14), 16.
    assert ba.raised_arm_frames(table, 10, 0.0, wrists=1, min_gap=2) == [11, 13, 16]
    assert ba.raised_arm_frames(table, 10, 0.0, wrists=2, min_gap=3) == [12, 16]
    with pytest.raises(ValueError, match="1 or 2"):
        ba.raised_arm_frames(table, 3, 0.0, wrists=3)


def test_an_interrupt_during_the_fit_says_how_to_resume_and_the_resumed_run_is_the_same(adapted, tmp_path, monkeypatch):
    from mvpose.estimate.run_estimate import estimate_sequence
    from mvpose.export.errors import RunInterrupted

    root, lib, seq, _, _ = adapted
    real_fit = ba.fit_body

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(ba, "fit_body", interrupted)
    out = tmp_path / "int"
    with pytest.raises(RunInterrupted, match=r"while fitting the body.*--resume"):
        estimate_sequence(seq, lib, out, config=_adapting_config(), n_jobs=2)
    monkeypatch.setattr(ba, "fit_body", real_fit)
    estimate_sequence(seq, lib, out, config=_adapting_config(), n_jobs=2, resume=True)
    for name in ("poses.csv", "body.toml"):
        assert (out / name).read_bytes() == (root / "ref" / name).read_bytes(), name


def test_a_tracked_first_pass_gives_the_fit_its_trajectory_poses(adapted, tmp_path):
    """``first_pass = "tracked"``: the run with the generic body over the frames up to the last calibration frame
    goes to OUT/body_first_pass, and each calibration frame's hypotheses are its trajectory pose and the twin."""
    from mvpose.estimate.facing_twins import other_facing, twin_poses
    from mvpose.estimate.run_estimate import FIRST_PASS_DIR, estimate_sequence
    from mvpose.estimate.single_frame import SingleFramePipeline
    from mvpose.sequence.sequence_folder import open_sequence

    _, lib, seq, _, _ = adapted
    config = _adapting_config()
    tracked = dataclasses.replace(config.body_adaptation, first_pass="tracked", raised_wrist_m=-2.0,
                                  min_gap_s=0.0, confidence=0.0, facing_penalty=1000.0)  # fmt: skip
    config = dataclasses.replace(config, body_adaptation=tracked)
    calls = []
    out = tmp_path / "tracked"
    report = estimate_sequence(seq, lib, out, config=config, n_jobs=2, body_progress=lambda *a: calls.append(a))
    first = read_pose_table(out / FIRST_PASS_DIR / "poses.csv")
    assert list(first.frame) == [0, 1, 2]  # up to the last calibration frame (0 and 2)
    assert json.loads((out / FIRST_PASS_DIR / "run.json").read_text())["config"]["body_adaptation"]["enabled"] is False
    assert [s for s, _, _ in calls if s == "first pass"] and calls[-1][0] == "fit"
    assert report.body["calibration_frames"] == [0, 2]
    # The main pass (adapted body) keeps the first pass's facing in every frame the first pass reached.
    main = read_pose_table(out / "poses.csv")
    for f, p in zip(first.frame, first.pose, strict=True):
        assert not other_facing(p, main.pose[main.frame == f])[0]
    # The calibration frames hold the first pass's poses and their twins.
    with open_sequence(seq) as s:
        pipe = SingleFramePipeline(lib, s, config, n_jobs=1)
        frames = ba.tracked_calibration_frames(pipe.fresh_pass(s), s, [0, 2], first)
    assert [f.frame for f in frames] == [0, 2]
    for f in frames:
        np.testing.assert_array_equal(f.pose[0], first.pose[first.frame == f.frame][0])
        np.testing.assert_array_equal(f.pose[1], twin_poses(f.pose[:1])[0])
        assert len(f.features) >= 2


def test_with_the_generic_body_kept_the_main_pass_resumes_from_the_first_pass(adapted, tmp_path):
    """Too few calibration frames keep the generic body; the tracked first pass then is the main pass's start (its
    frames are taken, not estimated again), and the run's poses are those of a run without the adaptation."""
    from mvpose.estimate.run_estimate import FIRST_PASS_DIR, estimate_sequence

    _, lib, seq, _, _ = adapted
    config = _adapting_config()
    kept = dataclasses.replace(config.body_adaptation, first_pass="tracked", raised_wrist_m=-2.0, min_frames=1000)
    report = estimate_sequence(seq, lib, tmp_path / "kept", config=dataclasses.replace(config, body_adaptation=kept),
                               n_jobs=2)  # fmt: skip
    assert report.body["source"] == "generic" and "both wrists" in report.body["reason"]
    first = read_pose_table(tmp_path / "kept" / FIRST_PASS_DIR / "poses.csv")
    assert report.resumed_frames == len(first.frame) == 3 and report.n_frames == 5
    plain = dataclasses.replace(config, body_adaptation=dataclasses.replace(kept, enabled=False))
    estimate_sequence(seq, lib, tmp_path / "plain", config=plain, n_jobs=2)
    for name in ("poses.csv", "poses_online.csv", "poses_single_frame.csv"):
        assert (tmp_path / "kept" / name).read_bytes() == (tmp_path / "plain" / name).read_bytes(), name


def test_estimate_with_a_given_body(adapted, tmp_path):
    from mvpose_cli.main import cli

    _, lib, seq, _, _ = adapted
    given = ba.write_body_toml(tmp_path / "mine.toml", ba.scaled_body(GENERIC, ba.BodyScales(shoulder_width=0.7)))
    out = tmp_path / "given"
    result = CliRunner().invoke(
        cli,
        ["estimate", "--seq", str(seq), "--library", str(lib), "--out", str(out), "--config", str(FAST),
         "--frames", "0:2", "--body", str(given), "--detections-only"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    body = load_body_model(given)
    run = json.loads((out / "run.json").read_text())
    assert run["body"]["source"] == "given" and run["body"]["fingerprint"] == body.fingerprint()
    assert load_body_model(out / "body.toml").fingerprint() == body.fingerprint()
    est = read_pose_table(out / "poses.csv")
    np.testing.assert_allclose(est.keypoints, keypoints(body, est.pose, est.root), atol=1e-9)
    assert _shoulder_distance(est.keypoints) == pytest.approx(0.7 * 0.38)
    # A given body and a preset that adapts (fast.toml): the given body, nothing fitted, no first pass.
    assert run["config"]["body_adaptation"]["enabled"] is False
    assert not (out / "body_first_pass").exists()


def test_gain_significance_is_the_one_sided_paired_t_test():
    from scipy import stats

    rng = np.random.default_rng(3)
    for gains in (rng.normal(0.1, 0.1, 8), rng.normal(0.02, 0.1, 5), rng.normal(-0.05, 0.1, 6)):
        sig = ba.gain_significance(gains, 0.95)
        test = stats.ttest_1samp(gains, 0.0, alternative="greater")
        assert sig["t"] == pytest.approx(test.statistic)
        assert sig["kept"] == (test.pvalue <= 0.05)
        assert sig["frames"] == len(gains) and sig["frames_better"] == int((gains > 0).sum())
        assert sig["mean_gain_px"] == pytest.approx(gains.mean())
    assert ba.gain_significance([0.25] * 3, 0.95)["kept"] and ba.gain_significance([0.25] * 3, 0.95)["t"] is None
    assert not ba.gain_significance([0.3], 0.95)["kept"]  # one frame cannot show significance
    assert ba.gain_significance([0.3], 0.0)["kept"] and not ba.gain_significance([-0.3, 0.1], 0.0)["kept"]


def test_the_main_pass_keeps_the_first_pass_facing():
    """_keep_facing: a turned hypothesis ranked first by eq. 9 drops below those facing as the first pass did."""
    from mvpose.estimate.facing_twins import other_facing, twin_poses
    from mvpose.estimate.run_estimate import _keep_facing
    from mvpose.estimate.single_frame import FrameResult

    pose, root = _poses()
    turned = twin_poses(pose[:1])
    poses = np.concatenate([turned, pose])
    r = FrameResult(7, True, poses, np.repeat(root[:1], 3, 0), np.array([-1.0, -1.2, -1.5]),
                    source=np.array([1, 0, 0], np.int8), optimised=np.array([True, False, True]))  # fmt: skip
    kept = _keep_facing(r, pose[0], 1.0)
    assert not other_facing(pose[0], kept.pose[:1])[0]
    np.testing.assert_allclose(kept.score, [-1.2, -1.5, -2.0])
    np.testing.assert_array_equal(kept.pose[2], turned[0])
    assert list(kept.source) == [0, 0, 1] and list(kept.optimised) == [False, True, True]
