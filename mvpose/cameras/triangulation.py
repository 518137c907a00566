"""Multi-view triangulation of image points into world points.

Used by the hypothesis verification of Hofmann & Gavrila (2012), Sect. 3.6.1:
the 2D locations of a pose in several cameras are triangulated into its 3D
position x, and a hypothesis whose triangulation is inconsistent is
discarded.  Method: a linear DLT on undistorted normalised coordinates,
refined by Levenberg-Marquardt on the pixel reprojection error with the
analytic projection Jacobian (J_P of eq. 12).  A result is *consistent* when
the largest reprojection error is <= ``threshold_px`` and the point lies in
front of every camera used.  Degenerate input (fewer than two valid views,
parallel rays) gives ``ok = False``, not an exception.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mvpose.cameras import _triangulation_kernels as _tk
from mvpose.cameras.pinhole import PinholeCamera

DEFAULT_THRESHOLD_PX = 10.0
DEFAULT_MAX_ITERATIONS = 20


@dataclass(frozen=True, eq=False)
class TriangulationResult:
    """One triangulated point.

    point (3,) world metres (NaN when not ok); reprojection_errors (C,) px
    (NaN for views not used); mean_error px over used views; consistent;
    n_views used; ok (False: fewer than 2 views or a singular system).
    """

    point: np.ndarray
    reprojection_errors: np.ndarray
    mean_error: float
    consistent: bool
    n_views: int
    ok: bool


@dataclass(frozen=True, eq=False)
class TriangulationBatch:
    """N triangulated points: the fields of :class:`TriangulationResult` as arrays.

    points (N,3), reprojection_errors (N,C), mean_errors (N,), consistent (N,)
    bool, n_views (N,) int, ok (N,) bool.  ``batch[i]`` gives one result.
    """

    points: np.ndarray
    reprojection_errors: np.ndarray
    mean_errors: np.ndarray
    consistent: np.ndarray
    n_views: np.ndarray
    ok: np.ndarray

    def __len__(self) -> int:
        return len(self.points)

    def __getitem__(self, i: int) -> TriangulationResult:
        return TriangulationResult(
            point=self.points[i].copy(),
            reprojection_errors=self.reprojection_errors[i].copy(),
            mean_error=float(self.mean_errors[i]),
            consistent=bool(self.consistent[i]),
            n_views=int(self.n_views[i]),
            ok=bool(self.ok[i]),
        )


def _pack(cameras: Sequence[PinholeCamera]):
    cams = list(cameras)
    if not cams or not all(isinstance(c, PinholeCamera) for c in cams):
        raise ValueError("cameras must be a non-empty sequence of PinholeCamera")
    Rs = np.ascontiguousarray(np.stack([c.R for c in cams]))
    ts = np.ascontiguousarray(np.stack([c.t for c in cams]))
    intr = np.array([[c.fx, c.fy, c.cx, c.cy] for c in cams], dtype=np.float64)
    dists = np.ascontiguousarray(np.stack([c.dist for c in cams]))
    return Rs, ts, intr, dists


def triangulate_points(
    cameras: Sequence[PinholeCamera],
    pixels: np.ndarray,
    valid: np.ndarray | None = None,
    threshold_px: float = DEFAULT_THRESHOLD_PX,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
) -> TriangulationBatch:
    """Triangulate N points from pixels (N,C,2) in C cameras.

    ``valid`` (N,C) bool marks the observations to use (default: all);
    non-finite pixels are never used.  Returns a :class:`TriangulationBatch`.
    """
    Rs, ts, intr, dists = _pack(cameras)
    n_cams = len(Rs)
    px = np.asarray(pixels, dtype=np.float64)
    if px.ndim != 3 or px.shape[1:] != (n_cams, 2):
        raise ValueError(f"pixels must have shape (N, {n_cams}, 2) for {n_cams} cameras, got {px.shape}")
    if valid is None:
        use = np.ones(px.shape[:2], dtype=np.bool_)
    else:
        use = np.asarray(valid)
        if use.shape != px.shape[:2] or use.dtype != np.bool_:
            raise ValueError(f"valid must be a bool array of shape {px.shape[:2]}, got {use.dtype} {use.shape}")
    threshold = float(threshold_px)
    if not threshold >= 0.0:
        raise ValueError(f"threshold_px must be >= 0 pixels, got {threshold_px}")
    if int(max_iterations) < 0:
        raise ValueError(f"max_iterations must be >= 0, got {max_iterations}")
    n = px.shape[0]
    points = np.empty((n, 3), dtype=np.float64)
    errors = np.empty((n, n_cams), dtype=np.float64)
    status = np.empty(n, dtype=np.int8)
    n_views = np.empty(n, dtype=np.int64)
    consistent = np.empty(n, dtype=np.bool_)
    _tk.triangulate_kernel(
        Rs, ts, intr, dists,
        np.ascontiguousarray(px), np.ascontiguousarray(use),
        threshold, int(max_iterations),
        points, errors, status, n_views, consistent,
    )  # fmt: skip
    ok = status == _tk.STATUS_OK
    mean = np.full(n, np.nan)
    if np.any(ok):
        mean[ok] = np.nanmean(errors[ok], axis=1)
    return TriangulationBatch(points, errors, mean, consistent, n_views, ok)


def triangulate_point(
    cameras: Sequence[PinholeCamera],
    pixels: np.ndarray,
    valid: np.ndarray | None = None,
    threshold_px: float = DEFAULT_THRESHOLD_PX,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
) -> TriangulationResult:
    """Triangulate one point from pixels (C,2); ``valid`` (C,) bool (default all)."""
    px = np.asarray(pixels, dtype=np.float64)
    v = None if valid is None else np.asarray(valid)[None]
    return triangulate_points(cameras, px[None], v, threshold_px, max_iterations)[0]


def ray_closest_points(
    origins_a: np.ndarray,
    directions_a: np.ndarray,
    origins_b: np.ndarray,
    directions_b: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of pairs of lines o + s d, arrays (...,3).

    Returns (point on a (...,3), point on b (...,3), distance (...)); for
    parallel lines all three are NaN.  The midpoint of the two points is the
    classic two-view triangulation of Sect. 3.6.1 and the distance its
    consistency measure.
    """
    oa, da, ob, db = (np.asarray(a, dtype=np.float64) for a in
                      (origins_a, directions_a, origins_b, directions_b))  # fmt: skip
    w = oa - ob
    a = np.sum(da * da, axis=-1)
    b = np.sum(da * db, axis=-1)
    c = np.sum(db * db, axis=-1)
    d = np.sum(da * w, axis=-1)
    e = np.sum(db * w, axis=-1)
    den = a * c - b * b
    parallel = den <= 1e-14 * a * c
    den = np.where(parallel, 1.0, den)
    s = np.where(parallel, np.nan, (b * e - c * d) / den)
    u = np.where(parallel, np.nan, (a * e - b * d) / den)
    pa = oa + s[..., None] * da
    pb = ob + u[..., None] * db
    return pa, pb, np.linalg.norm(pa - pb, axis=-1)
