"""Average chamfer distance of rim vertices and its analytic gradient (§3.6.3, eqs. 10-12).

* :func:`chamfer_lookup` - d_ch of eq. 11, the bilinear interpolation of a
  distance-transform image T_c (float32 (H, W), pixels) at image points,
  pixel (i, j) centre at (x, y) = (j, i); with its 1x2 Jacobian J_d.
* :func:`average_chamfer` - D_C of eq. 10: per camera the mean of d_ch over
  that camera's rim vertices, then the mean over cameras.
* :func:`average_chamfer_and_gradient` - D_C and dD_C/d(pi, x) (16,) of
  eq. 12, J_d . J_P . dp/d(pi, x) per vertex, with the rim set fixed (each
  vertex moves rigidly with its part: world = T_part @ local).

Points outside the image: by default (``outside_penalty=None``) d_ch is the
value at the nearest image point plus the distance (px) to it - continuous,
with a gradient that pulls the vertex back into the image.  A number instead
gives that constant penalty with zero gradient.  Cameras whose rim set is
empty are left out of the mean over cameras; with no rim vertex at all D_C
is inf and the gradient zero.

Vertices are projected as they are: a vertex behind a pinhole camera is
mirrored (as ``cv2.projectPoints`` does), so callers keep the body in front
of the cameras.

Implementation of eq. 12: J_P is the analytic projection Jacobian of the
camera kernels (distortion included) and dp/d(pi, x) the body's point
Jacobian, which is affine in p on a rigid part.  The kernel therefore sums,
per part, g = J_d J_P and g p^T over the vertices, and contracts these
moments with the point Jacobian at p = 0 and the unit vectors once per part
- the same sum as per-vertex products, at a fraction of the cost.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mvpose.render import _chamfer_kernels as _k
from mvpose.render.rim_vertices import RimVertices

_IDENTITY = np.eye(4).reshape(1, 4, 4)
_ZERO3 = np.zeros(3)
_ZERO5 = np.zeros(5)


def _penalty(outside_penalty: float | None) -> float:
    if outside_penalty is None:
        return -1.0
    value = float(outside_penalty)
    if not (np.isfinite(value) and value >= 0.0):
        raise ValueError(f"outside_penalty must be None or a finite value >= 0 px, got {value}")
    return value


def _dt(dt, what: str = "dt") -> np.ndarray:
    a = np.asarray(dt)
    if a.ndim != 2 or a.shape[0] < 2 or a.shape[1] < 2:
        raise ValueError(f"{what} must be a 2-D distance transform of at least 2x2 px, got {a.shape}")
    if a.dtype != np.float32 and a.dtype != np.float64:
        a = a.astype(np.float32)
    return np.ascontiguousarray(a)


def chamfer_lookup(dt, points, outside_penalty: float | None = None) -> np.ndarray:
    """d_ch (M,) of eq. 11: bilinear look-up of ``dt`` at image points (M, 2) px."""
    values, _ = chamfer_lookup_with_gradient(dt, points, outside_penalty)
    return values


def chamfer_lookup_with_gradient(dt, points, outside_penalty: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """d_ch (M,) of eq. 11 and its Jacobian J_d (M, 2) = (dd/dx, dd/dy) at image points (M, 2).

    The bilinear interpolant is not differentiable on the integer grid lines;
    there the one-sided derivative of the cell to the right/below is returned.
    """
    table = _dt(dt)
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64))
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (M, 2) (x, y pixels), got {pts.shape}")
    values = np.empty(pts.shape[0])
    grad = np.empty((pts.shape[0], 2))
    _k.bilinear_batch(table, pts, _penalty(outside_penalty), values, grad)
    return values, grad


def camera_kernel_args(camera):
    """Kernel arguments (orthographic, R, t, fx, fy, cx, cy, dist, scale) of a camera."""
    if hasattr(camera, "K") and hasattr(camera, "dist"):
        K = camera.K
        return False, camera.R, camera.t, K[0, 0], K[1, 1], K[0, 2], K[1, 2], camera.dist, 1.0
    if hasattr(camera, "scale") and hasattr(camera, "centre"):
        cx, cy = camera.centre
        return True, camera.R, _ZERO3, 1.0, 1.0, cx, cy, _ZERO5, camera.scale
    raise TypeError(f"camera must be a PinholeCamera or an OrthographicCamera, got {type(camera).__name__}")


def _check_views(rims, dts, cameras) -> None:
    if not (len(rims) == len(dts) == len(cameras)):
        raise ValueError(
            f"need one rim set and one distance transform per camera; got {len(rims)} rim sets, "
            f"{len(dts)} distance transforms, {len(cameras)} cameras"
        )
    for c, (rim, dt, cam) in enumerate(zip(rims, dts, cameras, strict=True)):
        if not isinstance(rim, RimVertices):
            raise TypeError(f"rims[{c}] must be RimVertices, got {type(rim).__name__}")
        w, h = cam.size
        if np.shape(dt) != (h, w):
            raise ValueError(
                f"distance transform {c} has shape {np.shape(dt)}, camera {c} has image size "
                f"(w, h) = {(w, h)}; compute it at the camera's resolution"
            )


def _transforms(part_transforms, n_parts_needed: int) -> np.ndarray:
    T = np.ascontiguousarray(np.asarray(part_transforms, dtype=np.float64))
    if T.ndim != 3 or T.shape[1:] != (4, 4) or T.shape[0] < n_parts_needed:
        raise ValueError(
            f"part_transforms must have shape (P, 4, 4) of one pose covering part {n_parts_needed - 1}; got {T.shape}"
        )
    return T


def average_chamfer(
    rims: Sequence[RimVertices],
    dts: Sequence[np.ndarray],
    cameras: Sequence,
    part_transforms=None,
    outside_penalty: float | None = None,
) -> float:
    """D_C of eq. 10 (pixels).

    ``rims[c]``, ``dts[c]`` (H, W) and ``cameras[c]`` belong to view c.  Vertex
    positions are ``rims[c].world``, or, when ``part_transforms`` (P, 4, 4) is
    given, the rim vertices carried by that pose (T_part @ local; the rim set
    stays fixed, as in the gradient of eq. 12).
    """
    _check_views(rims, dts, cameras)
    penalty = _penalty(outside_penalty)
    dummy_S = np.zeros((1, 3, 3))
    dummy_G = np.zeros((1, 3))
    total = 0.0
    n_views = 0
    for rim, dt, cam in zip(rims, dts, cameras, strict=True):
        m = len(rim)
        if m == 0:
            continue
        if part_transforms is None:
            local, part, T = rim.world, np.zeros(m, dtype=np.int32), _IDENTITY
        else:
            local, part = rim.local, rim.part
            T = _transforms(part_transforms, int(rim.part.max()) + 1)
        s = _k.chamfer_camera(local, part, T, *camera_kernel_args(cam), _dt(dt), penalty, 0.0, False, dummy_S, dummy_G)
        total += s / m
        n_views += 1
    return total / n_views if n_views else float("inf")


def average_chamfer_and_gradient(
    model,
    fk,
    rims: Sequence[RimVertices],
    dts: Sequence[np.ndarray],
    cameras: Sequence,
    pose_index: int = 0,
    outside_penalty: float | None = None,
) -> tuple[float, np.ndarray]:
    """D_C (eq. 10, px) and its gradient (16,) w.r.t. (pi, x) (eq. 12, px/rad and px/m).

    ``model`` : BodyModel (its ``dof_part_mask``); ``fk`` : ForwardKinematics whose
    pose ``pose_index`` is evaluated (part_transforms, dof_axes, dof_pivots).
    The rim vertices (found e.g. at this pose with :class:`ContourSampler`) are
    carried rigidly by their parts; their set is held fixed.
    """
    _check_views(rims, dts, cameras)
    penalty = _penalty(outside_penalty)
    T = np.ascontiguousarray(fk.part_transforms[pose_index], dtype=np.float64)
    n_parts = T.shape[0]
    S = np.zeros((n_parts, 3, 3))
    G = np.zeros((n_parts, 3))
    sizes = [len(r) for r in rims]
    n_views = sum(1 for m in sizes if m)
    if n_views == 0:
        return float("inf"), np.zeros(16)
    total = 0.0
    for rim, dt, cam, m in zip(rims, dts, cameras, sizes, strict=True):
        if m == 0:
            continue
        if int(rim.part.max()) >= n_parts:
            raise ValueError(f"rim vertices use part {int(rim.part.max())}; the pose has {n_parts}")
        weight = 1.0 / (m * n_views)
        s = _k.chamfer_camera(rim.local, rim.part, T, *camera_kernel_args(cam), _dt(dt), penalty, weight, True, S, G)
        total += s / m
    grad = np.empty(16)
    _k.reduce_gradient(
        S,
        G,
        np.ascontiguousarray(fk.dof_axes[pose_index], dtype=np.float64),
        np.ascontiguousarray(fk.dof_pivots[pose_index], dtype=np.float64),
        np.ascontiguousarray(model.dof_part_mask),
        grad,
    )
    return total / n_views, grad
