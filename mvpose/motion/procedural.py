"""Procedural upper-body motion: the default motion source of synthetic sequences (no data needed).

:func:`generate_motion` strings together *activities*, each a key pose held
for a while, plus what moves inside it (elbow oscillation when waving,
filtered noise when gesticulating, root translation when walking, a ψt ramp
when turning).  Key poses are joined by minimum-jerk transitions
(``10τ³ - 15τ⁴ + 6τ⁵``) whose length grows with the angle to travel, so the
peak joint speed stays under 3.5 rad/s and wrist speeds stay human (mostly
< 3 m/s); oscillations and noise fade in and out with raised-cosine ramps.

Activities (module constants; their value is the name used in configs):

* :data:`STAND` — arms hanging, small sway.
* :data:`GESTICULATE` — forearms raised in front, filtered-noise arm motion (~0.7 Hz).
* :data:`WAVE_LEFT`, :data:`WAVE_RIGHT`, :data:`WAVE_BOTH` — upper arm raised
  to about horizontal or above, forearm up, elbow oscillating at 1.5–2.5 Hz.
* :data:`POINT` — one arm extended towards a random direction in front,
  held 1–2 s, the head turned part of the way towards it.
* :data:`RAISE_LEFT`, :data:`RAISE_RIGHT`, :data:`RAISE_BOTH` — arm(s) raised overhead.
* :data:`REACH` — one arm forward/down with a 15–25° forward bend of the torso.
* :data:`BALANCE` — balancing on one leg (the shared real trial): the torso leans 15–30° to one
  side and bends 0–30° forward or 10° back, the arms are spread out sideways to about horizontal,
  held 1.5–3 s with filtered-noise sway, beyond Table 5's ±10–15° torso range.
* :data:`WALK` — turn towards a random point of the platform (within
  ``area_radius`` of the start) and walk there at 1.0–1.4 m/s (peak), with a
  gait bob of ~2.5 cm and a simple gait model for the legs.
* :data:`TURN` — one 360° turn of the torso (ψt ramp over 2–4 s), stepping in place.
* :data:`DOUBLE_TURN` — two full turns in short succession (the paper's Fig. 13),
  ≥ 720° within ≤ 10 s.

Legs: the hip centre is the bottom of the torso superquadric; feet are
planted beside and below the hips when standing; when walking or turning a
stance/swing gait model moves the ankles (stance: foot fixed on the ground,
swing: minimum-jerk forward with a raised-cosine lift), knees by two-link IK.
Deterministic: the same arguments give identical arrays.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from mvpose.body.body_model import BodyModel, load_body_model
from mvpose.motion.clip import MotionClip
from mvpose.motion.retarget import ANGLE_BOUNDS, model_hip_height

STAND = "stand"
GESTICULATE = "gesticulate"
WAVE_LEFT = "wave_left"
WAVE_RIGHT = "wave_right"
WAVE_BOTH = "wave_both"
POINT = "point"
RAISE_LEFT = "raise_left"
RAISE_RIGHT = "raise_right"
RAISE_BOTH = "raise_both"
REACH = "reach"
BALANCE = "balance"
WALK = "walk"
TURN = "turn"
DOUBLE_TURN = "double_turn"
ACTIVITIES: tuple[str, ...] = (
    STAND, GESTICULATE, WAVE_LEFT, WAVE_RIGHT, WAVE_BOTH, POINT, RAISE_LEFT, RAISE_RIGHT,
    RAISE_BOTH, REACH, BALANCE, WALK, TURN, DOUBLE_TURN,
)  # fmt: skip
#: The mix drawn when no activities are given (turns and walks included).
DEFAULT_MIX: tuple[str, ...] = (
    GESTICULATE, WAVE_RIGHT, POINT, WALK, GESTICULATE, TURN, RAISE_BOTH, WAVE_LEFT, REACH,
    WALK, WAVE_BOTH, RAISE_RIGHT, POINT, STAND,
)  # fmt: skip

MAX_JOINT_SPEED = 3.5  # rad/s, peak speed of a key-pose transition
ANKLE_HEIGHT = 0.08  # m
HIP_HALF_WIDTH = 0.09  # m
STEP_FREQUENCY = 1.8  # steps/s (stride 0.9 Hz)
STANCE = 0.6  # fraction of the stride a foot is on the ground
DEG = np.pi / 180.0


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile 10τ³ - 15τ⁴ + 6τ⁵ on τ clipped to [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t * t)


def _envelope(t: np.ndarray, t0: float, t1: float, ramp: float) -> np.ndarray:
    """1 on [t0 + ramp, t1 - ramp], raised-cosine ramps at both ends, 0 outside [t0, t1]."""
    up = 0.5 - 0.5 * np.cos(np.pi * np.clip((t - t0) / ramp, 0.0, 1.0))
    down = 0.5 - 0.5 * np.cos(np.pi * np.clip((t1 - t) / ramp, 0.0, 1.0))
    return up * down


def _rest_pose(rng) -> np.ndarray:
    """13 angles (ψt = 0): upright, head slightly down, arms hanging, elbows a little bent."""
    p = np.zeros(13)
    p[0:2] = 90 * DEG
    p[3] = rng.uniform(-10, 0) * DEG
    for d0 in (5, 9):
        p[d0 : d0 + 4] = np.array([rng.uniform(0, 20), rng.uniform(6, 14), 0.0, rng.uniform(8, 20)])
        p[d0 : d0 + 4] *= DEG
    return p


def _arm(rng, kind: str) -> np.ndarray:
    """(φs, θs, ψs, θe) in radians of one arm for an activity's key pose."""
    u = rng.uniform
    table = {
        "wave": (u(10, 50), u(95, 135), u(65, 90), u(45, 70)),
        "raise": (u(0, 45), u(140, 165), u(-10, 20), u(5, 25)),
        "point": (u(25, 115), u(70, 105), u(-10, 10), u(0, 12)),
        "reach": (u(60, 100), u(45, 85), u(-10, 20), u(10, 40)),
        "gest": (u(45, 80), u(15, 40), u(-10, 30), u(60, 100)),
    }
    return np.array(table[kind]) * DEG


class _Plan:
    """Key poses, turns, walks and oscillations laid out on the time axis."""

    def __init__(self, rest: np.ndarray):
        self.keys = [(0.0, 0.0, rest.copy())]  # (start, length, pose)
        self.turns: list[tuple[float, float, float]] = []  # (start, length, angle)
        self.walks: list[tuple[float, float, np.ndarray]] = []  # (start, length, displacement)
        self.waves: list[tuple[float, float, int, float, float, float]] = []
        self.noise: list[tuple[float, float, float]] = []  # (start, end, amplitude rad)
        self.gait: list[tuple[float, float]] = []  # (start, end) stepping intervals

    def key(self, t0: float, pose: np.ndarray) -> float:
        """Transition to ``pose`` starting at t0; returns its length (s)."""
        prev = self.keys[-1][2]
        length = max(0.4, 1.875 * float(np.max(np.abs(pose - prev))) / MAX_JOINT_SPEED)
        self.keys.append((t0, length, pose.copy()))
        return length


def _schedule(rng, duration, activities, area_radius, start_xy, start_heading) -> _Plan:
    rest = _rest_pose(rng)
    plan = _Plan(rest)
    t, xy, heading = 0.5, np.array(start_xy, dtype=float), float(start_heading)
    names = list(activities) if activities is not None else []
    k = 0
    while t < duration:
        if activities is None:
            name = DEFAULT_MIX[int(rng.integers(len(DEFAULT_MIX)))]
        else:
            name = names[k] if k < len(names) else STAND
        k += 1
        pose = rest.copy()
        if name in (WAVE_LEFT, WAVE_RIGHT, WAVE_BOTH, RAISE_LEFT, RAISE_RIGHT, RAISE_BOTH):
            kind = "wave" if name.startswith("wave") else "raise"
            sides = {"left": (0,), "right": (1,), "both": (0, 1)}[name.split("_")[1]]
            for s in sides:
                pose[5 + 4 * s : 9 + 4 * s] = _arm(rng, kind)
            tr = plan.key(t, pose)
            hold = rng.uniform(2.0, 3.5) if kind == "wave" else rng.uniform(1.2, 2.5)
            if kind == "wave":
                freq, amp = rng.uniform(1.5, 2.5), rng.uniform(18, 28) * DEG
                for s in sides:
                    plan.waves.append((t + tr * 0.7, t + tr + hold, s, freq, amp, rng.uniform(0, 6)))
            t += tr + hold
        elif name == POINT:
            s = int(rng.integers(2))
            pose[5 + 4 * s : 9 + 4 * s] = _arm(rng, "point")
            pose[4] = (1 - 2 * s) * 0.6 * (90 * DEG - pose[5 + 4 * s])
            t += plan.key(t, pose) + rng.uniform(1.0, 2.0)
        elif name == REACH:
            s = int(rng.integers(2))
            pose[5 + 4 * s : 9 + 4 * s] = _arm(rng, "reach")
            pose[1] = (90 + rng.uniform(15, 25)) * DEG
            pose[0] = (90 + rng.uniform(-8, 8)) * DEG
            pose[3] = rng.uniform(-30, -15) * DEG
            t += plan.key(t, pose) + rng.uniform(0.8, 1.6)
        elif name == BALANCE:
            side = 1.0 if rng.random() < 0.5 else -1.0
            pose[0] = (90 + side * rng.uniform(15, 30)) * DEG
            pose[1] = (90 + rng.uniform(-10, 30)) * DEG
            pose[3] = rng.uniform(-25, 5) * DEG
            for s in (0, 1):
                # Spread out sideways (φs near 0° is the arm to the side), about horizontal, elbows loose.
                arm = (rng.uniform(-10, 35), rng.uniform(65, 115), rng.uniform(-20, 30), rng.uniform(5, 45))
                pose[5 + 4 * s : 9 + 4 * s] = np.array(arm) * DEG
            tr = plan.key(t, pose)
            hold = rng.uniform(1.5, 3.0)
            plan.noise.append((t, t + tr + hold, rng.uniform(5, 10) * DEG))
            t += tr + hold
        elif name == GESTICULATE:
            pose[5:9], pose[9:13] = _arm(rng, "gest"), _arm(rng, "gest")
            tr = plan.key(t, pose)
            hold = rng.uniform(2.0, 4.0)
            plan.noise.append((t, t + tr + hold, rng.uniform(8, 14) * DEG))
            t += tr + hold
        elif name in (TURN, DOUBLE_TURN):
            direction = 1.0 if rng.random() < 0.5 else -1.0
            tr = plan.key(t, pose)
            t0 = t + 0.5 * tr
            for i in range(2 if name == DOUBLE_TURN else 1):
                length = rng.uniform(2.0, 3.0) if name == DOUBLE_TURN else rng.uniform(2.0, 4.0)
                plan.turns.append((t0, length, direction * 2 * np.pi))
                plan.gait.append((t0 - 0.2, t0 + length + 0.2))
                t0 += length + (rng.uniform(0.3, 0.8) if i == 0 else 0.0)
            t = t0 + 0.3
        elif name == WALK:
            # A target in the platform disc, far from here: the farthest of a few random candidates
            # (a bounded draw; a rejection loop never ends when the disc is small).
            r = area_radius * np.sqrt(rng.random(16))
            a = rng.uniform(-np.pi, np.pi, 16)
            cands = np.asarray(start_xy) + r[:, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
            target = cands[int(np.argmax(np.linalg.norm(cands - xy, axis=1)))]
            d = target - xy
            turn = (np.arctan2(d[1], d[0]) - heading + np.pi) % (2 * np.pi) - np.pi
            tr = plan.key(t, pose)
            turn_len = max(0.6, 1.875 * abs(turn) / 2.5)
            plan.turns.append((t, turn_len, turn))
            heading += turn
            speed = rng.uniform(1.0, 1.4)
            walk_len = float(np.linalg.norm(d)) / speed + 0.7  # raised-cosine ramps of 0.7 s
            t0 = t + turn_len
            plan.walks.append((t0, walk_len, d))
            plan.gait.append((t, t0 + walk_len + 0.3))
            xy = target
            t = max(t + tr, t0 + walk_len) + 0.3
        else:  # STAND and unknown names are rejected before
            t += plan.key(t, pose) + rng.uniform(1.0, 2.0)
    return plan


def _two_link_knee(hip, ankle, forward, l1, l2):
    """(N,3) knee positions of legs hip->ankle with thigh l1, shank l2, bending forward."""
    d = ankle - hip
    dist = np.clip(np.linalg.norm(d, axis=-1, keepdims=True), 1e-6, l1 + l2 - 1e-6)
    u = d / dist
    a = (l1**2 - l2**2 + dist**2) / (2 * dist)
    h = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
    f = forward - np.sum(forward * u, axis=-1, keepdims=True) * u
    f /= np.maximum(np.linalg.norm(f, axis=-1, keepdims=True), 1e-9)
    return hip + a * u + h * f


def _torso_rotations(poses: np.ndarray) -> np.ndarray:
    """(F,3,3) R_t = Rz(ψt) Ry(θt - 90°) Rx(φt - 90°) (mvpose.body.kinematics)."""
    ang = np.stack([poses[:, 2], poses[:, 1] - np.pi / 2, poses[:, 0] - np.pi / 2], axis=1)
    return Rotation.from_euler("ZYX", ang).as_matrix()


def generate_motion(
    seed: int,
    duration_s: float,
    frame_rate: float,
    activities=None,
    start_position=(0.0, 0.0),
    start_heading: float = 0.0,
    *,
    model: BodyModel | None = None,
    area_radius: float = 2.0,
) -> MotionClip:
    """Procedural motion of ``duration_s`` seconds at ``frame_rate`` (see the module docstring).

    ``activities``: names from :data:`ACTIVITIES` played in order (then
    :data:`STAND`), or None for a random mix; ``start_position`` (x, y) m on
    the floor; ``start_heading`` rad about +Z (0 faces +X); ``model`` sets the
    hip height (generic model when None).
    """
    if not duration_s > 0 or not frame_rate > 0:
        raise ValueError(f"duration_s and frame_rate must be > 0; got {duration_s}, {frame_rate}")
    if activities is not None:
        activities = [str(a) for a in activities]
        bad = [a for a in activities if a not in ACTIVITIES]
        if bad:
            raise ValueError(f"unknown activities {bad}; known: {', '.join(ACTIVITIES)}")
    model = model or load_body_model()
    rng = np.random.default_rng(seed)
    plan = _schedule(rng, duration_s, activities, area_radius, start_position, start_heading)
    n = round(duration_s * frame_rate) + 1
    t = np.arange(n) / frame_rate
    poses = np.broadcast_to(plan.keys[0][2], (n, 13)).copy()
    for (_, _, prev), (t0, length, pose) in zip(plan.keys[:-1], plan.keys[1:], strict=True):
        poses += (pose - prev)[None, :] * min_jerk((t - t0) / length)[:, None]
    # Oscillations, noise, sway.
    for t0, t1, side, freq, amp, ph in plan.waves:
        env = _envelope(t, t0, t1, 0.4)
        poses[:, 8 + 4 * side] += env * amp * np.sin(2 * np.pi * freq * (t - t0) + ph)
        poses[:, 6 + 4 * side] += env * 0.25 * amp * np.sin(2 * np.pi * freq * (t - t0) + ph + 1.0)
    sigma = 0.22 * frame_rate

    def noise(k):
        x = gaussian_filter1d(rng.standard_normal((n, k)), sigma, axis=0, mode="nearest")
        return x / max(float(x.std()), 1e-12)

    amp = np.full(n, 3 * DEG)
    for t0, t1, a in plan.noise:
        amp = np.maximum(amp, a * _envelope(t, t0, t1, 0.5))
    poses[:, [5, 6, 7, 8, 9, 10, 11, 12]] += amp[:, None] * noise(8) * [1, 0.6, 1, 1, 1, 0.6, 1, 1]
    poses[:, [0, 1, 3, 4]] += noise(4) * np.array([1.5, 2.0, 4.0, 8.0]) * DEG
    heading = np.full(n, float(start_heading))
    for t0, length, angle in plan.turns:
        heading += angle * min_jerk((t - t0) / length)
    poses[:, 2] = heading
    lo, hi = ANGLE_BOUNDS[:, 0], ANGLE_BOUNDS[:, 1]
    poses = np.clip(poses, lo + 1e-6, hi - 1e-6)
    poses[:, 2] = heading
    # Hip trajectory: walks (speed with raised-cosine ramps), gait bob.
    speed = np.zeros(n)
    hip_xy = np.broadcast_to(np.asarray(start_position, dtype=float), (n, 2)).copy()
    for t0, length, d in plan.walks:
        env = _envelope(t, t0, t0 + length, 0.7)
        dist = float(np.linalg.norm(d))
        v_peak = dist / (length - 0.7)
        tau = np.clip(t - t0, 0.0, length)
        # Closed-form integral of the envelope: distance covered by time t.
        s = v_peak * (_ramp_integral(tau, 0.7) - _ramp_integral(tau - (length - 0.7), 0.7))
        hip_xy += (s / dist)[:, None] * d[None, :]
        speed += v_peak * env
    gate = np.zeros(n)
    for t0, t1 in plan.gait:
        gate = np.maximum(gate, _envelope(t, t0, t1, 0.3))
    phase = np.cumsum(np.full(n, 0.5 * STEP_FREQUENCY / frame_rate) * (gate > 0)) + rng.random()
    hip_h = model_hip_height(model)
    hip_z = hip_h - gate * 0.0125 * (1 - np.cos(4 * np.pi * phase))
    hip = np.column_stack([hip_xy, hip_z])
    r_t = _torso_rotations(poses)
    hip_local = model.part_centres[0] - np.array([0.0, 0.0, model.sq_params[0, 2]])
    roots = hip - r_t @ hip_local
    legs = _legs(hip, heading, phase, gate, speed, hip_h)
    return MotionClip(
        frame_rate=float(frame_rate),
        poses=poses,
        roots=roots,
        legs=legs,
        source=f"procedural:seed={seed}",
    )


def _ramp_integral(tau: np.ndarray, ramp: float) -> np.ndarray:
    """∫_0^τ of the raised-cosine ramp (0 -> 1 over ``ramp`` s, then 1), τ clipped at 0."""
    x = np.clip(tau, 0.0, None)
    inside = np.minimum(x, ramp)
    part = 0.5 * inside - 0.5 * ramp / np.pi * np.sin(np.pi * inside / ramp)
    return part + np.maximum(x - ramp, 0.0)


def _legs(hip, heading, phase, gate, speed, hip_h) -> np.ndarray:
    """(F,2,4,3) hip, knee, ankle, toe of both legs from the gait model."""
    n = hip.shape[0]
    fwd = np.column_stack([np.cos(heading), np.sin(heading), np.zeros(n)])
    left = np.column_stack([-np.sin(heading), np.cos(heading), np.zeros(n)])
    seg = 0.5 * (hip_h - ANKLE_HEIGHT) * 1.01
    stride = speed / (0.5 * STEP_FREQUENCY)  # m per stride
    out = np.empty((n, 2, 4, 3))
    for side, sign in ((0, 1.0), (1, -1.0)):
        p = (phase + 0.5 * side) % 1.0
        stance = p < STANCE
        tau = np.where(stance, p / STANCE, (p - STANCE) / (1 - STANCE))
        step = STANCE * stride  # foot travel relative to the hip during stance
        offset = np.where(stance, 0.5 * step - step * tau, -0.5 * step + step * min_jerk(tau))
        lift = np.where(stance, 0.0, 0.09 * np.sin(np.pi * tau)) * gate
        h = hip + sign * HIP_HALF_WIDTH * left
        ankle = h + offset[:, None] * fwd + sign * 0.02 * left
        ankle[:, 2] = ANKLE_HEIGHT + lift
        out[:, side, 0] = h
        out[:, side, 1] = _two_link_knee(h, ankle, fwd, seg, seg)
        out[:, side, 2] = ankle
        toe = ankle + 0.13 * fwd
        toe[:, 2] = ankle[:, 2] - 0.04
        out[:, side, 3] = toe
    return out
