"""Local pose optimisation (§3.6.3, eqs. 13–15) on noise-free synthetic silhouettes of 3 views."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import forward_kinematics
from mvpose.body.pose_distance import pose_distance_cm
from mvpose.estimate.estimate_config import CascadeConfig
from mvpose.estimate.local_optimisation import (
    INITIAL_STEP,
    MAX_STEP,
    clamp_to_bounds,
    optimise_candidates,
    optimise_pose,
    step_size_update,
)
from mvpose.motion.retarget import ANGLE_BOUNDS
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.chamfer import average_chamfer, average_chamfer_and_gradient
from mvpose.render.edges import distance_transform, silhouette_edges
from mvpose.render.rasterize import render_silhouette
from mvpose.render.rim_vertices import ContourSampler
from mvpose.train.matching_likelihoods import look_at_camera

TRUTH = np.radians([90, 90, 20, 0, 0, 30, 40, 0, 60, 20, 30, 10, 45.0])
ROOT = np.array([0.1, -0.2, 1.2])


@pytest.fixture(scope="module")
def scene():
    """Generic body at TRUTH, 3 cameras 640x480 at 4.5 m, full-resolution DTs of the silhouette edges."""
    model = load_body_model()
    cams = [
        look_at_camera(f"c{k}", ROOT + 4.5 * np.array([np.cos(a), np.sin(a), 0.0]) + [0, 0, 0.8], ROOT)
        for k, a in enumerate([0.3, 2.4, 4.3])
    ]
    mesh = BodyMesh.from_model(model, 16, 24)
    T = forward_kinematics(model, TRUTH, ROOT).part_transforms[0]
    dts = [distance_transform(silhouette_edges(render_silhouette(mesh, T, c).mask)) for c in cams]
    return model, cams, dts, ContourSampler.from_model(model, 0.01)


def _perturbed(rng, deg=10.0, cm=3.0):
    pose = TRUTH + np.radians(deg) * rng.choice([-1.0, 1.0], 13)
    root = ROOT + 0.01 * cm * rng.choice([-1.0, 1.0], 3) / np.sqrt(3.0)
    return pose, root


def test_recovers_the_truth_from_perturbed_starts(scene):
    model, cams, dts, sampler = scene
    rng = np.random.default_rng(5)
    before, after = [], []
    for _ in range(4):
        pose, root = _perturbed(rng)
        res = optimise_pose(model, pose, root, cams, dts, sampler, CascadeConfig())
        before.append(pose_distance_cm(model, pose, root, TRUTH, ROOT)[0])
        after.append(pose_distance_cm(model, res.pose, res.root, TRUTH, ROOT)[0])
        # the kept best never gets worse, and it is much better than the start
        best = np.minimum.accumulate(res.history)
        assert (np.diff(best) <= 0).all()
        assert res.iterations == 80 and res.history.shape == (80,) and not res.converged
        assert res.d_c_start == pytest.approx(res.history[0])
        assert res.d_c_end < 0.6 * res.d_c_start
        # d_c_end is eq. 10 at the returned pose with its own rims
        T = forward_kinematics(model, res.pose, res.root).part_transforms[0]
        rims = [sampler.rim(T, c) for c in cams]
        assert average_chamfer(rims, dts, cams) == pytest.approx(res.d_c_end, rel=1e-12)
        assert np.all(res.pose >= ANGLE_BOUNDS[:, 0]) and np.all(res.pose <= ANGLE_BOUNDS[:, 1])
    assert np.mean(before) > 8.0
    assert np.mean(after) < 3.0, (before, after)
    assert max(after) < 4.0


def test_eq14_15_two_steps_by_hand():
    a_prev = np.array([0.1, 0.2, 0.05])
    mu, lam = 0.5, 0.9
    g0 = np.array([1.0, -2.0, 4.0])
    v0 = np.zeros(3)
    a0, v1 = step_size_update(a_prev, g0, v0, mu, lam)
    # v_0 = 0: exp(0) = 1, v_1 = a_0 * g_0
    np.testing.assert_allclose(a0, [0.1, 0.2, 0.05])
    np.testing.assert_allclose(v1, [0.1, -0.4, 0.2])
    g1 = np.array([2.0, 1.0, 4.0])
    a1, v2 = step_size_update(a0, g1, v1, mu, lam)
    # a_1 = a_0 exp(mu g_1 v_1): g1*v1 = (0.2, -0.4, 0.8)
    np.testing.assert_allclose(a1, [0.1 * np.exp(0.1), 0.2 * np.exp(-0.2), 0.05 * np.exp(0.4)], rtol=1e-15)
    # v_2 = lam v_1 + a_1 (g_1 - lam v_1)
    expect = [
        0.09 + 0.1 * np.exp(0.1) * (2.0 - 0.09),
        -0.36 + 0.2 * np.exp(-0.2) * (1.0 + 0.36),
        0.18 + 0.05 * np.exp(0.4) * (4.0 - 0.18),
    ]
    np.testing.assert_allclose(v2, expect, rtol=1e-15)
    # sign convention: agreeing gradients (components 0, 2) grow the step size, a sign change (1) shrinks it
    assert a1[0] > a0[0] and a1[2] > a0[2] and a1[1] < a0[1]


def test_descent_follows_eq13_to_15(scene):
    """optimise_pose's first iterates equal a hand-written loop of eqs. 13-15 on the same (fixed) rims."""
    model, cams, dts, sampler = scene
    pose, root = _perturbed(np.random.default_rng(8))
    config = replace(CascadeConfig(), opt_max_iterations=4, opt_epsilon=0.0, opt_mu=0.3)
    res = optimise_pose(model, pose, root, cams, dts, sampler, config, rim_every=100)
    T0 = forward_kinematics(model, pose, root).part_transforms[0]
    rims = [sampler.rim(T0, c) for c in cams]
    q, a, v = np.r_[pose, root], INITIAL_STEP.copy(), np.zeros(16)
    hist = []
    for _ in range(4):
        d, g = average_chamfer_and_gradient(model, forward_kinematics(model, q[:13], q[13:]), rims, dts, cams)
        hist.append(d)
        a = a * np.exp(0.3 * g * v)
        step = np.clip(a * g, -MAX_STEP, MAX_STEP)
        v = 0.9 * v + a * (g - 0.9 * v)
        q = q - step
    np.testing.assert_allclose(res.history, hist, rtol=1e-12)


def _reference_descent(model, pose, root, cams, dts, sampler, config, rim_every):
    """The descent written out in Python on the public functions (rims, eq. 12, eqs. 13-15, re-scoring)."""
    q = clamp_to_bounds(np.r_[pose, root])
    q_start, a, v = q.copy(), INITIAL_STEP.copy(), np.zeros(16)
    best_q, best_d, hist, rims = q.copy(), np.inf, [], None
    for i in range(config.opt_max_iterations):
        fk = forward_kinematics(model, q[:13], q[13:])
        if i % rim_every == 0:
            rims = [sampler.rim(fk.part_transforms[0], c) for c in cams]
        d, g = average_chamfer_and_gradient(model, fk, rims, dts, cams)
        hist.append(d)
        if d < best_d:
            best_d, best_q = d, q.copy()
        if np.linalg.norm(g) < config.opt_epsilon:
            break
        a, v_next = step_size_update(a, g, v, config.opt_mu, config.opt_lambda)
        q = clamp_to_bounds(q - np.clip(a * g, -MAX_STEP, MAX_STEP))
        v = v_next
    fk = forward_kinematics(model, best_q[:13], best_q[13:])
    best_d = average_chamfer([sampler.rim(fk.part_transforms[0], c) for c in cams], dts, cams)
    if best_d > hist[0]:
        best_q, best_d = q_start, hist[0]
    return best_q, best_d, np.array(hist)


def test_kernel_descent_equals_the_python_descent_with_rim_re_extraction(scene):
    """The one-kernel descent (80 iterations, rims every 5) against the same loop on the public functions."""
    model, cams, dts, sampler = scene
    rng = np.random.default_rng(17)
    config = replace(CascadeConfig(), opt_rim_every=5)  # the configuration's value reaches the kernel
    for _ in range(3):
        pose, root = _perturbed(rng, deg=12.0, cm=4.0)
        res = optimise_pose(model, pose, root, cams, dts, sampler, config)
        want_q, want_d, want_hist = _reference_descent(model, pose, root, cams, dts, sampler, config, 5)
        # numpy's vectorised exp and libm's differ in the last bit, so the iterates drift apart slowly.
        # Late iterates oscillate about the minimum and amplify that (4e-5 by iteration 70); the kept best
        # and its D_C agree to 1e-9.
        np.testing.assert_allclose(res.history[:3], want_hist[:3], rtol=1e-12)
        np.testing.assert_allclose(res.history[:40], want_hist[:40], rtol=1e-9)
        np.testing.assert_allclose(res.history, want_hist, rtol=1e-3)
        np.testing.assert_allclose(np.r_[res.pose, res.root], want_q, atol=1e-7)
        assert res.d_c_end == pytest.approx(want_d, rel=1e-7)
        assert res.d_c_start == pytest.approx(want_hist[0], rel=1e-12)
        assert res.d_c_end < 0.6 * res.d_c_start


def test_rim_every_comes_from_the_config_unless_given(scene):
    model, cams, dts, sampler = scene
    pose, root = _perturbed(np.random.default_rng(21), deg=12.0, cm=4.0)
    config = replace(CascadeConfig(), opt_max_iterations=30)
    assert config.opt_rim_every == 10
    by_config = optimise_pose(model, pose, root, cams, dts, sampler, config)
    given = optimise_pose(model, pose, root, cams, dts, sampler, config, rim_every=10)
    np.testing.assert_array_equal(by_config.history, given.history)
    every_3 = optimise_pose(model, pose, root, cams, dts, sampler, config, rim_every=3)
    assert not np.array_equal(every_3.history, given.history)  # the argument wins over the config
    batch = optimise_candidates(
        model, pose[None], root[None], cams, dts, sampler, replace(config, opt_rim_every=3, k_pos_ver_rdr_opt=1)
    )
    np.testing.assert_array_equal(batch[0].history, every_3.history)


def test_bounds_are_respected(scene):
    model, cams, dts, sampler = scene
    pose, root = _perturbed(np.random.default_rng(9))
    pose[8] = -0.3  # left elbow hyper-extended: outside [0, 165°]
    pose[6] = np.radians(185.0)  # left shoulder elevation above 180°
    big = np.r_[np.full(13, 0.05), np.full(3, 1e-3)]  # large steps push against the bounds
    config = replace(CascadeConfig(), opt_max_iterations=20)
    res = optimise_pose(model, pose, root, cams, dts, sampler, config, initial_step=big)
    assert np.all(res.pose >= ANGLE_BOUNDS[:, 0]) and np.all(res.pose <= ANGLE_BOUNDS[:, 1])
    q = np.r_[np.full(13, 10.0), [5.0, -5.0, 5.0]]
    c = clamp_to_bounds(q)
    assert c[2] == 10.0 and (c[13:] == q[13:]).all()  # ψt and the root are free
    np.testing.assert_allclose(np.delete(c[:13], 2), np.delete(ANGLE_BOUNDS[:, 1], 2))


def test_convergence_flag_when_gradient_vanishes(scene):
    model, cams, _, sampler = scene
    flat = [np.zeros((c.size[1], c.size[0]), np.float32) for c in cams]  # D_C = 0, g = 0 everywhere in view
    res = optimise_pose(model, TRUTH, ROOT, cams, flat, sampler, CascadeConfig())
    assert res.converged and res.iterations == 1 and res.d_c_end == 0.0
    np.testing.assert_array_equal(res.pose, TRUTH)
    _, cams, dts, _ = scene
    config = replace(CascadeConfig(), opt_max_iterations=3, opt_epsilon=0.0)
    res = optimise_pose(model, TRUTH, ROOT, cams, dts, sampler, config)
    assert not res.converged and res.iterations == 3


def test_optimise_candidates_takes_the_k_best(scene):
    model, cams, dts, sampler = scene
    rng = np.random.default_rng(10)
    starts = [_perturbed(rng) for _ in range(3)]
    poses = np.array([s[0] for s in starts])
    roots = np.array([s[1] for s in starts])
    config = replace(CascadeConfig(), k_pos_ver_rdr_opt=2, opt_max_iterations=10)
    results = optimise_candidates(model, poses, roots, cams, dts, sampler, config)
    assert len(results) == 2
    for j, res in enumerate(results):
        one = optimise_pose(model, poses[j], roots[j], cams, dts, sampler, config)
        np.testing.assert_array_equal(res.pose, one.pose)
        np.testing.assert_array_equal(res.history, one.history)
    # On threads: the same results, in rank order.
    config3 = replace(config, k_pos_ver_rdr_opt=3)
    serial = optimise_candidates(model, poses, roots, cams, dts, sampler, config3)
    threaded = optimise_candidates(model, poses, roots, cams, dts, sampler, config3, n_threads=2)
    for a, b in zip(serial, threaded, strict=True):
        np.testing.assert_array_equal(a.pose, b.pose)
        np.testing.assert_array_equal(a.root, b.root)


def test_input_errors(scene):
    model, cams, dts, sampler = scene
    config = CascadeConfig()
    with pytest.raises(ValueError, match="dts\\[1\\]"):
        optimise_pose(model, TRUTH, ROOT, cams, [dts[0], dts[1][:-1], dts[2]], sampler, config)
    with pytest.raises(ValueError, match="shape \\(13,\\)"):
        optimise_pose(model, TRUTH[:12], ROOT, cams, dts, sampler, config)
    with pytest.raises(ValueError, match="initial_step"):
        optimise_pose(model, TRUTH, ROOT, cams, dts, sampler, config, initial_step=np.ones(5))
    with pytest.raises(ValueError, match="rim_every"):
        optimise_pose(model, TRUTH, ROOT, cams, dts, sampler, config, rim_every=0)
    with pytest.raises(ValueError, match="one distance transform per camera"):
        optimise_pose(model, TRUTH, ROOT, cams, dts[:2], sampler, config)
    with pytest.raises(ValueError, match="\\(N, 13\\)"):
        optimise_candidates(model, np.zeros((2, 13)), np.zeros((3, 3)), cams, dts, sampler, config)


def test_overflowing_step_sizes_end_the_descent_at_the_best_finite_pose(scene):
    """Step sizes so large that eq. 14 overflows (as on noisy features): the descent stops, nothing is NaN."""
    model, cams, dts, sampler = scene
    pose, root = _perturbed(np.random.default_rng(2))
    res = optimise_pose(model, pose, root, cams, dts, sampler, CascadeConfig(), initial_step=np.full(16, 1e300))
    assert np.isfinite(res.pose).all() and np.isfinite(res.root).all()
    assert np.isfinite(res.d_c_end) and res.d_c_end <= res.d_c_start
    assert res.iterations < 80
