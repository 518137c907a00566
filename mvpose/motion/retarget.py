"""Retargeting a BVH take onto a body model: per-frame inverse kinematics for π and x.

Frames and units.  BVH takes of the Bandai Namco set are in centimetres with
Y up and the actor facing +Z.  The world frame of mvpose is metres with Z up,
so a BVH point p maps to ``M p / 100`` with the cyclic permutation
``M: (x, y, z)_bvh -> (z, x, y)_world`` (det M = +1, a proper rotation; the
actor then faces world +X).  Rotations map as ``R_world = M R_bvh``.

Placement.  The take is scaled by ``s`` (below) about the BVH origin, turned
by ``heading`` about the vertical through the centre of its hip trajectory,
moved so that this centre is at ``centre`` (x, y), and lifted so that the
lowest toe joint over the take is ``toe_height`` above the floor z = 0 (the
toe joints of the Bandai Namco takes sit 3.8–5.4 cm above their floor).
The whole map is recorded as the 4x4 similarity ``bvh_to_world``.

Targets (the keypoints B of eq. 7, "directions, not lengths").  Per frame:

* torso frame R_t: its long axis u points from the BVH ``Hips`` joint to the
  midpoint of the shoulders (``UpperArm_L/R``), its y axis is the shoulder
  line made orthogonal to u (the model's own hip -> shoulder-midpoint axis
  and y axis are mapped onto these);
* hip point: the BVH Hips joint, which is the bottom of the model's torso,
  i.e. the torso-frame point ``(0, 0, -a3_torso)``; so the torso centre
  (root x) is ``Hips - R_t (0, 0, -a3)``; shoulders ``x + R_t o_shoulder``;
* elbows/wrists: shoulder + model upper-arm length x the BVH upper-arm
  direction, then + model forearm length x the BVH forearm direction;
* head centre: head pivot ``x + R_t o_head`` + ``R_h c_head``, where R_h is
  the BVH ``Head`` orientation aligned to the model by the constant rotation
  that best maps the BVH ``Chest`` orientation onto R_t over the take.

The scale ``s`` makes the median height of the BVH Hips above the lowest toe
equal the model's hip height minus ``toe_height`` (:func:`model_hip_height`);
it scales the hip trajectory and the legs (hip, knee, ankle, toe points of
``UpperLeg``, ``LowerLeg``, ``Foot``, ``Toes``), so the subject walks with
legs that fit its own upper body.  (A ratio of trunk lengths would not do:
the trunk of these skeletons is short, Hips -> Head 48 cm against the
generic model's 61 cm, and would make the subject 2.1 m tall.)

Solve.  Per frame, bounded Levenberg–Marquardt (``least_squares``, method
``trf``) on the 24 keypoint residuals with the analytic Jacobians of
:func:`mvpose.body.kinematics.point_jacobians`, plus small residuals for what
the keypoints leave free: a marker on each upper arm along its elbow axis
(shoulder twist ψs when the arm is straight; the target axis is the BVH
upper-arm orientation times the constant axis that best explains the BVH
elbow bends), a marker ahead of the head (head turn ψh), and a tiny pull
towards the previous frame's solution (null space at the Euler
singularities).  Each frame starts from the better of the previous solution
and a closed-form guess (ψt unwrapped to the previous frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from mvpose.body.body_model import KEYPOINT_PART, BodyModel
from mvpose.body.kinematics import forward_kinematics, point_jacobians
from mvpose.motion.bvh import BvhClip, BvhError
from mvpose.motion.clip import MotionClip

#: BVH (x, y, z), Y up -> world (x, y, z), Z up: world = M @ bvh.
BVH_TO_WORLD_AXES = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

#: Anatomical bounds (radians) used by the IK and by the procedural generator,
#: in eq. 3 order.  ψt is unbounded (turns).  Wider than Table 5's grid.
ANGLE_BOUNDS = np.radians(
    np.array(
        [
            [40.0, 140.0],  # φt: lean to either side by up to 50° (the torso in the world: the pelvis tilts too)
            [60.0, 170.0],  # θt: 30° back to 80° forward bend (bowing)
            [-np.inf, np.inf],  # ψt: turns, unwrapped
            [-70.0, 45.0],  # φh: look down (-) / up
            [-85.0, 85.0],  # ψh: turn the head
            [-120.0, 200.0],  # φs_l: azimuth of the raised arm (behind .. across)
            [0.0, 180.0],  # θs_l: elevation
            [-150.0, 180.0],  # ψs_l: twist
            [0.0, 165.0],  # θe_l: elbow flexion
            [-120.0, 200.0],  # φs_r
            [0.0, 180.0],  # θs_r
            [-150.0, 180.0],  # ψs_r
            [0.0, 165.0],  # θe_r
        ]
    )
)


@dataclass(frozen=True)
class BvhJointMap:
    """Names of the BVH joints the retargeting reads (defaults: Bandai Namco takes)."""

    hips: str = "Hips"
    chest: str = "Chest"
    head: str = "Head"
    shoulders: tuple[str, str] = ("UpperArm_L", "UpperArm_R")
    elbows: tuple[str, str] = ("LowerArm_L", "LowerArm_R")
    wrists: tuple[str, str] = ("Hand_L", "Hand_R")
    left_leg: tuple[str, str, str, str] = ("UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L")
    right_leg: tuple[str, str, str, str] = ("UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R")


@dataclass(frozen=True, eq=False)
class RetargetedClip(MotionClip):
    """A :class:`MotionClip` fitted to a BVH take.

    keypoint_residual : (F,) mean distance (m) of the 8 fitted keypoints to their targets.
    scale : BVH -> model length scale s (unitless, applied after the cm -> m conversion).
    bvh_to_world : (4, 4) similarity, BVH file coordinates -> world metres.
    """

    keypoint_residual: np.ndarray = None  # type: ignore[assignment]
    scale: float = 1.0
    bvh_to_world: np.ndarray = None  # type: ignore[assignment]


#: Hip height over the height of the head top above the hips, for adults
#: (greater trochanter at 0.530 of the stature; Winter, "Biomechanics and
#: motor control of human movement", Fig. 4.1).
HIP_TO_UPPER_BODY_RATIO = 0.530 / 0.470


def model_hip_height(model: BodyModel) -> float:
    """Standing hip height (m) of a subject with this upper body: ratio x (hips -> head top).

    The hip is the bottom of the torso superquadric, the head top the head
    centre plus a3 of the head, upright.  1.76 m stature class for the generic
    model: hips -> head top 0.825 m, hip height 0.93 m.
    """
    hip_z = model.part_centres[0, 2] - model.sq_params[0, 2]
    top_z = model.joint_offsets[1, 2] + model.part_centres[2, 2] + model.sq_params[2, 2]
    return HIP_TO_UPPER_BODY_RATIO * float(top_z - hip_z)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def _frame(up: np.ndarray, lateral: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations with columns (x, y, z): z = up, y = lateral made orthogonal."""
    z = _unit(up)
    y = _unit(lateral - np.sum(lateral * z, axis=-1, keepdims=True) * z)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def _nearest_rotation(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class _Targets:
    keypoints: np.ndarray  # (F, 8, 3)
    markers: np.ndarray  # (F, 3, 3): left/right elbow-axis marker, head marker
    torso: np.ndarray  # (F, 3, 3) R_t
    head: np.ndarray  # (F, 3, 3) R_h
    legs: np.ndarray  # (F, 2, 4, 3)
    scale: float
    bvh_to_world: np.ndarray
    has_twist: np.ndarray  # (2,) bool: an elbow axis could be estimated


_MARKER_PARTS = np.array([3, 6, 2], dtype=np.int64)
_MARKER_RADIUS = 0.1  # m, distance of the markers from their joints


def _marker_joint_points(model: BodyModel) -> np.ndarray:
    """(3, 3) marker positions in the joint frames of the left/right upper arm and head."""
    head_ahead = model.part_centres[2] + np.array([_MARKER_RADIUS, 0.0, 0.0])
    return np.array([[0.0, -_MARKER_RADIUS, 0.0], [0.0, -_MARKER_RADIUS, 0.0], head_ahead])


def _targets(
    clip: BvhClip, model: BodyModel, jm: BvhJointMap, centre, heading, units_per_metre, toe_height
) -> _Targets:
    rot_b, pos_b = clip.world_transforms()
    idx = {
        name: clip.joint_index(name)
        for name in (
            jm.hips,
            jm.chest,
            jm.head,
            *jm.shoulders,
            *jm.elbows,
            *jm.wrists,
            *jm.left_leg,
            *jm.right_leg,
        )
    }
    m = BVH_TO_WORLD_AXES
    pos = pos_b @ m.T / units_per_metre
    hip_local = model.part_centres[0] - np.array([0.0, 0.0, model.sq_params[0, 2]])
    sh_mid_local = 0.5 * (model.joint_offsets[2] + model.joint_offsets[3])
    hips = pos[:, idx[jm.hips]]
    toes_z = pos[:, [idx[jm.left_leg[3]], idx[jm.right_leg[3]]], 2]
    bvh_hip_height = float(np.median(hips[:, 2] - toes_z.min()))
    if not bvh_hip_height > 1e-6:
        raise BvhError(f"{clip.source}: the hips are not above the toes; check the joint map")
    s = (model_hip_height(model) - toe_height) / bvh_hip_height
    # Similarity: scale, heading about the hip-trajectory centre, centre, floor.
    hips_s = s * hips
    mid = 0.5 * (hips_s[:, :2].min(axis=0) + hips_s[:, :2].max(axis=0))
    rz = _rz(heading)
    lin = rz @ (s * m / units_per_metre)
    shift = np.array([centre[0], centre[1], 0.0]) - rz @ np.array([mid[0], mid[1], 0.0])
    toes = np.stack([pos_b[:, idx[jm.left_leg[3]]], pos_b[:, idx[jm.right_leg[3]]]], axis=1)
    shift[2] = toe_height - (toes @ lin.T)[..., 2].min()
    world = pos_b @ lin.T + shift
    rot = np.einsum("ij,fkjl->fkil", rz @ m, rot_b)
    t44 = np.eye(4)
    t44[:3, :3] = lin
    t44[:3, 3] = shift

    def p(name):
        return world[:, idx[name]]

    hips = p(jm.hips)
    sl, sr = p(jm.shoulders[0]), p(jm.shoulders[1])
    b_data = _frame(0.5 * (sl + sr) - hips, sl - sr)
    b_model = _frame(sh_mid_local - hip_local, np.array([0.0, 1.0, 0.0]))
    r_t = b_data @ b_model.T
    root = hips - r_t @ hip_local
    kp = np.empty((clip.n_frames, 8, 3))
    kp[:, 0] = root
    l1, l2 = model.limb_lengths
    twist_axes = np.zeros((clip.n_frames, 2, 3))
    has_twist = np.zeros(2, dtype=bool)
    for side in range(2):
        sh = root + r_t @ model.joint_offsets[2 + side]
        d_up = _unit(p(jm.elbows[side]) - p(jm.shoulders[side]))
        d_lo = _unit(p(jm.wrists[side]) - p(jm.elbows[side]))
        el = sh + l1 * d_up
        kp[:, 2 + 3 * side] = sh
        kp[:, 3 + 3 * side] = el
        kp[:, 4 + 3 * side] = el + l2 * d_lo
        # Elbow axis in the BVH upper-arm frame: the constant local axis that best
        # explains the bends (d_up x d_lo, weighted by how bent the elbow is).
        r_ua = rot[:, idx[jm.shoulders[side]]]
        bend = np.cross(d_up, d_lo)
        local = np.einsum("fji,fj->i", r_ua, bend)
        if np.linalg.norm(local) > 1e-3 * clip.n_frames:
            has_twist[side] = True
            axis = np.einsum("fij,j->fi", r_ua, local / np.linalg.norm(local))
            twist_axes[:, side] = _unit(axis - np.sum(axis * d_up, axis=-1, keepdims=True) * d_up)
    align = _nearest_rotation(np.einsum("fji,fjk->ik", rot[:, idx[jm.chest]], r_t))
    r_h = rot[:, idx[jm.head]] @ align
    pivot = root + r_t @ model.joint_offsets[1]
    kp[:, 1] = pivot + r_h @ model.part_centres[2]
    markers = np.empty((clip.n_frames, 3, 3))
    markers[:, 0] = kp[:, 2] + _MARKER_RADIUS * twist_axes[:, 0]
    markers[:, 1] = kp[:, 5] + _MARKER_RADIUS * twist_axes[:, 1]
    markers[:, 2] = pivot + r_h @ _marker_joint_points(model)[2]
    legs = np.stack([np.stack([p(n) for n in jm.left_leg], 1), np.stack([p(n) for n in jm.right_leg], 1)], 1)
    return _Targets(kp, markers, r_t, r_h, legs, s, t44, has_twist)


def _arm_guess(r_t, sh, el, wr, twist_axis, side):
    """Closed-form (φs, θs, ψs, θe) of one arm from torso-frame directions (see kinematics)."""
    mirror = np.array([1.0, side, 1.0])
    d = mirror * (r_t.T @ _unit(el - sh))
    f = mirror * (r_t.T @ _unit(wr - el))
    a = side * mirror * (r_t.T @ twist_axis)  # an axis (pseudovector) mirrors with a sign
    theta = np.arccos(np.clip(-d[2], -1.0, 1.0))
    phi = np.arctan2(d[0], d[1])
    elbow = np.arccos(np.clip(d @ f, -1.0, 1.0))
    b = Rotation.from_euler("ZX", [-phi, theta]).as_matrix()
    fb, ab = b.T @ f, b.T @ a
    if elbow > 0.3 or not np.any(twist_axis):
        psi = np.arctan2(fb[1], fb[0])
    else:
        psi = np.arctan2(ab[0], -ab[1])
    return np.array([phi, theta, psi, elbow])


def _initial_guess(tg: _Targets, f: int, psi_prev: float | None) -> np.ndarray:
    x = np.empty(16)
    psi_t, bend, lean = Rotation.from_matrix(tg.torso[f]).as_euler("ZYX")
    if psi_prev is not None:
        psi_t = psi_prev + (psi_t - psi_prev + np.pi) % (2 * np.pi) - np.pi
    x[0:3] = (lean + np.pi / 2, bend + np.pi / 2, psi_t)
    psi_h, neg_phi_h, _ = Rotation.from_matrix(tg.torso[f].T @ tg.head[f]).as_euler("ZYX")
    x[3:5] = (-neg_phi_h, psi_h)
    kp = tg.keypoints[f]
    for side, (k0, d0) in enumerate(((2, 5), (5, 9))):
        axis = (tg.markers[f, side] - kp[k0]) / _MARKER_RADIUS if tg.has_twist[side] else 0 * kp[0]
        x[d0 : d0 + 4] = _arm_guess(tg.torso[f], kp[k0], kp[k0 + 1], kp[k0 + 2], axis, 1 - 2 * side)
    x[13:16] = kp[0]
    return x


class _FrameProblem:
    """Residuals and Jacobian of one frame (keypoints, markers, previous-frame pull)."""

    def __init__(self, model, kp_t, mk_t, w_marker, x_prev, w_prev):
        self.model = model
        self.kp_t = kp_t.reshape(-1)
        self.mk_t = mk_t.reshape(-1)
        self.w_marker = np.repeat(w_marker, 3)
        self.x_prev = x_prev
        self.w_prev = w_prev
        self.local = _marker_joint_points(model) - model.part_centres[_MARKER_PARTS]
        self._x = None

    def _eval(self, x):
        if self._x is None or not np.array_equal(x, self._x):
            fk = forward_kinematics(self.model, x[:13], x[13:])
            t = fk.part_transforms[0, _MARKER_PARTS]
            mk = np.einsum("mij,mj->mi", t[:, :3, :3], self.local) + t[:, :3, 3]
            pts = np.concatenate([fk.keypoints[0], mk])
            parts = np.concatenate([np.asarray(KEYPOINT_PART), _MARKER_PARTS])
            self._jac = point_jacobians(self.model, fk, 0, parts, pts).reshape(-1, 16)
            self._pts = pts.reshape(-1)
            self._x = x.copy()
        return self._pts, self._jac

    def fun(self, x):
        pts, _ = self._eval(x)
        r = [pts[:24] - self.kp_t, self.w_marker * (pts[24:] - self.mk_t)]
        if self.x_prev is not None:
            r.append(self.w_prev * (x - self.x_prev))
        return np.concatenate(r)

    def jac(self, x):
        _, jac = self._eval(x)
        j = [jac[:24], self.w_marker[:, None] * jac[24:]]
        if self.x_prev is not None:
            j.append(self.w_prev * np.eye(16))
        return np.concatenate(j)


def retarget_bvh(
    clip: BvhClip,
    model: BodyModel,
    *,
    centre: tuple[float, float] = (0.0, 0.0),
    heading: float = 0.0,
    joint_map: BvhJointMap | None = None,
    units_per_metre: float = 100.0,
    toe_height: float = 0.04,
    twist_weight: float = 0.2,
    head_weight: float = 0.3,
    prev_weight: float = 1e-3,
) -> RetargetedClip:
    """Fit π (13 angles, rad) and the root x (m) of ``model`` to every frame of a BVH take.

    ``centre`` (m) and ``heading`` (rad, about world +Z) place the take; weights
    are relative to the keypoint residuals (m; the previous-frame pull is in m per
    rad or per m).  Returns the per-frame fit at the take's own frame rate; use
    :func:`mvpose.motion.clip.resample` for another rate.
    """
    jm = joint_map or BvhJointMap()
    if clip.n_frames == 0:
        raise BvhError(f"{clip.source}: the take has no frames")
    tg = _targets(clip, model, jm, centre, heading, units_per_metre, toe_height)
    lo = np.concatenate([ANGLE_BOUNDS[:, 0], np.full(3, -np.inf)])
    hi = np.concatenate([ANGLE_BOUNDS[:, 1], np.full(3, np.inf)])
    inner = 1e-9 * np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    w_marker = np.array([twist_weight * tg.has_twist[0], twist_weight * tg.has_twist[1], head_weight])
    n = clip.n_frames
    poses = np.empty((n, 13))
    roots = np.empty((n, 3))
    residual = np.empty(n)
    x_prev = None
    for f in range(n):
        guess = np.clip(_initial_guess(tg, f, None if x_prev is None else x_prev[2]), lo + inner, hi - inner)
        prob = _FrameProblem(model, tg.keypoints[f], tg.markers[f], w_marker, x_prev, prev_weight)
        x0 = guess
        if x_prev is not None:
            start = np.clip(x_prev, lo + inner, hi - inner)
            if np.sum(prob.fun(start) ** 2) < np.sum(prob.fun(guess) ** 2):
                x0 = start
        sol = least_squares(
            prob.fun,
            x0,
            jac=prob.jac,
            bounds=(lo, hi),
            method="trf",
            x_scale=1.0,
            xtol=1e-10,
            ftol=1e-10,
            gtol=1e-10,
            max_nfev=50,
        )
        x_prev = sol.x
        poses[f], roots[f] = sol.x[:13], sol.x[13:]
        kp = forward_kinematics(model, sol.x[:13], sol.x[13:]).keypoints[0]
        residual[f] = np.linalg.norm(kp - tg.keypoints[f], axis=-1).mean()
    return RetargetedClip(
        frame_rate=clip.frame_rate,
        poses=poses,
        roots=roots,
        legs=tg.legs,
        source=clip.source,
        keypoint_residual=residual,
        scale=tg.scale,
        bvh_to_world=tg.bvh_to_world,
    )
