"""Local pose optimisation of the best hypotheses (§3.6.3, eqs. 10–15).

The pose q = (π, x) (16: 13 joint angles in radians, eq. 3 order, then the
world root in metres) is refined by gradient descent on the average chamfer
distance D_C of eq. 10 (pixels), with the analytic gradient of eq. 12
(:func:`mvpose.render.chamfer.average_chamfer_and_gradient`) and the local
step-size adaptation of Bray et al. (2007) exactly as the paper writes it:

    q_{i+1} = q_i − a_i ⊗ g_i                              (eq. 13)
    a_i     = a_{i−1} ⊗ exp(μ_g g_i ⊗ v_i)                 (eq. 14)
    v_{i+1} = λ_g v_i + a_i ⊗ (g_i − λ_g v_i)              (eq. 15)

with v_0 = 0 and a_{−1} the initial step sizes.  Sign convention: the paper's
v is an exponential average of past *descent steps* a ⊗ g (the negative of
Schraudolph's v = −∂q/∂log a; the Hessian-vector product H v of Bray et al.
is replaced by v itself, as §3.6.3 says).  So g_i ⊗ v_i > 0 when the current
gradient component agrees with the recent ones, and with μ_g > 0 that step
size grows; it shrinks when the gradient component changes sign
(oscillation).  Note that eq. 15 as printed mixes units (a has units of
parameter²/px); it is implemented literally.

Choices of this implementation (not fixed by the paper):

* Initial step sizes (:data:`INITIAL_STEP`): 2e-3 rad²/px for the angles
  and 2.5e-4 m²/px for the root.  At 640×480, f = 800 px, 4.5 m, the
  gradient of eq. 12 of a pose 10° / 3 cm off is |g| ≈ 1–15 px/rad and
  ≈ 5–40 px/m, so the first steps are ≈ 0.1–2° and ≈ 0.1–1 cm.  Chosen by a
  scan (8 perturbed starts, 3 cameras; mean eq. 7 error 11.0 cm ->):
  1e-3/2.5e-4: 1.6 cm, 2e-3/2.5e-4: 1.6 cm (best D_C reached earliest),
  1e-2/1e-3: 1.8 cm, 1e-2/5e-3: 4.0 cm, 3e-2/3e-3: 4.4 cm.
* A per-iteration trust limit (:data:`MAX_STEP`, 0.1 rad / 0.05 m per
  component) on |a ⊗ g|: the chamfer gradient jumps where rim vertices change
  between iterations, and one wild gradient must not throw the pose away.
  The limit bounds the step taken, not a_i itself.
* After each step the angles are clamped to the anatomical bounds
  :data:`mvpose.motion.retarget.ANGLE_BOUNDS` (ψt free).
* The rim vertices (:class:`~mvpose.render.rim_vertices.ContourSampler`)
  are re-extracted at q_i every ``rim_every`` iterations
  (``config.opt_rim_every``, default 10) and held fixed within the gradient
  of eq. 12 and in between.  Re-extracting the rims costs an order of
  magnitude more than a gradient, and re-extracting them more often than
  every 10 iterations moves the optimised poses by less than the
  optimisation's own scatter; the measurements behind the default are in
  ``docs/estimate_speed.md`` ("Settings the paper leaves open").

  With ``rim_every > 1`` the D_C of an iteration may be scored with the rims
  of an earlier pose; the kept best is therefore re-scored with its own rims
  at the end (``d_c_end`` is eq. 10 at the returned pose), and the start is
  returned if that is not better than D_C at the start.
* The best q seen (lowest D_C) is returned.

Termination: ``config.opt_max_iterations`` gradient evaluations, or
‖g_i‖ < ``config.opt_epsilon`` (the Euclidean norm of the 16-vector, mixed
px/rad and px/m as eq. 12 gives it); a view set without any rim vertex
(D_C = inf) stops at once and is reported as not converged.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mvpose.body.body_model import KEYPOINT_PART
from mvpose.estimate import _optimisation_kernels as _k
from mvpose.estimate.estimate_config import CascadeConfig
from mvpose.motion.retarget import ANGLE_BOUNDS
from mvpose.render.chamfer import camera_kernel_args
from mvpose.render.rim_vertices import LINE_REFINE, LINE_SAMPLES
from mvpose.thread_jobs import map_in_threads

N_Q = 16
#: Initial step sizes a_{−1} (13 angles: rad²/px, 3 root: m²/px), so that a ⊗ g is in rad / m.
INITIAL_STEP = np.concatenate([np.full(13, 2.0e-3), np.full(3, 2.5e-4)])
INITIAL_STEP.flags.writeable = False
#: Largest step |a_i ⊗ g_i| taken per component and iteration (rad, m).
MAX_STEP = np.concatenate([np.full(13, 0.1), np.full(3, 0.05)])
MAX_STEP.flags.writeable = False
#: The body part of each keypoint B (eq. 7), for the keypoint cue's gradient moments.
_KEYPOINT_PART = np.ascontiguousarray(KEYPOINT_PART, dtype=np.int64)

_LO = np.concatenate([ANGLE_BOUNDS[:, 0], np.full(3, -np.inf)])
_HI = np.concatenate([ANGLE_BOUNDS[:, 1], np.full(3, np.inf)])


@dataclass(frozen=True, eq=False)
class OptimisationResult:
    """Outcome of :func:`optimise_pose`.

    pose : (13,) best joint angles seen (rad); root : (3,) its root (world, m).
    d_c_start : D_C (eq. 10, px) at the start pose; d_c_end : D_C at the best pose.
    iterations : gradient evaluations made (≤ opt_max_iterations).
    converged : True when ‖g‖ < opt_epsilon stopped the descent.
    history : (iterations,) D_C at q_0, q_1, ... (px); its running minimum is
        the kept best.  grad_norm : (iterations,) ‖g_i‖.
    """

    pose: np.ndarray
    root: np.ndarray
    d_c_start: float
    d_c_end: float
    iterations: int
    converged: bool
    history: np.ndarray
    grad_norm: np.ndarray


def step_size_update(a_prev, g, v, mu: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """One application of eqs. 14–15: returns (a_i, v_{i+1}) from a_{i−1}, g_i, v_i."""
    a = np.asarray(a_prev, dtype=np.float64) * np.exp(mu * np.asarray(g) * np.asarray(v))
    v_next = lam * np.asarray(v) + a * (np.asarray(g) - lam * np.asarray(v))
    return a, v_next


def clamp_to_bounds(q) -> np.ndarray:
    """(16,) q with its angles clamped to :data:`ANGLE_BOUNDS` (ψt and the root free)."""
    return np.clip(np.asarray(q, dtype=np.float64), _LO, _HI)


def _initial_step(initial_step) -> np.ndarray:
    if initial_step is None:
        return INITIAL_STEP.copy()
    a = np.asarray(initial_step, dtype=np.float64)
    if a.shape == ():
        a = np.full(N_Q, float(a))
    if a.shape != (N_Q,) or not (np.isfinite(a).all() and (a > 0).all()):
        raise ValueError(
            f"initial_step must be None, a positive number or 16 positive step sizes "
            f"(13 angles rad²/px, 3 root m²/px); got shape {a.shape}"
        )
    return a.copy()


def _check_pose(pose, root) -> np.ndarray:
    """q (16,): the pose (13,) rad and root (3,) m, checked."""
    p = np.asarray(pose, dtype=np.float64)
    r = np.asarray(root, dtype=np.float64)
    if p.shape != (13,) or r.shape != (3,):
        raise ValueError(f"pose must have shape (13,) (rad) and root (3,) (m); got {p.shape} and {r.shape}")
    if not (np.isfinite(p).all() and np.isfinite(r).all()):
        raise ValueError("pose and root must be finite")
    return np.r_[p, r]


def _check_inputs(pose, root, cameras, dts):
    q = _check_pose(pose, root)
    if len(cameras) != len(dts) or len(cameras) == 0:
        raise ValueError(
            f"need one distance transform per camera and at least one camera; got {len(cameras)} "
            f"cameras and {len(dts)} distance transforms"
        )
    out = []
    for c, (cam, dt) in enumerate(zip(cameras, dts, strict=True)):
        a = np.asarray(dt)
        w, h = cam.size
        if a.shape != (h, w):
            raise ValueError(
                f"dts[{c}] has shape {a.shape}, camera {c} images are (w, h) = {(w, h)}; pass the full-resolution "
                "distance transform of that camera's foreground edges"
            )
        out.append(np.ascontiguousarray(a, dtype=np.float32))
    return q, out


def optimise_pose(
    model,
    pose,
    root,
    cameras: Sequence,
    dts: Sequence[np.ndarray],
    sampler,
    config: CascadeConfig,
    *,
    initial_step=None,
    rim_every: int | None = None,
) -> OptimisationResult:
    """Refine one pose hypothesis (π (13,) rad, x (3,) m) by eqs. 13–15 on D_C (eq. 10).

    ``cameras[c]`` (PinholeCamera) and ``dts[c]`` (float32 (H, W) full-resolution
    distance transform of the foreground edges, px) belong to view c;
    ``sampler`` is the body's ContourSampler.  See the module docstring for the
    step sizes, the trust limit, the bounds and the rim re-extraction
    (``rim_every`` None: ``config.opt_rim_every``).
    """
    q, dts = _check_inputs(pose, root, cameras, dts)
    rim_every = _check_rim_every(rim_every, config)
    return _descend(
        model, q, _initial_step(initial_step), _views(cameras, dts), _sampler_arrays(sampler), config, rim_every
    )


def _check_rim_every(rim_every, config: CascadeConfig) -> int:
    """The iterations between rim re-extractions (``rim_every``, or ``config.opt_rim_every`` for None), checked."""
    n = int(config.opt_rim_every if rim_every is None else rim_every)
    if n < 1:
        raise ValueError(f"rim_every must be >= 1 (iterations between rim re-extractions), got {n}")
    return n


def _no_keypoints(n_cameras: int) -> tuple:
    """The kernel's keypoint arguments without a keypoint cue: every weight 0 (the paper's objective)."""
    return (np.zeros((n_cameras, 8, 2)), np.zeros((n_cameras, 8)), np.ones(n_cameras))


def _descend(
    model, q, a, views: tuple, sampler_arrays: tuple, config: CascadeConfig, rim_every, keypoints: tuple | None = None
) -> OptimisationResult:
    """The kernel's descent from q (16,) with step sizes a (16,); views and sampler arrays already prepared.

    Preparing them once per frame matters: the typed list of DTs costs about a millisecond under the GIL.
    """
    q = clamp_to_bounds(q)
    n_max = int(config.opt_max_iterations)
    if n_max < 1:
        raise ValueError(f"opt_max_iterations must be >= 1, got {n_max}")
    history = np.empty(n_max)
    norms = np.empty(n_max)
    q_best = np.empty(N_Q)
    n_it, converged, d_start, d_end = _k.optimise_pose_kernel(
        q, a, _LO, _HI, MAX_STEP, float(config.opt_mu), float(config.opt_lambda), float(config.opt_epsilon),
        n_max, int(rim_every),
        model.part_centres, model.joint_offsets, model.limb_lengths, np.ascontiguousarray(model.dof_part_mask),
        int(model.n_parts), *sampler_arrays, *views, -1.0,
        _KEYPOINT_PART, *(keypoints if keypoints is not None else _no_keypoints(len(views[0]))),
        q_best, history, norms,
    )  # fmt: skip
    return OptimisationResult(
        pose=q_best[:13].copy(),
        root=q_best[13:].copy(),
        d_c_start=float(d_start),
        d_c_end=float(d_end),
        iterations=int(n_it),
        converged=bool(converged),
        history=history[:n_it].copy(),
        grad_norm=norms[:n_it].copy(),
    )


def _sampler_arrays(sampler) -> tuple:
    """The ContourSampler's grids as the kernel takes them, with the rim line search of ContourSampler.rim."""
    return (
        sampler.points, sampler.normals, sampler.normal_dot_point, sampler.offsets, sampler.shapes, sampler.poles,
        sampler.params, sampler.box_lo, sampler.box_hi, np.ascontiguousarray(sampler.part, dtype=np.int32),
        LINE_SAMPLES, LINE_REFINE,
    )  # fmt: skip


def _views(cameras, dts) -> tuple:
    """Stacked camera arrays (ortho, R, t, intr, dist, eye) and the tuple of DTs for the kernel.

    intr (C, 5) = (fx, fy, cx, cy, scale) as :func:`~mvpose.render.chamfer.camera_kernel_args` gives them;
    eye: the camera centre (pinhole) or the viewing direction (orthographic), as the rim test needs.
    """
    n = len(cameras)
    ortho = np.zeros(n, np.bool_)
    R = np.empty((n, 3, 3))
    t = np.zeros((n, 3))
    intr = np.empty((n, 5))
    dist = np.zeros((n, 5))
    eye = np.empty((n, 3))
    for c, cam in enumerate(cameras):
        ortho[c], R[c], t[c], fx, fy, cx, cy, dist[c], scale = camera_kernel_args(cam)
        intr[c] = (fx, fy, cx, cy, scale)
        eye[c] = cam.view_direction if ortho[c] else cam.centre
    # A tuple, not a numba typed List: the kernel compiles (and caches) one version per camera count, where
    # a typed List compiled its own methods in every new process (about 1 s before the first frame).
    return ortho, R, t, intr, dist, eye, tuple(dts)


def optimise_candidates(
    model,
    poses,
    roots,
    cameras: Sequence,
    dts: Sequence[np.ndarray],
    sampler,
    config: CascadeConfig,
    *,
    initial_step=None,
    rim_every: int | None = None,
    n_threads: int = 1,
    keypoints: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> list[OptimisationResult]:
    """Optimise the ``config.k_pos_ver_rdr_opt`` best hypotheses (§3.6.3).

    ``poses`` (N, 13) rad and ``roots`` (N, 3) m are ranked best first (as the
    render verification stage leaves them); the first min(N, K_PosVerRdrOpt)
    are refined independently, on ``n_threads`` threads (the results do not
    depend on it).  Re-ranking by the likelihood of eq. 9 is the caller's job.
    ``keypoints`` : the 2D keypoint cue's term added to D_C (``_optimisation_kernels.keypoint_term``): per
    hypothesis (K, C, 8, 2) targets in each camera's undistorted pixels, (K, C, 8) weights, (K, C) scales (px).
    """
    p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    r = np.atleast_2d(np.asarray(roots, dtype=np.float64))
    if p.ndim != 2 or p.shape[1] != 13 or r.shape != (p.shape[0], 3):
        raise ValueError(f"poses must have shape (N, 13) and roots (N, 3); got {p.shape} and {r.shape}")
    k = min(p.shape[0], int(config.k_pos_ver_rdr_opt))
    if k == 0:
        return []
    q0, dts = _check_inputs(p[0], r[0], cameras, dts)  # the views once; the other poses alone
    qs = [q0] + [_check_pose(p[j], r[j]) for j in range(1, k)]
    rim_every = _check_rim_every(rim_every, config)
    a = _initial_step(initial_step)
    # Once for all hypotheses: the camera arrays, the typed list of DTs and the sampler's arrays.
    views, sampler_arrays = _views(cameras, dts), _sampler_arrays(sampler)

    def one(j: int) -> OptimisationResult:
        kp = None
        if keypoints is not None:
            kp = tuple(np.ascontiguousarray(arr[j], dtype=np.float64) for arr in keypoints)
        return _descend(model, qs[j], a, views, sampler_arrays, config, rim_every, kp)

    return map_in_threads(one, range(k), n_threads)
