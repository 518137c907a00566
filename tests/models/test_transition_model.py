"""Tests of the transition model of eq. 17 (mvpose.models.transition_model)."""

from __future__ import annotations

import time
from pathlib import Path

import numba
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.models import _transition_kernels as _k
from mvpose.models.transition_model import (
    CONDITIONAL_KEYPOINTS,
    CONDITIONAL_NAMES,
    MARGINAL_KEYPOINTS,
    MARGINAL_NAMES,
    TransitionModel,
    TransitionModelError,
    table_clips,
)
from mvpose.motion.procedural import generate_motion
from mvpose.sequence.pose_table import PoseTable

SHARED_BVH = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap-bandai-namco" / "bvh"
needs_shared = pytest.mark.skipif(not SHARED_BVH.is_dir(), reason=f"shared BVH takes not found at {SHARED_BVH}")


@pytest.fixture(scope="module")
def body():
    return load_body_model()


@pytest.fixture(scope="module")
def clips():
    """Procedural motion at 120 fps: 6 training clips and 2 held-out clips (smooth, known to be human-speed)."""
    return [generate_motion(seed, 25.0, 120.0) for seed in range(8)]


@pytest.fixture(scope="module")
def model(clips):
    return TransitionModel.fit(clips[:6], 30.0)


def _kp(body, clip, step):
    return keypoints(body, clip.poses[::step], clip.roots[::step])


def _random_walk(rng, n_frames, mu, sigma, sampler=None):
    """Keypoints (F, 8, 3) whose per-frame displacements are iid with the given law (log-normal by default)."""
    n = n_frames - 1
    d = rng.lognormal(mu, sigma, size=(n, 8)) if sampler is None else sampler(rng, (n, 8))
    direction = rng.normal(size=(n, 8, 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    steps = d[..., None] * direction
    return np.concatenate([np.zeros((1, 8, 3)), np.cumsum(steps, axis=0)])


def test_marginals_integrate_to_one(model):
    d = np.geomspace(1e-9, 1e3, 400_001)
    for name in MARGINAL_NAMES:
        p = np.exp(model.marginal_log_pdf_at(name, d))
        assert np.trapezoid(p, d) == pytest.approx(1.0, abs=0.01), name


def test_conditionals_normalised_per_parent_node(model):
    nodes = model.nodes
    for i in range(4):
        # density in u = log d on the nodes: trapezoid + tails (d < d_0: constant p(d); beyond: p ~ d^-2)
        q = np.exp(model.conditional_log_pdf[i] + nodes[None, :])
        mass = np.trapezoid(q, dx=model.du, axis=1) + q[:, 0] + q[:, -1] / (_k.TAIL_POWER - 1)
        np.testing.assert_allclose(mass, 1.0, rtol=1e-9)
    d = np.geomspace(1e-9, 1e3, 200_001)
    for name in CONDITIONAL_NAMES:
        for d_parent in (0.0, 2e-3, 1e-2, 5e-2, 50.0):
            p = np.exp(model.conditional_log_pdf_at(name, d, np.full_like(d, d_parent)))
            # between parent nodes the log-linear interpolation of two normalised rows: within 2 %
            assert np.trapezoid(p, d) == pytest.approx(1.0, abs=0.02), (name, d_parent)


def test_lognormal_parameters_recovered():
    rng = np.random.default_rng(3)
    mu, sigma = np.log(0.012), 0.55
    tracks = [_random_walk(rng, 4001, mu, sigma) for _ in range(5)]
    auto = TransitionModel.fit(tracks, 30.0)
    forced = TransitionModel.fit(tracks, 30.0, marginal="lognormal")
    assert auto.marginal_family == ("lognormal",) * 3
    np.testing.assert_allclose(forced.marginal_params[:, 0], mu, atol=0.02)
    np.testing.assert_allclose(forced.marginal_params[:, 1], sigma, rtol=0.03)
    # the tabulated density matches the closed-form log-normal pdf (up to the floor mixture)
    d = np.geomspace(2e-3, 8e-2, 50)
    ref = -np.log(d * sigma * np.sqrt(2 * np.pi)) - (np.log(d) - mu) ** 2 / (2 * sigma**2)
    np.testing.assert_allclose(forced.marginal_log_pdf_at("torso", d), ref, atol=0.03)


def test_gamma_chosen_for_gamma_data():
    rng = np.random.default_rng(4)
    tracks = [_random_walk(rng, 4001, 0, 0, lambda r, s: r.gamma(3.0, 0.004, size=s)) for _ in range(5)]
    m = TransitionModel.fit(tracks, 30.0)
    assert m.marginal_family == ("gamma",) * 3
    np.testing.assert_allclose(m.marginal_params[:, 0], 3.0, rtol=0.05)
    np.testing.assert_allclose(m.marginal_params[:, 1], 0.004, rtol=0.05)


def _reference_log_likelihood(model, a, b):
    """Eq. 17 by np.interp / RegularGridInterpolator with the kernels' clamping and tail rules."""
    nodes = model.nodes
    u_last = nodes[-1]
    u = np.log(np.maximum(np.linalg.norm(b - a, axis=-1), np.exp(model.u0 - 1.0)))  # (N, 8)
    uc = np.clip(u, nodes[0], u_last)
    tail = -_k.TAIL_POWER * np.maximum(u - u_last, 0.0)
    total = np.zeros(a.shape[0])
    for i, kp in enumerate(MARGINAL_KEYPOINTS):
        total += np.interp(uc[:, kp], nodes, model.marginal_log_pdf[i]) + tail[:, kp]
    for i, (kp_p, kp_c) in enumerate(CONDITIONAL_KEYPOINTS):
        f = RegularGridInterpolator((nodes, nodes), model.conditional_log_pdf[i])
        total += f(np.stack([uc[:, kp_p], uc[:, kp_c]], axis=1)) + tail[:, kp_c]
    return total


def test_log_likelihood_matches_reference_and_matrix(model, clips, body):
    rng = np.random.default_rng(5)
    kp = _kp(body, clips[6], 4)
    a = kp[rng.integers(0, len(kp), 60)]
    b = a + rng.normal(scale=rng.choice([1e-5, 1e-3, 1e-2, 0.1, 3.0], size=(60, 1, 1)), size=a.shape)
    ll = model.log_likelihood(a, b)
    np.testing.assert_allclose(ll, _reference_log_likelihood(model, a, b), rtol=1e-10, atol=1e-9)
    mat = model.log_likelihood_matrix(a[:20], b)
    for i in range(20):
        np.testing.assert_allclose(mat[i], model.log_likelihood(np.repeat(a[i : i + 1], len(b), 0), b), rtol=1e-12)
    assert np.isfinite(model.log_likelihood(a, a)).all()  # zero displacement: finite (floor)
    assert model.log_likelihood(a[0], b[0]).shape == (1,)


@pytest.mark.skipif(numba.config.DISABLE_JIT, reason="timing needs the JIT")
def test_matrix_speed_500x500(model, clips, body):
    kp = _kp(body, clips[6], 1)
    rng = np.random.default_rng(6)
    a, b = kp[rng.integers(0, len(kp), 500)], kp[rng.integers(0, len(kp), 500)]
    model.log_likelihood_matrix(a[:2], b[:2])  # compile
    t = time.perf_counter()
    model.log_likelihood_matrix(a, b)
    assert time.perf_counter() - t < 1.0


def test_frame_rate_rescaling_exact_on_tables(model):
    d = np.geomspace(1e-3, 0.2, 40)
    fast = model.at_frame_rate(60.0)
    for name in MARGINAL_NAMES:
        # d at 60 fps is half d at 30 fps: p60(d/2) = 2 p30(d)
        np.testing.assert_allclose(
            fast.marginal_log_pdf_at(name, d / 2), model.marginal_log_pdf_at(name, d) + np.log(2)
        )
    back = fast.at_frame_rate(30.0)
    np.testing.assert_allclose(back.marginal_log_pdf, model.marginal_log_pdf, atol=1e-12)
    assert back.u0 == pytest.approx(model.u0)


@pytest.mark.parametrize("fps", [20.0, 60.0])
def test_frame_rate_rescaling_matches_direct_fit(clips, model, body, fps):
    rescaled = model.at_frame_rate(fps)
    direct = TransitionModel.fit(clips[:6], fps)
    step = round(120 / fps)
    held = [_kp(body, c, step) for c in clips[6:]]
    ll_rescaled = np.mean(np.concatenate([rescaled.log_likelihood(k[:-1], k[1:]) for k in held]))
    ll_direct = np.mean(np.concatenate([direct.log_likelihood(k[:-1], k[1:]) for k in held]))
    # within 0.1 nats per factor of eq. 17 of the direct fit
    assert abs(ll_rescaled - ll_direct) < 0.7, (ll_rescaled, ll_direct)
    d = np.geomspace(1e-3, 0.1, 30)
    for name in MARGINAL_NAMES:
        p_r = np.exp(rescaled.marginal_log_pdf_at(name, d))
        p_d = np.exp(direct.marginal_log_pdf_at(name, d))
        # same median displacement within 10 %
        med = [np.interp(0.5, np.cumsum(p * np.gradient(d)) / np.sum(p * np.gradient(d)), d) for p in (p_r, p_d)]
        assert med[0] == pytest.approx(med[1], rel=0.1), name


def test_real_motion_more_likely_than_shuffled(model, clips, body):
    rng = np.random.default_rng(7)
    for clip in clips[6:]:
        kp = _kp(body, clip, 4)
        real = model.log_likelihood(kp[:-1], kp[1:]).mean()
        shuffled = kp[rng.permutation(len(kp))]
        assert real > model.log_likelihood(shuffled[:-1], shuffled[1:]).mean() + 10.0


def test_arrays_round_trip_through_hdf5(model, tmp_path):
    h5py = pytest.importorskip("h5py")
    with h5py.File(tmp_path / "m.h5", "w") as f:
        g = f.create_group("transition_model")
        for k, v in model.to_arrays().items():
            g[k] = v
    with h5py.File(tmp_path / "m.h5", "r") as f:
        back = TransitionModel.from_arrays(f["transition_model"])
    for name in ("marginal_log_pdf", "conditional_log_pdf", "counts", "marginal_params"):
        np.testing.assert_array_equal(getattr(back, name), getattr(model, name))
    assert (back.frame_rate, back.n_frames, back.n_pairs, back.sources) == (
        model.frame_rate,
        model.n_frames,
        model.n_pairs,
        model.sources,
    )
    assert back.marginal_family == model.marginal_family
    arrays = model.to_arrays()
    del arrays["counts"]
    with pytest.raises(TransitionModelError, match="counts"):
        TransitionModel.from_arrays(arrays)
    arrays = model.to_arrays()
    arrays["conditional_log_pdf"] = arrays["conditional_log_pdf"][:, :-1]
    with pytest.raises(TransitionModelError, match="malformed"):
        TransitionModel.from_arrays(arrays)


def test_fit_tables_equals_fit_on_clips(clips, body):
    clip = clips[0]
    sub = slice(0, None, 4)  # 30 fps
    poses, roots = clip.poses[sub], clip.roots[sub]
    n = len(poses)
    frame = np.arange(n)
    frame[n // 2 :] += 5  # a gap: two runs
    table = PoseTable(frame, frame / 30.0, np.zeros(n, int), poses, roots, keypoints(body, poses, roots))
    runs = table_clips(table)
    assert [r.n_frames for r in runs] == [n // 2, n - n // 2]
    from_table = TransitionModel.fit_tables([table], 30.0, body=body)
    kp = keypoints(body, poses, roots)
    direct = TransitionModel.fit([kp[: n // 2], kp[n // 2 :]], 30.0)
    np.testing.assert_allclose(from_table.marginal_log_pdf, direct.marginal_log_pdf, atol=1e-9)
    assert from_table.n_pairs == n - 2


def test_bad_input_is_refused(model):
    with pytest.raises(TransitionModelError, match="frame_rate"):
        TransitionModel.fit([np.zeros((5, 8, 3))], 0.0)
    with pytest.raises(TransitionModelError, match=r"\(F, 8, 3\)"):
        TransitionModel.fit([np.zeros((5, 7, 3))], 30.0)
    with pytest.raises(TransitionModelError, match="no training"):
        TransitionModel.fit([], 30.0)
    with pytest.raises(TransitionModelError, match="marginal"):
        TransitionModel.fit([np.zeros((5, 8, 3))], 30.0, marginal="cauchy")
    with pytest.raises(TransitionModelError, match="kp_next"):
        model.log_likelihood(np.zeros((3, 8, 3)), np.zeros((2, 8, 3)))
    with pytest.raises(TransitionModelError, match="unknown factor"):
        model.marginal_log_pdf_at("head", [0.01])


def test_plot_writes_png(model, tmp_path):
    pytest.importorskip("matplotlib")
    from mvpose.train.transition_plot import plot_transition_model

    out = plot_transition_model(model, tmp_path / "transition.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
@pytest.mark.shared_data
@needs_shared
def test_fit_on_shared_training_takes(body):
    from mvpose.motion.bvh import read_bvh
    from mvpose.motion.retarget import retarget_bvh
    from mvpose.motion.takes import split_takes

    bench, train = split_takes(SHARED_BVH)
    n_frames = {p: read_bvh(p).n_frames for p in train}
    assert sum(n_frames.values()) > 10_000  # 12,851 frames at 30 fps in the shared set
    assert not set(bench) & set(train)
    shortest = sorted(train, key=lambda p: n_frames[p])[:5]
    clips = [retarget_bvh(read_bvh(p), body) for p in shortest]
    m = TransitionModel.fit(clips[:4], 30.0, body=body)
    assert m.n_frames == sum(n_frames[p] for p in shortest[:4])
    assert all(str(p) in m.sources for p in shortest[:4])
    kp = keypoints(body, clips[4].poses, clips[4].roots)
    real = m.log_likelihood(kp[:-1], kp[1:]).mean()
    shuffled = kp[np.random.default_rng(8).permutation(len(kp))]
    assert real > m.log_likelihood(shuffled[:-1], shuffled[1:]).mean() + 5.0
