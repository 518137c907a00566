"""The effects of complex environments (configs/sim/hard.toml): clutter, lossy video, lighting steps,
bystanders, the passing object, capsule bodies, camouflage and the truth masks."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from mvpose.errors import ConfigError
from mvpose.simulate.actors import OUTFITS, make_actor
from mvpose.simulate.capsule_body import capsule_dimensions, capsule_mesh, capsule_normals, capsule_tessellation
from mvpose.simulate.clutter import apply_clutter
from mvpose.simulate.compression import compress_frame
from mvpose.simulate.distractors import DistractorConfig, Distractors
from mvpose.simulate.environment import build_environment, render_environment
from mvpose.simulate.lighting import LightingConfig, LightingSchedule
from mvpose.simulate.sim_config import simulation_config_from_dict
from mvpose.simulate.simulator import TRUTH_OTHER, TRUTH_SUBJECT, camouflaged, simulate
from mvpose.simulate.subject_render import SubjectModel
from tests.simulate._scene_cameras import PLATFORM_CAMERA, look_at
from tests.simulate.conftest import TINY


@pytest.fixture(scope="module")
def scene():
    cam = look_at(**PLATFORM_CAMERA)
    colour, depth, _ = render_environment(build_environment(), cam)
    return cam, colour, depth


def test_clutter_textures_every_surface_finely_and_is_deterministic(scene):
    cam, colour, depth = scene
    a = apply_clutter(colour.copy(), depth, cam, 0.7, 0.02, seed=3)
    b = apply_clutter(colour.copy(), depth, cam, 0.7, 0.02, seed=3)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(apply_clutter(colour.copy(), depth, cam, 0.0, 0.02, seed=3), colour)
    hit = np.isfinite(depth)
    changed = np.abs(a - colour).max(axis=-1) > 1e-6
    assert changed[hit].mean() > 0.9 and not changed[~hit].any()
    # Fine: neighbouring pixels differ far more often than in the plain scene (high-frequency texture).
    grey, plain = a.mean(axis=-1), colour.mean(axis=-1)
    assert np.abs(np.diff(grey, axis=1)).mean() > 2 * np.abs(np.diff(plain, axis=1)).mean()
    # Other seeds give other clutter.
    assert not np.array_equal(apply_clutter(colour.copy(), depth, cam, 0.7, 0.02, seed=4), a)


def test_lossy_frames_differ_from_the_lossless_image_most_on_texture():
    rng = np.random.default_rng(0)
    smooth = np.full((96, 128, 3), 120, np.uint8)
    texture = rng.integers(40, 220, size=(96, 128, 3), dtype=np.uint8)
    assert compress_frame(texture, 0) is texture
    err_smooth = np.abs(compress_frame(smooth, 30).astype(int) - smooth).mean()
    err_texture = np.abs(compress_frame(texture, 30).astype(int) - texture).mean()
    assert err_smooth < 2.0 < 10.0 < err_texture
    with pytest.raises(ValueError, match="quality"):
        compress_frame(texture, 101)


def test_lighting_steps_down_by_the_size_asked():
    sched = LightingSchedule(
        LightingConfig(seed=1, drift=False, n_steps=2, step_size=(0.1, 0.1), step_sign="down"), 3.0
    )
    assert sched.levels.tolist() == pytest.approx([1.0, 0.9, 1.0])
    t0, t1 = sched.step_times
    assert sched.gain(0.5 * (t0 + t1)) == pytest.approx([0.9] * 3)


def test_bystanders_walk_through_the_middle_at_the_distance_asked():
    d = Distractors(
        DistractorConfig(seed=2, n_people=0, train=False, n_bystanders=2, bystander_distance_m=(2.0, 3.0)), 6.0
    )
    assert len(d.walks) >= 2
    for w in d.walks:
        # Closest approach of the lane to the origin.
        closest = abs(w.start[0] * w.heading[1] - w.start[1] * w.heading[0])
        assert 2.0 - 1e-9 <= closest <= 3.0 + 1e-9
    # Both are walking at the start, and they keep coming back.
    assert len(list(d._active(0.0))) == 2 and len(list(d._active(5.9))) >= 1


def test_the_passing_object_crosses_once():
    cfg = DistractorConfig(
        seed=2,
        n_people=0,
        train=False,
        passing_object=True,
        object_centre_xy=(1.0, -2.0),
        object_heading_deg=90.0,
        object_time_s=1.0,
        object_speed_m_s=2.0,
        object_run_m=4.0,
    )
    d = Distractors(cfg, 3.0)
    box = d.object_box(1.0)
    np.testing.assert_allclose(box, [0.5, -2.5, 0.0, 1.5, -1.5, 2.0])
    np.testing.assert_allclose(d.object_box(1.5)[[1, 4]], [-1.5, -0.5])  # 1 m further along +y
    assert d.object_box(-0.01) is None and d.object_box(2.01) is None


def test_capsules_are_closed_outward_and_as_long_as_the_superquadric():
    params = np.array([0.1, 0.16, 0.3, 0.4, 0.6, 0.1, 0.0])
    v, t = capsule_tessellation(params, 8, 12)
    a1, a2, c, h = capsule_dimensions(params)
    assert (a1, a2, c) == (0.1, 0.16, 0.1) and h == pytest.approx(0.2)
    assert v[:, 2].min() == pytest.approx(-0.3) and v[:, 2].max() == pytest.approx(0.3)
    # On the surface: the implicit function is 1 at every vertex.
    zc = v[:, 2] - np.clip(v[:, 2], -h, h)
    np.testing.assert_allclose((v[:, 0] / a1) ** 2 + (v[:, 1] / a2) ** 2 + (zc / c) ** 2, 1.0, atol=1e-12)
    # Closed: every edge is shared by exactly two triangles; wound outward (convex: normals point away from 0).
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()
    p0, p1, p2 = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    outward = np.einsum("ij,ij->i", np.cross(p1 - p0, p2 - p0), (p0 + p1 + p2) / 3)
    assert (outward > 0).all()
    assert (np.einsum("ij,ij->i", capsule_normals(params, v), v) > 0).all()


def test_a_capsule_subject_renders_like_a_body_of_the_same_sizes():
    actor = make_actor(0, 0)
    sq = SubjectModel.build(actor, OUTFITS[0])
    caps = SubjectModel.build(actor, OUTFITS[0], body="capsule")
    assert caps.body == "capsule" and caps.mesh.n_parts == sq.mesh.n_parts == 15
    ext_sq = np.abs(sq.mesh.vertices).max(axis=0)
    ext_caps = np.abs(caps.mesh.vertices).max(axis=0)
    np.testing.assert_allclose(ext_caps, ext_sq, rtol=0.25)
    assert capsule_mesh(actor.body.sq_params).n_parts == 9
    with pytest.raises(ValueError, match="body family"):
        SubjectModel.build(actor, OUTFITS[0], body="mesh")


def test_camouflage_moves_clothes_not_skin_towards_the_scene():
    o = OUTFITS[0]
    scene = np.array([0.3, 0.3, 0.3])
    c = camouflaged(o, scene, 0.5)
    np.testing.assert_allclose(c.shirt, 0.5 * np.asarray(o.shirt) + 0.15)
    np.testing.assert_allclose(c.trousers, 0.5 * np.asarray(o.trousers) + 0.15)
    assert c.skin == o.skin and c.hair == o.hair


HARD = TINY | {
    "truth_masks": True,
    "effects": {
        "distractor_people": 0,
        "train": False,
        "lighting_steps": 1,
        "lighting_step_size": [0.1, 0.1],
        "lighting_step_sign": "down",
        "clutter": 0.7,
        "lossy_quality": 30,
        "bystanders": 1,
        "subject_body": "capsule",
        "camouflage": 0.5,
    },
    "sequences": [{"name": "hard", "actor": 1, "outfit": 2, "duration_s": 0.2, "activities": ["wave_right"]}],
}


def test_a_hard_sequence_writes_truth_masks_that_hold_the_subject(tmp_path):
    from mvpose.cameras.calibration_toml import read_calibration
    from mvpose.sequence.pose_table import read_pose_table

    cfg = simulation_config_from_dict(HARD, "hard.toml")
    (summary,) = simulate(cfg, tmp_path, images=True)
    root = summary.path
    gt = read_pose_table(root / "groundtruth.csv")
    cams = read_calibration(root / "calibration.toml")
    hits = []
    for cam in cams:
        for f in range(summary.n_frames):
            truth = cv2.imread(str(root / "truth" / cam.name / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
            assert truth.shape == (240, 320)
            assert set(np.unique(truth).tolist()) <= {0, TRUTH_OTHER, TRUTH_SUBJECT}
            px = np.round(cam.project(gt.keypoints[f])).astype(int)
            hits.append(truth[px[:, 1], px[:, 0]] == TRUTH_SUBJECT)
    assert np.mean(hits) > 0.85  # the keypoints land on the subject's truth (a bystander may pass in front)
    # The frames are lossy, the plates lossless: the textured background differs everywhere a little.
    plate = cv2.imread(str(root / "background" / "cam_1.png")).astype(int)
    frame = cv2.imread(str(root / "images" / "cam_1" / "000000.png")).astype(int)
    truth = cv2.imread(str(root / "truth" / "cam_1" / "000000.png"), cv2.IMREAD_GRAYSCALE)
    diff = np.abs(frame - plate).max(axis=-1)[truth == 0]
    assert np.mean(diff > 8) > 0.2


def test_bad_effect_choices_name_the_key():
    with pytest.raises(ConfigError, match="subject_body"):
        simulation_config_from_dict(TINY | {"effects": {"subject_body": "blob"}}, "bad.toml")
    with pytest.raises(ConfigError, match="lighting_step_sign"):
        simulation_config_from_dict(TINY | {"effects": {"lighting_step_sign": "sideways"}}, "bad.toml")


def test_the_hard_preset_loads_and_uses_every_effect():
    from pathlib import Path

    from mvpose.simulate.sim_config import EffectsConfig, load_simulation_config

    cfg = load_simulation_config(Path(__file__).resolve().parents[2] / "configs" / "sim" / "hard.toml")
    fx, off = cfg.effects, EffectsConfig()
    for name in ("clutter", "lossy_quality", "bystanders", "passing_object", "camouflage"):
        assert getattr(fx, name) != getattr(off, name), name
    assert fx.subject_body == "capsule" and cfg.truth_masks
    assert all(s.duration_s <= 5.0 for s in cfg.sequences)
    assert dataclasses.replace(cfg).cameras.width == 640
