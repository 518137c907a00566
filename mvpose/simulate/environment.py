"""The static, textured train-station platform of the simulated sequences.

A hall of analytic primitives in the world frame (metres, +Z up, floor
z = 0): the floor plane (paving tiles with grime, a yellow safety line and
edge stones, then a rail track beyond the platform edge at ``+y``), a
ceiling with strip lights, four walls (posters over the track, bricks on the
left, adverts on the right, concrete at the front), pillars (vertical
cylinders), benches and a kiosk (boxes).  Props keep out of the acting area
(radius ``PROP_FREE_RADIUS_M`` around the origin); two pillars stand behind
it as seen from the usual camera positions, so they hide the background and
can hide the subject when it walks there.  The side walls stop short of the
platform edge so the track (and the train of
:mod:`mvpose.simulate.distractors`) runs through the hall, and leave passages
at both ends of the platform where background people walk in and out.

:func:`render_environment` casts one ray per pixel through the camera's
lens model (:meth:`PinholeCamera.pixel_rays`) and shades hits with Lambert's
law under a ceiling light, with an ambient term (the paper's setting, §4:
an indoor platform under artificial light).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.config.schema import meta
from mvpose.errors import ConfigError
from mvpose.simulate import _environment_kernels as _k

#: No prop stands closer than this (m) to the origin (the subject's acting area).
PROP_FREE_RADIUS_M = 2.0

#: Width (m) of the passages at both ends of the side walls (people walk in there).
PASSAGE_M = 1.2

#: Object ids of the ``ids`` image of :func:`render_environment`.
ID_NONE = 0
ID_FLOOR = 1
ID_CEILING = 2
ID_WALL_BACK = 3
ID_WALL_LEFT = 4
ID_WALL_RIGHT = 5
ID_WALL_FRONT = 6
ID_PILLAR_FIRST = 10
ID_BENCH_FIRST = 30
ID_KIOSK = 50

_PILLARS_XY = ((-3.3, 2.3), (3.3, 2.3), (-1.8, -4.8), (1.8, -4.8), (-5.5, 0.5), (5.5, 0.5))
_BENCHES = (  # (x0, y0, x1, y1) footprint, seat height 0.45 m
    (-6.4, 4.9, -4.6, 5.35),
    (4.6, 4.9, 6.4, 5.35),
    (6.0, -6.4, 6.45, -4.6),
)
_KIOSK = (-7.4, -7.0, -5.8, -5.8, 2.5)  # x0, y0, x1, y1, height


@dataclass(frozen=True)
class EnvironmentConfig:
    """Layout and look of the platform scene (metres; light direction points to the light)."""

    seed: int = field(default=0, metadata=meta(min=0))
    textures: bool = True
    pillars: bool = True
    benches: bool = True
    kiosk: bool = True
    track: bool = True
    hall_half_width_m: float = field(default=9.0, metadata=meta(unit="m", min=6.0, max=50.0))
    front_wall_y_m: float = field(default=-9.0, metadata=meta(unit="m", min=-50.0, max=-6.0))
    ceiling_height_m: float = field(default=5.0, metadata=meta(unit="m", min=3.0, max=20.0))
    pillar_radius_m: float = field(default=0.25, metadata=meta(unit="m", min=0.05, max=1.0))
    #: The platform ends here (+y); the safety line runs 0.3 m before, the track beyond.
    platform_edge_y_m: float = field(default=6.3, metadata=meta(unit="m", min=3.0, max=40.0))
    light_direction: tuple[float, float, float] = field(
        default=(0.25, -0.35, 1.0), metadata=meta(doc="towards the light, world", length=3)
    )
    ambient: float = field(default=0.45, metadata=meta(min=0.0, max=1.0))

    def __post_init__(self) -> None:
        L = np.asarray(self.light_direction, dtype=np.float64)
        if L.shape != (3,) or not np.all(np.isfinite(L)) or L[2] <= 0.0:
            raise ConfigError(
                f"environment.light_direction must be 3 finite numbers pointing up (z > 0) "
                f"towards the light, got {self.light_direction!r}"
            )

    @property
    def track_centre_y_m(self) -> float:
        """Centre line (y, m) of the rail track, where the train runs."""
        return self.platform_edge_y_m + 1.725

    @property
    def back_wall_y_m(self) -> float:
        """Inner face (y, m) of the wall behind the track."""
        return self.platform_edge_y_m + 3.6

    @property
    def light_unit(self) -> np.ndarray:
        """Unit vector (3,) towards the light (world)."""
        L = np.asarray(self.light_direction, dtype=np.float64)
        return L / np.linalg.norm(L)


@dataclass(frozen=True, eq=False)
class Environment:
    """Primitive arrays of a built platform scene (read-only, world frame, metres).

    ``boxes`` (NB, 6) = (x0, y0, z0, x1, y1, z1) axis-aligned, with
    ``box_material`` and ``box_id`` (NB,); ``cylinders`` (NC, 5) = (cx, cy,
    radius, z0, z1) vertical, with ``cylinder_id``.  ``names`` maps object
    ids to names.  ``prop_boxes``/``prop_cylinders`` cast shadows.
    """

    config: EnvironmentConfig
    boxes: np.ndarray
    box_material: np.ndarray
    box_id: np.ndarray
    cylinders: np.ndarray
    cylinder_id: np.ndarray
    prop_boxes: np.ndarray
    prop_cylinders: np.ndarray
    names: dict[int, str]

    @property
    def floor_z(self) -> float:
        return 0.0

    @property
    def light_unit(self) -> np.ndarray:
        return self.config.light_unit


def _ro(a, dtype) -> np.ndarray:
    a = np.array(a, dtype=dtype, order="C", copy=True)
    a.flags.writeable = False
    return a


def build_environment(config: EnvironmentConfig | None = None) -> Environment:
    """The platform's primitives for ``config`` (defaults when None)."""
    c = config or EnvironmentConfig()
    hx = c.hall_half_width_m
    edge = c.platform_edge_y_m
    back = c.back_wall_y_m
    front = c.front_wall_y_m
    top = c.ceiling_height_m + 0.5
    thick = 0.3
    boxes, mats, ids, names = [], [], [], {ID_FLOOR: "floor", ID_CEILING: "ceiling"}

    def add(box, mat, oid, name):
        boxes.append(box)
        mats.append(mat)
        ids.append(oid)
        names[oid] = name

    add(
        (-4 * hx, back, -0.5, 4 * hx, back + thick, top),
        _k.MAT_POSTER_WALL,
        ID_WALL_BACK,
        "back wall",
    )
    # The side walls leave passages (PASSAGE_M wide) at both ends, where people walk in and out.
    y0, y1 = front + PASSAGE_M, edge - PASSAGE_M
    add((-hx - thick, y0, -0.5, -hx, y1, top), _k.MAT_BRICK_WALL, ID_WALL_LEFT, "left wall")
    add((hx, y0, -0.5, hx + thick, y1, top), _k.MAT_AD_WALL, ID_WALL_RIGHT, "right wall")
    add(
        (-hx - thick, front - thick, -0.5, hx + thick, front, top),
        _k.MAT_CONCRETE_WALL,
        ID_WALL_FRONT,
        "front wall",
    )
    n_walls = len(boxes)
    if c.benches:
        for k, (x0, y0, x1, y1) in enumerate(_BENCHES):
            add((x0, y0, 0.0, x1, y1, 0.45), _k.MAT_BENCH, ID_BENCH_FIRST + k, f"bench {k}")
    if c.kiosk:
        x0, y0, x1, y1, h = _KIOSK
        add((x0, y0, 0.0, x1, y1, h), _k.MAT_KIOSK, ID_KIOSK, "kiosk")
    cylinders, cyl_ids = [], []
    if c.pillars:
        for k, (x, y) in enumerate(_PILLARS_XY):
            cylinders.append((x, y, c.pillar_radius_m, -0.5, c.ceiling_height_m + 0.5))
            cyl_ids.append(ID_PILLAR_FIRST + k)
            names[ID_PILLAR_FIRST + k] = f"pillar {k}"
    boxes_a = np.array(boxes, dtype=np.float64).reshape(-1, 6)
    cyl_a = np.array(cylinders, dtype=np.float64).reshape(-1, 5)
    for b in boxes_a[n_walls:]:
        r = math.hypot(max(b[0], min(0.0, b[3])), max(b[1], min(0.0, b[4])))
        if r < PROP_FREE_RADIUS_M:  # pragma: no cover - a layout bug, not user input
            raise ConfigError(f"a prop box {b.tolist()} stands in the acting area")
    return Environment(
        config=c,
        boxes=_ro(boxes_a, np.float64),
        box_material=_ro(mats, np.int64),
        box_id=_ro(ids, np.int64),
        cylinders=_ro(cyl_a, np.float64),
        cylinder_id=_ro(cyl_ids, np.int64),
        prop_boxes=_ro(boxes_a[n_walls:], np.float64),
        prop_cylinders=_ro(cyl_a, np.float64),
        names=names,
    )


_RAY_CACHE: OrderedDict = OrderedDict()
_RAY_CACHE_SIZE = 8


def _ray_grid(camera: PinholeCamera):
    if not isinstance(camera, PinholeCamera):
        raise TypeError(f"camera must be a PinholeCamera, got {type(camera).__name__}")
    hit = _RAY_CACHE.get(camera)
    if hit is not None:
        _RAY_CACHE.move_to_end(camera)
        return hit
    w, h = camera.size
    jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    px = np.column_stack([jj.ravel(), ii.ravel()])
    origins, d = camera.pixel_rays(px)
    dirs = d.reshape(h, w, 3)
    dc = dirs @ camera.R.T  # camera-frame directions
    xn = dc[..., 0] / dc[..., 2]
    yn = dc[..., 1] / dc[..., 2]
    bounds = (xn.min(axis=0), xn.max(axis=0), yn.min(axis=1), yn.max(axis=1))
    hit = (_ro(origins[0], np.float64), _ro(dirs, np.float64), bounds)
    _RAY_CACHE[camera] = hit
    while len(_RAY_CACHE) > _RAY_CACHE_SIZE:
        _RAY_CACHE.popitem(last=False)
    return hit


def camera_rays(camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel viewing rays of ``camera``: (centre (3,), unit directions (H, W, 3)), world.

    Pixel (row i, column j) is the ray through image point (j, i), through the
    lens distortion (:meth:`PinholeCamera.pixel_rays`).  The arrays are
    read-only and cached for the last few cameras.
    """
    origin, dirs, _ = _ray_grid(camera)
    return origin, dirs


#: Corner index pairs of the 12 edges of a box whose corners are enumerated x-major, then y, then z.
_BOX_EDGES = tuple((a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1)


def image_rect(camera: PinholeCamera, lo, hi) -> np.ndarray | None:
    """Pixel rectangle (row0, row1, col0, col1), end-exclusive, that covers every pixel
    whose ray can meet the world box [lo, hi] (metres); None when none can.

    Conservative with lens distortion: a column is kept when any of its pixels'
    undistorted normalised x lies in the box's range (likewise rows), so the
    rectangle is exact for a pinhole and a superset otherwise.  A box partly
    behind the camera is clipped at the near plane first.
    """
    _, _, (cmin, cmax, rmin, rmax) = _ray_grid(camera)
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    pc = camera.world_to_camera(corners)
    near = 1e-3
    front = pc[:, 2] > near
    if not front.any():
        return None
    if not front.all():
        # Clip the box's edges against the near plane: the visible part of the box is the
        # convex hull of its corners in front and the edges' crossing points.
        pts = [pc[front]]
        for a, b in _BOX_EDGES:
            za, zb = pc[a, 2], pc[b, 2]
            if (za > near) != (zb > near):
                f = (near - za) / (zb - za)
                pts.append((pc[a] + f * (pc[b] - pc[a]))[None])
        pc = np.concatenate(pts)
        pc[:, 2] = np.maximum(pc[:, 2], near)
    xn = pc[:, 0] / pc[:, 2]
    yn = pc[:, 1] / pc[:, 2]
    cols = np.flatnonzero((cmax >= xn.min()) & (cmin <= xn.max()))
    rows = np.flatnonzero((rmax >= yn.min()) & (rmin <= yn.max()))
    if cols.size == 0 or rows.size == 0:
        return None
    return np.array([rows[0], rows[-1] + 1, cols[0], cols[-1] + 1], dtype=np.int64)


def render_environment(env: Environment, camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render the static scene seen by ``camera``.

    Returns ``colour`` (H, W, 3) float32 linear RGB in [0, 1], ``depth`` (H, W)
    float32 = distance along the camera's optical axis (camera-frame z,
    metres; inf where nothing is hit) and ``ids`` (H, W) int16 object ids
    (``ID_FLOOR``, ``ID_PILLAR_FIRST + k``, ..., see ``env.names``).
    """
    if not isinstance(env, Environment):
        raise TypeError(f"env must be an Environment from build_environment, got {type(env)}")
    origin, dirs = camera_rays(camera)
    h, w = dirs.shape[:2]
    colour = np.empty((h, w, 3), dtype=np.float32)
    depth = np.empty((h, w), dtype=np.float32)
    ids = np.empty((h, w), dtype=np.int16)
    c = env.config
    _k.render_environment_kernel(
        origin, dirs, np.ascontiguousarray(camera.R[2]), env.floor_z, c.ceiling_height_m,
        env.boxes, env.box_material, env.box_id, env.cylinders, env.cylinder_id,
        env.prop_boxes, env.prop_cylinders, env.light_unit, float(c.ambient),
        bool(c.textures), int(c.seed), c.platform_edge_y_m - 0.3, c.platform_edge_y_m,
        bool(c.track), colour, depth, ids,
    )  # fmt: skip
    return colour, depth, ids
