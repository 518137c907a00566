"""Constant-acceleration Kalman filter of §3.7 against a textbook 9-D filter, closed forms and the DARE."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from mvpose.errors import MvposeError
from mvpose.temporal.kalman_prediction import ConstantAccelerationModel, filter_tracks, predict


def textbook_filter(model, track, prior_mean=None, prior_cov=None):
    """Plain predict/update Kalman filter of one 3D point track (L, 3) on the 9-D state (x, y, z) × (p, v, a).

    Returns the filtered mean (3 axes, 3) and covariance (9, 9) at the last frame.  Without a prior, the state at
    the first frame is [z_0, 0, 0] per axis with covariance diag(σ_m², σ_v0², σ_a0²) (the module's convention);
    with one, the first measurement is a normal update of that prior.
    """
    dt = model.dt
    f1 = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    g1 = np.array([[dt**3 / 6], [dt * dt / 2], [dt]])
    eye3 = np.eye(3)
    f = np.kron(eye3, f1)
    q = np.kron(eye3, model.jerk_sigma**2 * (g1 @ g1.T))
    h = np.kron(eye3, np.array([[1.0, 0.0, 0.0]]))
    r = model.measurement_sigma**2 * eye3

    def update(x, p, z):
        s = h @ p @ h.T + r
        k = p @ h.T @ np.linalg.inv(s)
        x = x + k @ (z - h @ x)
        p = (np.eye(9) - k @ h) @ p
        return x, p

    if prior_mean is None:
        x = np.zeros(9)
        x[0::3] = track[0]
        p = np.kron(
            eye3,
            np.diag([model.measurement_sigma**2, model.initial_velocity_sigma**2, model.initial_acceleration_sigma**2]),
        )
    else:
        x, p = update(prior_mean, prior_cov, track[0])
    for z in track[1:]:
        x = f @ x
        p = f @ p @ f.T + q
        x, p = update(x, p, z)
    return x.reshape(3, 3), p


MODEL = ConstantAccelerationModel(dt=1 / 25, jerk_sigma=20.0, measurement_sigma=0.02)


def test_matrices():
    dt = 0.04
    f = MODEL.transition()
    np.testing.assert_allclose(f @ np.array([1.0, 2.0, 3.0]), [1 + 2 * dt + 1.5 * dt * dt, 2 + 3 * dt, 3.0])
    q = MODEL.process_covariance()
    # Piecewise-constant jerk j over one interval: Δp = j dt³/6, Δv = j dt²/2, Δa = j dt.
    gamma = np.array([dt**3 / 6, dt**2 / 2, dt])
    np.testing.assert_allclose(q, 400.0 * np.outer(gamma, gamma))
    assert np.linalg.matrix_rank(q) == 1


@pytest.mark.parametrize("length", [1, 2, 7, 40])
def test_filter_matches_textbook_9d_filter(length):
    rng = np.random.default_rng(3)
    m, j = 3, 8
    t = np.arange(length)[:, None] * MODEL.dt
    tracks = (
        rng.normal(0, 1, (m, 1, j, 3))
        + rng.normal(0, 1, (m, 1, j, 3)) * t[None, :, :, None]
        + rng.normal(0, 0.05, (m, length, j, 3))
    )
    mean, cov = filter_tracks(MODEL, tracks)
    assert mean.shape == (m, j, 3, 3)
    assert cov.shape == (m, 3, 3)
    for mi in range(m):
        for ji in range(j):
            x_ref, p_ref = textbook_filter(MODEL, tracks[mi, :, ji])
            np.testing.assert_allclose(mean[mi, ji], x_ref, rtol=1e-9, atol=1e-9)
            for axis in range(3):
                block = p_ref[3 * axis : 3 * axis + 3, 3 * axis : 3 * axis + 3]
                np.testing.assert_allclose(cov[mi], block, rtol=1e-9, atol=1e-12)
            # Axes are independent: the off-diagonal blocks of the 9-D covariance are zero.
            np.testing.assert_allclose(p_ref[0:3, 3:6], 0.0, atol=0)


def test_initialisation_is_the_flat_position_prior_limit():
    rng = np.random.default_rng(4)
    track = rng.normal(0, 1, (12, 3))
    prior_cov = np.kron(np.eye(3), np.diag([1e6, MODEL.initial_velocity_sigma**2, MODEL.initial_acceleration_sigma**2]))
    x_ref, p_ref = textbook_filter(MODEL, track, prior_mean=np.zeros(9), prior_cov=prior_cov)
    mean, cov = filter_tracks(MODEL, track[None, :, None, :])
    np.testing.assert_allclose(mean[0, 0], x_ref, atol=1e-6)
    np.testing.assert_allclose(cov[0], p_ref[:3, :3], rtol=1e-6, atol=1e-12)


def test_prediction_step_matches_explicit_formula():
    rng = np.random.default_rng(5)
    tracks = rng.normal(0, 1, (4, 9, 8, 3))
    mean, cov = filter_tracks(MODEL, tracks)
    pos, var = predict(MODEL, mean, cov)
    f, q = MODEL.transition(), MODEL.process_covariance()
    for mi in range(4):
        for ji in range(8):
            for axis in range(3):
                assert pos[mi, ji, axis] == pytest.approx((f @ mean[mi, ji, axis])[0], abs=1e-12)
        assert var[mi] == pytest.approx((f @ cov[mi] @ f.T + q)[0, 0], rel=1e-12)


def test_noise_free_constant_acceleration_is_extrapolated_exactly():
    rng = np.random.default_rng(6)
    model = ConstantAccelerationModel(dt=1 / 25, jerk_sigma=1e-3, measurement_sigma=1e-6)
    length = 30
    p0, v0, a0 = rng.normal(0, 1, (3, 5, 8, 3))
    t = np.arange(length + 1)[None, :, None, None] * model.dt
    closed = p0[:, None] + v0[:, None] * t + 0.5 * a0[:, None] * t * t
    tracks = closed[:, :length] + rng.normal(0, 1e-8, closed[:, :length].shape)
    mean, cov = filter_tracks(model, tracks)
    t_last = (length - 1) * model.dt
    np.testing.assert_allclose(mean[..., 0], closed[:, length - 1], atol=1e-7)
    np.testing.assert_allclose(mean[..., 1], v0 + a0 * t_last, atol=1e-3)
    np.testing.assert_allclose(mean[..., 2], a0, atol=5e-2)
    pos, var = predict(model, mean, cov)
    np.testing.assert_allclose(pos, closed[:, length], atol=1e-6)
    assert np.all(np.sqrt(var) < 1e-5)


def test_predicted_variance_grows_with_jerk():
    tracks = np.zeros((1, 20, 1, 3))
    variances = []
    for jerk in (0.0, 1.0, 10.0, 100.0, 1000.0):
        model = ConstantAccelerationModel(dt=1 / 25, jerk_sigma=jerk, measurement_sigma=0.02)
        variances.append(predict(model, *filter_tracks(model, tracks))[1][0])
    assert np.all(np.diff(variances) > 0)


def test_long_tracks_reach_the_riccati_steady_state():
    model = ConstantAccelerationModel(dt=1 / 25, jerk_sigma=20.0, measurement_sigma=0.02)
    f, q = model.transition(), model.process_covariance()
    h = np.array([[1.0, 0.0, 0.0]])
    r = np.array([[model.measurement_sigma**2]])
    # The DARE of the filter: the steady-state *predicted* covariance P⁻.
    p_pred = solve_discrete_are(f.T, h.T, q, r)
    p_filt = p_pred - p_pred @ h.T @ h @ p_pred / (h @ p_pred @ h.T + r)
    mean, cov = filter_tracks(model, np.zeros((2, 400, 1, 3)))
    np.testing.assert_allclose(cov[0], p_filt, rtol=1e-7, atol=1e-14)
    np.testing.assert_allclose(cov[1], cov[0])
    _, var = predict(model, mean, cov)
    assert var[0] == pytest.approx(p_pred[0, 0], rel=1e-7)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.04}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"jerk_sigma": -1.0}, "jerk_sigma"),
        ({"measurement_sigma": float("inf")}, "measurement_sigma"),
        ({"jerk_sigma": 0.0, "measurement_sigma": 0.0}, "measurement_sigma"),
    ],
)
def test_bad_model_parameters(kwargs, message):
    args = {"dt": 0.04, "jerk_sigma": 1.0, "measurement_sigma": 0.01} | kwargs
    with pytest.raises(MvposeError, match=message):
        ConstantAccelerationModel(**args)


def test_bad_tracks_and_states():
    with pytest.raises(MvposeError, match=r"tracks must have shape \(M, L, J, 3\)"):
        filter_tracks(MODEL, np.zeros((3, 10, 8)))
    with pytest.raises(MvposeError, match=r"tracks must have shape"):
        filter_tracks(MODEL, np.zeros((3, 0, 8, 3)))
    bad = np.zeros((2, 5, 8, 3))
    bad[1, 2, 3, 0] = np.nan
    with pytest.raises(MvposeError, match="finite"):
        filter_tracks(MODEL, bad)
    mean, cov = filter_tracks(MODEL, np.zeros((2, 5, 8, 3)))
    with pytest.raises(MvposeError, match=r"cov must have shape \(M, 3, 3\)"):
        predict(MODEL, mean, cov[:1])
    with pytest.raises(MvposeError, match=r"mean must have shape"):
        predict(MODEL, mean[..., :2], cov)
    with pytest.raises(MvposeError, match="ConstantAccelerationModel"):
        filter_tracks("model", np.zeros((2, 5, 8, 3)))
