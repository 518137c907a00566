"""Volume carving of foreground masks over a voxel grid of the scene (§3.3; Laurentini 1994).

The grid lies on the floor (world frame, metres, +Z up, floor z = 0): voxel
``(i, j, k)`` has its centre at ``origin + (i + 0.5, j + 0.5, k + 0.5) *
voxel_size``; occupancy arrays are ``(nx, ny, nz)`` ``uint8`` (z fastest).
Voxel centres are projected into every camera once, giving a look-up table of
pixel indices per camera and voxel; carving one frame is then a pass over
that table (:func:`mvpose.preprocess._carving_kernels.carve`).  A voxel is
occupied when it projects into foreground in all cameras that see it, with
``max_misses`` cameras allowed to disagree (default: one miss with four or
more cameras, none otherwise), and at least ``min_views`` foreground hits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import ConfigError
from mvpose.preprocess import _carving_kernels as _k


@dataclass(frozen=True)
class VoxelGrid:
    """Axis-aligned voxel grid: ``origin`` (3,) lower corner (m), cubic ``voxel_size`` (m), ``shape`` (nx, ny, nz)."""

    origin: tuple[float, float, float]
    voxel_size: float
    shape: tuple[int, int, int]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.voxel_size) and self.voxel_size > 0):
            raise ConfigError(f"voxel grid: voxel_size must be > 0 metres, got {self.voxel_size}")
        if len(self.shape) != 3 or min(self.shape) < 1:
            raise ConfigError(f"voxel grid: shape must be three positive counts (nx, ny, nz), got {self.shape}")

    @classmethod
    def from_bounds(cls, lower, upper, voxel_size: float) -> VoxelGrid:
        """Grid covering the box ``lower``..``upper`` (metres, world) with cubes of ``voxel_size``."""
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
            raise ConfigError(f"voxel grid: bounds must be (3,) with upper > lower, got {lo.tolist()}, {hi.tolist()}")
        n = np.maximum(1, np.ceil((hi - lo) / voxel_size - 1e-9)).astype(int)
        return cls(tuple(float(v) for v in lo), float(voxel_size), tuple(int(v) for v in n))

    @classmethod
    def from_cameras(
        cls,
        cameras: list[PinholeCamera],
        voxel_size: float = 0.04,
        height: float = 2.2,
        min_views: int | None = None,
        max_extent: float = 6.0,
        probe_heights: tuple[float, ...] = (0.0, 1.0),
    ) -> VoxelGrid:
        """Grid over the floor region that at least ``min_views`` cameras see (default: all but one of ≥ 4).

        Floor points on a 5 cm raster within ``max_extent`` metres (a square)
        around the point nearest to all optical axes are kept when they
        project into enough images at every ``probe_heights`` (metres); the
        grid is their bounding box, from z = 0 to ``height``.
        """
        n = len(cameras)
        need = default_max_misses(n)
        need = n - need if min_views is None else int(min_views)
        centre = _axes_meeting_point(cameras)
        half = 0.5 * max_extent
        g = np.arange(-half, half + 1e-9, 0.05)
        xx, yy = np.meshgrid(centre[0] + g, centre[1] + g, indexing="ij")
        keep = np.ones(xx.size, dtype=bool)
        for z in probe_heights:
            pts = np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)])
            count = np.zeros(xx.size, dtype=int)
            for cam in cameras:
                count += (cam.depth(pts) > 0.1) & cam.in_image(cam.project(pts))
            keep &= count >= need
        if not keep.any():
            raise ConfigError(
                f"voxel grid: no floor point within {max_extent} m of {centre[:2].round(2).tolist()} is seen by "
                f"{need} cameras; check the calibration or give the grid bounds explicitly"
            )
        xs, ys = xx.ravel()[keep], yy.ravel()[keep]
        lower = (xs.min() - 0.1, ys.min() - 0.1, 0.0)
        upper = (xs.max() + 0.1, ys.max() + 0.1, float(height))
        return cls.from_bounds(lower, upper, voxel_size)

    @property
    def n_voxels(self) -> int:
        return int(np.prod(self.shape))

    def centres(self) -> np.ndarray:
        """(N, 3) world coordinates of the voxel centres, in flat (C-order) index order."""
        axes = [self.origin[a] + (np.arange(self.shape[a]) + 0.5) * self.voxel_size for a in range(3)]
        x, y, z = np.meshgrid(*axes, indexing="ij")
        return np.column_stack([x.ravel(), y.ravel(), z.ravel()])

    def index_to_world(self, ijk: np.ndarray) -> np.ndarray:
        """(M, 3) voxel indices -> (M, 3) centre coordinates (metres)."""
        return np.asarray(self.origin) + (np.asarray(ijk, dtype=np.float64) + 0.5) * self.voxel_size


def default_max_misses(n_cameras: int) -> int:
    """Cameras a voxel may miss foreground in: one with four or more cameras, none otherwise."""
    return 1 if n_cameras >= 4 else 0


def view_centre(cameras: list[PinholeCamera]) -> np.ndarray:
    """(3,) the floor point below the point nearest to every camera's optical axis: where the cameras look."""
    return _axes_meeting_point(cameras)


def _axes_meeting_point(cameras: list[PinholeCamera]) -> np.ndarray:
    """Least-squares point nearest to every camera's optical axis, dropped to the floor."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for cam in cameras:
        d = cam.R[2]  # optical axis in world coordinates
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ cam.centre
    p = np.linalg.lstsq(A, b, rcond=None)[0]
    return np.array([p[0], p[1], 0.0])


class VolumeCarver:
    """Voxel carving for a fixed set of cameras (at the processing resolution of their masks).

    The look-up table of voxel -> pixel per camera is built once
    (:attr:`lookup`, ``(C, N) int64`` flat indices into the concatenated
    masks); :meth:`carve` then costs one pass over the voxels seen by at least
    ``min_views`` cameras.
    """

    def __init__(
        self,
        grid: VoxelGrid,
        cameras: list[PinholeCamera],
        min_views: int = 2,
        max_misses: int | None = None,
        dilation: int = 1,
    ):
        if not cameras:
            raise ConfigError("volume carving needs at least one camera")
        self.grid = grid
        self.cameras = list(cameras)
        self.max_misses = default_max_misses(len(cameras)) if max_misses is None else int(max_misses)
        self.min_views = int(min_views)
        if self.min_views < 1 or self.max_misses < 0:
            raise ConfigError(
                f"volume carving: min_views must be >= 1 and max_misses >= 0, got {min_views}, {max_misses}"
            )
        self.dilation = int(dilation)
        centres = grid.centres()
        self.sizes = [(int(c.size[0]), int(c.size[1])) for c in self.cameras]
        self.offsets = np.cumsum([0] + [w * h for w, h in self.sizes])
        self.lookup = np.empty((len(cameras), len(centres)), dtype=np.int64)
        for c, cam in enumerate(self.cameras):
            uv = np.ascontiguousarray(cam.project(centres))
            front = (cam.depth(centres) > 1e-6).astype(np.uint8)
            w, h = self.sizes[c]
            _k.pixel_lookup(uv, front, w, h, int(self.offsets[c]), self.lookup[c])
        seen = (self.lookup >= 0).sum(axis=0)
        self.seen = seen.reshape(grid.shape)
        self.active = np.flatnonzero(seen >= max(self.min_views, 1 + self.max_misses)).astype(np.int64)
        self._flat = np.zeros(int(self.offsets[-1]), dtype=np.uint8)

    def carve(self, masks: list[np.ndarray | None], dilate: bool = True) -> np.ndarray:
        """Occupancy ``(nx, ny, nz) uint8`` (1 = occupied) from one foreground mask per camera.

        ``masks`` : (H, W) per camera at the carver cameras' sizes, nonzero = foreground; None for a camera
        without signal this frame (it neither confirms nor vetoes a voxel).
        With ``dilate`` the occupancy is dilated by ``dilation`` voxels (6-connected).
        """
        if len(masks) != len(self.cameras):
            raise ValueError(f"carve needs one mask per camera ({len(self.cameras)}), got {len(masks)}")
        usable = np.array([m is not None for m in masks], dtype=np.uint8)
        for c, m in enumerate(masks):
            if m is None:
                continue
            w, h = self.sizes[c]
            if m.shape != (h, w):
                raise ValueError(
                    f"mask of camera {self.cameras[c].name} is {m.shape[1]}x{m.shape[0]}, the carver expects {w}x{h}"
                )
            self._flat[self.offsets[c] : self.offsets[c + 1]] = np.asarray(m, dtype=np.uint8).ravel()
        occ = np.zeros(self.grid.n_voxels, dtype=np.uint8)
        _k.carve(self.lookup, self.active, self._flat, usable, self.min_views, self.max_misses, occ)
        occ = occ.reshape(self.grid.shape)
        if dilate and self.dilation > 0:
            box = occupied_box(occ, pad=self.dilation)
            if box is not None:
                grown = np.ascontiguousarray(occ[box])
                _k.dilate_6(grown, self.dilation)  # 6-connected, as ndimage.binary_dilation's default
                occ[box] = grown
        return occ


def occupied_box(occupancy: np.ndarray, pad: int = 0) -> tuple[slice, slice, slice] | None:
    """Slices of the bounding box of the nonzero voxels grown by ``pad`` (``None`` when empty)."""
    occ = np.ascontiguousarray(occupancy)
    if occ.ndim != 3:
        raise ValueError(f"occupancy must be a (nx, ny, nz) voxel array, got shape {occ.shape}")
    if occ.dtype != np.uint8:
        occ = (occ != 0).view(np.uint8)
    b = np.empty(6, np.int64)
    if not _k.occupied_bounds(occ, b):
        return None
    return tuple(
        slice(max(0, int(b[2 * a]) - pad), min(n, int(b[2 * a + 1]) + 1 + pad)) for a, n in enumerate(occ.shape)
    )


#: Disc radius of a re-projected voxel, in voxel sizes (a cube's half-diagonal is 0.87; its mean half-width ~0.6).
VOXEL_DISC = 0.6


def reproject_voxels(
    points: np.ndarray, voxel_size: float, camera: PinholeCamera, roi: tuple[int, int, int, int] | None = None
) -> np.ndarray:
    """uint8 mask (255 = covered) of voxel centres ``points`` (M, 3, world m) splatted into ``camera``.

    ``roi`` (x0, y0, x1, y1) restricts the output to that pixel box (default: the whole image).
    """
    x0, y0, x1, y1 = roi if roi is not None else (0, 0, camera.width, camera.height)
    mask = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
    p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return mask
    depth = camera.depth(p)
    uv = np.ascontiguousarray(camera.project(p))
    radius = np.where(depth > 1e-3, VOXEL_DISC * voxel_size * camera.fx / np.maximum(depth, 1e-3), 0.0)
    _k.splat_discs(uv, np.ascontiguousarray(radius), float(x0), float(y0), mask)
    return mask
