"""2D pose exemplars (§3.4.1): orthographic silhouettes of the generic body at a fixed scale.

The exemplar camera (:meth:`ExemplarRenderer.camera`) is orthographic,
``scale_px_per_m`` pixels per metre, looking at the torso centre (the root,
placed at the world origin) from azimuth 0 - the camera sits on world +x
and looks along -x, so a pose's ψt is the torso rotation relative to the
camera - with elevation ``elevation_deg`` above the horizontal; the root
lands at the image centre ((w - 1)/2, (h - 1)/2).  World +Z is image up.

Per exemplar we keep, as the paper does, the silhouette contour only:
the mask pixels with a 4-neighbour outside the mask (the inner boundary,
:func:`mvpose.render.edges.silhouette_edges`), subsampled evenly to at most
``max_contour_points`` (x, y) int16 pixels (:class:`ContourSet`, CSR).  The
distance transform of the full edge image (exact Euclidean, px) serves the
bi-directional chamfer distance; it is float32 or uint8 quantised to
``1/dt_steps_per_px`` px (clipped at 255 steps), see :class:`ExemplarSet`.

Chamfer distance between exemplars a, b: uni-directional
D(a -> b) = mean over a's contour points of DT_b (integer points, no
interpolation); bi-directional = (D(a -> b) + D(b -> a)) / 2.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mvpose.library import _exemplar_kernels as _k


def _readonly(a, dtype) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=dtype)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class ContourSet:
    """Contours of N exemplars in CSR layout.

    offsets : (N + 1,) int64, exemplar i owns ``points[offsets[i]:offsets[i + 1]]``.
    points : (M, 2) int16 pixel coordinates (x = column, y = row) at library scale.
    """

    offsets: np.ndarray
    points: np.ndarray

    def __post_init__(self) -> None:
        off = _readonly(self.offsets, np.int64)
        pts = _readonly(np.asarray(self.points).reshape(-1, 2), np.int16)
        if off.ndim != 1 or off.size < 1 or off[0] != 0 or np.any(np.diff(off) < 0) or off[-1] != len(pts):
            raise ValueError(
                "ContourSet: offsets must start at 0, not decrease and end at "
                f"len(points) = {len(pts)}; got {off[:5]}..."
            )
        object.__setattr__(self, "offsets", off)
        object.__setattr__(self, "points", pts)

    def __len__(self) -> int:
        return int(self.offsets.size - 1)

    @property
    def counts(self) -> np.ndarray:
        return np.diff(self.offsets)

    def of(self, i: int) -> np.ndarray:
        """(k, 2) contour points of exemplar i."""
        return self.points[self.offsets[i] : self.offsets[i + 1]]

    def subset(self, indices) -> ContourSet:
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        counts = self.counts[idx]
        off = np.zeros(idx.size + 1, dtype=np.int64)
        np.cumsum(counts, out=off[1:])
        if idx.size == 0:
            return ContourSet(off, np.zeros((0, 2), np.int16))
        starts = self.offsets[idx]
        gather = np.repeat(starts - off[:-1], counts) + np.arange(off[-1])
        return ContourSet(off, self.points[gather])

    @staticmethod
    def concatenate(sets) -> ContourSet:
        sets = list(sets)
        if not sets:
            return ContourSet(np.zeros(1, np.int64), np.zeros((0, 2), np.int16))
        counts = np.concatenate([s.counts for s in sets])
        off = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(counts, out=off[1:])
        return ContourSet(off, np.concatenate([s.points for s in sets]))


@dataclass(frozen=True, eq=False)
class ExemplarSet:
    """Contours and distance transforms of N exemplars (what the chamfer distances need).

    contours : :class:`ContourSet` of the N exemplars.
    dts : (N, H, W) float32 (px) or uint8 (steps of ``dt_scale`` px).
    dt_scale : pixels per stored DT unit (1.0 for float32).
    """

    contours: ContourSet
    dts: np.ndarray
    dt_scale: float = 1.0

    def __post_init__(self) -> None:
        dts = np.asarray(self.dts)
        if dts.dtype not in (np.float32, np.uint8) or dts.ndim != 3:
            raise ValueError(f"ExemplarSet: dts must be (N, H, W) float32 or uint8, got {dts.dtype} {dts.shape}")
        if dts.shape[0] != len(self.contours):
            raise ValueError(f"ExemplarSet: {dts.shape[0]} distance transforms for {len(self.contours)} contours")
        if not (math.isfinite(self.dt_scale) and self.dt_scale > 0):
            raise ValueError(f"ExemplarSet: dt_scale must be > 0 px per unit, got {self.dt_scale}")
        object.__setattr__(self, "dts", np.ascontiguousarray(dts))
        object.__setattr__(self, "dt_scale", float(self.dt_scale))

    def __len__(self) -> int:
        return len(self.contours)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) px."""
        return int(self.dts.shape[2]), int(self.dts.shape[1])

    @property
    def empty_distance(self) -> float:
        """Chamfer distance given to an exemplar without contour points (the image diagonal)."""
        w, h = self.image_size
        return math.hypot(w, h)

    def flat_dts(self) -> np.ndarray:
        """(N, H*W) view of the distance transforms (row-major), for the linear-point kernels."""
        return self.dts.reshape(self.dts.shape[0], -1)

    def linear_points(self) -> np.ndarray:
        """(M,) int32 y * W + x of every contour point (clamped into the image), row-aligned with the contours."""
        w, h = self.image_size
        out = np.empty(len(self.contours.points), dtype=np.int32)
        _k.linear_points(self.contours.points, w, h, out)
        return out

    def subset(self, indices) -> ExemplarSet:
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        return ExemplarSet(self.contours.subset(idx), self.dts[idx], self.dt_scale)

    @staticmethod
    def concatenate(sets) -> ExemplarSet:
        sets = list(sets)
        if not sets:
            raise ValueError("ExemplarSet.concatenate needs at least one set")
        return ExemplarSet(
            ContourSet.concatenate(s.contours for s in sets),
            np.concatenate([s.dts for s in sets]),
            sets[0].dt_scale,
        )


def _check_pair(a: ExemplarSet, b: ExemplarSet) -> None:
    if a.image_size != b.image_size:
        raise ValueError(f"exemplar sets of different image sizes: {a.image_size} vs {b.image_size}")


def _indices(idx, n: int, what: str) -> np.ndarray:
    i = np.ascontiguousarray(np.arange(n) if idx is None else np.asarray(idx).reshape(-1), dtype=np.int64)
    if i.size and (i.min() < 0 or i.max() >= n):
        raise ValueError(f"{what} must lie in [0, {n}), got range [{i.min()}, {i.max()}]")
    return i


def directed_chamfer(a: ExemplarSet, b: ExemplarSet, ia=None, ib=None) -> np.ndarray:
    """(len(ia), len(ib)) float32: uni-directional D(a -> b), mean of DT_b under a's contour (px)."""
    _check_pair(a, b)
    ia = _indices(ia, len(a), "ia")
    ib = _indices(ib, len(b), "ib")
    out = np.empty((ia.size, ib.size), dtype=np.float32)
    _k.directed_block(a.contours.offsets, a.contours.points, ia, b.dts, ib, b.dt_scale, a.empty_distance, out)
    return out


def chamfer_matrix(a: ExemplarSet, b: ExemplarSet | None = None, ia=None, ib=None) -> np.ndarray:
    """(len(ia), len(ib)) float32: bi-directional chamfer (D(a -> b) + D(b -> a)) / 2 in px."""
    b = a if b is None else b
    _check_pair(a, b)
    ia = _indices(ia, len(a), "ia")
    ib = _indices(ib, len(b), "ib")
    out = np.empty((ia.size, ib.size), dtype=np.float32)
    ca, cb = a.contours, b.contours
    _k.symmetric_block(
        ca.offsets, ca.points, a.dts, a.dt_scale, ia, cb.offsets, cb.points, b.dts, b.dt_scale, ib,
        a.empty_distance, out,
    )  # fmt: skip
    return out


def chamfer_pairs(a: ExemplarSet, ia, b: ExemplarSet | None = None, ib=None) -> np.ndarray:
    """(K,) float32: bi-directional chamfer of the pairs (ia[k] of a, ib[k] of b), px."""
    b = a if b is None else b
    _check_pair(a, b)
    ia = _indices(ia, len(a), "ia")
    ib = _indices(ib, len(b), "ib")
    if ia.shape != ib.shape:
        raise ValueError(f"ia and ib must have the same length, got {ia.size} and {ib.size}")
    out = np.empty(ia.size, dtype=np.float32)
    ca, cb = a.contours, b.contours
    _k.symmetric_pairs(
        ca.offsets, ca.points, a.dts, a.dt_scale, ia, cb.offsets, cb.points, b.dts, b.dt_scale, ib,
        a.empty_distance, out,
    )  # fmt: skip
    return out


class ExemplarRenderer:
    """Renders exemplars of poses (N, 13) rad with the generic body (§3.4.1).

    ``model`` : :class:`mvpose.body.body_model.BodyModel`; ``config`` :
    :class:`mvpose.library.library_config.ExemplarConfig`.  The body mesh
    (``mesh_u`` x ``mesh_v`` per part) and the camera are built once; every
    batch call runs one nogil kernel over the poses, reusing its buffers.
    Rendering cost: see docs/exemplar_tree.md.
    """

    def __init__(self, model, config) -> None:
        from mvpose.cameras.orthographic import OrthographicCamera
        from mvpose.render.body_mesh import BodyMesh

        self.model = model
        self.config = config
        self.mesh = BodyMesh.from_model(model, int(config.mesh_u), int(config.mesh_v))
        size = (int(config.width_px), int(config.height_px))
        self.camera = OrthographicCamera.for_azimuth(
            0.0, math.radians(config.elevation_deg), float(config.scale_px_per_m), size
        )
        dtype = getattr(config, "dt_dtype", "float32")
        self.dt_dtype = np.dtype(dtype)
        steps = float(getattr(config, "dt_steps_per_px", 4))
        self._q = steps if self.dt_dtype == np.uint8 else 0.0
        self.dt_scale = 1.0 / steps if self.dt_dtype == np.uint8 else 1.0

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) px."""
        return self.camera.size

    def _poses(self, poses) -> np.ndarray:
        p = np.asarray(poses, dtype=np.float64)
        if p.ndim == 1:
            p = p[None]
        if p.ndim != 2 or p.shape[1] != 13 or not np.isfinite(p).all():
            raise ValueError(f"poses must be finite (N, 13) joint angles in radians (eq. 3), got shape {p.shape}")
        return np.ascontiguousarray(p)

    def _render(self, poses, want_masks: bool, want_dts: bool):
        from mvpose.body.kinematics import forward_kinematics

        p = self._poses(poses)
        n = p.shape[0]
        w, h = self.image_size
        T = np.ascontiguousarray(forward_kinematics(self.model, p, np.zeros((n, 3))).part_transforms)
        masks = np.empty((n if want_masks else 1, h, w), dtype=np.uint8)
        dts = np.empty((n if want_dts else 1, h, w), dtype=self.dt_dtype)
        m = int(self.config.max_contour_points)
        pts = np.empty((n, m, 2), dtype=np.int16)
        counts = np.empty(n, dtype=np.int64)
        cam = self.camera
        mesh = self.mesh
        _k.render_exemplars(
            mesh.vertices, mesh.vertex_part, mesh.triangles, mesh.triangle_part, *mesh.polygon_fill_args, T,
            cam.R, cam.scale, cam.centre[0], cam.centre[1], m, self._q, math.hypot(w, h), want_masks, want_dts,
            masks, dts, pts, counts,
        )  # fmt: skip
        off = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(counts, out=off[1:])
        keep = (np.arange(m)[None, :] < counts[:, None]).reshape(-1)
        contours = ContourSet(off, pts.reshape(-1, 2)[keep])
        return contours, (masks if want_masks else None), (dts if want_dts else None)

    def contours(self, poses) -> ContourSet:
        """Subsampled silhouette contour points (CSR) of each pose."""
        return self._render(poses, False, False)[0]

    def masks(self, poses) -> np.ndarray:
        """(N, H, W) uint8 silhouettes (255 inside), identical to ``render_silhouette``."""
        return self._render(poses, True, False)[1]

    def distance_transforms(self, poses) -> np.ndarray:
        """(N, H, W) distance transforms of the full silhouette edges (float32 px or uint8 steps)."""
        return self._render(poses, False, True)[2]

    def exemplars(self, poses) -> ExemplarSet:
        """Contours and distance transforms of each pose (the input of the chamfer distances)."""
        contours, _, dts = self._render(poses, False, True)
        return ExemplarSet(contours, dts, self.dt_scale)


class PoseArraySource:
    """Exemplar source over pose ids: ``render(ids)`` -> :class:`ExemplarSet` of ``pose_fn(ids)``.

    ``pose_fn`` maps int64 pose ids (M,) to poses (M, 13) rad (e.g.
    ``PoseGrid.poses``, or indexing an array); ``n_poses`` is the size of the id space.
    """

    def __init__(
        self, renderer: ExemplarRenderer, pose_fn: Callable[[np.ndarray], np.ndarray] | np.ndarray, n_poses=None
    ):
        if isinstance(pose_fn, np.ndarray):
            poses = np.ascontiguousarray(pose_fn, dtype=np.float64)
            self.n_poses = len(poses)
            self._pose_fn = lambda ids: poses[ids]
        else:
            if n_poses is None:
                raise ValueError("PoseArraySource: pass n_poses with a pose function")
            self.n_poses = int(n_poses)
            self._pose_fn = pose_fn
        self.renderer = renderer

    def poses(self, ids) -> np.ndarray:
        return np.asarray(self._pose_fn(np.asarray(ids, dtype=np.int64)), dtype=np.float64)

    def render(self, ids) -> ExemplarSet:
        return self.renderer.exemplars(self.poses(ids))
