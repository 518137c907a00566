"""Pose predictions for the next frame from the K_Traj best trajectories (§3.7).

§3.7: "We generate ½ K_PosVerRdr pose predictions at every time step ... the desired number of trajectories is sampled
with replacement from the set of best trajectories with a probability proportional to the trajectory likelihood
determined by the LVA algorithm.  For each trajectory sample, all 3D joint locations are independently filtered over
the current length of the trajectory using a Kalman filter and a constant acceleration dynamical model.  Given the
current state, we perform the prediction update of the Kalman filter for each joint location; a new joint location is
sampled from the predicted states and their estimated covariances.  We obtain a pose prediction from the set of
predicted 3D joint locations by inverse kinematics and constrained nonlinear optimization (Marquardt 1963), with the
last trajectory pose as an initialization."

Steps of :func:`predict_poses`:

1. draw n trajectory indices with replacement, P(m) ∝ exp(score_m) (softmax with the maximum subtracted);
2. Kalman-filter the keypoint tracks of each *distinct* drawn trajectory once
   (:func:`mvpose.temporal.kalman_prediction.filter_tracks`) and predict one frame ahead;
3. for each draw, sample every keypoint coordinate independently from N(predicted mean, predicted variance);
4. inverse kinematics (:func:`mvpose.temporal.inverse_kinematics.inverse_kinematics`) from the trajectory's newest
   pose.

Random numbers come from the caller's numpy Generator in a fixed order (one ``choice``, then one
``standard_normal`` block), so a seed fixes the result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpose.body.body_model import N_ANGLES, BodyModel
from mvpose.errors import MvposeError
from mvpose.temporal.inverse_kinematics import DEFAULT_PRIOR_WEIGHT, inverse_kinematics
from mvpose.temporal.kalman_prediction import ConstantAccelerationModel, filter_tracks, predict


class PosePredictionError(MvposeError, ValueError):
    """An argument of :func:`predict_poses` is malformed (shape, non-finite value, negative count, ...)."""


@dataclass(frozen=True)
class Predictions:
    """n pose predictions for the next frame (§3.7).

    pose : (n, 13) rad (eq. 3 order, within ANGLE_BOUNDS); root : (n, 3) m, world.
    trajectory : (n,) int, index of the trajectory each prediction was drawn from.
    """

    pose: np.ndarray
    root: np.ndarray
    trajectory: np.ndarray


def trajectory_probabilities(trajectory_log_likelihood) -> np.ndarray:
    """(M,) P(m) ∝ exp(score_m), computed stably; −inf scores get probability 0 (at least one must be finite)."""
    s = np.asarray(trajectory_log_likelihood, dtype=np.float64)
    if s.ndim != 1 or s.size == 0:
        raise PosePredictionError(
            f"trajectory_log_likelihood must have shape (M,) with M >= 1 (one LVA score per trajectory); got {s.shape}"
        )
    if np.isnan(s).any() or (s == np.inf).any():
        raise PosePredictionError("trajectory_log_likelihood must not contain NaN or +inf (−inf means probability 0)")
    top = s.max()
    if not np.isfinite(top):
        raise PosePredictionError("trajectory_log_likelihood is −inf everywhere: no trajectory to draw from")
    p = np.exp(s - top)
    return p / p.sum()


def _check(name: str, value, shape: tuple[int, ...], shape_text: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PosePredictionError(f"{name} must be a numeric array of shape {shape_text}") from exc
    if arr.shape != shape:
        raise PosePredictionError(f"{name} must have shape {shape_text} = {shape}; got {arr.shape}")
    return arr


def predict_poses(
    model: BodyModel,
    trajectory_keypoints,
    last_pose,
    last_root,
    trajectory_log_likelihood,
    n: int,
    rng: np.random.Generator,
    kalman: ConstantAccelerationModel,
    *,
    max_iterations: int = 30,
    tolerance_m: float = 1e-5,
    prior_weight: float = DEFAULT_PRIOR_WEIGHT,
) -> Predictions:
    """§3.7: n pose predictions for the next frame from M trajectories of length L.

    trajectory_keypoints : (M, L, 8, 3) m, world, oldest first — the keypoints B (eq. 7) of each trajectory's poses.
    last_pose : (M, 13) rad, last_root : (M, 3) m — each trajectory's newest pose (the IK initialisation).
    trajectory_log_likelihood : (M,) LVA scores (natural log); trajectories are drawn with replacement with
        probability ∝ exp(score) (−inf: never drawn).
    n : number of predictions (½ K_PosVerRdr in the paper); rng : numpy Generator; kalman : the motion model.
    max_iterations, tolerance_m, prior_weight : passed to :func:`inverse_kinematics`.

    Each distinct drawn trajectory is filtered once; each draw samples its 8 keypoints from N(predicted mean,
    predicted variance · I) independently and solves the IK.  Deterministic for a given rng state.
    """
    if not isinstance(model, BodyModel):
        raise PosePredictionError(f"model must be a BodyModel (load_body_model()); got {type(model).__name__}")
    if not isinstance(kalman, ConstantAccelerationModel):
        raise PosePredictionError(f"kalman must be a ConstantAccelerationModel; got {type(kalman).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise PosePredictionError(f"rng must be a numpy Generator (np.random.default_rng(seed)); got {type(rng)}")
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
        raise PosePredictionError(f"n (the number of predictions) must be an integer >= 0; got {n!r}")
    n = int(n)
    prob = trajectory_probabilities(trajectory_log_likelihood)
    m = prob.size
    kp = np.asarray(trajectory_keypoints, dtype=np.float64)
    if kp.ndim != 4 or kp.shape[0] != m or kp.shape[2:] != (8, 3) or kp.shape[1] < 1:
        raise PosePredictionError(
            f"trajectory_keypoints must have shape (M, L, 8, 3) = ({m}, L, 8, 3) with L >= 1 (M from "
            f"trajectory_log_likelihood; the 8 keypoints of eq. 7 per frame, oldest first); got {kp.shape}"
        )
    pose = _check("last_pose", last_pose, (m, N_ANGLES), "(M, 13)")
    root = _check("last_root", last_root, (m, 3), "(M, 3)")
    if not (np.isfinite(pose).all() and np.isfinite(root).all()):
        raise PosePredictionError("last_pose and last_root must be finite (no NaN or inf)")
    if n == 0:
        return Predictions(np.empty((0, N_ANGLES)), np.empty((0, 3)), np.empty(0, dtype=np.int64))

    drawn = rng.choice(m, size=n, replace=True, p=prob)
    distinct, which = np.unique(drawn, return_inverse=True)
    tracks = kp[distinct]
    if not np.isfinite(tracks).all():
        raise PosePredictionError("trajectory_keypoints must be finite (no NaN or inf) for the drawn trajectories")
    mean, cov = filter_tracks(kalman, tracks)
    positions, variance = predict(kalman, mean, cov)
    noise = rng.standard_normal((n, 8, 3))
    targets = positions[which] + np.sqrt(variance[which])[:, None, None] * noise
    ik = inverse_kinematics(
        model,
        targets,
        pose[drawn],
        root[drawn],
        max_iterations=max_iterations,
        tolerance_m=tolerance_m,
        prior_weight=prior_weight,
    )
    return Predictions(pose=ik.pose, root=ik.root, trajectory=drawn.astype(np.int64))
