import numpy as np
import pytest

from mvpose.baseline.papf import (
    DEFAULT_PARTITIONS,
    DOF_NAMES,
    PAPFConfig,
    PAPFTracker,
    annealing_exponent,
    as_covariance,
    default_diffusion_covariance,
    diffuse,
    diffusion_covariance_from_motion,
    load_papf_config,
    papf_config_from_dict,
    parse_partition,
    survival_rate,
    systematic_resample,
)
from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.errors import ConfigError, MvposeError
from mvpose.motion.clip import MotionClip
from mvpose.motion.retarget import ANGLE_BOUNDS

MODEL = load_body_model()
POSE_STAR = np.radians([90.0, 95.0, 20.0, -10.0, 15.0, 40.0, 60.0, 10.0, 50.0, 30.0, 80.0, -10.0, 70.0])
ROOT_STAR = np.array([0.3, -0.2, 1.2])
KP_STAR = keypoints(MODEL, POSE_STAR, ROOT_STAR)[0]
#: Per-DOF sigmas of the synthetic tests: 3° per angle, 1 cm per root coordinate.
SIGMAS = np.concatenate([np.full(13, np.radians(3.0)), np.full(3, 0.01)])


def keypoint_log_likelihood(poses, roots, sigma_m=0.03):
    """A synthetic likelihood with its maximum at (π*, x*): −‖B(π, x) − B(π*, x*)‖² / σ²."""
    return -((keypoints(MODEL, poses, roots) - KP_STAR) ** 2).sum(axis=(1, 2)) / sigma_m**2


def keypoint_error_cm(pose, root):
    return 100.0 * np.linalg.norm(keypoints(MODEL, pose, root)[0] - KP_STAR, axis=1).mean()


def perturbed_start(seed=1):
    rng = np.random.default_rng(seed)
    return POSE_STAR + np.radians(rng.uniform(-10, 10, 13)), ROOT_STAR + rng.uniform(-0.05, 0.05, 3)


# ----------------------------------------------------------------------------- configuration
def test_default_config_is_the_papers_and_partitions_follow_the_hierarchy():
    c = PAPFConfig()
    assert (c.layers, c.particles, c.survival_rate) == (4, 200, 0.5)
    names = [[DOF_NAMES[i] for i in d] for d in c.partition_dofs()]
    assert names[0] == ["phi_t", "theta_t", "psi_t", "root_x", "root_y", "root_z"]
    assert names[1] == ["phi_h", "psi_h", "phi_s_l", "theta_s_l", "phi_s_r", "theta_s_r"]
    assert names[2] == ["psi_s_l", "theta_e_l", "psi_s_r", "theta_e_r"]
    assert names[3] == list(DOF_NAMES)
    assert parse_partition("psi_t+root_z").tolist() == [2, 15]


def test_config_errors_name_the_problem():
    with pytest.raises(ConfigError, match="unknown term 'elbow'"):
        parse_partition("torso+elbow")
    with pytest.raises(ConfigError, match="one partition and one diffusion_scale per layer"):
        PAPFConfig(layers=3)
    with pytest.raises(ConfigError, match="never diffuse"):
        PAPFConfig(layers=1, partitions=("torso",), diffusion_scale=(1.0,))
    with pytest.raises(ConfigError, match=r"papf.toml.*particles"):
        papf_config_from_dict({"particles": 1}, "papf.toml")
    c = papf_config_from_dict({"particles": 50, "seed": 3}, "papf.toml")
    assert c == PAPFConfig(particles=50, seed=3) and papf_config_from_dict(c.to_dict(), "x") == c


def test_load_papf_config(tmp_path):
    path = tmp_path / "papf.toml"
    path.write_text('particles = 100\nestimate = "best"\n')
    assert load_papf_config(path) == PAPFConfig(particles=100, estimate="best")
    assert load_papf_config(None) == PAPFConfig()
    path.write_text("particle = 100\n")
    with pytest.raises(ConfigError, match="unknown key"):
        load_papf_config(path)


# ----------------------------------------------------------------------------- annealing pieces
def test_annealing_exponent_reaches_the_survival_rate():
    rng = np.random.default_rng(0)
    ll = rng.normal(0.0, 5.0, 200)
    beta, w, alpha = annealing_exponent(ll, 0.5)
    assert beta > 0 and abs(alpha - 0.5) < 1e-6
    direct = np.exp(beta * (ll - ll.max()))
    np.testing.assert_allclose(w, direct / direct.sum(), rtol=1e-12)
    # Effective sample size computed independently: 1 / Σ w² of the normalised weights.
    assert abs(1.0 / np.sum(w**2) / 200 - alpha) < 1e-12
    # Scale-free: multiplying the log-likelihood by c divides β by c and leaves the weights alone.
    beta2, w2, _ = annealing_exponent(10.0 * ll, 0.5)
    assert beta2 == pytest.approx(beta / 10.0, rel=1e-6)
    np.testing.assert_allclose(w2, w, atol=1e-9)
    # A harder rate needs a larger β.
    assert annealing_exponent(ll, 0.2)[0] > beta


def test_annealing_exponent_degenerate_inputs():
    beta, w, alpha = annealing_exponent(np.full(10, -3.0), 0.5)
    assert beta == 0.0 and alpha == pytest.approx(1.0) and np.allclose(w, 0.1)
    ll = np.array([0.0, -1.0, -np.inf, np.nan])
    _, w, _ = annealing_exponent(np.where(np.isnan(ll), -np.inf, ll), 0.5)
    assert w[2] == 0.0 and w[3] == 0.0 and w.sum() == pytest.approx(1.0)
    assert survival_rate(np.array([1.0, 0.0, 0.0, 0.0])) == 0.25


def test_systematic_resampling_counts():
    rng = np.random.default_rng(4)
    w = rng.random(50) ** 3
    w /= w.sum()
    idx = systematic_resample(w, rng)
    counts = np.bincount(idx, minlength=50)
    assert counts.sum() == 50
    # Systematic resampling draws particle i floor(N w_i) or ceil(N w_i) times.
    assert np.all(counts >= np.floor(50 * w) - 1e-9) and np.all(counts <= np.ceil(50 * w) + 1e-9)


def test_diffuse_changes_only_the_given_dofs_and_respects_bounds():
    rng = np.random.default_rng(0)
    states = np.tile(np.concatenate([POSE_STAR, ROOT_STAR]), (500, 1))
    lo = np.concatenate([ANGLE_BOUNDS[:, 0], np.full(3, -np.inf)])
    hi = np.concatenate([ANGLE_BOUNDS[:, 1], np.full(3, np.inf)])
    dofs = np.array([8, 12])
    out = diffuse(states, dofs, np.diag([2.0, 2.0]), rng, lo, hi)
    others = np.setdiff1d(np.arange(16), dofs)
    np.testing.assert_array_equal(out[:, others], states[:, others])
    assert np.all(out >= lo) and np.all(out <= hi)
    assert np.any(out[:, 8] == hi[8]) and np.any(out[:, 8] == lo[8])  # clipped at both elbow bounds


# ----------------------------------------------------------------------------- the filter
def test_annealing_moves_a_perturbed_start_to_the_optimum():
    start_pose, start_root = perturbed_start()
    tracker = PAPFTracker(MODEL, PAPFConfig(), SIGMAS)
    tracker.initialise(start_pose, start_root)
    e0 = keypoint_error_cm(start_pose, start_root)
    assert e0 > 7.0
    pose, root, ll = tracker.step(keypoint_log_likelihood, np.random.default_rng([0, 0]))
    layer_errors = [
        keypoint_error_cm(rec.weights @ rec.states[:, :13], rec.weights @ rec.states[:, 13:])
        for rec in tracker.last_step.layers
    ]
    # Far from the optimum every annealing layer (torso, upper arms, forearms, all) reduces the error.
    assert e0 > layer_errors[0] > layer_errors[1] > layer_errors[2] > layer_errors[3], layer_errors
    assert ll == pytest.approx(keypoint_log_likelihood(pose[None], root[None])[0])
    assert all(abs(rec.survival - 0.5) < 1e-3 for rec in tracker.last_step.layers)
    for f in range(1, 6):
        pose, root, _ = tracker.step(keypoint_log_likelihood, np.random.default_rng([0, f]))
    assert keypoint_error_cm(pose, root) < 1.5
    # The carried set is ranked by log-likelihood and its weights are normalised.
    assert np.all(np.diff(tracker.log_likelihood) <= 0) and tracker.weights.sum() == pytest.approx(1.0)


def test_each_layer_changes_only_the_dofs_of_its_partition():
    tracker = PAPFTracker(MODEL, PAPFConfig(particles=60), SIGMAS)
    tracker.initialise(*perturbed_start(2))
    tracker.step(keypoint_log_likelihood, np.random.default_rng(1))  # spread the set first
    previous = tracker.states.copy()
    tracker.step(keypoint_log_likelihood, np.random.default_rng(2))
    for rec, spec in zip(tracker.last_step.layers, DEFAULT_PARTITIONS, strict=True):
        others = np.setdiff1d(np.arange(16), parse_partition(spec))
        parent_rows = {tuple(row) for row in previous[:, others]}
        # Every particle's other DOFs are exactly those of a particle of the previous layer ...
        assert all(tuple(row) in parent_rows for row in rec.states[:, others]), spec
        # ... and its own DOFs were diffused.
        if others.size:
            moved = ~np.isin(rec.states[:, rec.dofs], previous[:, rec.dofs])
            assert moved.all(), spec
        previous = rec.states


def test_deterministic_under_the_seed():
    def run(seed):
        tracker = PAPFTracker(MODEL, PAPFConfig(particles=40), SIGMAS)
        tracker.initialise(*perturbed_start())
        out = [tracker.step(keypoint_log_likelihood, np.random.default_rng([seed, f])) for f in range(3)]
        return np.concatenate([np.concatenate([p, r, [ll]]) for p, r, ll in out]), tracker.states

    a, sa = run(7)
    b, sb = run(7)
    c, _ = run(8)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sa, sb)
    assert not np.array_equal(a, c)


def test_restored_state_continues_like_the_original():
    cfg = PAPFConfig(particles=40)
    t1 = PAPFTracker(MODEL, cfg, SIGMAS)
    t1.initialise(*perturbed_start())
    t1.step(keypoint_log_likelihood, np.random.default_rng(0))
    t2 = PAPFTracker(MODEL, cfg, SIGMAS)
    t2.set_state(t1.states.copy(), t1.weights.copy(), t1.log_likelihood.copy(), *t1.estimate)
    a = t1.step(keypoint_log_likelihood, np.random.default_rng(1))
    b = t2.step(keypoint_log_likelihood, np.random.default_rng(1))
    np.testing.assert_array_equal(np.concatenate([a[0], a[1]]), np.concatenate([b[0], b[1]]))


def test_best_estimate_and_predict():
    tracker = PAPFTracker(MODEL, PAPFConfig(particles=40, estimate="best"), SIGMAS)
    tracker.initialise(POSE_STAR, ROOT_STAR)
    pose, root, ll = tracker.step(keypoint_log_likelihood, np.random.default_rng(0))
    np.testing.assert_array_equal(np.concatenate([pose, root]), tracker.states[0])
    assert ll == tracker.log_likelihood.max()
    before = tracker.states.copy()
    pose, root, ll = tracker.predict(np.random.default_rng(1))
    assert np.isnan(ll) and np.allclose(tracker.weights, 1 / 40)
    np.testing.assert_allclose(np.concatenate([pose, root]), tracker.states.mean(axis=0))
    assert not np.isin(tracker.states[:, 0], before[:, 0]).any()  # every DOF diffused


def test_tracker_input_errors():
    with pytest.raises(MvposeError, match=r"\(16, 16\) or \(16,\)"):
        PAPFTracker(MODEL, PAPFConfig(), np.eye(3))
    tracker = PAPFTracker(MODEL, PAPFConfig(particles=10), SIGMAS)
    with pytest.raises(MvposeError, match="initialise"):
        tracker.step(keypoint_log_likelihood, np.random.default_rng(0))
    tracker.initialise(POSE_STAR, ROOT_STAR)
    with pytest.raises(MvposeError, match=r"must return \(10,\)"):
        tracker.step(lambda p, r: np.zeros(3), np.random.default_rng(0))


# ----------------------------------------------------------------------------- motion covariance
def _clip(n, rate, seed=0):
    rng = np.random.default_rng(seed)
    poses = np.cumsum(rng.normal(0, 0.02, (n, 13)), axis=0) + POSE_STAR
    roots = np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0) + ROOT_STAR
    return MotionClip(rate, poses, roots, np.zeros((n, 2, 4, 3)), f"synthetic:{seed}")


def test_covariance_from_motion_is_the_second_moment_of_frame_changes():
    clips = [_clip(30, 20.0, 0), _clip(12, 20.0, 1)]
    cov = diffusion_covariance_from_motion(clips, 20.0)
    rows = []
    for c in clips:
        for f in range(1, c.n_frames):
            rows.append(np.concatenate([c.poses[f] - c.poses[f - 1], c.roots[f] - c.roots[f - 1]]))
    expected = np.zeros((16, 16))
    for r in rows:
        expected += np.outer(r, r)
    np.testing.assert_allclose(cov, expected / len(rows), rtol=1e-12)
    # (poses, roots) pairs give the same.
    np.testing.assert_allclose(diffusion_covariance_from_motion([(c.poses, c.roots) for c in clips], 20.0), cov)


def test_covariance_resamples_wraps_and_drops_flips():
    fast = _clip(41, 40.0, 2)
    slow = diffusion_covariance_from_motion([fast], 20.0)  # every other frame of the 40 fps clip
    d = np.diff(np.column_stack([fast.poses, fast.roots])[::2], axis=0)
    np.testing.assert_allclose(slow, d.T @ d / len(d), rtol=1e-9, atol=1e-15)
    poses = np.zeros((3, 13))
    poses[:, 2] = [np.pi - 0.01, -np.pi + 0.01, -np.pi + 0.03]  # ψt across ±180°: +0.02, +0.02 rad
    roots = np.zeros((3, 3))
    cov = diffusion_covariance_from_motion([(poses, roots)], 20.0)
    assert cov[2, 2] == pytest.approx(0.02**2)
    poses[2, 5] = np.radians(90.0)  # a 90° jump of φs in one frame is an IK flip: that pair is left out
    cov = diffusion_covariance_from_motion([(poses, roots)], 20.0)
    assert cov[2, 2] == pytest.approx(0.02**2 / 1) and cov[5, 5] == 0.0
    with pytest.raises(MvposeError, match="keypoint track"):
        diffusion_covariance_from_motion([np.zeros((5, 8, 3))], 20.0)
    with pytest.raises(MvposeError, match="no motion"):
        diffusion_covariance_from_motion([(poses[:1], roots[:1])], 20.0)


def test_default_covariance_from_procedural_motion():
    c20 = default_diffusion_covariance(20.0)
    c40 = default_diffusion_covariance(40.0)
    assert c20.shape == (16, 16) and np.allclose(c20, c20.T) and np.linalg.eigvalsh(c20).min() > -1e-15
    np.testing.assert_array_equal(c20, default_diffusion_covariance(20.0))
    sigma = np.sqrt(np.diag(c20))
    assert np.all(np.degrees(sigma[:13]) > 0.05) and np.all(np.degrees(sigma[:13]) < 10.0)
    assert np.all(sigma[13:] < 0.05)
    # Twice the frame rate, about half the change per frame (smooth motion).
    ratio = np.sqrt(np.diag(c40)) / sigma
    assert np.all((ratio > 0.4) & (ratio < 0.6)), ratio
    np.testing.assert_allclose(as_covariance(sigma), np.diag(sigma**2))
