"""Simulated actors: bodies that differ from the estimator's generic model, and outfits.

The paper's estimator uses one generic body and its actors differ from it by
an average vertex distance of about 2.5–4 cm (§3.2, §4).  Each simulated
actor perturbs every part size, limb length and joint offset of the generic
model along a random direction, scaled so that the mean distance between
corresponding surface vertices (neutral pose) hits a target drawn from that
range.  Actors also get legs (not part of the estimator's model) and an outfit.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mvpose.body.body_model import BodyModel, BodyModelSpec, JointSpec, SuperquadricSpec, load_body_model
from mvpose.body.kinematics import forward_kinematics
from mvpose.body.superquadric import surface_points

#: Upright, arms hanging slightly away from the body: the pose in which bodies are compared.
NEUTRAL_POSE = np.radians([90, 90, 0, 0, 0, 0, 20, 0, 10, 0, 20, 0, 10])
_PART_FIELDS = ("torso", "neck", "head", "upper_arm", "lower_arm", "hand")
MAX_RELATIVE_CHANGE = 0.22


@dataclass(frozen=True)
class LegDims:
    """Leg superquadric half-sizes (m); legs are rendered only, never estimated."""

    thigh_radius: float = 0.075
    shin_radius: float = 0.055
    thigh_length: float = 0.45
    shin_length: float = 0.43
    foot_length: float = 0.25
    hip_half_width: float = 0.09

    def scaled(self, s: float) -> LegDims:
        return LegDims(*(s * getattr(self, f) for f in self.__dataclass_fields__))


@dataclass(frozen=True)
class Outfit:
    """Clothing and skin colours (linear RGB in [0, 1]) and the shirt pattern."""

    shirt: tuple[float, float, float]
    shirt_pattern: str  # plain | stripes | checks | band
    pattern: tuple[float, float, float]
    long_sleeves: bool
    trousers: tuple[float, float, float]
    skin: tuple[float, float, float]
    hair: tuple[float, float, float]
    shoes: tuple[float, float, float] = (0.06, 0.05, 0.05)


OUTFITS: tuple[Outfit, ...] = (
    Outfit(
        (0.55, 0.08, 0.07), "plain", (0.5, 0.5, 0.5), True, (0.08, 0.09, 0.16), (0.72, 0.50, 0.38), (0.10, 0.07, 0.05)
    ),
    Outfit(
        (0.10, 0.22, 0.50),
        "stripes",
        (0.85, 0.85, 0.80),
        False,
        (0.30, 0.27, 0.22),
        (0.55, 0.36, 0.25),
        (0.05, 0.04, 0.03),
    ),
    Outfit(
        (0.85, 0.80, 0.65),
        "checks",
        (0.30, 0.10, 0.10),
        True,
        (0.05, 0.05, 0.06),
        (0.80, 0.60, 0.48),
        (0.45, 0.30, 0.12),
    ),
    Outfit(
        (0.15, 0.40, 0.18),
        "band",
        (0.90, 0.75, 0.10),
        False,
        (0.20, 0.20, 0.35),
        (0.40, 0.26, 0.17),
        (0.03, 0.03, 0.03),
    ),
    Outfit(
        (0.35, 0.35, 0.38),
        "stripes",
        (0.05, 0.05, 0.08),
        True,
        (0.45, 0.38, 0.28),
        (0.68, 0.47, 0.34),
        (0.25, 0.18, 0.10),
    ),
    Outfit(
        (0.80, 0.45, 0.10), "plain", (0.5, 0.5, 0.5), False, (0.10, 0.12, 0.10), (0.60, 0.42, 0.30), (0.12, 0.08, 0.06)
    ),
)


@dataclass(frozen=True, eq=False)
class Actor:
    """A subject: its own upper body (used for rendering and ground truth), legs and the deviation achieved."""

    index: int
    body: BodyModel
    legs: LegDims
    deviation_cm: float


def mean_vertex_distance_cm(a: BodyModel, b: BodyModel, pose=NEUTRAL_POSE) -> float:
    """Mean distance (cm) between corresponding surface vertices of two bodies in the same pose."""
    u, v = np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, 9), np.linspace(-np.pi, np.pi, 12, endpoint=False))
    u, v = u.ravel(), v.ravel()
    fa = forward_kinematics(a, pose, np.zeros(3)).part_transforms[0]
    fb = forward_kinematics(b, pose, np.zeros(3)).part_transforms[0]
    dists = []
    for p in range(a.n_parts):
        pa = surface_points(a.sq_params[p], u, v) @ fa[p, :3, :3].T + fa[p, :3, 3]
        pb = surface_points(b.sq_params[p], u, v) @ fb[p, :3, :3].T + fb[p, :3, 3]
        dists.append(np.linalg.norm(pa - pb, axis=1))
    return float(100.0 * np.mean(np.concatenate(dists)))


def _scaled_spec(spec: BodyModelSpec, direction: dict[str, np.ndarray], s: float) -> BodyModelSpec:
    def f(name):
        return 1.0 + np.clip(s * direction[name], -MAX_RELATIVE_CHANGE, MAX_RELATIVE_CHANGE)

    j = spec.joints
    kj = [float(x) for x in f("joints")]
    # Limb parts follow their limb's length so joints stay inside the parts, as in the generic model.
    length_factor = {"upper_arm": kj[2], "lower_arm": kj[3]}
    parts = {}
    for name in _PART_FIELDS:
        sq: SuperquadricSpec = getattr(spec, name)
        k = [float(x) for x in f(name)]
        kz = length_factor.get(name, k[2])
        parts[name] = replace(
            sq, a1=sq.a1 * k[0], a2=sq.a2 * k[1], a3=sq.a3 * kz, centre=tuple(float(c) * kz for c in sq.centre)
        )
    joints = JointSpec(
        neck_base=(j.neck_base[0], j.neck_base[1], j.neck_base[2] * kj[0]),
        head_pivot=(j.head_pivot[0], j.head_pivot[1], j.head_pivot[2] * kj[0]),
        left_shoulder=(j.left_shoulder[0], j.left_shoulder[1] * kj[1], j.left_shoulder[2] * kj[0]),
        upper_arm_length=j.upper_arm_length * kj[2],
        lower_arm_length=j.lower_arm_length * kj[3],
    )
    return replace(spec, name=f"{spec.name}-actor", joints=joints, **parts)


def make_actor(index: int, seed: int, deviation_range_cm=(2.5, 4.0), generic: BodyModel | None = None) -> Actor:
    """Actor ``index``: the generic body perturbed to a mean vertex distance drawn from ``deviation_range_cm``."""
    generic = generic or load_body_model()
    rng = np.random.default_rng([seed, 4242, index])
    target = float(rng.uniform(*sorted(deviation_range_cm)))
    direction = {name: rng.normal(size=3) for name in _PART_FIELDS}
    direction["joints"] = rng.normal(size=4)
    # Correlate sizes a little with an overall build factor, as real bodies are.
    build = rng.normal()
    for key in direction:
        direction[key] = direction[key] + 0.5 * build
    if target == 0.0:
        return Actor(index, generic, LegDims(), 0.0)
    lo, hi = 0.0, 1.0
    while mean_vertex_distance_cm(BodyModel.from_spec(_scaled_spec(generic.spec, direction, hi)), generic) < target:
        hi *= 2.0
        if hi > 64:
            break
    for _ in range(40):  # bisection on the deviation scale
        mid = 0.5 * (lo + hi)
        d = mean_vertex_distance_cm(BodyModel.from_spec(_scaled_spec(generic.spec, direction, mid)), generic)
        lo, hi = (mid, hi) if d < target else (lo, mid)
    body = BodyModel.from_spec(_scaled_spec(generic.spec, direction, 0.5 * (lo + hi)))
    height_scale = body.spec.torso.a3 / generic.spec.torso.a3
    return Actor(index, body, LegDims().scaled(float(height_scale)), mean_vertex_distance_cm(body, generic))
