"""The 2D keypoint cue (mvpose.estimate.keypoint_cue): robust term, swaps, hypotheses, optimisation gradient."""

import json

import numpy as np
import pytest

from mvpose.body._kinematics_kernels import forward_kinematics_into
from mvpose.body.body_model import KEYPOINT_PART, load_body_model
from mvpose.body.kinematics import keypoints as body_keypoints
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.estimate._optimisation_kernels import keypoint_term
from mvpose.estimate.estimate_config import KeypointsConfig
from mvpose.estimate.keypoint_cue import CUE_KEYPOINTS, KeypointCue
from mvpose.keypoints2d.openpose_json import read_keypoints2d
from mvpose.render._chamfer_kernels import reduce_gradient

# BlazePose indices of head (ears), shoulders, elbows, wrists.
_BLAZE = {"l_ear": 7, "r_ear": 8, 2: 11, 3: 13, 4: 15, 5: 12, 6: 14, 7: 16}


@pytest.fixture(scope="module")
def model():
    return load_body_model()


def _ring(n=4, radius=3.5, height=1.8):
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        centre = np.array([radius * np.cos(a), radius * np.sin(a), height])
        z = np.array([0.0, 0.0, 1.1]) - centre
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        K = np.array([[900.0, 0.0, 320.0], [0.0, 900.0, 240.0], [0.0, 0.0, 1.0]])
        cams.append(PinholeCamera(f"cam{i}", (640, 480), K, np.zeros(5), R, -R @ centre))
    return cams


def _truth():
    pose = np.radians([90, 90, 35, -10, 15, 60, 70, 20, 40, 20, 50, -10, 80])
    return pose, np.array([0.1, -0.2, 1.1])


def _write_detections(folder, cams, model, pose, root, *, swap=(), low=(), noise=0.0, seed=0):
    """BlazePose-layout JSON files of the true keypoints projected; cameras in ``swap`` label left/right wrongly,
    cameras in ``low`` give the wrong arms (swapped) at confidence 0.1."""
    rng = np.random.default_rng(seed)
    kp = body_keypoints(model, pose[None], root[None])[0]
    for c, cam in enumerate(cams):
        uv = cam.project(kp) + rng.normal(0.0, noise, (8, 2))
        people = np.zeros((33, 3))
        mapping = dict(_BLAZE)
        if c in swap or c in low:
            mapping.update({2: 12, 3: 14, 4: 16, 5: 11, 6: 13, 7: 15})
        conf = 0.1 if c in low else 0.9
        for b in range(2, 8):
            people[mapping[b]] = [*uv[b], conf]
        people[7] = [uv[1, 0] - 4.0, uv[1, 1], 0.9]
        people[8] = [uv[1, 0] + 4.0, uv[1, 1], 0.9]
        d = folder / f"{cam.name}_json"
        d.mkdir(parents=True, exist_ok=True)
        body = {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": people.ravel().tolist()}]}
        (d / f"{cam.name}_{0:012d}_keypoints.json").write_text(json.dumps(body))


def _cue(tmp_path, model, **kw):
    cams = _ring()
    pose, root = _truth()
    _write_detections(tmp_path, cams, model, pose, root, **kw)
    return KeypointCue(read_keypoints2d(tmp_path), cams, KeypointsConfig()), cams, pose, root


def _mirrored(pose):
    """The front/back flip: turned by 180° with the arms exchanged (nearly the same silhouettes)."""
    p = pose.copy()
    p[2] += np.pi
    p[5:9], p[9:13] = pose[9:13].copy(), pose[5:9].copy()
    return p


def test_truth_scores_best_and_the_flip_is_penalised(tmp_path, model):
    cue, _, pose, root = _cue(tmp_path, model)
    obs = cue.frame(0)
    assert obs is not None and obs.shape == (4, 7, 3)
    ll = cue.log_likelihood(model, obs, np.stack([pose, _mirrored(pose)]), np.stack([root, root]))
    assert ll[0] == pytest.approx(0.0, abs=1e-9)
    # Every camera reads the flipped pose as a left/right swap: 4 x swap_penalty at least.
    assert ll[1] <= -4 * cue.settings.swap_penalty + 1e-9


def test_one_swapped_view_neither_drags_nor_outvotes(tmp_path, model):
    cue, _, pose, root = _cue(tmp_path, model, swap=(1,))
    obs = cue.frame(0)
    ll = cue.log_likelihood(model, obs, np.stack([pose, _mirrored(pose)]), np.stack([root, root]))
    # The swapped camera costs the truth one swap penalty; the flip pays three.
    assert ll[0] == pytest.approx(-cue.settings.swap_penalty, abs=1e-6)
    assert ll[1] < ll[0] - cue.settings.swap_penalty
    # The hypotheses from triangulation still give the true arms (the swapped view is outvoted).
    hyp_pose, hyp_root = cue.hypotheses(model, obs)
    kp_true = body_keypoints(model, pose[None], root[None])[0]
    kp = body_keypoints(model, hyp_pose, hyp_root)
    errors = np.linalg.norm(kp[:, 2:] - kp_true[2:], axis=2).mean(axis=1)
    assert errors.min() < 0.03


def test_low_confidence_detections_are_ignored(tmp_path, model):
    cue, _, pose, root = _cue(tmp_path, model, low=(0, 2))
    obs = cue.frame(0)
    assert (obs[[0, 2], 1:, 2] == 0).all()  # below min_confidence: dropped, arms only (ears stay)
    ll = cue.log_likelihood(model, obs, np.stack([pose, _mirrored(pose)]), np.stack([root, root]))
    assert ll[0] == pytest.approx(0.0, abs=1e-6) and ll[1] < -2 * cue.settings.swap_penalty + 1e-6


def test_a_frame_without_detections_gives_nothing(tmp_path, model):
    cue, _, _, _ = _cue(tmp_path, model)
    assert cue.frame(5) is None


def test_keypoint_term_gradient_against_finite_differences(model):
    cams = _ring()
    pose, root = _truth()
    rng = np.random.default_rng(3)
    n = len(cams)
    ortho = np.zeros(n, np.bool_)
    R = np.stack([c.R for c in cams])
    t = np.stack([c.t for c in cams])
    intr = np.array([[c.fx, c.fy, c.cx, c.cy, 1.0] for c in cams])
    target = rng.uniform(200, 400, (n, 8, 2))
    weight = rng.uniform(0.2, 1.0, (n, 8))
    weight[:, 0] = 0.0
    scale = np.full(n, 40.0)
    part = np.ascontiguousarray(KEYPOINT_PART, dtype=np.int64)
    m = model

    def energy(q, grad=False):
        transforms = np.empty((m.n_parts, 4, 4))
        kp = np.empty((8, 3))
        axes = np.empty((13, 3))
        pivots = np.empty((13, 3))
        forward_kinematics_into(
            q[:13], q[13:], m.part_centres, m.joint_offsets, m.limb_lengths, transforms, kp, axes, pivots,
            np.empty((5, 3, 3)), np.empty((3, 3)),
        )  # fmt: skip
        S = np.zeros((m.n_parts, 3, 3))
        G = np.zeros((m.n_parts, 3))
        e = keypoint_term(kp, part, ortho, R, t, intr, target, weight, scale, grad, S, G)
        if not grad:
            return e
        g = np.empty(16)
        reduce_gradient(S, G, axes, pivots, np.ascontiguousarray(m.dof_part_mask), g)
        return e, g

    q = np.concatenate([pose, root])
    _, g = energy(q, True)
    h = 1e-6
    fd = np.array([(energy(q + h * np.eye(16)[j]) - energy(q - h * np.eye(16)[j])) / (2 * h) for j in range(16)])
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6)
    assert np.abs(g).max() > 1e-3


def test_cue_keypoints_are_the_seven_detected_ones():
    assert CUE_KEYPOINTS == (1, 2, 3, 4, 5, 6, 7)


def test_a_run_of_swapped_frames_is_relabelled_from_the_camera_s_own_history():
    from mvpose.estimate.keypoint_cue import relabel_swaps

    rng = np.random.default_rng(5)
    n = 30
    # Head, left arm, right arm of a person drifting slowly in the image; the right arm 60 px to the right.
    base = np.array([[300, 100], [270, 150], [265, 200], [262, 250], [330, 150], [335, 200], [338, 250]], float)
    truth = np.empty((n, 7, 3))
    for i in range(n):
        truth[i, :, :2] = base + np.array([1.5 * i, 0.5 * i]) + rng.normal(0.0, 1.0, (7, 2))
        truth[i, :, 2] = 0.9
    obs = truth.copy()
    swapped = np.zeros(n, bool)
    swapped[10:16] = True  # the detector swaps for six frames
    obs[swapped] = obs[swapped][:, [0, 4, 5, 6, 1, 2, 3]]
    obs[12, 2, 2] = 0.0  # a missed elbow inside the run
    obs[12, 2, :2] = np.nan
    out = relabel_swaps(obs, np.arange(n), 0.5)
    np.testing.assert_array_equal(out, swapped)
    found = obs[..., 2] > 0
    np.testing.assert_allclose(obs[found][:, :2], truth[found][:, :2])
    # A gap of more than a few frames breaks the chain: nothing is compared across it.
    obs2 = truth.copy()
    obs2[20:] = obs2[20:][:, [0, 4, 5, 6, 1, 2, 3]]
    frames = np.concatenate([np.arange(20), np.arange(20, 30) + 50])
    assert not relabel_swaps(obs2, frames, 0.5).any()
