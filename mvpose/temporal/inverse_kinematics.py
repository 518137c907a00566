"""Inverse kinematics from predicted keypoints (§3.7): bounded Levenberg–Marquardt (Marquardt 1963), batched.

§3.7: "We obtain a pose prediction from the set of predicted 3D joint locations by inverse kinematics and constrained
nonlinear optimization (Marquardt 1963), with the last trajectory pose as an initialization."

For each of N targets t (8, 3) (the keypoints B of eq. 7, world metres) we solve, over q = (π, x) (13 angles in
radians, eq. 3 order, then the root in metres),

    min_q  Σ_k w_k |B_k(q) − t_k|²  +  μ² |π − π_0|²     subject to  lo <= π <= hi  (ANGLE_BOUNDS, ψt free),

starting from (π_0, x_0), the last pose of the trajectory.  Choices of this implementation:

* The keypoints and the analytic Jacobians (axis × (p − pivot) per angle, identity for the root) are those of
  :func:`mvpose.body.kinematics.keypoint_jacobians`; the kernel calls the same forward-kinematics kernels per pose.
* Levenberg–Marquardt with Marquardt's diagonal scaling, (JᵀJ + λ diag(JᵀJ + ε)) δ = −Jᵀr, ε = 1e-6 so a zero
  column is still damped; each pose has its own λ, updated by Nielsen's rule (λ ← λ·max(1/3, 1 − (2ρ − 1)³) after
  an accepted step, λ ← λν, ν ← 2ν after a rejected one).
* Bounds: projected LM with an active set.  An angle on a bound whose gradient points out of the box is held fixed
  for that iteration (removed from the linear system); the step is then projected onto the box.  A step is accepted
  when the (projected) cost decreases.  So an out-of-reach target (a stretched arm beyond its length) ends with the
  elbow on its bound θe = 0 and the wrist on the ray towards the target.  The start is first clipped into the box.
* ψt is unbounded and kept unwrapped (continuous with the trajectory it comes from).
* Unobservable angles: 8 keypoints do not determine every angle — the upper-arm twist ψs when the elbow is straight,
  and nearly the head yaw ψh (the head centre is 1 cm in front of the neck axis in the generic model).  Plain LM
  leaves such an angle where it starts, but a *nearly* singular column (a slightly bent elbow) lets noise in the
  target swing it far.  The small prior μ (``prior_weight``, default 1e-3 m/rad: one radian away from the start
  costs as much as one millimetre of keypoint error) keeps these angles near the initialisation and leaves
  observable angles practically untouched (the shift is ~μ²/|J column|² of the distance, ≈ 1e-5 for a 0.3 m/rad
  column).  ``prior_weight=0`` gives the plain least-squares problem.
* Termination: the weighted RMS keypoint residual falls below ``tolerance_m`` (a start already that close takes 0
  iterations), an accepted step moves the keypoints by less than tolerance_m / 10 (RMS), λ exceeds 1e12, or
  ``max_iterations`` linear solves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpose.body.body_model import KEYPOINT_PART, N_ANGLES, BodyModel
from mvpose.errors import MvposeError
from mvpose.motion.retarget import ANGLE_BOUNDS
from mvpose.temporal import _inverse_kinematics_kernels as _k

#: Batches at least this large use the multi-threaded kernel.
PARALLEL_MIN_POSES = 64
#: Default μ of the prior on the angles (m/rad), see the module docstring.
DEFAULT_PRIOR_WEIGHT = 1e-3
_KEYPOINT_PART = np.asarray(KEYPOINT_PART, dtype=np.int64)
_LO = np.concatenate([ANGLE_BOUNDS[:, 0], np.full(3, -np.inf)])
_HI = np.concatenate([ANGLE_BOUNDS[:, 1], np.full(3, np.inf)])


class InverseKinematicsError(MvposeError, ValueError):
    """An argument of :func:`inverse_kinematics` is malformed (shape, non-finite value, negative weight, ...)."""


@dataclass(frozen=True)
class IKResult:
    """Result of :func:`inverse_kinematics` for N targets.

    pose : (N, 13) rad, within ANGLE_BOUNDS (ψt unwrapped).
    root : (N, 3) m, world.
    rms_m : (N,) weighted RMS keypoint residual sqrt(Σ w_k |B_k − t_k|² / Σ w_k), m (plain RMS for unit weights).
    iterations : (N,) int, LM linear solves taken (0 when the start already meets the tolerance).
    """

    pose: np.ndarray
    root: np.ndarray
    rms_m: np.ndarray
    iterations: np.ndarray


def _as_float(name: str, value, shape_text: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InverseKinematicsError(f"{name} must be a numeric array of shape {shape_text}; got {value!r}") from exc


def _weights(weights, n: int) -> np.ndarray:
    if weights is None:
        return np.ones((n, 8))
    w = _as_float("weights", weights, "(8,) or (N, 8)")
    if w.shape == (8,):
        w = np.broadcast_to(w, (n, 8))
    if w.shape != (n, 8):
        raise InverseKinematicsError(
            f"weights must have shape (8,) or (N, 8) = ({n}, 8), one per keypoint; got {w.shape}"
        )
    if not (np.isfinite(w).all() and (w >= 0).all()):
        raise InverseKinematicsError("weights must be finite and >= 0")
    if n and not (w.sum(axis=1) > 0).all():
        raise InverseKinematicsError("every row of weights needs at least one positive entry (a keypoint to match)")
    return np.ascontiguousarray(w)


def inverse_kinematics(
    model: BodyModel,
    targets,
    init_pose,
    init_root,
    *,
    weights=None,
    max_iterations: int = 30,
    tolerance_m: float = 1e-5,
    prior_weight: float = DEFAULT_PRIOR_WEIGHT,
) -> IKResult:
    """Poses whose keypoints B (eq. 7) best match ``targets`` by bounded Levenberg–Marquardt (§3.7, Marquardt 1963).

    targets : (N, 8, 3) m, world; keypoint order of eq. 7 (torso centre, head centre, l shoulder, elbow, wrist,
        r shoulder, elbow, wrist).
    init_pose : (N, 13) rad, init_root : (N, 3) m — the start (the trajectory's last pose); clipped into the bounds.
    weights : None, (8,) or (N, 8) >= 0, weight of each keypoint's squared error.
    max_iterations : most LM linear solves per pose; tolerance_m : target weighted RMS residual (m).
    prior_weight : μ (m/rad) of the prior μ²|π − π_0|² that holds unobservable angles at the start (module docstring).

    Joint angles stay within :data:`mvpose.motion.retarget.ANGLE_BOUNDS` (ψt free).  See the module docstring for
    the bound handling, the damping and the angles that 8 keypoints cannot determine.
    """
    if not isinstance(model, BodyModel):
        raise InverseKinematicsError(f"model must be a BodyModel (load_body_model()); got {type(model).__name__}")
    t = _as_float("targets", targets, "(N, 8, 3)")
    if t.ndim != 3 or t.shape[1:] != (8, 3):
        raise InverseKinematicsError(
            f"targets must have shape (N, 8, 3): the 8 keypoints of eq. 7 per pose, metres; got {t.shape}"
        )
    n = t.shape[0]
    p0 = _as_float("init_pose", init_pose, "(N, 13)")
    r0 = _as_float("init_root", init_root, "(N, 3)")
    if p0.shape != (n, N_ANGLES):
        raise InverseKinematicsError(f"init_pose must have shape (N, 13) = ({n}, 13) to match targets; got {p0.shape}")
    if r0.shape != (n, 3):
        raise InverseKinematicsError(f"init_root must have shape (N, 3) = ({n}, 3) to match targets; got {r0.shape}")
    for name, arr in (("targets", t), ("init_pose", p0), ("init_root", r0)):
        if not np.isfinite(arr).all():
            raise InverseKinematicsError(f"{name} must be finite (no NaN or inf)")
    w = _weights(weights, n)
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int | np.integer) or max_iterations < 0:
        raise InverseKinematicsError(f"max_iterations must be a non-negative integer; got {max_iterations}")
    if not (np.isfinite(tolerance_m) and tolerance_m >= 0):
        raise InverseKinematicsError(f"tolerance_m must be finite and >= 0 (metres); got {tolerance_m}")
    if not (np.isfinite(prior_weight) and prior_weight >= 0):
        raise InverseKinematicsError(f"prior_weight must be finite and >= 0 (m/rad); got {prior_weight}")

    q_start = np.ascontiguousarray(np.clip(np.concatenate([p0, r0], axis=1), _LO, _HI))
    w_sum = w.sum(axis=1)
    tol_cost = np.ascontiguousarray(tolerance_m**2 * w_sum)
    tol_step = np.ascontiguousarray((0.1 * tolerance_m) ** 2 * w_sum)
    q_out = np.empty((n, 16))
    fit = np.empty(n)
    iterations = np.empty(n, dtype=np.int64)
    kernel = _k.solve_batch if n >= PARALLEL_MIN_POSES else _k.solve_serial
    kernel(
        q_start,
        np.ascontiguousarray(t),
        np.ascontiguousarray(np.sqrt(w)),
        _LO,
        _HI,
        float(prior_weight),
        int(max_iterations),
        tol_cost,
        tol_step,
        model.part_centres,
        model.joint_offsets,
        model.limb_lengths,
        model.dof_part_mask,
        _KEYPOINT_PART,
        q_out,
        fit,
        iterations,
    )
    rms = np.sqrt(fit / np.where(w_sum > 0, w_sum, 1.0)) if n else np.empty(0)
    return IKResult(
        pose=np.ascontiguousarray(q_out[:, :N_ANGLES]),
        root=np.ascontiguousarray(q_out[:, N_ANGLES:]),
        rms_m=rms,
        iterations=iterations,
    )
