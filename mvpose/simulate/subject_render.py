"""Shaded, textured rendering of a full-body subject (upper body + legs) into a camera.

The upper body is the actor's own superquadric model (§3.2) posed by forward
kinematics (or capsules of the same sizes, :mod:`mvpose.simulate.capsule_body`); legs are extra parts
between the hip, knee, ankle and toe points of the motion.  Surfaces get procedural clothing textures (shirt
pattern, trousers, skin, hair, shoes) and Lambertian shading; the layer is
depth-composited onto the scene by the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpose.body.kinematics import forward_kinematics
from mvpose.body.superquadric import inside_outside_gradient
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.rasterize import Rendering, render_silhouette
from mvpose.simulate.actors import Actor, Outfit
from mvpose.simulate.capsule_body import capsule_mesh, capsule_normals

#: Extra parts after the nine upper-body parts.
LEG_PARTS = ("l_thigh", "l_shin", "l_foot", "r_thigh", "r_shin", "r_foot")
_SHIRT, _SLEEVE, _SKIN, _HEAD, _TROUSERS, _SHOES = range(6)
#: Material of each of the 15 parts.
_MATERIAL = np.array(
    [
        _SHIRT,
        _SKIN,
        _HEAD,
        _SHIRT,
        _SLEEVE,
        _SKIN,
        _SHIRT,
        _SLEEVE,
        _SKIN,
        _TROUSERS,
        _TROUSERS,
        _SHOES,
        _TROUSERS,
        _TROUSERS,
        _SHOES,
    ]
)


def _frame_along(z_axis: np.ndarray, forward: np.ndarray) -> np.ndarray:
    z = z_axis / max(np.linalg.norm(z_axis), 1e-9)
    x = forward - z * (forward @ z)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


@dataclass(frozen=True, eq=False)
class SubjectModel:
    """Mesh and part parameters of one actor's full body (15 parts)."""

    actor: Actor
    outfit: Outfit
    sq_params: np.ndarray
    mesh: BodyMesh
    #: "superquadric" (the actor's own parts) or "capsule" (:mod:`mvpose.simulate.capsule_body`).
    body: str = "superquadric"

    @classmethod
    def build(
        cls, actor: Actor, outfit: Outfit, n_u: int = 14, n_v: int = 20, body: str = "superquadric"
    ) -> SubjectModel:
        lg = actor.legs
        thigh = [lg.thigh_radius, lg.thigh_radius * 1.05, 0.5 * lg.thigh_length + 0.03, 0.8, 1.0, 0.15, 0.15]
        shin = [lg.shin_radius, lg.shin_radius, 0.5 * lg.shin_length + 0.02, 0.8, 1.0, 0.25, 0.25]
        foot = [0.04, 0.045, 0.5 * lg.foot_length, 0.5, 0.7, 0.0, 0.0]
        params = np.ascontiguousarray(np.vstack([actor.body.sq_params, [thigh, shin, foot, thigh, shin, foot]]))
        if body == "capsule":
            return cls(actor, outfit, params, capsule_mesh(params, n_u, n_v), body)
        if body != "superquadric":
            raise ValueError(f"unknown body family {body!r}: 'superquadric' or 'capsule'")
        return cls(actor, outfit, params, BodyMesh.from_params(params, n_u, n_v), body)

    def part_transforms(self, pose: np.ndarray, root: np.ndarray, legs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(15,4,4) local->world transforms and (8,3) keypoints B of the actor's body.

        ``legs`` (2, 4, 3): per leg (left, right) the hip, knee, ankle and toe points (world, m).
        """
        fk = forward_kinematics(self.actor.body, pose, root)
        T = np.zeros((15, 4, 4))
        T[:9] = fk.part_transforms[0]
        forward = fk.part_transforms[0, 0, :3, 0]
        for side in range(2):
            hip, knee, ankle, toe = legs[side]
            segs = ((knee, hip, forward), (ankle, knee, forward), (ankle, toe, np.array([0.0, 0.0, 1.0])))
            for k, (a, b, fwd) in enumerate(segs):
                i = 9 + 3 * side + k
                T[i, :3, :3] = _frame_along(b - a, fwd)
                T[i, :3, 3] = 0.5 * (a + b) + (np.array([0, 0, 0.03]) if k == 2 else 0.0)
                T[i, 3, 3] = 1.0
        return T, fk.keypoints[0]


def _pattern(kind: str, s_m: np.ndarray, around_m: np.ndarray) -> np.ndarray:
    """1 where the shirt shows the pattern colour (s_m: along the part axis, around_m: around it)."""
    if kind == "stripes":
        return (np.floor(s_m / 0.05) % 2).astype(np.float32)
    if kind == "checks":
        return ((np.floor(s_m / 0.06) + np.floor(around_m / 0.06)) % 2).astype(np.float32)
    if kind == "band":
        return ((s_m > 0.06) & (s_m < 0.14)).astype(np.float32)
    return np.zeros_like(s_m, dtype=np.float32)


def _albedo(outfit: Outfit, part: int, local: np.ndarray, params: np.ndarray) -> np.ndarray:
    a1, a2, a3 = params[:3]
    s_m = local[:, 2]
    around = np.arctan2(local[:, 1] / a2, local[:, 0] / a1) * 0.5 * (a1 + a2)
    grain = 0.04 * np.sin(local[:, 0] * 211.0 + 1.7 * np.sin(local[:, 2] * 157.0)) * np.cos(local[:, 1] * 173.0)
    mat = _MATERIAL[part]
    if mat == _SHIRT or (mat == _SLEEVE and outfit.long_sleeves):
        m = _pattern(outfit.shirt_pattern, s_m + (0.5 if part == 0 else 0.0), around)[:, None]
        col = (1 - m) * np.asarray(outfit.shirt) + m * np.asarray(outfit.pattern)
    elif mat == _TROUSERS:
        col = np.broadcast_to(np.asarray(outfit.trousers), (len(local), 3))
    elif mat == _SHOES:
        col = np.broadcast_to(np.asarray(outfit.shoes), (len(local), 3))
    elif mat == _HEAD:
        hair = (s_m > 0.35 * a3) | ((local[:, 0] < -0.3 * a1) & (s_m > -0.45 * a3))
        col = np.where(hair[:, None], np.asarray(outfit.hair), np.asarray(outfit.skin))
        eyes = (
            (local[:, 0] > 0.8 * a1) & (np.abs(s_m - 0.05 * a3) < 0.012) & (np.abs(np.abs(local[:, 1]) - 0.03) < 0.012)
        )
        col = np.where(eyes[:, None], 0.05, col)
    else:
        col = np.broadcast_to(np.asarray(outfit.skin), (len(local), 3))
    return np.clip(col * (1.0 + grain[:, None]), 0.0, 1.0)


@dataclass
class SubjectLayer:
    """The subject rendered into one camera, restricted to its bounding box."""

    bbox: tuple[int, int, int, int]
    colour: np.ndarray  # (h, w, 3) float32
    depth: np.ndarray  # (h, w) float32, inf where empty
    mask: np.ndarray  # (h, w) bool


def render_subject(
    subject: SubjectModel,
    transforms: np.ndarray,
    camera,
    light_dir: np.ndarray,
    ambient: float = 0.45,
    textures: bool = True,
    out: Rendering | None = None,
) -> tuple[SubjectLayer, Rendering]:
    """Render the posed subject with shading; returns the layer and the raw rendering (for buffer reuse)."""
    r = render_silhouette(subject.mesh, transforms, camera, out=out)
    x0, y0, _x1, _y1 = r.bbox
    rows, cols = r.crop()
    labels = r.labels[rows, cols]
    depth = r.depth[rows, cols].copy()
    mask = labels >= 0
    colour = np.zeros((*labels.shape, 3), np.float32)
    if not mask.any():
        return SubjectLayer(r.bbox, colour, depth, mask), r
    ys, xs = np.nonzero(mask)
    px = np.stack([xs + x0, ys + y0], axis=1).astype(np.float64)
    _, dirs = camera.pixel_rays(px)
    z_cam = dirs @ camera.R[2]
    world = camera.centre + dirs * (depth[ys, xs] / z_cam)[:, None]
    lab = labels[ys, xs]
    light = np.asarray(light_dir, float) / np.linalg.norm(light_dir)
    shade_rgb = np.zeros((len(lab), 3))
    for part in np.unique(lab):
        sel = lab == part
        T = transforms[part]
        local = (world[sel] - T[:3, 3]) @ T[:3, :3]
        params = subject.sq_params[part]
        n_local = (
            capsule_normals(params, local) if subject.body == "capsule" else inside_outside_gradient(params, local)
        )
        n_world = n_local @ T[:3, :3].T
        n_world /= np.maximum(np.linalg.norm(n_world, axis=1, keepdims=True), 1e-12)
        lambert = np.clip(n_world @ light, 0.0, 1.0)
        if textures:
            alb = _albedo(subject.outfit, int(part), local, params)
        else:
            alb = np.full((sel.sum(), 3), 0.5)
        shade_rgb[sel] = alb * (ambient + (1.0 - ambient) * lambert)[:, None]
    colour[ys, xs] = shade_rgb.astype(np.float32)
    return SubjectLayer(r.bbox, colour, depth, mask), r
