"""Moving background clutter of the simulated platform: people walking through
and a train passing (the "complex environment" of Hofmann & Gavrila 2012, §4).

Everything is drawn from one seed up front, so a frame depends only on the
seed, the configuration and the time.  People are simple articulated bodies
(ellipsoid pelvis, torso, head and hair; capsule limbs) with a walking cycle
(legs and counter-swinging arms), random clothing colours, walking at
1–1.5 m/s along straight lanes behind the acting area (past the benches at
the platform edge, and along the front wall), entering and leaving through
the passages at the ends of the side walls.  The train is a long textured
box (cars, windows, doors, stripes) running along the track beyond the
platform edge during one configurable time window.

Rendering is analytic ray casting (:mod:`mvpose.simulate._distractor_kernels`)
restricted to each object's projected bounding rectangle and depth-tested
against the environment's depth (camera-frame z, metres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.config.schema import meta
from mvpose.errors import ConfigError
from mvpose.simulate import _distractor_kernels as _k
from mvpose.simulate.environment import PASSAGE_M, EnvironmentConfig, camera_rays, image_rect

#: Clothing colours (linear RGB) that the people's shirts and trousers vary around.
_SHIRTS = np.array(
    [[0.7, 0.1, 0.1], [0.1, 0.25, 0.6], [0.85, 0.85, 0.8], [0.1, 0.1, 0.12], [0.2, 0.5, 0.25],
     [0.9, 0.6, 0.1], [0.5, 0.2, 0.5], [0.55, 0.55, 0.58], [0.3, 0.6, 0.8], [0.8, 0.4, 0.5]]
)  # fmt: skip
_TROUSERS = np.array(
    [[0.12, 0.18, 0.35], [0.08, 0.08, 0.09], [0.35, 0.35, 0.37], [0.55, 0.48, 0.35],
     [0.25, 0.2, 0.15]]
)  # fmt: skip
_SKINS = np.array([[0.92, 0.72, 0.6], [0.8, 0.58, 0.45], [0.6, 0.42, 0.3], [0.4, 0.27, 0.2]])
_HAIRS = np.array([[0.05, 0.04, 0.03], [0.25, 0.15, 0.08], [0.75, 0.6, 0.35], [0.6, 0.6, 0.6]])


@dataclass(frozen=True)
class DistractorConfig:
    """Background people and the passing train (speeds in m/s, times in s)."""

    seed: int = field(default=0, metadata=meta(min=0))
    n_people: int = field(default=3, metadata=meta(doc="people walking at any time", min=0, max=20))
    walk_speed_m_s: tuple[float, float] = field(default=(1.0, 1.5), metadata=meta(unit="m/s", min=0.3, max=3.0))
    train: bool = True
    #: When the train's front enters its visible stretch of track (twice the hall's half width).
    train_time_s: float = field(default=2.0, metadata=meta(unit="s", min=-600.0, max=3600.0))
    train_speed_m_s: float = field(default=10.0, metadata=meta(unit="m/s", min=1.0, max=40.0))
    train_length_m: float = field(default=45.0, metadata=meta(unit="m", min=5.0, max=300.0))
    train_car_length_m: float = field(default=15.0, metadata=meta(unit="m", min=3.0, max=30.0))
    train_direction: int = field(default=1, metadata=meta(doc="+1: along +x", choices=(1, -1)))
    textures: bool = True
    #: People walking straight lanes through the middle of the hall, each lane passing the origin (the
    #: acting area's centre) at a distance drawn from ``bystander_distance_m``; each walks one lane after
    #: another, and is mid-way along one at t = 0.
    n_bystanders: int = field(default=0, metadata=meta(min=0, max=10))
    bystander_distance_m: tuple[float, float] = field(default=(2.0, 3.0), metadata=meta(unit="m", min=0.5, max=8.0))
    #: A large textured box (``object_size_m``: width, depth, height) crossing once: its centre moves along
    #: ``object_heading_deg`` (from +x) through ``object_centre_xy`` at ``object_speed_m_s``, there at
    #: ``object_time_s``, over ``object_run_m`` metres in all.
    passing_object: bool = False
    object_centre_xy: tuple[float, float] = field(default=(0.0, 0.0), metadata=meta(unit="m", min=-100.0, max=100.0))
    object_heading_deg: float = field(default=0.0, metadata=meta(unit="deg", min=-360.0, max=360.0))
    object_time_s: float = field(default=1.0, metadata=meta(unit="s", min=-600.0, max=3600.0))
    object_speed_m_s: float = field(default=1.5, metadata=meta(unit="m/s", min=0.1, max=20.0))
    object_size_m: tuple[float, float, float] = field(
        default=(1.0, 1.0, 2.0), metadata=meta(unit="m", min=0.1, max=20.0, length=3)
    )
    object_run_m: float = field(default=5.0, metadata=meta(unit="m", min=0.5, max=200.0))


@dataclass(frozen=True)
class _Walk:
    t_start: float
    start: np.ndarray  # (2,) xy
    heading: np.ndarray  # (2,) unit
    speed: float
    length: float
    scale: float
    phase: float
    colours: np.ndarray  # (6, 3): shirt, trousers, skin, hair, shoes, forearm


class Distractors:
    """Background people and train of one sequence of ``duration_s`` seconds.

    ``environment`` gives the platform layout (defaults to
    ``EnvironmentConfig()``).  All randomness is drawn here, from
    ``config.seed``.
    """

    def __init__(
        self,
        config: DistractorConfig,
        duration_s: float,
        environment: EnvironmentConfig | None = None,
    ) -> None:
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ConfigError(f"distractors: duration_s must be > 0 seconds, got {duration_s}")
        self.config = config
        self.duration_s = float(duration_s)
        self.layout = environment or EnvironmentConfig()
        self.light = self.layout.light_unit
        self.ambient = float(self.layout.ambient)
        self.walks = self._draw_walks(np.random.default_rng([config.seed, 3301]))
        self.walks += self._draw_bystanders(np.random.default_rng([config.seed, 3302]))

    # -- schedule -----------------------------------------------------------

    def _draw_walks(self, rng: np.random.Generator) -> list[_Walk]:
        c, lay = self.config, self.layout
        hx = lay.hall_half_width_m
        x_end = hx + 2.0
        lo, hi = sorted(c.walk_speed_m_s)
        walks = []
        for _ in range(c.n_people):
            t = -rng.uniform(0.0, 2.0 * x_end / lo)  # some are mid-way at t = 0
            while t < self.duration_s:
                if rng.uniform() < 0.65:  # behind the benches, along the platform edge
                    y = rng.uniform(lay.platform_edge_y_m - PASSAGE_M + 0.4, lay.platform_edge_y_m - 0.45)
                else:  # along the front wall
                    y = rng.uniform(lay.front_wall_y_m + 0.3, lay.front_wall_y_m + PASSAGE_M - 0.3)
                sgn = 1.0 if rng.uniform() < 0.5 else -1.0
                speed = rng.uniform(lo, hi)
                shirt = _SHIRTS[rng.integers(len(_SHIRTS))] * rng.uniform(0.8, 1.15, 3)
                trousers = _TROUSERS[rng.integers(len(_TROUSERS))] * rng.uniform(0.8, 1.2, 3)
                colours = np.stack([
                    np.clip(shirt, 0, 1),
                    np.clip(trousers, 0, 1),
                    _SKINS[rng.integers(len(_SKINS))],
                    _HAIRS[rng.integers(len(_HAIRS))],
                    np.full(3, rng.uniform(0.05, 0.3)),
                    np.zeros(3),
                ])  # fmt: skip
                colours[5] = colours[0] if rng.uniform() < 0.5 else colours[2]
                walks.append(
                    _Walk(
                        t_start=t,
                        start=np.array([-sgn * x_end, y]),
                        heading=np.array([sgn, 0.0]),
                        speed=speed,
                        length=2.0 * x_end,
                        scale=rng.uniform(0.9, 1.1),
                        phase=rng.uniform(0.0, 2.0 * np.pi),
                        colours=colours,
                    )
                )
                t += 2.0 * x_end / speed + rng.uniform(0.5, 4.0)
        return walks

    def _draw_bystanders(self, rng: np.random.Generator) -> list[_Walk]:
        """Lanes through the middle of the hall (see ``DistractorConfig.n_bystanders``)."""
        c = self.config
        lo, hi = sorted(c.walk_speed_m_s)
        d_lo, d_hi = sorted(c.bystander_distance_m)
        reach = 6.5  # half the lane's length: they enter and leave out of the cameras' common view
        walks = []
        for _ in range(c.n_bystanders):
            t = None
            while t is None or t < self.duration_s:
                angle = rng.uniform(-np.pi, np.pi)
                normal = np.array([np.cos(angle), np.sin(angle)])
                r = rng.uniform(d_lo, d_hi)
                half = math.sqrt(max(reach**2 - r**2, 1.0))
                heading = np.array([-normal[1], normal[0]])
                speed = rng.uniform(lo, hi)
                if t is None:
                    t = -rng.uniform(0.3, 0.7) * 2.0 * half / speed  # mid-way at t = 0
                shirt = _SHIRTS[rng.integers(len(_SHIRTS))] * rng.uniform(0.8, 1.15, 3)
                trousers = _TROUSERS[rng.integers(len(_TROUSERS))] * rng.uniform(0.8, 1.2, 3)
                colours = np.stack([
                    np.clip(shirt, 0, 1),
                    np.clip(trousers, 0, 1),
                    _SKINS[rng.integers(len(_SKINS))],
                    _HAIRS[rng.integers(len(_HAIRS))],
                    np.full(3, rng.uniform(0.05, 0.3)),
                    np.clip(shirt, 0, 1),
                ])  # fmt: skip
                walks.append(
                    _Walk(
                        t_start=t,
                        start=r * normal - half * heading,
                        heading=heading,
                        speed=speed,
                        length=2.0 * half,
                        scale=rng.uniform(0.95, 1.1),
                        phase=rng.uniform(0.0, 2.0 * np.pi),
                        colours=colours,
                    )
                )
                t += 2.0 * half / speed + rng.uniform(0.0, 1.0)
        return walks

    def object_box(self, time_s: float) -> np.ndarray | None:
        """The passing object at ``time_s``: box (6,) = x0, y0, z0, x1, y1, z1 (m), or None when it is not there."""
        c = self.config
        if not c.passing_object:
            return None
        along = c.object_speed_m_s * (float(time_s) - c.object_time_s)
        if abs(along) > 0.5 * c.object_run_m:
            return None
        a = math.radians(c.object_heading_deg)
        x = c.object_centre_xy[0] + along * math.cos(a)
        y = c.object_centre_xy[1] + along * math.sin(a)
        w, d, h = c.object_size_m
        return np.array([x - 0.5 * w, y - 0.5 * d, 0.0, x + 0.5 * w, y + 0.5 * d, h])

    def train_window(self) -> tuple[float, float] | None:
        """(start, end) in seconds of the train's passage; None without a train."""
        c = self.config
        if not c.train:
            return None
        run = 4.0 * self.layout.hall_half_width_m + c.train_length_m
        return c.train_time_s, c.train_time_s + run / c.train_speed_m_s

    def train_box(self, time_s: float) -> tuple[np.ndarray, float] | None:
        """The train at ``time_s``: (box (6,) = x0, y0, z0, x1, y1, z1, x of its front), or None."""
        window = self.train_window()
        if window is None or not (window[0] <= time_s <= window[1]):
            return None
        c = self.config
        reach = 2.0 * self.layout.hall_half_width_m
        front = c.train_direction * (-reach + c.train_speed_m_s * (time_s - window[0]))
        rear = front - c.train_direction * c.train_length_m
        y = self.layout.track_centre_y_m
        box = np.array([min(front, rear), y - 1.4, 0.15, max(front, rear), y + 1.4, 3.7])
        return box, front

    # -- people -------------------------------------------------------------

    def _active(self, time_s: float):
        for w in self.walks:
            d = w.speed * (time_s - w.t_start)
            if 0.0 <= d <= w.length:
                yield w, d

    def _person(self, w: _Walk, d: float):
        """Ellipsoids (centre, axes, radii, colour), capsules (a, b, r, colour), joint points."""
        s = w.scale
        f = np.array([w.heading[0], w.heading[1], 0.0])
        left = np.array([-w.heading[1], w.heading[0], 0.0])
        up = np.array([0.0, 0.0, 1.0])
        pos = np.array([w.start[0] + w.heading[0] * d, w.start[1] + w.heading[1] * d, 0.0])
        phi = 2.0 * np.pi * d / (1.35 * s) + w.phase
        bob = 0.015 * s * math.cos(2.0 * phi)
        shirt, trousers, skin, hair, shoes, forearm = w.colours
        axes = np.stack([f, left, up])
        ells = [
            (pos + (0.95 * s + bob) * up, (0.11 * s, 0.17 * s, 0.12 * s), trousers),
            (pos + (1.2 * s + bob) * up, (0.12 * s, 0.19 * s, 0.27 * s), shirt),
            (pos + (1.62 * s + bob) * up, (0.1 * s, 0.085 * s, 0.115 * s), skin),
            (pos + (1.65 * s + bob) * up - 0.018 * s * f, (0.103 * s, 0.09 * s, 0.1 * s), hair),
        ]
        caps = [(pos + (1.42 * s + bob) * up, pos + (1.55 * s + bob) * up, 0.045 * s, skin)]
        points = [e[0] for e in ells[:3]]
        for sgn, off in ((1.0, 0.0), (-1.0, np.pi)):
            hip = pos + sgn * 0.09 * s * left + (0.9 * s + bob) * up
            a = 0.42 * math.sin(phi + off)
            k = 0.1 + 0.6 * max(0.0, math.sin(phi + off + 0.5 * np.pi))
            knee = hip + 0.44 * s * (math.sin(a) * f - math.cos(a) * up)
            ankle = knee + 0.43 * s * (math.sin(a - k) * f - math.cos(a - k) * up)
            toe = ankle + 0.15 * s * f - 0.03 * s * up
            b = -0.35 * math.sin(phi + off)
            shoulder = pos + sgn * 0.2 * s * left + (1.43 * s + bob) * up
            elbow = shoulder + 0.29 * s * (math.sin(b) * f - math.cos(b) * up)
            fa = math.sin(b + 0.35) * f - math.cos(b + 0.35) * up
            wrist = elbow + 0.26 * s * fa
            caps += [
                (hip, knee, 0.07 * s, trousers),
                (knee, ankle, 0.05 * s, trousers),
                (ankle, toe, 0.04 * s, shoes),
                (shoulder, elbow, 0.045 * s, shirt),
                (elbow, wrist, 0.038 * s, forearm),
                (wrist, wrist + 0.08 * s * fa, 0.035 * s, skin),
            ]
            points += [hip, knee, ankle, toe, shoulder, elbow, wrist]
        return axes, ells, caps, np.array(points)

    def people_points(self, time_s: float) -> list[np.ndarray]:
        """World points (M, 3) of every person walking at ``time_s`` (joints and body
        centres, metres), e.g. for :class:`mvpose.simulate.shadows.ShadowCaster`."""
        return [self._person(w, d)[3] for w, d in self._active(float(time_s))]

    # -- rendering ----------------------------------------------------------

    def render(
        self, camera: PinholeCamera, time_s: float, env_depth: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The distractors in front of the environment at ``time_s``.

        ``env_depth`` (H, W) is the environment's depth (camera z, m).  Returns
        ``colour`` (H, W, 3) float32 (0 where no distractor), ``depth`` (H, W)
        float32 (inf where none) and ``mask`` (H, W) bool where a distractor is
        the nearest surface.
        """
        w, h = camera.size
        env_depth = np.ascontiguousarray(env_depth, dtype=np.float32)
        if env_depth.shape != (h, w):
            raise ValueError(f"env_depth must have shape {(h, w)} for camera {camera.name!r}, "
                             f"got {env_depth.shape}")  # fmt: skip
        origin, dirs = camera_rays(camera)
        zaxis = np.ascontiguousarray(camera.R[2])
        colour = np.zeros((h, w, 3), dtype=np.float32)
        depth = np.full((h, w), np.inf, dtype=np.float32)
        mask = np.zeros((h, w), dtype=np.bool_)
        time_s = float(time_s)
        train = self.train_box(time_s)
        if train is not None:
            box, front = train
            rect = image_rect(camera, box[:3], box[3:])
            if rect is not None:
                c = self.config
                _k.render_train_kernel(
                    origin, dirs, zaxis, rect, box, front, float(c.train_direction),
                    c.train_car_length_m, c.seed, c.textures, self.light, self.ambient,
                    env_depth, colour, depth, mask,
                )  # fmt: skip
        thing = self.object_box(time_s)
        if thing is not None:
            rect = image_rect(camera, thing[:3], thing[3:])
            if rect is not None:
                c = self.config
                _k.render_train_kernel(
                    origin, dirs, zaxis, rect, thing, float(thing[3]), 1.0, 1.3, c.seed + 1, c.textures,
                    self.light, self.ambient, env_depth, colour, depth, mask,
                )  # fmt: skip
        e_rect, e_c, e_ax, e_r, e_col = [], [], [], [], []
        c_rect, caps, c_col = [], [], []
        for wk, d in self._active(time_s):
            x, y = wk.start + wk.heading * d
            if image_rect(camera, (x - 0.6, y - 0.6, 0.0), (x + 0.6, y + 0.6, 2.0)) is None:
                continue
            axes, ells, cps, _ = self._person(wk, d)
            for centre, radii, col in ells:
                r = max(radii)
                rect = image_rect(camera, centre - r, centre + r)
                if rect is not None:
                    e_rect.append(rect)
                    e_c.append(centre)
                    e_ax.append(axes)
                    e_r.append(radii)
                    e_col.append(col)
            for a, b, r, col in cps:
                rect = image_rect(camera, np.minimum(a, b) - r, np.maximum(a, b) + r)
                if rect is not None:
                    c_rect.append(rect)
                    caps.append([*a, *b, r])
                    c_col.append(col)
        if e_rect or c_rect:
            _k.render_people_kernel(
                origin, dirs, zaxis,
                np.array(e_rect, dtype=np.int64).reshape(-1, 4), np.array(e_c, dtype=np.float64).reshape(-1, 3),
                np.array(e_ax, dtype=np.float64).reshape(-1, 3, 3), np.array(e_r, dtype=np.float64).reshape(-1, 3),
                np.array(e_col, dtype=np.float64).reshape(-1, 3),
                np.array(c_rect, dtype=np.int64).reshape(-1, 4), np.array(caps, dtype=np.float64).reshape(-1, 7),
                np.array(c_col, dtype=np.float64).reshape(-1, 3), self.light, self.ambient, env_depth,
                colour, depth, mask,
            )  # fmt: skip
        return colour, depth, mask

    def composite(self, camera: PinholeCamera, time_s: float, colour: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Draw the distractors into ``colour`` (H, W, 3) and ``depth`` (H, W) in place,
        where nearer than ``depth``; returns the (H, W) bool mask of changed pixels."""
        c, d, m = self.render(camera, time_s, depth)
        colour[m] = c[m]
        depth[m] = d[m]
        return m
