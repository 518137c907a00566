"""Constant-acceleration Kalman filtering of keypoint tracks and one-step prediction (§3.7).

§3.7: "all 3D joint locations are independently filtered over the current length of the trajectory using a Kalman
filter and a constant acceleration dynamical model.  Given the current state, we perform the prediction update of the
Kalman filter for each joint location".  The joint locations are the keypoints B of eq. 7 (metres, world frame).

Model (per joint and per world axis, independently): state s = [p, v, a] (m, m/s, m/s²),

    s_k = F s_{k-1} + Γ j_k,   F = [[1, Δt, Δt²/2], [0, 1, Δt], [0, 0, 1]],   Γ = [Δt³/6, Δt²/2, Δt]ᵀ,
    z_k = p_k + e_k,           e_k ~ N(0, σ_m²),

with a *piecewise-constant white jerk* j_k ~ N(0, σ_j²) held over each frame interval, so Q = σ_j² Γ Γᵀ (the
third-order analogue of Bar-Shalom's piecewise-constant white-acceleration model; rank one, not the continuous
white-noise-jerk Q).  The paper fixes neither the noise model nor the initialisation; ours is documented here.

Initialisation: the filtered state at the first frame of a track is [z_0, 0, 0] with covariance
diag(σ_m², σ_v0², σ_a0²), i.e. the posterior of a flat prior on the position after the first measurement and a
zero-mean prior of std σ_v0 / σ_a0 on velocity and acceleration.

Because H, R, Q and the prior are the same for every joint and axis, and all tracks in one call have the same length
L, the covariance recursion (and so the Kalman gains) does not depend on the data: one 3×3 covariance serves every
track, joint and axis.  The filtered mean is then linear in the measurements, x_{L-1} = Σ_k W_k z_k, and the weights
W (L, 3) are computed once per (model, L) by running the gain recursion backwards; filtering M tracks of J joints is a
single (M·J·3, L) × (L, 3) product.  This is the textbook filter exactly (tests compare it with a plain 9-D
predict/update loop), only reordered.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mvpose.errors import MvposeError


class KalmanInputError(MvposeError, ValueError):
    """A Kalman model parameter or a track array is malformed (shape, non-finite value, non-positive time step)."""


@dataclass(frozen=True)
class ConstantAccelerationModel:
    """Constant-acceleration dynamics of one keypoint coordinate (§3.7), driven by piecewise-constant white jerk.

    dt : s, time between frames (1 / frame rate).
    jerk_sigma : m/s³, std of the jerk held constant over each frame interval (process noise).
    measurement_sigma : m, std of each measured keypoint coordinate.
    initial_velocity_sigma : m/s, prior std of the velocity at the first frame of a track.
    initial_acceleration_sigma : m/s², prior std of the acceleration at the first frame of a track.
    """

    dt: float
    jerk_sigma: float
    measurement_sigma: float
    initial_velocity_sigma: float = 1.0
    initial_acceleration_sigma: float = 10.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise KalmanInputError(
                f"ConstantAccelerationModel.dt must be a positive number of seconds (1 / frame rate); got {self.dt}"
            )
        for name in ("jerk_sigma", "measurement_sigma", "initial_velocity_sigma", "initial_acceleration_sigma"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise KalmanInputError(f"ConstantAccelerationModel.{name} must be finite and >= 0; got {value}")
        if self.measurement_sigma == 0 and self.jerk_sigma == 0:
            raise KalmanInputError(
                "ConstantAccelerationModel needs measurement_sigma > 0 or jerk_sigma > 0 (both zero makes the "
                "innovation covariance singular once the state is known); set a small measurement_sigma"
            )

    def transition(self) -> np.ndarray:
        """(3, 3) F mapping [p, v, a] of one axis from one frame to the next."""
        dt = self.dt
        return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])

    def noise_gain(self) -> np.ndarray:
        """(3,) Γ: the effect on [p, v, a] of a unit jerk held over one frame interval."""
        dt = self.dt
        return np.array([dt**3 / 6.0, 0.5 * dt * dt, dt])

    def process_covariance(self) -> np.ndarray:
        """(3, 3) Q = σ_j² Γ Γᵀ of the piecewise-constant white-jerk model (m², m²/s, ...)."""
        g = self.noise_gain()
        return self.jerk_sigma**2 * np.outer(g, g)

    def initial_covariance(self) -> np.ndarray:
        """(3, 3) covariance of the filtered state at the first frame: diag(σ_m², σ_v0², σ_a0²)."""
        return np.diag([self.measurement_sigma**2, self.initial_velocity_sigma**2, self.initial_acceleration_sigma**2])


@lru_cache(maxsize=64)
def _filter_weights(model: ConstantAccelerationModel, length: int) -> tuple[np.ndarray, np.ndarray]:
    """Weights W (L, 3) with filtered mean at the last frame = Σ_k W[k] z_k, and that mean's covariance (3, 3).

    Runs the (data-independent) covariance recursion forwards, storing each update's A_k = (I − K_k H) F and gain
    K_k, then accumulates the products Φ_k = A_{L-1} ⋯ A_{k+1} backwards: W[k] = Φ_k K_k, with K_0 = [1, 0, 0]
    (the first measurement sets the position).
    """
    f = model.transition()
    q = model.process_covariance()
    r = model.measurement_sigma**2
    cov = model.initial_covariance()
    a_mats = np.empty((length, 3, 3))
    gains = np.empty((length, 3))
    gains[0] = (1.0, 0.0, 0.0)
    a_mats[0] = 0.0
    for k in range(1, length):
        pred = f @ cov @ f.T + q
        gain = pred[:, 0] / (pred[0, 0] + r)
        i_kh = np.eye(3)
        i_kh[:, 0] -= gain
        # Joseph form: symmetric and positive semi-definite even with a tiny measurement noise.
        cov = i_kh @ pred @ i_kh.T + r * np.outer(gain, gain)
        gains[k] = gain
        a_mats[k] = i_kh @ f
    weights = np.empty((length, 3))
    phi = np.eye(3)
    for k in range(length - 1, -1, -1):
        weights[k] = phi @ gains[k]
        phi = phi @ a_mats[k]
    cov = 0.5 * (cov + cov.T)
    weights.flags.writeable = False
    cov.flags.writeable = False
    return weights, cov


def _as_tracks(tracks) -> np.ndarray:
    arr = np.asarray(tracks, dtype=np.float64)
    if arr.ndim != 4 or arr.shape[3] != 3 or arr.shape[1] < 1:
        raise KalmanInputError(
            "tracks must have shape (M, L, J, 3): M tracks of L >= 1 frames (oldest first) of J 3D points in "
            f"metres; got {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise KalmanInputError("tracks must be finite (no NaN or inf); remove or fill the missing frames first")
    return arr


def filter_tracks(model: ConstantAccelerationModel, tracks) -> tuple[np.ndarray, np.ndarray]:
    """Kalman-filter every joint of every track with the constant-acceleration model (§3.7).

    tracks : (M, L, J, 3) world metres, oldest frame first; all tracks have the same length L.

    Returns the filtered state at the last frame, mean (M, J, 3 axes, 3) = [p, v, a] per axis (m, m/s, m/s²), and
    its covariance (M, 3, 3).  With isotropic noise and equal track lengths the covariance is the same for every
    track, joint and axis (it does not depend on the data), so the M copies are equal.
    """
    if not isinstance(model, ConstantAccelerationModel):
        raise KalmanInputError(f"model must be a ConstantAccelerationModel; got {type(model).__name__}")
    arr = _as_tracks(tracks)
    m, length = arr.shape[:2]
    weights, cov = _filter_weights(model, length)
    mean = np.tensordot(arr, weights, axes=([1], [0]))  # (M, J, 3 axes, 3 states)
    return mean, np.broadcast_to(cov, (m, 3, 3)).copy()


def predict(model: ConstantAccelerationModel, mean, cov) -> tuple[np.ndarray, np.ndarray]:
    """One Kalman prediction step from the filtered state (§3.7).

    mean : (M, J, 3, 3) filtered [p, v, a] per joint and axis; cov : (M, 3, 3) its covariance (shared by joints/axes).
    Returns the predicted positions (M, J, 3) m and their per-coordinate variance (M,) m² (the [0, 0] entry of
    F P Fᵀ + Q).
    """
    if not isinstance(model, ConstantAccelerationModel):
        raise KalmanInputError(f"model must be a ConstantAccelerationModel; got {type(model).__name__}")
    mu = np.asarray(mean, dtype=np.float64)
    p = np.asarray(cov, dtype=np.float64)
    if mu.ndim != 4 or mu.shape[2:] != (3, 3):
        raise KalmanInputError(f"mean must have shape (M, J, 3, 3) ([p, v, a] per joint and axis); got {mu.shape}")
    if p.shape != (mu.shape[0], 3, 3):
        raise KalmanInputError(f"cov must have shape (M, 3, 3) = ({mu.shape[0]}, 3, 3) to match mean; got {p.shape}")
    if not (np.isfinite(mu).all() and np.isfinite(p).all()):
        raise KalmanInputError("mean and cov must be finite (no NaN or inf)")
    f0 = model.transition()[0]
    positions = mu @ f0
    variance = np.einsum("i,mij,j->m", f0, p, f0) + model.process_covariance()[0, 0]
    return positions, variance
